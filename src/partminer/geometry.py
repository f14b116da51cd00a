"""Vectorised mesh operations: normals, areas, centroids, welding, connected components,
edge adjacency, area-weighted surface sampling and the canonical frame.

The canonical frame
-------------------
Every :class:`~partminer.scene.Shape` that partminer stores lives in one frame (the paper assumes
consistently oriented shapes, Sec. 3): right-handed, **+Y up** (:data:`UP_AXIS`), **+Z front**
(glTF's convention, which is also ShapeNetCore's up axis), the axis-aligned bounding box centred at
the origin, and a bounding-box diagonal of 1. Readers bring files into this frame and store the
4x4 matrix that maps canonical coordinates back to the file's coordinates.

All functions take plain arrays (``vertices (n, 3) float``, ``faces (m, 3) int``) so they can be
used without the containers.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

#: index of the up axis in the canonical frame (+Y)
UP_AXIS = 1
#: index of the front axis in the canonical frame (+Z)
FRONT_AXIS = 2
#: default weld tolerance, relative to the bounding-box diagonal
WELD_TOLERANCE = 1e-5


def scatter_add(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Row sums by group: ``out[g] = Σ_{i: index[i] = g} values[i]`` (``np.add.at`` semantics).

    One ``np.bincount`` over ``index · C + column`` instead of the slow ``np.add.at``.

    Parameters
    ----------
    index : (m,) int
        Group of every row, in ``0..n-1``.
    values : (m,) or (m, C) float or int
    n : int
        Number of groups.

    Returns
    -------
    (n,) or (n, C) float64 (int64 when ``values`` is an integer array).
    """
    index = np.asarray(index, dtype=np.int64).reshape(-1)
    v = np.asarray(values)
    integer = v.dtype.kind in "iub"
    if v.ndim == 1:
        out = np.bincount(index, weights=v.astype(np.float64), minlength=n)[:n]
    else:
        c = v.shape[1]
        key = (index[:, None] * c + np.arange(c)[None, :]).reshape(-1)
        out = np.bincount(key, weights=v.astype(np.float64).reshape(-1),
                          minlength=n * c)[:n * c].reshape(n, c)
    return np.rint(out).astype(np.int64) if integer else out


def count_pairs(a: np.ndarray, b: np.ndarray, na: int, nb: int,
                weights: np.ndarray | None = None) -> np.ndarray:
    """``C[i, j]`` = number (or weight sum) of items with ``a == i`` and ``b == j``; (na, nb)."""
    a = np.asarray(a, np.int64).reshape(-1)
    b = np.asarray(b, np.int64).reshape(-1)
    w = None if weights is None else np.asarray(weights, np.float64).reshape(-1)
    c = np.bincount(a * nb + b, weights=w, minlength=na * nb)[:na * nb].reshape(na, nb)
    return c.astype(np.int64) if w is None else c


def face_cross(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Un-normalised face normals.

    Returns
    -------
    cross : (m, 3) float
        ``(v1 - v0) x (v2 - v0)``; its norm is twice the face area.
    """
    v = vertices[faces]
    return np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Triangle areas, ``(m,) float``."""
    return 0.5 * np.linalg.norm(face_cross(vertices, faces), axis=1)


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit face normals, ``(m, 3) float``; zero for degenerate faces."""
    c = face_cross(vertices, faces)
    n = np.linalg.norm(c, axis=1, keepdims=True)
    return np.divide(c, n, out=np.zeros_like(c), where=n > 0)


def face_centroids(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Face centroids, ``(m, 3) float``."""
    return vertices[faces].mean(axis=1)


def bbox_diagonal(vertices: np.ndarray) -> float:
    """Length of the axis-aligned bounding-box diagonal (0 for an empty array)."""
    if len(vertices) == 0:
        return 0.0
    return float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))


def weld_vertices(vertices: np.ndarray, tolerance: float | None = None) -> np.ndarray:
    """Map every vertex to a representative of its group of coincident vertices.

    Two vertices are merged when they are closer than ``tolerance`` (absolute; default
    :data:`WELD_TOLERANCE` times the bounding-box diagonal); merging is transitive.

    Returns
    -------
    rep : (n,) int
        ``rep[i]`` is the smallest index of the vertices merged with ``i``.
    """
    n = len(vertices)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    if tolerance is None:
        tolerance = WELD_TOLERANCE * max(bbox_diagonal(vertices), 1e-12)
    pairs = cKDTree(vertices).query_pairs(r=tolerance, output_type="ndarray")
    if len(pairs) == 0:
        return np.arange(n, dtype=np.int64)
    g = sparse.coo_matrix(
        (np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n)
    )
    _, lab = csgraph.connected_components(g, directed=False)
    # representative = smallest vertex index of each group
    rep_of_label = np.full(lab.max() + 1, n, dtype=np.int64)
    np.minimum.at(rep_of_label, lab, np.arange(n, dtype=np.int64))
    return rep_of_label[lab]


def connected_components(
    vertices: np.ndarray, faces: np.ndarray, tolerance: float | None = None
) -> np.ndarray:
    """Connected components of a triangle soup after welding coincident vertices.

    Faces are connected when they share a (welded) vertex. Component ids are numbered in order
    of each component's first face, so the result is deterministic.

    Returns
    -------
    face_cc : (m,) int
    """
    m = len(faces)
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    rep = weld_vertices(vertices, tolerance)
    f = rep[faces]
    n = len(vertices)
    rows = np.repeat(np.arange(m), 3)
    inc = sparse.coo_matrix((np.ones(3 * m, dtype=np.int8), (rows, f.ravel())), shape=(m, n))
    # bipartite face-vertex graph: faces 0..m-1, vertices m..m+n-1
    g = sparse.bmat([[None, inc], [inc.T, None]], format="csr")
    _, lab = csgraph.connected_components(g, directed=False)
    lab = lab[:m]
    # renumber by first occurrence
    _, first = np.unique(lab, return_index=True)
    order = np.argsort(first)
    remap = np.empty(lab.max() + 1, dtype=np.int64)
    remap[np.unique(lab)[order]] = np.arange(len(order))
    return remap[lab]


def edge_adjacency(
    vertices: np.ndarray, faces: np.ndarray, tolerance: float | None = None
) -> np.ndarray:
    """Pairs of faces that share an edge (after welding).

    Returns
    -------
    pairs : (e, 2) int
        Each unordered pair once, ``pairs[:, 0] < pairs[:, 1]``, sorted lexicographically.
        An edge shared by more than two faces (non-manifold) yields every pair.
    """
    m = len(faces)
    if m == 0:
        return np.zeros((0, 2), dtype=np.int64)
    rep = weld_vertices(vertices, tolerance)
    f = rep[faces]
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    fid = np.tile(np.arange(m), 3)
    keep = e[:, 0] != e[:, 1]
    e, fid = e[keep], fid[keep]
    order = np.lexsort((fid, e[:, 1], e[:, 0]))
    e, fid = e[order], fid[order]
    same = np.all(e[1:] == e[:-1], axis=1)
    # group boundaries of identical edges
    starts = np.flatnonzero(np.concatenate([[True], ~same]))
    counts = np.diff(np.concatenate([starts, [len(e)]]))
    out = []
    # the common case (manifold): exactly two faces per edge
    two = starts[counts == 2]
    if len(two):
        out.append(np.stack([fid[two], fid[two + 1]], axis=1))
    for s, c in zip(starts[counts > 2], counts[counts > 2]):  # rare non-manifold edges
        ids = fid[s : s + c]
        iu = np.triu_indices(c, 1)
        out.append(np.stack([ids[iu[0]], ids[iu[1]]], axis=1))
    if not out:
        return np.zeros((0, 2), dtype=np.int64)
    pairs = np.concatenate(out)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    pairs.sort(axis=1)
    return np.unique(pairs, axis=0).astype(np.int64)


def sample_surface(
    vertices: np.ndarray,
    faces: np.ndarray,
    n: int,
    rng: np.random.Generator | int | None = None,
    face_weights: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted uniform sampling of points on the surface.

    Parameters
    ----------
    face_weights : (m,) float, optional
        Multiplies the area weights (e.g. a mask selecting a part).

    Returns
    -------
    points : (n, 3) float
    face_index : (n,) int
        The face each point lies on.
    """
    rng = np.random.default_rng(rng)
    w = face_areas(vertices, faces)
    if face_weights is not None:
        w = w * face_weights
    total = w.sum()
    if len(faces) == 0 or total <= 0:
        raise ValueError("cannot sample a surface with zero total area")
    cdf = np.cumsum(w) / total
    fi = np.searchsorted(cdf, rng.random(n), side="right")
    fi = np.minimum(fi, len(faces) - 1)
    r1 = np.sqrt(rng.random(n))
    r2 = rng.random(n)
    v = vertices[faces[fi]]
    pts = (
        (1 - r1)[:, None] * v[:, 0] + (r1 * (1 - r2))[:, None] * v[:, 1] + (r1 * r2)[:, None] * v[:, 2]
    )
    return pts, fi.astype(np.int64)


def normalization_matrix(vertices: np.ndarray) -> np.ndarray:
    """4x4 similarity that centres the bounding box at the origin and scales its diagonal to 1."""
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    diag = float(np.linalg.norm(hi - lo))
    s = 1.0 / diag if diag > 0 else 1.0
    t = np.eye(4)
    t[:3, :3] *= s
    t[:3, 3] = -s * (lo + hi) / 2
    return t


def apply_transform(vertices: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Apply a 4x4 affine transform to ``(n, 3)`` points."""
    return vertices @ matrix[:3, :3].T + matrix[:3, 3]


def drop_bad_faces(faces: np.ndarray, vertices: np.ndarray) -> tuple[np.ndarray, dict]:
    """Indices of faces to keep after dropping degenerate and duplicate triangles.

    A face is degenerate when two of its vertex indices coincide or its area is zero; a face
    is a duplicate of an earlier one when it has the same three vertex indices (in any order).

    Returns
    -------
    keep : (m',) int
        Indices into ``faces`` of the faces kept, in their original order.
    counts : dict
        ``{"degenerate": int, "duplicate": int}``.
    """
    m = len(faces)
    if m == 0:
        return np.zeros(0, dtype=np.int64), {"degenerate": 0, "duplicate": 0}
    f = np.sort(faces, axis=1)
    degen = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2])
    degen |= face_areas(vertices, faces) <= 0
    idx = np.flatnonzero(~degen)
    _, first = np.unique(f[idx], axis=0, return_index=True)
    keep = np.sort(idx[first])
    return keep.astype(np.int64), {
        "degenerate": int(degen.sum()),
        "duplicate": int(len(idx) - len(keep)),
    }
