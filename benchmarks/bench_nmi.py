"""The NMI experiment (Table ``tab:embedeva``) over several seeds and configurations, cheaply.

``nmi_experiment`` fits one analysis per fold of test tags; ``bench_analysis_sweep.py --nmi``
adds those fits to every sweep cell, and the paper's tables (``bench_analysis.py``) take
them at one seed. Session 21 found the nine-category mean of one seed moving by 0.05–0.1
between seeds (the test parts of a fold are 22–800 nodes at 500 shapes), so an embedding
variant has to be judged over several seeds. This script fits the folds only, keeps what
the scores need, and scores them in a second step.

Step 1 fits every (category, seed, fold) as ``nmi_experiment`` does (the folds of
``tag_folds(n_tags, 3, seed)``, the test tags removed from the fit, ``random_state`` =
seed) and saves f(x), x, the LFD, the tags, the ground-truth labels and the fit's argmax
clusters of the fold's test parts to ``DUMP/<category>_<seed>_f<fold>.npz`` (atomic;
resumable: a fold already there is skipped):

    python benchmarks/bench_nmi.py dump --work W --n 500 --seeds 0 1 2 --jobs 2 \\
        --config '{"standardize": false}' --dump D_nostd

Step 2 scores dump directories against each other:

    python benchmarks/bench_nmi.py score --dumps default=D0 nostd=D_nostd --out nmi.json

For every fold: the NMI against the test tags of k-means (k = the fold's number of test tags,
``n_init=10``, ``random_state`` = seed, as ``nmi_experiment``) on ``x``, ``lfd`` and f
(``ours``), the same k-means against the ground truth (``*_gt``), the NMI of the fit's own
clusters (``clusters``: D of them, not k, so not a row of the paper's table), two ceilings
from the ground truth (``oracle_parts``: the true parts as the clusters, a node with no true
part, 0, in one cluster of its own; ``oracle_majority``: each true part named by its most
frequent test tag, at most k clusters: what a clustering that found every part exactly
would score against the authors' tags; session 26), and how
compact the test tags are (``spread_x``, ``spread_f``: the median over tags of the mean L1
distance of a tag's parts to the tag's median, over the median L1 distance between tag
medians). ``score --tails 2 4 8`` adds k-means on f with its tails pressed in, to test
whether a few far-out parts decide the NMI (session 25): every coordinate of f centred on
its median and put through ``c·MAD·tanh(·/(c·MAD))`` (``ours_tanh<c>``), and f's
coordinates replaced by their ranks (``ours_rank``). ``near --dumps D --deltas 0.1 2``
gives, per δ, the share of the test parts' same-part pairs that the δ rule of S would pair
and the share of its pairs that are of one part (session 26). A category's figure is the mean over its folds, as ``nmi_experiment``'s; the
summary gives, per name, the mean over categories at every seed and the mean over seeds.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SCORES = ("x", "lfd", "ours", "x_gt", "ours_gt", "clusters", "spread_x", "spread_f",
          "oracle_parts", "oracle_majority")


@contextlib.contextmanager
def within_shape_delta(delta_within):
    """An experiment (session 26), not an option of the library: while active, the fit's δ
    rule pairs two nodes of *different* shapes at ``||x − x'||² ≤ delta`` (the model's δ) and
    two nodes of *one* shape only at ``≤ delta_within``. Only pairs within a shape enter Ed
    (as its exclusions), so Es gains the wider δ's pulls between shapes while Ed still
    pushes apart the look-alike parts of one shape. It wraps ``training.NearRelation`` (and
    lifts the cache's cap, so that every fit takes the cached path); ``None``: no change."""
    import partminer.analysis.training as T
    from partminer.analysis.pairs import NearRelation

    if delta_within is None:
        yield
        return

    class Within(NearRelation):
        def __init__(self, groups, delta, exclude, shape_of, basis=None, **kw):
            super().__init__(groups, delta, exclude, shape_of, basis, **kw)
            shape_of = np.asarray(shape_of, np.int64)
            i, j = self._i.astype(np.int64), self._j.astype(np.int64)
            one = np.flatnonzero(shape_of[i] == shape_of[j])
            d2 = np.zeros(len(one), np.float64)
            for g in groups:
                g = np.asarray(g, np.float64)
                d2 += ((g[i[one]] - g[j[one]]) ** 2).sum(1)
            keep = np.ones(len(i), bool)
            keep[one[d2 > delta_within]] = False
            self._i, self._j = self._i[keep], self._j[keep]  # still sorted by shape of i
            self._ptr = np.searchsorted(shape_of[self._i], np.arange(int(shape_of.max(initial=-1)) + 2))

    old, old_cap = T.NearRelation, T.NEAR_CACHE_MAX_CANDIDATES
    T.NearRelation, T.NEAR_CACHE_MAX_CANDIDATES = Within, float("inf")
    try:
        yield
    finally:
        T.NearRelation, T.NEAR_CACHE_MAX_CANDIDATES = old, old_cap


def dump_cell(ws_path: str, synth: str, n: int, epochs: int, seed: int, out_dir: str,
              config: dict) -> str:
    from partminer.analysis import collect_part_data
    from partminer.config import AnalysisConfig
    from partminer.evaluation import protocols as P
    from partminer.workspace import Workspace

    ws = Workspace.open(ws_path, check_tables=False)
    data = collect_part_data(ws, shape_ids=ws.shape_ids()[:n])
    gt = P.ground_truth_labels(ws, data, synth)[0]
    names = list(data.tag_names)
    config = dict(config)
    within = config.pop("delta_within", None)  # the within_shape_delta experiment
    cfg = AnalysisConfig(n_epochs=epochs).replace(**config)
    cat, done = Path(ws_path).name, []
    for fi, test in enumerate(P.tag_folds(len(names), 3, seed)):
        path = Path(out_dir) / f"{cat}_{seed}_f{fi}.npz"
        idx, tags, tnames = P.nmi_fold(data, test)  # exactly nmi_experiment's fold
        if path.is_file() or len(np.unique(data.tags[idx])) < 2:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with within_shape_delta(within):
                m = P._fit(data, tags, tnames, cfg, seed)
        fx = m.transform({g: v[idx] for g, v in data.features.items()})
        tmp = path.with_name(path.stem + ".tmp.npz")
        np.savez_compressed(tmp, seed=seed, fold=fi, f=fx, x=P._x(data)[idx],
                            lfd=data.features["lfd"][idx], tag=data.tags[idx], gt=gt[idx],
                            cluster=m.labels_cluster_[idx], config=json.dumps(config))
        tmp.replace(path)  # atomic: a fold is either whole or absent
        done.append(fi)
    return f"{cat} seed {seed}: folds {done} fitted"


def _spread(feat, tag):
    """Mean L1 distance of a tag's parts to the tag's median (median over tags), over the
    median L1 distance between the tags' medians."""
    u = np.unique(tag)
    med = np.stack([np.median(feat[tag == t], 0) for t in u])
    within = np.median([np.abs(feat[tag == t] - med[i]).sum(1).mean() for i, t in enumerate(u)])
    between = np.median([np.abs(med[i] - med[j]).sum() for i in range(len(u)) for j in range(i + 1, len(u))])
    return float(within / between)


def pressed_tails(f, c: float) -> np.ndarray:
    """f with every coordinate centred on its median and squashed by ``tanh`` at ``c`` times
    its median absolute deviation (a part within a MAD moves by under 2% at c = 2)."""
    f = np.asarray(f, np.float64)
    med = np.median(f, 0)
    s = c * (np.median(np.abs(f - med), 0) + 1e-9)
    return s * np.tanh((f - med) / s)


def ranks(f) -> np.ndarray:
    """f's coordinates replaced by their ranks over the parts, in [0, 1)."""
    f = np.asarray(f)
    return np.argsort(np.argsort(f, 0, kind="stable"), 0, kind="stable") / len(f)


def tail_keys(tails) -> tuple:
    return tuple(f"ours_tanh{c:g}" for c in tails) + (("ours_rank",) if tails else ())


def majority_tags(gt, tag) -> np.ndarray:
    """Every part's clustering by the ground truth, each true part named by the test tag most
    of its parts carry (ties: the smallest tag): a part classifier without error, with at most
    k clusters, scored against the tags it can still disagree with."""
    gt, tag = np.asarray(gt, np.int64), np.asarray(tag, np.int64)
    _, g = np.unique(gt, return_inverse=True)
    _, t = np.unique(tag, return_inverse=True)
    nt = t.max() + 1
    counts = np.bincount(g * nt + t, minlength=(g.max() + 1) * nt).reshape(-1, nt)
    return np.unique(tag)[counts.argmax(1)][g]


def score_fold(z, tails=()) -> dict:
    from partminer.evaluation.metrics import nmi
    from partminer.evaluation.protocols import nmi_kmeans

    t, gt, seed = z["tag"], z["gt"], int(z["seed"])
    k, ok = len(np.unique(t)), gt > 0

    def km(feat):
        return nmi_kmeans(feat, k, seed)

    zx, zf = km(z["x"]), km(z["f"])
    return {"x": nmi(zx, t), "lfd": nmi(km(z["lfd"]), t), "ours": nmi(zf, t),
            "x_gt": nmi(zx[ok], gt[ok]) if ok.any() else float("nan"),
            "ours_gt": nmi(zf[ok], gt[ok]) if ok.any() else float("nan"),
            "clusters": nmi(z["cluster"], t), "spread_x": _spread(z["x"], t),
            "spread_f": _spread(z["f"], t), "n_parts": len(t), "k": k,
            "oracle_parts": nmi(gt, t), "oracle_majority": nmi(majority_tags(gt, t), t),
            **{f"ours_tanh{c:g}": nmi(km(pressed_tails(z["f"], c)), t) for c in tails},
            **({"ours_rank": nmi(km(ranks(z["f"])), t)} if tails else {})}


def near_shares(xn, gt, deltas) -> dict:
    """How the δ rule of S sees a fold's test parts: over every pair of parts that both have a
    true part (``gt > 0``), for each δ, ``recall<δ>`` (the share of same-part pairs with
    ``||x − x'||² ≤ δ``) and ``precision<δ>`` (the share of such near pairs that are of one
    part; NaN without any). ``xn``: the rule's features (x without the centre of mass)."""
    xn = np.asarray(xn, np.float64)
    gt = np.asarray(gt, np.int64)
    ok = np.flatnonzero(gt > 0)
    sq = (xn[ok] ** 2).sum(1)
    d2 = sq[:, None] + sq[None, :] - 2 * xn[ok] @ xn[ok].T
    iu = np.triu_indices(len(ok), 1)
    d2, same = d2[iu], (gt[ok][:, None] == gt[ok][None, :])[iu]
    out = {}
    for d in deltas:
        near = d2 <= d
        out[f"recall{d:g}"] = float(near[same].mean()) if same.any() else float("nan")
        out[f"precision{d:g}"] = float(same[near].mean()) if near.any() else float("nan")
    return out


def near_features(z) -> np.ndarray:
    """The δ rule's features of a dump (``PartAnalyzer.near_groups``' default: x of
    ``protocols._x``, lfd | pca | com | diameter | area, without the centre of mass)."""
    x, L = np.asarray(z["x"]), z["lfd"].shape[1]
    return np.concatenate([x[:, :L + 9], x[:, L + 12:]], 1)


def fold_results(d: Path, fn) -> dict:
    """``{(category, seed): [fn(fold) for each whole fold dump]}`` of a dump directory."""
    folds = {}
    for p in sorted(Path(d).glob("*_f*.npz")):
        if p.name.endswith(".tmp.npz"):
            continue
        cat, seed, _ = p.stem.rsplit("_", 2)
        with np.load(p) as z:
            folds.setdefault((cat, int(seed)), []).append(fn(z))
    return folds


def near(dumps: dict[str, Path], deltas) -> dict:
    """:func:`near_shares` of every fold; a (category, seed) cell's figure is the mean over its
    folds, and ``mean`` the mean over the cells."""
    out = {}
    for name, d in dumps.items():
        folds = fold_results(d, lambda z: near_shares(near_features(z), z["gt"], deltas))
        cells = {f"{c}_{s}": {k: float(np.nanmean([f[k] for f in v])) for k in v[0]}
                 for (c, s), v in sorted(folds.items())}
        keys = next(iter(cells.values())).keys() if cells else []
        out[name] = {"dump": str(d), "mean": {k: float(np.nanmean([c[k] for c in cells.values()])) for k in keys},
                     "cells": cells}
    return out


def score(dumps: dict[str, Path], tails=()) -> dict:
    keys = SCORES + tail_keys(tails)
    out = {}
    for name, d in dumps.items():
        folds = fold_results(d, lambda z: score_fold(z, tails))
        cells = {f"{c}_{s}": {k: float(np.nanmean([f[k] for f in v])) for k in keys}
                 | {"n_parts": [f["n_parts"] for f in v]} for (c, s), v in sorted(folds.items())}
        seeds = sorted({s for _, s in folds})
        cats = sorted({c for c, _ in folds})
        per_seed = {}
        for s in seeds:
            have = [c for c in cats if f"{c}_{s}" in cells]
            if len(have) == len(cats):  # a seed counts only once every category has it
                per_seed[s] = {k: float(np.mean([cells[f"{c}_{s}"][k] for c in cats])) for k in keys}
        out[name] = {"dump": str(d), "categories": cats, "seeds": seeds, "per_seed": per_seed,
                     "mean": {k: float(np.mean([v[k] for v in per_seed.values()])) for k in keys}
                     if per_seed else {}, "cells": cells}
    return out


def main(argv=None) -> int:
    sys.path.insert(0, str(HERE))
    from bench_retake import add_cell_arguments, cell_workspaces, run_cells

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="step", required=True)
    d = sub.add_parser("dump", help="fit every fold once and save what the scores need")
    add_cell_arguments(d)
    d.add_argument("--config", default="{}", help="JSON of AnalysisConfig fields (default: the defaults)")
    d.add_argument("--dump", type=Path, required=True)
    s = sub.add_parser("score", help="score dump directories")
    s.add_argument("--dumps", nargs="+", required=True, help="NAME=DIR, one per configuration")
    s.add_argument("--out", type=Path, required=True)
    s.add_argument("--tails", type=float, nargs="*", default=[],
                   help="also score k-means on f with its tails pressed in at these multiples of the MAD, and on ranks")
    n = sub.add_parser("near", help="how many same-part pairs of the test parts the δ rule of S finds")
    n.add_argument("--dumps", nargs="+", required=True, help="NAME=DIR")
    n.add_argument("--deltas", type=float, nargs="+", default=[0.1, 0.4, 1.0, 2.0, 4.0])
    n.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    if a.step == "dump":
        cats = cell_workspaces(a)
        a.dump.mkdir(parents=True, exist_ok=True)
        todo = [(c, s) for s in a.seeds for c in cats]
        print(f"{len(todo)} cells (category, seed) to fit", flush=True)
        config = json.loads(a.config)
        run_cells(lambda pool, c, s: pool.submit(dump_cell, *cats[c], a.n, a.epochs, s, str(a.dump), config),
                  todo, a.jobs)
        return 0
    from partminer import __version__
    from partminer.runinfo import atomic_write_json

    t0 = time.perf_counter()
    dumps = dict(x.split("=", 1) for x in a.dumps)
    if a.step == "near":
        res = near({k: Path(v) for k, v in dumps.items()}, a.deltas)
    else:
        res = score({k: Path(v) for k, v in dumps.items()}, a.tails)
    atomic_write_json(a.out, {"command": " ".join(["benchmarks/bench_nmi.py", *sys.argv[1:]]),
                              "version": __version__, "seconds": time.perf_counter() - t0,
                              "results": res})
    for name, r in res.items():
        line = " ".join(f"{k}={v:.3f}" for k, v in r["mean"].items())
        print(f"{name}: seeds {list(r['per_seed'])}: {line}" if "per_seed" in r else f"{name}: {line}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
