"""Two parts of one parent told apart by which sits lower (beyond the paper; ``PartAnalyzer(
height_split=...)``).

A chair's seat surface and the frame under it are children of one `seat` node and come out
of the fit in one cluster (`seat_part`): the frame is a box of the surface's footprint, of
about its size and shape, and no artist names it. In every seat that has both, the frame is
the lower of the two. Copies of one part (two mirrors, two arms) are the same size; parts
side by side sit at one height.

The split, after the sibling split (:mod:`~.siblings`), for every label ``v``: every parent
with exactly two children labeled ``v`` gives one pair, the lower and the higher of the two
by centre of mass along the up axis (App. A's ``com``, in the whole shape's frame;
:func:`~.siblings.sibling_pairs` with the heights as sizes). Parents with three or more such
children are left out: a row of knobs or four wheels, whose positions and sizes vary a little
from one to the next, would otherwise give their lowest one away. A pair is *apart* when the
higher sits more than ``tau`` above the lower and their log diameters differ by more than
:data:`HEIGHT_SIZE_GAP` (copies of one part are the same size). When at least
:data:`HEIGHT_MIN_RATE` of at least :data:`HEIGHT_MIN_PAIRS` pairs are apart, the lower
children of the apart pairs, or the higher, split off as ``<name>_lower`` or
``<name>_upper`` (standing for no tag), if they are at least :data:`HEIGHT_MIN_SHARE` of
``v``'s nodes. Which of the two: the one whose mean height lies farther from that of ``v``'s
other nodes (a seat with a surface only holds its surface where the surfaces of the others
are); when ``v`` has no other nodes, the one with the lower tag rate (the lower on a tie).
The tree is then taken again over the enlarged label set.

A node takes the new label when it is the lower (or higher) of the two children labeled ``v``
of its parent and the pair is apart; the fragments (:mod:`~.fragments`) take their
container's label, and are left out of the pairs. This applies to new nodes as to the
training nodes (:func:`apply_height_splits`). One pass: a label split off is not split again.

Measured in session 25 (``docs/analysis.md``, "Two parts of one parent told apart by which
sits lower").
"""

from __future__ import annotations

import numpy as np

from ..geometry import UP_AXIS
from .fragments import follow_containers

#: the share of parents with two children of a label whose lower and higher are apart
HEIGHT_MIN_RATE = 0.9
#: a label needs at least this many such parents to be judged
HEIGHT_MIN_PAIRS = 20
#: the side split off holds at least this share of the label's nodes
HEIGHT_MIN_SHARE = 0.1
#: the two children are copies of one part, not apart, when their log diameters differ by at
#: most this
HEIGHT_SIZE_GAP = 1e-3
#: ``height_split``'s default: the least height between the lower and the higher child (the
#: whole shape's frame, where the shape's diameter is 1)
HEIGHT_MIN_GAP = 0.02


def node_heights(com) -> np.ndarray:
    """(N,) the nodes' heights: their centres of mass (App. A's ``com``, (N, 3)) along the up
    axis."""
    return np.asarray(com, np.float64).reshape(-1, 3)[:, UP_AXIS]


def extreme_pairs(label, parent, height, size, v: int, tau: float, follow=None):
    """``(lo, hi, apart)``: for every parent with exactly two children labeled ``v`` (nodes in
    ``follow`` left out), the lower child ``lo`` (the first in node order on a tie) and the
    higher ``hi``, and whether they are apart (``hi`` more than ``tau`` above ``lo``, log
    diameters ``size`` more than :data:`HEIGHT_SIZE_GAP` apart)."""
    from .siblings import sibling_pairs

    label = np.asarray(label, np.int64)
    parent = np.asarray(parent, np.int64)
    if follow is not None:
        label = np.where(np.asarray(follow, bool), -1, label)
    lo, hi = sibling_pairs(label, parent, v, height)
    kids = np.bincount(parent[(label == v) & (parent >= 0)], minlength=len(label))
    two = kids[parent[lo]] == 2
    lo, hi = lo[two], hi[two]
    apart = (height[hi] - height[lo] > tau) & (np.abs(size[hi] - size[lo]) > HEIGHT_SIZE_GAP)
    return lo, hi, apart


def height_splits(label, height, size, tagged, parent, n_labels: int, tau: float = HEIGHT_MIN_GAP,
                  rate: float = HEIGHT_MIN_RATE, min_pairs: int = HEIGHT_MIN_PAIRS,
                  min_share: float = HEIGHT_MIN_SHARE):
    """The labels to split by height.

    Parameters
    ----------
    label : (N,) int
        Hard label of every node (0: roots; ``-1``: left out of the decision).
    height : (N,) float
        The nodes' heights (:func:`node_heights`).
    size : (N,) float
        Their log diameters (:func:`~.siblings.log_size`).
    tagged : (N,) bool
        Nodes whose input tag is the tag their label stands for.
    parent : (N,) int
    n_labels : int
    tau, rate, min_pairs, min_share
        The thresholds of the module's rule.

    Returns
    -------
    split : (k,) int
        The labels split, ascending; the new label of ``split[i]`` is ``n_labels + i``.
    lower : (k,) bool
        True where the lower children split off, False where the higher do.
    stats : list of dict
        Per label split: its nodes, the new label's nodes, the pairs and their apart rate,
        the tagged nodes of each side.
    """
    label = np.asarray(label, np.int64)
    height = np.asarray(height, np.float64).reshape(-1)
    size = np.asarray(size, np.float64).reshape(-1)
    tagged = np.asarray(tagged, bool)
    parent = np.asarray(parent, np.int64)
    split, lower, stats = [], [], []
    for v in range(1, int(n_labels)):
        lo, hi, apart = extreme_pairs(label, parent, height, size, v, tau)
        if len(lo) < min_pairs or apart.mean() < rate:
            continue
        rows = np.flatnonzero(label == v)
        low, top = lo[apart], hi[apart]
        rest = np.setdiff1d(rows, np.concatenate([low, top]))
        if len(rest):  # the side farther from the label's other nodes splits off
            mid = height[rest].mean()
            pick_low = abs(height[low].mean() - mid) >= abs(height[top].mean() - mid)
        else:
            pick_low = tagged[low].mean() <= tagged[top].mean()
        side = low if pick_low else top
        if len(side) < min_share * len(rows):
            continue
        split.append(v)
        lower.append(bool(pick_low))
        k_side = int(tagged[side].sum())
        stats.append({"label": v, "nodes": len(rows), "split_nodes": len(side), "pairs": len(lo),
                      "pair_rate": float(apart.mean()), "tagged": int(tagged[rows].sum()) - k_side,
                      "split_tagged": k_side})
    return np.asarray(split, np.int64), np.asarray(lower, bool), stats


def apply_height_splits(label, height, size, parent, split, lower, n_labels: int,
                        tau: float = HEIGHT_MIN_GAP, follow=None) -> np.ndarray:
    """(N,) labels: a node labeled ``split[i]`` that is the lower (``lower[i]``) or the higher
    of the two children so labeled of a parent, when they are apart (:func:`extreme_pairs`),
    takes ``n_labels + i``. ``follow`` (N,) bool, optional: nodes (the fragments) left out of
    the pairs, which take their parent's new label when the parent had their label and is not
    in ``follow`` itself."""
    label = np.asarray(label, np.int64)
    out = label.copy()
    split = np.asarray(split, np.int64)
    if not len(split):
        return out
    height = np.asarray(height, np.float64).reshape(-1)
    size = np.asarray(size, np.float64).reshape(-1)
    parent = np.asarray(parent, np.int64)
    for i, (v, lw) in enumerate(zip(split.tolist(), np.asarray(lower, bool).tolist())):
        lo, hi, apart = extreme_pairs(label, parent, height, size, v, tau, follow)
        out[(lo if lw else hi)[apart]] = int(n_labels) + i
    if follow is not None:
        follow_containers(out, label, parent, follow)
    return out


def apply_height_splits_naive(label, height, size, parent, split, lower, n_labels: int,
                              tau: float = HEIGHT_MIN_GAP, follow=None) -> np.ndarray:
    """Reference for :func:`apply_height_splits`, parent by parent."""
    label = [int(x) for x in label]
    height = [float(x) for x in np.asarray(height).reshape(-1)]
    size = [float(x) for x in np.asarray(size).reshape(-1)]
    parent = [int(x) for x in parent]
    follow = [False] * len(label) if follow is None else [bool(x) for x in follow]
    out = list(label)
    for i, (v, lw) in enumerate(zip([int(s) for s in split], [bool(x) for x in lower])):
        kids = {}
        for n, (lab, p) in enumerate(zip(label, parent)):
            if lab == v and p >= 0 and not follow[n]:
                kids.setdefault(p, []).append(n)
        for p, ks in kids.items():
            if len(ks) != 2:
                continue
            hs = [height[k] for k in ks]
            lo = ks[hs.index(min(hs))]
            hi = ks[len(hs) - 1 - hs[::-1].index(max(hs))]
            if height[hi] - height[lo] > tau and abs(size[hi] - size[lo]) > HEIGHT_SIZE_GAP:
                out[lo if lw else hi] = int(n_labels) + i
    for n, p in enumerate(parent):
        if follow[n] and p >= 0 and label[p] == label[n] and not follow[p] and out[p] != label[p]:
            out[n] = out[p]
    return np.asarray(out, np.int64)


def height_names(names, split, lower) -> list[str]:
    """``names`` followed by the new labels' names, ``<name>_lower`` or ``<name>_upper`` (a
    taken name gets ``_2``, ``_3``, ...)."""
    from .placement import suffixed_names

    return suffixed_names(names, split, lower, "lower", "upper")


def split_heights(hierarchy, label, height, size, tagged, parent, shape_index, root_weight: float = 1.0,
                  exclude=None, tau: float = HEIGHT_MIN_GAP, **kw):
    """The hierarchy with the labels of :func:`height_splits` added (``cluster`` -1) and the
    tree taken again by the conditional rule; returns ``(hierarchy, record)``, ``record`` a
    dict of ``split``, ``lower``, ``tau`` and ``stats`` (the hierarchy as it was when nothing
    splits). ``exclude``: nodes left out of the decision and of the tree's counts (the soups
    under the root). ``kw``: the other thresholds of :func:`height_splits`."""
    from .placement import with_split_labels

    L = hierarchy.n_labels
    label = np.asarray(label, np.int64)
    lab = label if exclude is None else np.where(exclude, -1, label)
    split, lower, stats = height_splits(lab, height, size, tagged, parent, L, tau=tau, **kw)
    record = {"split": split, "lower": lower, "tau": float(tau), "stats": stats}
    if not len(split):
        return hierarchy, record
    new = apply_height_splits(lab, height, size, parent, split, lower, L, tau)
    names = height_names(hierarchy.labels, split, lower)
    return with_split_labels(hierarchy, new, parent, shape_index, names, root_weight), record
