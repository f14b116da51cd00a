"""Pair sampling of the part-based analysis: the set S of Eq. ``eq:Es`` (same tag, or
``||x - x'||^2 <= delta``) and the within-shape set D of Eq. ``eq:Ed`` (pairs not in S).
"""

from __future__ import annotations

import numpy as np
import torch


def _exactly_near(xa, xb, delta):
    """The δ rule decided in float64 on float32 rows: the one expression both
    :func:`near_pairs` and :class:`NearRelation` use, so that they agree pair for pair."""
    return ((xa.astype(np.float64) - xb) ** 2).sum(1) <= delta


def _cache_radius(delta):
    """k-d tree radius of :class:`NearRelation` (wider than ``near_pairs``' margin, for the
    float32 rounding of coordinates projected group by group)."""
    return np.sqrt(delta) * (1 + 1e-3) + 1e-4


def _project(groups, basis, rows=None, chunk=20000):
    """Rows ``rows`` (all when None) of the concatenated ``groups`` projected on ``basis``, as
    (n, r) float32, group by group in chunks, without the concatenated copy; ``basis`` None:
    the concatenation itself."""
    rows = np.arange(len(groups[0])) if rows is None else np.asarray(rows)
    if basis is None:
        return np.concatenate([g[rows] for g in groups], 1).astype(np.float32)
    b = np.asarray(basis, np.float32)
    dims = np.cumsum([0] + [g.shape[1] for g in groups])
    proj = np.zeros((len(rows), b.shape[1]), np.float32)
    for s in range(0, len(rows), chunk):
        r = rows[s:s + chunk]
        for k, g in enumerate(groups):
            proj[s:s + chunk] += np.asarray(g[r], np.float32) @ b[dims[k]:dims[k + 1]]
    return proj


def near_pairs(x, delta, exclude=None, chunk=2048, basis=None, tree_dims=16):
    """All pairs ``i < j`` with ``||x_i − x_j||² ≤ δ`` (chunked: memory O(chunk · n)).

    ``basis`` (S, r) with orthonormal columns (e.g. :func:`projection_basis`) makes it fast and
    still exact: distances after an orthogonal projection never exceed the true ones, so pairs
    are pre-selected by a k-d tree radius search on the first ``tree_dims`` projected
    coordinates and then checked in full (the near relation is sparse: on 8,000 car nodes,
    28,000 candidates for 15,500 near pairs, 3x faster than the chunked all-pairs distances).

    Returns (m, 2) int64, sorted by (i, j)."""
    n = len(x)
    x = np.ascontiguousarray(x, dtype=np.float32)
    keep = np.ones(n, bool) if exclude is None else ~np.asarray(exclude, bool)
    if basis is not None:
        from scipy.spatial import cKDTree

        b = np.asarray(basis, np.float64)[:, :tree_dims]
        cand = cKDTree(x @ b.astype(np.float32)).query_pairs(
            np.sqrt(delta) * (1 + 1e-4) + 1e-6, output_type="ndarray")
        if not len(cand):
            return np.zeros((0, 2), np.int64)
        r, c = np.minimum(cand[:, 0], cand[:, 1]), np.maximum(cand[:, 0], cand[:, 1])
        m = keep[r] & keep[c]
        r, c = r[m], c[m]
        exact = _exactly_near(x[r], x[c], delta)
        r, c = r[exact], c[exact]
        o = np.lexsort((c, r))
        return np.stack([r[o], c[o]], 1).astype(np.int64)
    xt = torch.from_numpy(x)  # no basis: chunked all-pairs distances in full
    out = []
    for s in range(0, n, chunk):
        d2 = torch.cdist(xt[s:s + chunk], xt).pow_(2).numpy()
        r, c = np.nonzero(d2 <= delta)
        r = r + s
        m = (c > r) & keep[r] & keep[c]
        out.append(np.stack([r[m], c[m]], 1))
    return np.concatenate(out).astype(np.int64) if out else np.zeros((0, 2), np.int64)


class NearRelation:
    """The δ-rule near pairs of all nodes of a fit, computed once and restricted to a
    mini-batch on demand (the same pairs :func:`near_pairs` finds within the batch).

    The fit's batches are random sets of whole shapes, drawn anew each epoch, so the near pairs
    of a batch were found again for every batch of every epoch (0.1–0.4 s each: 1,200 times
    in a 2,000-car fit, 4 of its 17 minutes). Here all pairs ``i < j`` with
    ``||x_i − x_j||² ≤ δ`` are found once (31 s at 2,000 cars, 5.5 M pairs), without the
    concatenated (N, S) copy of x (0.8 GB there): the projection and the distances are taken
    group by group, in chunks.

    Exactness: a k-d tree on the first ``tree_dims`` projected coordinates gives the candidates
    (projections never lengthen distances), the full ``rank`` projected coordinates and then
    the full float32 distances drop most of them, and a pair whose float32 distance is within
    a relative 1e-3 of δ is decided by :func:`near_pairs`'s own float64 expression. The
    relation restricted to a batch therefore equals ``near_pairs`` on that batch, pair for pair.

    Parameters
    ----------
    groups : sequence of (N, s_k) float32
        The feature groups compared by the δ rule, in the order the rule concatenates them.
    delta : float
    exclude : (N,) bool
        Nodes never paired (roots).
    shape_of : (N,) int
        Shape number of every node, 0 .. n_shapes − 1 (batches are sets of whole shapes).
    basis : (S, r) float, orthonormal columns (:func:`projection_basis`), or None
        None (x narrower than the basis rank): the tree works on x itself.
    """

    def __init__(self, groups, delta, exclude, shape_of, basis=None, tree_dims=16, chunk=20000):
        from scipy.spatial import cKDTree

        groups = [np.asarray(g) for g in groups]
        n = len(groups[0])
        self.n = n
        keep = ~np.asarray(exclude, bool)
        proj = _project(groups, basis, chunk=chunk)
        rows = np.flatnonzero(keep)
        radius = _cache_radius(delta)
        cand = cKDTree(proj[rows, :tree_dims]).query_pairs(radius, output_type="ndarray")
        cand = rows[cand] if len(cand) else np.zeros((0, 2), np.int64)
        out = []
        for s in range(0, len(cand), 10 * chunk):
            c = cand[s:s + 10 * chunk]
            c = c[((proj[c[:, 0]] - proj[c[:, 1]]) ** 2).sum(1) <= radius ** 2]
            for t in range(0, len(c), chunk):
                cc = c[t:t + chunk]
                d2 = np.zeros(len(cc), np.float32)
                for g in groups:
                    d2 += ((g[cc[:, 0]] - g[cc[:, 1]]) ** 2).sum(1)
                near = d2 < delta * (1 - 1e-3)
                edge = np.flatnonzero(np.abs(d2 - delta) <= 1e-3 * delta)
                if len(edge):
                    a, z = cc[edge, 0], cc[edge, 1]
                    xa = np.concatenate([g[a] for g in groups], 1).astype(np.float32)
                    xz = np.concatenate([g[z] for g in groups], 1).astype(np.float32)
                    near[edge] = _exactly_near(xa, xz, delta)
                out.append(cc[near])
        del cand, proj
        pairs = np.concatenate(out) if out else np.zeros((0, 2), np.int64)
        i, j = np.minimum(pairs[:, 0], pairs[:, 1]), np.maximum(pairs[:, 0], pairs[:, 1])
        shape_of = np.asarray(shape_of, np.int64)
        si = shape_of[i]
        o = np.argsort(si, kind="stable")
        idt = np.int32 if n < 2**31 else np.int64
        self._i, self._j = i[o].astype(idt), j[o].astype(idt)
        self._ptr = np.searchsorted(si[o], np.arange(int(shape_of.max(initial=-1)) + 2))
        self._local = np.full(n, -1, np.int64)

    def __len__(self):
        return len(self._i)

    @staticmethod
    def estimate_candidates(groups, delta, exclude, basis=None, tree_dims=16, sample=20000, seed=0):
        """Expected number of k-d tree candidates of :class:`NearRelation` (the size of its
        largest temporary, 16 bytes each), from a random sample of ``sample`` nodes: a pair
        survives node sampling with probability (m / n)², so the sample's count times
        (n / m)² is unbiased. Exact (the count itself) when the sample is every node.

        Cross-shape near pairs grow with the square of the collection (2,000 cars: 12 M
        candidates; 10,000 would be about 300 M), so a fit checks this before caching."""
        groups = [np.asarray(g) for g in groups]
        keep = np.flatnonzero(~np.asarray(exclude, bool))
        n = len(keep)
        if n < 2:
            return 0.0
        m = min(n, int(sample))
        rows = keep if m == n else np.sort(np.random.default_rng(seed).choice(keep, m, replace=False))
        proj = _project(groups, basis, rows)
        from scipy.spatial import cKDTree

        c = len(cKDTree(proj[:, :tree_dims]).query_pairs(_cache_radius(delta), output_type="ndarray"))
        return float(c) * (n / m) ** 2

    def restrict(self, shapes, idx):
        """Near pairs among the nodes ``idx`` (all nodes of the shapes ``shapes``), in the
        batch's local numbering (positions in ``idx``): (m, 2) int64, ``i < j``, sorted by
        (i, j), as :func:`near_pairs` returns them."""
        idx = np.asarray(idx, np.int64)
        self._local[idx] = np.arange(len(idx))
        try:
            shapes = np.asarray(shapes, np.int64)
            lo, hi = self._ptr[shapes], self._ptr[shapes + 1]
            ln = hi - lo
            sel = np.repeat(lo - np.concatenate([[0], np.cumsum(ln)[:-1]]), ln) + np.arange(ln.sum())
            a, b = self._local[self._i[sel]], self._local[self._j[sel]]
            m = (a >= 0) & (b >= 0)
            a, b = a[m], b[m]
        finally:
            self._local[idx] = -1
        r, c = np.minimum(a, b), np.maximum(a, b)
        o = np.lexsort((c, r))
        return np.stack([r[o], c[o]], 1).astype(np.int64)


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


def sample_s_pairs(tags, x, n_pairs, delta, rng, exclude=None, basis=None, balance="pairs",
                   mix="union", near=None):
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
    mix : "union" or "tagged"
        ``"union"``: the ``n_pairs`` are drawn from the union of the same-tag and the near
        pairs, so where near pairs abound (repeated parts, a node and its only child) they take
        most of the draws. ``"tagged"`` (beyond the paper's letter, after its "we extract all
        tagged parts and sample pairs from them"): ``n_pairs`` same-tag pairs, plus at most
        ``n_pairs`` near pairs drawn separately.
    near : (m, 2) int, optional
        The near pairs, already known (:meth:`NearRelation.restrict`); ``x`` is then unused.

    Returns
    -------
    pairs : (n_pairs', 2) int64
    near : (m, 2) int64
        Every near pair ``i < j`` (used to keep S pairs out of D).
    """
    if near is None:
        near = near_pairs(x, delta, exclude, basis=basis)
    else:
        near = np.asarray(near, np.int64).reshape(-1, 2)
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
    if mix == "tagged":
        k_near = min(len(ni), n_pairs)
        k_tag = n_pairs if n_tag > 0 else 0
    else:
        u = rng.random(n_pairs) * total
        k_near = int((u < len(ni)).sum())
        k_tag = n_pairs - k_near
    idx = rng.integers(0, len(ni), k_near) if len(ni) else np.zeros(0, np.int64)
    pairs_near = np.stack([ni[idx], nj[idx]], 1) if k_near else np.zeros((0, 2), np.int64)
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


def lineage_pairs(parent):
    """Every (ancestor, descendant) pair of a forest given by ``parent`` (-1: a root), as
    ``(m, 2)`` int64 rows ``(min, max)``; m = Σ depth. Used to keep a part and its sub-parts
    (which share its geometry) out of D."""
    parent = np.asarray(parent, np.int64)
    node = np.arange(len(parent))
    cur = parent.copy()
    out = []
    while True:
        m = cur >= 0
        if not m.any():
            break
        node, cur = node[m], cur[m]
        out.append(np.stack([np.minimum(node, cur), np.maximum(node, cur)], 1))
        cur = parent[cur]
    return np.concatenate(out) if out else np.zeros((0, 2), np.int64)


def sibling_leaf_pairs(pairs, parent):
    """(m,) bool: which rows of ``pairs`` join two leaves with the same parent, in the forest
    given by ``parent`` (-1: a root)."""
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    parent = np.asarray(parent, np.int64)
    inner = np.zeros(len(parent), bool)
    inner[parent[parent >= 0]] = True
    a, b = pairs[:, 0], pairs[:, 1]
    return (parent[a] == parent[b]) & (parent[a] >= 0) & ~inner[a] & ~inner[b]


def d_pairs(shape_local, tags, near, exclude, max_pairs, rng, sampling="pairs"):
    """The set D of Eq. ``eq:Ed``: pairs of non-root nodes of the same shape not in S.

    Parameters
    ----------
    shape_local : (n,) int
    tags : (n,) int
    near : (m, 2) int
        Near pairs (:func:`near_pairs`), excluded from D.
    exclude : (n,) bool
    max_pairs : int
        Uniform subsample beyond this many (0 = all). When the batch's shapes hold more than
        ``4 · max_pairs`` candidate pairs they are sampled, not enumerated
        (:func:`_sample_d_pairs`: the same distribution, memory and time O(max_pairs)).
    sampling : "pairs" or "nodes"
        ``"pairs"`` (the paper's sum over D): every same-shape pair equally likely, so a shape
        weighs with the square of its node count (on synthetic cars the largest shape of a
        50-shape batch takes half of D). ``"nodes"`` (beyond the paper): a shape is drawn with
        probability proportional to its node count, then two of its nodes, so every node
        takes part in the same expected number of pairs whatever the size of its shape; D is
        then always sampled (``max_pairs`` draws, duplicates and S pairs dropped).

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
    if sampling not in ("pairs", "nodes"):
        raise ValueError(f"sampling must be 'pairs' or 'nodes', got {sampling!r}")
    sizes = np.diff(np.concatenate([[0], cuts, [len(order)]]))
    if sampling == "nodes" and max_pairs and (sizes >= 2).any():
        w = np.where(sizes >= 2, sizes, 0).astype(np.float64)
        return _sample_d_pairs(order, cuts, sizes, tags, near_key, n, max_pairs, rng, weight=w)
    if max_pairs:
        if (sizes * (sizes - 1) // 2).sum() > 4 * max_pairs:
            return _sample_d_pairs(order, cuts, sizes, tags, near_key, n, max_pairs, rng)
    out = []
    for nodes in np.split(order, cuts):
        k = len(nodes)
        if k < 2:
            continue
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


def _sample_d_pairs(order, cuts, sizes, tags, near_key, n, max_pairs, rng, weight=None):
    """A uniform random subset of ``max_pairs`` pairs of D without enumerating D.

    Used when the batch's shapes hold many more candidate pairs than ``max_pairs`` (a shape of
    1,500 nodes alone has 1.1 M). Pairs are drawn uniformly over all same-shape pairs (a shape
    with probability proportional to its pair count, then two distinct nodes of it), pairs in S
    are rejected, duplicates dropped, and ``max_pairs`` of the distinct survivors kept at random:
    by symmetry every subset of that size is equally likely, as with enumerating D and
    subsampling it. ``weight`` (one per shape) replaces the pair counts as the shapes'
    probabilities (``d_pairs(sampling="nodes")``).
    """
    starts = np.concatenate([[0], cuts])
    w = (sizes * (sizes - 1) / 2.0).astype(np.float64) if weight is None else np.asarray(weight, np.float64)
    p = w / w.sum()
    got = np.zeros(0, np.int64)
    # weighted: one round of max_pairs draws (refills would favour the shapes with many pairs)
    draw, rounds = (int(1.5 * max_pairs) + 1000, 20) if weight is None else (int(max_pairs), 1)
    for _ in range(rounds):
        g = rng.choice(len(sizes), size=draw, p=p)
        a = rng.integers(0, sizes[g])
        b = rng.integers(0, sizes[g] - 1)
        b = b + (b >= a)
        i, j = order[starts[g] + a], order[starts[g] + b]
        lo, hi = np.minimum(i, j), np.maximum(i, j)
        ok = ~((tags[lo] >= 0) & (tags[lo] == tags[hi]))
        key = lo * n + hi
        if len(near_key):
            ok &= ~np.isin(key, near_key)
        got = np.unique(np.concatenate([got, key[ok]]))
        if len(got) >= max_pairs:
            break
    if len(got) > max_pairs:
        got = got[rng.choice(len(got), max_pairs, replace=False)]
    return np.stack([got // n, got % n], 1).astype(np.int64)


def _unique_pairs(pairs):
    """Distinct pairs and their multiplicities (the sum over the sampled S is unchanged)."""
    if len(pairs) == 0:
        return torch.zeros((0, 2), dtype=torch.int64), torch.zeros(0)
    u, c = np.unique(np.sort(pairs, axis=1), axis=0, return_counts=True)
    return torch.from_numpy(u), torch.from_numpy(c.astype(np.float32))
