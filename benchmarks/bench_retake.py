"""Rules after the fit, compared on the same fits: fit once, dump, take the outputs again.

The outputs after the fit (naming, conditional tree, nest split, fold; ``training.take_hierarchy``)
depend only on M, m̄, the hard labels and the scene graphs, and the fragments' labels only on
their distances to the centres. So a variant of those rules can be scored on fits made once,
in seconds instead of a sweep's half hour, and without the spread between fits (session 14
measured right parents moving by up to 0.5 between restarts of one cell).

Step 1 fits every (category, seed) cell as ``bench_analysis_sweep.py`` does (first N shapes,
30% of the tagged parts held out by the seed, 4 epochs, the defaults) and pickles what the
rules need into ``DUMP/<category>_<seed>.pkl`` (resumable: a cell already there is skipped):

    python benchmarks/bench_retake.py dump --work W_A W_B --n 500 --seeds 0 1 2 --jobs 2 --dump D

Step 2 takes each dump's outputs again under each variant and scores them against the
synthetic ground truth (``ground_truth_evaluation``), writing means per category and overall:

    python benchmarks/bench_retake.py score --dump D [D2 ...] --out retake.json --variants '{
        "default": {}, "one_to_one": {"merge_tagged": false},
        "prior_0.06": {"_share_prior": 0.06}, "match_tree_nodes": {"_match_tree_nodes": true},
        "split_0.35": {"_profile_split": {"overlap": 0.35, "min_share": 0.35}}}'

Configurations fitted apart (``dump --config '{"fragment_min_overlap": null}'``) are compared
by ``compare``, every fit scored as it was fitted (session 19):

    python benchmarks/bench_retake.py compare --out cmp.json --configs '{
        "count": ["D_none", "D_none_f1001"], "overlap": ["D_new", "D_new_f1001"]}'

Restarts: ``dump --fit-seed K`` fits every cell with ``random_state`` K on the split of its
seed (one dump directory per K), and ``restarts`` scores unsupervised criteria of each fit
(:func:`fit_criteria`) against its right parents (session 18: none tells the better tree):

    for K in 0 1001 1002 1003 1004; do
        python benchmarks/bench_retake.py dump --work W --n 500 --seeds 0 --fit-seed $K --dump D_f$K
    done
    python benchmarks/bench_retake.py restarts --dumps D_f0 D_f1001 D_f1002 D_f1003 D_f1004 --out restarts.json

Fits scored already (the rows of sweeps, the fits of ``compare``, the cells of ``score``) are
pooled by ``pool``, each category counted once however many fits it has (session 23):

    python benchmarks/bench_retake.py pool --results sweep.json cmp.json --configs default clip2 --out pooled.json

A variant's keys are ``PartAnalyzer`` attributes set before the outputs are taken again, and
these experiments (not in the library):

* ``_share_prior``: the conditional tree's prior ``hierarchy.SHARE_PRIOR`` (parts per shape);
* ``_twin_p_value``: the position split's binomial threshold ``placement.TWIN_P_VALUE``
  (session 23);
* ``_sibling_threshold``, ``_sibling_tag_ratio``: the sibling split's
  ``siblings.SIBLING_THRESHOLD`` (``"pairs"``: the threshold that parts the most sibling
  pairs) and ``SIBLING_TAG_RATIO`` (session 24);
* ``_sibling_pairs``: ``siblings.SIBLING_PAIRS`` (``"extremes"``: one sibling pair per
  parent, its smallest and largest child of the label; session 25);
* ``_height_split``: a label split by which of two siblings sits lower (:func:`height_split`;
  options ``tau``, ``rate``, ``tag_test``; session 25, not adopted);
* ``_match_tree_nodes``: the evaluation matches learned to ground-truth labels on the nodes
  that the tree counts only (fragments and root soups left out of the matching);
* ``_profile_split``: split a label by what its nodes hold (session 14, not adopted): its inner
  nodes grouped by their most frequent child label; the largest group keeps the label; the
  groups whose children's label profile overlaps the keeper's by less than ``overlap``
  (``sum_v min``) split off when together they are at least ``min_share`` of the label's
  inner nodes and in at least ``min_shapes`` shapes; every inner node then takes the side
  whose profile it overlaps most, the smaller side a new label, and the tree is taken again. ``groups_only``: only
  labels whose inner nodes are at least half their nodes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pickle
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def dump_cell(ws_path: str, synth: str, n: int, epochs: int, seed: int, out: str,
              fit_seed: int | None = None, config: dict | None = None) -> str:
    import torch

    from partminer.analysis import collect_part_data
    from partminer.config import AnalysisConfig
    from partminer.evaluation import protocols as P
    from partminer.workspace import Workspace

    ws = Workspace.open(ws_path, check_tables=False)
    data = collect_part_data(ws, shape_ids=ws.shape_ids()[:n])
    _, held = P.holdout_split(data.tags, seed)
    tags = data.tags.copy()
    tags[held] = -1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = P._fit(data, tags, list(data.tag_names), AnalysisConfig(n_epochs=epochs, **(config or {})),
                       seed if fit_seed is None else fit_seed)
    gt = P.ground_truth_labels(ws, data, synth)
    g = P.ground_truth_evaluation(ws, data, model, gt=gt)
    rows = np.flatnonzero(model._fragments(data.parent, data.features))
    frag_dist = None
    if len(rows):
        fx = model._embed(data.features, rows)
        frag_dist = model._dist(fx, torch.from_numpy(np.asarray(model.cluster_centers_, np.float32)))[:, 1:]
    model.proba_ = model.init_proba_ = None  # not needed again; the dump stays small
    # the centres of mass (the position split's only feature), the areas (the fragments') and
    # the diameters (the sibling split's; since session 24)
    cell = {"model": model, "data": dataclasses.replace(
                data, features={k: data.features[k] for k in ("com", "area", "diameter")}),
            "tags": tags,
            "held": held, "gt": gt, "frag_dist": frag_dist,
            "parents": g["parent_recovery"], "node": g["node_accuracy"]}
    path = Path(out)
    tmp = path.with_suffix(".tmp")
    with open(tmp, "wb") as fh:
        pickle.dump(cell, fh)
    tmp.replace(path)  # atomic: a cell is either whole or absent
    return f"{path.name}: right parents {g['parent_recovery']:.3f}"


def child_profiles(lab, par, excl, n_labels):
    """(N, L) share of each node's children (fragments and soups left out) per label."""
    ok = np.flatnonzero((par >= 0) & ~excl & (lab >= 0))
    ok = ok[par[par[ok]] >= 0]  # children of non-root nodes
    counts = np.bincount(par[ok] * n_labels + lab[ok],
                         minlength=len(lab) * n_labels).reshape(len(lab), n_labels).astype(float)
    tot = counts.sum(1, keepdims=True)
    return np.divide(counts, tot, out=np.zeros_like(counts), where=tot > 0), tot[:, 0]


def profile_split(lab, par, si, n_labels, excl, overlap=0.5, min_share=0.2, min_shapes=3,
                  groups_only=False):
    """The ``_profile_split`` experiment: (new labels, list of (label, new label))."""
    R, cnt = child_profiles(lab, par, excl, n_labels)
    new, nxt, splits = lab.copy(), n_labels, []
    for v in range(1, n_labels):
        inner = np.flatnonzero((lab == v) & (cnt > 0) & ~excl)
        if len(inner) < 2 or (groups_only and len(inner) < 0.5 * ((lab == v) & ~excl).sum()):
            continue
        top = R[inner].argmax(1)
        groups = {a: inner[top == a] for a in np.unique(top)}
        prof = {a: R[g].mean(0) for a, g in groups.items()}
        keeper = max(groups, key=lambda a: len(groups[a]))
        rest = [a for a in groups if a != keeper and np.minimum(prof[a], prof[keeper]).sum() < overlap]
        if not rest:
            continue
        moved = np.concatenate([groups[a] for a in rest])
        if len(moved) < min_share * len(inner) or len(np.unique(si[moved])) < min_shapes:
            continue
        kept = np.concatenate([groups[a] for a in groups if a not in rest])
        # the larger side keeps the label, the other takes the new one
        big, small = (kept, moved) if len(kept) >= len(moved) else (moved, kept)
        sides = np.stack([R[big].mean(0), R[small].mean(0)])
        side = np.minimum(R[inner][:, None, :], sides[None]).sum(-1).argmax(1)
        new[inner[side == 1]] = nxt
        splits.append((v, nxt))
        nxt += 1
    return new, splits


def height_split(lab, height, tagged, par, n_labels, tau=0.02, rate=0.9, min_pairs=20,
                 min_share=0.1, tag_test=False, only_two=False, size=None, min_size_gap=0.0,
                 side_rule="tags"):
    """The ``_height_split`` experiment (session 25, not adopted): a label splits by which of
    two siblings sits lower. For every parent with two or more children of label ``v`` (``lab``,
    ``-1`` left out) its lowest and highest such child (``siblings.sibling_pairs`` with the
    heights as sizes) are *apart* when the highest's centre of mass is more than ``tau`` above
    the lowest's (the whole shape's frame). When at least ``min_pairs`` parents have two such
    children and at least ``rate`` of them are apart, the lowest children of the apart parents
    (or the highest, whichever has the lower tag rate) split off, if they are at least
    ``min_share`` of the label's nodes. ``tag_test``: only where the side split off is tagged at
    most 0.25 times as often as the rest and so few tags are unlikely by chance (binomial
    p < 1e-3, the position split's test). ``only_two``: only parents with exactly two children
    of the label count and split (three knobs in a row on a guitar body are one part at three
    heights). ``size`` (N,) log diameters and ``min_size_gap``: a lowest and highest child whose
    log diameters differ by at most ``min_size_gap`` are copies of one part, not apart.
    ``side_rule``: which side splits off, ``"tags"`` (the one with the lower tag rate, the lower
    children on a tie) or ``"far"`` (the one whose mean height lies farther from that of the
    label's other nodes, those neither lowest nor highest in an apart parent; ``"tags"`` when
    there are none). Returns ``[(label, (N,) bool side, "lower" or
    "upper"), ...]``."""
    from scipy.stats import binom

    from partminer.analysis.siblings import sibling_pairs

    out = []
    for v in range(1, int(n_labels)):
        lo, hi = sibling_pairs(lab, par, v, height)
        if only_two and len(lo):
            kids = np.bincount(par[(lab == v) & (par >= 0)], minlength=len(lab))
            two = kids[par[lo]] == 2
            lo, hi = lo[two], hi[two]
        if len(lo) < min_pairs:
            continue
        apart = height[hi] - height[lo] > tau
        if size is not None:
            apart &= np.abs(size[hi] - size[lo]) > min_size_gap
        if apart.mean() < rate:
            continue
        rows = np.flatnonzero(lab == v)
        low, top = np.zeros(len(lab), bool), np.zeros(len(lab), bool)
        low[lo[apart]], top[hi[apart]] = True, True
        rest = np.zeros(len(lab), bool)
        rest[rows] = True
        rest &= ~low & ~top
        if side_rule == "far" and rest.any():
            mid = height[rest].mean()
            pick_low = abs(height[low].mean() - mid) >= abs(height[top].mean() - mid)
        else:
            pick_low = tagged[low].mean() <= tagged[top].mean()
        side, kind = (low, "lower") if pick_low else (top, "upper")
        n_side, k_side = int(side.sum()), int(tagged[side].sum())
        n_rest, k_rest = len(rows) - n_side, int(tagged[rows].sum()) - k_side
        if n_side < min_share * len(rows):
            continue
        if tag_test and (k_rest == 0 or k_side / n_side > 0.25 * k_rest / n_rest
                         or binom.cdf(k_side, n_side, (k_side + k_rest) / len(rows)) >= 1e-3):
            continue
        out.append((v, side, kind))
    return out


def apply_height_split(m, cell, options: dict) -> None:
    """Take ``_height_split`` (:func:`height_split`) on a retaken model: the new labels, the
    fragments following their containers, and the tree taken again."""
    import partminer.analysis.hierarchy as H
    from partminer.analysis.nesting import label_tags
    from partminer.analysis.placement import tagged_nodes, with_new_names

    d = cell["data"]
    par, si = d.parent, d.shape_index
    height = np.asarray(d.features["com"], np.float64)[:, 1]  # the up axis (+Y)
    frag = m._fragments(par, d.features)
    excl = tree_excluded(m, par, d.features)
    lab = np.where(excl, -1, m.labels_)
    L = m.hierarchy_.n_labels
    names = list(m.hierarchy_.labels)
    lt = label_tags(names, m.tag_names_, m.nest_outer_)
    tagged = tagged_nodes(lab, cell["tags"], m.tag_names_, lt + [None] * (L - len(lt)))
    from partminer.analysis.siblings import feature_sizes

    opts = dict(options)
    if opts.get("min_size_gap"):
        opts["size"] = feature_sizes(d.features)
    splits = height_split(lab, height, tagged, par, L, **opts)
    if not splits:
        return
    new = m.labels_.copy()
    for i, (_, side, _) in enumerate(splits):
        new[side] = L + i
    fr = np.flatnonzero(frag & (par >= 0))
    follow = fr[(new[par[fr]] >= L) & (m.labels_[fr] == m.labels_[par[fr]])]
    new[follow] = new[par[follow]]
    tree = H.hierarchy_parent_conditional(
        H.conditional_statistics(np.where(excl, -1, new), par, si, L + len(splits)), m.root_weight)
    m.hierarchy_ = H.CanonicalHierarchy(
        with_new_names(names, [f"{names[v]}_{kind}" for v, _, kind in splits]), tree,
        np.concatenate([m.hierarchy_.cluster, np.full(len(splits), -1)]))
    m.labels_ = new


def tree_excluded(model, par, features=None) -> np.ndarray:
    """(N,) bool: the nodes the fit's tree does not count, its fragments and root soups."""
    soup = model._tree_excluded(par)
    return model._fragments(par, features) | (soup if soup is not None else False)


def retake(cell: dict, variant: dict):
    """The dumped model with its outputs taken again under ``variant``; returns the model and
    the ground-truth labels to score it against."""
    import partminer.analysis.hierarchy as H
    from partminer.analysis.fragments import fragment_proba
    from partminer.analysis.inputs import subset_shapes
    from partminer.analysis.siblings import log_size
    from partminer.analysis.training import take_hierarchy

    m, d = cell["model"], cell["data"]
    par, si = d.parent, d.shape_index
    for k, v in variant.items():
        if not k.startswith("_"):
            setattr(m, k, v)
    import partminer.analysis.placement as PL
    import partminer.analysis.siblings as SB

    old_prior, old_p = H.SHARE_PRIOR, PL.TWIN_P_VALUE
    old_thr, old_ratio, old_pairs = SB.SIBLING_THRESHOLD, SB.SIBLING_TAG_RATIO, SB.SIBLING_PAIRS
    H.SHARE_PRIOR = float(variant.get("_share_prior", old_prior))
    PL.TWIN_P_VALUE = float(variant.get("_twin_p_value", old_p))
    SB.SIBLING_THRESHOLD = variant.get("_sibling_threshold", old_thr)
    SB.SIBLING_TAG_RATIO = variant.get("_sibling_tag_ratio", old_ratio)
    SB.SIBLING_PAIRS = variant.get("_sibling_pairs", old_pairs)
    try:
        frag = m._fragments(par, d.features)
        keep = np.flatnonzero(~frag)
        _, si_k, par_k, tg_k = subset_shapes({}, si, par, cell["tags"], keep)
        lc = cell["labels_cluster"].copy()
        m.labels_cluster_ = lc[keep]
        com = d.features.get("com")  # absent in dumps before session 16: no position split
        # absent in dumps before session 24 unless score's --work filled it in: no sibling split
        size = None if "diameter" not in d.features else log_size(d.features["diameter"])
        take_hierarchy(m, tg_k, par_k, si_k, None if com is None else com[keep],
                       None if size is None else size[keep])  # as fit does
        if frag.any():  # the fragments' labels from their containers, as fit does
            rows = np.flatnonzero(frag)
            container = np.where(par[par[rows]] >= 0, lc[par[rows]], -1)
            lc[rows] = fragment_proba(cell["frag_dist"], container, m.cluster_to_label_,
                                      m.hierarchy_, m.lambda_c).argmax(1)
        m.labels_cluster_ = lc
        m.labels_ = m._node_labels(lc, par, frag, com, size)
        excl = tree_excluded(m, par, d.features)
        if "_profile_split" in variant:
            L = m.hierarchy_.n_labels
            new, splits = profile_split(m.labels_, par, si, L, excl, **variant["_profile_split"])
            if splits:
                tree = H.hierarchy_parent_conditional(
                    H.conditional_statistics(np.where(excl, -1, new), par, si, L + len(splits)),
                    m.root_weight)
                names = list(m.hierarchy_.labels) + [f"{m.hierarchy_.labels[v]}_split" for v, _ in splits]
                m.hierarchy_ = H.CanonicalHierarchy(
                    names, tree, np.concatenate([m.hierarchy_.cluster, np.full(len(splits), -1)]))
                m.labels_ = new
        if "_height_split" in variant:
            apply_height_split(m, cell, variant["_height_split"])
    finally:
        H.SHARE_PRIOR, PL.TWIN_P_VALUE = old_prior, old_p
        SB.SIBLING_THRESHOLD, SB.SIBLING_TAG_RATIO, SB.SIBLING_PAIRS = old_thr, old_ratio, old_pairs
    gt_label, gt_h = cell["gt"]
    if variant.get("_match_tree_nodes"):
        gt_label = np.where(excl, 0, gt_label)
    return m, (gt_label, gt_h)


def load(path: Path) -> dict:
    with open(path, "rb") as fh:
        cell = pickle.load(fh)
    cell["labels_cluster"] = cell["model"].labels_cluster_.copy()
    return cell


def dump_cells(dump: Path, workspaces: dict | None = None):
    """``(category, seed, cell)`` of every cell of a dump directory, loaded one at a time.
    ``workspaces`` ({category: (workspace, synthetic repository)}): the diameters of dumps
    made before session 24, which lack them, are read from the category's workspace."""
    for path in sorted(Path(dump).glob("*.pkl")):
        cat, seed = path.stem.rsplit("_", 1)
        cell = load(path)
        if workspaces and "diameter" not in cell["data"].features and cat in workspaces:
            add_diameters(cell, workspaces[cat][0])
        yield cat, int(seed), cell


_DIAMETERS: dict = {}


def add_diameters(cell: dict, ws_path) -> None:
    """Put the ``diameter`` group of the cell's nodes, read from the workspace (the first
    shapes, as many as the cell has), into ``cell["data"].features``."""
    from partminer.analysis import collect_part_data
    from partminer.workspace import Workspace

    d = cell["data"]
    n = len(np.unique(d.shape_index))
    key = (str(ws_path), n)
    if key not in _DIAMETERS:
        ws = Workspace.open(ws_path, check_tables=False)
        full = collect_part_data(ws, shape_ids=ws.shape_ids()[:n])
        _DIAMETERS.clear()
        _DIAMETERS[key] = (full.parent, np.asarray(full.features["diameter"]))
    par, diam = _DIAMETERS[key]
    if len(par) != len(d.parent) or not np.array_equal(par, d.parent):
        raise ValueError(f"{ws_path}: its first {n} shapes are not the dumped cell's nodes")
    cell["data"] = dataclasses.replace(d, features={**d.features, "diameter": diam})


def scored(cell: dict, variant: dict):
    """:func:`retake` of ``cell`` under ``variant``, and its ``ground_truth_evaluation``."""
    from partminer.evaluation import protocols as P

    m, gt = retake(cell, variant)
    return m, P.ground_truth_evaluation(None, cell["data"], m, gt=gt)


def gt_measures(g: dict) -> dict:
    """The measures of :data:`KEYS` from a ``ground_truth_evaluation`` result."""
    return {"parents": g["parent_recovery"], "node": g["node_accuracy"],
            "purity": g["node_purity"], "never_named": g["never_named_found"]}


def score(dumps, variants: dict, workspaces: dict | None = None) -> dict:
    """Every cell of the dump directories ``dumps`` (one path or several) taken again under
    each variant and scored; a category's means are over all its cells (keyed by seed, or by
    ``<dump>/<seed>`` with several dumps), the overall means over the categories."""
    from partminer.evaluation import protocols as P

    dumps = [Path(dumps)] if isinstance(dumps, (str, Path)) else [Path(p) for p in dumps]
    out = {}
    for name, variant in variants.items():
        per = {}
        for dump in dumps:
            for cat, seed, cell in dump_cells(dump, workspaces):
                m, g = scored(cell, variant)
                d, held = cell["data"], cell["held"]
                key = seed if len(dumps) == 1 else f"{dump.name}/{seed}"
                per.setdefault(cat, {})[key] = {
                    **gt_measures(g),
                    # the fitted labeling's own tag accuracy on the held-out parts (ours_label)
                    "labeling": float((P._model_tags(m, list(d.tag_names))[held] == d.tags[held]).mean()),
                    "fit_parents": cell["parents"], "n_labels": int(m.hierarchy_.n_labels)}
        keys = ("parents", "node", "purity", "never_named", "labeling")
        cats = {c: {k: float(np.mean([r[k] for r in v.values()])) for k in keys}
                for c, v in sorted(per.items())}
        out[name] = {"variant": variant, "cells": per, "categories": cats,
                     "mean": {k: float(np.mean([c[k] for c in cats.values()])) for k in keys}}
        mean = out[name]["mean"]
        print(f"{name}: right parents {mean['parents']:.4f}, node accuracy {mean['node']:.4f}, "
              f"purity {mean['purity']:.4f}, never-named {mean['never_named']:.4f}, labeling "
              f"{mean['labeling']:.4f}  " + " ".join(f"{c} {v['parents']:.3f}" for c, v in cats.items()),
              flush=True)
    return out


def fit_criteria(cell: dict) -> dict:
    """Unsupervised scores of one dumped fit, for choosing among restarts (session 18): how
    well the fit's labels follow its own tree, and how well they reproduce the tags it saw.

    * ``agree_all``: the share of the non-root nodes the tree counts (fragments and soups left
      out) whose scene-graph parent carries the label that the canonical tree gives as their
      label's parent (the root for a node under a root);
    * ``agree_inner``: the same, over the nodes whose parent is not a root;
    * ``agree_label``: ``agree_all`` per label, averaged over the labels;
    * ``tag_agree``: the share of the fit's own input tags that its labeling reproduces.
    """
    from partminer.evaluation import protocols as P

    m, d = cell["model"], cell["data"]
    par = d.parent
    lab = np.where(par < 0, 0, np.asarray(m.labels_))
    tree = m.hierarchy_.parent
    excl = tree_excluded(m, par, getattr(d, "features", None))
    ok = (par >= 0) & ~excl & (lab >= 0)
    agree = lab[np.maximum(par, 0)] == tree[np.maximum(lab, 0)]
    inner = ok & (par[np.maximum(par, 0)] >= 0)
    L = m.hierarchy_.n_labels
    n = np.bincount(lab[ok], minlength=L)
    hit = np.bincount(lab[ok], weights=agree[ok], minlength=L)
    has = n > 0
    has[0] = False
    tags = cell["tags"]
    seen = tags >= 0
    pred = P._model_tags(m, list(d.tag_names))
    return {"agree_all": float(agree[ok].mean()), "agree_inner": float(agree[inner].mean()),
            "agree_label": float((hit[has] / n[has]).mean()),
            "tag_agree": float((pred[seen] == tags[seen]).mean())}


CRITERIA = ("agree_all", "agree_inner", "agree_label", "tag_agree")
KEYS = ("parents", "node", "purity", "never_named")


def compare_summary(rows: list[dict]) -> dict:
    """Per configuration: the mean of each measure over the fits of a category, then over the
    categories (each category counts once, however many fits it has), and the number of fits.
    ``rows``: one dict per fit with ``config``, ``category`` and the measures of :data:`KEYS`."""
    out = {}
    for name in dict.fromkeys(r["config"] for r in rows):
        per = {}
        for r in rows:
            if r["config"] == name:
                per.setdefault(r["category"], []).append(r)
        cats = {c: {"fits": len(v), **{k: float(np.mean([r[k] for r in v])) for k in KEYS}}
                for c, v in sorted(per.items())}
        out[name] = {"categories": cats,
                     "mean": {k: float(np.mean([c[k] for c in cats.values()])) for k in KEYS}}
    return out


def print_summary(summary: dict) -> dict:
    """One line per configuration of a :func:`compare_summary` (means, then right parents and
    fits per category); returns ``summary``."""
    for name, e in summary.items():
        mean = e["mean"]
        print(f"{name}: right parents {mean['parents']:.4f}, node accuracy {mean['node']:.4f}, "
              f"purity {mean['purity']:.4f}, never-named {mean['never_named']:.4f}  "
              + " ".join(f"{c} {v['parents']:.3f} ({v['fits']})" for c, v in e["categories"].items()), flush=True)
    return summary


def compare(configs: dict) -> dict:
    """Fits made under different configurations (``dump --config``), each scored as it was
    fitted: ``configs`` maps a configuration's name to its dump directories (e.g. one per
    ``--fit-seed``); every cell of every directory is one fit."""
    rows = []
    for name, dumps in configs.items():
        for dump in dumps:
            for cat, seed, cell in dump_cells(dump):
                rows.append({"config": name, "category": cat, "seed": seed, "dump": Path(dump).name,
                             **gt_measures(scored(cell, {})[1])})
    return {"fits": rows, "summary": print_summary(compare_summary(rows))}


def pool_fits(results: list[Path], configs: list[str] | None = None) -> dict:
    """Fits already scored, pooled: the rows of ``bench_analysis_sweep.py`` outputs (``rows``),
    of ``compare`` outputs (``fits``) and the cells of ``score`` outputs (``variants``, a
    variant's name as the configuration; session 25), one per fit, kept by configuration name
    (only those in ``configs`` when given) and summarised by :func:`compare_summary`, so that
    a sweep's cells and the restarts of split 0 count together, each category once (session
    23)."""
    rows = []
    for path in results:
        data = json.loads(Path(path).read_text())
        scored_cells = [{"config": name, "category": cat, "seed": seed, **r}
                        for name, v in data.get("variants", {}).items()
                        for cat, cells in v["cells"].items() for seed, r in cells.items()]
        for r in data.get("rows", data.get("fits", scored_cells)):
            if configs and r["config"] not in configs:
                continue
            rows.append({"config": r["config"], "category": r["category"], "seed": r["seed"],
                         "source": Path(path).name, **{k: r[k] for k in KEYS}})
    return {"fits": rows, "summary": print_summary(compare_summary(rows))}


def restarts(dumps: list[Path]) -> dict:
    """Each criterion of :func:`fit_criteria` against the fits' right parents, over the
    restarts of a cell (one dump directory per ``--fit-seed``): Spearman's rho per category,
    and the right parents of the fit each criterion would keep against the mean over fits."""
    from scipy.stats import spearmanr

    rows = []
    for dump in dumps:
        for cat, seed, cell in dump_cells(dump):
            rows.append({"category": cat, "seed": seed, "dump": dump.name,
                         "parents": cell["parents"], "node": cell["node"], **fit_criteria(cell)})
    out = {"fits": rows, "criteria": {}}
    groups = {}
    for r in rows:
        groups.setdefault((r["category"], r["seed"]), []).append(r)
    for k in CRITERIA:
        per = {}
        for (cat, seed), rr in sorted(groups.items()):
            if len(rr) < 3:
                continue
            with warnings.catch_warnings():  # a category whose fits all score alike: nan
                warnings.simplefilter("ignore")
                rho = spearmanr([r[k] for r in rr], [r["parents"] for r in rr]).statistic
            per[f"{cat}_{seed}"] = {"rho": None if np.isnan(rho) else float(rho),
                                    "kept": max(rr, key=lambda r: r[k])["parents"],
                                    "mean": float(np.mean([r["parents"] for r in rr]))}
        out["criteria"][k] = {"cells": per,
                              "kept": float(np.mean([v["kept"] for v in per.values()])),
                              "mean": float(np.mean([v["mean"] for v in per.values()]))}
        print(f"{k}: right parents of the fit it keeps {out['criteria'][k]['kept']:.3f}, mean over "
              f"fits {out['criteria'][k]['mean']:.3f}; rho " + " ".join(
                  f"{c} {'nan' if v['rho'] is None else format(v['rho'], '+.2f')}" for c, v in per.items()),
              flush=True)
    return out


def add_cell_arguments(d) -> None:
    """The options of a ``dump`` step that fits (category, seed) cells of the sweeps'
    workspaces (shared with ``bench_nmi.py``)."""
    d.add_argument("--work", nargs="+", required=True, help="bench_analysis.py work directories")
    d.add_argument("--categories", nargs="*", default=None)
    d.add_argument("--n", type=int, default=500)
    d.add_argument("--epochs", type=int, default=4)
    d.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    d.add_argument("--jobs", type=int, default=1)


def cell_workspaces(a) -> dict:
    """``{category: (workspace, synthetic repository)}`` of the parsed ``--work`` and
    ``--categories``."""
    sys.path.insert(0, str(HERE))
    from bench_analysis_sweep import categories

    cats = categories(a.work)
    return {c: cats[c] for c in a.categories} if a.categories else cats


def run_cells(submit, todo, jobs: int) -> None:
    """Run ``submit(pool, category, seed)`` for every (category, seed) of ``todo`` in a pool of
    ``jobs`` processes, printing each cell's result as it ends; a failed cell is reported and
    the others go on."""
    with ProcessPoolExecutor(max_workers=max(1, jobs)) as pool:
        futs = {submit(pool, c, s): (c, s) for c, s in todo}
        for i, fut in enumerate(as_completed(futs), 1):
            c, s = futs[fut]
            try:
                print(f"[{i}/{len(todo)}] {fut.result()}", flush=True)
            except Exception as e:  # one failed cell must not lose the others
                print(f"[{i}/{len(todo)}] {c} seed {s}: FAILED {type(e).__name__}: {e}", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="step", required=True)
    d = sub.add_parser("dump", help="fit every cell once and pickle it")
    add_cell_arguments(d)
    d.add_argument("--fit-seed", type=int, default=None,
                   help="the fits' random_state (restarts of one split); default: the split's seed")
    d.add_argument("--config", default="{}", help="JSON of AnalysisConfig fields for the fits (default: the defaults)")
    d.add_argument("--dump", type=Path, required=True)
    s = sub.add_parser("score", help="take every dump's outputs again under each variant")
    s.add_argument("--dump", type=Path, nargs="+", required=True,
                   help="dump directories (several: their cells pooled per category)")
    s.add_argument("--work", nargs="+", default=None,
                   help="bench_analysis.py work directories: the diameters of dumps made before "
                        "session 24 (the sibling split's feature) are read from their workspaces")
    s.add_argument("--variants", default='{"default": {}}', help="JSON {name: {attribute: value}}")
    s.add_argument("--out", type=Path, required=True)
    r = sub.add_parser("restarts", help="unsupervised criteria against right parents over restarts")
    r.add_argument("--dumps", type=Path, nargs="+", required=True,
                   help="dump directories of the same cells, one per --fit-seed")
    r.add_argument("--out", type=Path, required=True)
    c = sub.add_parser("compare", help="fits of different configurations, each as fitted")
    c.add_argument("--configs", required=True,
                   help='JSON {name: [dump directories]}, e.g. {"before": ["D_old"], "after": ["D_new"]}')
    c.add_argument("--out", type=Path, required=True)
    q = sub.add_parser("pool", help="scored fits of sweeps and compares, pooled per configuration")
    q.add_argument("--results", type=Path, nargs="+", required=True,
                   help="bench_analysis_sweep.py and bench_retake.py compare outputs (JSON)")
    q.add_argument("--configs", nargs="+", default=None, help="the configurations kept (default: all)")
    q.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    if a.step == "dump":
        cats = cell_workspaces(a)
        a.dump.mkdir(parents=True, exist_ok=True)
        todo = [(c, s) for s in a.seeds for c in cats if not (a.dump / f"{c}_{s}.pkl").is_file()]
        print(f"{len(todo)} cells to fit", flush=True)
        config = json.loads(a.config)
        run_cells(lambda pool, c, s: pool.submit(dump_cell, *cats[c], a.n, a.epochs, s,
                                                 str(a.dump / f"{c}_{s}.pkl"), a.fit_seed, config),
                  todo, a.jobs)
        return 0
    from partminer import __version__
    from partminer.runinfo import atomic_write_json

    t0 = time.perf_counter()
    if a.step == "restarts":
        res = restarts(a.dumps)
    elif a.step == "compare":
        res = compare(json.loads(a.configs))
    elif a.step == "pool":
        res = pool_fits(a.results, a.configs)
    else:
        ws = None
        if a.work:
            a.categories = None
            ws = cell_workspaces(a)
        res = {"variants": score(a.dump, json.loads(a.variants), ws)}
    atomic_write_json(a.out, {"command": " ".join(["benchmarks/bench_retake.py", *sys.argv[1:]]),
                              "version": __version__, "seconds": time.perf_counter() - t0, **res})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
