"""Saving and loading a fitted :class:`~partminer.analysis.em.PartAnalyzer`: ``model.json``
(configuration, version, category, hierarchy, tag map, history) and ``weights.pt`` (the
embedding's state dict, the centres, M, M̄ and the input scaling), both written atomically."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from .. import __version__
from ..errors import WorkspaceError
from ..runinfo import atomic_torch_save, atomic_write_json
from .hierarchy import CanonicalHierarchy
from .training import new_embedding


def _splits_json(record):
    """The record of a split (``position_splits_``, ``sibling_splits_``, ``height_splits_``)
    as JSON: its arrays as lists, its ``stats`` as they are (None stays None)."""
    if record is None:
        return None
    return {k: (v if k == "stats" else np.asarray(v).tolist()) for k, v in record.items()}


def save_analyzer(model, folder: str | Path) -> Path:
    """Write ``model.json`` (config, version, category, hierarchy, tag map, history) and
    ``weights.pt`` (state dicts) into ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    params = model.get_params()
    meta = {
        "model": "PartAnalyzer",
        "version": __version__,
        "config": params,
        "category": model.category_,
        "n_clusters": model.n_clusters_,
        "feature_groups": model.feature_groups_,
        "feature_dims": model.feature_dims_,
        "tag_names": model.tag_names_,
        "tag_map": {str(k): v for k, v in model.tag_map_.items()},
        "cluster_to_label": model.cluster_to_label_.tolist(),
        "nest_outer": (None if getattr(model, "nest_outer_", None) is None
                       else np.asarray(model.nest_outer_).tolist()),
        "folded_labels": dict(getattr(model, "folded_labels_", {}) or {}),
        "position_splits": _splits_json(getattr(model, "position_splits_", None)),
        "sibling_splits": _splits_json(getattr(model, "sibling_splits_", None)),
        "height_splits": _splits_json(getattr(model, "height_splits_", None)),
        "hierarchy": model.hierarchy_.to_dict(),
        "converged": bool(model.converged_),
        "history": model.history_,
    }
    atomic_torch_save(folder / "weights.pt", {
        "embedding": model.embedding_.state_dict(),
        "cluster_centers": torch.from_numpy(np.asarray(model.cluster_centers_, np.float32)),
        "M": torch.from_numpy(np.asarray(model.M_, np.float64)),
        "m_bar": torch.from_numpy(np.asarray(model.m_bar_, np.float64)),
        **{f"input_mean.{k}": torch.from_numpy(v) for k, v in model.input_mean_.items()},
        **{f"input_scale.{k}": torch.from_numpy(v) for k, v in model.input_scale_.items()},
    })
    atomic_write_json(folder / "model.json", meta)
    return folder


def load_analyzer(cls, folder: str | Path):
    """A ``cls`` (PartAnalyzer) loaded from a folder written by :func:`save_analyzer` (weights
    with ``weights_only=True``)."""
    folder = Path(folder)
    mj, wp = folder / "model.json", folder / "weights.pt"
    for p in (mj, wp):
        if not p.is_file():
            raise WorkspaceError(f"{p}: missing (not a saved PartAnalyzer folder)")
    try:
        meta = json.loads(mj.read_text())
    except json.JSONDecodeError as e:
        raise WorkspaceError(f"{mj}: corrupt JSON ({e})") from None
    if meta.get("model") != "PartAnalyzer":
        raise WorkspaceError(f"{mj}: not a PartAnalyzer model (model={meta.get('model')!r})")
    config = dict(meta["config"])
    # models saved before session 13 counted the soups under the root in the tree
    config.setdefault("root_soup", "keep")
    # and before session 18 merged a tag's clusters whatever their tag rates
    config.setdefault("merge_min_rate", None)
    # and before session 23 matched a tag to any cluster holding one of its tags
    config.setdefault("match_min_share", None)
    # and before session 19 took every node with enough leaf children for an exploded part
    config.setdefault("fragment_min_overlap", None)
    # and before session 24 kept two parts of one parent together whatever their sizes
    config.setdefault("sibling_split", None)
    # and before session 25 whatever their heights
    config.setdefault("height_split", None)
    model = cls(**config)
    w = torch.load(wp, map_location="cpu", weights_only=True)
    model.feature_groups_ = list(meta["feature_groups"])
    model.feature_dims_ = {k: int(v) for k, v in meta["feature_dims"].items()}
    model.embedding_ = new_embedding(model)
    model.embedding_.load_state_dict(w["embedding"])
    model.embedding_.eval()
    model.cluster_centers_ = w["cluster_centers"].numpy()
    model.M_ = w["M"].numpy()
    model.m_bar_ = w["m_bar"].numpy()
    model.input_mean_ = {k: w[f"input_mean.{k}"].numpy() for k in model.feature_groups_
                         if f"input_mean.{k}" in w}
    model.input_scale_ = {k: w[f"input_scale.{k}"].numpy() for k in model.feature_groups_
                          if f"input_scale.{k}" in w}
    model.n_clusters_ = int(meta["n_clusters"])
    model.category_ = meta.get("category")
    model.tag_names_ = list(meta["tag_names"])
    model.tag_map_ = {int(k): v for k, v in meta["tag_map"].items()}
    model.cluster_to_label_ = np.asarray(meta["cluster_to_label"], np.int64)
    model.hierarchy_ = CanonicalHierarchy.from_dict(meta["hierarchy"])
    outer = meta.get("nest_outer")  # absent in models saved before session 12
    model.nest_outer_ = None if outer is None else np.asarray(outer, np.int64)
    model.folded_labels_ = dict(meta.get("folded_labels", {}))  # absent before session 13
    ps = meta.get("position_splits")  # absent before session 16
    model.position_splits_ = None if ps is None else {
        "split": np.asarray(ps["split"], np.int64),
        "centres": np.asarray(ps["centres"], np.float64).reshape(-1, 2, 3),
        "stats": list(ps.get("stats", []))}
    ss = meta.get("sibling_splits")  # absent before session 24
    model.sibling_splits_ = None if ss is None else {
        "split": np.asarray(ss["split"], np.int64),
        "threshold": np.asarray(ss["threshold"], np.float64),
        "large": np.asarray(ss["large"], bool),
        "stats": list(ss.get("stats", []))}
    hs = meta.get("height_splits")  # absent before session 25
    model.height_splits_ = None if hs is None else {
        "split": np.asarray(hs["split"], np.int64),
        "lower": np.asarray(hs["lower"], bool),
        "tau": float(hs["tau"]),
        "stats": list(hs.get("stats", []))}
    model.converged_ = bool(meta.get("converged", False))
    model.history_ = list(meta.get("history", []))
    return model
