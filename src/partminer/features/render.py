"""Orthographic silhouettes of every node of a shape along the three canonical axes.

These silhouettes are the views of the 3-view light-field descriptor of App. A (the part
features x): each node (an inner node's geometry is the union of its subtree's faces, Sec. 4)
is centred at its bounding-box centre and scaled to a bounding-box diagonal of 1, then seen
along +X, +Y and +Z on an ``R x R`` pixel grid covering ``[-0.5, 0.5]^2``.

Conventions
-----------
* View ``a`` looks along canonical axis ``a``; its image columns follow axis ``VIEW_AXES[a][0]``
  and its rows axis ``VIEW_AXES[a][1]`` (cyclic: X-view = (Y, Z), Y-view = (Z, X),
  Z-view = (X, Y)), both increasing with the index. Pixel ``(row i, col j)`` is centred at
  ``((j + 0.5) / R - 0.5, (i + 0.5) / R - 0.5)`` in the node's normalised frame.
* A pixel is set when the ray through its centre along the view axis hits a triangle of the
  node's subtree (front or back face alike). Triangles seen edge-on cover no pixel.

Two back ends give the same images:

``"embree"``
    Ray casting with Intel Embree through :mod:`embreex` (the library that
    ``trimesh.ray.ray_pyembree`` wraps; trimesh silently falls back to its slow pure-Python
    intersector when embreex is missing, so this module talks to embreex directly and says
    which back end it uses). One Embree scene per node that owns faces, in that node's own
    normalised frame (float32 precision where it matters); rays for the node and for each of
    its ancestors, only inside the projected bounding box of those faces.
``"numpy"``
    A vectorised scan-line rasterizer: every (face, ancestor-or-self node, view) triple gives a
    2-D triangle in that node's pixel space; each triangle row's covered pixel interval is
    solved from the three edge half-planes, and the intervals are OR-ed through a difference
    array. Pixel centres closer than ``1e-9`` pixel to an edge count as covered, so shared edges
    never leave cracks.

:func:`silhouette_backend` tells which one ``"auto"`` picks.
"""

from __future__ import annotations

import logging

import numpy as np

log = logging.getLogger(__name__)

#: (column axis, row axis) of the image of the view along canonical axis 0, 1, 2
VIEW_AXES: tuple[tuple[int, int], ...] = ((1, 2), (2, 0), (0, 1))

#: relative tolerance (in pixels) under which a pixel centre on an edge counts as inside
EDGE_TOLERANCE = 1e-9

#: candidate (triangle, row) pairs processed per vectorised chunk (bounds the memory)
_CHUNK = 1 << 21

_BACKENDS = ("auto", "embree", "numpy")


def has_embree() -> bool:
    """True when :mod:`embreex` imports (the Embree ray-casting back end is available)."""
    try:
        from embreex import rtcore_scene  # noqa: F401
        from embreex.mesh_construction import TriangleMesh  # noqa: F401
    except Exception:  # ImportError, or a broken binary wheel
        return False
    return True


def silhouette_backend(requested: str = "auto") -> str:
    """The back end that :func:`node_silhouettes` will use.

    Parameters
    ----------
    requested : {"auto", "embree", "numpy"}
        ``"auto"`` is ``"embree"`` when embreex imports, else ``"numpy"``.

    Raises
    ------
    ValueError
        For an unknown name, or ``"embree"`` when embreex is not installed.
    """
    if requested not in _BACKENDS:
        raise ValueError(f"silhouette back end must be one of {_BACKENDS}, got {requested!r}")
    if requested == "numpy":
        return "numpy"
    ok = has_embree()
    if requested == "embree" and not ok:
        raise ValueError(
            "silhouette back end 'embree' needs the embreex package (pip install embreex); "
            "use backend='numpy' or 'auto'"
        )
    return "embree" if ok else "numpy"


# ----------------------------------------------------------------------------- frames
def node_frames(
    vertices: np.ndarray, faces: np.ndarray, face_node: np.ndarray, parent: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bounding box of every node's subtree geometry.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    face_node : (m,) int
        Deepest node owning each face.
    parent : (k,) int
        Parents in topological order (``parent[i] < i``; root ``-1``).

    Returns
    -------
    lo, hi : (k, 3) float
        Min and max corner (``+inf`` / ``-inf`` for nodes whose subtree has no face).
    has_faces : (k,) bool
    """
    k = len(parent)
    tri = vertices[faces]
    lo = np.full((k, 3), np.inf)
    hi = np.full((k, 3), -np.inf)
    if len(faces):
        np.minimum.at(lo, face_node, tri.min(axis=1))
        np.maximum.at(hi, face_node, tri.max(axis=1))
    for i in range(k - 1, 0, -1):  # k-sized, bottom-up (topological order)
        p = parent[i]
        np.minimum(lo[p], lo[i], out=lo[p])
        np.maximum(hi[p], hi[i], out=hi[p])
    has = np.isfinite(lo[:, 0])
    return lo, hi, has


def lfd_normalisation(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre and scale of the LFD normalisation of App. A (bbox centre, diagonal 1).

    Parameters
    ----------
    lo, hi : (k, 3) float
        Node bounding boxes (non-finite rows: nodes without faces).

    Returns
    -------
    centre : (k, 3) float
    diag : (k,) float
        Bounding-box diagonal; ``1`` where it is zero or undefined (a node's normalised
        coordinates are ``(x - centre) / diag``).
    """
    ok = np.isfinite(lo).all(axis=1) & np.isfinite(hi).all(axis=1)
    lo = np.where(ok[:, None], lo, 0.0)
    hi = np.where(ok[:, None], hi, 0.0)
    centre = (lo + hi) / 2
    diag = np.linalg.norm(hi - lo, axis=1)
    diag = np.where(diag > 0, diag, 1.0)
    return centre, diag


def _ancestor_pairs(face_node: np.ndarray, parent: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All (face, node) pairs where node is the face's owner or one of its ancestors.

    Vectorised by tree level: one step per depth, not per face.
    """
    faces_out, nodes_out = [], []
    fi = np.arange(len(face_node))
    cur = face_node.astype(np.int64)
    while len(fi):
        faces_out.append(fi)
        nodes_out.append(cur)
        nxt = parent[cur]
        keep = nxt >= 0
        fi, cur = fi[keep], nxt[keep]
    if not faces_out:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(faces_out), np.concatenate(nodes_out)


# ----------------------------------------------------------------------------- numpy rasterizer
def rasterize_triangles(
    tri: np.ndarray, target: np.ndarray, n_targets: int, resolution: int
) -> np.ndarray:
    """Rasterize 2-D triangles into a stack of binary images (pixel-centre sampling).

    Parameters
    ----------
    tri : (t, 3, 2) float
        Triangle corners in pixel units: ``[..., 0]`` the column coordinate, ``[..., 1]`` the row
        coordinate; pixel ``(i, j)`` is centred at ``(x=j, y=i)``.
    target : (t,) int
        Image each triangle is drawn into.
    n_targets : int
    resolution : int
        ``R``; images are ``R x R``.

    Returns
    -------
    (n_targets, R, R) bool
        ``True`` where the pixel centre lies in (or within ``EDGE_TOLERANCE`` of) a triangle
        drawn into that image. Triangles of zero area draw nothing.
    """
    R = int(resolution)
    cover = np.zeros(n_targets * R * (R + 1), dtype=np.int32)
    tri = np.asarray(tri, dtype=np.float64)
    target = np.asarray(target, dtype=np.int64)
    if len(tri) == 0:
        return np.zeros((n_targets, R, R), dtype=bool)
    x, y = tri[..., 0], tri[..., 1]
    # rows whose centres the triangle spans
    r0 = np.maximum(np.ceil(y.min(axis=1) - EDGE_TOLERANCE), 0).astype(np.int64)
    r1 = np.minimum(np.floor(y.max(axis=1) + EDGE_TOLERANCE), R - 1).astype(np.int64)
    c0 = np.ceil(x.min(axis=1) - EDGE_TOLERANCE)
    c1 = np.floor(x.max(axis=1) + EDGE_TOLERANCE)
    area2 = (x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0]) - (x[:, 2] - x[:, 0]) * (y[:, 1] - y[:, 0])
    keep = (r1 >= r0) & (c1 >= 0) & (c0 <= R - 1) & (area2 != 0)
    idx = np.flatnonzero(keep)
    if len(idx) == 0:
        return np.zeros((n_targets, R, R), dtype=bool)
    # orient counter-clockwise (positive area) so "inside" = every edge function >= 0
    neg = area2[idx] < 0
    order = np.where(neg[:, None], np.array([0, 2, 1]), np.array([0, 1, 2]))
    xs = np.take_along_axis(x[idx], order, axis=1)
    ys = np.take_along_axis(y[idx], order, axis=1)
    # edge a->b: e(p) = (bx-ax)(py-ay) - (by-ay)(px-ax) = A*px + B*py + C
    ax_, ay_ = xs, ys
    bx_, by_ = np.roll(xs, -1, axis=1), np.roll(ys, -1, axis=1)
    A = -(by_ - ay_)
    B = bx_ - ax_
    C = (by_ - ay_) * ax_ - (bx_ - ax_) * ay_
    tol = EDGE_TOLERANCE * (np.abs(A) + np.abs(B))
    tgt = target[idx]
    nrow = (r1 - r0 + 1)[idx]
    rs = r0[idx]
    cmin = np.maximum(c0[idx], 0)
    cmax = np.minimum(c1[idx], R - 1)
    # process (triangle, row) pairs in chunks of bounded size
    csum = np.cumsum(nrow)
    start = 0
    while start < len(idx):
        base = csum[start - 1] if start else 0
        stop = int(np.searchsorted(csum, base + _CHUNK, side="right"))
        stop = max(stop, start + 1)
        sl = slice(start, stop)
        n = nrow[sl]
        t = np.repeat(np.arange(stop - start), n)
        first = np.cumsum(n) - n
        row = rs[sl][t] + (np.arange(len(t)) - first[t])
        Ah, Bh, Ch, th = A[sl][t], B[sl][t], C[sl][t], tol[sl][t]
        D = Bh * row[:, None] + Ch + th  # e(px) + tol = A*px + D >= 0
        pos, negA = Ah > 0, Ah < 0
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = -D / Ah
        lo_b = np.where(pos, bound, -np.inf).max(axis=1)
        hi_b = np.where(negA, bound, np.inf).min(axis=1)
        flat_ok = np.where(Ah == 0, D >= 0, True).all(axis=1)
        xl = np.maximum(np.ceil(lo_b), cmin[sl][t])
        xr = np.minimum(np.floor(hi_b), cmax[sl][t])
        ok = flat_ok & (xl <= xr)
        if ok.any():
            base_idx = (tgt[sl][t][ok] * R + row[ok]) * (R + 1)
            cover += np.bincount(base_idx + xl[ok].astype(np.int64), minlength=len(cover)).astype(np.int32)
            cover -= np.bincount(base_idx + xr[ok].astype(np.int64) + 1, minlength=len(cover)).astype(np.int32)
        start = stop
    cover = cover.reshape(n_targets, R, R + 1).cumsum(axis=2)[:, :, :R]
    return cover > 0


def _silhouettes_numpy(vertices, faces, face_node, parent, centre, diag, resolution):
    k = len(parent)
    R = int(resolution)
    fidx, node = _ancestor_pairs(face_node, parent)
    # corners in each node's pixel space: (x - c) / d in [-0.5, 0.5] -> (u + 0.5) * R - 0.5
    tri = vertices[faces[fidx]]  # (t, 3, 3)
    s = (R / diag[node])[:, None, None]
    p = (tri - centre[node][:, None, :]) * s + (R / 2 - 0.5)
    out = np.zeros((k, 3, R, R), dtype=bool)
    views = []
    targets = []
    for a, (cu, cv) in enumerate(VIEW_AXES):
        views.append(p[:, :, [cu, cv]])
        targets.append(node * 3 + a)
    img = rasterize_triangles(np.concatenate(views), np.concatenate(targets), 3 * k, R)
    out[:] = img.reshape(k, 3, R, R)
    return out


# ----------------------------------------------------------------------------- embree
def _silhouettes_embree(vertices, faces, face_node, parent, centre, diag, resolution):
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    k = len(parent)
    R = int(resolution)
    out = np.zeros((k, 3, R, R), dtype=bool)
    if len(faces) == 0:
        return out
    order = np.argsort(face_node, kind="stable")
    owners, starts = np.unique(face_node[order], return_index=True)
    ends = np.append(starts[1:], len(order))
    pix = (np.arange(R) + 0.5) / R - 0.5
    for d, s0, s1 in zip(owners.tolist(), starts.tolist(), ends.tolist()):  # per node, not face
        tri = vertices[faces[order[s0:s1]]]
        # the scene lives in d's own normalised frame, where float32 is precise enough
        tri_d = (tri - centre[d]) / diag[d]
        tlo, thi = tri_d.reshape(-1, 3).min(axis=0), tri_d.reshape(-1, 3).max(axis=0)
        scene = rtcore_scene.EmbreeScene()
        TriangleMesh(scene, np.ascontiguousarray(tri_d, dtype=np.float32))
        org_all, dir_all, dest = [], [], []
        n = d
        while n >= 0:
            # node n's pixel centres, expressed in d's frame
            scale = diag[n] / diag[d]
            off = (centre[n] - centre[d]) / diag[d]
            for a, (cu, cv) in enumerate(VIEW_AXES):
                gu = off[cu] + pix * scale
                gv = off[cv] + pix * scale
                # only pixels inside the projected bbox of d's faces can be hit
                ju = np.flatnonzero((gu >= tlo[cu] - 1e-6) & (gu <= thi[cu] + 1e-6))
                iv = np.flatnonzero((gv >= tlo[cv] - 1e-6) & (gv <= thi[cv] + 1e-6))
                if len(ju) == 0 or len(iv) == 0:
                    continue
                II, JJ = np.meshgrid(iv, ju, indexing="ij")
                o = np.empty((II.size, 3))
                o[:, cu] = gu[JJ.ravel()]
                o[:, cv] = gv[II.ravel()]
                o[:, a] = tlo[a] - 1.0
                dvec = np.zeros(3)
                dvec[a] = 1.0
                org_all.append(o)
                dir_all.append(np.broadcast_to(dvec, o.shape))
                dest.append(((n * 3 + a) * R + II.ravel()) * R + JJ.ravel())
            n = int(parent[n])
        if not org_all:
            continue
        org = np.ascontiguousarray(np.concatenate(org_all), dtype=np.float32)
        dirs = np.ascontiguousarray(np.concatenate(dir_all), dtype=np.float32)
        hit = scene.run(org, dirs) >= 0
        out.reshape(-1)[np.concatenate(dest)[hit]] = True
    return out


# ----------------------------------------------------------------------------- public
def node_silhouettes(
    vertices: np.ndarray,
    faces: np.ndarray,
    face_node: np.ndarray,
    parent: np.ndarray,
    resolution: int = 32,
    backend: str = "auto",
    frames: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Silhouettes of every node along the three canonical axes (App. A, LFD views).

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    face_node : (m,) int
        Deepest node owning each face; a node's geometry is its whole subtree.
    parent : (k,) int
        Parents in topological order.
    resolution : int
        ``R``: images are ``R x R``.
    backend : {"auto", "embree", "numpy"}
        See :func:`silhouette_backend`; both give the same images.
    frames : (centre (k, 3), diag (k,)), optional
        Per-node normalisation; default :func:`lfd_normalisation` of :func:`node_frames`.

    Returns
    -------
    (k, 3, R, R) bool
        ``out[n, a, i, j]``: node ``n`` seen along axis ``a``, row ``i`` and column ``j`` as in
        the module docstring.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    face_node = np.asarray(face_node, dtype=np.int64)
    parent = np.asarray(parent, dtype=np.int64)
    if resolution < 2:
        raise ValueError(f"resolution must be >= 2, got {resolution}")
    if frames is None:
        lo, hi, _ = node_frames(vertices, faces, face_node, parent)
        frames = lfd_normalisation(lo, hi)
    centre, diag = frames
    name = silhouette_backend(backend)
    if name == "embree":
        return _silhouettes_embree(vertices, faces, face_node, parent, centre, diag, resolution)
    return _silhouettes_numpy(vertices, faces, face_node, parent, centre, diag, resolution)
