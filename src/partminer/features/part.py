"""Part features x (App. A): one descriptor per node of every shape.

For every node of a shape's scene graph (an inner node's geometry is the union of its subtree's
faces, Sec. 4) :func:`part_features` computes the feature groups that the embedding network f
expects (:data:`partminer.analysis.embedding.PART_TOWERS`):

``"lfd"`` (k, 3 * hog_dim)
    3-view light-field descriptor: the node centred at its bounding-box centre and scaled to a
    bounding-box diagonal of 1, its silhouettes along the three canonical axes
    (:mod:`partminer.features.render`), the HOG of each view (:mod:`partminer.features.hog`),
    concatenated in view order X, Y, Z. Default 32 x 32 views, 8-pixel cells, 2 x 2 blocks,
    9 bins: 3 x 324 = 972 numbers.
``"pca"`` (k, 9)
    The PCA frame of the node's surface (area-weighted covariance of the uniform distribution on
    its triangles): the three unit axes as rows, by decreasing variance, each flipped to a
    positive dot product with the up axis (+Y, :data:`partminer.geometry.UP_AXIS`; the paper
    says z, "typically up"). An axis orthogonal to up is made positive along front (+Z), then
    +X. Row-major flattening.
``"com"`` (k, 3)
    Centre of mass (area-weighted surface centroid).
``"diameter"`` (k, 1)
    Bounding-box diagonal.
``"area"`` (k, 1)
    Approximate surface area: the fraction of the ``30^3`` voxels of the whole object's grid
    that the node's surface occupies (see :func:`voxel_occupancy`).

``pca``, ``com``, ``diameter`` and ``area`` are measured in the whole shape's normalisation (its
bounding box centred at the origin with diagonal 1: the canonical frame, re-applied here so that
shapes built in memory get the same values as stored ones). Nodes whose subtree has no face get
zeros in every group.

All nodes of a shape are computed in one vectorised pass: surface moments are summed per owner
node and up the tree (:meth:`SceneGraph.subtree_sum`), voxel occupancy is OR-ed up the tree,
and the silhouettes of all nodes come from one call (each node has its own LFD normalisation, so
only the triangle set is shared, not the images).

:func:`compute_part_features` runs this over a workspace (stage ``"part_features"``), skipping
shapes already cached; ``partminer features WS`` is its command line.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from ..config import PartFeatureConfig
from ..geometry import FRONT_AXIS, UP_AXIS, apply_transform, face_areas, normalization_matrix
from .hog import hog, hog_dim
from .render import (
    geometry_representative,
    lfd_normalisation,
    node_frames,
    node_silhouettes,
    silhouette_backend,
)

log = logging.getLogger(__name__)

#: workspace stage name of the cached arrays
STAGE = "part_features"
#: feature groups, in the order of :data:`partminer.analysis.embedding.PART_TOWERS`
FEATURE_KEYS: tuple[str, ...] = ("lfd", "pca", "com", "diameter", "area")
#: relative precision at which covariances are compared (ties between PCA axes)
_PCA_DECIMALS = 9
#: upper-triangle entries of a symmetric 3x3 matrix
_UPPER = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def feature_dims(config: PartFeatureConfig | None = None) -> dict[str, int]:
    """Dimension of every feature group, e.g. ``{"lfd": 972, "pca": 9, "com": 3, ...}``."""
    cfg = config or PartFeatureConfig()
    return {
        "lfd": 3 * hog_dim(cfg.resolution, cfg.hog_cell, cfg.hog_block, cfg.hog_bins),
        "pca": 9,
        "com": 3,
        "diameter": 1,
        "area": 1,
    }


# ----------------------------------------------------------------------------- kernels
def surface_moments(
    vertices: np.ndarray, faces: np.ndarray, face_node: np.ndarray, graph
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area, first and second moments of every node's subtree surface.

    For a triangle ``(a, b, c)`` of area ``A`` and ``s = a + b + c``, the uniform distribution on
    it has mean ``s / 3`` and ``E[x x^T] = (a a^T + b b^T + c c^T + s s^T) / 12``.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    face_node : (m,) int
    graph : SceneGraph
        Supplies :meth:`~partminer.scene.SceneGraph.subtree_sum`.

    Returns
    -------
    area : (k,) float
        Surface area.
    first : (k, 3) float
        ``sum_faces A * centroid``.
    second : (k, 3, 3) float
        ``sum_faces A * E[x x^T]``.
    """
    k = graph.n_nodes
    tri = vertices[faces]  # (m, 3, 3)
    a = face_areas(vertices, faces)
    s = tri[:, 0] + tri[:, 1] + tri[:, 2]
    # one row per face: area, A * centroid (3), A * E[x x^T] (the 6 upper entries)
    q = np.empty((len(faces), 10))
    q[:, 0] = a
    q[:, 1:4] = s * (a / 3.0)[:, None]
    w = a / 12.0
    for c, (i, j) in enumerate(_UPPER):
        q[:, 4 + c] = (tri[:, 0, i] * tri[:, 0, j] + tri[:, 1, i] * tri[:, 1, j]
                       + tri[:, 2, i] * tri[:, 2, j] + s[:, i] * s[:, j]) * w
    own = np.zeros((k, 10))
    if len(faces):
        order = np.argsort(face_node, kind="stable")  # no-op cost when faces come grouped
        owners, starts = np.unique(face_node[order], return_index=True)
        own[owners] = np.add.reduceat(q[order], starts, axis=0)
    tot = graph.subtree_sum(own)
    second = np.empty((k, 3, 3))
    for c, (i, j) in enumerate(_UPPER):
        second[:, i, j] = second[:, j, i] = tot[:, 4 + c]
    return tot[:, 0], tot[:, 1:4], second


def pca_frames(cov: np.ndarray, up_axis: int = UP_AXIS) -> np.ndarray:
    """Principal axes of a batch of covariances, with the sign rule of App. A.

    Parameters
    ----------
    cov : (k, 3, 3) float
        Symmetric positive semi-definite.
    up_axis : int
        Index of the up axis; every returned axis has a positive component along it. An axis
        orthogonal to up (component under ``1e-9``) is made positive along the front axis, then
        the remaining one.

    Returns
    -------
    (k, 3, 3) float
        ``frames[n, r]`` is axis ``r`` of node ``n`` (unit), by decreasing variance. Covariances
        are compared at a relative precision of ``1e-9`` (of their trace), so exactly symmetric
        parts (a cube, a cylinder's cross-section) get the canonical axes in index order rather
        than floating-point noise. All-zero covariances give zero frames.
    """
    cov = np.asarray(cov, dtype=np.float64)
    tr = np.trace(cov, axis1=1, axis2=2)
    ok = tr > 0
    scale = np.where(ok, tr, 1.0)[:, None, None]
    rel = np.round(cov / scale, _PCA_DECIMALS)
    rel = (rel + rel.transpose(0, 2, 1)) / 2
    w, v = np.linalg.eigh(rel)  # ascending; v[:, :, i] is eigenvector i
    w = np.round(w, _PCA_DECIMALS)
    order = np.argsort(-w, axis=1, kind="stable")
    axes = np.take_along_axis(v.transpose(0, 2, 1), order[:, :, None], axis=1)  # (k, 3, 3) rows
    # clean tiny components so that the sign rule below is stable
    axes = np.where(np.abs(axes) < 1e-12, 0.0, axes)
    other = [i for i in range(3) if i not in (up_axis, FRONT_AXIS)]
    pref = [up_axis, FRONT_AXIS] + other if up_axis != FRONT_AXIS else [up_axis] + [
        i for i in range(3) if i != up_axis
    ]
    sign = np.zeros(axes.shape[:2])
    for c in reversed(pref):  # the first decisive component (in preference order) wins
        comp = axes[:, :, c]
        decisive = np.abs(comp) > 1e-9
        sign = np.where(decisive, np.sign(comp), sign)
    sign = np.where(sign == 0, 1.0, sign)
    axes = axes * sign[:, :, None]
    axes[~ok] = 0.0
    return axes + 0.0  # no negative zeros


def voxel_occupancy(
    vertices: np.ndarray,
    faces: np.ndarray,
    face_node: np.ndarray,
    parent: np.ndarray,
    grid: int = 30,
) -> np.ndarray:
    """Which voxels of the whole object's grid each node's surface occupies.

    The grid is a cube of ``grid^3`` voxels, centred at the bounding-box centre of all
    ``vertices``, with side the box's longest extent (cubic voxels of side ``h``). A triangle
    occupies the voxels that contain one of its sample points: rows parallel to its longest edge
    (the edge itself, then ``nh`` equal steps to the opposite corner, the corner included;
    ``nh`` the fewest steps of at most ``h / 2``), each row sampled from end to end in the fewest
    equal steps of at most ``h / 2``. Every point of the triangle is then within ``h / 2`` of a
    sample; a triangle whose longest edge is at most ``h / 2`` is sampled at its corners. Points
    on the grid's far faces belong to the last voxel.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    face_node : (m,) int
    parent : (k,) int
        Topological order.
    grid : int

    Returns
    -------
    (k, grid^3) bool
        Row ``n``: the union over ``n``'s subtree. Voxel ``(x, y, z)`` is column
        ``(x * grid + y) * grid + z``.
    """
    k = len(parent)
    G = int(grid)
    occ = np.zeros((k, G**3), dtype=bool)
    if len(faces) == 0:
        return occ
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    side = float((hi - lo).max())
    if side <= 0:
        occ[np.unique(face_node), 0] = True
        _or_up(occ, parent)
        return occ
    origin = (lo + hi) / 2 - side / 2
    h = side / G

    def voxel_of(p):  # p in voxel units
        idx = np.minimum(np.maximum(np.floor(p).astype(np.int64), 0), G - 1)
        return (idx[..., 0] * G + idx[..., 1]) * G + idx[..., 2]

    vu = (vertices - origin) / h  # voxel units: voxel (x, y, z) is [x, x+1) x [y, y+1) x [z, z+1)
    tri = vu[faces]
    e2 = np.maximum(np.maximum(((tri[:, 0] - tri[:, 1]) ** 2).sum(1), ((tri[:, 1] - tri[:, 2]) ** 2).sum(1)),
                    ((tri[:, 2] - tri[:, 0]) ** 2).sum(1))
    # triangles whose longest edge is at most h / 2: the samples are the corners, whose voxels
    # are computed once per vertex
    small = e2 <= 0.25
    if small.any():
        vv = voxel_of(vu)
        occ[np.repeat(face_node[small], 3), vv[faces[small]].ravel()] = True
    big = np.flatnonzero(~small)
    if len(big):
        pts, owner = _row_samples(tri[big], face_node[big], 0.5)
        occ[owner, voxel_of(pts)] = True
    _or_up(occ, parent)
    return occ


def _row_samples(tri: np.ndarray, owner: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Sample points of triangles in rows parallel to their longest edge (see voxel_occupancy).

    Parameters
    ----------
    tri : (s, 3, 3) float
    owner : (s,) int
        A label carried to every sample (the owning node).
    step : float
        Largest spacing between rows and between the points of a row.

    Returns
    -------
    points : (p, 3) float
    owner : (p,) int
    """
    lens = np.stack([((tri[:, 1] - tri[:, 0]) ** 2).sum(1), ((tri[:, 2] - tri[:, 1]) ** 2).sum(1),
                     ((tri[:, 0] - tri[:, 2]) ** 2).sum(1)], 1)
    l = np.argmax(lens, axis=1)  # base edge (q0, q1) = the longest, q2 the opposite corner
    ar = np.arange(len(tri))
    q0, q1, q2 = tri[ar, l], tri[ar, (l + 1) % 3], tri[ar, (l + 2) % 3]
    base = q1 - q0
    L = np.sqrt(lens[ar, l])
    height = np.linalg.norm(np.cross(base, q2 - q0), axis=1) / np.maximum(L, 1e-300)
    nh = np.maximum(np.ceil(height / step), 1).astype(np.int64)
    # rows j = 0..nh at t = j / nh, from a = q0 + t (q2 - q0) to b = q1 + t (q2 - q1) = a + (1 - t) base
    rt = np.repeat(ar, nh + 1)
    first = np.cumsum(nh + 1) - (nh + 1)
    j = np.arange(len(rt)) - np.repeat(first, nh + 1)
    t = j / nh[rt]
    a = q0[rt] + t[:, None] * (q2 - q0)[rt]
    d = base[rt] * (1 - t)[:, None]
    nj = np.maximum(np.ceil(L[rt] * (1 - t) / step), 1).astype(np.int64)
    pr = np.repeat(np.arange(len(rt)), nj + 1)
    first = np.cumsum(nj + 1) - (nj + 1)
    i = (np.arange(len(pr)) - np.repeat(first, nj + 1)) / nj[pr]
    pts = a[pr] + i[:, None] * d[pr]
    return pts, owner[rt[pr]]


def _or_up(rows: np.ndarray, parent: np.ndarray) -> None:
    """OR every node's row into its parent's, bottom-up (k-sized loop; topological order)."""
    for i in range(len(parent) - 1, 0, -1):
        p = parent[i]
        np.logical_or(rows[p], rows[i], out=rows[p])


def lfd_descriptors(silhouettes: np.ndarray, config: PartFeatureConfig) -> np.ndarray:
    """HOG of each view, concatenated per node.

    Parameters
    ----------
    silhouettes : (k, 3, R, R) bool

    Returns
    -------
    (k, 3 * hog_dim) float32
    """
    k, nv, R, _ = silhouettes.shape
    h = hog(silhouettes.reshape(k * nv, R, R), config.hog_cell, config.hog_block, config.hog_bins)
    return h.reshape(k, -1)


# ----------------------------------------------------------------------------- per shape
def part_features(shape, config: PartFeatureConfig | None = None) -> dict[str, np.ndarray]:
    """Part features x of every node of a shape (App. A).

    Parameters
    ----------
    shape : Shape
    config : PartFeatureConfig, optional

    Returns
    -------
    dict str -> (k, d) float32
        Keys :data:`FEATURE_KEYS`, rows in node order; dimensions :func:`feature_dims`.

    Raises
    ------
    ValidationError
        When the shape's mesh or graph are invalid (the message names the shape and its file).
    """
    cfg = config or PartFeatureConfig()
    shape.validate()
    mesh, graph = shape.mesh, shape.graph
    k = graph.n_nodes
    faces = mesh.faces
    face_node = graph.face_node
    parent = graph.parent
    # the whole shape's normalisation (identity for shapes already in the canonical frame)
    v = apply_transform(mesh.vertices, normalization_matrix(mesh.vertices))

    area, first, second = surface_moments(v, faces, face_node, graph)
    has_area = area > 0
    safe = np.where(has_area, area, 1.0)
    com = np.where(has_area[:, None], first / safe[:, None], 0.0)
    cov = np.where(has_area[:, None, None], second / safe[:, None, None] - com[:, :, None] * com[:, None, :], 0.0)
    frames = pca_frames(cov, UP_AXIS)

    lo, hi, has_faces = node_frames(v, faces, face_node, parent)
    diameter = np.linalg.norm(np.where(has_faces[:, None], hi - lo, 0.0), axis=1)

    occ = voxel_occupancy(v, faces, face_node, parent, cfg.voxel_grid)
    vox_frac = occ.sum(axis=1) / float(cfg.voxel_grid**3)

    sil = node_silhouettes(
        v, faces, face_node, parent, cfg.resolution, cfg.backend, frames=lfd_normalisation(lo, hi)
    )
    # HOG once per distinct geometry (wrapper nodes share their child's silhouettes)
    rep = geometry_representative(face_node, parent)
    uniq = np.unique(rep)
    if len(uniq) < k:
        lfd = lfd_descriptors(sil[uniq], cfg)[np.searchsorted(uniq, rep)]
    else:
        lfd = lfd_descriptors(sil, cfg)

    out = {
        "lfd": lfd,
        "pca": frames.reshape(k, 9),
        "com": com,
        "diameter": diameter[:, None],
        "area": vox_frac[:, None],
    }
    empty = ~has_faces
    if empty.any():
        log.debug("shape %s: %d node(s) without faces get zero features", shape.id, int(empty.sum()))
        out = {key: np.where(empty[:, None], 0.0, val) for key, val in out.items()}
    return {key: np.ascontiguousarray(out[key], dtype=np.float32) for key in FEATURE_KEYS}


# ----------------------------------------------------------------------------- workspace
def _shape_job(item: tuple[str, str, dict[str, Any]]) -> int:
    """Worker: load one shape, compute its features, store them; returns its node count."""
    from ..workspace import Workspace

    ws_path, shape_id, cfg_dict = item
    ws = Workspace.open(ws_path, check_tables=False)  # one shape: no O(N) table check
    shape = ws.load_shape(shape_id)
    feats = part_features(shape, PartFeatureConfig.from_dict(cfg_dict))
    ws.save_arrays(STAGE, shape_id, **feats)
    return int(shape.graph.n_nodes)


def compute_part_features(
    workspace,
    jobs: int | None = None,
    scheduler: str | None = None,
    force: bool = False,
    config: PartFeatureConfig | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Compute and cache the part features of every shape of a workspace.

    Shapes whose arrays are already stored (stage ``"part_features"``) are skipped unless
    ``force`` is set or the stored run record names a different configuration. Runs through
    :func:`partminer.parallel.map_shapes` (local processes or a Dask cluster) with one progress
    bar; a run record (config, version, back end) is written beside the outputs.

    Parameters
    ----------
    workspace : Workspace or path
    jobs : int, optional
        Local worker processes (default: all cores); ``1`` runs in this process.
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a Dask scheduler.
    force : bool
        Recompute every shape.
    config : PartFeatureConfig, optional

    Returns
    -------
    dict
        ``{"computed": [ids], "skipped": [ids], "failed": {id: message}, "nodes": int,
        "backend": str, "dims": {...}}``.
    """
    import json

    from ..parallel import map_shapes
    from ..runinfo import write_run_record
    from ..workspace import Workspace

    ws = workspace if isinstance(workspace, Workspace) else Workspace.open(workspace)
    cfg = config or PartFeatureConfig()
    backend = silhouette_backend(cfg.backend)
    record_dir = _stage_dir(ws)
    record = record_dir / f"run_{STAGE}.json"
    if not force and record.exists():
        try:
            old = json.loads(record.read_text()).get("config", {})
        except (OSError, ValueError):
            old = {}
        old = {k: v for k, v in old.items() if k != "backend"}
        new = {k: v for k, v in cfg.to_dict().items() if k != "backend"}
        if old and old != new:
            log.warning("part feature config changed (%s -> %s): recomputing every shape", old, new)
            force = True
    ids = ws.shape_ids()
    todo = [s for s in ids if force or not ws.has_arrays(STAGE, s)]
    skipped = [s for s in ids if s not in set(todo)]
    log.info("part features: %d shapes to compute, %d cached (back end %s)", len(todo), len(skipped), backend)
    computed, failed, nodes = [], {}, 0
    items = [(str(ws.path), s, cfg.to_dict()) for s in todo]
    for item, result, error in map_shapes(_shape_job, items, jobs=jobs, scheduler=scheduler,
                                          desc="part features", progress=progress):
        sid = item[1]
        if error is not None:
            failed[sid] = f"{type(error).__name__}: {error}"
            log.error("part features of shape %s failed: %s", sid, error)
        else:
            computed.append(sid)
            nodes += int(result)
    write_run_record(record_dir, STAGE, cfg.to_dict(), None, backend=backend,
                     n_computed=len(computed), n_skipped=len(skipped), n_failed=len(failed),
                     dims=feature_dims(cfg))
    return {"computed": sorted(computed), "skipped": skipped, "failed": failed, "nodes": nodes,
            "backend": backend, "dims": feature_dims(cfg)}


def _stage_dir(ws):
    """Folder beside the cached arrays where the run record goes."""
    p = ws.path / "arrays" / STAGE
    p.mkdir(parents=True, exist_ok=True)
    return p


def load_part_features(workspace, shape_ids=None) -> dict[str, dict[str, np.ndarray]]:
    """The cached features of the given shapes (default: all), ``{shape_id: {group: (k, d)}}``.

    Raises
    ------
    WorkspaceError
        When a shape has no cached features (run ``partminer features WS`` first).
    """
    from ..errors import WorkspaceError
    from ..workspace import Workspace

    ws = workspace if isinstance(workspace, Workspace) else Workspace.open(workspace)
    ids = ws.shape_ids() if shape_ids is None else list(shape_ids)
    out = {}
    for sid in ids:
        if not ws.has_arrays(STAGE, sid):
            raise WorkspaceError(
                f"workspace {ws.path}: shape {sid} has no part features; run `partminer features {ws.path}`"
            )
        arr = ws.load_arrays(STAGE, sid)
        out[sid] = {key: arr[key] for key in FEATURE_KEYS}
    return out


__all__ = [
    "FEATURE_KEYS",
    "STAGE",
    "compute_part_features",
    "feature_dims",
    "lfd_descriptors",
    "load_part_features",
    "part_features",
    "pca_frames",
    "surface_moments",
    "voxel_occupancy",
]

