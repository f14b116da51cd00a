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

:func:`silhouette_backend` tells which one ``"auto"`` picks (``"numpy"``, measured faster).
Embree is used only where asked for (``backend="embree"``), and then really used: embreex is
imported directly, never trimesh's fallback intersector.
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
    except Exception:  # noqa: BLE001 -- ImportError, or a broken binary wheel
        return False
    return True


def silhouette_backend(requested: str = "auto") -> str:
    """The back end that :func:`node_silhouettes` will use.

    Parameters
    ----------
    requested : {"auto", "embree", "numpy"}
        ``"auto"`` is the faster one, which measured on every shape size we tried (1k to 650k
        faces; ``benchmarks/bench_part_features.py``) is ``"numpy"``: one Embree scene per
        owner node costs about 0.5 ms to build, more than rasterizing its faces. Both back ends
        give the same images (a test asserts it), so the choice only changes the speed.

    Raises
    ------
    ValueError
        For an unknown name, or ``"embree"`` when embreex is not installed.
    """
    if requested not in _BACKENDS:
        raise ValueError(f"silhouette back end must be one of {_BACKENDS}, got {requested!r}")
    if requested == "embree":
        if not has_embree():
            raise ValueError(
                "silhouette back end 'embree' needs the embreex package (pip install embreex); "
                "use backend='numpy' or 'auto'"
            )
        return "embree"
    return "numpy"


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
    lo = np.full((k, 3), np.inf)
    hi = np.full((k, 3), -np.inf)
    if len(faces):
        fmin, fmax = _face_bounds(vertices[faces])
        # per owner node: sort faces by node once, reduce contiguous runs
        order = np.argsort(face_node, kind="stable")
        owners, starts = np.unique(face_node[order], return_index=True)
        lo[owners] = np.minimum.reduceat(fmin[order], starts, axis=0)
        hi[owners] = np.maximum.reduceat(fmax[order], starts, axis=0)
    for i in range(k - 1, 0, -1):  # k-sized, bottom-up (topological order)
        p = parent[i]
        np.minimum(lo[p], lo[i], out=lo[p])
        np.maximum(hi[p], hi[i], out=hi[p])
    has = np.isfinite(lo[:, 0])
    return lo, hi, has


def _face_bounds(tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-face min and max corner of ``(m, 3, d)`` triangles (element-wise, no slow axis-1 reduce)."""
    lo = np.minimum(np.minimum(tri[:, 0], tri[:, 1]), tri[:, 2])
    hi = np.maximum(np.maximum(tri[:, 0], tri[:, 1]), tri[:, 2])
    return lo, hi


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


def geometry_representative(face_node: np.ndarray, parent: np.ndarray) -> np.ndarray:
    """For every node, the node of identical geometry found by following wrappers down.

    A wrapper owns no face and has exactly one child, so its subtree geometry (and any feature of
    it) is its child's. Artist scene graphs have many such nodes, often high in the tree where
    they cover many faces; computing them once saves work, never changes a value.

    Returns
    -------
    (k,) int
        ``rep[n]`` is ``n`` for nodes that are not wrappers, else ``rep`` of the only child.
    """
    k = len(parent)
    own = np.bincount(face_node, minlength=k)[:k]
    kids = np.flatnonzero(parent >= 0)
    nchild = np.bincount(parent[kids], minlength=k)
    only = np.full(k, -1, dtype=np.int64)
    single = nchild[parent[kids]] == 1
    only[parent[kids][single]] = kids[single]
    wrapper = (nchild == 1) & (own == 0)
    rep = np.arange(k, dtype=np.int64)
    for n in np.flatnonzero(wrapper)[::-1].tolist():  # wrappers only; children first
        rep[n] = rep[only[n]]
    return rep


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
def _pixel_range(lo: np.ndarray, hi: np.ndarray, R: int) -> tuple[np.ndarray, np.ndarray]:
    """First and last pixel centre (integer coordinate) inside ``[lo, hi]``, clipped to the image."""
    first = np.maximum(np.ceil(lo - EDGE_TOLERANCE), 0).astype(np.int64)
    last = np.minimum(np.floor(hi + EDGE_TOLERANCE), R - 1).astype(np.int64)
    return first, last


def _draw(x, y, tgt, c0, c1, r0, r1, out_flat, R):
    """Draw 2-D triangles (pixel units) whose pixel bounding boxes are non-empty.

    ``x, y`` are ``(t, 3)`` corner coordinates; ``c0..c1`` and ``r0..r1`` the pixel columns and
    rows their bounding boxes span; ``out_flat`` the ``(n_targets * R * R,)`` bool output.
    """
    if len(x) == 0:
        return
    nxt = [1, 2, 0]
    # edge a->b: e(p) = (bx-ax)(py-ay) - (by-ay)(px-ax) = A*px + B*py + C, oriented so that the
    # inside is e >= 0, then shifted by the tolerance
    A = -(y[:, nxt] - y)
    B = x[:, nxt] - x
    C = (y[:, nxt] - y) * x - (x[:, nxt] - x) * y
    area2 = B[:, 0] * (y[:, 2] - y[:, 0]) - (x[:, 2] - x[:, 0]) * (y[:, 1] - y[:, 0])
    sgn = np.sign(area2)[:, None]
    A, B, C = A * sgn, B * sgn, C * sgn
    C = C + EDGE_TOLERANCE * (np.abs(A) + np.abs(B))
    live = area2 != 0  # zero-area (edge-on) triangles cover nothing
    # fast path: the bounding box holds a single pixel centre (most triangles of fine meshes)
    one = live & (c0 == c1) & (r0 == r1)
    if one.any():
        i = np.flatnonzero(one)
        px, py = c0[i], r0[i]
        e = A[i] * px[:, None] + B[i] * py[:, None] + C[i]
        inside = (e[:, 0] >= 0) & (e[:, 1] >= 0) & (e[:, 2] >= 0)
        i = i[inside]
        out_flat[(tgt[i] * R + r0[i]) * R + c0[i]] = True
    many = np.flatnonzero(live & ~one)
    if len(many) == 0:
        return
    A, B, C = A[many], B[many], C[many]
    tg, rs, cmin, cmax = tgt[many], r0[many], c0[many], c1[many]
    nrow = (r1 - r0 + 1)[many]
    n_targets = len(out_flat) // (R * R)
    cover = np.zeros(n_targets * R * (R + 1), dtype=np.int32)
    csum = np.cumsum(nrow)
    start = 0
    while start < len(many):  # chunks of bounded size
        base = csum[start - 1] if start else 0
        stop = max(int(np.searchsorted(csum, base + _CHUNK, side="right")), start + 1)
        n = nrow[start:stop]
        t = np.repeat(np.arange(start, stop), n)
        first = np.cumsum(n) - n
        row = rs[t] + (np.arange(len(t)) - np.repeat(first, n))
        Ah = A[t]
        D = B[t] * row[:, None] + C[t]  # row's constraint on px: A*px + D >= 0
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = -D / Ah
        lo_b = np.where(Ah > 0, bound, -np.inf)
        lo_b = np.maximum(np.maximum(lo_b[:, 0], lo_b[:, 1]), lo_b[:, 2])
        hi_b = np.where(Ah < 0, bound, np.inf)
        hi_b = np.minimum(np.minimum(hi_b[:, 0], hi_b[:, 1]), hi_b[:, 2])
        fo = (Ah != 0) | (D >= 0)
        flat_ok = fo[:, 0] & fo[:, 1] & fo[:, 2]
        xl = np.maximum(np.ceil(lo_b), cmin[t])
        xr = np.minimum(np.floor(hi_b), cmax[t])
        ok = flat_ok & (xl <= xr)
        if ok.any():
            base_idx = (tg[t[ok]] * R + row[ok]) * (R + 1)
            cover += np.bincount(base_idx + xl[ok].astype(np.int64), minlength=len(cover)).astype(np.int32)
            cover -= np.bincount(base_idx + xr[ok].astype(np.int64) + 1,
                                 minlength=len(cover)).astype(np.int32)
        start = stop
    filled = cover.reshape(n_targets, R, R + 1).cumsum(axis=2)[:, :, :R] > 0
    out_flat |= filled.reshape(-1)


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
    out = np.zeros(n_targets * R * R, dtype=bool)
    tri = np.asarray(tri, dtype=np.float64).reshape(-1, 3, 2)
    target = np.asarray(target, dtype=np.int64)
    x, y = tri[..., 0], tri[..., 1]
    (xlo, ylo), (xhi, yhi) = (b.T for b in _face_bounds(tri))
    c0, c1 = _pixel_range(xlo, xhi, R)
    r0, r1 = _pixel_range(ylo, yhi, R)
    i = np.flatnonzero((c1 >= c0) & (r1 >= r0))
    _draw(x[i], y[i], target[i], c0[i], c1[i], r0[i], r1[i], out, R)
    return out.reshape(n_targets, R, R)


def _silhouettes_numpy(vertices, faces, face_node, parent, centre, diag, resolution, distinct):
    k = len(parent)
    R = int(resolution)
    out = np.zeros(k * 3 * R * R, dtype=bool)
    tri = vertices[faces]  # (m, 3, 3), global frame
    fmin, fmax = _face_bounds(tri)
    fidx_all, node_all = _ancestor_pairs(face_node, parent)
    keep = distinct[node_all]  # wrappers are copied from their child afterwards
    fidx_all, node_all = fidx_all[keep], node_all[keep]
    for c in range(0, len(fidx_all), _CHUNK):  # bounded memory for huge meshes
        fidx, node = fidx_all[c : c + _CHUNK], node_all[c : c + _CHUNK]
        # node frame -> pixel units: (x - c) / d in [-0.5, 0.5] -> (u + 0.5) * R - 0.5
        s = R / diag[node]
        off = (R / 2 - 0.5) - centre[node] * s[:, None]  # (t, 3)
        # per-axis pixel ranges of every (face, node) pair's bounding box (shared by the views)
        p0, p1 = _pixel_range(fmin[fidx] * s[:, None] + off, fmax[fidx] * s[:, None] + off, R)
        ok = p1 >= p0
        for a, (cu, cv) in enumerate(VIEW_AXES):
            sel = np.flatnonzero(ok[:, cu] & ok[:, cv])  # drops pairs between pixel centres
            if len(sel) == 0:
                continue
            f = fidx[sel]
            ss = s[sel][:, None]
            x = tri[f, :, cu] * ss + off[sel, cu][:, None]
            y = tri[f, :, cv] * ss + off[sel, cv][:, None]
            _draw(x, y, node[sel] * 3 + a, p0[sel, cu], p1[sel, cu], p0[sel, cv], p1[sel, cv], out, R)
    return out.reshape(k, 3, R, R)


# ----------------------------------------------------------------------------- embree
def _silhouettes_embree(vertices, faces, face_node, parent, centre, diag, resolution, distinct):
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
        tlo, thi = (b.min(axis=0) if j == 0 else b.max(axis=0) for j, b in enumerate(_face_bounds(tri_d)))
        scene = rtcore_scene.EmbreeScene()
        TriangleMesh(scene, np.ascontiguousarray(tri_d, dtype=np.float32))
        org_all, dir_all, dest = [], [], []
        n = d
        while n >= 0:
            if not distinct[n]:  # a wrapper: copied from its child afterwards
                n = int(parent[n])
                continue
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
    rep = geometry_representative(face_node, parent)
    distinct = rep == np.arange(len(parent))
    name = silhouette_backend(backend)
    fn = _silhouettes_embree if name == "embree" else _silhouettes_numpy
    out = fn(vertices, faces, face_node, parent, centre, diag, resolution, distinct)
    if not distinct.all():
        out = out[rep]
    return out
