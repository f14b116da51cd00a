"""Look-alike parts told apart by where they sit (beyond the paper; ``PartAnalyzer(
position_split=...)``).

Parts that look alike get one cluster: a car's taillights and headlights are small ellipsoids
of one size, a grille looks like a trunk lid or a door panel. When the artists tag only one
of them (`headlight`; no one tags taillights), the label named after the tag holds both, and
neither the fit nor the segmenter trained on its labels can tell them apart. Where they sit
in the shape can: headlights at the front, taillights at the back.

The split, after the fit, for every label ``v`` that stands for a tag: its nodes are put in
two groups by their centre of mass (App. A's ``com``, in the whole shape's frame; 2-means).
The two labels of a nest split (``headlight`` and ``headlight_part``) are judged as one.
The tagged nodes (those whose input tag is ``v``'s tag) of a real look-alike part all sit in
one group, while the other group, as large, holds almost no tag. So the other group splits
off as a label of its own, the *twin* ``<name>_twin``, when

* its share of tagged nodes is at most ``ratio`` times the first group's, and
* so few tags there are unlikely by chance: the binomial probability of at most that many
  tagged nodes among its nodes, at the label's overall tag rate, is below
  :data:`TWIN_P_VALUE`, and
* it holds at least :data:`TWIN_MIN_SHARE` of the label's nodes, in at least
  :data:`TWIN_MIN_SHAPES` shapes.

Parts in mirror pairs (left and right headlights) are tagged on both sides, so they do not
split. The tree is then taken again over the enlarged label set. A node takes the twin when
its centre of mass is nearer the twin group's centre than the other's, which applies to new
nodes as it did to the training nodes (:func:`apply_position_splits`). One pass: a twin is
not split again. A twin stands for no tag.

Measured in session 16 (``docs/analysis.md``, "Look-alike parts told apart by where they
sit").
"""

from __future__ import annotations

import numpy as np

#: the twin group's tag rate is at most this times the other group's
TWIN_RATIO = 0.25
#: the binomial probability of so few tags in the twin group is below this
TWIN_P_VALUE = 1e-3
#: the twin group holds at least this share of the label's nodes ...
TWIN_MIN_SHARE = 0.1
#: ... in at least this many shapes
TWIN_MIN_SHAPES = 3
#: a label needs at least this many tagged nodes to be judged
TWIN_MIN_TAGGED = 5
#: the twin label's name: the label's name + this
TWIN_SUFFIX = "_twin"


def two_means(points, seed: int = 0, n_init: int = 4):
    """``(group, centres)``: 2-means of ``points`` (n, d); ``group`` (n,) in {0, 1}, ``centres``
    (2, d). Deterministic for a seed."""
    from sklearn.cluster import KMeans
    from threadpoolctl import threadpool_limits

    points = np.asarray(points, np.float64)
    # one thread: on a busy machine KMeans' OpenMP threads spin against the other processes
    # (5,500 points: 1.8 s per fit with them, 0.03 s with one)
    with threadpool_limits(1):
        km = KMeans(n_clusters=2, n_init=n_init, random_state=seed).fit(points)
    return km.labels_.astype(np.int64), km.cluster_centers_


def position_splits(label, com, tagged, shape_index, n_labels: int, ratio: float = TWIN_RATIO,
                    p_value: float | None = None, min_share: float = TWIN_MIN_SHARE,
                    min_shapes: int = TWIN_MIN_SHAPES, min_tagged: int = TWIN_MIN_TAGGED,
                    families=None, seed: int = 0):
    """The labels to split by position, and where their two groups sit.

    Parameters
    ----------
    label : (N,) int
        Hard label of every node (0: roots; ``-1``: left out of the decision).
    com : (N, 3) float
        Centre of mass of every node.
    tagged : (N,) bool
        Nodes whose input tag is the tag their label stands for (all False for labels that
        stand for none: those are never split).
    shape_index : (N,) int
    n_labels : int
    families : list of lists of int, optional
        Labels judged together, as one label: the two labels of a nest split (the whole part
        and its main sub-part, :mod:`~.nesting`) split together or not at all, at the same
        place. A label in no family is judged alone.

    Returns
    -------
    split : (k,) int
        The labels split, ascending; the twin of ``split[i]`` is label ``n_labels + i``.
    centres : (k, 2, 3) float
        ``centres[i, 0]``: the centre of the group that keeps the label, ``centres[i, 1]``: the
        twin group's (one pair for all the labels of a family).
    stats : list of dict
        Per label split (in the order of ``split``): its family's node counts, tag counts and
        binomial probability.
    """
    from scipy.stats import binom

    p_value = TWIN_P_VALUE if p_value is None else float(p_value)  # read when called
    label = np.asarray(label, np.int64)
    com = np.asarray(com, np.float64)
    tagged = np.asarray(tagged, bool)
    si = np.asarray(shape_index, np.int64)
    fam = {}
    for f in families or ():
        f = sorted({int(v) for v in f if 0 < int(v) < n_labels})
        for v in f:
            fam[v] = f
    found = {}
    for v in range(1, int(n_labels)):
        members = fam.get(v, [v])
        if v != members[0]:
            continue
        rows = np.flatnonzero(np.isin(label, members))
        t = tagged[rows]
        if int(t.sum()) < min_tagged or len(rows) < 4:
            continue
        group, c = two_means(com[rows], seed)
        n = np.bincount(group, minlength=2)
        k = np.bincount(group[t], minlength=2)
        if (n == 0).any():
            continue
        rate = k / n
        a = int(rate.argmax())
        b = 1 - a
        p = float(binom.cdf(k[b], n[b], t.mean()))
        if not (rate[b] <= ratio * rate[a] and p < p_value and n[b] >= min_share * len(rows)
                and len(np.unique(si[rows[group == b]])) >= min_shapes):
            continue
        st = {"nodes": len(rows), "twin_nodes": int(n[b]), "tagged": int(k[a]),
              "twin_tagged": int(k[b]), "p_value": p}
        for u in members:
            found[u] = (np.stack([c[a], c[b]]), {"label": u, **st})
    split = sorted(found)
    return (np.asarray(split, np.int64),
            np.asarray([found[v][0] for v in split], np.float64).reshape(-1, 2, 3),
            [found[v][1] for v in split])


def apply_position_splits(label, com, split, centres, n_labels: int) -> np.ndarray:
    """(N,) labels: a node whose label is ``split[i]`` and whose centre of mass is nearer
    ``centres[i, 1]`` than ``centres[i, 0]`` takes the twin ``n_labels + i``; the others keep
    theirs (ties keep the label)."""
    label = np.asarray(label, np.int64)
    split = np.asarray(split, np.int64)
    if not len(split):
        return label.copy()
    com = np.asarray(com, np.float64)
    centres = np.asarray(centres, np.float64)
    slot = np.full(max(int(n_labels), label.max() + 1), -1, np.int64)
    slot[split] = np.arange(len(split))
    i = np.where(label >= 0, slot[np.clip(label, 0, len(slot) - 1)], -1)
    rows = np.flatnonzero(i >= 0)
    c = centres[i[rows]]  # (r, 2, 3)
    d = ((com[rows, None, :] - c) ** 2).sum(-1)
    out = label.copy()
    twin = d[:, 1] < d[:, 0]
    out[rows[twin]] = int(n_labels) + i[rows[twin]]
    return out


def apply_position_splits_naive(label, com, split, centres, n_labels: int) -> np.ndarray:
    """Reference for :func:`apply_position_splits`, one node at a time."""
    out = []
    split = [int(s) for s in split]
    for lab, x in zip(label, com):
        lab = int(lab)
        if lab in split:
            i = split.index(lab)
            keep = sum((float(a) - float(b)) ** 2 for a, b in zip(x, centres[i][0]))
            twin = sum((float(a) - float(b)) ** 2 for a, b in zip(x, centres[i][1]))
            if twin < keep:
                lab = int(n_labels) + i
        out.append(lab)
    return np.asarray(out, np.int64)


def with_new_names(names, bases) -> list[str]:
    """``names`` followed by ``bases``, each made unique (a taken name gets ``_2``, ``_3``,
    ...): the names of labels added by a split."""
    names = list(names)
    taken = set(names)
    out = []
    for base in bases:
        name, i = base, 2
        while name in taken:
            name, i = f"{base}_{i}", i + 1
        taken.add(name)
        out.append(name)
    return names + out


def with_split_labels(hierarchy, new_label, parent, shape_index, names, root_weight: float = 1.0):
    """``hierarchy`` with the labels a split added at its end (named ``names``, the whole new
    list; ``cluster`` -1) and the tree taken again by the conditional rule from the nodes' new
    hard labels ``new_label`` (``-1``: left out of the counts). Shared by the position, sibling
    and height splits."""
    from .hierarchy import CanonicalHierarchy, conditional_statistics, hierarchy_parent_conditional

    n = len(names)
    tree = hierarchy_parent_conditional(conditional_statistics(new_label, parent, shape_index, n), root_weight)
    cluster = np.concatenate([hierarchy.cluster, np.full(n - hierarchy.n_labels, -1, np.int64)])
    return CanonicalHierarchy(list(names), tree, cluster)


def suffixed_names(names, split, flags, if_true: str, if_false: str) -> list[str]:
    """``names`` followed by ``<name>_<if_true>`` or ``<name>_<if_false>`` for every label of
    ``split`` by its flag (a taken name gets ``_2``, ``_3``, ...)."""
    names = list(names)
    return with_new_names(names, [f"{names[v]}_{if_true if f else if_false}" for v, f in
                                  zip(np.asarray(split, np.int64).tolist(), np.asarray(flags, bool).tolist())])


def twin_names(names, split) -> list[str]:
    """``names`` followed by the twins' names, ``<name>_twin`` (a taken name gets ``_2``,
    ``_3``, ...)."""
    names = list(names)
    return with_new_names(names, [f"{names[v]}{TWIN_SUFFIX}" for v in np.asarray(split, np.int64).tolist()])


def tagged_nodes(label, tags, tag_names, label_tag_names) -> np.ndarray:
    """(N,) bool: nodes whose input tag (index into ``tag_names``, ``-1`` untagged) is the tag
    their label stands for (``label_tag_names[label]``, None: none)."""
    index = {t: i for i, t in enumerate(tag_names)}
    tag_of = np.array([index.get(t, -2) if t is not None else -2 for t in label_tag_names] + [-2],
                      np.int64)
    label = np.asarray(label, np.int64)
    tags = np.asarray(tags, np.int64)
    lab = np.where(label >= 0, label, len(tag_of) - 1)
    return (tags >= 0) & (tag_of[lab] == tags)


def split_hierarchy(hierarchy, label, com, tagged, parent, shape_index, root_weight: float = 1.0,
                    exclude=None, **kw):
    """The hierarchy with the twins of :func:`position_splits` added (``cluster`` -1) and the
    tree taken again by the conditional rule; returns ``(hierarchy, split, centres, stats)``
    (the hierarchy as it was when nothing splits). ``exclude``: nodes left out of the decision
    and of the tree's counts (the soups under the root). ``kw``: the thresholds of
    :func:`position_splits`."""
    L = hierarchy.n_labels
    label = np.asarray(label, np.int64)
    lab = label if exclude is None else np.where(exclude, -1, label)
    split, centres, stats = position_splits(lab, com, tagged, shape_index, L, **kw)
    if not len(split):
        return hierarchy, split, centres, stats
    new = apply_position_splits(lab, com, split, centres, L)
    h = with_split_labels(hierarchy, new, parent, shape_index, twin_names(hierarchy.labels, split), root_weight)
    return h, split, centres, stats
