"""Which rule pairs parts of one kind across shapes more purely: the δ rule or mutual nearest
neighbours? (session 28)

Es (Eq. ``eq:Es``) pulls together pairs with one tag or with ``||x − x'||² ≤ δ``; the δ rule
is all that pulls untagged parts together. Session 26 found that a wider δ pairs more parts
of one kind but also look-alikes of other kinds. A mutual nearest neighbour rule pairs a
node i of shape A with the node j of shape B nearest to it when i is also the node of A
nearest to j: at most one partner per shape, as a correspondence would give.

Over every non-root node with a ground-truth part, on the first N shapes of each synthetic
workspace (``bench_analysis.py``'s ``WORK/ws/<category>``), with the δ rule's features
(``PartAnalyzer.near_groups``: lfd, pca, diameter, area), this counts for each rule the pairs
of nodes of different shapes it makes (``n``), the share of them that join one
ground-truth part (``precision``) and the share of all same-part pairs of different shapes
it makes (``recall``). Candidates are each node's ``k`` nearest nodes (a k-d tree on the top
32 principal directions, then exact distances), so both rules are counted within those
lists; ``mnn<c>`` keeps mutual pairs with ``||x − x'||² ≤ c``.

    python benchmarks/bench_cross_pairs.py --work W --categories car guitar --out pairs.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def knn_other_shapes(x, shape, k, chunk=2000):
    """(n, k) neighbour rows and squared distances, nearest first, of each row of ``x`` among
    the rows of other shapes (a row of the same shape, or itself, has distance inf)."""
    from scipy.spatial import cKDTree

    from partminer.analysis.pairs import projection_basis

    x = np.asarray(x, np.float64)
    basis = projection_basis(x.astype(np.float32), 32)
    pr = x if basis is None else x @ basis
    kk = min(k + 1, len(x))
    _, nb = cKDTree(pr).query(pr, kk)
    nb = nb.reshape(len(x), kk)
    d2 = np.empty(nb.shape)
    for a in range(0, len(x), chunk):
        d2[a:a + chunk] = ((x[a:a + chunk, None, :] - x[nb[a:a + chunk]]) ** 2).sum(-1)
    d2[shape[nb] == shape[:, None]] = np.inf
    o = np.argsort(d2, 1, kind="stable")
    return np.take_along_axis(nb, o, 1), np.take_along_axis(d2, o, 1)


def mutual_pairs(nb, d2, shape, cap=np.inf):
    """(m, 2) pairs ``i < j`` of different shapes where j is the nearest row of its shape to i
    and i the nearest row of its shape to j, within the lists ``nb`` / ``d2``
    (:func:`knn_other_shapes`), and ``d2 <= cap``."""
    shape = np.asarray(shape, np.int64)
    n, k = nb.shape
    S = int(shape.max()) + 1
    r = np.repeat(np.arange(n), k)
    j, d = nb.ravel(), d2.ravel()
    ok = np.isfinite(d)
    r, j, d = r[ok], j[ok], d[ok]
    key = r * S + shape[j]
    # lists are sorted nearest first, so a key's first occurrence is its nearest row
    key, first = np.unique(key, return_index=True)
    best, bd = j[first], d[first]
    i = key // S
    back = best * S + shape[i]  # the key of j's nearest row in i's shape
    pos = np.searchsorted(key, back)
    pos = np.minimum(pos, len(key) - 1)
    mutual = (key[pos] == back) & (best[pos] == i) & (bd <= cap) & (i < best)
    return np.stack([i[mutual], best[mutual]], 1)


def mutual_pairs_naive(x, shape, cap=np.inf):
    """Reference for :func:`mutual_pairs` with complete lists: brute force over every pair."""
    x = np.asarray(x, np.float64)
    n = len(x)
    best = {}
    for i in range(n):
        for j in range(n):
            if shape[j] == shape[i]:
                continue
            d = float(((x[i] - x[j]) ** 2).sum())
            if (i, shape[j]) not in best or d < best[(i, shape[j])][1]:
                best[(i, shape[j])] = (j, d)
    out = [(i, j) for (i, _), (j, d) in best.items()
           if i < j and d <= cap and best[(j, shape[i])][0] == i]
    return np.array(sorted(out), np.int64).reshape(-1, 2)


def pair_stats(pairs, gt, n_same: int) -> dict:
    a, b = pairs[:, 0], pairs[:, 1]
    same = gt[a] == gt[b]
    return {"n": len(a), "precision": float(same.mean()) if len(a) else None,
            "recall": float(same.sum() / max(n_same, 1))}


def cross_shape_same_pairs(gt, shape) -> int:
    """Pairs of rows of different shapes with the same label."""
    tot = 0
    for g in np.unique(gt):
        c = np.bincount(shape[gt == g])
        tot += (int(c.sum()) ** 2 - int((c ** 2).sum())) // 2
    return tot


def run_category(ws_path: str, synth: str, n: int, k: int, deltas, caps) -> dict:
    from partminer.analysis import collect_part_data
    from partminer.evaluation import protocols as P
    from partminer.workspace import Workspace

    ws = Workspace.open(ws_path, check_tables=False)
    data = collect_part_data(ws, shape_ids=ws.shape_ids()[:n])
    gt = P.ground_truth_labels(ws, data, synth)[0]
    keep = np.flatnonzero((np.asarray(data.parent) >= 0) & (gt > 0))
    x = np.concatenate([np.asarray(data.features[g], np.float64)[keep] for g in ("lfd", "pca", "diameter", "area")], 1)
    shape, g = np.asarray(data.shape_index, np.int64)[keep], gt[keep]
    n_same = cross_shape_same_pairs(g, shape)
    nb, d2 = knn_other_shapes(x, shape, k)
    out = {"nodes": len(keep), "same_part_pairs": int(n_same), "k": k}
    rows = np.repeat(np.arange(len(keep)), nb.shape[1]).reshape(nb.shape)
    for delta in deltas:
        r, c = np.nonzero(d2 <= delta)
        p = np.unique(np.sort(np.stack([rows[r, c], nb[r, c]], 1), 1), axis=0)
        out[f"delta{delta:g}"] = pair_stats(p, g, n_same)
    for cap in caps:
        out[f"mnn{cap:g}"] = pair_stats(mutual_pairs(nb, d2, shape, cap), g, n_same)
    return out


def main(argv=None) -> int:
    sys.path.insert(0, str(HERE))
    from bench_analysis_sweep import categories

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", nargs="+", required=True)
    ap.add_argument("--categories", nargs="*", default=None)
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--k", type=int, default=40)
    ap.add_argument("--deltas", type=float, nargs="+", default=[0.1, 2.0, 4.0])
    ap.add_argument("--caps", type=float, nargs="+", default=[2.0, 4.0, 8.0, float("inf")])
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    from partminer import __version__
    from partminer.runinfo import atomic_write_json

    cats = categories(a.work)
    t0 = time.perf_counter()
    res = {}
    for c in a.categories or sorted(cats):
        res[c] = run_category(*cats[c], a.n, a.k, a.deltas, a.caps)
        print(c, json.dumps({r: (v["n"], round(v["precision"], 3)) for r, v in res[c].items()
                             if isinstance(v, dict)}), flush=True)
    out = {"command": " ".join(["benchmarks/bench_cross_pairs.py", *(argv or sys.argv[1:])]),
           "version": __version__, "n": a.n, "seconds": round(time.perf_counter() - t0, 1), "results": res}
    atomic_write_json(a.out, out)  # a killed run leaves the last whole file
    return 0


if __name__ == "__main__":
    sys.exit(main())
