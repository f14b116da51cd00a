"""Group labels of one role (analysis/alike.py): folding two labels of one whole part."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from partminer.analysis.alike import (
    alike_merges,
    alike_merges_naive,
    child_profiles,
    fold_labels,
    merge_alike,
)
from partminer.analysis.em import PartAnalyzer
from partminer.analysis.hierarchy import CanonicalHierarchy

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _analysis_toy import PrototypeRepository, fit_toy, random_labeled_forest

NAMES = ["root", "body", "cluster_1", "knob", "bridge", "neck"]
TAGS_OF = [None, "body", None, "knob", None, None]


def _forest(kinds):
    """One shape per entry of ``kinds``: a group labeled ``kinds[s]`` under the root holding
    a knob (3) and a bridge (4), and a neck (5) under the root. Returns (label, parent,
    shape)."""
    lab, par, si = [], [], []
    for s, k in enumerate(kinds):
        r = len(lab)
        lab += [0, k, 3, 4, 5]
        par += [-1, r, r + 1, r + 1, r]
        si += [s] * 5
    return np.array(lab), np.array(par), np.array(si)


def test_child_profiles_by_hand():
    lab, par, _ = _forest([1, 2])
    P, children, nodes = child_profiles(lab, par, 6)
    np.testing.assert_array_equal(children, [4, 2, 2, 0, 0, 0])
    np.testing.assert_array_equal(nodes, [2, 1, 1, 2, 2, 2])
    np.testing.assert_allclose(P[0], [0, 0.25, 0.25, 0, 0, 0.5])
    np.testing.assert_allclose(P[1], [0, 0, 0, 0.5, 0.5, 0])
    np.testing.assert_allclose(P[3], 0)
    # a child left out (-1) counts neither way
    lab2 = lab.copy()
    lab2[2] = -1
    P2, children2, _ = child_profiles(lab2, par, 6)
    np.testing.assert_allclose(P2[1], [0, 0, 0, 0, 1, 0])
    assert children2[1] == 1


def test_two_groups_of_one_role_are_folded_into_the_tagged_one():
    lab, par, si = _forest([1, 1, 1, 2, 2, 2])
    into = alike_merges(lab, par, si, NAMES, TAGS_OF)
    np.testing.assert_array_equal(into, [0, 1, 1, 3, 4, 5])
    # below three shapes a label is not a group label yet
    lab2, par2, si2 = _forest([1, 1, 1, 2, 2])
    np.testing.assert_array_equal(alike_merges(lab2, par2, si2, NAMES, TAGS_OF), np.arange(6))
    # with no tag on either, the one with more nodes survives
    lab3, par3, si3 = _forest([1, 1, 1, 2, 2, 2, 2])
    np.testing.assert_array_equal(alike_merges(lab3, par3, si3, NAMES, [None] * 6),
                                  [0, 2, 2, 3, 4, 5])


def test_groups_that_share_shapes_or_stand_for_two_tags_stay_apart():
    lab, par, si = _forest([1, 1, 1, 2, 2, 2])
    # one shape with both groups: 1 of 3 shapes > 5%
    lab = np.concatenate([lab, [0, 1, 3, 4, 2, 3, 4]])
    si = np.concatenate([si, [6] * 7])
    r = len(par)
    par = np.concatenate([par, [-1, r, r + 1, r + 1, r, r + 4, r + 4]])
    np.testing.assert_array_equal(alike_merges(lab, par, si, NAMES, TAGS_OF), np.arange(6))
    np.testing.assert_array_equal(alike_merges(lab, par, si, NAMES, TAGS_OF, cooccur=0.34),
                                  [0, 1, 1, 3, 4, 5])
    lab, par, si = _forest([1, 1, 1, 2, 2, 2])
    np.testing.assert_array_equal(
        alike_merges(lab, par, si, NAMES, [None, "body", "neck", "knob", None, None]), np.arange(6))
    # other children: knob + bridge against two knobs overlap 0.5, just at the threshold
    lab2 = lab.copy()
    lab2[(np.arange(len(lab)) % 5 == 3) & (lab[par] == 2)] = 3
    assert alike_merges(lab2, par, si, NAMES, TAGS_OF)[2] == 1
    np.testing.assert_array_equal(alike_merges(lab2, par, si, NAMES, TAGS_OF, overlap=0.6),
                                  np.arange(6))


def test_a_split_label_is_not_folded_away():
    lab, par, si = _forest([1, 1, 1, 2, 2, 2])
    # label 2 has an outer label (6, beyond the labels here): the tagged 1 survives only
    # when it is not the split one; both split: nothing is folded
    np.testing.assert_array_equal(
        alike_merges(lab, par, si, NAMES, TAGS_OF, outer=[-1, -1, 6, -1, -1]), [0, 2, 2, 3, 4, 5])
    np.testing.assert_array_equal(
        alike_merges(lab, par, si, NAMES, TAGS_OF, outer=[-1, 6, 7]), np.arange(6))


@pytest.mark.parametrize("seed", range(8))
def test_alike_merges_equals_loop(seed):
    rng = np.random.default_rng(seed)
    lab, par, si = random_labeled_forest(rng, 12, 6, (3, 14))
    names = ["root", "a", "b", "c", "d", "e"]
    tags_of = [None, "a", None, None, "d", None]
    outer = [-1, -1, -1, 6, -1, -1] if seed % 2 else None
    for ov, co in ((0.3, 0.5), (0.5, 1.0), (0.1, 0.2)):
        got = alike_merges(lab, par, si, names, tags_of, outer, overlap=ov, cooccur=co, min_shapes=2)
        want = alike_merges_naive(lab, par, si, names, tags_of, outer, overlap=ov, cooccur=co,
                                  min_shapes=2)
        np.testing.assert_array_equal(got, want)


def test_fold_labels_by_hand():
    h = CanonicalHierarchy(["root", "a", "b", "c", "a_group"], [-1, 0, 0, 0, 0], [-1, 0, 1, 2, -1])
    # label 4 (the outer label of 1) folded into 3; cluster 1's label 2 folded into 1
    names, cluster, c2l, out, old_to_new = fold_labels(h, [0, 1, 1, 3, 3], [1, 2, 3], [-1, 4, -1, -1])
    assert names == ["root", "a", "c"]
    np.testing.assert_array_equal(cluster, [-1, 0, 2])
    np.testing.assert_array_equal(c2l, [1, 1, 2])
    np.testing.assert_array_equal(out, [-1, 2, -1])
    np.testing.assert_array_equal(old_to_new, [0, 1, 1, 2, 2])


def test_merge_alike_takes_the_tree_again():
    lab, par, si = _forest([1] * 30 + [2] * 30)  # enough shapes against the tree's prior
    # clusters 0..4 -> labels 1..5 (roots: cluster -1)
    cluster = np.where(par >= 0, lab - 1, -1)
    flat = CanonicalHierarchy(NAMES, [-1, 0, 0, 0, 0, 0])
    h, c2l, out, folded = merge_alike(flat, cluster, par, si, np.arange(1, 6), ["body", "knob"])
    assert folded == {"cluster_1": "body"}
    assert h.labels == ["root", "body", "knob", "bridge", "neck"]
    assert {h.labels[i]: h.labels[p] for i, p in enumerate(h.parent) if i} == {
        "body": "root", "knob": "body", "bridge": "body", "neck": "root"}
    np.testing.assert_array_equal(h.cluster, [-1, 0, 2, 3, 4])
    np.testing.assert_array_equal(c2l, [1, 1, 2, 3, 4])
    assert out is None
    # nothing to fold (`cluster_1` now stands for a tag of its own): the inputs come back
    h2, _, o2, f2 = merge_alike(flat, cluster, par, si, np.arange(1, 6), ["body", "cluster_1"])
    assert h2 is flat and f2 == {} and o2 is None


def _body_repository(n_shapes=24, seed=0):
    """Every shape: a body group of one of two very different geometries (``body_a`` in the
    even shapes, ``body_b`` in the odd ones; only some ``body_a`` tagged `body`) holding a
    knob (tagged `knob`) and a bridge; a neck (tagged `neck`) under the root."""
    b = PrototypeRepository(("root", "body_a", "body_b", "knob", "bridge", "neck"), seed=seed,
                            proto_seed=51)
    for s in range(n_shapes):
        r = b.add(s, "root", -1, -1)
        g = b.add(s, "body_b" if s % 2 else "body_a", r, -1 if s % 2 or s % 4 == 2 else 0)
        b.add(s, "knob", g, 1 if s % 3 else -1)
        b.add(s, "bridge", g, -1)
        b.add(s, "neck", r, 2 if s % 2 else -1)
    return b.arrays()


def _fit(alike_overlap, data):
    return fit_toy(data, ["body", "knob", "neck"], n_clusters=5, alike_overlap=alike_overlap)


@pytest.fixture(scope="module")
def body_data():
    return _body_repository()


def test_analyzer_folds_the_two_body_labels_and_predicts_them(body_data, tmp_path):
    kind = body_data[4]
    plain = _fit(None, body_data)
    names = np.array(plain.hierarchy_.labels)
    # without the fold the two kinds of body group have two labels
    a_name, b_name = names[plain.labels_[kind == "body_a"]], names[plain.labels_[kind == "body_b"]]
    assert len(set(a_name)) == 1 and len(set(b_name)) == 1 and a_name[0] != b_name[0]
    assert a_name[0] == "body" and plain.folded_labels_ == {}

    a = _fit(0.5, body_data)
    h = a.hierarchy_
    assert a.folded_labels_ == {b_name[0]: "body"}
    bridge = [n for n in h.labels if n.startswith("cluster_")]
    assert len(bridge) == 1
    assert {h.labels[i]: h.labels[p] for i, p in enumerate(h.parent) if i} == {
        "body": "root", "knob": "body", bridge[0]: "body", "neck": "root"}
    names = np.array(h.labels)
    expect = {"root": "root", "body_a": "body", "body_b": "body", "knob": "knob",
              "bridge": bridge[0], "neck": "neck"}
    assert [names[x] for x in a.labels_] == [expect[k] for k in kind]
    # new shapes get the same labels, also from the saved model
    f2, s2, p2, _, k2 = _body_repository(4, seed=6)
    pred = a.predict(f2, s2, p2)
    assert [names[x] for x in pred] == [expect[k] for k in k2]
    a.save(tmp_path / "m")
    b = PartAnalyzer.load(tmp_path / "m")
    assert b.folded_labels_ == a.folded_labels_ and b.hierarchy_ == h
    np.testing.assert_array_equal(b.predict(f2, s2, p2), pred)


def test_bad_alike_overlap():
    feats, si, par, tg, _ = _body_repository(2)
    for v in (-0.1, 1.5, "half"):
        with pytest.raises(Exception, match="alike_overlap"):
            PartAnalyzer(alike_overlap=v).fit(feats, si, par, tg, ["body", "knob", "neck"])
