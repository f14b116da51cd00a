"""Labels nested in themselves (analysis/nesting.py): the split into an outer label."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from partminer.analysis.em import PartAnalyzer
from partminer.analysis.hierarchy import CanonicalHierarchy
from partminer.analysis.nesting import (
    apply_nesting,
    label_tags,
    nest_hierarchy,
    nested_nodes,
    nested_share,
    nested_share_naive,
    node_labels,
    outer_labels,
    split_names,
)
from partminer.errors import ConvergenceWarning

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _analysis_toy import PrototypeRepository, fit_toy, random_labeled_forest

# two shapes: 0 root; 1 seat group (label 1) holding 2 seat surface (label 1) and 3 frame (2);
# 4 leg (3) under the root. Shape 2 has its seat as one node (5 root, 6 seat, 7 leg).
PARENT = np.array([-1, 0, 1, 1, 0, -1, 5, 5])
LABEL = np.array([0, 1, 1, 2, 3, 0, 1, 3])
SHAPE = np.array([0, 0, 0, 0, 0, 1, 1, 1])


def test_nested_nodes_by_hand():
    np.testing.assert_array_equal(nested_nodes(LABEL, PARENT), [0, 1, 0, 0, 0, 0, 0, 0])
    # a child left out (-1, a fragment) does not count; nor does a root holding label 0
    lab = LABEL.copy()
    lab[2] = -1
    assert not nested_nodes(lab, PARENT).any()
    assert not nested_nodes(np.zeros(3, int), np.array([-1, 0, 0])).any()


def test_nested_share_and_outer_labels_by_hand():
    nested, having = nested_share(LABEL, PARENT, SHAPE, 4)
    np.testing.assert_array_equal(nested, [0, 1, 0, 0])
    np.testing.assert_array_equal(having, [0, 2, 1, 2])
    # label 1 is nested in 1 of its 2 shapes: split at share 0.5, not above
    np.testing.assert_array_equal(outer_labels(LABEL, PARENT, SHAPE, 4, 0.5, 1), [-1, 4, -1, -1])
    np.testing.assert_array_equal(outer_labels(LABEL, PARENT, SHAPE, 4, 0.51, 1), [-1] * 4)
    # and in fewer shapes than min_shapes: not split
    np.testing.assert_array_equal(outer_labels(LABEL, PARENT, SHAPE, 4, 0.5, 2), [-1] * 4)


def test_apply_nesting_and_names_by_hand():
    outer = np.array([-1, 4, -1, -1])
    np.testing.assert_array_equal(apply_nesting(LABEL, PARENT, outer), [0, 4, 1, 2, 3, 0, 1, 3])
    np.testing.assert_array_equal(apply_nesting(LABEL, PARENT, [-1] * 4), LABEL)
    names = ["root", "seat", "cluster_1", "leg"]
    assert split_names(names, outer) == names + ["seat_group"]
    assert split_names(names, outer, ["seat", "leg"]) == [
        "root", "seat_part", "cluster_1", "leg", "seat"]
    assert split_names(names, [-1, -1, 4, -1], ["seat"]) == names + ["cluster_1_group"]
    assert split_names(["root", "seat", "seat_part"], [-1, 3, -1], ["seat"]) == [
        "root", "seat_part_2", "seat_part", "seat"]


def test_node_labels_with_fragments_and_label_tags_by_hand():
    # clusters: 0 -> label 1 (seat), 1 -> label 2, 2 -> label 3; roots -1
    cluster = np.array([-1, 0, 0, 1, 2, -1, 0, 2])
    c2l = np.array([1, 2, 3])
    outer = np.array([-1, 4, -1, -1])
    np.testing.assert_array_equal(node_labels(cluster, PARENT, c2l), LABEL)
    np.testing.assert_array_equal(node_labels(cluster, PARENT, c2l, outer), [0, 4, 1, 2, 3, 0, 1, 3])
    # node 2 a fragment: it keeps its label and no longer makes node 1 nested
    frag = np.zeros(8, bool)
    frag[2] = True
    np.testing.assert_array_equal(node_labels(cluster, PARENT, c2l, outer, frag), LABEL)
    assert label_tags(["root", "seat", "x", "leg", "seat_group"], ["seat", "leg"], outer) == [
        None, "seat", None, "leg", "seat"]
    assert label_tags(["root", "seat_part", "x", "leg", "seat"], ["seat", "leg"], outer) == [
        None, "seat", None, "leg", "seat"]
    assert label_tags(["root", "seat", "x", "leg"], ["seat", "leg"]) == [None, "seat", None, "leg"]


@pytest.mark.parametrize("seed", range(5))
def test_nested_share_equals_loop(seed):
    lab, par, si = random_labeled_forest(np.random.default_rng(seed))
    got = nested_share(lab, par, si, 4)
    want = nested_share_naive(lab, par, si, 4)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


def test_nest_hierarchy_puts_the_outer_label_above_its_parts():
    # 30 shapes with a seat group (seat surface + frame), 10 with a plain seat (enough
    # shapes against the prior of the conditional tree)
    grouped, plain = np.array([-1, 0, 1, 1, 0]), np.array([-1, 0, 0])
    par = np.concatenate([np.where(grouped >= 0, grouped + 5 * s, -1) for s in range(30)]
                         + [np.where(plain >= 0, plain + 150 + 3 * s, -1) for s in range(10)])
    lab = np.array([0, 1, 1, 2, 3] * 30 + [0, 1, 3] * 10)
    si = np.repeat(np.arange(40), [5] * 30 + [3] * 10)
    flat = CanonicalHierarchy(["root", "seat", "cluster_1", "leg"], [-1, 0, 0, 0])
    h, outer = nest_hierarchy(flat, lab, par, si, share=0.25, min_shapes=3)
    np.testing.assert_array_equal(outer, [-1, 4, -1, -1])
    assert h.labels == ["root", "seat", "cluster_1", "leg", "seat_group"]
    assert {h.labels[i]: h.labels[p] for i, p in enumerate(h.parent) if i} == {
        "seat": "seat_group", "cluster_1": "seat_group", "leg": "root", "seat_group": "root"}
    np.testing.assert_array_equal(h.cluster, [-1, 0, 1, 2, -1])
    # with the tags: the outer label, the whole seat, takes the tag's name
    h3, _ = nest_hierarchy(flat, lab, par, si, share=0.25, min_shapes=3, tag_names=["seat"])
    assert h3.labels == ["root", "seat_part", "cluster_1", "leg", "seat"]
    np.testing.assert_array_equal(h3.parent, h.parent)
    # nothing to split: the hierarchy comes back unchanged
    h2, outer2 = nest_hierarchy(flat, lab, par, si, share=0.9, min_shapes=3)
    assert h2 is flat and (outer2 < 0).all()


def _seat_repository(n_shapes=24, seed=0):
    """Every shape: a seat group (tagged `seat`) holding a seat surface of nearly the same
    geometry (also tagged `seat`) and an untagged frame; four legs (tagged `leg`) under the
    root."""
    b = PrototypeRepository(("root", "seat", "frame", "leg"), seed=seed, proto_seed=50)
    for s in range(n_shapes):
        r = b.add(s, "root", -1, -1)
        g = b.add(s, "seat_group", r, 0, proto="seat")
        b.add(s, "seat", g, 0 if s % 2 else -1)
        b.add(s, "frame", g, -1)
        for _ in range(4):
            b.add(s, "leg", r, 1 if s % 3 else -1)
    return b.arrays()


def _fit(nest_share, data):
    return fit_toy(data, ["seat", "leg"], nest_share=nest_share)


@pytest.fixture(scope="module")
def seat_data():
    return _seat_repository()


def test_analyzer_splits_the_seat_group_and_predicts_it(seat_data, tmp_path):
    kind = seat_data[4]
    plain = _fit(None, seat_data)
    names = np.array(plain.hierarchy_.labels)
    # without the split the seat group and its surface share one label
    assert (names[plain.labels_[kind == "seat_group"]] == "seat").all()
    assert (names[plain.labels_[kind == "seat"]] == "seat").all()

    a = _fit(0.25, seat_data)
    h = a.hierarchy_
    frame = [n for n in h.labels if n.startswith("cluster_")]
    assert len(frame) == 1
    # the outer label, the whole seat, takes the tag's name; the surfaces become `seat_part`
    assert {h.labels[i]: h.labels[p] for i, p in enumerate(h.parent) if i} == {
        "seat_part": "seat", frame[0]: "seat", "leg": "root", "seat": "root"}
    names = np.array(h.labels)
    expect = {"root": "root", "seat_group": "seat", "seat": "seat_part", "frame": frame[0],
              "leg": "leg"}
    assert [names[x] for x in a.labels_] == [expect[k] for k in kind]
    # both labels of the pair stand for the tag `seat`
    assert dict(zip(h.labels, a.label_tags())) == {
        "root": None, "seat": "seat", "seat_part": "seat", frame[0]: None, "leg": "leg"}
    # new shapes: the same rule; and it travels with the saved model
    f2, s2, p2, _, k2 = _seat_repository(3, seed=5)
    pred = a.predict(f2, s2, p2)
    assert [names[x] for x in pred] == [expect[k] for k in k2]
    a.save(tmp_path / "m")
    b = PartAnalyzer.load(tmp_path / "m")
    np.testing.assert_array_equal(b.nest_outer_, a.nest_outer_)
    np.testing.assert_array_equal(b.predict(f2, s2, p2), pred)


def test_nest_share_has_no_effect_with_the_paper_tree(seat_data):
    feats, si, par, tg, _ = seat_data
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        a = PartAnalyzer(n_clusters=3, n_epochs=2, n_pairs=2000, random_state=0,
                         nest_share=0.25, hierarchy_rule="paper").fit(feats, si, par, tg, ["seat", "leg"])
    assert a.nest_outer_ is None and "seat_part" not in a.hierarchy_.labels


def test_bad_nest_share():
    feats, si, par, tg, _ = _seat_repository(2)
    for v in (-0.1, 1.5, "half"):
        with pytest.raises(Exception, match="nest_share"):
            PartAnalyzer(nest_share=v).fit(feats, si, par, tg, ["seat", "leg"])
