"""Workspace-level segmentation: ``partminer train-seg`` and ``partminer segment``.

:func:`train_workspace` reads the analysis outputs (``WS/models/analysis/hierarchy.json`` and
``labels.parquet``: one hierarchy label per scene-graph node), trains a
:class:`~partminer.segmentation.segmenter.HierarchicalSegmenter` on the workspace's shapes
(minus a held-out fraction kept for ``partminer eval segmentation``), and writes it to
``WS/models/segmentation/`` with a run record.

:func:`segment_file` reads any file :func:`partminer.io.read` accepts, drops its scene graph
(the segmenter sees geometry only), segments it and writes the result as GLB (labeled node
tree, extras), PartNet-style JSON or per-face labels (``.npy``). Output geometry is written
back in the input file's frame (``meta["to_file"]``).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from ..analysis.hierarchy import CanonicalHierarchy
from ..config import SegmentationConfig
from ..errors import WorkspaceError
from ..scene import Mesh
from .segmenter import HierarchicalSegmenter, Segmentation

log = logging.getLogger(__name__)

MODEL_NAME = "segmentation"


def workspace_labels(ws, source: str = "analysis", synth_root=None):
    """Per-shape node labels and the hierarchy of a workspace.

    Parameters
    ----------
    ws : Workspace
    source : {"analysis", "groundtruth"}
        ``analysis``: ``WS/models/analysis`` (the paper's pipeline). ``groundtruth``: the
        synthetic sidecars' node labels (``-1`` where a node mixes parts) and the ground-truth
        hierarchy — for development and for upper-bound experiments; needs ``synth_root``.

    Returns
    -------
    ids : list of str
    node_labels : dict shape_id -> (k,) int
    hierarchy : CanonicalHierarchy
    """
    ids = ws.shape_ids()
    if source == "analysis":
        import pandas as pd

        d = ws.path / "models" / "analysis"
        hp, lp = d / "hierarchy.json", d / "labels.parquet"
        if not hp.is_file() or not lp.is_file():
            raise WorkspaceError(f"workspace {ws.path}: no analysis outputs ({hp.name}, {lp.name}); "
                                 f"run `partminer analyze {ws.path}` first")
        hier = CanonicalHierarchy.load(hp)
        df = pd.read_parquet(lp, columns=["shape_id", "node", "label"])
        out = {}
        shapes = ws.shapes_table().set_index("shape_id")
        for sid, g in df.groupby("shape_id", sort=True):
            if sid not in shapes.index:
                continue
            k = int(shapes.loc[sid, "n_nodes"])
            lab = -np.ones(k, dtype=np.int64)
            node = g["node"].to_numpy(np.int64)
            ok = (node >= 0) & (node < k)
            lab[node[ok]] = g["label"].to_numpy(np.int64)[ok]
            out[sid] = lab
        return [i for i in ids if i in out], out, hier
    if source == "groundtruth":
        from ..synth import ground_truth

        if synth_root is None:
            raise WorkspaceError("labels from ground truth need the synthetic repository (synth_root)")
        out, hier = {}, None
        for sid in ids:
            gt = ground_truth(ws.load_shape(sid), synth_root)
            out[sid] = gt.node_label
            hier = gt.hierarchy
        return ids, out, hier
    raise WorkspaceError(f"label source must be 'analysis' or 'groundtruth', got {source!r}")


def split_holdout(ids: list[str], holdout: float, seed: int) -> tuple[list[str], list[str]]:
    """Deterministic train / held-out split of shape ids."""
    ids = sorted(ids)
    rng = np.random.default_rng(seed)
    n_test = int(round(holdout * len(ids))) if len(ids) > 1 else 0
    perm = rng.permutation(len(ids))
    test = sorted(ids[i] for i in perm[:n_test])
    train = sorted(ids[i] for i in perm[n_test:])
    return train, test


def train_workspace(workspace, config: SegmentationConfig | None = None, holdout: float = 0.2,
                    seed: int = 0, features: str = "app_b", labels: str = "analysis",
                    synth_root=None, max_shapes: int | None = None, progress: bool = True,
                    extra_shapes=None, jobs: int | None = None,
                    scheduler: str | None = None) -> HierarchicalSegmenter:
    """Train the segmenter on a workspace and save it to ``WS/models/segmentation``.

    Parameters
    ----------
    holdout : float
        Fraction of shapes held out for evaluation (their ids are stored in model.json).
    max_shapes : int, optional
        Train on at most this many shapes (after the hold-out).
    extra_shapes : list of (Shape, node_labels), optional
        More training data (e.g. other collections labeled in the same hierarchy).
    jobs : int, optional
        Worker processes for the training face features (default: all cores; 1 = in-process);
        the model does not depend on it.
    scheduler : str, optional
        Dask scheduler address (``tcp://HOST:PORT``) instead of the local pool.
    """
    from ..runinfo import atomic_write_json, write_run_record
    from ..workspace import Workspace

    ws = workspace if isinstance(workspace, Workspace) else Workspace.open(workspace)
    cfg = config or SegmentationConfig()
    t0 = time.perf_counter()
    ids, node_labels, hier = workspace_labels(ws, labels, synth_root)
    if not ids:
        raise WorkspaceError(f"workspace {ws.path}: no labeled shapes to train on")
    train, test = split_holdout(ids, holdout, seed)
    if max_shapes is not None:
        train = train[:max_shapes]
    shapes = [ws.load_shape(i) for i in train]
    labs = [node_labels[i] for i in train]
    for s, nl in extra_shapes or []:
        shapes.append(s)
        labs.append(nl)
    seg = HierarchicalSegmenter(cfg, features=features, random_state=seed, progress=progress)
    seg.fit(shapes, labs, hier, jobs=jobs, scheduler=scheduler)
    out = ws.model_dir(MODEL_NAME)
    seg.save(out)
    atomic_write_json(out / "split.json", {"train": train, "holdout": test, "labels": labels,
                                           "seed": seed})
    write_run_record(out, "train-seg", cfg.to_dict(), seed, features=features, labels=labels,
                     n_train=len(train), n_extra=len(extra_shapes or []), n_holdout=len(test), jobs=jobs,
                     seconds=time.perf_counter() - t0, lambda_=seg.lambda_, timing=seg.timing_)
    return seg


def load_workspace_model(workspace) -> HierarchicalSegmenter:
    """The segmenter saved in ``WS/models/segmentation``."""
    from ..workspace import Workspace

    ws = workspace if isinstance(workspace, Workspace) else Workspace.open(workspace)
    d = ws.path / "models" / MODEL_NAME
    if not (d / "model.json").is_file():
        raise WorkspaceError(f"workspace {ws.path}: no segmentation model; run `partminer train-seg {ws.path}`")
    return HierarchicalSegmenter.load(d)


def read_bare(path, ingest_config=None):
    """Read a model file and collapse its scene graph (geometry only)."""
    from ..io import read

    shape = read(path, ingest_config)
    return shape.bare()


def file_frame_mesh(shape) -> Mesh:
    """The shape's mesh in its source file's coordinates (``meta["to_file"]``) when known."""
    from ..geometry import apply_transform

    m = shape.meta.get("to_file") if shape.meta else None
    if m is None:
        return shape.mesh
    return Mesh(apply_transform(shape.mesh.vertices, np.asarray(m, dtype=np.float64)), shape.mesh.faces)


def output_path(inp: Path, out: Path, fmt: str, many: bool) -> Path:
    suffix = {"glb": ".glb", "json": ".json", "npy": ".npy"}[fmt]
    if many or out.is_dir() or out.suffix == "":
        out.mkdir(parents=True, exist_ok=True)
        return out / f"{inp.stem}.seg{suffix}"
    out.parent.mkdir(parents=True, exist_ok=True)
    return out


def segment_file(segmenter: HierarchicalSegmenter, path, out_path, fmt: str = "glb",
                 mode: str | None = None, ingest_config=None) -> tuple[Segmentation, dict]:
    """Read, segment and write one file. Returns the segmentation and timings."""
    t0 = time.perf_counter()
    shape = read_bare(path, ingest_config)
    t_read = time.perf_counter() - t0
    seg = segmenter.predict(shape, mode=mode)
    out_path = Path(out_path)
    if fmt == "glb":
        seg.write_glb(file_frame_mesh(shape), out_path, shape_id=shape.id)
    elif fmt == "json":
        seg.write_json(out_path)
    elif fmt == "npy":
        seg.write_npy(out_path)
    else:
        raise ValueError(f"format must be glb, json or npy, got {fmt!r}")
    info = dict(seg.info, read_s=t_read, total_with_io_s=time.perf_counter() - t0, output=str(out_path))
    return seg, info
