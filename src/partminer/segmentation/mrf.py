"""The MRF labeler of Sec. 5.2 (Eq. ``eqn:mrfseg``), solved by alpha-beta swap (gco-wrapper).

    E(L) = sum_c -ln P(L_c) + lambda * sum_{(u,v) in E} w_uv td(L_u, L_v)

* **CC mode** — sites are connected components, ``w_uv = 1``, and ``E`` joins every component
  to its ``K = min(30, ceil(0.01 N_cc))`` nearest components (:func:`component_graph`).
  *Component distance* is the distance between the closest points of the two components,
  measured on ``cc_samples`` (8) area-weighted surface samples per component: candidates are
  the ``max(3K, K + 8)`` components nearest by sample centroid (cKDTree), and the distance of a
  candidate pair is the minimum over all pairs of their samples (:func:`component_distances`).
  It over-estimates the true closest-point distance by up to the sample spacing, and a large
  component whose centroid is far can be missed as a candidate.
* **Adjacency for grouping** — components are *adjacent* when dense surface samples of the two
  (10,000 over the surface, area-weighted, at least 4 per component) fall into the same or
  neighbouring cells of a grid of ``adjacency_tolerance`` x the bbox diagonal
  (:func:`adjacent_components`): closest points within one cell size are always adjacent,
  beyond 3.5 cell sizes never.
* **Face mode** — sites are faces; ``E`` joins faces whose centroids are among each other's K
  nearest (either direction) plus all faces sharing an edge, with the weight after
  ``eqn:mrfseg``: ``w_uv = lambda_t exp(-kappa1 2 phi/pi - d^2 / (2 (kappa2 d_r)^2))``,
  ``lambda_t = 10`` for faces sharing an edge else 1 (:func:`face_graph`).

gco works in integers: the unary ``-ln max(P, p_min)`` and ``lambda w_uv`` are multiplied by
``cost_scale`` (1000) and rounded; the label cost matrix is the integer tree distance ``td``
between leaves, so the integer energy is ``cost_scale`` times the real one up to rounding
(<= 0.5 per term). The cost matrix is checked (square, symmetric, zero diagonal, non-negative,
positive off the diagonal) before gco sees it, because gco aborts the whole process on a bad
one. gco is imported lazily, and the aliases it monkeypatches into numpy (``numpy.int``,
``numpy.float``, ``numpy.bool``) are removed again.
"""

from __future__ import annotations

import importlib
import logging
import math

import numpy as np
from scipy.spatial import cKDTree

from ..errors import ValidationError

log = logging.getLogger(__name__)


# ---------------------------------------------------------------------------- gco
_gco = None


def _import_gco():
    """Import gco without leaving its numpy aliases behind."""
    global _gco
    if _gco is None:
        had = {n: hasattr(np, n) for n in ("int", "float", "bool")}
        try:
            _gco = importlib.import_module("gco")
        except ImportError as e:  # pragma: no cover - gco is a dependency
            raise ImportError("the MRF needs gco-wrapper: pip install gco-wrapper") from e
        finally:
            for n, h in had.items():
                if not h and n in np.__dict__:
                    try:
                        delattr(np, n)
                    except AttributeError:
                        pass
    return _gco


def check_cost_matrix(cost: np.ndarray) -> np.ndarray:
    """Validate a label cost matrix for alpha-beta swap; returns it as int32.

    Raises
    ------
    ValidationError
        Not square, not integer-valued, not symmetric, non-zero diagonal, negative entries, or
        a zero off-diagonal entry (alpha-beta swap needs a semi-metric).
    """
    c = np.asarray(cost)
    problems = []
    if c.ndim != 2 or c.shape[0] != c.shape[1]:
        raise ValidationError("MRF cost matrix", [f"must be square, got shape {c.shape}"])
    if not np.isfinite(c).all() or not np.array_equal(c, np.round(c)):
        problems.append("must hold finite integers")
    if not np.array_equal(c, c.T):
        problems.append("must be symmetric")
    if np.any(np.diag(c) != 0):
        problems.append("must have a zero diagonal")
    if (c < 0).any():
        problems.append("must be non-negative")
    off = ~np.eye(len(c), dtype=bool)
    if (c[off] <= 0).any():
        problems.append("must be positive off the diagonal (a semi-metric)")
    if np.abs(c).max(initial=0) > 2**20:
        problems.append("entries too large for int32 energies")
    if problems:
        raise ValidationError("MRF cost matrix", problems)
    return c.astype(np.int32)


def energy(labels: np.ndarray, unary: np.ndarray, edges: np.ndarray, edge_weight: np.ndarray,
           cost: np.ndarray) -> float:
    """``sum_c unary[c, L_c] + sum_e w_e cost[L_u, L_v]`` (the MRF energy, any scale)."""
    labels = np.asarray(labels, dtype=np.int64)
    e = float(np.asarray(unary)[np.arange(len(labels)), labels].sum())
    if len(edges):
        e += float((np.asarray(edge_weight) * np.asarray(cost)[labels[edges[:, 0]],
                                                               labels[edges[:, 1]]]).sum())
    return e


def solve_mrf(unary: np.ndarray, edges: np.ndarray, edge_weight: np.ndarray, cost: np.ndarray,
              lam: float = 1.0, cost_scale: float = 1000.0, n_iter: int = -1,
              algorithm: str = "swap") -> np.ndarray:
    """Minimise ``sum_c unary[c, L_c] + lam sum_e w_e cost[L_u, L_v]`` by alpha-beta swap.

    Parameters
    ----------
    unary : (n, nl) float
        Unary costs (e.g. ``-ln P``); finite.
    edges : (e, 2) int
        Site pairs (any order; duplicates and self-loops are removed).
    edge_weight : (e,) float >= 0
    cost : (nl, nl) int
        Label cost (tree distance); see :func:`check_cost_matrix`.
    lam : float
    cost_scale : float
        Integer scale of the energies (see the module docstring).
    algorithm : "swap" (the paper) or "expansion"

    Returns
    -------
    (n,) int64 labels (column indices of ``unary``).
    """
    unary = np.asarray(unary, dtype=np.float64)
    n, nl = unary.shape
    if not np.isfinite(unary).all():
        raise ValidationError("MRF unary", ["must be finite (clip probabilities before -ln)"])
    c = check_cost_matrix(cost)
    if c.shape[0] != nl:
        raise ValidationError("MRF cost matrix", [f"is {c.shape[0]}x{c.shape[0]} for {nl} labels"])
    init = np.argmin(unary, axis=1)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    w = np.asarray(edge_weight, dtype=np.float64).reshape(-1)
    if len(w) != len(edges):
        raise ValidationError("MRF edges", [f"{len(edges)} edges but {len(w)} weights"])
    if (w < 0).any() or not np.isfinite(w).all():
        raise ValidationError("MRF edges", ["edge weights must be finite and >= 0"])
    if len(edges) and (edges.min() < 0 or edges.max() >= n):
        raise ValidationError("MRF edges", [f"site indices must lie in 0..{n - 1}"])
    edges, w = _canonical_edges(edges, w)
    wi = np.round(w * lam * cost_scale).astype(np.int64)
    keep = wi > 0
    edges, wi = edges[keep], wi[keep]
    if n <= 1 or nl <= 1 or len(edges) == 0:
        return init.astype(np.int64)
    ui = np.round((unary - unary.min(axis=1, keepdims=True)) * cost_scale).astype(np.int64)
    big = 2**31 - 1
    if ui.max() > big or wi.max() * int(c.max()) > big:
        raise ValidationError("MRF", ["integer energies overflow int32: lower cost_scale"])
    gco = _import_gco()
    gc = gco.GCO()
    gc.create_general_graph(n, nl, False)
    try:
        gc.set_data_cost(ui.astype(np.intc))
        gc.set_all_neighbors(edges[:, 0].astype(np.intc), edges[:, 1].astype(np.intc),
                             wi.astype(np.intc))
        gc.set_smooth_cost(c.astype(np.intc))
        if algorithm == "swap":
            gc.swap(n_iter)
        elif algorithm == "expansion":
            gc.expansion(n_iter)
        else:
            raise ValueError(f"algorithm must be 'swap' or 'expansion', got {algorithm!r}")
        labels = gc.get_labels().astype(np.int64)
    finally:
        gc.destroy_graph()
    return labels


def _canonical_edges(edges: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sort each pair (u < v), drop self-loops, merge duplicates keeping the largest weight."""
    if len(edges) == 0:
        return edges.reshape(0, 2), w[:0]
    e = np.sort(edges, axis=1)
    keep = e[:, 0] != e[:, 1]
    e, w = e[keep], w[keep]
    if len(e) == 0:
        return e, w
    n = int(e.max()) + 1
    key = e[:, 0] * n + e[:, 1]
    order = np.lexsort((-w, key))
    key, e, w = key[order], e[order], w[order]
    first = np.r_[True, key[1:] != key[:-1]]
    return e[first], w[first]


# ---------------------------------------------------------------------------- graphs
def neighbour_count(n: int, k_max: int = 30, k_fraction: float = 0.01) -> int:
    """``K = min(k_max, ceil(k_fraction * n))``, at most ``n - 1`` (Sec. 5.2)."""
    if n <= 1:
        return 0
    return int(min(k_max, math.ceil(k_fraction * n), n - 1))


def sample_components(vertices: np.ndarray, faces: np.ndarray, face_cc: np.ndarray,
                      n_per_cc: int = 24, rng=None, n_total: int = 10000
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted surface samples on every connected component.

    Component ``c`` gets ``max(n_per_cc, round(n_total * area_c / area))`` samples, so that
    large components are sampled densely enough for closest-point distances (the spacing of
    ``n_total`` samples over the whole surface) and small ones still get ``n_per_cc``.

    Returns
    -------
    points : (p, 3) float
    point_cc : (p,) int, sorted
    """
    from .. import geometry

    rng = np.random.default_rng(rng)
    face_cc = np.asarray(face_cc, dtype=np.int64)
    n_cc = int(face_cc.max()) + 1
    area = geometry.face_areas(vertices, faces)
    order = np.argsort(face_cc, kind="stable")
    a = area[order]
    cc_sorted = face_cc[order]
    cc_area = np.bincount(face_cc, weights=area, minlength=n_cc)
    flat = cc_area[cc_sorted] <= 0  # zero-area components: sample their faces uniformly
    a = np.where(flat, 1.0, a)
    cum = np.cumsum(a)
    start = np.searchsorted(cc_sorted, np.arange(n_cc), side="left")
    end = np.searchsorted(cc_sorted, np.arange(n_cc), side="right")
    base = np.where(start > 0, cum[np.maximum(start - 1, 0)], 0.0)
    tot = cum[end - 1] - base
    total_area = cc_area.sum()
    share = cc_area / total_area if total_area > 0 else np.full(n_cc, 1.0 / n_cc)
    counts = np.maximum(int(n_per_cc), np.round(n_total * share).astype(np.int64))
    point_cc = np.repeat(np.arange(n_cc), counts)
    u = base[point_cc] + rng.random(len(point_cc)) * tot[point_cc]
    pos = np.searchsorted(cum, u, side="right")
    pos = np.clip(pos, start[point_cc], end[point_cc] - 1)
    fi = order[pos]
    r1 = np.sqrt(rng.random(len(fi)))
    r2 = rng.random(len(fi))
    v = np.asarray(vertices)[np.asarray(faces)[fi]]
    pts = (1 - r1)[:, None] * v[:, 0] + (r1 * (1 - r2))[:, None] * v[:, 1] + (r1 * r2)[:, None] * v[:, 2]
    return pts, point_cc


def component_distances(points: np.ndarray, point_cc: np.ndarray, n_cc: int, k: int,
                        candidates: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest other components of every component, by closest samples.

    Two stages: candidate components are the ``candidates`` (default ``max(3k, k + 8)``)
    nearest by sample centroid (cKDTree); for each candidate pair the distance is the minimum
    over all pairs of their samples (vectorised in chunks); the ``k`` smallest are kept.

    Parameters
    ----------
    points : (p, 3) float
    point_cc : (p,) int
        Component of each sample (every component needs at least one).

    Returns
    -------
    pairs : (q, 2) int
        Directed pairs ``(a, b)``, ``a != b``, sorted by ``a`` then distance.
    dist : (q,) float
    """
    point_cc = np.asarray(point_cc, dtype=np.int64)
    if n_cc <= 1 or k <= 0:
        return np.zeros((0, 2), np.int64), np.zeros(0)
    k = min(k, n_cc - 1)
    kc = min(n_cc - 1, candidates if candidates is not None else max(3 * k, k + 8))
    # samples as an (n_cc, S, 3) array: components with fewer samples repeat theirs
    order = np.argsort(point_cc, kind="stable")
    cnt = np.bincount(point_cc, minlength=n_cc)
    if (cnt == 0).any():
        raise ValidationError("component distances", ["every component needs a sample"])
    S = int(cnt.max())
    start = np.r_[0, np.cumsum(cnt)[:-1]]
    idx = order[start[:, None] + (np.arange(S)[None, :] % cnt[:, None])]
    P = np.asarray(points, dtype=np.float64)[idx]  # (n_cc, S, 3)
    cen = P.mean(axis=1)
    _, j = cKDTree(cen).query(cen, kc + 1)
    j = j.reshape(n_cc, -1)
    a = np.repeat(np.arange(n_cc), j.shape[1])
    b = j.ravel()
    keep = (a != b) & (b < n_cc)
    a, b = a[keep], b[keep]
    # per coordinate (n_cc, S) arrays: three broadcast differences instead of a reduction over
    # a trailing axis of length 3 (3x faster)
    coords = [np.ascontiguousarray(P[:, :, ax]) for ax in range(3)]
    d = np.empty(len(a))
    chunk = max(1, 1_000_000 // (S * S))
    for s0 in range(0, len(a), chunk):  # chunks of pairs, vectorised inside
        aa, bb = a[s0:s0 + chunk], b[s0:s0 + chunk]
        dd = None
        for X in coords:
            diff = X[aa][:, :, None] - X[bb][:, None, :]
            diff *= diff
            dd = diff if dd is None else np.add(dd, diff, out=dd)
        d[s0:s0 + chunk] = dd.reshape(len(aa), -1).min(axis=1)
    d = np.sqrt(d)
    o = np.lexsort((d, a))
    a, b, d = a[o], b[o], d[o]
    first = np.searchsorted(a, a, side="left")
    rank = np.arange(len(a)) - first
    sel = rank < k
    return np.stack([a[sel], b[sel]], axis=1), d[sel]


def _min_per_pair(a, b, d, n):
    key = a * n + b
    order = np.lexsort((d, key))
    key, d = key[order], d[order]
    first = np.r_[True, key[1:] != key[:-1]] if len(key) else np.zeros(0, bool)
    key, d = key[first], d[first]
    return key // n, key % n, d


def adjacent_components(points: np.ndarray, point_cc: np.ndarray, h: float) -> np.ndarray:
    """Component pairs with samples in the same or neighbouring grid cells of size ``h``.

    Two samples closer than ``h`` always fall in neighbouring cells, and samples in
    neighbouring cells are less than ``2 sqrt(3) h`` apart: pairs whose closest samples are
    within ``h`` are always found, pairs farther than ``3.5 h`` never.

    Returns
    -------
    (p, 2) int, ``u < v``, sorted.
    """
    import pandas as pd

    point_cc = np.asarray(point_cc, dtype=np.int64)
    if len(points) == 0 or h <= 0:
        return np.zeros((0, 2), np.int64)
    cell = np.floor((points - points.min(axis=0)) / h).astype(np.int64) + 1
    dims = cell.max(axis=0) + 2
    key = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    occ = pd.DataFrame({"key": key, "cc": point_cc}).drop_duplicates()
    out = []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                off = (dx * dims[1] + dy) * dims[2] + dz
                if off < 0:
                    continue  # each unordered cell pair once (self cell: off == 0)
                sh = occ.assign(key=occ["key"].to_numpy() + off)
                mg = occ.merge(sh, on="key", suffixes=("_a", "_b"))
                a, b = mg["cc_a"].to_numpy(), mg["cc_b"].to_numpy()
                out.append(np.stack([a, b], axis=1)[a != b])
    pairs = np.concatenate(out) if out else np.zeros((0, 2), np.int64)
    pairs, _ = _canonical_edges(pairs, np.zeros(len(pairs)))
    return pairs


def component_graph(vertices: np.ndarray, faces: np.ndarray, face_cc: np.ndarray,
                    k_max: int = 30, k_fraction: float = 0.01, n_samples: int = 24,
                    rng=None, adjacency_distance: float | None = None,
                    adjacency_samples: int = 10000):
    """The CC-mode edge set of Eq. ``eqn:mrfseg`` (see the module docstring).

    Parameters
    ----------
    n_samples : int
        Samples per component for the K-nearest distances.
    adjacency_distance : float, optional
        Also return the *adjacent* component pairs for grouping (:func:`adjacent_components`
        on ``adjacency_samples`` area-weighted samples, at least 4 per component, with cells of
        this size). The MRF's K is often 1, too few to find every touching neighbour.

    Returns
    -------
    edges : (e, 2) int
        Undirected component pairs, ``u < v``, sorted.
    dist : (e,) float
        Closest-sample distance of each pair.
    K : int
    adjacency : (p, 2) int
        Only when ``adjacency_distance`` is given.
    """
    rng = np.random.default_rng(rng)
    face_cc = np.asarray(face_cc, dtype=np.int64)
    n_cc = int(face_cc.max()) + 1 if len(face_cc) else 0
    K = neighbour_count(n_cc, k_max, k_fraction)
    empty = np.zeros((0, 2), np.int64)
    if K == 0:
        e, d = empty, np.zeros(0)
    else:
        pts, pcc = sample_components(vertices, faces, face_cc, n_samples, rng, n_total=0)
        pairs, dist = component_distances(pts, pcc, n_cc, K)
        e, nd = _canonical_edges(pairs, -dist)  # keep the smallest distance per pair
        d = -nd
    if adjacency_distance is None:
        return e, d, K
    if n_cc <= 1:
        return e, d, K, empty
    pts, pcc = sample_components(vertices, faces, face_cc, 4, rng, n_total=adjacency_samples)
    return e, d, K, adjacent_components(pts, pcc, adjacency_distance)


def face_graph(centroids: np.ndarray, normals: np.ndarray, adjacency: np.ndarray | None = None,
               k_max: int = 30, k_fraction: float = 0.01, kappa1: float = 5.0,
               kappa2: float = 2.5, lambda_t: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """The face-mode edge set and weights (the edge term after Eq. ``eqn:mrfseg``).

    Parameters
    ----------
    centroids, normals : (m, 3) float
    adjacency : (a, 2) int, optional
        Faces sharing an edge (get ``lambda_t``; also added when not K-nearest).

    Returns
    -------
    edges : (e, 2) int, ``u < v``
    weight : (e,) float
        ``lambda_t exp(-kappa1 2 phi / pi - d^2 / (2 (kappa2 d_r)^2))``.
    """
    c = np.asarray(centroids, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    m = len(c)
    K = neighbour_count(m, k_max, k_fraction)
    parts = []
    d_r = 0.0
    if m >= 2:
        tree = cKDTree(c)
        d, j = tree.query(c, max(K, 1) + 1)
        d, j = d.reshape(m, -1), j.reshape(m, -1)
        # d_r: mean distance from a face centroid to its nearest other centroid
        d1 = np.where(j[:, 0] == np.arange(m), d[:, 1], d[:, 0])
        d_r = float(d1.mean())
        if K > 0:
            src = np.repeat(np.arange(m), j.shape[1])
            dst = j.ravel()
            parts.append(np.stack([src, dst], axis=1))
    adj = np.zeros((0, 2), np.int64) if adjacency is None else np.asarray(adjacency, np.int64).reshape(-1, 2)
    parts.append(adj)
    e = np.concatenate(parts) if parts else np.zeros((0, 2), np.int64)
    e, _ = _canonical_edges(e, np.zeros(len(e)))
    if len(e) == 0:
        return e, np.zeros(0)
    cosang = np.clip((nrm[e[:, 0]] * nrm[e[:, 1]]).sum(axis=1), -1.0, 1.0)
    phi = np.arccos(cosang)
    dist2 = ((c[e[:, 0]] - c[e[:, 1]]) ** 2).sum(axis=1)
    scale = 2 * (kappa2 * d_r) ** 2
    w = np.exp(-kappa1 * 2 * phi / np.pi - (dist2 / scale if scale > 0 else 0.0))
    lt = np.ones(len(e))
    if len(adj):
        a = np.sort(adj, axis=1)
        n = m
        shared = np.isin(e[:, 0] * n + e[:, 1], a[:, 0] * n + a[:, 1])
        lt[shared] = lambda_t
    return e, lt * w


def label_cost(td: np.ndarray, leaves: np.ndarray) -> np.ndarray:
    """The pairwise label cost ``td(L_u, L_v)`` over the leaf labels (int32, checked)."""
    return check_cost_matrix(np.asarray(td)[np.ix_(leaves, leaves)])


def unary_from_proba(p: np.ndarray, min_probability: float = 1e-6) -> np.ndarray:
    """``-ln max(P, p_min)``."""
    return -np.log(np.maximum(np.asarray(p, dtype=np.float64), min_probability))
