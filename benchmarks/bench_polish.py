"""Does Ec help the embedding once the clusters are fixed? (session 28)

Session 27 found that weighing Ec up during the fit (``ec_scale=10``) raises the NMI
(0.391 → 0.425) but moves the discovered clusters and costs right parents. This screen asks
whether the gain can be had without moving them: after a fit, whose tree and labels are
already taken, it trains f further with p (the fit's final ``proba_``) and the centres
frozen, for ``epochs`` passes over the same mini-batches of 50 shapes, with the M-step's
loss (``training.m_step_loss``) and Ec weighted by ``ec_scale·λc`` (``pairs=False``: Ec
alone, no S or D pairs). The tree, the labels and every ground-truth figure are untouched
by construction; only f changes, so only the f-based rows move: the NMI (k-means on f of a
fold's test parts) and the held-out tag accuracy (1-NN, L1, in f).

The screen is paired: every variant starts from the same fitted network, and ``base`` is
that network as the fit left it. Per (category, seed): the three folds of
``nmi_experiment`` and the hold-out of ``tag_accuracy_experiment``, four fits in all.

    python benchmarks/bench_polish.py --work W --seeds 0 --jobs 2 --out polish.json
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
#: name -> keyword arguments of :func:`polish`
VARIANTS = {"ctl": {"ec_scale": 1.0, "epochs": 1}, "ec10": {"ec_scale": 10.0, "epochs": 1},
            "ec10x2": {"ec_scale": 10.0, "epochs": 2},
            "ec_only": {"ec_scale": 10.0, "epochs": 1, "pairs": False},
            "ctl_lr4": {"ec_scale": 1.0, "epochs": 1, "lr": 1e-4},
            "ec10_lr4": {"ec_scale": 10.0, "epochs": 1, "lr": 1e-4},
            "ec10_lr4x3": {"ec_scale": 10.0, "epochs": 3, "lr": 1e-4}}


@contextlib.contextmanager
def capture_fit(into: dict):
    """While active, every ``PartAnalyzer.fit`` stores in ``into`` the arrays its EM ran on
    (``feats``, ``si``, ``par``, ``tg``: after exploded fragments are set aside) and the
    final p of those rows (``proba``)."""
    from partminer.analysis import em

    orig = em.fit_em

    def wrapped(model, feats, si, par, tg, depth, tag_names, D, category):
        orig(model, feats, si, par, tg, depth, tag_names, D, category)
        into.update(feats=feats, si=si, par=par, tg=tg, proba=np.array(model.proba_))

    em.fit_em = wrapped
    try:
        yield into
    finally:
        em.fit_em = orig


def polish(model, cap: dict, ec_scale: float, epochs: int, pairs: bool = True, seed: int = 0,
           lr: float | None = None) -> None:
    """Train ``model.embedding_`` in place for ``epochs`` passes with p and the centres frozen
    (``cap`` from :func:`capture_fit`): the M-step of ``training.fit_em`` with Ec weighted by
    ``ec_scale·λc``, a fresh Adam (at the fit's learning rate unless ``lr``), and no E-step.

    A fresh Adam's first steps move every weight by about ``lr`` whatever the gradient's
    size; at the fit's 1e-3 that overshoots (on the 12-shape toy, Ec alone rises for three
    steps before it falls), hence the variants at ``lr=1e-4``."""
    import torch

    import partminer.analysis.training as T
    from partminer.analysis.pairs import projection_basis
    from partminer.analysis.training import _unique_pairs, local_parent, m_loss_weights, m_step_loss

    if model.d_margin == "scaled":
        raise ValueError("polish keeps Ed's margin fixed: d_margin='scaled' is not supported")
    feats, si, par, tg, proba = cap["feats"], cap["si"], cap["par"], cap["tg"], cap["proba"]
    rng = np.random.default_rng(seed)
    n = len(si)
    nonroot = par >= 0
    rows = np.sort(np.random.default_rng(seed).choice(n, min(5000, n), replace=False))
    model._basis = projection_basis(model._near_x(feats, rows), seed=seed)
    shape_local, shape_nodes = T.shape_node_lists(si)
    model._near = T.near_cache(model, feats, nonroot, shape_local, seed)  # as the fit has it
    pfull = np.concatenate([(~nonroot)[:, None].astype(float), proba * nonroot[:, None]], 1)
    centers = torch.from_numpy(np.asarray(model.cluster_centers_, np.float32))
    opt = torch.optim.Adam(model.embedding_.parameters(), lr=model.learning_rate if lr is None else lr)
    empty = np.zeros((0, 2), np.int64)
    try:
        for _ in range(epochs):
            perm = rng.permutation(len(shape_nodes))
            for b0 in range(0, len(perm), model.batch_shapes):
                idx = np.concatenate([shape_nodes[s] for s in perm[b0:b0 + model.batch_shapes]])
                lpar = local_parent(par, idx, n)
                raw = model._rows(feats, idx)
                nx = model._near_x(raw) if model._near is None else None
                near_b = model._batch_near(perm[b0:b0 + model.batch_shapes], idx)
                xb = model._tensors(raw, inplace=True)
                pb = pfull[idx]
                nr = lpar >= 0
                pt = torch.from_numpy(pb[nr][:, 1:].astype(np.float32))
                nr_idx = torch.from_numpy(np.flatnonzero(nr))
                sp, dp = model._batch_pairs(tg[idx], nx, near_b, lpar, shape_local[idx], rng) \
                    if pairs else (empty, empty)
                spu, sw = _unique_pairs(sp)
                dpt = torch.from_numpy(dp)
                dw = T.d_pair_weights(model.d_weight, pb, dp, tg[idx])
                w = m_loss_weights(model.m_loss, (model.lambda_c * ec_scale, model.lambda_s, model.lambda_d),
                                   len(nr_idx), float(sw.sum()), len(dpt))
                for _step in range(model.m_steps):
                    opt.zero_grad()
                    loss = m_step_loss(model.embedding_(xb), centers, pt, nr_idx, spu, sw, dpt,
                                       model.margin, dw, w)[0]
                    loss.backward()
                    opt.step()
    finally:
        model._basis = model._near = None


def paired(model, cap: dict, score, variants: dict) -> dict:
    """``{"base": score(model), name: score after polish(**variants[name]), name_s: seconds}``,
    every variant from the fitted network; the model is left as the fit made it."""
    state = copy.deepcopy(model.embedding_.state_dict())
    out = {"base": score(model)}
    try:
        for name, kw in variants.items():
            model.embedding_.load_state_dict(state)
            t0 = time.perf_counter()
            polish(model, cap, **kw)
            out[f"{name}_s"] = round(time.perf_counter() - t0, 1)
            out[name] = score(model)
    finally:
        model.embedding_.load_state_dict(state)
    return out


def kmeans_nmi(feat, tags, seed: int) -> float:
    """The NMI of ``nmi_experiment``: its k-means (k = the tags present) against the tags."""
    from partminer.evaluation.metrics import nmi
    from partminer.evaluation.protocols import nmi_kmeans

    return nmi(nmi_kmeans(feat, len(np.unique(tags)), seed), tags)


def run_cell(ws_path: str, n: int, epochs: int, seed: int, variants: dict) -> dict:
    import torch

    from partminer.analysis import collect_part_data
    from partminer.config import AnalysisConfig
    from partminer.evaluation import protocols as P
    from partminer.workspace import Workspace

    torch.set_num_threads(1)
    ws = Workspace.open(ws_path, check_tables=False)
    data = collect_part_data(ws, shape_ids=ws.shape_ids()[:n])
    cfg, names = AnalysisConfig(n_epochs=epochs), list(data.tag_names)
    out = {"category": Path(ws_path).name, "seed": seed, "nmi": [], "tag_accuracy": None}

    def fit(tags, tnames):
        cap: dict = {}
        with warnings.catch_warnings(), capture_fit(cap):
            warnings.simplefilter("ignore")
            return P._fit(data, tags, tnames, cfg, seed), cap

    x = P._x(data)
    for test in P.tag_folds(len(names), 3, seed):
        idx, tags, tnames = P.nmi_fold(data, test)  # exactly nmi_experiment's fold
        if len(np.unique(data.tags[idx])) < 2:
            continue
        m, cap = fit(tags, tnames)
        sub = {g: v[idx] for g, v in data.features.items()}
        r = paired(m, cap, lambda mm, sub=sub, idx=idx: kmeans_nmi(mm.transform(sub), data.tags[idx], seed), variants)
        out["nmi"].append({**r, "x": kmeans_nmi(x[idx], data.tags[idx], seed), "n_parts": len(idx)})
    train, held = P.holdout_split(data.tags, seed)
    tags = data.tags.copy()
    tags[held] = -1
    m, cap = fit(tags, names)
    truth = data.tags[held]
    r = paired(m, cap, lambda mm: float((P._f_nn(mm, data, train, held) == truth).mean()), variants)
    r["x"] = float((P._nn_predict(x, train, held, data.tags[train]) == truth).mean())
    out["tag_accuracy"] = {**r, "n_heldout": len(held)}
    return out


def summarise(rows: list[dict], names) -> dict:
    """Means over the cells (a cell's NMI: the mean over its folds), per variant."""
    nmi = {k: float(np.mean([np.mean([f[k] for f in r["nmi"]]) for r in rows if r["nmi"]])) for k in names}
    acc = {k: float(np.mean([r["tag_accuracy"][k] for r in rows])) for k in names}
    return {"cells": len(rows), "nmi": nmi, "tag_accuracy": acc}


def main(argv=None) -> int:
    sys.path.insert(0, str(HERE))
    from bench_analysis_sweep import categories

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", nargs="+", required=True, help="bench_analysis.py work directories")
    ap.add_argument("--categories", nargs="*", default=None, help="default: every workspace found")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--variants", default=None, help="JSON {name: polish keyword arguments}")
    ap.add_argument("--out", type=Path, required=True, help="summary JSON; cells go to OUT.jsonl (resumable)")
    a = ap.parse_args(argv)
    from partminer import __version__
    from partminer.runinfo import atomic_write_json

    cats = categories(a.work)
    variants = json.loads(a.variants) if a.variants else VARIANTS
    todo = [(c, s) for s in a.seeds for c in (a.categories or sorted(cats))]
    cells = a.out.with_suffix(".jsonl")
    rows = [json.loads(line) for line in cells.read_text().splitlines()] if cells.is_file() else []
    done = {(r["category"], r["seed"]) for r in rows}
    todo = [t for t in todo if t not in done]
    t0 = time.perf_counter()
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(a.jobs) as ex:
        futs = [ex.submit(run_cell, str(cats[c][0]), a.n, a.epochs, s, variants) for c, s in todo]
        for k, fu in enumerate(as_completed(futs), 1):
            r = fu.result()
            rows.append(r)
            with cells.open("a") as fh:  # one line per finished cell: an interrupted run resumes
                fh.write(json.dumps(r) + "\n")
            print(f"[{k}/{len(futs)}] {r['category']} seed {r['seed']}: tag accuracy "
                  f"{ {v: round(r['tag_accuracy'][v], 3) for v in ('base', *variants)} }", flush=True)
    names = ["base", *variants, "x"]
    out = {"command": " ".join(["benchmarks/bench_polish.py", *(argv or sys.argv[1:])]),
           "version": __version__, "seeds": a.seeds, "n": a.n, "epochs": a.epochs, "variants": variants,
           "seconds": round(time.perf_counter() - t0, 1), "summary": summarise(rows, names), "cells": rows}
    atomic_write_json(a.out, out)  # a killed run leaves the last whole file
    print(json.dumps(out["summary"], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
