"""Look-alike parts told apart by where they sit (analysis/placement.py): the position split."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from partminer.analysis.em import PartAnalyzer
from partminer.analysis.hierarchy import CanonicalHierarchy
from partminer.analysis.placement import (
    apply_position_splits,
    apply_position_splits_naive,
    position_splits,
    split_hierarchy,
    tagged_nodes,
    twin_names,
)
from partminer.errors import ValidationError

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _analysis_toy import PrototypeRepository, fit_toy


def _lights(n_shapes=60, seed=0):
    """Label arrays of ``n_shapes`` cars: per shape a root, a body (label 1), two lights at
    the front (label 2, z = +0.4, x = ±0.2) and two at the back (label 2, z = -0.4), and two
    mirrors (label 3, x = ±0.5). A quarter of the front lights and of the mirrors, on both
    sides alike, carry their label's tag; no back light does."""
    rng = np.random.default_rng(seed)
    par, lab, si, com, tagged, kind = [], [], [], [], [], []

    def add(s, p, v, c, t, k):
        par.append(p)
        lab.append(v)
        si.append(s)
        com.append(np.asarray(c, float) + rng.normal(0, 0.01, 3))
        tagged.append(t)
        kind.append(k)
        return len(par) - 1

    for s in range(n_shapes):
        r = add(s, -1, 0, (0, 0, 0), False, "root")
        b = add(s, r, 1, (0, 0, 0), False, "body")
        for x in (-0.2, 0.2):
            add(s, b, 2, (x, 0.1, 0.4), (s + (x > 0)) % 4 == 0, "headlight")
            add(s, b, 2, (x, 0.1, -0.4), False, "taillight")
        for x in (-0.5, 0.5):
            add(s, b, 3, (x, 0.2, 0.1), (s + (x > 0)) % 4 == 1, "mirror")
    return (np.array(par), np.array(lab), np.array(si), np.array(com), np.array(tagged),
            np.array(kind))


def test_position_splits_by_hand():
    _, lab, si, com, tagged, kind = _lights()
    split, centres, stats = position_splits(lab, com, tagged, si, 4)
    # the lights split: the front keeps the label, the back is the twin; the mirrors, tagged
    # on both sides, stay one label
    np.testing.assert_array_equal(split, [2])
    np.testing.assert_allclose(centres[0, 0], [0, 0.1, 0.4], atol=0.01)
    np.testing.assert_allclose(centres[0, 1], [0, 0.1, -0.4], atol=0.01)
    assert stats == [{"label": 2, "nodes": 240, "twin_nodes": 120, "tagged": 30,
                      "twin_tagged": 0, "p_value": pytest.approx(0.875 ** 120)}]
    new = apply_position_splits(lab, com, split, centres, 4)
    np.testing.assert_array_equal(new, np.where(kind == "taillight", 4, lab))
    # too few shapes, too small a twin group, too many tags there: no split
    assert not len(position_splits(lab, com, tagged, si, 4, min_shapes=61)[0])
    assert not len(position_splits(lab, com, tagged, si, 4, min_share=0.51)[0])
    t2 = tagged | ((kind == "taillight") & (np.arange(len(lab)) % 5 == 0))
    assert not len(position_splits(lab, com, t2, si, 4)[0])
    # so few shapes that no tags at the back could be chance: no split
    small = si < 8
    assert not len(position_splits(np.where(small, lab, -1), com, tagged, si, 4)[0])


def test_position_splits_judge_a_nest_pair_as_one():
    _, lab, si, com, tagged, kind = _lights()
    # the left lights of the first 30 shapes take a label of their own (4), as an outer label
    # of a nest split would: alone it has too few nodes for the test (p = 0.014)
    lab = np.where((lab == 2) & (com[:, 0] < 0) & (si < 30), 4, lab)
    split, _, stats = position_splits(lab, com, tagged, si, 5)
    np.testing.assert_array_equal(split, [2])
    assert stats[0]["nodes"] == 180
    split, centres, stats = position_splits(lab, com, tagged, si, 5, families=[[4, 2]])
    np.testing.assert_array_equal(split, [2, 4])
    np.testing.assert_array_equal(centres[0], centres[1])
    assert [s["label"] for s in stats] == [2, 4] and stats[1]["nodes"] == 240
    new = apply_position_splits(lab, com, split, centres, 5)
    np.testing.assert_array_equal(new[kind == "taillight"], np.where(lab[kind == "taillight"] == 2, 5, 6))
    assert set(new[kind == "headlight"]) == {2, 4}


def test_split_hierarchy_puts_the_twin_beside_its_label():
    par, lab, si, com, tagged, _ = _lights()
    flat = CanonicalHierarchy(["root", "body", "headlight", "mirror"], [-1, 0, 1, 1])
    h, *_ = split_hierarchy(flat, lab, com, tagged, par, si)
    assert h.labels == ["root", "body", "headlight", "mirror", "headlight_twin"]
    np.testing.assert_array_equal(h.parent, [-1, 0, 1, 1, 1])
    np.testing.assert_array_equal(h.cluster, [-1, 0, 1, 2, -1])
    # nothing to split: the hierarchy comes back as it was
    h2, split2, _, _ = split_hierarchy(flat, lab, com, np.zeros(len(lab), bool), par, si)
    assert h2 is flat and not len(split2)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_apply_position_splits_equals_loop(seed):
    rng = np.random.default_rng(seed)
    n, L = 300, 7
    lab = rng.integers(-1, L, n)
    com = rng.normal(0, 1, (n, 3))
    split = np.array([1, 4, 5])
    centres = rng.normal(0, 1, (3, 2, 3))
    np.testing.assert_array_equal(apply_position_splits(lab, com, split, centres, L),
                                  apply_position_splits_naive(lab, com, split, centres, L))
    assert (apply_position_splits(lab, com, [], np.zeros((0, 2, 3)), L) == lab).all()


def test_twin_names_and_tagged_nodes():
    assert twin_names(["root", "lamp", "lamp_twin"], [1, 2]) == [
        "root", "lamp", "lamp_twin", "lamp_twin_2", "lamp_twin_twin"]
    # label 1 stands for tag 0 (`lamp`), label 2 for none; only a node tagged with its own
    # label's tag counts
    lab = np.array([0, 1, 1, 1, 2, -1])
    tags = np.array([-1, 0, 1, -1, 0, 0])
    np.testing.assert_array_equal(tagged_nodes(lab, tags, ["lamp", "door"], [None, "lamp", None]),
                                  [False, True, False, False, False, False])


def _light_repository(n_shapes=24, seed=0):
    """Per shape: a body (tagged `body` in half the shapes), two headlights and two taillights
    of one geometry (the headlights tagged `headlight` in half the shapes, the taillights never)
    at the front and the back, four wheels (tagged `wheel` in two thirds)."""
    b = PrototypeRepository(("root", "body", "light", "wheel"), seed=seed, proto_seed=50)
    for s in range(n_shapes):
        r = b.add(s, "root", -1, -1, com=(0, 0, 0))
        body = b.add(s, "body", r, 0 if s % 2 else -1, com=(0, 0.1, 0))
        for x in (-0.2, 0.2):
            b.add(s, "headlight", body, 1 if s % 2 else -1, proto="light", com=(x, 0.1, 0.4))
            b.add(s, "taillight", body, -1, proto="light", com=(x, 0.1, -0.4))
        for x in (-0.3, 0.3):
            for z in (-0.3, 0.3):
                b.add(s, "wheel", r, 2 if s % 3 else -1, com=(x, -0.1, z))
    return b.arrays()


def _fit(position_split, data):
    return fit_toy(data, ["body", "headlight", "wheel"], position_split=position_split)


@pytest.fixture(scope="module")
def light_data():
    return _light_repository()


def test_analyzer_splits_the_taillights_off_and_predicts_them(light_data, tmp_path):
    kind = light_data[4]
    plain = _fit(None, light_data)
    names = np.array(plain.hierarchy_.labels)
    assert plain.position_splits_ is None
    # without the split the taillights take the headlights' label
    assert (names[plain.labels_[kind == "taillight"]] == "headlight").all()

    a = _fit(0.25, light_data)
    h = a.hierarchy_
    assert {h.labels[i]: h.labels[p] for i, p in enumerate(h.parent) if i} == {
        "body": "root", "headlight": "body", "wheel": "root", "headlight_twin": "body"}
    names = np.array(h.labels)
    expect = {"root": "root", "body": "body", "headlight": "headlight",
              "taillight": "headlight_twin", "wheel": "wheel"}
    assert [names[x] for x in a.labels_] == [expect[k] for k in kind]
    assert dict(zip(h.labels, a.label_tags()))["headlight_twin"] is None
    assert [s["label"] for s in a.position_splits_["stats"]] == [h.labels.index("headlight")]
    from partminer.cli import rule_lines

    st = a.position_splits_["stats"][0]
    line = (f"split headlight_twin off headlight by position ({st['twin_nodes']} of {st['nodes']} "
            f"nodes, {st['twin_tagged']} of {st['tagged'] + st['twin_tagged']} tags)")
    assert rule_lines(a) == [line]
    assert st["twin_nodes"] == 48 and st["twin_tagged"] == 0
    # new shapes: the same rule; and it travels with the saved model
    f2, s2, p2, _, k2 = _light_repository(3, seed=5)
    pred = a.predict(f2, s2, p2)
    assert [names[x] for x in pred] == [expect[k] for k in k2]
    a.save(tmp_path / "m")
    b = PartAnalyzer.load(tmp_path / "m")
    np.testing.assert_array_equal(b.position_splits_["split"], a.position_splits_["split"])
    np.testing.assert_array_equal(b.predict(f2, s2, p2), pred)
    # the twins need the centres of mass
    with pytest.raises(ValidationError, match="com"):
        b._node_labels(np.where(p2 >= 0, 0, -1), p2)


def test_take_hierarchy_again_gives_the_split(light_data):
    import copy

    from partminer.analysis.training import take_hierarchy

    feats, si, par, tg, _ = light_data
    a = _fit(0.25, light_data)
    b = copy.deepcopy(a)
    b.hierarchy_ = b.labels_ = b.cluster_to_label_ = b.position_splits_ = None
    take_hierarchy(b, tg, par, si, feats["com"])
    assert b.hierarchy_ == a.hierarchy_
    np.testing.assert_array_equal(b.labels_, a.labels_)
    np.testing.assert_array_equal(b.position_splits_["centres"], a.position_splits_["centres"])
    # without the centres of mass there is no split
    take_hierarchy(b, tg, par, si)
    assert b.position_splits_ is None and "headlight_twin" not in b.hierarchy_.labels


def test_bad_position_split():
    feats, si, par, tg, _ = _light_repository(2)
    for v in (-0.1, 1.5, "half"):
        with pytest.raises(Exception, match="position_split"):
            PartAnalyzer(position_split=v).fit(feats, si, par, tg, ["body", "headlight", "wheel"])
