"""How often the pairs of Ed's set D join two nodes of one ground-truth part (synthetic data).

D (Eq. ``eq:Ed``) holds same-shape pairs that the paper assumes to be different parts. On
the first N shapes of each synthetic workspace (``bench_analysis.py``'s ``WORK/ws/<category>``,
repository in ``WORK/synth/<category>``) this counts, over all same-shape pairs of non-root
nodes and over the pairs of sibling leaves (two leaves with the same parent, the pairs that
``d_sibling_leaves=False`` keeps out of D), the share whose two nodes have the same
ground-truth label:

    python benchmarks/bench_d_pairs.py --work W1 W2 --n 500 --out benchmarks/results/d_pairs.json
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np


def same_label_pairs(labels) -> tuple[float, float]:
    """(pairs with equal label > 0, all pairs) among ``labels``."""
    labels = np.asarray(labels)
    c = np.bincount(labels[labels > 0]) if (labels > 0).any() else np.zeros(1)
    k = len(labels)
    return float((c * (c - 1) / 2).sum()), k * (k - 1) / 2.0


def count(ws_path, synth, n) -> dict:
    from partminer.analysis import collect_part_data
    from partminer.evaluation import protocols as P
    from partminer.workspace import Workspace

    ws = Workspace.open(ws_path, check_tables=False)
    data = collect_part_data(ws, shape_ids=ws.shape_ids()[:n])
    gl, _ = P.ground_truth_labels(ws, data, synth)
    par, si = data.parent, data.shape_index
    inner = np.zeros(len(par), bool)
    inner[par[par >= 0]] = True
    sib = np.zeros(2)
    every = np.zeros(2)
    leaves = np.flatnonzero((par >= 0) & ~inner)
    leaves = leaves[np.argsort(par[leaves], kind="stable")]
    for group in np.split(leaves, np.flatnonzero(np.diff(par[leaves])) + 1):
        sib += same_label_pairs(gl[group])
    nonroot = np.flatnonzero(par >= 0)
    nonroot = nonroot[np.argsort(si[nonroot], kind="stable")]
    for shape in np.split(nonroot, np.flatnonzero(np.diff(si[nonroot])) + 1):
        every += same_label_pairs(gl[shape])
    rest = every - sib
    return {"n_shapes": len(data.shape_ids), "n_nodes": len(data),
            "same_shape_pairs": int(every[1]), "same_shape_same_label": every[0] / every[1],
            "sibling_leaf_pairs": int(sib[1]), "sibling_leaf_same_label": sib[0] / sib[1],
            "sibling_leaf_share": sib[1] / every[1],
            "other_pairs_same_label": rest[0] / rest[1]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", nargs="+", required=True)
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    from bench_analysis_sweep import categories

    from partminer import __version__
    from partminer.runinfo import atomic_write_json

    res = {"command": " ".join(sys.argv), "version": __version__, "categories": {}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name, (ws, synth) in categories(a.work).items():
            r = count(ws, synth, a.n)
            res["categories"][name] = r
            print(name, {k: (round(v, 3) if isinstance(v, float) else v) for k, v in r.items()},
                  flush=True)
    atomic_write_json(a.out, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
