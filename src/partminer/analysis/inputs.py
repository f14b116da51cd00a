"""Array-level inputs of the part-based analysis: validation (:func:`check_part_inputs`), subsets
of whole shapes, and the per-column statistics of the input scaling."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..errors import ValidationError


def check_part_inputs(features, shape_index, parent, tags=None, where: str = "part data"):
    """Validate the array-level inputs of :class:`PartAnalyzer`.

    Parameters
    ----------
    features : mapping str -> (N, d) float
        Per-node feature groups (``lfd``, ``pca``, ``com``, ``diameter``, ``area``; App. A).
    shape_index : (N,) int
        Shape of every node.
    parent : (N,) int
        Global index of the parent node, ``-1`` for the root of each shape.
    tags : (N,) int, optional
        Tag index of every node, ``-1`` untagged.

    Returns
    -------
    feats : dict str -> (N, d) float32
    shape_index, parent, tags : (N,) int64
    depth : (N,) int64
        Tree depth of every node (0 for roots).
    """
    if not isinstance(features, Mapping) or not features:
        raise ValidationError(where, ["features must be a non-empty mapping group -> (N, d) array"])
    problems: list[str] = []
    feats: dict[str, np.ndarray] = {}
    n = None
    for k, v in features.items():
        a = np.asarray(v, dtype=np.float32)
        if a.ndim == 1:
            a = a[:, None]
        if a.ndim != 2:
            problems.append(f"feature group {k!r} has shape {a.shape}, expected (N, d)")
            continue
        if n is None:
            n = a.shape[0]
        elif a.shape[0] != n:
            problems.append(f"feature group {k!r} has {a.shape[0]} rows, expected {n}")
        if not np.isfinite(a).all():
            bad = np.flatnonzero(~np.isfinite(a).all(1))[:5].tolist()
            problems.append(f"feature group {k!r} has NaN/inf values (nodes {bad} ...)")
        feats[str(k)] = np.ascontiguousarray(a)
    if problems:
        raise ValidationError(where, problems)
    assert n is not None
    si = np.asarray(shape_index, dtype=np.int64).reshape(-1)
    par = np.asarray(parent, dtype=np.int64).reshape(-1)
    tg = np.full(n, -1, np.int64) if tags is None else np.asarray(tags, dtype=np.int64).reshape(-1)
    for name, a in (("shape_index", si), ("parent", par), ("tags", tg)):
        if len(a) != n:
            problems.append(f"{name} has {len(a)} entries for {n} nodes")
    if problems:
        raise ValidationError(where, problems)
    if n == 0:
        raise ValidationError(where, ["no nodes"])
    if ((par < -1) | (par >= n)).any():
        problems.append("parent indices out of range")
    if (tg < -1).any():
        problems.append("tags must be >= -1")
    if problems:
        raise ValidationError(where, problems)
    roots = par < 0
    nonroot = ~roots
    if (si[par[nonroot]] != si[nonroot]).any():
        i = int(np.flatnonzero(nonroot)[si[par[nonroot]] != si[nonroot]][0])
        problems.append(f"node {i} (shape {si[i]}) has its parent in another shape")
    u, cnt = np.unique(si[roots], return_counts=True)
    if (cnt != 1).any():
        problems.append(f"shapes {u[cnt != 1][:5].tolist()} have several roots")
    missing = np.setdiff1d(np.unique(si), u)
    if len(missing):
        problems.append(f"shapes {missing[:5].tolist()} have no root (parent == -1)")
    if (tg[roots] >= 0).any():
        problems.append("root nodes carry the fixed root label and must be untagged (-1)")
    if problems:
        raise ValidationError(where, problems)
    depth = np.full(n, -1, np.int64)
    depth[roots] = 0
    frontier = roots
    d = 0
    while frontier.any():
        d += 1
        nxt = nonroot & frontier[np.where(nonroot, par, 0)]
        nxt &= depth < 0
        depth[nxt] = d
        frontier = nxt
    if (depth < 0).any():
        i = int(np.flatnonzero(depth < 0)[0])
        raise ValidationError(where, [f"node {i} does not reach a root (cycle in the parent array)"])
    return feats, si, par, tg, depth


def subset_shapes(feats, si, par, tg, idx):
    """Rows ``idx`` (whole shapes) with parents re-indexed."""
    pos = np.full(len(si), -1, np.int64)
    pos[idx] = np.arange(len(idx))
    p = par[idx]
    p = np.where(p >= 0, pos[np.maximum(p, 0)], -1)
    return {k: v[idx] for k, v in feats.items()}, si[idx], p, tg[idx]


def column_mean_std(a, chunk: int = 16384):
    """Per-column mean and (population) standard deviation of ``a`` (n, d) in float64, two
    passes over row chunks: no float64 copy of the whole array (1.5 GB for 200,000 LFDs)."""
    n = len(a)
    mu = np.zeros(a.shape[1])
    for s in range(0, n, chunk):
        mu += a[s:s + chunk].sum(0, dtype=np.float64)
    mu /= max(n, 1)
    ss = np.zeros(a.shape[1])
    for s in range(0, n, chunk):
        ss += ((a[s:s + chunk].astype(np.float64) - mu) ** 2).sum(0)
    return mu, np.sqrt(ss / max(n, 1))
