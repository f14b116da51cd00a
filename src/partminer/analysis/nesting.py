"""Labels nested in themselves (beyond the paper; ``PartAnalyzer(nest_share=...)``).

A canonical hierarchy is a tree of labels, so no label can be its own parent. Yet the
clustering often gives a part and its main sub-part one label: a chair's seat group (seat
surface + seat frame) lies next to the seat surface in f, and the artists tag both `seat`;
a guitar's body group and its body shell are both `body`. Then the label's nodes hold nodes
of the same label, the tree has nowhere to put the group, and the ground-truth `seat` group
is merged into the surfaces.

The split: a label ``v`` whose nodes hold a node labeled ``v`` (a child, fragments left out)
in at least ``share`` of the shapes that have a ``v`` gets a second label, its *outer* label;
every ``v`` node with a ``v`` child takes it. The tree is then taken over the enlarged label
set, where the outer label can be ``v``'s parent. The rule only looks at the final hard
labels and the scene graphs, so it applies to new data as it did to the training nodes
(:func:`apply_nesting`). One pass: an outer label is not split again. Names
(:func:`split_names`): when ``v`` is named after a tag, the outer label, the whole part,
takes the tag's name and ``v`` becomes ``<tag>_part``; otherwise the outer label is
``<name>_group``. Both stand for the tag (:func:`label_tags`).

Measured in session 12 (nine categories, three seeds; ``docs/analysis.md``, "Labels nested in
themselves").
"""

from __future__ import annotations

import numpy as np

from ..geometry import count_pairs

#: a label nested in itself in at least this share of the shapes that have it is split
NEST_SHARE = 0.25
#: ... and in at least this many shapes
NEST_MIN_SHAPES = 3
#: the outer label's name: the inner label's name + this (an untagged label)
OUTER_SUFFIX = "_group"
#: the inner label's name when the outer label takes its tag: the tag + this
PART_SUFFIX = "_part"


def nested_nodes(label, parent) -> np.ndarray:
    """(N,) bool: non-root nodes with at least one child of their own label. Nodes labeled
    ``-1`` (left out, e.g. fragments) count neither as parents nor as children."""
    label = np.asarray(label, np.int64)
    parent = np.asarray(parent, np.int64)
    n = len(label)
    child = np.flatnonzero((parent >= 0) & (label >= 0))
    same = child[label[child] == label[parent[child]]]
    out = np.zeros(n, bool)
    out[parent[same]] = True
    return out & (parent >= 0) & (label > 0)


def nested_share(label, parent, shape_index, n_labels: int):
    """Per label: ``(shapes with a node of that label holding one of the same label, shapes
    with a node of that label)``, two (n_labels,) int arrays (fragments: label ``-1``)."""
    label = np.asarray(label, np.int64)
    parent = np.asarray(parent, np.int64)
    _, shape = np.unique(np.asarray(shape_index, np.int64), return_inverse=True)
    S = int(shape.max()) + 1 if len(shape) else 0

    def shapes_per_label(mask):
        return (count_pairs(label[mask], shape[mask], n_labels, S) > 0).sum(1)

    return shapes_per_label(nested_nodes(label, parent)), shapes_per_label((parent >= 0) & (label > 0))


def nested_share_naive(label, parent, shape_index, n_labels: int):
    """Reference for :func:`nested_share`, one node at a time."""
    nested = [set() for _ in range(n_labels)]
    having = [set() for _ in range(n_labels)]
    for i, (lab, p, s) in enumerate(zip(label, parent, shape_index)):
        if p < 0 or lab <= 0:
            continue
        having[lab].add(s)
        if any(parent[j] == i and label[j] == lab for j in range(len(label))):
            nested[lab].add(s)
    return (np.array([len(x) for x in nested], np.int64), np.array([len(x) for x in having], np.int64))


def outer_labels(label, parent, shape_index, n_labels: int, share: float = NEST_SHARE,
                 min_shapes: int = NEST_MIN_SHAPES) -> np.ndarray:
    """(n_labels,) int: the outer label of every label that is split (numbered from
    ``n_labels`` up, in label order), ``-1`` for the others. The root (0) is never split."""
    nested, having = nested_share(label, parent, shape_index, n_labels)
    split = (nested >= max(1, min_shapes)) & (nested >= share * np.maximum(having, 1))
    split[0] = False
    out = np.full(n_labels, -1, np.int64)
    out[split] = n_labels + np.arange(int(split.sum()))
    return out


def apply_nesting(label, parent, outer) -> np.ndarray:
    """(N,) labels: every node whose label has an outer label (``outer[label] >= 0``) and that
    holds a child of its own label takes the outer label; the others keep theirs."""
    label = np.asarray(label, np.int64)
    outer = np.asarray(outer, np.int64)
    if not len(outer) or (outer < 0).all():
        return label.copy()
    nest = nested_nodes(label, parent)
    o = np.where(label >= 0, outer[np.clip(label, 0, len(outer) - 1)], -1)
    return np.where(nest & (o >= 0), o, label)


def split_names(names, outer, tag_names=()) -> list[str]:
    """The names of the labels after the split: ``names`` followed by the outer labels' names.
    A split label named after a tag (in ``tag_names``) gives that name to its outer label, the
    whole part, and becomes ``<tag>_part`` (chair: ``seat`` -> ``seat_part``); any other split
    label keeps its name and its outer label is ``<name>_group``. A taken name gets ``_2``,
    ``_3``, ..."""
    names = list(names)
    tags = set(tag_names)
    taken = set(names)

    def free(base):
        name, i = base, 2
        while name in taken:
            name, i = f"{base}_{i}", i + 1
        taken.add(name)
        return name

    new = []
    for v in np.flatnonzero(np.asarray(outer) >= 0).tolist():
        if names[v] in tags:
            new.append(names[v])
            names[v] = free(f"{names[v]}{PART_SUFFIX}")
        else:
            new.append(free(f"{names[v]}{OUTER_SUFFIX}"))
    return names + new


def nest_hierarchy(hierarchy, label, parent, shape_index, share: float = NEST_SHARE,
                   min_shapes: int = NEST_MIN_SHAPES, root_weight: float = 1.0, tag_names=()):
    """The hierarchy with the outer labels of :func:`outer_labels` added, and the tree taken
    again by the conditional rule over the enlarged label set.

    Parameters
    ----------
    hierarchy : CanonicalHierarchy
        The hierarchy of the hard labels ``label``.
    label : (N,) int
        Hard label of every node (0: roots; ``-1``: left out, e.g. fragments).
    parent, shape_index : (N,) int
    tag_names : sequence of str
        The tags: a split label named after one gives the name to its outer label
        (:func:`split_names`).

    Returns
    -------
    hierarchy : CanonicalHierarchy
        The outer labels come last; their ``cluster`` is ``-1`` (no EM cluster of their own).
    outer : (hierarchy.n_labels,) int
        See :func:`outer_labels`; all ``-1`` when nothing is split (the hierarchy is then
        returned as it was).
    """
    from .hierarchy import CanonicalHierarchy, conditional_statistics, hierarchy_parent_conditional

    L = hierarchy.n_labels
    outer = outer_labels(label, parent, shape_index, L, share, min_shapes)
    k = int((outer >= 0).sum())
    if not k:
        return hierarchy, outer
    lab = apply_nesting(label, parent, outer)
    tree = hierarchy_parent_conditional(conditional_statistics(lab, parent, shape_index, L + k),
                                        root_weight)
    names = split_names(hierarchy.labels, outer, tag_names)
    cluster = np.concatenate([hierarchy.cluster, np.full(k, -1, np.int64)])
    return CanonicalHierarchy(names, tree, cluster), outer


def node_labels(cluster, parent, cluster_to_label, outer=None, frag=None) -> np.ndarray:
    """(N,) hierarchy labels of nodes from their argmax clusters (``-1`` for roots, which get
    label 0): ``cluster_to_label``, then :func:`apply_nesting` with ``outer`` (None: no
    split). Fragments (``frag``, bool) are neither split nor counted as children."""
    parent = np.asarray(parent, np.int64)
    lab = np.where(parent >= 0, np.asarray(cluster_to_label)[np.maximum(cluster, 0)], 0)
    if outer is None or not (np.asarray(outer) >= 0).any():
        return lab
    if frag is None or not np.any(frag):
        return apply_nesting(lab, parent, outer)
    return np.where(frag, lab, apply_nesting(np.where(frag, -1, lab), parent, outer))


def nest_pairs(outer) -> list[list[int]]:
    """``[[label, its outer label], ...]`` of a nest split's ``outer`` (None: none)."""
    if outer is None:
        return []
    outer = np.asarray(outer, np.int64)
    return [[int(v), int(outer[v])] for v in np.flatnonzero(outer >= 0)]


def label_tags(names, tag_names, outer=None) -> list[str | None]:
    """The input tag every label stands for: its name when that is a tag, else None; both
    labels of a split pair (``outer``) stand for the tag of the one named after it, since
    the artists tag both the part and its main sub-part with it."""
    tags = set(tag_names)
    out = [n if n in tags else None for n in names]
    for v in [] if outer is None else np.flatnonzero(np.asarray(outer) >= 0).tolist():
        o = int(outer[v])
        out[v] = out[o] = out[v] or out[o]
    return out


def part_synonyms(names) -> dict[str, str]:
    """``{"<tag>_part": "<tag>"}`` for every inner label of a split named after a tag (see
    :func:`split_names`): for mappings by name, where such a label stands for its tag."""
    return {n: n[: -len(PART_SUFFIX)] for n in names
            if n.endswith(PART_SUFFIX) and len(n) > len(PART_SUFFIX)}
