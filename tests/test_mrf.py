"""MRF labeler (Eq. eqn:mrfseg): alpha-beta swap against brute force, graphs, cost checks."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from partminer.errors import ValidationError
from partminer.segmentation import mrf

from ._seg_toy import HIER
from .conftest import box

TD = mrf.label_cost(HIER.td, HIER.leaves)  # body, tire, rim


def test_label_cost_is_tree_distance():
    assert TD.tolist() == [[0, 3, 3], [3, 0, 2], [3, 2, 0]]


def _brute(unary, edges, w, cost):
    n, nl = unary.shape
    best, arg = math.inf, None
    for lab in itertools.product(range(nl), repeat=n):
        e = mrf.energy(np.array(lab), unary, edges, w, cost)
        if e < best - 1e-12:
            best, arg = e, lab
    return np.array(arg), best


@pytest.mark.parametrize("n_iter", [-1, 2])  # 2 = SegmentationConfig.swap_cycles
@pytest.mark.parametrize("seed", range(12))
def test_swap_matches_brute_force_on_tiny_graph(seed, n_iter):
    rng = np.random.default_rng(seed)
    n = 6
    # integer-valued costs so the integer gco energy equals the real one exactly
    unary = rng.integers(0, 6, (n, 3)).astype(float)
    edges = np.array([(0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (0, 5), (1, 4)])
    w = rng.integers(0, 3, len(edges)).astype(float)
    lab = mrf.solve_mrf(unary, edges, w, TD, lam=1.0, cost_scale=1.0, n_iter=n_iter)
    best_lab, best = _brute(unary, edges, w, TD)
    assert mrf.energy(lab, unary, edges, w, TD) == best


def test_lambda_zero_gives_unary_argmin_and_strong_lambda_agrees():
    unary = np.array([[0.0, 5, 5], [5, 0.0, 5], [0.1, 5, 5]])
    edges = np.array([(0, 1), (1, 2)])
    assert mrf.solve_mrf(unary, edges, np.ones(2), TD, lam=0.0).tolist() == [0, 1, 0]
    assert mrf.solve_mrf(unary, edges, np.ones(2), TD, lam=10.0).tolist() == [0, 0, 0]


def test_bad_cost_matrices_raise_instead_of_aborting():
    with pytest.raises(ValidationError, match="symmetric"):
        mrf.check_cost_matrix(np.array([[0, 1], [2, 0]]))
    with pytest.raises(ValidationError, match="zero diagonal"):
        mrf.check_cost_matrix(np.array([[1, 1], [1, 0]]))
    with pytest.raises(ValidationError, match="square"):
        mrf.check_cost_matrix(np.zeros((2, 3)))
    with pytest.raises(ValidationError, match="semi-metric"):
        mrf.check_cost_matrix(np.array([[0, 0], [0, 0]]))
    with pytest.raises(ValidationError, match="integers"):
        mrf.check_cost_matrix(np.array([[0, 0.5], [0.5, 0]]))
    with pytest.raises(ValidationError):
        mrf.solve_mrf(np.zeros((2, 2)), np.array([[0, 1]]), np.ones(1), np.array([[0, 1], [2, 0]]))
    with pytest.raises(ValidationError, match="finite"):
        mrf.solve_mrf(np.full((2, 3), np.inf), np.array([[0, 1]]), np.ones(1), TD)


def test_gco_numpy_aliases_removed():
    mrf.solve_mrf(np.array([[0.0, 1, 1], [1, 0.0, 1]]), np.array([[0, 1]]), np.ones(1), TD)
    assert "float" not in np.__dict__ and "int" not in np.__dict__
    assert getattr(np, "bool", np.bool_) is np.bool_  # numpy 2 has its own np.bool


def test_neighbour_count():
    assert [mrf.neighbour_count(n) for n in (0, 1, 2, 9, 100, 101, 500, 2999, 3001, 10**5)] == \
        [0, 0, 1, 1, 1, 2, 5, 30, 30, 30]


def _three_boxes():
    vs, fs, cc = [], [], []
    for i, x in enumerate([0.0, 1.5, 10.0]):  # gaps 0.5 then 7.5
        v, f = box((x, 0, 0), (x + 1, 1, 1))
        vs.append(v)
        fs.append(f + 8 * i)
        cc.append(np.full(12, i))
    return np.concatenate(vs), np.concatenate(fs), np.concatenate(cc)


def test_component_distances_closest_points():
    v, f, cc = _three_boxes()
    pts, pcc = mrf.sample_components(v, f, cc, 400, rng=0, n_total=0)
    assert pts.shape == (1200, 3) and np.bincount(pcc).tolist() == [400, 400, 400]
    pairs, d = mrf.component_distances(pts, pcc, 3, 2)
    got = {(int(a), int(b)): float(x) for (a, b), x in zip(pairs, d)}
    assert sorted(got) == [(0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)]
    # closest points on dense samples: within 0.1 of the true gaps
    assert abs(got[(0, 1)] - 0.5) < 0.1 and abs(got[(1, 2)] - 7.5) < 0.1 and abs(got[(0, 2)] - 9.0) < 0.1
    e, dist, K = mrf.component_graph(v, f, cc, k_max=30, k_fraction=0.01, n_samples=50, rng=0)
    assert K == 1 and e.tolist() == [[0, 1], [1, 2]]


def test_sample_counts_follow_area():
    v, f, cc = _three_boxes()
    _, pcc = mrf.sample_components(v, f, cc, 4, rng=0, n_total=300)
    assert np.bincount(pcc).tolist() == [100, 100, 100]
    _, pcc = mrf.sample_components(v, f, cc, 150, rng=0, n_total=300)
    assert np.bincount(pcc).tolist() == [150, 150, 150]


def test_adjacent_components_grid():
    pts = np.array([[0.0, 0, 0], [0.05, 0, 0], [0.5, 0, 0], [0.58, 0, 0], [3.0, 0, 0]])
    pcc = np.array([0, 1, 1, 2, 3])
    # h = 0.1: 0-1 (0.05 apart) and 1-2 (0.08 apart) adjacent, 3 alone
    assert mrf.adjacent_components(pts, pcc, 0.1).tolist() == [[0, 1], [1, 2]]
    assert mrf.adjacent_components(pts, pcc, 0.01).tolist() == []
    v, f, cc = _three_boxes()
    e, d, K, adj = mrf.component_graph(v, f, cc, rng=0, adjacency_distance=0.6)
    assert adj.tolist() == [[0, 1]]


def test_face_graph_weights_naive_reference():
    v, f = box()
    from partminer.scene import Mesh

    m = Mesh(v, f)
    c, n = m.face_centroids, m.face_normals
    e, w = mrf.face_graph(c, n, m.face_adjacency, k_max=3, k_fraction=1.0)
    d1 = np.sort(np.linalg.norm(c[:, None] - c[None], axis=2) + np.eye(12) * 1e9, axis=1)[:, 0]
    d_r = d1.mean()
    adj = {tuple(sorted(p)) for p in m.face_adjacency.tolist()}
    # K = 3: every face to its 3 nearest centroids (either direction) plus shared edges
    D = np.linalg.norm(c[:, None] - c[None], axis=2)
    exp_edges = set(adj)
    for i in range(12):
        for j in np.argsort(D[i], kind="stable")[:4]:
            if j != i:
                exp_edges.add(tuple(sorted((i, int(j)))))
    assert {tuple(x) for x in e.tolist()} >= adj
    for (a, b), wi in zip(e.tolist(), w):
        phi = np.arccos(np.clip(n[a] @ n[b], -1, 1))
        lt = 10.0 if (a, b) in adj else 1.0
        exp = lt * np.exp(-5 * 2 * phi / np.pi - D[a, b] ** 2 / (2 * (2.5 * d_r) ** 2))
        assert wi == pytest.approx(exp, rel=1e-9)
    assert len(e) <= len(exp_edges) + 12


def test_component_distances_naive_reference():
    rng = np.random.default_rng(3)
    n_cc = 12
    pcc = np.sort(np.r_[np.arange(n_cc), rng.integers(0, n_cc, 40)])  # uneven sample counts
    pts = rng.normal(size=(len(pcc), 3)) * 0.3 + rng.normal(size=(n_cc, 3))[pcc] * 3
    pairs, d = mrf.component_distances(pts, pcc, n_cc, 3, candidates=n_cc - 1)
    # naive: closest sample pair of every component pair, then the 3 nearest per component
    D = np.full((n_cc, n_cc), np.inf)
    for a in range(n_cc):
        for b in range(n_cc):
            if a != b:
                D[a, b] = min(np.linalg.norm(p - q) for p in pts[pcc == a] for q in pts[pcc == b])
    exp_pairs = [(a, int(b)) for a in range(n_cc) for b in np.argsort(D[a], kind="stable")[:3]]
    assert [tuple(p) for p in pairs.tolist()] == exp_pairs
    np.testing.assert_allclose(d, [D[a, b] for a, b in exp_pairs], rtol=1e-12)
