"""Pair sampling of the part-based analysis: the set S of Eq. ``eq:Es`` (same tag, or
``||x - x'||^2 <= delta``) and the within-shape set D of Eq. ``eq:Ed`` (pairs not in S).
"""

from __future__ import annotations

import numpy as np
import torch


def near_pairs(x, delta, exclude=None, chunk=2048, basis=None):
    """All pairs ``i < j`` with ``||x_i − x_j||² ≤ δ`` (chunked: memory O(chunk · n)).

    ``basis`` (S, r) with orthonormal columns (e.g. :func:`projection_basis`) makes it fast and
    still exact: distances after an orthogonal projection never exceed the true ones, so pairs
    are pre-selected in r dimensions and then checked in full.

    Returns (m, 2) int64."""
    n = len(x)
    x = np.ascontiguousarray(x, dtype=np.float32)
    keep = np.ones(n, bool) if exclude is None else ~np.asarray(exclude, bool)
    xt = torch.from_numpy(x if basis is None else x @ np.asarray(basis, np.float32))
    thr = delta if basis is None else delta * (1 + 1e-4) + 1e-6  # float32 slack, then exact check
    out = []
    for s in range(0, n, chunk):
        d2 = torch.cdist(xt[s:s + chunk], xt).pow_(2).numpy()
        r, c = np.nonzero(d2 <= thr)
        r = r + s
        m = (c > r) & keep[r] & keep[c]
        r, c = r[m], c[m]
        if basis is not None and len(r):
            exact = ((x[r].astype(np.float64) - x[c]) ** 2).sum(1) <= delta
            r, c = r[exact], c[exact]
        out.append(np.stack([r, c], 1))
    return np.concatenate(out).astype(np.int64) if out else np.zeros((0, 2), np.int64)


def projection_basis(x, rank=32, sample=5000, seed=0):
    """(S, r) orthonormal basis of the top principal directions of ``x`` (for :func:`near_pairs`)."""
    x = np.asarray(x, np.float32)
    if x.shape[1] <= rank:
        return None
    rng = np.random.default_rng(seed)
    xs = x[rng.choice(len(x), min(sample, len(x)), replace=False)].astype(np.float64)
    xs -= xs.mean(0)
    # top eigenvectors of the scatter matrix = top right singular vectors of xs (one GEMM and a
    # d x d eigendecomposition instead of an n x d SVD)
    w, v = np.linalg.eigh(xs.T @ xs)
    return np.ascontiguousarray(v[:, np.argsort(w)[::-1][:rank]])


def sample_s_pairs(tags, x, n_pairs, delta, rng, exclude=None, basis=None, balance="pairs"):
    """Sample the set S of Eq. ``eq:Es`` within a mini-batch.

    Candidates: every pair of distinct nodes with the same tag, and every pair with
    ``||x − x'||² ≤ δ``. ``n_pairs`` pairs are drawn uniformly (with replacement) from the union
    of both candidate lists (pairs in both lists count twice).

    Parameters
    ----------
    tags : (n,) int
        ``-1`` untagged.
    x : (n, S) float
        Part features compared by the δ rule.
    exclude : (n,) bool, optional
        Nodes never paired (roots).
    balance : "pairs" or "tag"
        How the same-tag pairs are drawn: uniformly over all same-tag pairs (``"pairs"``, the
        paper), or a uniformly chosen tag first, then a pair of it (``"tag"``, beyond the
        paper: the most frequent tag no longer takes most of the pairs).

    Returns
    -------
    pairs : (n_pairs', 2) int64
    near : (m, 2) int64
        Every near pair ``i < j`` (used to keep S pairs out of D).
    """
    near = near_pairs(x, delta, exclude, basis=basis)
    ni, nj = near[:, 0], near[:, 1]
    tagged = np.flatnonzero((tags >= 0) if exclude is None else (tags >= 0) & ~exclude)
    t_sorted = tagged[np.argsort(tags[tagged], kind="stable")]
    tv = tags[t_sorted]
    uniq, start, cnt = np.unique(tv, return_index=True, return_counts=True)
    w = cnt * (cnt - 1) / 2.0
    n_tag = float(w.sum())
    total = len(ni) + n_tag
    if total == 0 or n_pairs <= 0:
        return np.zeros((0, 2), np.int64), near
    u = rng.random(n_pairs) * total
    from_near = u < len(ni)
    k_near = int(from_near.sum())
    idx = rng.integers(0, len(ni), k_near) if len(ni) else np.zeros(0, np.int64)
    pairs_near = np.stack([ni[idx], nj[idx]], 1) if k_near else np.zeros((0, 2), np.int64)
    k_tag = n_pairs - k_near
    if k_tag and n_tag > 0:
        wt = w if balance == "pairs" else (w > 0).astype(float)
        g = rng.choice(len(uniq), size=k_tag, p=wt / wt.sum())
        a = rng.integers(0, cnt[g])
        b = rng.integers(0, cnt[g] - 1)
        b = b + (b >= a)  # distinct member of the same tag group
        pairs_tag = np.stack([t_sorted[start[g] + a], t_sorted[start[g] + b]], 1)
    else:
        pairs_tag = np.zeros((0, 2), np.int64)
    return np.concatenate([pairs_near, pairs_tag]).astype(np.int64), near


def d_pairs(shape_local, tags, near, exclude, max_pairs, rng, enumerate_limit=2_000_000):
    """The set D of Eq. ``eq:Ed``: pairs of non-root nodes of the same shape not in S.

    Parameters
    ----------
    shape_local : (n,) int
    tags : (n,) int
    near : (m, 2) int
        Near pairs (:func:`near_pairs`), excluded from D.
    exclude : (n,) bool
    max_pairs : int
        Uniform subsample beyond this many (0 = all).
    enumerate_limit : int
        A shape with more candidate pairs than this gets ``4 · max_pairs`` random pairs
        instead of an enumeration (memory stays bounded for scene graphs of thousands of nodes).

    Returns
    -------
    (m', 2) int64, ``i < j``.
    """
    n = len(tags)
    near = np.asarray(near, np.int64).reshape(-1, 2)
    near_key = np.sort(np.minimum(near[:, 0], near[:, 1]) * n + np.maximum(near[:, 0], near[:, 1]))
    keep = np.flatnonzero(~np.asarray(exclude, bool))
    order = keep[np.argsort(shape_local[keep], kind="stable")]
    cuts = np.flatnonzero(np.diff(shape_local[order])) + 1
    out = []
    for nodes in np.split(order, cuts):
        k = len(nodes)
        if k < 2:
            continue
        if k * (k - 1) // 2 > enumerate_limit and max_pairs:
            a = rng.integers(0, k, 4 * max_pairs)
            b = rng.integers(0, k - 1, 4 * max_pairs)
            b = b + (b >= a)
            i, j = nodes[a], nodes[b]
        else:
            iu, ju = np.triu_indices(k, 1)
            i, j = nodes[iu], nodes[ju]
        lo, hi = np.minimum(i, j), np.maximum(i, j)
        ok = ~((tags[lo] >= 0) & (tags[lo] == tags[hi]))
        if len(near_key):
            ok &= ~np.isin(lo * n + hi, near_key, assume_unique=False)
        out.append(np.stack([lo[ok], hi[ok]], 1))
    if not out:
        return np.zeros((0, 2), np.int64)
    pairs = np.concatenate(out)
    if max_pairs and len(pairs) > max_pairs:
        pairs = pairs[rng.choice(len(pairs), max_pairs, replace=False)]
    return pairs.astype(np.int64)
