"""Containers and geometry kernels, with exact values and naive references."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from partminer import geometry
from partminer.errors import ValidationError
from partminer.scene import Mesh, SceneGraph

from .conftest import box


def test_box_areas_normals():
    v, f = box((0, 0, 0), (1, 2, 3))
    m = Mesh(v, f)
    assert m.area == pytest.approx(2 * (1 * 2 + 2 * 3 + 1 * 3))
    # outward normals: the centroid of each face + normal moves away from the box centre
    c = m.face_centroids + 0.1 * m.face_normals
    assert np.all(np.linalg.norm(c - [0.5, 1, 1.5], axis=1) > np.linalg.norm(m.face_centroids - [0.5, 1, 1.5], axis=1))


def test_connected_components_after_welding():
    v1, f1 = box()
    v2, f2 = box((2, 0, 0), (3, 1, 1))
    # split box 1 into an unwelded soup: every face with its own three vertices
    soup_v = v1[f1].reshape(-1, 3) + 1e-9  # coincident up to a tiny error
    soup_f = np.arange(len(soup_v)).reshape(-1, 3)
    v = np.concatenate([soup_v, v2])
    f = np.concatenate([soup_f, f2 + len(soup_v)])
    cc = Mesh(v, f).face_cc
    assert cc.tolist() == [0] * 12 + [1] * 12


def _naive_edge_adjacency(v, f):
    pairs = set()
    for a, b in itertools.combinations(range(len(f)), 2):
        if len(set(f[a]) & set(f[b])) >= 2:
            pairs.add((a, b))
    return sorted(pairs)


def test_edge_adjacency_matches_naive():
    v, f = box()
    got = geometry.edge_adjacency(v, f).tolist()
    assert got == [list(p) for p in _naive_edge_adjacency(v, f)]
    assert len(got) == 18  # a closed triangulated box: 18 edges, each shared by 2 faces


def test_drop_bad_faces():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 2, 2]], float)
    f = np.array([[0, 1, 2], [2, 0, 1], [0, 0, 1], [0, 1, 3], [1, 2, 0]])
    keep, counts = geometry.drop_bad_faces(f, v)
    assert keep.tolist() == [0, 3]
    assert counts == {"degenerate": 1, "duplicate": 2}


def test_normalization_matrix():
    v, _ = box((1, 1, 1), (3, 5, 5))
    t = geometry.normalization_matrix(v)
    w = geometry.apply_transform(v, t)
    assert geometry.bbox_diagonal(w) == pytest.approx(1.0)
    np.testing.assert_allclose(w.min(0) + w.max(0), 0, atol=1e-12)


def test_scenegraph_structure(toy_car):
    g = toy_car.graph
    assert g.depth.tolist() == [0, 1, 2, 1, 1, 1, 1]
    assert g.children(0).tolist() == [1, 3, 4, 5, 6]
    assert g.leaves().tolist() == [2, 3, 4, 5, 6]
    assert g.face_count.tolist() == [72, 24, 12, 12, 12, 12, 12]
    assert g.faces_of(1).tolist() == list(range(24))
    assert g.ancestors(2) == [1, 0]
    toy_car.validate()


def test_from_parents_reorders():
    parent = [2, 2, -1, 0]  # root is node 2
    g, order = SceneGraph.from_parents(parent, ["a", "b", "r", "c"], [3, 1, 0])
    assert order.tolist() == [2, 0, 1, 3]
    assert g.parent.tolist() == [-1, 0, 0, 1]
    assert list(g.name) == ["r", "a", "b", "c"]
    assert g.face_node.tolist() == [3, 2, 1]


def test_validate_reports_what_it_found():
    g = SceneGraph([-1] + [0] * 30, [None] * 31, [40] * 12 + [0] * 3)
    with pytest.raises(ValidationError, match="face_node has 12 faces pointing at node 40, but the graph has 31 nodes"):
        g.validate()
    with pytest.raises(ValidationError, match="cycle"):
        SceneGraph.from_parents([-1, 2, 1], [None] * 3, [])
    with pytest.raises(ValidationError, match="exactly one root"):
        SceneGraph([-1, -1], ["a", "b"], [0]).validate()
    m = Mesh([[0, 0, 0], [np.nan, 0, 0], [0, 1, 0]], [[0, 1, 5]])
    probs = m.validate(raise_=False)
    assert any("NaN" in p for p in probs) and any("out of range" in p for p in probs)


def test_subtree_sum_matches_naive(toy_car):
    g = toy_car.graph
    vals = np.arange(g.n_nodes, dtype=float) + 1
    naive = [sum(vals[j] for j in range(g.n_nodes) if i in g.ancestors(j, include_self=True)) for i in range(g.n_nodes)]
    assert g.subtree_sum(vals).tolist() == naive


def test_scatter_add_and_count_pairs_match_add_at():
    from partminer.geometry import count_pairs, scatter_add

    rng = np.random.default_rng(3)
    idx = rng.integers(0, 7, 200)
    v2 = rng.normal(size=(200, 4))
    ref = np.zeros((9, 4))
    np.add.at(ref, idx, v2)
    np.testing.assert_allclose(scatter_add(idx, v2, 9), ref, atol=1e-12)
    v1 = rng.normal(size=200)
    ref1 = np.zeros(9)
    np.add.at(ref1, idx, v1)
    np.testing.assert_allclose(scatter_add(idx, v1, 9), ref1, atol=1e-12)
    vi = rng.integers(-5, 5, (200, 3))
    refi = np.zeros((9, 3), np.int64)
    np.add.at(refi, idx, vi)
    got = scatter_add(idx, vi, 9)
    assert got.dtype == np.int64 and (got == refi).all()
    b = rng.integers(0, 5, 200)
    refc = np.zeros((7, 5), np.int64)
    np.add.at(refc, (idx, b), 1)
    assert (count_pairs(idx, b, 7, 5) == refc).all()
    w = rng.random(200)
    refw = np.zeros((7, 5))
    np.add.at(refw, (idx, b), w)
    np.testing.assert_allclose(count_pairs(idx, b, 7, 5, weights=w), refw, atol=1e-12)
    assert scatter_add(np.zeros(0, int), np.zeros((0, 2)), 3).shape == (3, 2)
