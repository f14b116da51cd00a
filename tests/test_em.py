"""PartAnalyzer (Sec. 4, App. C): E-step against a per-node loop and a brute-force minimisation,
M against Eq. eqn:optm, pair sets, input checks, and exact recovery on a toy repository."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize

from partminer.analysis.em import (
    PartAnalyzer, check_part_inputs, d_pairs, e_objective, e_step, e_step_naive, edge_weights,
    m_statistics, median_centers, normc, optimal_m, sample_s_pairs, tree_levels,
)
from partminer.analysis.estep import _depth_of
from partminer.errors import ConvergenceWarning, NotFittedError, ValidationError

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _analysis_toy import TOY_TAGS, toy_repository

# two shapes: 0 > {1 > {3, 4 > 6}, 2 > 5}   and   7 > {8, 9}
PARENT = np.array([-1, 0, 0, 1, 1, 2, 4, -1, 7, 7])
SHAPE = np.array([0, 0, 0, 0, 0, 0, 0, 1, 1, 1])


def _problem(L=4, seed=0):
    rng = np.random.default_rng(seed)
    n = len(PARENT)
    dist = rng.uniform(0, 30, (n, L))
    M = rng.uniform(0.01, 1, (L, L))
    M /= M.sum(0, keepdims=True)
    p0 = rng.dirichlet(np.ones(L - 1), n)
    p0 = np.concatenate([np.zeros((n, 1)), p0], 1)
    p0[PARENT < 0] = 0
    p0[PARENT < 0, 0] = 1
    depth = check_part_inputs({"lfd": np.zeros((n, 1))}, SHAPE, PARENT)[4]
    return dist, np.log(M), p0, tree_levels(PARENT, depth)


def test_levels_of_tiny_forest():
    _, _, _, levels = _problem()
    assert [lv.tolist() for lv in levels] == [[1, 2, 8, 9], [3, 4, 5], [6]]


@pytest.mark.parametrize("lam_c,lam_m", [(0.1, 0.05), (0.1, 3.0), (0.0, 1.0)])
def test_vectorised_e_step_equals_sequential_loop(lam_c, lam_m):
    dist, log_m, p0, levels = _problem()
    for sweeps in (1, 5):
        fast = e_step(dist, PARENT, levels, log_m, lam_c, lam_m, p0, sweeps)
        slow = e_step_naive(dist, PARENT, log_m, lam_c, lam_m, p0, sweeps)
        np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.sum(1), 1.0, atol=1e-12)
    assert (fast[PARENT < 0, 0] == 1).all() and (fast[PARENT >= 0, 0] == 0).all()


def test_edge_weights_exact():
    # children counts: 0 -> 2, 1 -> 2, 2 -> 1, 4 -> 1, 7 -> 2
    np.testing.assert_array_equal(edge_weights(PARENT, "one"), [0, 1, 1, 1, 1, 1, 1, 0, 1, 1])
    np.testing.assert_array_equal(edge_weights(PARENT, "inverse_children"),
                                  [0, .5, .5, .5, .5, 1, 1, 0, .5, .5])
    with pytest.raises(ValueError, match="edge weight mode"):
        edge_weights(PARENT, "per_shape")


@pytest.mark.parametrize("lam_c,lam_m", [(0.1, 0.05), (0.1, 3.0)])
def test_weighted_e_step_equals_sequential_loop(lam_c, lam_m):
    dist, log_m, p0, levels = _problem(seed=2)
    w = edge_weights(PARENT, "inverse_children")
    fast = e_step(dist, PARENT, levels, log_m, lam_c, lam_m, p0, 3, weight=w)
    slow = e_step_naive(dist, PARENT, log_m, lam_c, lam_m, p0, 3, weight=w)
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-12)
    # weights of one are the paper's update, and other weights change it
    ones = e_step(dist, PARENT, levels, log_m, lam_c, lam_m, p0, 3, weight=edge_weights(PARENT))
    np.testing.assert_array_equal(ones, e_step(dist, PARENT, levels, log_m, lam_c, lam_m, p0, 3))
    assert np.abs(ones - fast).max() > 1e-3


def test_weighted_m_statistics_by_hand():
    lab = np.array([0, 1, 1, 2, 2, 3, 3, 0, 1, 2])
    p = np.eye(4)[lab]
    w = edge_weights(PARENT, "inverse_children")
    expect = np.zeros((4, 4))
    for c, b in enumerate(PARENT):
        if b >= 0:
            expect[lab[b], lab[c]] += w[c]
    np.testing.assert_allclose(m_statistics(p, PARENT, w), expect, atol=1e-12)
    # root -> label 1 twice (weight 1/2 each, shape 0) and once (1/2, shape 1): 1.5
    assert expect[0, 1] == 1.5 and expect[0, 2] == 0.5 and expect[1, 2] == 1.0


@pytest.mark.parametrize("mode", ["one", "inverse_children"])
@pytest.mark.parametrize("node", [1, 4, 6, 9])
def test_single_update_is_the_exact_coordinate_minimiser(node, mode):
    """The App. C update of one node = argmin of λc Ec + λm Em − H over that node's simplex
    (Em with the edge weights of ``mode``; "one" is the paper)."""
    lam_c, lam_m = 0.1, 2.0
    dist, log_m, p0, _ = _problem(seed=3)
    w = edge_weights(PARENT, mode)
    L = p0.shape[1]
    # the update for this node alone
    upd = p0.copy()
    children = np.flatnonzero(PARENT == node)
    logit = -lam_c * dist[node] + lam_m * w[node] * (p0[PARENT[node]] @ log_m)
    logit = logit + lam_m * ((w[children, None] * p0[children]).sum(0) @ log_m.T)
    logit[0] = -np.inf
    upd[node] = np.exp(logit - logit.max()) / np.exp(logit - logit.max()).sum()

    # brute force: minimise the full objective over this node's row (softmax parametrisation)
    def obj(z):
        q = p0.copy()
        e = np.exp(z - z.max())
        q[node] = np.concatenate([[0], e / e.sum()])
        return e_objective(q, dist, PARENT, log_m, lam_c, lam_m, w)

    best = min((minimize(obj, z0, method="BFGS", options={"gtol": 1e-10})
                for z0 in np.random.default_rng(0).normal(0, 2, (5, L - 1))), key=lambda r: r.fun)
    e = np.exp(best.x - best.x.max())
    np.testing.assert_allclose(upd[node, 1:], e / e.sum(), atol=1e-5)
    assert e_objective(upd, dist, PARENT, log_m, lam_c, lam_m, w) <= best.fun + 1e-9


@pytest.mark.parametrize("mode", ["one", "inverse_children"])
def test_sweeps_never_increase_the_e_objective(mode):
    dist, log_m, p0, levels = _problem(seed=5)
    w = edge_weights(PARENT, mode)
    prev = e_objective(p0, dist, PARENT, log_m, 0.1, 1.0, w)
    p = p0
    for _ in range(6):
        p = e_step(dist, PARENT, levels, log_m, 0.1, 1.0, p, 1, weight=w)
        cur = e_objective(p, dist, PARENT, log_m, 0.1, 1.0, w)
        assert cur <= prev + 1e-10
        prev = cur


def test_brute_force_global_minimum_on_hard_labels_limit():
    """With λc large the E-step minimiser is the hard nearest-centre labeling."""
    dist, log_m, p0, levels = _problem(seed=1)
    p = e_step(dist, PARENT, levels, log_m, 1000.0, 0.05, p0, 5)
    nr = PARENT >= 0
    assert (p[nr].argmax(1) == dist[nr][:, 1:].argmin(1) + 1).all()
    assert (p[nr].max(1) > 1 - 1e-9).all()


def test_m_update_equals_eqn_optm_by_hand():
    # hard labels: 1 -> label 1, 2 -> 1, 3 -> 2, 4 -> 2, 5 -> 3, 6 -> 3, 8 -> 1, 9 -> 2
    lab = np.array([0, 1, 1, 2, 2, 3, 3, 0, 1, 2])
    p = np.eye(4)[lab]
    stats = m_statistics(p, PARENT)
    expect = np.zeros((4, 4))
    for c, b in enumerate(PARENT):
        if b >= 0:
            expect[lab[b], lab[c]] += 1
    np.testing.assert_array_equal(stats, expect)
    assert stats[0, 1] == 3 and stats[0, 2] == 1 and stats[1, 2] == 2 and stats[1, 3] == 1 and stats[2, 3] == 1
    M = optimal_m(p, PARENT, eps=1e-6)
    # column-wise normalisation, + ε; empty column 0 (root is nobody's child) is ε
    np.testing.assert_allclose(M[:, 0], 1e-6)
    np.testing.assert_allclose(M[:, 1], [1 + 1e-6, 1e-6, 1e-6, 1e-6])
    np.testing.assert_allclose(M[:, 2], [1 / 3 + 1e-6, 2 / 3 + 1e-6, 1e-6, 1e-6])
    np.testing.assert_allclose(M[:, 3], [1e-6, 0.5 + 1e-6, 0.5 + 1e-6, 1e-6])
    # soft p: the explicit double sum of Eq. eqn:optm
    rng = np.random.default_rng(0)
    q = rng.dirichlet(np.ones(4), len(PARENT))
    loop = sum(np.outer(q[b], q[c]) for c, b in enumerate(PARENT) if b >= 0)
    np.testing.assert_allclose(optimal_m(q, PARENT, 0), loop / loop.sum(0), atol=1e-12)
    # stochastic EM with η = 1 is the closed form; with η = 0.5 the running average
    a, b = rng.uniform(size=(2, 4, 4))
    np.testing.assert_allclose(normc(0.5 * a + 0.5 * b, 0), (a + b) / (a + b).sum(0))


def test_pair_sets():
    rng = np.random.default_rng(0)
    tags = np.array([-1, 0, 0, 1, -1, 0, -1])
    x = np.array([[0.0], [5], [9], [3], [3.2], [20], [30]])
    shape = np.array([0, 0, 0, 0, 0, 1, 1])
    excl = np.array([True, False, False, False, False, False, True])
    sp, near = sample_s_pairs(tags, x, 1000, 0.1, rng, exclude=excl)
    ok = {(1, 2), (1, 5), (2, 5), (3, 4)}
    assert {tuple(sorted(p)) for p in sp.tolist()} == ok
    dp = d_pairs(shape, tags, near, excl, 0, rng)
    assert {tuple(p) for p in dp.tolist()} == {(1, 3), (1, 4), (2, 3), (2, 4)}


def test_s_mix_tagged_draws_n_pairs_of_each_kind():
    rng = np.random.default_rng(0)
    tags = np.array([-1, 0, 0, 1, -1, 0, -1])
    x = np.array([[0.0], [5], [9], [3], [3.2], [20], [30]])
    excl = np.array([True, False, False, False, False, False, True])
    sp, near = sample_s_pairs(tags, x, 100, 0.1, rng, exclude=excl, mix="tagged")
    keys = [tuple(sorted(p)) for p in sp.tolist()]
    # the only near pair (3, 4) is drawn once (at most n_pairs near pairs, here all 1 of them);
    # exactly n_pairs = 100 draws are same-tag pairs
    assert near.tolist() == [[3, 4]]
    assert keys.count((3, 4)) == 1 and len(keys) == 101
    assert set(keys) - {(3, 4)} == {(1, 2), (1, 5), (2, 5)}
    # no tags: only the near pairs
    sp0, _ = sample_s_pairs(np.full(7, -1), x, 100, 0.1, rng, exclude=excl, mix="tagged")
    assert sp0.tolist() == [[3, 4]]


def test_lineage_pairs_against_brute_force():
    from partminer.analysis.pairs import lineage_pairs

    rng = np.random.default_rng(3)
    for _ in range(20):
        n = int(rng.integers(1, 30))
        parent = np.full(n, -1)
        for i in range(1, n):  # a forest: parents precede children, some new roots
            parent[i] = -1 if rng.random() < 0.15 else int(rng.integers(0, i))
        want = set()
        for i in range(n):
            a = parent[i]
            while a >= 0:
                want.add((min(a, i), max(a, i)))
                a = parent[a]
        got = lineage_pairs(parent)
        assert len(got) == len(want) and {tuple(r) for r in got.tolist()} == want
    assert lineage_pairs(np.array([-1, 0, 0, 1, 3])).tolist() == [[0, 1], [0, 2], [1, 3], [3, 4],
                                                                 [0, 3], [1, 4], [0, 4]]


def test_d_lineage_keeps_ancestor_descendant_pairs_out_of_d():
    from partminer.analysis.pairs import lineage_pairs

    rng = np.random.default_rng(0)
    parent = np.array([-1, 0, 1, 1, 0])  # root 0; 1 has children 2, 3; 4 a leaf
    shape = np.zeros(5, np.int64)
    tags = np.full(5, -1)
    excl = parent < 0
    dp = d_pairs(shape, tags, lineage_pairs(parent), excl, 0, rng)
    assert {tuple(p) for p in dp.tolist()} == {(1, 4), (2, 3), (2, 4), (3, 4)}


def test_sibling_leaf_pairs_against_a_loop():
    from partminer.analysis.pairs import sibling_leaf_pairs

    rng = np.random.default_rng(3)
    for _ in range(20):
        n = int(rng.integers(2, 40))
        parent = np.array([-1] + [int(rng.integers(0, i)) for i in range(1, n)])
        parent[rng.random(n) < 0.1] = -1  # a forest: several roots
        pairs = rng.integers(0, n, (60, 2))
        kids = {i: [j for j in range(n) if parent[j] == i] for i in range(n)}
        want = [parent[a] >= 0 and parent[a] == parent[b] and not kids[a] and not kids[b]
                for a, b in pairs.tolist()]
        assert sibling_leaf_pairs(pairs, parent).tolist() == want
    # root 0 -> 1 -> {2, 3}, 0 -> 4; 1 is inner, so (1, 4) are siblings but not both leaves
    got = sibling_leaf_pairs(np.array([[2, 3], [1, 4], [2, 4], [3, 2]]), np.array([-1, 0, 1, 1, 0]))
    assert got.tolist() == [True, False, False, True]


def test_d_sibling_leaves_false_keeps_sibling_leaves_out_of_d():
    from partminer.analysis.pairs import sibling_leaf_pairs

    _, si, _, tg, _ = toy_repository(3, tag_rate=0.0, seed=1)
    # each shape: root r, body b <- r, then c and w1..w4 <- b, t1..t4 <- r (all leaves)
    one = np.array([-1, 0, 1, 1, 0, 1, 0, 1, 0, 1, 0])
    lpar = np.concatenate([np.where(one >= 0, one + 11 * s, -1) for s in range(3)])
    nx = np.random.default_rng(0).normal(0, 10, (len(si), 5))  # no pair within δ
    got = {}
    for keep in (True, False):
        a = PartAnalyzer(d_sibling_leaves=keep, max_d_pairs=0)
        a._basis = None
        got[keep] = a._batch_pairs(tg, nx, None, lpar, si, np.random.default_rng(0))[1]
    every = {tuple(p) for p in got[True].tolist()}
    assert len(every) == 3 * (10 * 9 // 2)  # all same-shape non-root pairs (no tags, no near pairs)
    sib = sibling_leaf_pairs(got[True], lpar)
    assert int(sib.sum()) == 3 * (5 * 4 // 2 + 4 * 3 // 2)
    assert {tuple(p) for p in got[False].tolist()} == {tuple(p) for p in got[True][~sib].tolist()}


def test_sampled_d_pairs_are_a_uniform_subset_of_the_enumerated_set():
    rng = np.random.default_rng(5)
    sizes = [30, 12, 1, 25]
    shape = np.repeat(np.arange(4), sizes)
    n = len(shape)
    tags = np.where(rng.random(n) < 0.3, rng.integers(0, 3, n), -1)
    excl = np.zeros(n, bool)
    excl[np.searchsorted(shape, np.arange(4))] = True  # roots
    near = np.array([[1, 2], [3, 7], [40, 45]])
    full = {tuple(p) for p in d_pairs(shape, tags, near, excl, 0, rng).tolist()}
    counts = dict.fromkeys(full, 0)
    for _ in range(300):
        dp = d_pairs(shape, tags, near, excl, 60, rng)  # 60 * 4 < candidates: sampled
        got = [tuple(p) for p in dp.tolist()]
        assert len(got) == 60 == len(set(got)) and set(got) <= full
        for p in got:
            counts[p] += 1
    c = np.array(list(counts.values()))
    expect = 300 * 60 / len(full)
    assert c.min() > 0.4 * expect and c.max() < 1.8 * expect  # every pair of D about equally often


def test_d_pairs_node_sampling_weighs_shapes_by_node_count():
    rng = np.random.default_rng(3)
    sizes = [11, 101]  # 10 and 100 non-root nodes: 45 and 4,950 candidate pairs
    shape = np.repeat(np.arange(2), sizes)
    n = len(shape)
    tags = np.full(n, -1)
    tags[[1, 2, 20, 21]] = 0  # same-tag pairs are in S, never in D
    excl = np.zeros(n, bool)
    excl[[0, 11]] = True
    near = np.array([[3, 4], [30, 31]])
    full = {tuple(p) for p in d_pairs(shape, tags, near, excl, 0, rng).tolist()}
    small = big = 0
    for _ in range(200):
        dp = d_pairs(shape, tags, near, excl, 40, rng, sampling="nodes")
        got = [tuple(p) for p in dp.tolist()]
        assert len(got) == len(set(got)) <= 40 and set(got) <= full  # distinct pairs of D
        s = int((shape[dp[:, 0]] == 0).sum())
        small += s
        big += len(got) - s
    # the small shape is drawn with probability 10/110 = 0.091 (few repeats among its 43 D
    # pairs), against 43/4,990 = 0.009 of the pairs when every pair is equally likely
    assert 0.07 < small / (small + big) < 0.11
    with pytest.raises(ValueError, match="sampling"):
        d_pairs(shape, tags, near, excl, 40, rng, sampling="shapes")


def test_input_errors():
    f = {"lfd": np.zeros((3, 2))}
    with pytest.raises(ValidationError, match="cycle"):
        check_part_inputs(f, [0, 0, 0], [-1, 2, 1])
    with pytest.raises(ValidationError, match="several roots"):
        check_part_inputs(f, [0, 0, 0], [-1, -1, 0])
    with pytest.raises(ValidationError, match="another shape"):
        check_part_inputs(f, [0, 0, 1], [-1, 0, 1])
    with pytest.raises(ValidationError, match="NaN"):
        check_part_inputs({"lfd": np.array([[0.0], [np.nan], [1]])}, [0, 0, 0], [-1, 0, 0])
    with pytest.raises(NotFittedError):
        PartAnalyzer().predict(f, [0, 0, 0], [-1, 0, 0])


@pytest.fixture(scope="module")
def toy_fit():
    feats, si, par, tg, typ = toy_repository(40, seed=0)
    a = PartAnalyzer(n_clusters=4, random_state=0, n_epochs=20, n_pairs=4000, m_steps=3)
    with pytest.warns(ConvergenceWarning) if False else _nowarn():
        a.fit(feats, si, par, tg, TOY_TAGS, category="toy")
    return a, (feats, si, par, tg, typ)


class _nowarn:
    def __enter__(self):
        import warnings
        self.c = warnings.catch_warnings()
        self.c.__enter__()
        warnings.simplefilter("ignore", ConvergenceWarning)

    def __exit__(self, *a):
        self.c.__exit__(*a)


def test_toy_repository_recovers_hierarchy_and_tags_exactly(toy_fit):
    a, (feats, si, par, tg, typ) = toy_fit
    h = a.hierarchy_
    names = h.labels
    assert names[0] == "root" and sorted(names[1:4]) != [] and len(names) == 5
    spoiler = [n for n in names if n.startswith("cluster_")]
    assert len(spoiler) == 1 and set(names) == {"root", "body", "wheel", "hub", spoiler[0]}
    parent_name = {names[i]: names[h.parent[i]] for i in range(1, len(names))}
    assert parent_name == {"body": "root", "wheel": "root", "hub": "wheel", spoiler[0]: "body"}
    expect = {0: "root", 1: "body", 2: spoiler[0], 3: "wheel", 4: "hub"}
    got = np.array(names)[a.labels_]
    assert all(got[i] == expect[t] for i, t in enumerate(typ))
    # history records every term of every epoch
    assert len(a.history_) == a.n_epochs
    assert {"Ec", "Es", "Ed", "Em", "H", "total"} <= set(a.history_[-1])
    assert a.cluster_centers_.shape == (4, 64) and a.M_.shape == (5, 5)


def test_take_hierarchy_again_gives_the_fits_outputs(toy_fit):
    # the outputs after the fit depend only on M, m_bar, the hard labels and the scene graphs:
    # taken again on a copy (no fragments in the toy), they are the fit's
    import copy

    from partminer.analysis.training import take_hierarchy

    a, (feats, si, par, tg, _) = toy_fit
    b = copy.deepcopy(a)
    b.hierarchy_ = b.labels_ = b.cluster_to_label_ = None
    take_hierarchy(b, tg, par, si, feats["com"])
    assert b.hierarchy_.labels == a.hierarchy_.labels
    np.testing.assert_array_equal(b.hierarchy_.parent, a.hierarchy_.parent)
    np.testing.assert_array_equal(b.cluster_to_label_, a.cluster_to_label_)
    np.testing.assert_array_equal(b.labels_, a.labels_)


def test_predict_save_load_roundtrip(toy_fit, tmp_path):
    a, (feats, si, par, tg, typ) = toy_fit
    f2, s2, p2, t2, ty2 = toy_repository(5, seed=7)
    pred = a.predict(f2, s2, p2)
    a.save(tmp_path / "m")
    b = PartAnalyzer.load(tmp_path / "m")
    assert b.hierarchy_ == a.hierarchy_ and b.tag_map_ == a.tag_map_
    np.testing.assert_array_equal(b.predict(f2, s2, p2), pred)
    np.testing.assert_allclose(b.transform(f2), a.transform(f2), atol=1e-6)
    names = np.array(a.hierarchy_.labels)
    assert (names[pred[ty2 == 3]] == "wheel").all() and (names[pred[ty2 == 4]] == "hub").all()
    for k in a.feature_groups_:  # the input scaling travels with the model
        np.testing.assert_array_equal(b.input_mean_[k], a.input_mean_[k])
        np.testing.assert_array_equal(b.input_scale_[k], a.input_scale_[k])


def test_embedding_norm_puts_f_on_a_sphere_and_survives_save_load(tmp_path):
    import torch

    from partminer.analysis.embedding import part_embedding

    dims = {"lfd": 6, "pca": 9}
    torch.manual_seed(0)
    plain = part_embedding(dims)
    torch.manual_seed(0)
    normed = part_embedding(dims, output_norm=7.0)
    x = {k: torch.randn(5, d) for k, d in dims.items()}
    with torch.no_grad():
        a, b = plain(x), normed(x)
    # same weights: the same directions, every row at norm 7
    np.testing.assert_allclose(torch.linalg.norm(b, dim=1).numpy(), 7.0, rtol=1e-5)
    np.testing.assert_allclose(b.numpy(), (7.0 * a / torch.linalg.norm(a, dim=1, keepdim=True)).numpy(),
                               rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="output_norm"):
        part_embedding(dims, output_norm=0.0)
    feats, si, par, tg, _ = toy_repository(6, seed=1)
    with _nowarn():
        m = PartAnalyzer(n_epochs=2, warmup_steps=50, embedding_norm=50.0, random_state=0).fit(
            feats, si, par, tg, TOY_TAGS)
    fx = m.transform(feats)
    np.testing.assert_allclose(np.linalg.norm(fx, axis=1), 50.0, rtol=1e-4)
    m.save(tmp_path / "m")
    b2 = PartAnalyzer.load(tmp_path / "m")
    assert b2.embedding_norm == 50.0
    np.testing.assert_allclose(b2.transform(feats), fx, atol=1e-4)


def test_linear_skip_network_against_a_loop():
    import torch

    from partminer.analysis.embedding import part_embedding

    dims = {"lfd": 6, "pca": 9}
    torch.manual_seed(0)
    plain = part_embedding(dims)
    torch.manual_seed(0)
    skip = part_embedding(dims, linear_skip=True)
    assert "skip_proj" not in plain.state_dict() and "skip_proj" in skip.state_dict()
    x = {k: torch.randn(5, d) for k, d in dims.items()}
    with torch.no_grad():
        base = plain(x).numpy()
        np.testing.assert_array_equal(skip(x).numpy(), base)  # empty skip: the plain network
        rng = np.random.default_rng(3)
        proj = rng.normal(size=(15, 64)).astype(np.float32)
        skip.set_linear_skip(torch.from_numpy(proj), 2.5)
        out = skip(x).numpy()
    xc = np.concatenate([x["lfd"].numpy(), x["pca"].numpy()], 1)
    want = base.copy()
    for i in range(5):
        for j in range(64):
            want[i, j] += 2.5 * sum(float(xc[i, q]) * float(proj[q, j]) for q in range(15))
    np.testing.assert_allclose(out, want, rtol=1e-5, atol=1e-4)
    assert not any(p is skip.skip_proj for p in skip.parameters())  # fixed: a buffer
    trained = part_embedding(dims, linear_skip=True, skip_trainable=True)
    assert any(p is trained.skip_proj for p in trained.parameters())
    assert set(trained.state_dict()) == set(skip.state_dict())
    with pytest.raises(ValueError, match="shape"):
        skip.set_linear_skip(torch.zeros(3, 64), 1.0)
    with pytest.raises(ValueError, match="without linear_skip"):
        plain.set_linear_skip(torch.zeros(15, 64), 1.0)


@pytest.mark.parametrize("init", ["pca", "gaussian"])
def test_linear_skip_calibration_and_save_load(tmp_path, init):
    import torch

    from partminer.analysis import training

    feats, si, par, tg, _ = toy_repository(6, seed=1)
    with _nowarn():
        m = PartAnalyzer(n_epochs=2, warmup_steps=50, linear_skip=1.5, skip_init=init,
                         random_state=0).fit(feats, si, par, tg, TOY_TAGS)
    net = m.embedding_
    keys = net.keys
    scale, proj = float(net.skip_scale), net.skip_proj.detach().numpy().astype(np.float64)
    assert scale > 0
    # the skip of a standardised row is a projection G of the raw x (proj = diag(scale) G):
    # differences agree
    raw = np.concatenate([np.asarray(feats[k], np.float64) for k in keys], 1)
    g = proj / np.concatenate([m.input_scale_[k] for k in keys])[:, None]
    with torch.no_grad():
        z = net.skip(m._tensors(feats)).numpy().astype(np.float64)
    np.testing.assert_allclose(z[3] - z[5], (raw[3] - raw[5]) @ g, rtol=1e-4, atol=1e-4)
    # the calibration: the median L1 distance of random non-root pairs is linear_skip * margin
    rng = np.random.default_rng(11)
    nonroot = np.flatnonzero(par >= 0)
    scale2 = training.init_linear_skip(m, feats, nonroot, rng)
    rng = np.random.default_rng(11)
    rng.integers(2**31)  # the draw that seeded the projection
    a = rng.choice(nonroot, training.SKIP_CALIBRATION_PAIRS)
    b = rng.choice(nonroot, training.SKIP_CALIBRATION_PAIRS)
    with torch.no_grad():
        z = net.skip(m._tensors(feats)).numpy().astype(np.float64) * scale2
    d = np.sort(np.abs(z[a] - z[b]).sum(1))
    assert d[(len(d) - 1) // 2] == pytest.approx(1.5 * m.margin, rel=1e-4)  # torch's (lower) median
    # a fresh calibration draws a new projection; put the fitted one back, then save / load
    net.set_linear_skip(torch.from_numpy(proj.astype(np.float32)), scale)
    fx = m.transform(feats)
    m.save(tmp_path / "m")
    b2 = PartAnalyzer.load(tmp_path / "m")
    assert b2.linear_skip == 1.5 and b2.skip_init == init
    np.testing.assert_allclose(b2.transform(feats), fx, atol=1e-4)


def test_standardised_inputs_by_hand(toy_fit):
    a, (feats, si, par, tg, typ) = toy_fit
    assert a.standardize
    idx = np.array([3, 1, 4])
    for k in a.feature_groups_:
        v = np.asarray(feats[k], np.float64)
        sd = v.std(0)
        expect = (v[idx] - v.mean(0)) / np.where(sd > 1e-8, sd, 1.0)
        got = a._tensors({g: np.asarray(feats[g], np.float32) for g in feats}, idx)[k].numpy()
        np.testing.assert_allclose(got, expect, rtol=1e-4, atol=1e-4)
    # the in-place path gives the same float32 values as the out-of-place one, and leaves the
    # caller's arrays alone unless handed a gathered copy
    f32 = {g: np.asarray(feats[g], np.float32).copy() for g in feats}
    before = {g: v.copy() for g, v in f32.items()}
    mean, sc = a.input_mean_, a.input_scale_
    ref = {k: (f32[k] - mean[k]) / sc[k] for k in a.feature_groups_}
    whole = a._tensors(f32)
    gathered = a._tensors(a._rows(f32, np.arange(len(f32[a.feature_groups_[0]]))), inplace=True)
    for k in a.feature_groups_:
        np.testing.assert_array_equal(whole[k].numpy(), ref[k])
        np.testing.assert_array_equal(gathered[k].numpy(), ref[k])
        np.testing.assert_array_equal(f32[k], before[k])
    raw = PartAnalyzer(standardize=False)
    raw.feature_groups_ = a.feature_groups_
    raw._fit_input_scaling(feats)
    assert raw.input_mean_ == {} and raw.input_scale_ == {}


def test_clipped_standardised_inputs_by_hand(toy_fit, tmp_path):
    """input_clip clips the standardised inputs at ±c on both paths; None leaves them alone."""
    import copy

    a, (feats, *_) = toy_fit
    c = copy.copy(a)
    c.input_clip = 0.5
    f32 = {g: np.asarray(feats[g], np.float32) for g in feats}
    idx = np.array([0, 2, 5])
    for k in a.feature_groups_:
        v = np.asarray(feats[k], np.float64)
        sd = v.std(0)
        z = (v - v.mean(0)) / np.where(sd > 1e-8, sd, 1.0)
        assert np.abs(z).max() > 0.5  # the clip has work to do
        np.testing.assert_allclose(c._tensors(f32, idx)[k].numpy(), np.clip(z[idx], -0.5, 0.5),
                                   rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(c._tensors(f32)[k].numpy(), np.clip(z, -0.5, 0.5), rtol=1e-4, atol=1e-4)
    assert not np.array_equal(c.transform(feats), a.transform(feats))
    c.save(tmp_path / "m")
    b = PartAnalyzer.load(tmp_path / "m")
    assert b.input_clip == 0.5
    np.testing.assert_allclose(b.transform(feats), c.transform(feats), atol=1e-5)
    from partminer.errors import ConfigError

    with pytest.raises(ConfigError, match="input_clip"):
        PartAnalyzer(input_clip=-1.0)._check_params()


def test_match_min_share_is_validated_saved_and_used_by_the_naming(toy_fit, tmp_path):
    """match_min_share reaches build_hierarchy through take_hierarchy, survives save/load (a
    model saved before it loads as None) and is checked like the other shares."""
    import copy
    import json

    from partminer.analysis.training import take_hierarchy
    from partminer.errors import ConfigError

    a, (feats, si, par, tg, _) = toy_fit
    assert a.n_fragments_ == 0  # take_hierarchy sees every node, as fit did
    # 20 wheel-cluster parts wrongly tagged "body": wheel is 74 of the cluster's 94 tags
    wheel_k = next(k for k, t in a.tag_map_.items() if t == "wheel")
    tg2 = tg.copy()
    tg2[np.flatnonzero((a.labels_cluster_ == wheel_k) & (tg < 0))[:20]] = list(a.tag_names_).index("body")
    b, c = copy.copy(a), copy.copy(a)
    b.match_min_share = None
    take_hierarchy(b, tg2, par, si, feats.get("com"))
    c.match_min_share = 0.9
    take_hierarchy(c, tg2, par, si, feats.get("com"))
    assert b.tag_map_ == a.tag_map_  # the paper's naming keeps wheel
    assert c.tag_map_ == {k: t for k, t in a.tag_map_.items() if t != "wheel"}
    assert "wheel" not in c.hierarchy_.labels and f"cluster_{wheel_k}" in c.hierarchy_.labels
    c.save(tmp_path / "m")
    assert PartAnalyzer.load(tmp_path / "m").match_min_share == 0.9
    meta = json.loads((tmp_path / "m" / "model.json").read_text())
    del meta["config"]["match_min_share"]
    (tmp_path / "m" / "model.json").write_text(json.dumps(meta))
    assert PartAnalyzer.load(tmp_path / "m").match_min_share is None
    with pytest.raises(ConfigError, match="match_min_share"):
        PartAnalyzer(match_min_share=1.5)._check_params()


def test_chunked_column_mean_std_equals_numpy():
    from partminer.analysis.em import _column_mean_std

    a = np.random.default_rng(2).normal(3.0, 2.0, (1000, 7)).astype(np.float32)
    mu, sd = _column_mean_std(a, chunk=64)
    np.testing.assert_allclose(mu, a.astype(np.float64).mean(0), rtol=1e-12)
    np.testing.assert_allclose(sd, a.astype(np.float64).std(0), rtol=1e-10)


def test_not_converging_warns():
    feats, si, par, tg, _ = toy_repository(6, seed=1)
    with pytest.warns(ConvergenceWarning):
        PartAnalyzer(n_clusters=4, n_epochs=1, warmup_steps=0).fit(feats, si, par, tg, TOY_TAGS)


def test_near_pairs_chunked_equals_brute_force():
    from partminer.analysis.em import near_pairs

    rng = np.random.default_rng(0)
    x = rng.integers(0, 3, (60, 2)).astype(float) * 0.2
    excl = rng.random(60) < 0.2
    got = {tuple(p) for p in near_pairs(x, 0.05, excl, chunk=7).tolist()}
    want = {(i, j) for i in range(60) for j in range(i + 1, 60)
            if not excl[i] and not excl[j] and ((x[i] - x[j]) ** 2).sum() <= 0.05}
    assert got == want and len(want) > 20


def test_near_pairs_with_projection_is_exact():
    from partminer.analysis.em import near_pairs, projection_basis

    rng = np.random.default_rng(1)
    base = rng.normal(0, 1, (30, 80))
    x = np.concatenate([base, base + rng.normal(0, 0.03, base.shape), rng.normal(0, 1, (40, 80))])
    w = projection_basis(x, rank=8)
    assert w.shape == (80, 8) and np.allclose(w.T @ w, np.eye(8), atol=1e-8)
    full = {tuple(p) for p in near_pairs(x, 0.1).tolist()}
    fast = {tuple(p) for p in near_pairs(x, 0.1, basis=w).tolist()}
    assert fast == full and len(full) >= 25
    # the k-d tree path returns exactly the brute-force list, in the same (i, j) order
    excl = rng.random(len(x)) < 0.2
    np.testing.assert_array_equal(near_pairs(x, 0.1, excl, basis=w, tree_dims=4),
                                  near_pairs(x, 0.1, excl))


def _near_data(seed=2):
    """Three feature groups, 12 shapes; clusters of near copies plus pairs placed just inside
    and just outside δ = 0.1 (the float64 boundary check decides those)."""
    rng = np.random.default_rng(seed)
    base = rng.normal(0, 1, (20, 60)).astype(np.float32)
    x = np.concatenate([base, base + rng.normal(0, 0.02, base.shape).astype(np.float32),
                        rng.normal(0, 1, (40, 60)).astype(np.float32)])
    u = rng.normal(0, 1, 60)
    u /= np.linalg.norm(u)
    for k, r in enumerate((0.99999, 1.00001, 0.9999, 1.0001)):
        x[60 + k] = x[k] + (np.sqrt(0.1 * r) * u).astype(np.float32)
    x = x[rng.permutation(len(x))]
    shape = np.sort(rng.integers(0, 12, len(x)))
    excl = rng.random(len(x)) < 0.15
    return [x[:, :50], x[:, 50:57], x[:, 57:]], x, shape, excl


def test_near_relation_equals_near_pairs_on_every_batch():
    from partminer.analysis.pairs import NearRelation, near_pairs, projection_basis

    groups, x, shape, excl = _near_data()
    want_all = {(i, j) for i in range(len(x)) for j in range(i + 1, len(x))
                if not excl[i] and not excl[j]
                and ((x[i].astype(np.float64) - x[j]) ** 2).sum() <= 0.1}
    assert len(want_all) >= 12
    for basis in (None, projection_basis(x, rank=8)):
        rel = NearRelation(groups, 0.1, excl, shape, basis, tree_dims=4, chunk=7)
        assert len(rel) == len(want_all)
        rng = np.random.default_rng(3)
        for _ in range(6):
            shapes = rng.permutation(12)[:rng.integers(1, 12)]
            idx = np.concatenate([np.flatnonzero(shape == s) for s in shapes])
            got = rel.restrict(shapes, idx)
            np.testing.assert_array_equal(got, near_pairs(x[idx], 0.1, excl[idx]))
            glob = {tuple(sorted((int(idx[a]), int(idx[b])))) for a, b in got.tolist()}
            inside = set(idx.tolist())
            assert glob == {p for p in want_all if p[0] in inside and p[1] in inside}
        # the whole set at once; restrict leaves no state behind
        allidx = np.arange(len(x))
        np.testing.assert_array_equal(rel.restrict(np.arange(12), allidx),
                                      near_pairs(x, 0.1, excl))


def test_near_relation_without_pairs():
    from partminer.analysis.pairs import NearRelation

    x = np.eye(5, dtype=np.float32) * 10
    rel = NearRelation([x], 0.1, np.zeros(5, bool), np.array([0, 0, 1, 1, 2]))
    assert len(rel) == 0 and rel.restrict([0, 2], [0, 1, 4]).shape == (0, 2)


@pytest.mark.filterwarnings("ignore::partminer.errors.ConvergenceWarning")
def test_fit_with_and_without_the_near_pair_cache_is_the_same(monkeypatch):
    import partminer.analysis.training as training_mod

    feats, si, par, tg, _ = toy_repository(6, seed=2)
    kw = dict(n_clusters=4, n_epochs=2, warmup_steps=30, n_threads=1, random_state=5)
    a = PartAnalyzer(**kw).fit(feats, si, par, tg, TOY_TAGS)
    monkeypatch.setattr(training_mod, "NEAR_CACHE_MAX_CANDIDATES", -1)  # every batch finds its own
    b = PartAnalyzer(**kw).fit(feats, si, par, tg, TOY_TAGS)
    assert [h["n_s_pairs"] for h in a.history_] == [h["n_s_pairs"] for h in b.history_]
    assert a.history_[-1]["Es"] == b.history_[-1]["Es"]
    np.testing.assert_array_equal(a.proba_, b.proba_)


def test_near_candidate_estimate():
    from scipy.spatial import cKDTree

    from partminer.analysis.pairs import NearRelation

    groups, x, shape, excl = _near_data()
    keep = np.flatnonzero(~excl)
    exact = len(cKDTree(x[keep][:, :16]).query_pairs(np.sqrt(0.1) * (1 + 1e-3) + 1e-4))
    assert NearRelation.estimate_candidates(groups, 0.1, excl) == exact
    # a sample: unbiased, so the mean over seeds is near the full count
    rng = np.random.default_rng(0)
    big = np.repeat(rng.normal(0, 1, (300, 5)), 4, axis=0) + rng.normal(0, 0.01, (1200, 5))
    big = big.astype(np.float32)
    none = np.zeros(len(big), bool)
    full = NearRelation.estimate_candidates([big], 0.1, none, tree_dims=5)
    est = np.mean([NearRelation.estimate_candidates([big], 0.1, none, tree_dims=5, sample=600, seed=s)
                   for s in range(20)])
    assert full >= 1800 and abs(est - full) < 0.1 * full


def _e_step_fixed_naive(dist, parent, log_m, lam_c, lam_m, p0, fixed, n_sweeps):
    """Reference for ``e_step(..., fixed=...)``: rows of fixed nodes one-hot and never updated,
    the other nodes one at a time in topological order (reads the fixed rows)."""
    p = p0.copy()
    for i in np.flatnonzero(fixed >= 1):
        p[i] = 0
        p[i, fixed[i]] = 1
    for _ in range(n_sweeps):
        for i in np.argsort([_depth_of(parent, i) for i in range(len(parent))], kind="stable"):
            if parent[i] < 0 or fixed[i] >= 1:
                continue
            ch = np.flatnonzero(parent == i)
            logit = -lam_c * dist[i] + lam_m * (p[parent[i]] @ log_m) + lam_m * (p[ch].sum(0) @ log_m.T)
            logit[0] = -np.inf
            e = np.exp(logit - logit.max())
            p[i] = e / e.sum()
    return p


def test_e_step_with_fixed_rows_equals_loop():
    """tag_clamp: fixed rows stay one-hot at their label; the rest equals the per-node loop."""
    dist, log_m, p0, levels = _problem(seed=5)
    fixed = np.array([-1, 2, -1, -1, 3, -1, -1, -1, 1, -1])
    fast = e_step(dist, PARENT, levels, log_m, 0.1, 2.0, p0, 3, fixed=fixed)
    slow = _e_step_fixed_naive(dist, PARENT, log_m, 0.1, 2.0, p0, fixed, 3)
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-12)
    assert fast[1].tolist() == [0, 0, 1, 0] and fast[4].tolist() == [0, 0, 0, 1]
    assert fast[8].tolist() == [0, 1, 0, 0]
    # all free: identical to the paper's E-step
    np.testing.assert_array_equal(
        e_step(dist, PARENT, levels, log_m, 0.1, 2.0, p0, 3, fixed=np.full(10, -1)),
        e_step(dist, PARENT, levels, log_m, 0.1, 2.0, p0, 3))


def test_median_centers_by_hand_and_minimises_l1():
    fx = np.array([[0, 0], [1, 10], [5, 2], [7, 7], [100, -3]], np.float32)
    labels = np.array([0, 0, 0, 2, -1])
    old = np.full((3, 2), 9.0)
    c = median_centers(fx, labels, old)
    assert c.tolist() == [[1, 2], [9, 9], [7, 7]]  # cluster 1 has no node: kept
    # no other centre has a lower L1 cost for cluster 0
    rng = np.random.default_rng(0)
    cost = lambda z: np.abs(fx[:3] - z).sum()
    assert all(cost(c[0]) <= cost(c[0] + rng.normal(0, 1, 2)) for _ in range(200))


def test_linear_skip_starts_at_the_principal_directions_of_x():
    """skip_init="pca": W is sqrt(S) times x's top 64 principal directions (the subspace of a
    naive SVD of the centred non-root rows, all of them in the sample here); with S <= 64
    inputs it is the identity padded with zero columns."""
    from partminer.analysis import training

    def start(feats, si, par, tg):
        with _nowarn():
            m = PartAnalyzer(n_epochs=1, warmup_steps=0, skip_init="pca", random_state=0).fit(
                feats, si, par, tg, TOY_TAGS)
        nonroot = np.flatnonzero(par >= 0)
        scale = training.init_linear_skip(m, feats, nonroot, np.random.default_rng(3))
        sc = np.concatenate([m.input_scale_[k] for k in m.embedding_.keys])
        w = m.embedding_.skip_proj.detach().numpy().astype(np.float64) / sc[:, None]
        raw = np.concatenate([np.asarray(feats[k], np.float64) for k in m.embedding_.keys], 1)
        return w, raw[nonroot], scale

    feats, si, par, tg, _ = toy_repository(40, seed=4)
    w, _, scale = start(feats, si, par, tg)
    assert scale > 0
    np.testing.assert_allclose(w, np.eye(26, 64), atol=1e-6)   # 26 toy inputs <= 64

    rng = np.random.default_rng(5)   # widen the LFD to 120 dims of distinct variances
    n = len(si)
    feats = dict(feats, lfd=np.concatenate(
        [feats["lfd"], rng.normal(0, 1, (n, 108)) * np.linspace(3, 0.1, 108)], 1).astype(np.float32))
    w, x, _ = start(feats, si, par, tg)
    assert w.shape == (134, 64)
    w = w / np.sqrt(134)   # stored with entries of a standard normal's size
    np.testing.assert_allclose(w.T @ w, np.eye(64), atol=1e-5)   # orthonormal columns
    v = np.linalg.svd(x - x.mean(0), full_matrices=False)[2][:64].T
    np.testing.assert_allclose(w @ w.T, v @ v.T, atol=1e-4)      # the same subspace


@pytest.mark.parametrize("over", [{"tag_clamp": True}, {"d_weight": "all"}, {"d_sampling": "pairs"}, {"d_weight": "tagged"},
                                  {"center_update": "adam"}, {"center_update": "median_batch"},
                                  {"s_balance": "tag"}, {"s_mix": "tagged"}, {"d_lineage": True},
                                  {"d_sibling_leaves": True},
                                  {"d_margin": "scaled"}, {"merge_tagged": False},
                                  {"embedding_norm": 50.0}, {"linear_skip": 1.0},
                                  {"linear_skip": 1.0, "skip_trainable": True},
                                  {"skip_init": "pca"}, {"skip_init": "gaussian"},
                                  {"linear_skip": None}])
def test_switches_run_and_clamp_keeps_tags(over):
    feats, si, par, tg, _ = toy_repository(8, seed=2)
    with _nowarn():
        a = PartAnalyzer(n_epochs=2, warmup_steps=50, random_state=0, **over).fit(
            feats, si, par, tg, TOY_TAGS)
    assert a.proba_.shape == (len(si), a.n_clusters_)
    if over.get("tag_clamp"):
        t = tg >= 0
        assert (a.proba_[t].argmax(1) == tg[t]).all()


def test_bad_switch_values():
    for k, v in (("d_weight", "some"), ("center_update", "sgd"), ("s_balance", "x"),
                 ("s_mix", "all"), ("d_margin", "relative"),
                 ("embedding_norm", -1.0), ("linear_skip", 0), ("linear_skip", True),
                 ("skip_init", "random"), ("min_clusters", 0), ("hierarchy_rule", "mst")):
        with pytest.raises(Exception, match=k):
            PartAnalyzer(**{k: v}).fit(*toy_repository(2, seed=0)[:4], TOY_TAGS)


def test_default_n_clusters_rule():
    from partminer.analysis.em import MIN_DEFAULT_CLUSTERS, default_n_clusters

    assert MIN_DEFAULT_CLUSTERS == 16
    # 2·|T| + 5, at least 16: guitar (2 tags) 16, chair (5) 16, motorbike (6) 17, car (15) 35
    assert [default_n_clusters(t) for t in (0, 2, 5, 6, 15)] == [16, 16, 16, 17, 35]
    assert [default_n_clusters(t, 24) for t in (0, 2, 9, 10)] == [24, 24, 24, 25]


def test_kmeans_seeding_inner_share_and_power():
    import torch

    from partminer.analysis.training import initial_centers

    rng = np.random.default_rng(0)
    fx = torch.from_numpy(rng.normal(size=(40, 3)).astype(np.float32))
    nonroot = np.ones(40, bool)
    nonroot[[0, 20]] = False
    tg = np.full(40, -1)
    tg[[1, 2]] = 0  # tag 0's mean is centre 0
    inner = np.zeros(40, bool)
    inner[[5, 9, 13, 27]] = True
    c = initial_centers(fx, nonroot, tg, 1, 4, "kmeans++", np.random.default_rng(1), inner, 1.0)
    np.testing.assert_allclose(c[0].numpy(), fx[[1, 2]].mean(0).numpy(), rtol=1e-6)
    rows = [int(np.flatnonzero((fx == c[k]).all(1).numpy())[0]) for k in (1, 2, 3)]
    assert len(set(rows)) == 3 and set(rows) <= {5, 9, 13, 27}  # drawn among inner nodes only
    # a share: the first round(share x 3) = 1 draw is inner, later draws may be any node
    c = initial_centers(fx, nonroot, tg, 1, 4, "kmeans++", np.random.default_rng(1), inner, 0.34)
    assert int(np.flatnonzero((fx == c[1]).all(1).numpy())[0]) in {5, 9, 13, 27}
    # power 2 (classic k-means++): a far outlier is the first untagged centre at every seed
    far = fx.clone()
    far[33] = 1000.0
    for s in range(20):
        c = initial_centers(far, nonroot, tg, 1, 2, "kmeans++", np.random.default_rng(s), power=2.0)
        assert (c[1] == far[33]).all()
    for bad in ({"seed_inner_share": 1.5}, {"seed_power": 0}):
        with pytest.raises(Exception, match=next(iter(bad))):
            PartAnalyzer(**bad).fit({"lfd": np.zeros((2, 1))}, [0, 0], [-1, 0])


def _naive_lloyd(X, c, iters=100):
    """Reference: assign each point to its nearest centre (squared Euclidean) by a loop,
    move each centre to its points' mean, until nothing moves."""
    c = c.copy()
    for _ in range(iters):
        asg = np.array([min(range(len(c)), key=lambda k: float(((x - c[k]) ** 2).sum())) for x in X])
        new = np.array([X[asg == k].mean(0) if (asg == k).any() else c[k] for k in range(len(c))])
        if np.allclose(new, c):
            break
        c = new
    return c


def test_lloyd_refine_against_a_loop_and_kmeans_init():
    import torch

    from partminer.analysis.training import initial_centers, lloyd_refine

    rng = np.random.default_rng(3)
    # three clumps; both seeds of the first two start inside clump 0
    clumps = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    X = np.concatenate([m + rng.normal(scale=0.5, size=(30, 2)) for m in clumps])
    seeds = np.array([X[0], X[1], X[60]])
    got = lloyd_refine(torch.from_numpy(X.astype(np.float32)), torch.from_numpy(seeds.astype(np.float32)))
    want = _naive_lloyd(X, seeds)
    np.testing.assert_allclose(got.numpy(), want, atol=1e-5)
    # each refined centre is its clump's mean: the two seeds in clump 0 were parted
    np.testing.assert_allclose(np.sort(got.numpy(), 0), np.sort(np.stack([X[i * 30:(i + 1) * 30].mean(0)
                                                                          for i in range(3)]), 0), atol=1e-5)
    # fewer points than centres: the seeds come back unchanged
    same = lloyd_refine(torch.zeros((1, 2)), torch.from_numpy(seeds.astype(np.float32)))
    np.testing.assert_array_equal(same.numpy(), seeds.astype(np.float32))
    # "kmeans": the k-means++ seeds (the same draws) refined, the root left out of the points
    fx = torch.from_numpy(X.astype(np.float32))
    nonroot = np.ones(len(X), bool)
    nonroot[5] = False
    tg = np.full(len(X), -1)
    tg[[40, 41]] = 0  # tag 0's mean starts centre 0, in clump 1
    seeded = initial_centers(fx, nonroot, tg, 1, 3, "kmeans++", np.random.default_rng(7))
    refined = initial_centers(fx, nonroot, tg, 1, 3, "kmeans", np.random.default_rng(7))
    np.testing.assert_allclose(refined.numpy(), _naive_lloyd(X[nonroot], seeded.numpy().astype(float)),
                               atol=1e-5)
    np.testing.assert_allclose(refined[0].numpy(), X[30:60].mean(0), atol=1e-5)  # clump 1's mean
    with pytest.raises(Exception, match="init_centers"):
        PartAnalyzer(init_centers="lloyd").fit({"lfd": np.zeros((2, 1))}, [0, 0], [-1, 0])


def test_objective_terms_against_a_loop(toy_fit):
    a, (feats, si, par, tg, typ) = toy_fit
    res = a.objective(feats, si, par, tg, proba=a.proba_)
    p = np.concatenate([np.where(par[:, None] < 0, 1.0, 0.0), a.proba_], 1)
    fx = a.transform(feats)
    c = a.cluster_centers_
    ec = em = h = 0.0
    log_m = np.log(a.M_)
    for i in range(len(par)):
        if par[i] < 0:
            continue
        for k in range(c.shape[0]):
            ec += p[i, k + 1] * float(np.abs(fx[i] - c[k]).sum())
        for u in range(p.shape[1]):
            for v in range(p.shape[1]):
                em -= p[par[i], u] * log_m[u, v] * p[i, v]
            if p[i, u] > 0:
                h -= p[i, u] * np.log(p[i, u])
    assert res["Ec"] == pytest.approx(ec, rel=1e-5)
    assert res["Em"] == pytest.approx(em, rel=1e-9)
    assert res["H"] == pytest.approx(h, rel=1e-9, abs=1e-9)
    want = a.lambda_c * ec + a.lambda_s * res["Es"] + a.lambda_d * res["Ed"] + a.lambda_m * em - h
    assert res["total"] == pytest.approx(want, rel=1e-5)


def test_default_candidates_are_multiples_of_the_default_rule():
    from partminer.analysis.selection import default_candidates

    assert default_candidates(3, 16) == [8, 12, 16, 24, 32]  # the rule's floor: D = 16
    assert default_candidates(15, 16) == [18, 26, 35, 52, 70]  # 2 x 15 + 5 = 35
    # at least one cluster per tag and one more: 0.5 x 7 = 3.5 -> 4 >= T + 1 = 2
    assert default_candidates(1, 2) == [4, 5, 7, 10, 14]
    assert default_candidates(6, 4) == [8, 13, 17, 26, 34]  # 0.5 x 17 = 8.5 -> 8 (half to even)


def test_select_n_clusters_and_auto():
    feats, si, par, tg, _ = toy_repository(10, seed=3)
    a = PartAnalyzer(n_epochs=2, warmup_steps=20, random_state=0)
    with _nowarn():
        res = a.select_n_clusters(feats, si, par, tg, TOY_TAGS, candidates=[2, 4], n_epochs=2)
    assert set(res["scores"]) == {2, 4} and all(np.isfinite(list(res["scores"].values())))
    assert res["n_clusters"] == min(res["scores"], key=res["scores"].get)
    assert a.n_clusters_scores_ == res["scores"]
    with _nowarn():
        b = PartAnalyzer(n_clusters="auto", n_epochs=1, warmup_steps=20, random_state=0,
                         min_clusters=4).fit(feats, si, par, tg, TOY_TAGS)
    # the default candidates for T = 3 tags: 0.5, 0.75, 1, 1.5, 2 x max(2T + 5, 4) = 11
    assert set(b.n_clusters_scores_) == {6, 8, 11, 16, 22}
    assert b.n_clusters_ == min(b.n_clusters_scores_, key=b.n_clusters_scores_.get)


def test_analysis_config_defaults_are_the_estimators():
    """AnalysisConfig writes each default out again; the two must agree (merge_min_rate, the
    position split's ratio, ...), or `partminer analyze` would fit another model than
    PartAnalyzer()."""
    from partminer.config import AnalysisConfig

    cfg, params = AnalysisConfig().to_dict(), PartAnalyzer().get_params()
    assert set(cfg) == set(params) - {"random_state"}
    assert {k: v for k, v in cfg.items() if params[k] != v} == {}


def test_m_step_loss_against_a_loop():
    """m_step_loss's Ec, Es, Ed and weighted total equal a loop over nodes, clusters and pairs,
    with per-pair margins and weights and with neither, and the Ec weight (ec_scale·λc) enters
    the total only."""
    import torch

    from partminer.analysis.training import m_step_loss

    rng = np.random.default_rng(3)
    n, F, D = 9, 4, 3
    f = torch.from_numpy(rng.normal(0, 2, (n, F)).astype(np.float64))
    C = torch.from_numpy(rng.normal(0, 2, (D, F)))
    nr = np.array([1, 2, 3, 5, 6, 7, 8])
    pt = rng.dirichlet(np.ones(D), len(nr))
    sp = np.array([[1, 2], [3, 5], [6, 8]])
    sw = np.array([2.0, 1.0, 3.0])
    dp = np.array([[1, 3], [2, 6], [5, 7], [7, 8]])
    sig = np.array([4.0, 1.0, 9.0, 20.0])
    om = np.array([0.5, 1.0, 0.25, 0.75])
    fn, cn = f.numpy(), C.numpy()
    ec = sum(pt[r, k] * np.abs(fn[i] - cn[k]).sum() for r, i in enumerate(nr) for k in range(D))
    es = sum(w * np.abs(fn[a] - fn[b]).sum() for (a, b), w in zip(sp, sw))
    gap = [np.abs(fn[a] - fn[b]).sum() for a, b in dp]
    assert any(g < s for g, s in zip(gap, sig)) and any(g > s for g, s in zip(gap, sig))  # both sides
    assert any(g < 5.0 for g in gap) and any(g > 5.0 for g in gap)
    ed_w = sum(w * max(0.0, s - g) for g, s, w in zip(gap, sig, om))
    ed_1 = sum(max(0.0, 5.0 - g) for g in gap)
    T = torch.from_numpy
    loss, c, s, d = m_step_loss(f, C, T(pt), T(nr), T(sp), T(sw), T(dp), T(sig), T(om), (0.7, 1.5, 2.0))
    assert float(c) == pytest.approx(ec, rel=1e-12)
    assert float(s) == pytest.approx(es, rel=1e-12)
    assert float(d) == pytest.approx(ed_w, rel=1e-12)
    assert float(loss) == pytest.approx(0.7 * ec + 1.5 * es + 2.0 * ed_w, rel=1e-12)
    loss, c, s, d = m_step_loss(f, C, T(pt), T(nr), T(sp), T(sw), T(dp), 5.0, None, (7.0, 1.5, 2.0))
    assert float(c) == pytest.approx(ec, rel=1e-12) and float(d) == pytest.approx(ed_1, rel=1e-12)
    assert float(loss) == pytest.approx(7.0 * ec + 1.5 * es + 2.0 * ed_1, rel=1e-12)
    # per-cluster factors weigh Ec in the total only; the Ec returned is unweighted
    cw = np.array([1.0, 4.0, 0.5])
    ec_cw = sum(cw[k] * pt[r, k] * np.abs(fn[i] - cn[k]).sum() for r, i in enumerate(nr) for k in range(D))
    loss, c, s, d = m_step_loss(f, C, T(pt), T(nr), T(sp), T(sw), T(dp), 5.0, None, (0.7, 1.5, 2.0), T(cw))
    assert float(c) == pytest.approx(ec, rel=1e-12)
    assert float(loss) == pytest.approx(0.7 * ec_cw + 1.5 * es + 2.0 * ed_1, rel=1e-12)
    # no pairs: Es and Ed are zero and the total is Ec's
    empty = T(np.zeros((0, 2), np.int64))
    loss, c, s, d = m_step_loss(f, C, T(pt), T(nr), empty, T(np.zeros(0)), empty, 5.0, None, (0.1, 1, 1))
    assert float(s) == 0 and float(d) == 0 and float(loss) == pytest.approx(0.1 * ec, rel=1e-12)


def test_ec_scale_is_validated_and_kept():
    """ec_scale is a hyperparameter like λc: checked, in get_params and AnalysisConfig."""
    from partminer.config import AnalysisConfig
    from partminer.errors import ConfigError

    assert PartAnalyzer().ec_scale == 1.0 and AnalysisConfig().ec_scale == 1.0
    assert PartAnalyzer(ec_scale=10.0).get_params()["ec_scale"] == 10.0
    for bad in (-1.0, float("inf")):
        with pytest.raises(ConfigError, match="ec_scale"):
            PartAnalyzer(ec_scale=bad)._check_params()
    assert PartAnalyzer().ec_free_scale is None and AnalysisConfig().ec_free_scale is None
    with pytest.raises(ConfigError, match="ec_free_scale"):
        PartAnalyzer(ec_free_scale=0.0)._check_params()


def test_m_loss_weights_by_hand():
    """"sum" keeps the weights; "mean" divides each by its term's count (0 counts as 1)."""
    from partminer.analysis.training import m_loss_weights
    from partminer.errors import ConfigError

    assert m_loss_weights("sum", (0.1, 1.0, 2.0), 50, 20000, 400) == (0.1, 1.0, 2.0)
    assert m_loss_weights("mean", (0.1, 1.0, 2.0), 50, 20000, 400) == (0.1 / 50, 1.0 / 20000, 2.0 / 400)
    assert m_loss_weights("mean", (0.1, 1.0, 2.0), 50, 0, 0) == (0.1 / 50, 1.0, 2.0)
    assert PartAnalyzer().m_loss == "sum"
    with pytest.raises(ConfigError, match="m_loss"):
        PartAnalyzer(m_loss="max")._check_params()


def test_shape_node_lists_and_d_pair_weights_against_loops():
    """training.shape_node_lists: shapes numbered 0 .. S − 1 in sorted order, each with its
    node rows; training.d_pair_weights: ω of every D pair by a loop, for each d_weight."""
    from partminer.analysis.training import d_pair_weights, shape_node_lists

    si = np.array([7, 3, 7, 9, 3, 3, 9])
    local, nodes = shape_node_lists(si)
    assert local.tolist() == [1, 0, 1, 2, 0, 0, 2]
    assert [n.tolist() for n in nodes] == [[1, 4, 5], [0, 2], [3, 6]]
    rng = np.random.default_rng(0)
    pb = rng.dirichlet(np.ones(4), 6)
    tb = np.array([0, -1, 2, 1, -1, 0])
    dp = np.array([[0, 1], [0, 2], [3, 5], [1, 4]])
    lab = d_pair_weights("label", pb, dp, tb).numpy()
    assert lab == pytest.approx([1 - sum(pb[a, k] * pb[b, k] for k in range(4)) for a, b in dp], rel=1e-6)
    assert d_pair_weights("tagged", pb, dp, tb).numpy().tolist() == [0.0, 1.0, 1.0, 0.0]
    assert d_pair_weights("all", pb, dp, tb) is None
    assert d_pair_weights("label", pb, dp[:0], tb) is None
