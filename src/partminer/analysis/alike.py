"""Group labels that play one role (beyond the paper; ``PartAnalyzer(alike_overlap=...)``).

The clustering can give one whole part two labels. In the synthetic guitars the body group
(shell, bridge, knobs, pickguard) lands in the label named `body` in most shapes and, in the
others, in the outer label of the nest split of a body-shell cluster (``cluster_10_group``).
The tree then hangs the bridges and knobs from whichever of the two holds more of them, and
the other half of the collection has its body's parts in the wrong place.

Two such labels are recognised by what they hold, not by where they lie in f: both are
*group labels* (their nodes have on average at least :data:`GROUP_MIN_CHILDREN` children),
their children carry the same labels in about the same proportions, and no shape has both
(a part that is present once per shape is given one label or the other). The rule: labels
``u`` and ``w`` are one part when

* each is a group label present in at least :data:`ALIKE_MIN_SHAPES` shapes,
* the overlap of their children's label distributions, ``sum_v min(P(v | u), P(v | w))``
  (fragments left out, as for the tree), is at least ``overlap`` (:data:`ALIKE_OVERLAP`),
* they share a shape in at most :data:`ALIKE_COOCCUR` of the shapes of the rarer one,
* they do not stand for two different tags (:func:`~.nesting.label_tags`), and
* the label folded away has no outer label of its own (a split label keeps its pair).

Pairs are taken by decreasing overlap (union-find). Of a pair, the label that survives is
the one named after a tag, else the one that stands for a tag, else the one with more
nodes. The label folded away disappears from the hierarchy: its clusters map to the
survivor (``cluster_to_label``), an outer label's inner label takes the survivor as its
outer label, and the tree is taken again by the conditional rule. Like the nest split this
looks only at hard labels and scene graphs, so new data gets the same labels
(:func:`~.nesting.node_labels`).

Measured in session 13 (docs/analysis.md, "Group labels of one role").
"""

from __future__ import annotations

import numpy as np

from ..geometry import count_pairs

#: a group label's nodes have at least this many children on average
GROUP_MIN_CHILDREN = 1.0
#: two group labels whose children's label distributions overlap this much are one part ...
ALIKE_OVERLAP = 0.5
#: ... when at most this share of the rarer one's shapes has both
ALIKE_COOCCUR = 0.05
#: a group label counts only when present in at least this many shapes
ALIKE_MIN_SHAPES = 3


def _shape_presence(label, shape_index, n_labels: int) -> np.ndarray:
    """(S, L) bool: shape s has a non-root node labeled l (label ``-1``: left out)."""
    label = np.asarray(label, np.int64)
    _, shape = np.unique(np.asarray(shape_index, np.int64), return_inverse=True)
    S = int(shape.max()) + 1 if len(shape) else 0
    ok = label > 0
    return count_pairs(shape[ok], label[ok], S, n_labels) > 0


def child_profiles(label, parent, n_labels: int):
    """``(P, children, nodes)``: ``P[u, v]`` the share of the children of ``u`` nodes that
    are labeled ``v`` (rows of labels without children are 0); ``children[u]`` and
    ``nodes[u]`` the number of children of, and of, the ``u`` nodes. Nodes labeled ``-1``
    (left out, e.g. fragments) count neither as parents nor as children."""
    from .hierarchy import conditional_statistics

    label = np.asarray(label, np.int64)
    L = int(n_labels)
    # the parent-child label counts of the conditional tree (one shape: only C is used)
    C = conditional_statistics(label, parent, np.zeros(len(label), np.int64), L).C
    children = C.sum(1)
    nodes = np.bincount(label[label >= 0], minlength=L).astype(np.float64)
    P = np.divide(C, children[:, None], out=np.zeros_like(C), where=children[:, None] > 0)
    return P, children, nodes


def _padded(outer, n: int) -> np.ndarray:
    """The nest split's ``outer`` (indexed by the labels before the split) as (n,), ``-1``
    for the labels it does not reach (the outer labels themselves)."""
    out = np.full(n, -1, np.int64)
    if outer is not None:
        outer = np.asarray(outer, np.int64)[:n]
        out[: len(outer)] = outer
    return out


def _two_tags(tags_of, a: int, b: int) -> bool:
    """Whether labels ``a`` and ``b`` stand for two different tags."""
    return tags_of[a] is not None and tags_of[b] is not None and tags_of[a] != tags_of[b]


def _survivor_order(names, tags_of, nodes):
    """Sort key of a label as a survivor: named after a tag, standing for one, larger."""
    return lambda u: (tags_of[u] is not None and names[u] == tags_of[u],
                      tags_of[u] is not None, nodes[u], -u)


def _fold_pairs(pairs, names, tags_of, nodes, split) -> np.ndarray:
    """The union step of :func:`alike_merges` (shared with its reference, which checks the
    counts): ``pairs`` of ``(-overlap, u, w)`` taken in sorted order; (L,) survivors."""
    root = np.arange(len(names))
    key = _survivor_order(names, tags_of, nodes)
    for _, u, w in sorted(pairs):
        a, b = int(root[u]), int(root[w])
        if a == b or _two_tags(tags_of, a, b):
            continue
        keep, drop = (a, b) if key(a) >= key(b) else (b, a)
        if split[drop]:
            if split[keep]:
                continue
            keep, drop = drop, keep
        root[root == drop] = keep
    return root


def alike_merges(label, parent, shape_index, names, tags_of, outer=None,
                 overlap: float = ALIKE_OVERLAP, cooccur: float = ALIKE_COOCCUR,
                 min_children: float = GROUP_MIN_CHILDREN,
                 min_shapes: int = ALIKE_MIN_SHAPES) -> np.ndarray:
    """(L,) int: the label every label is folded into (itself when kept), by the rule of
    the module docstring.

    Parameters
    ----------
    label : (N,) int
        Hard label of every node (0: roots; ``-1``: left out, e.g. fragments).
    parent, shape_index : (N,) int
    names : list of str
        The L label names (``names[0]`` the root).
    tags_of : list of (str or None)
        The tag each label stands for (:func:`~.nesting.label_tags`).
    outer : (L0,) int, optional
        The nest split's outer labels (``-1``: none), indexed by the L0 <= L labels before
        the split; a label with one is never folded away.
    """
    L = len(names)
    P, children, nodes = child_profiles(label, parent, L)
    pres = _shape_presence(label, shape_index, L)
    n_shapes = pres.sum(0)
    split = _padded(outer, L) >= 0
    group = np.flatnonzero((children >= min_children * np.maximum(nodes, 1)) & (nodes > 0)
                           & (n_shapes >= max(1, min_shapes)))
    group = group[group > 0]
    pairs = []
    for i, u in enumerate(group.tolist()):
        for w in group[i + 1:].tolist():
            ov = float(np.minimum(P[u], P[w]).sum())
            both = int((pres[:, u] & pres[:, w]).sum())
            if ov >= overlap and both <= cooccur * min(n_shapes[u], n_shapes[w]):
                pairs.append((-ov, u, w))
    return _fold_pairs(pairs, names, tags_of, nodes, split)


def alike_merges_naive(label, parent, shape_index, names, tags_of, outer=None,
                       overlap=ALIKE_OVERLAP, cooccur=ALIKE_COOCCUR,
                       min_children=GROUP_MIN_CHILDREN, min_shapes=ALIKE_MIN_SHAPES):
    """Reference for :func:`alike_merges`, node by node and shape by shape."""
    L, n = len(names), len(label)
    kids = {u: [] for u in range(L)}
    count = [0] * L
    shapes = {u: set() for u in range(L)}
    for i in range(n):
        if label[i] < 0:
            continue
        count[label[i]] += 1
        if label[i] > 0:
            shapes[label[i]].add(int(shape_index[i]))
        if parent[i] >= 0 and label[parent[i]] >= 0:
            kids[label[parent[i]]].append(int(label[i]))
    prof = {u: {v: kids[u].count(v) / len(kids[u]) for v in set(kids[u])}
            for u in range(L) if kids[u]}
    group = [u for u in range(1, L) if count[u] and len(kids[u]) >= min_children * count[u]
             and len(shapes[u]) >= max(1, min_shapes)]
    pairs = []
    for u in group:
        for w in group:
            if u < w:
                ov = sum(min(prof[u].get(v, 0.0), prof[w].get(v, 0.0)) for v in range(L))
                both = len(shapes[u] & shapes[w])
                if ov >= overlap and both <= cooccur * min(len(shapes[u]), len(shapes[w])):
                    pairs.append((-ov, u, w))
    split = [outer is not None and u < len(outer) and outer[u] >= 0 for u in range(L)]
    return _fold_pairs(pairs, names, tags_of, count, split)


def fold_labels(hierarchy, into, cluster_to_label, outer=None):
    """Remove the labels folded into others (``into[l] != l``) and number the rest again.

    Returns ``(names, cluster, cluster_to_label, outer, old_to_new)``: the kept labels'
    names and clusters in their old order, the clusters' new labels, the outer labels in
    the new numbering (an outer label folded into ``s`` is replaced by ``s``) and the
    (L,) map from old to new labels. The tree is left to the caller."""
    into = np.asarray(into, np.int64)
    kept = np.flatnonzero(into == np.arange(len(into)))
    new = np.full(len(into), -1, np.int64)
    new[kept] = np.arange(len(kept))
    old_to_new = new[into]
    c2l = np.asarray(cluster_to_label, np.int64)
    c2l = np.where(c2l >= 0, old_to_new[np.maximum(c2l, 0)], -1)
    out = None
    if outer is not None:
        outer = _padded(outer, len(into))
        out = np.full(len(kept), -1, np.int64)
        has = kept[outer[kept] >= 0]
        out[new[has]] = old_to_new[outer[has]]
    names = [hierarchy.labels[i] for i in kept]
    return names, hierarchy.cluster[kept], c2l, out, old_to_new


def merge_alike(hierarchy, node_cluster, parent, shape_index, cluster_to_label, tag_names,
                outer=None, overlap: float = ALIKE_OVERLAP, root_weight: float = 1.0,
                exclude=None):
    """The hierarchy with the group labels of one role folded together
    (:func:`alike_merges`) and the tree taken again by the conditional rule.

    Parameters
    ----------
    hierarchy : CanonicalHierarchy
    node_cluster : (N,) int
        Argmax cluster of every node (``-1`` for the roots); the nodes' labels are
        :func:`~.nesting.node_labels` of it, before and after the folding.
    parent, shape_index : (N,) int
    cluster_to_label : (D,) int
    tag_names : sequence of str
    outer : (L,) int, optional
        The nest split's outer labels.
    exclude : (N,) bool, optional
        Nodes left out of the counts (as ``-1`` labels: the soups under the root).

    Returns
    -------
    hierarchy, cluster_to_label, outer, folded
        ``folded``: {name of a label folded away: name of the label it joined}; when it is
        empty the inputs are returned as they were.
    """
    from .hierarchy import CanonicalHierarchy, conditional_statistics, hierarchy_parent_conditional
    from .nesting import label_tags, node_labels

    names = hierarchy.labels
    def labels(c2l, out):
        lab = node_labels(node_cluster, parent, c2l, out)
        return lab if exclude is None else np.where(exclude, -1, lab)

    label = labels(cluster_to_label, outer)
    into = alike_merges(label, parent, shape_index, names, label_tags(names, tag_names, outer),
                        outer, overlap=overlap)
    folded = {names[u]: names[int(into[u])] for u in np.flatnonzero(into != np.arange(len(into)))}
    if not folded:
        return hierarchy, cluster_to_label, outer, folded
    new_names, cluster, c2l, out, _ = fold_labels(hierarchy, into, cluster_to_label, outer)
    lab = labels(c2l, out)
    tree = hierarchy_parent_conditional(
        conditional_statistics(lab, parent, shape_index, len(new_names)), root_weight)
    return CanonicalHierarchy(new_names, tree, cluster), c2l, out, folded
