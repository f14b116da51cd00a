"""Canonical hierarchy construction (Sec. 4.3): directed MST vs brute force, tag assignment vs
brute force, build_hierarchy names, pruning and parents, and the conditional tree rule against
its node-by-node reference."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from partminer.analysis.hierarchy import (
    CanonicalHierarchy, assign_tags, build_hierarchy, conditional_statistics, directed_mst,
    hierarchy_parent_conditional, hierarchy_parent_conditional_naive, hierarchy_parent_from_m,
)


def _brute_mst(w):
    L = len(w)
    best, arg = np.inf, None
    for par in itertools.product(range(L), repeat=L - 1):
        parent = np.array((-1,) + par)
        if any(parent[i] == i for i in range(1, L)):
            continue
        ok = True
        for i in range(1, L):  # reaches the root without a cycle
            j, seen = i, set()
            while j != 0:
                if j in seen:
                    ok = False
                    break
                seen.add(j)
                j = parent[j]
            if not ok:
                break
        if not ok:
            continue
        cost = sum(w[parent[i], i] for i in range(1, L))
        if cost < best:
            best, arg = cost, parent
    return arg, best


@pytest.mark.parametrize("seed", range(12))
def test_directed_mst_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    L = int(rng.integers(2, 6))
    w = rng.uniform(0, 10, (L, L))
    if seed % 3 == 0:  # some missing edges (inf), root always reachable directly
        w[1:, 1:][rng.random((L - 1, L - 1)) < 0.3] = np.inf
    par = directed_mst(w)
    expect, cost = _brute_mst(w)
    np.testing.assert_array_equal(par, expect)
    assert np.isclose(sum(w[par[i], i] for i in range(1, L)), cost)


def test_mst_from_m_picks_most_likely_parents():
    # labels: 0 root, 1 body, 2 wheel, 3 spoiler (child of body), 4 hub (child of wheel)
    M = np.full((5, 5), 1e-6)
    M[0, 1] = M[0, 2] = 1
    M[1, 3] = 0.9
    M[0, 3] = 0.1
    M[2, 4] = 0.8
    M[1, 4] = 0.2
    np.testing.assert_array_equal(hierarchy_parent_from_m(M), [-1, 0, 0, 1, 2])
    # restricted to labels (0, 1, 3): positions
    np.testing.assert_array_equal(hierarchy_parent_from_m(M, [0, 1, 3]), [-1, 0, 1])


@pytest.mark.parametrize("seed", range(6))
def test_assign_tags_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    T, K = 3, 5
    c = rng.integers(0, 10, (T, K))
    c[rng.random((T, K)) < 0.3] = 0
    got = assign_tags(c)
    best = max(sum(c[t, k] for t, k in enumerate(perm)) for perm in itertools.permutations(range(K), T))
    assert sum(c[t, k] for k, t in got.items()) == best
    assert len(set(got.values())) == len(got)  # one-to-one
    assert all(c[t, k] > 0 for k, t in got.items())


def _upper_bound_naive(x, n, confidence=0.95):
    """One-sided Clopper-Pearson bound as the upper end of scipy's exact two-sided interval at
    1 - 2 (1 - confidence)."""
    from scipy.stats import binomtest

    if n == 0:
        return 0.0
    if x == n:
        return 1.0
    return binomtest(int(x), int(n)).proportion_ci(1 - 2 * (1 - confidence), method="exact").high


def test_share_upper_bound_equals_binomtest():
    from partminer.analysis.hierarchy import share_upper_bound

    c = np.array([[1, 3, 0, 2, 0], [4, 101, 0, 0, 7], [0, 0, 0, 5, 9]])
    got = share_upper_bound(c)
    want = [[_upper_bound_naive(c[t, k], c[:, k].sum()) for k in range(c.shape[1])] for t in range(3)]
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    assert got[0, 0] == pytest.approx(0.6574, abs=1e-4)  # 1 roof among 5 tags
    assert got[0, 1] == pytest.approx(0.0729, abs=1e-4)  # 3 seats among 104


@pytest.mark.parametrize("seed", range(6))
def test_assign_tags_min_share_equals_brute_force_over_admissible_pairs(seed):
    rng = np.random.default_rng(100 + seed)
    T, K = 3, 5
    c = rng.integers(0, 30, (T, K))
    c[rng.random((T, K)) < 0.3] = 0
    c[0, rng.integers(K)] = 1  # a stray
    share = 0.3
    ok = np.array([[_upper_bound_naive(c[t, k], c[:, k].sum()) >= share for k in range(K)] for t in range(T)])
    got = assign_tags(c, min_share=share)

    def total(perm):
        return sum(c[t, k] for t, k in enumerate(perm) if ok[t, k])

    best = max(total(perm) for perm in itertools.permutations(range(K), T))
    assert sum(c[t, k] for k, t in got.items()) == best
    assert all(ok[t, k] and c[t, k] > 0 for k, t in got.items())
    assert len(set(got.values())) == len(got)


def test_assign_tags_min_share_leaves_a_stray_tag_unmatched():
    # cluster 0: 98 wheel tags; cluster 1: 60 wheel tags and 3 (wrong) seat tags; cluster 2:
    # 50 seats and 73 gas tanks. gastank takes cluster 2, so the paper's assignment gives seat
    # the second wheel cluster for its 3 tags
    c = np.array([[98, 60, 0],    # wheel
                  [0, 3, 50],     # seat
                  [0, 0, 73]])    # gastank
    assert assign_tags(c) == {0: 0, 1: 1, 2: 2}
    # 3 of 63 tags: the share's upper bound is 0.12, below 0.25: seat stays unmatched
    assert assign_tags(c, min_share=0.25) == {0: 0, 2: 2}
    assert assign_tags(c, min_share=0.1) == {0: 0, 1: 1, 2: 2}
    # a rare tag in a cluster with few tags keeps its name: 1 roof among 4 tags (bound 0.75)
    c = np.array([[1, 0, 0], [2, 40, 0], [1, 0, 30]])  # roof, spoiler, tire
    assert assign_tags(c, min_share=0.25) == assign_tags(c) == {0: 0, 1: 1, 2: 2}


def test_build_hierarchy_names_prunes_and_parents():
    # clusters: 0 body, 1 wheel, 2 spoiler (untagged), 3 empty; labels = cluster + 1
    M = np.full((5, 5), 1e-6)
    M[0, 1] = M[0, 2] = 1
    M[1, 3] = 1
    node_cluster = np.array([-1, 0, 1, 1, 2, -1, 0, 1])
    node_tag = np.array([-1, 0, 1, -1, -1, -1, 1, 1])  # one body mislabeled "wheel"
    h, c2l, tmap = build_hierarchy(M, node_cluster, node_tag, ["body", "wheel"])
    assert h.labels == ["root", "body", "wheel", "cluster_2"]
    np.testing.assert_array_equal(h.parent, [-1, 0, 0, 1])
    np.testing.assert_array_equal(h.cluster, [-1, 0, 1, 2])
    np.testing.assert_array_equal(c2l, [1, 2, 3, -1])
    assert tmap == {0: "body", 1: "wheel"}
    assert isinstance(h, CanonicalHierarchy)
    assert h.describe({"wheel": 3}).splitlines() == ["root  (0 parts)", "  body  (0 parts)", "    cluster_2  (0 parts)", "  wheel  (3 parts)"]


def test_merge_tagged_joins_split_parts():
    # clusters: 0 and 1 wheels (split, e.g. front / rear), 2 body, 3 untagged, 4 a mixed
    # cluster (1 wheel, 1 body, 1 other tag) and 5 a cluster with a single tagged part
    node_cluster = np.array([-1, 0, 0, 0, 1, 1, 2, 2, 2, 3, 3, 4, 4, 4, 5])
    node_tag = np.array([-1, 0, 0, 0, 0, 0, 1, 1, 1, -1, -1, 0, 1, 2, 0])
    # sufficient statistics, M index = cluster + 1: root -> body; body -> both wheel clusters,
    # cluster 3, 4 and 5
    m_bar = np.zeros((7, 7))
    m_bar[0, 3] = 10
    m_bar[3, 1], m_bar[3, 2], m_bar[3, 4], m_bar[3, 5], m_bar[3, 6] = 6, 4, 5, 3, 1
    m_bar[0, 1] = 2  # some flat exports: wheels of cluster 0 straight under the root
    from partminer.analysis.estep import normc

    M = normc(m_bar)
    names = ["wheel", "body", "door"]
    h0, c2l0, _ = build_hierarchy(M, node_cluster, node_tag, names)
    assert h0.labels == ["root", "wheel", "cluster_1", "body", "cluster_3", "door", "cluster_5"]
    h, c2l, tmap = build_hierarchy(M, node_cluster, node_tag, names, merge_tagged=True, m_bar=m_bar)
    # cluster 1 (2 wheels) joins wheel; 4 (no majority... 1 of 3 each) and 5 (1 tagged part) stay
    assert tmap == {0: "wheel", 2: "body", 4: "door"}
    assert h.labels == ["root", "wheel", "body", "cluster_3", "door", "cluster_5"]
    np.testing.assert_array_equal(c2l, [1, 1, 2, 3, 4, 5])
    np.testing.assert_array_equal(h.cluster, [-1, 0, 2, 3, 4, 5])
    # the label-level statistics: wheel under body 10 times, under the root 2 times
    np.testing.assert_array_equal(h.parent, [-1, 2, 0, 2, 2, 2])
    # nothing to merge: the same tree as without the switch
    h1, c2l1, _ = build_hierarchy(M, np.where(node_cluster == 1, 0, node_cluster), node_tag, names,
                                  merge_tagged=True, m_bar=m_bar)
    h2, c2l2, _ = build_hierarchy(M, np.where(node_cluster == 1, 0, node_cluster), node_tag, names)
    assert h1.labels == h2.labels
    np.testing.assert_array_equal(h1.parent, h2.parent)
    np.testing.assert_array_equal(c2l1, c2l2)


def test_merge_tagged_keeps_group_clusters_apart():
    """A cluster of group nodes (a car body) that carries two wrong `wheel` names is not the
    wheel: it keeps its own label, while a leaf cluster with the same tags joins `wheel`."""
    from partminer.analysis.estep import normc
    from partminer.analysis.hierarchy import _same_kind

    # clusters: 0 wheel (4 nodes, tagged), 1 group nodes (4 nodes, 2 tagged wheel),
    # 2 untagged leaves (the group's children), 3 leaves (3 nodes, 2 tagged wheel)
    node_cluster = np.array([-1, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 3, 3, 3])
    node_tag = np.array([-1, 0, 0, 0, 0, 0, 0, -1, -1, -1, -1, 0, 0, -1])
    m_bar = np.zeros((5, 5))  # M index = cluster + 1
    m_bar[0, 1], m_bar[0, 2], m_bar[0, 4] = 4, 4, 3
    m_bar[2, 3] = 20           # 5 children per group node
    m_bar[1, 4] = 1            # a wheel node with one child: 0.25 per node
    M = normc(m_bar)
    sizes = np.bincount(node_cluster[node_cluster >= 0], minlength=4)
    assert not _same_kind(1, 0, m_bar, sizes) and _same_kind(3, 0, m_bar, sizes)
    # both leafy, or both groups: the same kind
    assert _same_kind(2, 3, m_bar, sizes) and _same_kind(1, 1, m_bar, sizes)
    h, c2l, tmap = build_hierarchy(M, node_cluster, node_tag, ["wheel"], merge_tagged=True,
                                   m_bar=m_bar)
    assert tmap == {0: "wheel"}
    assert h.labels == ["root", "wheel", "cluster_1", "cluster_2"]
    np.testing.assert_array_equal(c2l, [1, 2, 3, 1])
    assert h.labels[h.parent[3]] == "cluster_1"


def test_merge_min_rate_keeps_a_tags_rare_strays_apart():
    """A cluster whose few tags are mostly `wheel` but which holds far fewer wheel tags per
    node than the wheel cluster (another part with a few wrong names) keeps its own label
    under ``merge_min_rate``; a cluster with a wheel-like rate still joins `wheel`."""
    from partminer.analysis.estep import normc

    # cluster 0: 10 wheels, 5 tagged (rate 0.5); cluster 1: 10 nodes, 2 tagged wheel (0.2);
    # cluster 2: 20 nodes, 2 tagged wheel (0.1)
    node_cluster = np.concatenate([[-1], np.zeros(10), np.ones(10), np.full(20, 2)]).astype(int)
    node_tag = np.full(len(node_cluster), -1)
    node_tag[1:6] = 0
    node_tag[11:13] = 0
    node_tag[21:23] = 0
    m_bar = np.zeros((4, 4))
    m_bar[0, 1:] = 10, 10, 20
    M = normc(m_bar)
    kw = {"merge_tagged": True, "m_bar": m_bar}
    _, c2l, _ = build_hierarchy(M, node_cluster, node_tag, ["wheel"], **kw)
    np.testing.assert_array_equal(c2l, [1, 1, 1])  # no rate check: both join
    # 0.2 / 0.5 = 0.4 and 0.1 / 0.5 = 0.2 of the wheel cluster's rate
    h, c2l, _ = build_hierarchy(M, node_cluster, node_tag, ["wheel"], merge_min_rate=0.3, **kw)
    np.testing.assert_array_equal(c2l, [1, 1, 2])
    assert h.labels == ["root", "wheel", "cluster_2"]
    _, c2l, _ = build_hierarchy(M, node_cluster, node_tag, ["wheel"], merge_min_rate=0.2, **kw)
    np.testing.assert_array_equal(c2l, [1, 1, 1])  # at the threshold: joins
    _, c2l, _ = build_hierarchy(M, node_cluster, node_tag, ["wheel"], merge_min_rate=0.5, **kw)
    np.testing.assert_array_equal(c2l, [1, 2, 3])
    # without merge_tagged the rate changes nothing
    _, c2l, _ = build_hierarchy(M, node_cluster, node_tag, ["wheel"], merge_min_rate=0.5)
    np.testing.assert_array_equal(c2l, [1, 2, 3])


def test_root_weight_discounts_flat_exports():
    # labels 0 root, 1 body, 2 roof, 3 wheel. Roof: 45% of its edges from the root (flat
    # exports), 40% from body, 15% from itself (fragments); wheel and body: root only.
    M = np.array([
        [0.0, 1.0, 0.45, 0.9],
        [0.0, 0.0, 0.40, 0.05],
        [0.0, 0.0, 0.15, 0.0],
        [0.0, 0.0, 0.0, 0.05],
    ]) + 1e-6
    assert hierarchy_parent_from_m(M).tolist() == [-1, 0, 0, 0]              # the paper
    assert hierarchy_parent_from_m(M, root_weight=0.1).tolist() == [-1, 0, 1, 0]
    # body's and wheel's root evidence (1.0, 0.9 vs <= 0.05 elsewhere) survives the discount
    assert hierarchy_parent_from_m(M, root_weight=0.3).tolist() == [-1, 0, 1, 0]
    with pytest.raises(ValueError, match="root_weight"):
        hierarchy_parent_from_m(M, root_weight=0.0)


def _forest(shapes):
    """Concatenate shapes given as [(label, parent_local), ...] (root first, parent -1)."""
    label, parent, si = [], [], []
    for s, nodes in enumerate(shapes):
        base = len(label)
        for lab, par in nodes:
            label.append(lab)
            parent.append(-1 if par < 0 else base + par)
            si.append(s)
    return np.array(label), np.array(parent), np.array(si)


def test_conditional_rule_counts_only_shapes_that_have_the_parent():
    # labels 0 root, 1 body, 2 roof, 3 door. 4 shapes: body -> {roof, door}; 6 flat shapes:
    # roof, door under the root. The paper's shares favour the root (6 of 10 roofs), the
    # conditional rule compares 4/4 under body with 6/10 under the root.
    deep = [(0, -1), (1, 0), (2, 1), (3, 1)]
    flat = [(0, -1), (2, 0), (3, 0)]
    label, parent, si = _forest([deep] * 4 + [flat] * 6)
    st = conditional_statistics(label, parent, si, 4)
    np.testing.assert_array_equal(st.C, [[0, 4, 6, 6], [0, 0, 4, 4], [0] * 4, [0] * 4])
    np.testing.assert_array_equal(st.N, [[0, 4, 10, 10], [0, 4, 4, 4], [0, 4, 10, 10],
                                         [0, 4, 10, 10]])
    np.testing.assert_array_equal(st.inner, [10, 4, 0, 0])
    np.testing.assert_array_equal(st.groups, np.zeros((4, 4)))  # body holds roof and door
    assert hierarchy_parent_conditional(st, prior=0).tolist() == [-1, 0, 1, 1]
    assert hierarchy_parent_conditional(st).tolist() == [-1, 0, 1, 1]  # 0.4 prior parts
    # with a prior of 10 root-hung roofs and doors (1 per shape) body's 4 shapes are too few
    assert hierarchy_parent_conditional(st, prior=1.0).tolist() == [-1, 0, 0, 0]
    from partminer.analysis.estep import normc
    assert hierarchy_parent_from_m(normc(st.C)).tolist() == [-1, 0, 0, 0]  # the paper's rule


def test_conditional_rule_a_group_of_one_label_is_not_its_parent():
    # labels 0 root, 1 feet, 2 feet-group, 3 seat. 5 shapes: group -> 4 feet; 5 shapes: 4
    # feet under the root; a seat under the root everywhere. Feet under the group in 100% of
    # the shapes that have one, but the group holds only feet: the root stays feet's parent.
    grouped = [(0, -1), (2, 0), (1, 1), (1, 1), (1, 1), (1, 1), (3, 0)]
    flat = [(0, -1), (1, 0), (1, 0), (1, 0), (1, 0), (3, 0)]
    label, parent, si = _forest([grouped] * 5 + [flat] * 5)
    st = conditional_statistics(label, parent, si, 4)
    assert st.groups[2, 1] == 5 and st.inner[2] == 5 and st.groups.sum() == 5
    assert hierarchy_parent_conditional(st, prior=0).tolist() == [-1, 0, 0, 0]
    assert hierarchy_parent_conditional(st, group_share=1.01, prior=0).tolist() == [-1, 2, 0, 0]
    # a wheel (2) holding one hub (1) in every shape is the hub's parent, not a group of hubs
    label, parent, si = _forest([[(0, -1), (2, 0), (1, 1), (3, 0)]] * 4 + [flat] * 2)
    st = conditional_statistics(label, parent, si, 4)
    assert st.groups.sum() == 0 and hierarchy_parent_conditional(st, prior=0).tolist() == [-1, 2, 0, 0]


def test_conditional_rule_pieces_held_by_a_group_do_not_count():
    # labels 0 root, 1 body, 2 door, 3 door group. 4 shapes: body -> {group -> 3 doors, door};
    # 4 flat shapes: two doors under the root. Counting every door, body holds 4 of the 16
    # doors of its shapes and the root 8 of 24: the root would win. The 12 doors in groups
    # are pieces of one door each: without them body holds 4 of 4, the root 8 of 12.
    deep = [(0, -1), (1, 0), (3, 1), (2, 2), (2, 2), (2, 2), (2, 1)]
    flat = [(0, -1), (2, 0), (2, 0)]
    label, parent, si = _forest([deep] * 4 + [flat] * 4)
    st = conditional_statistics(label, parent, si, 4)
    assert st.C[1, 2] == 4 and st.N[1, 2] == 16 and st.C[0, 2] == 8 and st.N[0, 2] == 24
    assert st.groups[3, 2] == 4 and st.inner[3] == 4
    np.testing.assert_array_equal(st.held_by[:, 3], [12, 12, 12, 12])
    assert hierarchy_parent_conditional(st, prior=0).tolist() == [-1, 0, 1, 1]
    # not a group (the guard off): nothing is held, and the group is the doors' parent
    assert hierarchy_parent_conditional(st, group_share=1.01, prior=0).tolist() == [-1, 0, 3, 1]


def test_conditional_rule_prior_hangs_thin_evidence_from_the_root():
    # 41 shapes body -> roof, 60 flat: the prior is 0.04 x 101 = 4.04 root-hung roofs, body's
    # share 41 / 45.04 = 0.91, the root's 64.04 / 105.04 = 0.61; at a prior of 1 per shape
    # (101 roofs) 41 / 142 against 161 / 202.
    deep = [(0, -1), (1, 0), (2, 1)]
    flat = [(0, -1), (2, 0)]
    label, parent, si = _forest([deep] * 41 + [flat] * 60)
    st = conditional_statistics(label, parent, si, 3)
    assert st.n_shapes == 101
    assert hierarchy_parent_conditional(st).tolist() == [-1, 0, 1]
    assert hierarchy_parent_conditional(st, prior=1.0).tolist() == [-1, 0, 0]
    # 2 of 100 shapes with a body: without the prior its share is 1 against the root's 0.98;
    # with it 2 / 6 against 102 / 104
    label, parent, si = _forest([deep] * 2 + [flat] * 98)
    st = conditional_statistics(label, parent, si, 3)
    assert hierarchy_parent_conditional(st).tolist() == [-1, 0, 0]
    assert hierarchy_parent_conditional(st, prior=0).tolist() == [-1, 0, 1]


@pytest.mark.parametrize("seed", range(40))
def test_conditional_rule_equals_naive(seed):
    rng = np.random.default_rng(seed)
    L = int(rng.integers(2, 6))
    shapes = []
    for _ in range(int(rng.integers(1, 6))):
        nodes = [(0, -1)]
        for j in range(1, int(rng.integers(1, 9))):
            lab = int(rng.integers(1, L)) if seed % 3 else int(rng.choice([-1, *range(1, L)]))
            nodes.append((lab, int(rng.integers(0, j))))
        shapes.append(nodes)
    label, parent, si = _forest(shapes)
    si = si * 7 + 3  # any shape ids
    rw = [1.0, 0.5][seed % 2]
    st = conditional_statistics(label, parent, si, L)
    prior = [None, 0.0, 0.5][seed % 3]
    want, ref = hierarchy_parent_conditional_naive(label, parent, si, L, rw, prior=prior)
    for a, b in zip(st, ref):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(hierarchy_parent_conditional(st, rw, prior=prior), want)


def test_build_hierarchy_conditional_rule():
    # clusters 0 body, 1 roof, 2 door: the deep/flat collection of the test above, 50 + 50
    # shapes (body holds 50 of 50 roofs, the root 50 of 100)
    deep = [(0, -1), (1, 0), (2, 1), (3, 1)]
    flat = [(0, -1), (2, 0), (3, 0)]
    label, parent, si = _forest([deep] * 50 + [flat] * 50)
    node_cluster = np.where(parent >= 0, label - 1, -1)
    node_tag = np.where(label == 2, 1, -1)
    M = np.full((4, 4), 1e-6)
    h, c2l, _ = build_hierarchy(M, node_cluster, node_tag, ["body", "roof"], rule="conditional",
                                node_parent=parent, node_shape=si)
    assert h.labels == ["root", "cluster_0", "roof", "cluster_2"]
    assert h.parent.tolist() == [-1, 0, 1, 1]
    np.testing.assert_array_equal(c2l, [1, 2, 3])
    # 350 more flat shapes: the root holds 400 of 450 roofs, with the prior of 0.04 x 450 = 18
    # roofs (400 + 18) / 468 = 0.89 > 50 / 68 ...
    label2, parent2, si2 = _forest([deep] * 50 + [flat] * 400)
    nc2 = np.where(parent2 >= 0, label2 - 1, -1)
    tg2 = np.where(label2 == 2, 1, -1)
    h2, _, _ = build_hierarchy(M, nc2, tg2, ["body", "roof"], rule="conditional",
                               node_parent=parent2, node_shape=si2)
    assert h2.parent.tolist() == [-1, 0, 0, 0]
    # ... unless their roofs and doors are left out of the tree's counts (a soup's leaves):
    # the naming still counts them (the roof tag names cluster 1)
    out = (parent2 >= 0) & (si2 >= 50)
    h3, _, _ = build_hierarchy(M, nc2, tg2, ["body", "roof"],
                               rule="conditional", node_parent=parent2, node_shape=si2,
                               tree_exclude=out)
    assert h3.parent.tolist() == [-1, 0, 1, 1] and h3.labels == h2.labels
    with pytest.raises(ValueError, match="node_parent"):
        build_hierarchy(M, node_cluster, node_tag, ["body", "roof"], rule="conditional")
    with pytest.raises(ValueError, match="rule"):
        build_hierarchy(M, node_cluster, node_tag, ["body", "roof"], rule="nope")
