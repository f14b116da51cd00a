"""The canonical part hierarchy (Sec. 4.3): container, and its construction from the
parent-child matrix M.

:class:`CanonicalHierarchy` is what the part-based analysis hands to segmentation: one label per
canonical part (label 0 is always ``root``, the whole object), each with exactly one parent (the
paper's assumption, Sec. 3), the tags matched to clusters, and the tree distance ``td`` used by the
MRF pairwise term (Eq. ``eqn:mrfseg``).
"""

from __future__ import annotations

import json
from functools import cached_property
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..errors import ValidationError
from ..geometry import count_pairs

ROOT = "root"


class CanonicalHierarchy:
    """A labeled rooted tree over canonical part labels.

    Parameters
    ----------
    labels : list of str
        ``labels[0]`` must be ``"root"``. Tags (``wheel``) or generic ``cluster_N`` names.
    parent : (L,) int
        Parent label of every label; ``parent[0] == -1``.
    cluster : (L,) int, optional
        For each label, the EM cluster it came from (``-1`` for the root). Defaults to
        ``label - 1``.
    """

    def __init__(self, labels, parent, cluster=None):
        self.labels = [str(x) for x in labels]
        self.parent = np.asarray(parent, dtype=np.int64).reshape(-1)
        if cluster is None:
            cluster = np.arange(len(self.labels)) - 1
        self.cluster = np.asarray(cluster, dtype=np.int64).reshape(-1)
        self.validate()

    def __repr__(self) -> str:
        return f"CanonicalHierarchy({len(self.labels)} labels, {len(self.leaves)} leaves)"

    def __eq__(self, other) -> bool:
        return (
            isinstance(other, CanonicalHierarchy)
            and self.labels == other.labels
            and np.array_equal(self.parent, other.parent)
            and np.array_equal(self.cluster, other.cluster)
        )

    # ------------------------------------------------------------------ checks
    def validate(self) -> None:
        problems = []
        L = len(self.labels)
        if L == 0 or self.labels[0] != ROOT:
            problems.append(f"label 0 must be {ROOT!r}")
        if len(self.parent) != L:
            problems.append(f"parent has {len(self.parent)} entries for {L} labels")
        if len(self.cluster) != L:
            problems.append(f"cluster has {len(self.cluster)} entries for {L} labels")
        if len(set(self.labels)) != L:
            dup = sorted({x for x in self.labels if self.labels.count(x) > 1})
            problems.append(f"duplicate labels {dup}")
        if not problems:
            if self.parent[0] != -1 or (self.parent[1:] < 0).any() or (self.parent >= L).any():
                problems.append("parent[0] must be -1 and every other parent a valid label")
            else:
                for i in range(L):  # every label reaches the root without a cycle
                    seen, j = set(), i
                    while j != 0:
                        if j in seen:
                            problems.append(f"cycle through label {self.labels[j]!r}")
                            break
                        seen.add(j)
                        j = int(self.parent[j])
                    if problems:
                        break
        if problems:
            raise ValidationError("CanonicalHierarchy", problems)

    # ------------------------------------------------------------------ structure
    @property
    def n_labels(self) -> int:
        return len(self.labels)

    def index(self, label: str) -> int:
        try:
            return self.labels.index(label)
        except ValueError:
            raise KeyError(f"no label {label!r} in the hierarchy; labels are {self.labels}") from None

    def children(self, label: int) -> np.ndarray:
        return np.flatnonzero(self.parent == label)

    @cached_property
    def is_leaf(self) -> np.ndarray:
        leaf = np.ones(self.n_labels, dtype=bool)
        leaf[self.parent[self.parent >= 0]] = False
        return leaf

    @cached_property
    def leaves(self) -> np.ndarray:
        """(nl,) int: leaf labels in index order (the segmentation's label set D)."""
        return np.flatnonzero(self.is_leaf)

    @cached_property
    def depth(self) -> np.ndarray:
        d = np.zeros(self.n_labels, dtype=np.int64)
        for i in range(self.n_labels):
            j = i
            while self.parent[j] >= 0:
                d[i] += 1
                j = int(self.parent[j])
        return d

    def ancestors(self, label: int, include_self: bool = False) -> list[int]:
        """Ancestors from the parent up to the root."""
        out = [label] if include_self else []
        j = int(self.parent[label])
        while j >= 0:
            out.append(j)
            j = int(self.parent[j])
        return out

    def path(self, label: int) -> list[str]:
        """Label names from the root down to ``label``."""
        return [self.labels[i] for i in reversed(self.ancestors(label, include_self=True))]

    @cached_property
    def ancestor_matrix(self) -> np.ndarray:
        """(L, L) bool: ``A[b, a]`` True when ``b`` is ``a`` or an ancestor of ``a``."""
        L = self.n_labels
        a = np.zeros((L, L), dtype=bool)
        for i in range(L):
            a[self.ancestors(i, include_self=True), i] = True
        return a

    @cached_property
    def td(self) -> np.ndarray:
        """(L, L) int: tree distance (number of edges between two labels)."""
        A = self.ancestor_matrix.astype(np.int64)
        # depth of the lowest common ancestor = (number of common ancestors) - 1
        common = A.T @ A
        lca_depth = common - 1
        d = self.depth
        return d[:, None] + d[None, :] - 2 * lca_depth

    def ancestor_at_depth(self, label: np.ndarray, depth: int) -> np.ndarray:
        """Ancestor of each label at ``depth`` (the label itself when it is shallower)."""
        label = np.asarray(label, dtype=np.int64)
        table = np.arange(self.n_labels)
        for i in range(self.n_labels):
            anc = list(reversed(self.ancestors(i, include_self=True)))  # root .. i
            table[i] = anc[min(depth, len(anc) - 1)]
        return table[label]

    # ------------------------------------------------------------------ I/O
    def to_dict(self) -> dict:
        return {"labels": self.labels, "parent": self.parent.tolist(), "cluster": self.cluster.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> CanonicalHierarchy:
        return cls(d["labels"], d["parent"], d.get("cluster"))

    def save(self, path: str | Path) -> None:
        from ..runinfo import atomic_write_json

        atomic_write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> CanonicalHierarchy:
        return cls.from_dict(json.loads(Path(path).read_text()))

    def describe(self, counts: dict[str, int] | None = None) -> str:
        """Indented text rendering; ``counts`` adds "(N parts)" after each label."""
        lines = []

        def rec(i, indent):
            c = f"  ({counts.get(self.labels[i], 0)} parts)" if counts is not None else ""
            lines.append("  " * indent + self.labels[i] + c)
            for ch in self.children(i):
                rec(int(ch), indent + 1)

        rec(0, 0)
        return "\n".join(lines)


# ============================================================================ construction (Sec. 4.3)
def directed_mst(weights, root: int = 0) -> np.ndarray:
    """Minimum-weight spanning arborescence rooted at ``root`` (Edmonds' algorithm).

    Parameters
    ----------
    weights : (L, L) float
        ``weights[u, v]``: cost of the edge ``u -> v`` (u parent of v); ``inf`` or ``nan`` =
        no edge. The diagonal and every edge into ``root`` are ignored.
    root : int

    Returns
    -------
    parent : (L,) int64
        Parent of every node, ``-1`` for the root.
    """
    import networkx as nx

    w = np.asarray(weights, dtype=np.float64)
    L = w.shape[0]
    if w.shape != (L, L):
        raise ValueError(f"weights must be square, got {w.shape}")
    parent = np.full(L, -1, np.int64)
    if L == 1:
        return parent
    g = nx.DiGraph()
    g.add_nodes_from(range(L))
    us, vs = np.nonzero(np.isfinite(w))
    for u, v in zip(us.tolist(), vs.tolist()):
        if u != v and v != root:
            g.add_edge(u, v, weight=float(w[u, v]))
    try:
        tree = nx.minimum_spanning_arborescence(g, attr="weight", preserve_attrs=False)
    except nx.NetworkXException as e:
        raise ValueError(f"no spanning arborescence rooted at {root}: {e}") from None
    for u, v in tree.edges():
        parent[v] = u
    return parent


def hierarchy_parent_from_m(M, labels=None, root_weight: float = 1.0) -> np.ndarray:
    """Parents of the labels ``labels`` (indices into M, 0 = root first) from M.

    The canonical hierarchy is the directed MST of the complete graph with edge costs
    ``−ln M[u, v]`` (the most likely tree under the multinomial of Eq. ``eq:Em``), rooted at
    the whole object (label 0). Returns (len(labels),) parent positions into ``labels``.

    ``root_weight`` (beyond the paper; 1 = the paper) scales row 0 of M (parent = the whole
    object) before the tree is taken. The whole object is an ancestor of every part, so an
    artist's flat export (a roof directly under the root) is explained by every hierarchy,
    while a roof under a body node is explained only by hierarchies with the body above the
    roof: root edges are weak evidence. With ``root_weight < 1`` a label keeps the root as its
    parent only when it has little evidence of any other parent. Measured with the
    ground-truth node labels of 150 synthetic cars (M by Eq. ``eqn:optm``): right parents
    0.708 at 1, 0.833 at 0.5, 0.917 at 0.3, 0.958 at 0.1 (docs/analysis.md). With *learned*
    labels a small weight lets a cluster of group nodes take the root's place, and 1 was as
    good or better on four categories, so ``PartAnalyzer`` uses 1 by default (session 4).
    """
    M = np.asarray(M, dtype=np.float64)
    labels = np.arange(M.shape[0]) if labels is None else np.asarray(labels, np.int64)
    if labels[0] != 0:
        raise ValueError("labels[0] must be the root (0)")
    return _tree_of_weights(M[np.ix_(labels, labels)], root_weight)


def _tree_of_weights(W, root_weight: float) -> np.ndarray:
    """The tree of both rules: row 0 (parent = the whole object) of the edge weights ``W``
    scaled by ``root_weight``, then the directed MST of the costs ``−ln W`` rooted at 0."""
    if not (0 < root_weight <= 1):
        raise ValueError(f"root_weight must be in (0, 1], got {root_weight}")
    W = np.array(W, dtype=np.float64, copy=True)
    W[0] *= root_weight
    with np.errstate(divide="ignore"):
        return directed_mst(-np.log(W), root=0)


#: ``rule="conditional"``: a label at least this share of whose inner nodes hold two or more
#: children, all of one label ``v``, is a group of ``v``'s (a "feet" node holding four feet)
#: and never ``v``'s parent
GROUP_OF_ONE_SHARE = 0.5
#: ``rule="conditional"``: every share counts ``prior`` = this share of the number of shapes
#: more ``v`` parts, all of them under the root: ``(C + prior·[u = root]) / (N + prior)``, so
#: that a label seen in few parts hangs from the root unless its parts say otherwise (20 parts
#: in 500 shapes)
SHARE_PRIOR = 0.04


class ConditionalStatistics(NamedTuple):
    """The counts of ``rule="conditional"`` (:func:`conditional_statistics`), all (L, L)
    except ``inner`` (L,)."""

    #: ``C[u, v]``: parent-child edges from a node labeled ``u`` to one labeled ``v``
    C: np.ndarray
    #: ``N[u, v]``: non-root nodes labeled ``v`` in the shapes that have a node labeled ``u``
    #: (every shape has the root, so ``N[0, v]`` counts all of them)
    N: np.ndarray
    #: ``groups[u, v]``: nodes labeled ``u`` with two or more children, all labeled ``v``
    groups: np.ndarray
    #: ``inner[u]``: nodes labeled ``u`` with at least one child
    inner: np.ndarray
    #: ``held_by[w, u]``: children labeled ``top[u]`` of the nodes labeled ``u``, in the shapes
    #: that have a node labeled ``w``, where ``top[u]`` is the label ``v`` that maximises
    #: ``groups[u, v]`` (the first one on ties); see :func:`hierarchy_parent_conditional`
    held_by: np.ndarray
    #: the number of shapes
    n_shapes: int


def conditional_statistics(label, parent, shape_index, n_labels: int) -> ConditionalStatistics:
    """The counts of ``rule="conditional"`` (:func:`hierarchy_parent_conditional`) from hard
    node labels.

    Parameters
    ----------
    label : (N,) int
        Label of every node (0 for the roots; ``-1``: left out, with its edges).
    parent : (N,) int
        Parent of every node, ``-1`` for the roots.
    shape_index : (N,) int
    n_labels : int
    """
    label = np.asarray(label, np.int64)
    parent = np.asarray(parent, np.int64)
    n = len(label)
    _, shape = np.unique(np.asarray(shape_index, np.int64), return_inverse=True)
    L, S = int(n_labels), int(shape.max()) + 1 if len(shape) else 0
    nr = (parent >= 0) & (label >= 0)
    edge = nr & (label[np.maximum(parent, 0)] >= 0)
    pe, ce = parent[edge], label[edge]
    C = count_pairs(label[pe], ce, L, L).astype(np.float64)
    present = np.zeros((S, L), bool)
    present[shape[nr], label[nr]] = True
    present[:, 0] = True
    per_shape = count_pairs(shape[nr], label[nr], S, L).astype(np.float64)
    N = present.T.astype(np.float64) @ per_shape
    # per parent node: children, and children with the label of the first one
    n_children = np.bincount(pe, minlength=n)
    first = np.full(n, -1, np.int64)
    first[pe[::-1]] = ce[::-1]
    n_same = np.bincount(pe, weights=(ce == first[pe]), minlength=n)
    inner = n_children > 0
    inner_count = np.bincount(label[inner], minlength=L).astype(np.float64)
    grp = inner & (n_children >= 2) & (n_same == n_children)
    groups = count_pairs(label[grp], first[grp], L, L).astype(np.float64)
    # children of a u node labeled u's most frequent group label, per shape
    top = groups.argmax(axis=1)
    pu = label[pe]
    own = ce == top[pu]
    held_per_shape = count_pairs(shape[pe[own]], pu[own], S, L).astype(np.float64)
    held_by = present.T.astype(np.float64) @ held_per_shape
    return ConditionalStatistics(C, N, groups, inner_count, held_by, S)


def hierarchy_parent_conditional(stats: ConditionalStatistics, root_weight: float = 1.0,
                                 group_share: float = GROUP_OF_ONE_SHARE,
                                 prior: float | None = None) -> np.ndarray:
    """Parents of the labels by the *conditional* rule (beyond the paper; ``rule=
    "conditional"``).

    The paper's tree (:func:`hierarchy_parent_from_m`) weighs an edge ``u -> v`` by the share
    of all ``v`` parts whose parent is a ``u``. A flat export, where the roof hangs from the
    root, counts against the body in that share even though the shape has no body node that
    the roof could hang from. Here the edge weighs ``C[u, v] / N[u, v]``: the share of ``v``
    parts hanging from a ``u`` *among the shapes that have a ``u``*
    (:func:`conditional_statistics`); the root is in every shape, so its weight is unchanged.
    A label of which at least ``group_share`` of the inner nodes hold two or more children,
    all labeled ``v``, is a group of ``v``'s (a "feet" node holding the feet, split from
    ``feet`` by the clustering) and is not offered as ``v``'s parent; a wheel holding one hub
    is not such a group. The ``v`` nodes such a group label holds are pieces of one ``v``
    (a door made of door panels), not parts of their own: they are taken out of ``N[:, v]``
    (``held_by``; since session 13), so that ``v``'s parent is decided by the ``v`` nodes that
    are not pieces. Every share then counts ``k = prior · n_shapes`` more ``v`` parts
    (``prior``: :data:`SHARE_PRIOR` when None), all under the root,
    ``(C + k·[u = 0]) / (N + k)``: a label seen in a handful of parts, most of them
    elsewhere, hangs from the root (since session 13). The
    tree is the directed MST of the costs ``−ln(share + 1e-6)`` rooted at label 0;
    ``root_weight`` scales the root's row as in :func:`hierarchy_parent_from_m`. Right parents with the ground-truth labels of the nine
    synthetic categories (500 shapes, fragments left out): 0.80 with the paper's rule, 0.98
    with this one (docs/analysis.md, "The conditional tree").

    Returns (L,) parent labels, ``-1`` for the root.
    """
    C, N, groups, inner, held_by = (np.asarray(a, np.float64) for a in stats[:5])
    if C.shape != N.shape or C.ndim != 2 or C.shape[0] != C.shape[1]:
        raise ValueError(f"C and N must be square and of one shape, got {C.shape}, {N.shape}")
    top = groups.argmax(axis=1)
    u = np.flatnonzero((inner > 0) & (groups[np.arange(len(C)), top] >= group_share * inner))
    u = u[u > 0]
    # the v nodes held by a group of v's: pieces, not counted among the v parts
    group_of = np.zeros_like(C)
    group_of[u, top[u]] = 1.0
    held = held_by @ group_of
    pseudo = (SHARE_PRIOR if prior is None else float(prior)) * float(stats.n_shapes)
    n = np.maximum(N - held, C) + pseudo
    c = C.copy()
    c[0] += pseudo  # the prior parts hang from the root
    share = np.divide(c, n, out=np.zeros_like(C), where=n > 0) + 1e-6
    share[u, top[u]] = 1e-6  # a group of v's is not v's parent
    return _tree_of_weights(share, root_weight)


def hierarchy_parent_conditional_naive(label, parent, shape_index, n_labels,
                                       root_weight=1.0, group_share=GROUP_OF_ONE_SHARE,
                                       prior=None):
    """Reference for :func:`conditional_statistics` + :func:`hierarchy_parent_conditional`,
    node by node and shape by shape; returns ``(parent labels, ConditionalStatistics)``."""
    L = int(n_labels)
    C, N, groups, inner = np.zeros((L, L)), np.zeros((L, L)), np.zeros((L, L)), np.zeros(L)
    held_by = np.zeros((L, L))
    ok = [parent[i] >= 0 and label[i] >= 0 and label[parent[i]] >= 0 for i in range(len(label))]
    for i in range(len(label)):
        if ok[i]:
            C[int(label[parent[i]]), int(label[i])] += 1
        kids = [int(label[j]) for j in range(len(label)) if ok[j] and parent[j] == i]
        if kids:
            inner[int(label[i])] += 1
            if len(kids) >= 2 and len(set(kids)) == 1:
                groups[int(label[i]), kids[0]] += 1
    top = [min(k for k in range(L) if groups[u, k] == groups[u].max()) for u in range(L)]
    for s in {int(x) for x in shape_index}:
        nodes = [i for i in range(len(label)) if int(shape_index[i]) == s]
        have = {0} | {int(label[i]) for i in nodes if parent[i] >= 0 and label[i] >= 0}
        for i in nodes:
            if parent[i] >= 0 and label[i] >= 0:
                for u in have:
                    N[u, int(label[i])] += 1
            if ok[i] and int(label[i]) == top[int(label[parent[i]])]:
                for w in have:
                    held_by[w, int(label[parent[i]])] += 1
    group = [u > 0 and inner[u] > 0 and groups[u, top[u]] >= group_share * inner[u] for u in range(L)]
    n_shapes = len({int(x) for x in shape_index})
    pseudo = (SHARE_PRIOR if prior is None else prior) * n_shapes
    W = np.full((L, L), np.inf)
    for u in range(L):
        for v in range(L):
            held = sum(held_by[u, k] for k in range(L) if group[k] and top[k] == v)
            n = max(N[u, v] - held, C[u, v]) + pseudo
            share = ((C[u, v] + (pseudo if u == 0 else 0.0)) / n if n > 0 else 0.0) + 1e-6
            if group[u] and v == top[u]:
                share = 1e-6
            if u == 0:
                share *= root_weight
            W[u, v] = -np.log(share)
    return directed_mst(W, root=0), ConditionalStatistics(C, N, groups, inner, held_by, n_shapes)


#: the naming's share guard (default of ``PartAnalyzer(match_min_share=...)``; session 23): a
#: tag is not matched to a cluster whose tags show it below this share (:func:`assign_tags`)
MATCH_MIN_SHARE = 0.25
#: the confidence of :func:`share_upper_bound` (one-sided)
MATCH_CONFIDENCE = 0.95


def share_upper_bound(counts, confidence: float = MATCH_CONFIDENCE) -> np.ndarray:
    """(T, K): the one-sided Clopper-Pearson upper bound, at ``confidence``, of the share of
    tag ``t`` among cluster ``k``'s tags, from ``counts[t, k]`` of ``counts[:, k].sum()``
    (1 where the tag is all of them; 0 where the cluster has no tags)."""
    from scipy.stats import beta

    c = np.asarray(counts, dtype=np.float64)
    n = np.broadcast_to(c.sum(axis=0, keepdims=True), c.shape)
    out = np.ones_like(c)
    part = c < n
    out[part] = beta.ppf(confidence, c[part] + 1.0, n[part] - c[part])
    out[n == 0] = 0.0
    return out


def assign_tags(counts, min_share: float | None = None) -> dict[int, int]:
    """Tags <-> clusters by linear assignment (Sec. 4.3).

    Parameters
    ----------
    counts : (T, K) int
        ``counts[t, k]``: input parts tagged ``t`` whose label is cluster ``k``.
    min_share : float or None
        Beyond the paper (session 23): tag ``t`` may be matched to cluster ``k`` unless the
        input tags show, with confidence :data:`MATCH_CONFIDENCE`, that ``t`` is less than this
        share of ``k``'s tags: the one-sided Clopper-Pearson upper bound of the share, from
        ``counts[t, k]`` of ``counts[:, k].sum()`` tags, must reach ``min_share``. The
        assignment is taken over the admissible pairs only. Without it a tag whose own
        clusters are all taken goes to whatever free cluster holds one or two of its (wrong)
        tags: a cluster of 3,261 motorbike wheels with 98 ``wheel`` tags and 3 ``seat`` tags
        (bound 0.07) was named ``seat``. A cluster with few tags keeps a rare tag's name (1
        ``roof`` among 5 tags: bound 0.66). None: every pair admissible (the paper).

    Returns
    -------
    dict cluster -> tag
        One-to-one, maximising the number of agreeing input tags; pairs with zero agreement
        (or not admissible) are left unmatched (such clusters get ``cluster_N`` names).
    """
    from scipy.optimize import linear_sum_assignment

    c = np.asarray(counts, dtype=np.float64)
    if c.size == 0:
        return {}
    if min_share is not None:
        c = np.where(share_upper_bound(c) >= float(min_share), c, 0.0)
    rows, cols = linear_sum_assignment(c, maximize=True)
    return {int(k): int(t) for t, k in zip(rows, cols) if c[t, k] > 0}


#: merge_tagged's rate guard (default of ``build_hierarchy(merge_min_rate=...)`` and
#: ``PartAnalyzer(merge_min_rate=...)``; session 18): a cluster joins tag t's label only if its
#: share of t-tagged nodes is at least this times the share in the cluster matched to t
MERGE_MIN_RATE = 0.2

#: merge_tagged's guard: a cluster with at least this many children per node (in M's
#: statistics) is a cluster of group nodes
GROUP_CHILDREN_PER_NODE = 0.5


def _same_kind(k, j, stats, sizes) -> bool:
    """Whether clusters ``k`` and ``j`` may be one part for ``merge_tagged``: False when one
    is a cluster of group nodes (at least :data:`GROUP_CHILDREN_PER_NODE` children per node
    in the statistics ``stats`` of M, index = cluster + 1) and the other has fewer than half
    as many children per node. A body group named `wheel` by a few wrong names has ~10
    children per node; the wheel cluster it would join has about 1."""
    a = stats[np.array([k, j]) + 1, 1:].sum(1) / np.maximum(sizes[[k, j]], 1)
    hi, lo = float(a.max()), float(a.min())
    return not (hi >= GROUP_CHILDREN_PER_NODE and lo < 0.5 * hi)


def build_hierarchy(M, node_cluster, node_tag, tag_names, min_parts: int = 1,
                    root_weight: float = 1.0, merge_tagged: bool = False, m_bar=None,
                    rule: str = "paper", node_parent=None, node_shape=None, tree_exclude=None,
                    merge_min_rate: float | None = None, match_min_share: float | None = None):
    """The outputs of Sec. 4.3 from a fitted model.

    Parameters
    ----------
    M : (D+1, D+1) float
        Parent-child matrix over labels (0 = root, k+1 = cluster k).
    node_cluster : (N,) int
        Argmax cluster of every node (``-1`` for roots).
    node_tag : (N,) int
        Input tag of every node (``-1`` untagged).
    tag_names : list of str
    min_parts : int
        Clusters with fewer argmax parts are pruned from the hierarchy.
    root_weight : float
        See :func:`hierarchy_parent_from_m` (1 = the paper).
    merge_tagged : bool
        Beyond the paper (whose linear assignment is one-to-one): after the assignment, an
        unmatched cluster holding at least 2 input-tagged parts, at least half of them with one
        tag whose cluster was matched, joins that tag's label (one part split over several
        clusters, e.g. front and rear wheels, is labeled as one), unless one of the two is a
        cluster of group nodes and the other is not (:func:`_same_kind`; since session 10).
        The tree is then taken from the label-level sufficient statistics (``m_bar`` summed
        over the merged clusters).
    merge_min_rate : float or None
        With ``merge_tagged``: a cluster joins tag t's label only if its share of t-tagged
        nodes is at least ``merge_min_rate`` times the share in the cluster matched to t (None:
        no such check, as before session 18). A few wrong names on a cluster of another part
        (bus body groups named ``wheel``) are a majority of its few tags, but a far smaller
        share of its nodes than the tag's own cluster has (:data:`MERGE_MIN_RATE`, the
        estimator's default).
    match_min_share : float or None
        A tag is not matched to a cluster whose input tags show it below this share of them
        (:func:`assign_tags`; None: any cluster, the paper).
    m_bar : (D+1, D+1) float, optional
        Sufficient statistics of M (Eq. ``eqn:updatecm_minibatch``); needed for merging (when
        absent, ``M`` scaled by the cluster sizes stands in).
    rule : "paper" or "conditional"
        How the tree is taken: from M (:func:`hierarchy_parent_from_m`, the paper) or from
        the final hard labels by :func:`hierarchy_parent_conditional` (beyond the paper),
        which needs ``node_parent`` and ``node_shape``.
    node_parent, node_shape : (N,) int, optional
        Parent and shape of every node (``rule="conditional"``).
    tree_exclude : (N,) bool, optional
        Nodes left out of the counts of the conditional tree (not of the naming): the
        leaves of soups under the root (``PartAnalyzer(root_soup="tree")``).

    Returns
    -------
    hierarchy : CanonicalHierarchy
        Label ``i`` (``i >= 1``) comes from cluster ``hierarchy.cluster[i]``; labels are
        ordered by cluster index. Names: the matched tag, else ``cluster_N`` (N = cluster index).
    cluster_to_label : (D,) int64
        Hierarchy label of every cluster (``-1`` for pruned clusters).
    tag_map : dict cluster -> tag name
    """
    M = np.asarray(M, dtype=np.float64)
    D = M.shape[0] - 1
    node_cluster = np.asarray(node_cluster, np.int64)
    node_tag = np.asarray(node_tag, np.int64)
    nr = node_cluster >= 0
    sizes = np.bincount(node_cluster[nr], minlength=D)
    used = np.flatnonzero(sizes >= max(1, min_parts))
    T = len(tag_names)
    m = nr & (node_tag >= 0)
    counts = count_pairs(node_tag[m], node_cluster[m], T, D)
    tmap = assign_tags(counts[:, used], match_min_share)
    tag_map = {int(used[k]): tag_names[t] for k, t in tmap.items()}
    merged: dict[int, int] = {}  # cluster -> the matched cluster it joins
    if m_bar is None:
        m_bar = M * np.concatenate([[1.0], sizes])[None, :]
    stats = np.asarray(m_bar, np.float64)
    if merge_tagged:
        tag_cluster = {t: int(used[k]) for k, t in tmap.items()}
        for k in used.tolist():
            if k in tag_map:
                continue
            col = counts[:, k]
            n = int(col.sum())
            t = int(col.argmax()) if n else -1
            if n >= 2 and 2 * int(col[t]) >= n and t in tag_cluster:
                if not _same_kind(k, tag_cluster[t], stats, sizes):
                    continue
                j = tag_cluster[t]
                if merge_min_rate is not None and \
                        col[t] / max(sizes[k], 1) < merge_min_rate * counts[t, j] / max(sizes[j], 1):
                    continue
                merged[k] = j
    own = np.array([k for k in used.tolist() if k not in merged], np.int64)
    names = [ROOT] + [tag_map.get(int(k), f"cluster_{int(k)}") for k in own]
    cluster_to_label = np.full(D, -1, np.int64)
    cluster_to_label[own] = np.arange(1, len(own) + 1)
    for k, target in merged.items():
        cluster_to_label[k] = cluster_to_label[target]
    if rule == "conditional":
        if node_parent is None or node_shape is None:
            raise ValueError('rule="conditional" needs node_parent and node_shape')
        lab = np.where(nr, cluster_to_label[np.maximum(node_cluster, 0)], 0)
        if tree_exclude is not None:
            lab = np.where(tree_exclude, -1, lab)
        parent = hierarchy_parent_conditional(
            conditional_statistics(lab, node_parent, node_shape, len(own) + 1), root_weight)
    elif rule != "paper":
        raise ValueError(f"rule must be 'paper' or 'conditional', got {rule!r}")
    elif not merged:
        parent = hierarchy_parent_from_m(M, np.concatenate([[0], own + 1]), root_weight)
    else:
        group = np.full(D + 1, -1, np.int64)  # M index -> label (-1: pruned)
        group[0] = 0
        group[np.flatnonzero(cluster_to_label >= 0) + 1] = cluster_to_label[cluster_to_label >= 0]
        keep = np.flatnonzero(group >= 0)
        L1 = len(own) + 1
        G = np.zeros((len(keep), L1))
        G[np.arange(len(keep)), group[keep]] = 1.0
        m_lab = G.T @ stats[np.ix_(keep, keep)] @ G
        from .estep import normc

        parent = hierarchy_parent_from_m(normc(m_lab, 1e-6), None, root_weight)
    h = CanonicalHierarchy(names, parent, np.concatenate([[-1], own]))
    return h, cluster_to_label, tag_map
