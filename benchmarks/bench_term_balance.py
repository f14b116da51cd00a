"""How hard each term of the M-step pulls at a node (session 27).

The M-step's loss (``training.m_step_loss``) is a sum: Ec over the batch's nodes, Es over
its 20,000 sampled S pairs, Ed over its D pairs. This script fits one NMI fold (the fold's
test tags hidden, as ``nmi_experiment`` does) and then, on the fitted model's first
``--batches`` mini-batches of 50 shapes, takes the gradient of each weighted term
(λc·ec_scale·Ec, λs·Es, λd·Ed, each alone through ``m_step_loss``) with respect to f and reports the mean L1 norm of a node's
gradient row, for three kinds of node: the fold's hidden test parts, the other untagged
nodes, and the tagged ones. It answers: what moves an untagged part's embedding, Ec's pull
to its centre or the pairs?

    python benchmarks/bench_term_balance.py --work W --categories car chair \\
        --configs '{"default": {}, "ec10": {"ec_scale": 10.0}}' --out balance.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
KINDS = ("hidden", "untagged", "tagged")


def term_gradients(model, feats, si, par, tg, hidden, n_batches=3, seed=0) -> dict:
    """``{kind: {"c"|"s"|"d": mean L1 norm of a node's gradient row, "n": nodes}}`` over the
    first ``n_batches`` batches of the fitted ``model`` (its final p, centres and f)."""
    import torch

    from partminer.analysis.training import (
        _unique_pairs,
        d_pair_weights,
        local_parent,
        m_loss_weights,
        m_step_loss,
    )

    us, sl = np.unique(si, return_inverse=True)
    rng = np.random.default_rng(seed)
    P = np.asarray(model.proba_)
    C = torch.from_numpy(np.asarray(model.cluster_centers_, np.float32))
    got = {k: {t: [] for t in "csd"} for k in KINDS}
    B = model.batch_shapes
    for b0 in range(0, min(n_batches * B, len(us)), B):
        idx = np.flatnonzero((sl >= b0) & (sl < b0 + B))
        lpar = local_parent(par, idx, len(par))
        raw = model._rows(feats, idx)
        sp, dp = model._batch_pairs(tg[idx], model._near_x(raw), None, lpar, sl[idx], rng)
        xb = model._tensors(raw, inplace=True)
        nr = lpar >= 0
        pb = np.concatenate([np.where(nr[:, None], 0.0, 1.0), P[idx]], 1)
        pt = torch.from_numpy(pb[nr][:, 1:].astype(np.float32))
        nr_idx = torch.from_numpy(np.flatnonzero(nr))
        spu, sw = _unique_pairs(sp)
        dpt = torch.from_numpy(dp)
        dw = d_pair_weights(model.d_weight, pb, dp, tg[idx])
        wc, ws, wd = m_loss_weights(model.m_loss, (model.lambda_c * model.ec_scale, model.lambda_s,
                                                   model.lambda_d), len(nr_idx), float(sw.sum()), len(dpt))
        with torch.no_grad():
            f0 = model.embedding_(xb)
        for t, w in zip("csd", (np.eye(3) * (wc, ws, wd)).tolist()):
            f = f0.clone().requires_grad_(True)
            loss = m_step_loss(f, C, pt, nr_idx, spu, sw, dpt, model.margin, dw, tuple(w))[0]
            loss.backward()
            g = f.grad.abs().sum(1).numpy()
            h = hidden[idx]
            for k, m in (("hidden", h & nr), ("untagged", (tg[idx] < 0) & ~h & nr), ("tagged", (tg[idx] >= 0) & nr)):
                got[k][t].extend(g[m].tolist())
    return {k: {**{t: (float(np.mean(v[t])) if v[t] else None) for t in "csd"}, "n": len(v["c"])}
            for k, v in got.items()}


def balance_cell(ws_path: str, n: int, epochs: int, seed: int, config: dict, n_batches: int) -> dict:
    from partminer.analysis import collect_part_data
    from partminer.analysis.em import check_part_inputs
    from partminer.config import AnalysisConfig
    from partminer.evaluation import protocols as P
    from partminer.workspace import Workspace

    ws = Workspace.open(ws_path, check_tables=False)
    data = collect_part_data(ws, shape_ids=ws.shape_ids()[:n])
    test = P.tag_folds(len(data.tag_names), 3, seed)[0]
    idx, tags, tnames = P.nmi_fold(data, test)
    cfg = AnalysisConfig(n_epochs=epochs).replace(**config)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = P._fit(data, tags, tnames, cfg, seed)
    feats, si, par, tg, _ = check_part_inputs(data.features, data.shape_index, data.parent, tags)
    hidden = np.zeros(len(par), bool)
    hidden[idx] = True
    return {"test_tags": [data.tag_names[t] for t in test],
            **term_gradients(m, feats, si, par, tg, hidden, n_batches, seed)}


def main(argv=None) -> int:
    sys.path.insert(0, str(HERE))
    from bench_analysis_sweep import categories

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", nargs="+", required=True, help="bench_analysis.py work directories")
    ap.add_argument("--categories", nargs="+", required=True)
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batches", type=int, default=3)
    ap.add_argument("--configs", default='{"default": {}}', help="JSON {name: AnalysisConfig fields}")
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    from partminer import __version__
    from partminer.runinfo import atomic_write_json

    cats = categories(a.work)
    configs = json.loads(a.configs)
    t0 = time.perf_counter()
    res = {}
    for name, cfg in configs.items():
        for c in a.categories:
            r = balance_cell(str(cats[c][0]), a.n, a.epochs, a.seed, cfg, a.batches)
            res.setdefault(name, {})[c] = r
            print(name, c, json.dumps({k: r[k] for k in KINDS}), flush=True)
    out = {"command": " ".join(["benchmarks/bench_term_balance.py", *(argv or sys.argv[1:])]),
           "version": __version__, "seed": a.seed, "n": a.n, "epochs": a.epochs,
           "configs": configs, "seconds": round(time.perf_counter() - t0, 1), "results": res}
    atomic_write_json(a.out, out)  # a killed run leaves the last whole file
    return 0


if __name__ == "__main__":
    sys.exit(main())
