"""Two parts of one parent told apart by their sizes (beyond the paper; ``PartAnalyzer(
sibling_split=...)``).

A guitar's headstock and the neck shaft it sits on are children of one `neck` node, look
alike to the embedding (long thin boxes), and come out of the fit in one cluster: the
nest split (:mod:`~.nesting`) names them together `neck_part`. The headstock, never tagged,
is then not found, and the tree cannot give it a parent of its own. Their sizes tell them
apart: in every neck the shaft is the longer of the two. Parts that repeat (four legs, two
wheels, a mirror on each side) are as large as each other.

The split, after the fit and the position split (:mod:`~.placement`), for every label ``v``:
its nodes are put in two groups by the logarithm of their diameter (App. A's bounding-box
diameter in the whole shape's frame; 2-means in one dimension, so a threshold). The
*sibling pairs* of ``v`` are the pairs of nodes labeled ``v`` with one parent (two children
after one another, in node order, of one parent, so a parent with three such children gives
two pairs). When at least ``rate`` of at least :data:`SIBLING_MIN_PAIRS` sibling pairs have
one node in each group, and the smaller group holds at least :data:`SIBLING_MIN_SHARE` of
``v``'s nodes, ``v`` is two parts: the group with the higher rate of the tag ``v`` stands
for (the larger group when ``v`` stands for none, or neither holds a tag) keeps ``v``, and
the other becomes ``<name>_large`` or ``<name>_small``, which stands for no tag. Repeated
parts almost never pass: random pairs land in different groups at a rate of at most one
half. The tree is then taken again over the enlarged label set.

A node takes a side by its diameter against the threshold, except the fragments (the pieces
of an exploded part, :mod:`~.fragments`), which take their container's side when the
container has the label: a shaft's pieces are small, but they are the shaft. This applies to
new nodes as to the training nodes (:func:`apply_sibling_splits`). One pass: a label split
off is not split again.

Measured in session 24 (``docs/analysis.md``, "Two parts of one parent told apart by their
sizes").
"""

from __future__ import annotations

import numpy as np

from .fragments import follow_containers

#: a label needs at least this many sibling pairs to be judged
SIBLING_MIN_PAIRS = 20
#: the share of sibling pairs with one node on each side, at least (``sibling_split``'s default)
SIBLING_MIN_RATE = 0.9
#: the smaller side holds at least this share of the label's nodes
SIBLING_MIN_SHARE = 0.1
#: how the threshold between the two sizes is found (read when called): ``"two_means"`` (the
#: default), 2-means of all the label's log diameters; ``"pairs"`` (screened in session 24, not
#: the default), the threshold that puts the most sibling pairs on its two sides
#: (:func:`pair_threshold`)
SIBLING_THRESHOLD = "two_means"
#: None (the default), or: a label whose two sides' tag rates are within this factor of each
#: other is not split (both sides are what the artists tag alike; screened in session 24)
SIBLING_TAG_RATIO = None
#: which two children of a parent make its sibling pairs (read when called): ``"consecutive"``
#: (the default), children after one another in node order; ``"extremes"`` (screened in session
#: 25), one pair per parent, its smallest and its largest child of the label, so that a parent
#: holding one large part and several small repeated ones (a body shell and its knobs) counts
#: once, as apart, rather than once per repeated child
SIBLING_PAIRS = "consecutive"


def log_size(diameter) -> np.ndarray:
    """(N,) the logarithm of the nodes' diameters (App. A's ``diameter`` group, (N,) or
    (N, 1)), floored at 1e-9 so that a degenerate part does not give ``-inf``."""
    d = np.asarray(diameter, np.float64).reshape(-1)
    return np.log(np.maximum(d, 1e-9))


def feature_sizes(features):
    """:func:`log_size` of a feature mapping's ``diameter`` group, None without one."""
    return None if "diameter" not in features else log_size(features["diameter"])


def sibling_pairs(label, parent, v: int, size=None):
    """``(a, b)``: the sibling pairs of label ``v``, node indices; pairs are consecutive
    children (in node order) labeled ``v`` of one parent. With ``size`` ((N,) log diameters),
    one pair per parent with two or more such children instead: its smallest child (the first
    in node order on ties) and its largest (the last on ties, so the two differ), ordered by
    parent."""
    label = np.asarray(label, np.int64)
    parent = np.asarray(parent, np.int64)
    nodes = np.flatnonzero((label == v) & (parent >= 0))
    if len(nodes) < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if size is not None:
        sz = np.asarray(size, np.float64).reshape(-1)[nodes]
        par = parent[nodes]
        up = np.lexsort((nodes, sz, par))  # by parent, then size up, then node order
        down = np.lexsort((-nodes, -sz, par))  # by parent, then size down, then node order down
        p = par[up]  # the same parents' runs in both orders
        first = np.flatnonzero(np.r_[True, p[1:] != p[:-1]])
        many = np.r_[first[1:], len(p)] - first > 1
        return nodes[up][first[many]], nodes[down][first[many]]
    order = np.argsort(parent[nodes], kind="stable")
    s = nodes[order]
    same = parent[s[1:]] == parent[s[:-1]]
    return s[:-1][same], s[1:][same]


def sibling_pairs_naive(label, parent, v: int, size=None):
    """Reference for :func:`sibling_pairs`, parent by parent."""
    kids = {}
    for i, (lab, p) in enumerate(zip(np.asarray(label).tolist(), np.asarray(parent).tolist())):
        if lab == v and p >= 0:
            kids.setdefault(p, []).append(i)
    a, b = [], []
    for p in sorted(kids):
        if size is not None:
            if len(kids[p]) < 2:
                continue
            sz = [float(size[i]) for i in kids[p]]
            a.append(kids[p][sz.index(min(sz))])
            b.append(kids[p][len(sz) - 1 - sz[::-1].index(max(sz))])
            continue
        for x, y in zip(kids[p][:-1], kids[p][1:]):
            a.append(x)
            b.append(y)
    return np.asarray(a, np.int64), np.asarray(b, np.int64)


def pair_threshold(size, a, b, rows, min_share: float = SIBLING_MIN_SHARE):
    """``(threshold, rate)``: the log diameter that puts the most sibling pairs ``(a, b)`` on
    its two sides (a pair is apart when its smaller size is at or below the threshold and its
    larger above), among those leaving at least ``min_share`` of the label's nodes ``rows`` on
    each side; the first such size on ties, moved halfway to the next larger size of ``rows``.
    ``rate``: the share of pairs apart. ``(None, 0.0)`` when no size leaves both sides large
    enough."""
    size = np.asarray(size, np.float64).reshape(-1)
    lo, hi = np.minimum(size[a], size[b]), np.maximum(size[a], size[b])
    cand = np.unique(np.concatenate([lo, hi]))
    s = np.sort(size[rows])
    above = len(s) - np.searchsorted(s, cand, side="right")
    ok = (above >= min_share * len(s)) & (len(s) - above >= min_share * len(s))
    if not ok.any():
        return None, 0.0
    apart = np.searchsorted(np.sort(lo), cand, side="right") - np.searchsorted(np.sort(hi), cand, side="right")
    i = int(np.argmax(np.where(ok, apart, -1)))
    nxt = s[np.searchsorted(s, cand[i], side="right")]  # ok: some node lies above
    return float((cand[i] + nxt) / 2), float(apart[i] / len(a))


def pair_threshold_naive(size, a, b, rows, min_share: float = SIBLING_MIN_SHARE):
    """Reference for :func:`pair_threshold`, candidate by candidate and pair by pair."""
    size = [float(x) for x in np.asarray(size).reshape(-1)]
    sizes = sorted(size[r] for r in rows)
    best, best_t = -1, None
    for t in sorted({size[i] for i in list(a) + list(b)}):
        up = sum(x > t for x in sizes)
        if up < min_share * len(sizes) or len(sizes) - up < min_share * len(sizes):
            continue
        n = sum(min(size[i], size[j]) <= t < max(size[i], size[j]) for i, j in zip(a, b))
        if n > best:
            best, best_t = n, t
    if best_t is None:
        return None, 0.0
    nxt = min(x for x in sizes if x > best_t)
    return (best_t + nxt) / 2, best / len(a)


def sibling_splits(label, size, tagged, parent, n_labels: int, rate: float = SIBLING_MIN_RATE,
                   min_pairs: int = SIBLING_MIN_PAIRS, min_share: float = SIBLING_MIN_SHARE,
                   seed: int = 0):
    """The labels to split by size.

    Parameters
    ----------
    label : (N,) int
        Hard label of every node (0: roots; ``-1``: left out of the decision).
    size : (N,) float
        The nodes' log diameters (:func:`log_size`).
    tagged : (N,) bool
        Nodes whose input tag is the tag their label stands for.
    parent : (N,) int
    n_labels : int
    rate, min_pairs, min_share
        The thresholds of the module's rule.

    Returns
    -------
    split : (k,) int
        The labels split, ascending; the new label of ``split[i]`` is ``n_labels + i``.
    threshold : (k,) float
        The log diameter between the two sides.
    large : (k,) bool
        True where the side above the threshold is the one that splits off.
    stats : list of dict
        Per label split: its nodes, the new label's nodes, the pairs and their split rate,
        the tagged nodes of each side.
    """
    from .placement import two_means

    label = np.asarray(label, np.int64)
    size = np.asarray(size, np.float64).reshape(-1)
    tagged = np.asarray(tagged, bool)
    parent = np.asarray(parent, np.int64)
    split, thr, large, stats = [], [], [], []
    for v in range(1, int(n_labels)):
        a, b = sibling_pairs(label, parent, v, size if SIBLING_PAIRS == "extremes" else None)
        if len(a) < min_pairs:
            continue
        rows = np.flatnonzero(label == v)
        if np.ptp(size[rows]) <= 1e-12:  # one size: nothing to split (and no 2-means warning)
            continue
        if SIBLING_THRESHOLD == "pairs":
            t, _ = pair_threshold(size, a, b, rows, min_share)
            if t is None:
                continue
        else:
            _, c = two_means(size[rows, None], seed)
            t = float(c[:, 0].mean())
        up = size[rows] > t
        n_up = int(up.sum())
        if min(n_up, len(rows) - n_up) < min_share * len(rows):
            continue
        side = np.zeros(len(label), bool)
        side[rows] = up
        r = float((side[a] != side[b]).mean())
        if r < rate:
            continue
        k_up, k_down = int(tagged[rows][up].sum()), int(tagged[rows][~up].sum())
        r_up, r_down = k_up / n_up, k_down / (len(rows) - n_up)
        if k_up + k_down:  # the side with the higher tag rate keeps the label
            keep_up = r_up > r_down
            if SIBLING_TAG_RATIO is not None and min(r_up, r_down) > SIBLING_TAG_RATIO * max(r_up, r_down):
                continue
        else:
            keep_up = n_up > len(rows) - n_up
        split.append(v)
        thr.append(t)
        large.append(not keep_up)
        stats.append({"label": v, "nodes": len(rows),
                      "split_nodes": len(rows) - n_up if keep_up else n_up,
                      "pairs": len(a), "pair_rate": r, "tagged": k_up if keep_up else k_down,
                      "split_tagged": k_down if keep_up else k_up})
    return (np.asarray(split, np.int64), np.asarray(thr, np.float64), np.asarray(large, bool),
            stats)


def apply_sibling_splits(label, size, parent, split, threshold, large, n_labels: int,
                         follow=None) -> np.ndarray:
    """(N,) labels: a node labeled ``split[i]`` on the side of ``threshold[i]`` that splits off
    (above it where ``large[i]``, below it otherwise; a node at the threshold stays) takes
    ``n_labels + i``. ``follow`` (N,) bool, optional: nodes (the fragments) that take the
    side of their parent instead when the parent has the same label and is not in
    ``follow`` itself."""
    label = np.asarray(label, np.int64)
    split = np.asarray(split, np.int64)
    out = label.copy()
    if not len(split):
        return out
    size = np.asarray(size, np.float64).reshape(-1)
    parent = np.asarray(parent, np.int64)
    slot = np.full(max(int(n_labels), int(label.max()) + 1), -1, np.int64)
    slot[split] = np.arange(len(split))
    i = np.where(label >= 0, slot[np.clip(label, 0, len(slot) - 1)], -1)
    rows = np.flatnonzero(i >= 0)
    t, lg = np.asarray(threshold, np.float64)[i[rows]], np.asarray(large, bool)[i[rows]]
    off = np.zeros(len(label), bool)
    off[rows] = np.where(lg, size[rows] > t, size[rows] < t)
    out[off] = int(n_labels) + i[off]
    if follow is not None:
        follow_containers(out, label, parent, follow)
    return out


def apply_sibling_splits_naive(label, size, parent, split, threshold, large, n_labels: int,
                               follow=None) -> np.ndarray:
    """Reference for :func:`apply_sibling_splits`, one node at a time."""
    split = [int(s) for s in split]
    label = [int(x) for x in label]
    size = [float(x) for x in np.asarray(size).reshape(-1)]
    parent = [int(x) for x in parent]

    def off(n):
        k = split.index(label[n])
        return size[n] > threshold[k] if large[k] else size[n] < threshold[k]

    out = []
    for n, lab in enumerate(label):
        if lab in split:
            p = parent[n]
            if follow is not None and follow[n] and p >= 0 and label[p] == lab and not follow[p]:
                moved = off(p)
            else:
                moved = off(n)
            if moved:
                lab = int(n_labels) + split.index(lab)
        out.append(lab)
    return np.asarray(out, np.int64)


def sibling_names(names, split, large) -> list[str]:
    """``names`` followed by the new labels' names, ``<name>_large`` or ``<name>_small`` (a
    taken name gets ``_2``, ``_3``, ...)."""
    from .placement import suffixed_names

    return suffixed_names(names, split, large, "large", "small")


def split_siblings(hierarchy, label, size, tagged, parent, shape_index, root_weight: float = 1.0,
                   exclude=None, **kw):
    """The hierarchy with the labels of :func:`sibling_splits` added (``cluster`` -1) and the
    tree taken again by the conditional rule; returns ``(hierarchy, record)``, ``record`` a
    dict of ``split``, ``threshold``, ``large`` and ``stats`` (the hierarchy as it was when
    nothing splits). ``exclude``: nodes left out of the decision and of the tree's counts (the
    soups under the root). ``kw``: the thresholds of :func:`sibling_splits`."""
    from .placement import with_split_labels

    L = hierarchy.n_labels
    label = np.asarray(label, np.int64)
    lab = label if exclude is None else np.where(exclude, -1, label)
    split, thr, large, stats = sibling_splits(lab, size, tagged, parent, L, **kw)
    record = {"split": split, "threshold": thr, "large": large, "stats": stats}
    if not len(split):
        return hierarchy, record
    new = apply_sibling_splits(lab, size, parent, split, thr, large, L)
    names = sibling_names(hierarchy.labels, split, large)
    return with_split_labels(hierarchy, new, parent, shape_index, names, root_weight), record
