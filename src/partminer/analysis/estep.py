"""E-step and M kernels of the part-based analysis (Sec. 4.2, App. C), on plain arrays.

* :func:`e_step`: the coordinate-descent update of App. ``app:pupdate`` for all nodes of one tree
  depth at once, which is exactly sequential coordinate descent in topological order;
  :func:`e_step_naive` is its per-node reference.
* :func:`m_statistics`, :func:`normc`, :func:`optimal_m`: the sufficient statistics of M and the
  closed form of Eq. ``eqn:optm``.
"""

from __future__ import annotations

import numpy as np

from ..geometry import scatter_add


def tree_levels(parent: np.ndarray, depth: np.ndarray) -> list[np.ndarray]:
    """Node indices per depth ``1, 2, ...`` (roots excluded: their label is fixed)."""
    order = np.argsort(depth, kind="stable")
    ds = depth[order]
    cuts = np.searchsorted(ds, np.arange(1, int(depth.max()) + 2))
    return [order[cuts[i]:cuts[i + 1]] for i in range(len(cuts) - 1)]


# ============================================================================ E-step kernels
def edge_weights(parent, mode: str = "one") -> np.ndarray:
    """(n,) weight of every node's edge to its parent in Em and in M's statistics (0 for roots).

    ``"one"`` (the paper): every parent-child edge counts once. ``"inverse_children"`` (beyond
    the paper): an edge counts ``1 / (number of children of the parent)``, so each inner node
    carries one unit of evidence about its children whether the artist exported the part as one
    mesh or exploded it into hundreds of fragments.
    """
    parent = np.asarray(parent, np.int64)
    nr = parent >= 0
    if mode == "one":
        return nr.astype(np.float64)
    if mode != "inverse_children":
        raise ValueError(f"edge weight mode must be 'one' or 'inverse_children', got {mode!r}")
    nch = np.bincount(parent[nr], minlength=len(parent)).astype(np.float64)
    w = np.zeros(len(parent))
    w[nr] = 1.0 / nch[parent[nr]]
    return w


def edge_weight_arg(parent, mode: str):
    """The ``weight`` argument of the kernels for ``mode``: None for the paper's ``"one"``
    (the kernels then skip the multiplication), else :func:`edge_weights`."""
    return None if mode == "one" else edge_weights(parent, mode)


def e_step(dist, parent, levels, log_m, lam_c, lam_m, p0, n_sweeps=5, fixed=None, weight=None):
    """Coordinate descent on ``λc Ec + λm Em − H`` over p (Eq. ``eqn:clustering``, App. C).

    Parameters
    ----------
    dist : (n, L) float
        ``||f(x_n) − c_k||_1`` for labels ``k = 1..D`` (column 0, the root label, is ignored).
    parent : (n,) int
        Parent of every node (local index), ``-1`` for roots.
    levels : list of (m_d,) int
        Non-root nodes per depth 1, 2, ... (:func:`tree_levels`).
    log_m : (L, L) float
        ``ln M``; ``M[u, v]`` = P(parent label u | child label v).
    lam_c, lam_m : float
    p0 : (n, L) float
        Starting probabilities; root rows must be one-hot at label 0.
    n_sweeps : int
        Number of passes over all coordinates (the paper: 5).
    fixed : (n,) int, optional
        Beyond the paper (``tag_clamp``): a label ``>= 1`` fixes that node's row to one-hot at
        it (the node is not updated, its neighbours read the fixed row); ``-1`` = free.
    weight : (n,) float, optional
        Weight of every node's edge to its parent in Em (:func:`edge_weights`); None = 1 (the
        paper).

    Returns
    -------
    p : (n, L) float64
        Updated probabilities (a copy). One sweep equals updating the nodes one at a time in
        topological order (parents before children).
    """
    p = np.array(p0, dtype=np.float64, copy=True)
    dist = np.asarray(dist, dtype=np.float64)
    log_m = np.asarray(log_m, dtype=np.float64)
    n, L = p.shape
    w = None if weight is None else np.asarray(weight, np.float64)[:, None]
    fix_rows = None
    if fixed is not None:
        fixed = np.asarray(fixed, np.int64)
        fix_rows = np.flatnonzero(fixed >= 1)
        p[fix_rows] = 0.0
        p[fix_rows, fixed[fix_rows]] = 1.0
        if not len(fix_rows):
            fix_rows = None
    for _ in range(n_sweeps):
        for d, nodes in enumerate(levels):
            if len(nodes) == 0:
                continue
            logit = -lam_c * dist[nodes]
            # parent term: λm Σ_l p_bl ln M_lk
            par_term = p[parent[nodes]] @ log_m
            logit += lam_m * (par_term if w is None else w[nodes] * par_term)
            # children term: λm Σ_{a∈C} w_a Σ_l p_al ln M_kl; the children are exactly level d+1's
            if d + 1 < len(levels) and len(levels[d + 1]):
                ch = levels[d + 1]
                pos = np.full(n, -1, np.int64)
                pos[nodes] = np.arange(len(nodes))
                pc = p[ch] if w is None else w[ch] * p[ch]
                csum = scatter_add(pos[parent[ch]], pc, len(nodes))
                logit += lam_m * (csum @ log_m.T)
            logit[:, 0] = -np.inf  # a non-root node never takes the root label
            logit -= logit.max(axis=1, keepdims=True)
            e = np.exp(logit)
            new = e / e.sum(axis=1, keepdims=True)
            if fix_rows is not None:
                free = fixed[nodes] < 1
                p[nodes[free]] = new[free]
            else:
                p[nodes] = new
    return p


def e_step_naive(dist, parent, log_m, lam_c, lam_m, p0, n_sweeps=5, weight=None):
    """Reference for :func:`e_step`: one node at a time, in index (topological) order."""
    p = np.array(p0, dtype=np.float64, copy=True)
    n, L = p.shape
    w = [1.0] * n if weight is None else [float(v) for v in weight]
    children = [[] for _ in range(n)]
    for i, b in enumerate(parent):
        if b >= 0:
            children[b].append(i)
    order = sorted(range(n), key=lambda i: _depth_of(parent, i))
    for _ in range(n_sweeps):
        for i in order:
            if parent[i] < 0:
                continue
            logit = np.empty(L)
            for k in range(L):
                s = -lam_c * dist[i, k]
                for a in children[i]:
                    s += lam_m * w[a] * sum(p[a, l] * log_m[k, l] for l in range(L))
                s += lam_m * w[i] * sum(p[parent[i], l] * log_m[l, k] for l in range(L))
                logit[k] = s
            logit[0] = -np.inf
            e = np.exp(logit - logit.max())
            p[i] = e / e.sum()
    return p


def _depth_of(parent, i):
    d = 0
    while parent[i] >= 0:
        i = parent[i]
        d += 1
    return d


def e_terms(p, dist, parent, log_m, weight=None) -> tuple[float, float, float]:
    """``(Ec, Em, H)`` of Eq. ``eqn:clustering`` over the non-root nodes (the root is fixed):
    ``Σ p·dist``, ``−Σ_edges w p_parentᵀ ln M p_child`` and the entropy of p. ``weight``: the
    edge weights of Em (:func:`edge_weights`), None = 1."""
    nr = parent >= 0
    q = p[nr]
    ec = float((q[:, 1:] * dist[nr][:, 1:]).sum())
    wq = q if weight is None else np.asarray(weight, np.float64)[nr, None] * q
    em = -float(np.einsum("nu,uv,nv->", p[parent[nr]], log_m, wq))
    with np.errstate(divide="ignore", invalid="ignore"):
        h = -float(np.where(q > 0, q * np.log(q), 0.0).sum())
    return ec, em, h


def e_objective(p, dist, parent, log_m, lam_c, lam_m, weight=None):
    """``λc Ec + λm Em − H`` of Eq. ``eqn:clustering`` (:func:`e_terms`)."""
    ec, em, h = e_terms(p, dist, parent, log_m, weight)
    return lam_c * ec + lam_m * em - h


def m_statistics(p, parent, weight=None):
    """Sufficient statistics ``Σ_edges p_parent p_childᵀ`` (Eq. ``eqn:updateM-minibatch``).

    Returns (L, L): entry ``[u, v]`` sums, over parent-child edges, P(parent = u) P(child = v),
    each edge times its ``weight`` (:func:`edge_weights`; None = 1, the paper).
    """
    nr = np.flatnonzero(parent >= 0)
    if weight is None:
        return p[parent[nr]].T @ p[nr]
    return p[parent[nr]].T @ (np.asarray(weight, np.float64)[nr, None] * p[nr])


def normc(m_bar, eps=1e-6):
    """``normc(M̄) + ε`` (Eq. ``eqn:optm``): columns normalised to sum 1 (empty columns stay 0)."""
    m_bar = np.asarray(m_bar, dtype=np.float64)
    s = m_bar.sum(axis=0, keepdims=True)
    return np.divide(m_bar, s, out=np.zeros_like(m_bar), where=s > 0) + eps


def optimal_m(p, parent, eps=1e-6):
    """The closed form Eq. ``eqn:optm``: ``M = normc(Σ_i Σ_(j,k)∈E_i p_ij p_ikᵀ) + ε``."""
    return normc(m_statistics(p, parent), eps)


# ============================================================================ pair sampling


def median_centers(fx, labels, centers):
    """Closed-form Ec step for the centres with hard labels: ``c_k`` = per-dimension median of
    the embeddings of the nodes labelled ``k`` (the minimiser of Σ ||f − c_k||₁); clusters
    without a node keep their centre.

    Parameters
    ----------
    fx : (n, F) float
    labels : (n,) int
        Cluster index ``0..D−1``, ``-1`` ignored.
    centers : (D, F) float

    Returns
    -------
    (D, F) float32 (a copy)."""
    fx = np.asarray(fx, np.float32)
    labels = np.asarray(labels, np.int64)
    out = np.array(centers, np.float32, copy=True)
    for k in np.unique(labels[labels >= 0]):
        out[k] = np.median(fx[labels == k], axis=0)
    return out
