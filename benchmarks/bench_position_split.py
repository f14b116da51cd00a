"""The position split on an analysis already fitted without it, for paired measurements.

The position split (``analysis/placement.py``, session 16) comes after the fit and depends only
on the final labels, the input tags and the nodes' centres of mass. So a workspace analysed
with ``position_split=None`` (or by a version before session 16) can be given the split
without fitting again, and the segmenter trained on both: the two label sets then differ only
by the split, not by the spread between fits. The split is decided as ``PartAnalyzer.fit``
decides it (on the nodes the EM saw: fragments of exploded parts and soups under the root left
out) and applied to every node by its centre of mass::

    python benchmarks/bench_position_split.py WS WS_SPLIT [--ratio 0.25] [--out split.json]

``WS_SPLIT`` is a copy of ``WS`` (shape files hard-linked, ``models/`` copied) whose analysis
has the twins. On synthetic workspaces the JSON also has the analysis's ground-truth scores
before and after (``ground_truth_evaluation``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np


def copy_workspace(src: Path, dst: Path) -> None:
    """``dst`` as a copy of ``src``: files hard-linked, except ``models/`` (written again)."""
    if dst.exists():
        raise SystemExit(f"{dst} exists; remove it first")
    shutil.copytree(src, dst, copy_function=os.link, ignore=shutil.ignore_patterns("models"))
    if (src / "models").is_dir():
        shutil.copytree(src / "models", dst / "models")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("workspace", type=Path)
    ap.add_argument("out_workspace", type=Path)
    ap.add_argument("--ratio", type=float, default=0.25)
    ap.add_argument("--out", type=Path, default=None, help="JSON of the splits and scores")
    a = ap.parse_args(argv)

    import io

    import pandas as pd

    from partminer.analysis import MODEL_NAME, collect_part_data, load_analysis
    from partminer.analysis.training import split_by_position
    from partminer.errors import PartminerError
    from partminer.runinfo import atomic_write_bytes
    from partminer.workspace import Workspace

    t0 = time.perf_counter()
    copy_workspace(a.workspace, a.out_workspace)
    ws = Workspace.open(a.out_workspace)
    model, frame = load_analysis(ws)
    if getattr(model, "position_splits_", None) is not None:
        raise SystemExit(f"{a.workspace}: the analysis already has a position split")
    data = collect_part_data(ws, tag_names=model.tag_names_)
    key = pd.MultiIndex.from_arrays([data.shape_id, data.node])
    by_node = frame.set_index(["shape_id", "node"])
    lab = by_node["label"].reindex(key).to_numpy()
    if np.isnan(lab.astype(float)).any():
        raise SystemExit(f"{a.workspace}: the stored labels do not cover the workspace's nodes")
    lab = lab.astype(np.int64)
    par, si, com = data.parent, data.shape_index, data.features["com"]
    frag = model._fragments(par, data.features)
    soup = model._tree_excluded(par)
    excl = frag | (soup if soup is not None else False)
    L = model.hierarchy_.n_labels
    before = model.hierarchy_
    model.position_split = a.ratio
    split_by_position(model, np.where(frag, -1, lab), data.tags, par, si, com, exclude=excl)
    h, stats = model.hierarchy_, model.position_splits_["stats"]
    new = model._with_twins(lab, com)
    result = {"workspace": str(a.workspace), "ratio": a.ratio, "n_labels_before": L,
              "splits": [{**s, "name": h.labels[s["label"]], "twin": h.labels[L + i],
                          "twin_parent": h.labels[int(h.parent[L + i])]} for i, s in enumerate(stats)],
              "command": " ".join(sys.argv)}
    try:  # synthetic: the analysis's ground-truth scores before and after
        from partminer.evaluation.protocols import ground_truth_evaluation, ground_truth_labels

        gt = ground_truth_labels(ws, data)
        keys = ("node_accuracy", "node_purity", "parent_recovery", "never_named_found")
        model.hierarchy_, model.labels_ = before, lab
        g0 = ground_truth_evaluation(ws, data, model, gt=gt)
        model.hierarchy_, model.labels_ = h, new
        g1 = ground_truth_evaluation(ws, data, model, gt=gt)
        result["ground_truth"] = {"before": {k: g0[k] for k in keys}, "after": {k: g1[k] for k in keys},
                                  "wrong_parents_before": sorted(g0["wrong_parents"]),
                                  "wrong_parents_after": sorted(g1["wrong_parents"])}
    except PartminerError as e:  # real data has no ground-truth sidecars
        result["ground_truth"] = f"none: {e}"
    model.hierarchy_ = h
    out = ws.model_dir(MODEL_NAME)
    model.save(out)
    h.save(out / "hierarchy.json")
    pos = by_node.index.get_indexer(key)  # the data's rows in the stored frame (all found above)
    frame = by_node.reset_index()
    frame.loc[pos, "label"] = new
    frame["label_name"] = np.asarray(h.labels, dtype=object)[frame["label"].to_numpy()].astype(str)
    buf = io.BytesIO()
    frame.to_parquet(buf, index=False)
    atomic_write_bytes(out / "labels.parquet", buf.getvalue())
    result["seconds"] = time.perf_counter() - t0
    text = json.dumps(result, indent=2, default=float)
    if a.out:
        a.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
