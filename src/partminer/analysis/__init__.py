"""partminer.analysis: the part-based analysis of Sec. 4 over a workspace.

:func:`collect_part_data` turns a workspace's nodes table (tags) and cached part features into
the arrays :class:`~partminer.analysis.em.PartAnalyzer` takes; :func:`run_analysis` fits it and
writes ``WS/models/analysis/``:

``model.json``, ``weights.pt``
    the fitted PartAnalyzer (:meth:`PartAnalyzer.save`)
``hierarchy.json``
    the :class:`~partminer.analysis.hierarchy.CanonicalHierarchy`
``labels.parquet``
    one row per node: ``shape_id, node, label`` (index in the hierarchy), ``label_name``,
    ``confidence`` (the argmax probability; 1 for roots)
``run_analysis.json``
    config, version, seed, timings (:func:`partminer.runinfo.write_run_record`)
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable

import numpy as np

logger = logging.getLogger(__name__)

MODEL_NAME = "analysis"


@dataclass
class PartData:
    """The array-level input of the analysis, one row per node of every shape.

    Attributes
    ----------
    features : dict str -> (N, d) float32
    shape_index : (N,) int
        Position of the node's shape in ``shape_ids``.
    parent : (N,) int
        Global parent index (-1 for roots).
    tags : (N,) int
        Input tag index into ``tag_names`` (-1 untagged; roots always -1).
    node : (N,) int
        Node index within its shape.
    shape_ids : list of str
    tag_names : list of str
    whole_nodes : (K, 2) int, optional
        ``(shape index, node)`` of the nodes left out as the whole object (see
        :func:`collect_part_data`, ``whole_as_root``); they carry the root label.
    """

    features: dict
    shape_index: np.ndarray
    parent: np.ndarray
    tags: np.ndarray
    node: np.ndarray
    shape_ids: list
    tag_names: list
    whole_nodes: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.parent)

    @property
    def shape_id(self) -> np.ndarray:
        return np.asarray(self.shape_ids, dtype=object)[self.shape_index]

    def with_tags(self, tags: np.ndarray) -> PartData:
        return PartData(self.features, self.shape_index, self.parent, np.asarray(tags, np.int64),
                        self.node, self.shape_ids, self.tag_names, self.whole_nodes)


def collect_part_data(workspace, shape_ids=None, tag_names=None,
                      whole_as_root: bool = True) -> PartData:
    """Read the nodes table (``tag`` column) and the cached ``part_features`` of a workspace.

    Parameters
    ----------
    workspace : Workspace or path
    shape_ids : list of str, optional
        Default: every shape.
    tag_names : list of str, optional
        Tag vocabulary (default: the workspace's TagDictionary order, else the sorted tags that
        occur).
    whole_as_root : bool
        Beyond the paper (default True since session 9; False keeps every node, as the paper
        does): a non-root node whose subtree holds every face of its shape (a wrapper such as
        ``RootNode`` or ``Sketchfab_model > root``, or the object's own node under a file
        root; 41% of synthetic cars and 79% of tables have one) is taken as the whole object,
        as the root is: left out of the arrays, its children hung from the root, the root
        label in the outputs (``PartData.whole_nodes``). Kept, such nodes form a cluster of
        their own that the canonical tree makes the parent of every part. Nine synthetic
        categories, 500 shapes, three seeds: right parents 0.245 -> 0.387, node accuracy
        0.419 -> 0.420 (docs/analysis.md, "Whole-object nodes as the root, and a floor on D").

    Raises
    ------
    WorkspaceError
        When a shape has no cached features or its feature rows do not match its nodes.
    """
    from ..errors import WorkspaceError
    from ..features.part import load_part_features
    from ..workspace import Workspace

    ws = workspace if isinstance(workspace, Workspace) else Workspace.open(workspace)
    ids = ws.shape_ids() if shape_ids is None else list(shape_ids)
    if not ids:
        raise WorkspaceError(f"workspace {ws.path}: no shapes to analyse (ingest some first)")
    nodes = ws.nodes_table()
    nodes = nodes[nodes["shape_id"].isin(ids)]
    nodes = nodes.sort_values(["shape_id", "node"], kind="stable")
    feats = load_part_features(ws, ids)
    if tag_names is None:
        td = ws.tag_dictionary()
        present = sorted({t for t in nodes["tag"].tolist() if isinstance(t, str) and t})
        tag_names = list(td.tags) if td is not None else present
        tag_names += [t for t in present if t not in tag_names]
    tag_index = {t: i for i, t in enumerate(tag_names)}
    groups = list(next(iter(feats.values())).keys())
    rows = {g: [] for g in groups}
    si, par, tg, nd, whole = [], [], [], [], []
    offset = 0
    by_shape = {s: g for s, g in nodes.groupby("shape_id", sort=False)}
    for i, sid in enumerate(ids):
        g = by_shape.get(sid)
        if g is None:
            raise WorkspaceError(f"workspace {ws.path}: shape {sid} has no rows in the nodes table")
        k = len(g)
        f = feats[sid]
        for key in groups:
            if f[key].shape[0] != k:
                raise WorkspaceError(
                    f"workspace {ws.path}: shape {sid}: part features have {f[key].shape[0]} rows "
                    f"for {k} nodes; recompute them (`partminer features {ws.path}`)")
            rows[key].append(f[key])
        p = g["parent"].to_numpy(np.int64)
        t = np.array([tag_index.get(x, -1) if isinstance(x, str) else -1 for x in g["tag"].tolist()],
                     np.int64)
        t[p < 0] = -1  # the root carries the fixed root label
        nodes_i = g["node"].to_numpy(np.int64)
        keep = np.ones(k, bool)
        if whole_as_root and k > 1:
            nf = g["n_faces"].to_numpy(np.int64)
            keep = (p < 0) | (nf < nf[p < 0].max())
        if not keep.all():
            if (p >= k).any():
                raise WorkspaceError(f"workspace {ws.path}: shape {sid}: bad parent index")
            root = int(np.flatnonzero(p < 0)[0])
            # a whole-object node's ancestors hold every face too: its kept children hang
            # from the root
            p = np.where((p >= 0) & ~keep[np.maximum(p, 0)], root, p)
            new_index = np.cumsum(keep) - 1
            p = np.where(p >= 0, new_index[np.maximum(p, 0)], -1)[keep]
            whole.append(np.stack([np.full((~keep).sum(), i), nodes_i[~keep]], 1))
            for key in groups:
                rows[key][-1] = rows[key][-1][keep]
            t, nodes_i = t[keep], nodes_i[keep]
            k = int(keep.sum())
        par.append(np.where(p >= 0, p + offset, -1))
        tg.append(t)
        si.append(np.full(k, i, np.int64))
        nd.append(nodes_i)
        offset += k
    return PartData(
        features={key: np.concatenate(v).astype(np.float32, copy=False) for key, v in rows.items()},
        shape_index=np.concatenate(si), parent=np.concatenate(par), tags=np.concatenate(tg),
        node=np.concatenate(nd), shape_ids=ids, tag_names=list(tag_names),
        whole_nodes=np.concatenate(whole) if whole else np.zeros((0, 2), np.int64))


def labels_frame(model, data: PartData):
    """pandas DataFrame ``shape_id, node, label, label_name, confidence`` of a fitted model."""
    import pandas as pd

    names = np.asarray(model.hierarchy_.labels, dtype=object)
    conf = np.where(data.parent >= 0, model.proba_.max(1), 1.0)
    frame = pd.DataFrame({
        "shape_id": data.shape_id.astype(str),
        "node": data.node.astype(np.int64),
        "label": model.labels_.astype(np.int64),
        "label_name": names[model.labels_].astype(str),
        "confidence": conf.astype(np.float64),
    })
    w = data.whole_nodes
    if w is not None and len(w):  # whole-object nodes: the root label
        extra = pd.DataFrame({
            "shape_id": np.asarray(data.shape_ids, dtype=object)[w[:, 0]].astype(str),
            "node": w[:, 1].astype(np.int64), "label": np.zeros(len(w), np.int64),
            "label_name": np.full(len(w), names[0]).astype(str),
            "confidence": np.ones(len(w))})
        pos = np.concatenate([data.shape_index, w[:, 0]])  # shapes in data order
        order = np.lexsort((np.concatenate([data.node, w[:, 1]]), pos))
        frame = pd.concat([frame, extra], ignore_index=True).iloc[order].reset_index(drop=True)
    return frame


def run_analysis(workspace, config=None, seed: int | None = 0, epochs: int | None = None,
                 clusters=None, callback: Callable[[int, dict], None] | None = None,
                 shape_ids=None, whole_as_root: bool = True):
    """Fit the part-based analysis on a workspace and store its outputs.

    Parameters
    ----------
    workspace : Workspace or path
    config : AnalysisConfig, optional
    seed : int or None
        ``random_state`` of the fit.
    epochs : int, optional
        Overrides ``config.n_epochs``.
    clusters : int or "auto", optional
        Overrides ``config.n_clusters``.
    callback : callable(epoch, record), optional
        Called after every epoch (the CLI prints the losses with it).
    whole_as_root : bool
        See :func:`collect_part_data` (recorded in the run record; evaluate a stored model on
        data collected the same way).

    Returns
    -------
    PartAnalyzer
        Fitted; its outputs are in ``WS/models/analysis/``.
    """
    import time

    from ..config import AnalysisConfig
    from ..runinfo import atomic_write_bytes, write_run_record
    from ..workspace import Workspace
    from .em import PartAnalyzer

    ws = workspace if isinstance(workspace, Workspace) else Workspace.open(workspace)
    cfg = config or AnalysisConfig()
    if epochs is not None:
        cfg = cfg.replace(n_epochs=int(epochs))
    if clusters is not None:
        cfg = cfg.replace(n_clusters=clusters if clusters == "auto" else int(clusters))
    t0 = time.perf_counter()
    data = collect_part_data(ws, shape_ids, whole_as_root=whole_as_root)
    logger.info("analysis of %s: %d shapes, %d nodes, %d tags, %d tagged nodes", ws.path,
                len(data.shape_ids), len(data), len(data.tag_names), int((data.tags >= 0).sum()))
    model = PartAnalyzer(**cfg.to_dict(), random_state=seed, callback=callback)
    model.fit(data.features, data.shape_index, data.parent, data.tags, data.tag_names,
              category=ws.category)
    out = ws.model_dir(MODEL_NAME)
    model.save(out)
    model.hierarchy_.save(out / "hierarchy.json")
    import io

    buf = io.BytesIO()
    labels_frame(model, data).to_parquet(buf, index=False)
    atomic_write_bytes(out / "labels.parquet", buf.getvalue())
    write_run_record(out, "analysis", cfg.to_dict(), seed, n_shapes=len(data.shape_ids),
                     n_nodes=len(data), n_clusters=model.n_clusters_,
                     n_labels=model.hierarchy_.n_labels, converged=bool(model.converged_),
                     seconds=time.perf_counter() - t0, tag_names=data.tag_names,
                     whole_as_root=bool(whole_as_root), n_whole_nodes=int(len(data.whole_nodes)),
                     n_fragments=int(getattr(model, "n_fragments_", 0)))
    return model


def load_analysis(workspace):
    """``(PartAnalyzer, labels DataFrame)`` stored by :func:`run_analysis`.

    Raises WorkspaceError when the workspace has not been analysed."""
    import pandas as pd

    from ..errors import WorkspaceError
    from ..workspace import Workspace
    from .em import PartAnalyzer

    ws = workspace if isinstance(workspace, Workspace) else Workspace.open(workspace)
    d = ws.path / "models" / MODEL_NAME
    if not (d / "model.json").is_file():
        raise WorkspaceError(f"workspace {ws.path}: no analysis model; run `partminer analyze {ws.path}`")
    return PartAnalyzer.load(d), pd.read_parquet(d / "labels.parquet")


__all__ = ["PartData", "collect_part_data", "labels_frame", "run_analysis", "load_analysis", "MODEL_NAME"]
