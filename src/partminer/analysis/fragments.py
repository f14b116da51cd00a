"""Exploded parts (beyond the paper; ``PartAnalyzer(fragments="inherit")``).

Artists' exports often split one part into many pieces, one node per patch: a rim node with
200 leaf children. In the synthetic repositories of ``noise="paper"`` these fragments are about
half of all nodes (45-76% over the nine categories), so they dominate the clusters, the
statistics of M and the centres' seeding, while they carry little geometry of the part
they belong to. With ``fragments="inherit"`` the EM is fitted without them, and each fragment
is then labeled from its container: the container's own label, or, when that label has
children in the learned canonical hierarchy (a wheel exploded into tire and rim patches),
the nearest centre among that label and its children.

A root with hundreds of leaf children is a polygon soup exported flat (one node per patch
under the root; 2-4% of the synthetic shapes, but 10-25% of their nodes). Such patches hang
from the root whatever part they belong to, so ``PartAnalyzer(root_soup="tree")`` (the
default) leaves them out of the counts of the canonical tree (:func:`root_soup_leaves`);
``root_soup="inherit"`` leaves them out of the EM as well, as fragments that, having no
container part, each take the nearest centre among all labeled clusters (measured worse).

* :func:`fragment_nodes`: which nodes are fragments;
* :func:`root_soup_leaves`: the leaves of a soup under the root;
* :func:`fragment_proba`: their label probabilities from their containers' clusters.
"""

from __future__ import annotations

import numpy as np

#: an inner, non-root node with at least this many children, all of them leaves, is an
#: exploded part and its children are its fragments
FRAGMENT_MIN_CHILDREN = 8
#: a container is an exploded part only if its children's occupied voxels overlap: the sum of
#: their ``area`` features (each the share of the whole shape's 30x30x30 grid a node occupies)
#: is at least this many times the container's own. The patches of one surface share voxels;
#: the parts of a group (a bus body's shell, windows, doors, lights) lie side by side and sum
#: to little more than the container (synthetic repositories, session 19: a median of 1.27
#: for bus containers of several parts, 4.7 for exploded ones). 1.35 until session 20; 1.5
#: fitted better on the categories it changes (docs/analysis.md, "Groups of side-by-side parts")
FRAGMENT_MIN_OVERLAP = 1.5
#: a root with at least this many leaf children holds a polygon soup (one node per patch):
#: those leaves are fragments too (a flat export of a car puts at most ~90 parts under the
#: root in the synthetic repositories, a soup hundreds of patches)
ROOT_SOUP_MIN_CHILDREN = 100


def _children(parent):
    """``(parent, non-root, number of children, leaf)`` of every node."""
    parent = np.asarray(parent, np.int64)
    nr = parent >= 0
    n_children = np.bincount(parent[nr], minlength=len(parent))
    return parent, nr, n_children, n_children == 0


def voxel_overlap(parent, area) -> np.ndarray:
    """(n,) float: for every node, the sum of its children's ``area`` (occupied-voxel share)
    over its own; ``nan`` for leaves and for nodes that occupy no voxel."""
    parent, nr, n_children, _ = _children(parent)
    area = np.asarray(area, np.float64).reshape(len(parent), -1)[:, 0]
    total = np.bincount(parent[nr], weights=area[nr], minlength=len(parent))
    out = np.full(len(parent), np.nan)
    ok = (n_children > 0) & (area > 0)
    out[ok] = total[ok] / area[ok]
    return out


def fragment_nodes(parent, min_children: int = FRAGMENT_MIN_CHILDREN,
                   root_min_children: int | None = None, area=None,
                   min_overlap: float | None = None) -> np.ndarray:
    """(n,) bool: the leaf children of every non-root node that has ``min_children`` or more
    children, all of them leaves (and, with ``area`` and ``min_overlap``, whose children's
    voxel overlap, :func:`voxel_overlap`, is at least ``min_overlap``: a group of side-by-side
    parts is no exploded part). A root's children are fragments only when it has
    ``root_min_children`` or more *leaf* children (a polygon soup exported flat; None: never,
    since a flat export puts every part under the root); then all its leaf children are."""
    parent, nr, n_children, leaf = _children(parent)
    n_inner_children = np.bincount(parent[nr & ~leaf], minlength=len(parent))
    container = nr & (n_children >= min_children) & (n_inner_children == 0)
    if min_overlap is not None and area is not None:
        ov = voxel_overlap(parent, area)
        container &= ~(ov < min_overlap)  # nan (no voxel to compare): stays a container
    out = nr & container[np.maximum(parent, 0)]
    if root_min_children is not None:
        out |= root_soup_leaves(parent, root_min_children)
    return out


def follow_containers(out, label, parent, follow) -> np.ndarray:
    """``out`` (a post-fit split's new labels) with every node of ``follow`` (the fragments)
    given its parent's new label, when the parent had the node's label before the split
    (``label``) and is not in ``follow`` itself; in place, and returned. The sibling and
    height splits share it: a fragment goes wherever its container goes."""
    follow = np.asarray(follow, bool)
    parent = np.asarray(parent, np.int64)
    rows = np.flatnonzero(follow & (parent >= 0))
    p = parent[rows]
    ok = (label[p] == label[rows]) & ~follow[p]
    out[rows[ok]] = out[p[ok]]
    return out


def root_soup_leaves(parent, min_children: int = ROOT_SOUP_MIN_CHILDREN) -> np.ndarray:
    """(n,) bool: the leaf children of every root with ``min_children`` or more leaf
    children (a polygon soup exported flat)."""
    parent, nr, _, leaf = _children(parent)
    n_leaf_children = np.bincount(parent[nr & leaf], minlength=len(parent))
    soup = ~nr & (n_leaf_children >= min_children)
    return nr & leaf & soup[np.maximum(parent, 0)]


def candidate_clusters(cluster_to_label, hierarchy) -> np.ndarray:
    """(n_labels, D) bool: for a container labeled ``l``, the clusters a fragment of it may
    take: those named ``l`` or one of ``l``'s children in ``hierarchy``. Clusters pruned from
    the hierarchy (``cluster_to_label < 0``) are never candidates."""
    c2l = np.asarray(cluster_to_label, np.int64)
    L = hierarchy.n_labels
    allowed = np.eye(L, dtype=bool)
    par = np.asarray(hierarchy.parent, np.int64)
    child = np.flatnonzero(par >= 0)
    allowed[par[child], child] = True  # label l allows its children
    ok = c2l >= 0
    out = np.zeros((L, len(c2l)), bool)
    out[:, ok] = allowed[:, c2l[ok]]
    return out


def fragment_proba(dist, container_cluster, cluster_to_label, hierarchy, lam_c) -> np.ndarray:
    """(m, D) label probabilities of m fragments: ``softmax(−λc ||f(x) − c_k||₁)`` over the
    candidate clusters of each fragment's container (:func:`candidate_clusters`), zero
    elsewhere. ``dist`` (m, D): L1 distances to the centres; ``container_cluster`` (m,): the
    argmax cluster of each fragment's container, ``-1`` for a root (a soup under the root:
    any labeled cluster)."""
    dist = np.asarray(dist, np.float64)
    c2l = np.asarray(cluster_to_label, np.int64)
    cand = candidate_clusters(c2l, hierarchy)
    cc = np.asarray(container_cluster, np.int64)
    lab = np.where(cc >= 0, c2l[np.maximum(cc, 0)], -1)
    mask = np.zeros_like(dist, dtype=bool)
    good = lab >= 0
    mask[good] = cand[lab[good]]
    # a container under the root, or in a pruned cluster (no label, new data only): any
    # labeled cluster
    mask[~good] = c2l >= 0
    logit = np.where(mask, -lam_c * dist, -np.inf)
    logit -= logit.max(axis=1, keepdims=True)
    e = np.exp(logit)
    return e / e.sum(axis=1, keepdims=True)


def fragment_proba_naive(dist, container_cluster, cluster_to_label, hierarchy, lam_c):
    """Reference for :func:`fragment_proba`, one fragment and one cluster at a time."""
    m, D = np.shape(dist)
    out = np.zeros((m, D))
    for i in range(m):
        cc = int(container_cluster[i])
        lab = int(cluster_to_label[cc]) if cc >= 0 else -1
        if lab < 0:
            ks = [k for k in range(D) if int(cluster_to_label[k]) >= 0]
        else:
            kids = [j for j in range(hierarchy.n_labels) if int(hierarchy.parent[j]) == lab]
            ks = [k for k in range(D) if int(cluster_to_label[k]) in [lab] + kids]
        mx = max(-lam_c * float(dist[i][k]) for k in ks)
        w = {k: np.exp(-lam_c * float(dist[i][k]) - mx) for k in ks}
        s = sum(w.values())
        for k in ks:
            out[i, k] = w[k] / s
    return out
