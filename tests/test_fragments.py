"""Exploded parts (``PartAnalyzer(fragments="inherit")``): which nodes are fragments, the
labels they may take, their probabilities against a loop, and a toy repository with exploded
hubs labeled exactly."""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from partminer.analysis.em import PartAnalyzer
from partminer.analysis.fragments import (
    FRAGMENT_MIN_OVERLAP, candidate_clusters, fragment_nodes, fragment_proba, fragment_proba_naive,
    voxel_overlap,
)
from partminer.analysis.hierarchy import CanonicalHierarchy
from partminer.errors import ConfigError, ConvergenceWarning

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _analysis_toy import DIMS, TOY_TAGS, toy_repository


def _forest():
    # shape 0: 0 > {1 > {3 x 4 leaves: 4..7}, 2 > {8 > {9, 10}, 11, 12}}
    # shape 1: 13 > {14..18} (a flat export: five leaves under the root)
    parent = [-1, 0, 0, 1, 1, 1, 1, 1, 2, 8, 8, 2, 2, -1, 13, 13, 13, 13, 13]
    return np.array(parent)


def test_fragment_nodes_exact():
    par = _forest()
    # node 1 has five leaf children (3..7); node 2 has an inner child (8); 8 has two leaves;
    # the root 13 has five leaves, but a root's children are parts, never fragments
    assert np.flatnonzero(fragment_nodes(par, 5)).tolist() == [3, 4, 5, 6, 7]
    assert np.flatnonzero(fragment_nodes(par, 2)).tolist() == [3, 4, 5, 6, 7, 9, 10]
    assert not fragment_nodes(par, 6).any()


def _voxel_overlap_naive(parent, area):
    out = []
    for j in range(len(parent)):
        kids = [k for k in range(len(parent)) if parent[k] == j]
        out.append(sum(area[k] for k in kids) / area[j] if kids and area[j] > 0 else np.nan)
    return np.array(out)


def test_voxel_overlap_against_a_loop():
    par = _forest()
    rng = np.random.default_rng(3)
    area = rng.uniform(0.01, 0.2, len(par))
    area[2] = 0.0  # a node that occupies no voxel: nan
    got = voxel_overlap(par, area[:, None])
    np.testing.assert_allclose(got, _voxel_overlap_naive(par, area), equal_nan=True)
    assert np.isnan(got[[2, 3, 9]]).all()  # no voxel; leaves
    # node 8: children 9, 10
    assert got[8] == pytest.approx((area[9] + area[10]) / area[8])


def test_fragment_nodes_keep_a_group_of_side_by_side_parts():
    """Node 1's five leaves overlap 1.25 times its voxels (a group of parts, e.g. a bus body's
    shell, windows and doors): at the default 1.5, and at 1.35, they are no fragments; at 1.2
    they are. A container without voxels (area 0) is decided by the count alone."""
    par = _forest()
    area = np.full(len(par), 0.1)
    area[1] = 0.4  # five children of 0.1: 0.5 / 0.4 = 1.25
    assert FRAGMENT_MIN_OVERLAP == 1.5
    assert np.flatnonzero(fragment_nodes(par, 5)).tolist() == [3, 4, 5, 6, 7]
    assert not fragment_nodes(par, 5, area=area, min_overlap=1.35).any()
    assert np.flatnonzero(fragment_nodes(par, 5, area=area, min_overlap=1.2)).tolist() == [3, 4, 5, 6, 7]
    assert np.flatnonzero(fragment_nodes(par, 5, area=area)).tolist() == [3, 4, 5, 6, 7]  # no threshold
    # node 8 (two leaves of 0.1 over 0.1: overlap 2) stays a container at min_children 2
    assert np.flatnonzero(fragment_nodes(par, 2, area=area, min_overlap=1.35)).tolist() == [9, 10]
    area[1] = 0.0
    assert np.flatnonzero(fragment_nodes(par, 5, area=area, min_overlap=1.35)).tolist() == [3, 4, 5, 6, 7]
    # 0.5 / 0.35 = 1.43: fragments under session 19's 1.35, a group under the default 1.5
    area[1] = 0.35
    assert np.flatnonzero(fragment_nodes(par, 5, area=area, min_overlap=1.35)).tolist() == [3, 4, 5, 6, 7]
    assert not fragment_nodes(par, 5, area=area, min_overlap=FRAGMENT_MIN_OVERLAP).any()
    # the analyzer reads the area from the part features, and only with its threshold set
    area[1] = 0.4
    feats = {"area": area[:, None]}
    assert not PartAnalyzer(fragment_min_children=5)._fragments(par, feats).any()
    exploded = PartAnalyzer(fragment_min_children=5, fragment_min_overlap=None)._fragments(par, feats)
    assert np.flatnonzero(exploded).tolist() == [3, 4, 5, 6, 7]
    # no features: the count decides
    assert np.flatnonzero(PartAnalyzer(fragment_min_children=5)._fragments(par)).tolist() == [3, 4, 5, 6, 7]
    for bad in (0.5, -1, "1.3", True, float("nan")):
        with pytest.raises(ConfigError, match="fragment_min_overlap"):
            PartAnalyzer(fragment_min_overlap=bad)._check_params()


def test_fragment_nodes_of_a_soup_under_the_root():
    # shape 2: 19 > {20 > {21, 22}, 23, 24, 25}: the root holds three leaves and a group
    par = np.concatenate([_forest(), [-1, 19, 20, 20, 19, 19, 19]])
    assert np.flatnonzero(fragment_nodes(par, 5)).tolist() == [3, 4, 5, 6, 7]
    # a root with five leaf children (shape 1) or three (shape 2) holds a soup at 5 / 3
    assert np.flatnonzero(fragment_nodes(par, 5, root_min_children=5)).tolist() == [
        3, 4, 5, 6, 7, 14, 15, 16, 17, 18]
    assert np.flatnonzero(fragment_nodes(par, 5, root_min_children=3)).tolist() == [
        3, 4, 5, 6, 7, 14, 15, 16, 17, 18, 23, 24, 25]
    assert np.flatnonzero(fragment_nodes(par, 5, root_min_children=6)).tolist() == [3, 4, 5, 6, 7]


def _hierarchy():
    # root > {body > {door, window}, wheel > {tire}}
    return CanonicalHierarchy(["root", "body", "door", "window", "wheel", "tire"],
                              [-1, 0, 1, 1, 0, 4])


def test_candidate_clusters_are_the_label_and_its_children():
    h = _hierarchy()
    c2l = np.array([1, 2, 3, 4, 5, 2, -1])  # clusters 1 and 5 are both "door"; 6 pruned
    cand = candidate_clusters(c2l, h)
    assert cand.shape == (6, 7)
    assert np.flatnonzero(cand[1]).tolist() == [0, 1, 2, 5]   # body: body, door x2, window
    assert np.flatnonzero(cand[2]).tolist() == [1, 5]         # door: itself (a leaf label)
    assert np.flatnonzero(cand[4]).tolist() == [3, 4]         # wheel: wheel, tire
    assert np.flatnonzero(cand[5]).tolist() == [4]
    assert not cand[:, 6].any()


def test_fragment_proba_equals_loop():
    h = _hierarchy()
    c2l = np.array([1, 2, 3, 4, 5, 2, -1])
    rng = np.random.default_rng(0)
    dist = rng.uniform(0, 40, (12, 7))
    cont = rng.integers(0, 7, 12)
    cont[:3] = [0, 3, 6]  # body, wheel, a pruned cluster
    fast = fragment_proba(dist, cont, c2l, h, 0.1)
    slow = fragment_proba_naive(dist, cont, c2l, h, 0.1)
    np.testing.assert_allclose(fast, slow, atol=1e-12)
    np.testing.assert_allclose(fast.sum(1), 1.0)
    # a fragment of a wheel is a wheel or a tire, never a door
    assert set(np.flatnonzero(fast[1] > 0)) == {3, 4}
    # a container in a pruned cluster: any labeled cluster, never the pruned one
    assert fast[2, 6] == 0 and (fast[2, :6] > 0).all()
    # a soup under the root (container -1): the same
    cont[3] = -1
    fast = fragment_proba(dist, cont, c2l, h, 0.1)
    np.testing.assert_allclose(fast, fragment_proba_naive(dist, cont, c2l, h, 0.1), atol=1e-12)
    assert fast[3, 6] == 0 and (fast[3, :6] > 0).all()


def _exploded_toy(n_shapes=40, seed=0, n_frag=8):
    """The toy repository with every other shape's hubs exploded into ``n_frag`` leaf
    fragments (hub geometry, more noise, never tagged)."""
    feats, si, par, tg, typ = toy_repository(n_shapes, seed=seed)
    rng = np.random.default_rng(seed + 100)
    rows = {g: [v] for g, v in feats.items()}
    si_l, par_l, tg_l, typ_l = [si], [par], [tg], [typ]
    n = len(si)
    for h in np.flatnonzero((typ == 4) & (si % 2 == 0)):
        for _ in range(n_frag):
            for g in DIMS:
                rows[g].append((feats[g][h] + rng.normal(0, 0.1, DIMS[g])).astype(np.float32)[None])
            si_l.append([si[h]])
            par_l.append([h])
            tg_l.append([-1])
            typ_l.append([4])
            n += 1
    feats = {g: np.concatenate(v) for g, v in rows.items()}
    si, par, tg, typ = (np.concatenate(a) for a in (si_l, par_l, tg_l, typ_l))
    order = np.argsort(si, kind="stable")  # keep each shape's nodes together
    pos = np.empty_like(order)
    pos[order] = np.arange(len(order))
    par = np.where(par >= 0, pos[np.maximum(par, 0)], -1)[order]
    return {g: v[order] for g, v in feats.items()}, si[order], par, tg[order], typ[order]


def test_exploded_toy_fragments_take_their_container_label():
    feats, si, par, tg, typ = _exploded_toy()
    frag = fragment_nodes(par)
    assert frag.sum() == 20 * 4 * 8 and (typ[frag] == 4).all()
    a = PartAnalyzer(n_clusters=4, random_state=0, n_epochs=20, n_pairs=4000, m_steps=3,
                     fragments="inherit")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        a.fit(feats, si, par, tg, TOY_TAGS)
    assert a.n_fragments_ == int(frag.sum())
    names = a.hierarchy_.labels
    spoiler = [n for n in names if n.startswith("cluster_")]
    assert len(spoiler) == 1
    parent_name = {names[i]: names[a.hierarchy_.parent[i]] for i in range(1, len(names))}
    assert parent_name == {"body": "root", "wheel": "root", "hub": "wheel", spoiler[0]: "body"}
    expect = {0: "root", 1: "body", 2: spoiler[0], 3: "wheel", 4: "hub"}
    got = np.array(names)[a.labels_]
    assert all(got[i] == expect[t] for i, t in enumerate(typ))
    assert a.proba_.shape == (len(si), 4)
    np.testing.assert_allclose(a.proba_[par >= 0].sum(1), 1.0)
    # prediction on new data labels fragments the same way
    f2, s2, p2, _, ty2 = _exploded_toy(6, seed=5)
    pred = np.array(names)[a.predict(f2, s2, p2)]
    assert all(pred[i] == expect[t] for i, t in enumerate(ty2))


def _soup_toy(n_shapes=40, seed=0, n_patches=100):
    """The toy repository with, in every fifth shape, ``n_patches`` leaf patches under the
    root: noisy copies of that shape's body (even patches) and of a wheel (odd ones)."""
    feats, si, par, tg, typ = toy_repository(n_shapes, seed=seed)
    rng = np.random.default_rng(seed + 200)
    rows = {g: [v] for g, v in feats.items()}
    si_l, par_l, tg_l, typ_l = [si], [par], [tg], [typ]
    for s in range(0, n_shapes, 5):
        root = int(np.flatnonzero((si == s) & (par < 0))[0])
        src = {1: int(np.flatnonzero((si == s) & (typ == 1))[0]),
               3: int(np.flatnonzero((si == s) & (typ == 3))[0])}
        for k in range(n_patches):
            t = 1 if k % 2 == 0 else 3
            for g in DIMS:
                rows[g].append((feats[g][src[t]] + rng.normal(0, 0.05, DIMS[g])).astype(np.float32)[None])
            si_l.append([s])
            par_l.append([root])
            tg_l.append([-1])
            typ_l.append([t])
    feats = {g: np.concatenate(v) for g, v in rows.items()}
    si, par, tg, typ = (np.concatenate(a) for a in (si_l, par_l, tg_l, typ_l))
    order = np.argsort(si, kind="stable")
    pos = np.empty_like(order)
    pos[order] = np.arange(len(order))
    par = np.where(par >= 0, pos[np.maximum(par, 0)], -1)[order]
    return {g: v[order] for g, v in feats.items()}, si[order], par, tg[order], typ[order]


def test_a_soup_under_the_root_left_out_of_the_em_takes_the_nearest_centre(tmp_path):
    feats, si, par, tg, typ = _soup_toy()
    a = PartAnalyzer(n_clusters=4, random_state=0, n_epochs=20, n_pairs=4000, m_steps=3,
                     root_soup="inherit")
    assert a.root_soup_min_children == 100
    frag = a._fragments(par)
    assert frag.sum() == 8 * 100 and (par[frag] >= 0).all()
    assert (par[par[frag]] < 0).all()  # all of them children of a root
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        a.fit(feats, si, par, tg, TOY_TAGS)
    assert a.n_fragments_ == 800
    names = np.array(a.hierarchy_.labels)
    spoiler = [n for n in names if n.startswith("cluster_")]
    assert len(spoiler) == 1
    expect = {0: "root", 1: "body", 2: spoiler[0], 3: "wheel", 4: "hub"}
    got = names[a.labels_]
    assert all(got[i] == expect[t] for i, t in enumerate(typ))
    f2, s2, p2, _, ty2 = _soup_toy(6, seed=5)
    pred = names[a.predict(f2, s2, p2)]
    assert all(pred[i] == expect[t] for i, t in enumerate(ty2))
    # by default the soups are in the EM, and out of the tree's counts only
    assert not PartAnalyzer()._fragments(par).any()
    np.testing.assert_array_equal(PartAnalyzer()._tree_excluded(par), frag)
    assert PartAnalyzer(root_soup="keep")._tree_excluded(par) is None
    # saved and loaded: the same; a model saved before session 13 (no such key) counts the
    # soups in the tree, as it did
    a.save(tmp_path / "m")
    np.testing.assert_array_equal(PartAnalyzer.load(tmp_path / "m").predict(f2, s2, p2),
                                  a.predict(f2, s2, p2))
    doc = json.loads((tmp_path / "m" / "model.json").read_text())
    assert doc["config"]["fragment_min_overlap"] == 1.5
    del doc["config"]["root_soup"], doc["folded_labels"], doc["config"]["fragment_min_overlap"]
    (tmp_path / "m" / "model.json").write_text(json.dumps(doc))
    old = PartAnalyzer.load(tmp_path / "m")
    assert old.root_soup == "keep" and old.folded_labels_ == {}
    # and one saved before session 19 takes its exploded parts by the count alone
    assert old.fragment_min_overlap is None


def test_fragments_parameter_is_checked():
    feats, si, par, tg, _ = toy_repository(4, seed=1)
    with pytest.raises(ConfigError, match="fragments"):
        PartAnalyzer(fragments="drop").fit(feats, si, par, tg, TOY_TAGS)
    with pytest.raises(ConfigError, match="fragment_min_children"):
        PartAnalyzer(fragments="inherit", fragment_min_children=1).fit(feats, si, par, tg, TOY_TAGS)
    with pytest.raises(ConfigError, match="root_soup"):
        PartAnalyzer(root_soup="drop").fit(feats, si, par, tg, TOY_TAGS)
    with pytest.raises(ConfigError, match="root_soup_min_children"):
        PartAnalyzer(root_soup_min_children=1.5).fit(feats, si, par, tg, TOY_TAGS)
