"""Two parts of one parent told apart by their sizes (analysis/siblings.py): the sibling split."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from partminer.analysis.em import PartAnalyzer
from partminer.analysis.hierarchy import CanonicalHierarchy
from partminer.analysis.siblings import (
    apply_sibling_splits,
    apply_sibling_splits_naive,
    log_size,
    sibling_names,
    sibling_pairs,
    sibling_pairs_naive,
    sibling_splits,
    split_siblings,
)
from partminer.errors import ValidationError

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _analysis_toy import PrototypeRepository, fit_toy, load_as_saved_before, random_labeled_forest


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_sibling_pairs_equal_loop(seed):
    rng = np.random.default_rng(seed)
    lab, par, _ = random_labeled_forest(rng, n_shapes=8, n_labels=3, sizes=(2, 15))
    for v in (1, 2):
        a, b = sibling_pairs(lab, par, v)
        ea, eb = sibling_pairs_naive(lab, par, v)
        # the same pairs (the vectorised kernel orders them by parent, then by node)
        assert sorted(zip(a.tolist(), b.tolist())) == sorted(zip(ea.tolist(), eb.tolist()))
    # a parent with three children of the label gives two pairs, one with one child none
    lab2 = np.array([0, 1, 1, 1, 0, 1, 2])
    par2 = np.array([-1, 0, 0, 0, -1, 4, 4])
    a, b = sibling_pairs(lab2, par2, 1)
    assert a.tolist() == [1, 2] and b.tolist() == [2, 3]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_apply_sibling_splits_equals_loop(seed):
    rng = np.random.default_rng(seed)
    lab, par, _ = random_labeled_forest(rng, n_shapes=10, n_labels=4, sizes=(3, 14))
    size = rng.normal(0, 1, len(lab))
    follow = rng.random(len(lab)) < 0.4
    split, thr, large = np.array([1, 3]), np.array([0.1, -0.2]), np.array([True, False])
    for fl in (None, follow):
        got = apply_sibling_splits(lab, size, par, split, thr, large, 4, follow=fl)
        np.testing.assert_array_equal(got, apply_sibling_splits_naive(lab, size, par, split, thr, large, 4, fl))
    # by hand: label 1 above 0.1 moves to 4; a fragment (node 3) follows its container (node 2)
    lab = np.array([0, 1, 1, 1, 1])
    par = np.array([-1, 0, 0, 2, 0])
    size = np.array([0.0, 0.5, -1.0, 0.9, 0.1])  # node 4 sits at the threshold: it stays
    fr = np.array([False, False, False, True, False])
    assert apply_sibling_splits(lab, size, par, [1], [0.1], [True], 2).tolist() == [0, 2, 1, 2, 1]
    assert apply_sibling_splits(lab, size, par, [1], [0.1], [True], 2, follow=fr).tolist() == [0, 2, 1, 1, 1]
    assert apply_sibling_splits(lab, size, par, [], [], [], 2).tolist() == lab.tolist()


def _necks(n=30, seed=0):
    """Label arrays of ``n`` guitars: a root, a neck (label 1) holding a headstock (diameter
    0.3) and a shaft (0.9), both labeled 2, and two tuners of one size (label 3, diameters
    0.05 to 0.3 from guitar to guitar). The shafts carry label 2's tag in half the guitars."""
    rng = np.random.default_rng(seed)
    par, lab, diam, tagged, kind = [], [], [], [], []

    def add(p, v, d, t, k):
        par.append(p)
        lab.append(v)
        diam.append(d * np.exp(rng.normal(0, 0.02)))
        tagged.append(t)
        kind.append(k)
        return len(par) - 1

    for s in range(n):
        r = add(-1, 0, 1.0, False, "root")
        neck = add(r, 1, 1.0, False, "neck")
        add(neck, 2, 0.3, False, "headstock")
        add(neck, 2, 0.9, s % 2 == 0, "shaft")
        t = 0.05 + 0.25 * s / n
        add(neck, 3, t, False, "tuner")
        add(neck, 3, t, False, "tuner")
    return (np.array(lab), np.log(np.array(diam)), np.array(tagged), np.array(par),
            np.array(kind))


def test_sibling_splits_by_hand():
    lab, size, tagged, par, kind = _necks()
    split, thr, large, stats = sibling_splits(lab, size, tagged, par, 4)
    # label 2 splits (30 pairs, all apart); the tuners, pairs of one size, do not
    assert split.tolist() == [2]
    assert np.log(0.3) < thr[0] < np.log(0.9)
    # the shafts hold the tags: they keep the label, the small headstocks split off
    assert large.tolist() == [False]
    assert stats == [{"label": 2, "nodes": 60, "split_nodes": 30, "pairs": 30, "pair_rate": 1.0,
                      "tagged": 15, "split_tagged": 0}]
    new = apply_sibling_splits(lab, size, par, split, thr, large, 4)
    assert (new[kind == "headstock"] == 4).all() and (new[kind == "shaft"] == 2).all()
    # without tags the larger side keeps the label; on a tie the small side
    _, _, large2, _ = sibling_splits(lab, size, np.zeros_like(tagged), par, 4)
    assert large2.tolist() == [True]
    # too few pairs, or a rate above what they show, and nothing splits
    assert not len(sibling_splits(lab, size, tagged, par, 4, min_pairs=31)[0])
    # 5 of the 30 headstocks as large as their shafts: 25 of 30 pairs apart (0.83)
    size_s = size.copy()
    big = np.flatnonzero(kind == "headstock")[:5]
    size_s[big] = size[big + 1]
    assert not len(sibling_splits(lab, size_s, tagged, par, 4, rate=0.9)[0])
    st = sibling_splits(lab, size_s, tagged, par, 4, rate=0.8)[3]
    assert st[0]["pair_rate"] == pytest.approx(25 / 30) and st[0]["split_nodes"] == 25
    lab_m = lab.copy()
    lab_m[(kind == "headstock") & (np.arange(len(lab)) < 6 * 4)] = 1  # 4 headstocks now necks
    lab_m[(kind == "headstock") & (np.arange(len(lab)) >= 6 * 4)] = -1  # the others left out
    # every pair gone: label 2 holds shafts only
    assert not len(sibling_splits(lab_m, size, tagged, par, 4)[0])
    # a smaller side below min_share of the nodes is no split
    assert not len(sibling_splits(lab, size, tagged, par, 4, min_share=0.6)[0])
    # parts all of one size: no split, and no warning from the 2-means
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert not len(sibling_splits(lab, np.zeros(len(lab)), tagged, par, 4)[0])


def test_split_siblings_retakes_the_tree_and_names():
    lab, size, tagged, par, kind = _necks()
    si = np.cumsum(par < 0) - 1
    h = CanonicalHierarchy(["root", "neck", "neck_part", "tuner"], np.array([-1, 0, 1, 1]))
    h2, rec = split_siblings(h, lab, size, tagged, par, si)
    assert h2.labels == ["root", "neck", "neck_part", "tuner", "neck_part_small"]
    assert h2.parent.tolist() == [-1, 0, 1, 1, 1]
    assert h2.cluster.tolist()[-1] == -1 and rec["split"].tolist() == [2]
    # excluded nodes (the soups) are out of the decision
    h3, rec3 = split_siblings(h, lab, size, tagged, par, si, exclude=kind == "headstock")
    assert h3 is h and not len(rec3["split"])
    assert sibling_names(["a", "a_large"], [0, 0], [True, False]) == ["a", "a_large", "a_large_2", "a_small"]
    assert log_size([[0.0], [np.e]]).tolist() == [np.log(1e-9), 1.0]


def _guitar_repository(n_shapes=24, seed=0):
    """Per shape: a body (tagged `body` in half the shapes) and a neck (tagged `neck` in
    half) holding a headstock and a shaft of one look and two sizes (0.3 and 0.9), never
    tagged."""
    b = PrototypeRepository(("root", "body", "neck", "piece"), seed=seed, proto_seed=50)
    for s in range(n_shapes):
        r = b.add(s, "root", -1, -1, diameter=1.0)
        b.add(s, "body", r, 0 if s % 2 else -1, diameter=0.6)
        neck = b.add(s, "neck", r, 1 if s % 2 == 0 else -1, diameter=1.0)
        b.add(s, "headstock", neck, -1, proto="piece", diameter=0.3)
        b.add(s, "shaft", neck, -1, proto="piece", diameter=0.9)
    return b.arrays()


def _fit(sibling_split, data):
    return fit_toy(data, ["body", "neck"], sibling_split=sibling_split)


@pytest.fixture(scope="module")
def guitar_data():
    return _guitar_repository()


def test_analyzer_splits_the_headstocks_off_and_predicts_them(guitar_data, tmp_path):
    kind = guitar_data[4]
    plain = _fit(None, guitar_data)
    names = np.array(plain.hierarchy_.labels)
    assert plain.sibling_splits_ is None
    # without the split the headstock and the shaft share one label
    piece = names[plain.labels_[kind == "shaft"][0]]
    assert (names[plain.labels_[(kind == "shaft") | (kind == "headstock")]] == piece).all()

    a = _fit(0.9, guitar_data)
    h = a.hierarchy_
    assert {h.labels[i]: h.labels[p] for i, p in enumerate(h.parent) if i} == {
        "body": "root", "neck": "root", piece: "neck", f"{piece}_large": "neck"}
    names = np.array(h.labels)
    expect = {"root": "root", "body": "body", "neck": "neck", "headstock": piece,
              "shaft": f"{piece}_large"}
    assert [names[x] for x in a.labels_] == [expect[k] for k in kind]
    assert dict(zip(h.labels, a.label_tags()))[f"{piece}_large"] is None
    assert a.sibling_splits_["stats"][0]["pairs"] == 24
    # what `partminer analyze` prints of it
    from partminer.cli import rule_lines

    line = f"split {piece}_large off {piece} by size (24 of 48 nodes; 100% of 24 sibling pairs apart)"
    assert rule_lines(a) == [line]
    assert rule_lines(plain) == []
    # new shapes: the same rule; and it travels with the saved model
    f2, s2, p2, _, k2 = _guitar_repository(3, seed=5)
    pred = a.predict(f2, s2, p2)
    assert [names[x] for x in pred] == [expect[k] for k in k2]
    a.save(tmp_path / "m")
    b = PartAnalyzer.load(tmp_path / "m")
    np.testing.assert_array_equal(b.sibling_splits_["threshold"], a.sibling_splits_["threshold"])
    np.testing.assert_array_equal(b.predict(f2, s2, p2), pred)
    # the split needs the diameters
    with pytest.raises(ValidationError, match="diameter"):
        b._node_labels(np.where(p2 >= 0, 0, -1), p2)
    # a model saved before session 24 loads with the split off and no splits
    old = load_as_saved_before(tmp_path / "m", "sibling", plain)
    assert old.sibling_split is None and old.sibling_splits_ is None


def test_take_hierarchy_again_gives_the_sibling_split(guitar_data):
    import copy

    from partminer.analysis.training import take_hierarchy

    feats, si, par, tg, _ = guitar_data
    a = _fit(0.9, guitar_data)
    b = copy.deepcopy(a)
    b.hierarchy_ = b.labels_ = b.cluster_to_label_ = b.sibling_splits_ = None
    take_hierarchy(b, tg, par, si, feats["com"], log_size(feats["diameter"]))
    assert b.hierarchy_ == a.hierarchy_
    np.testing.assert_array_equal(b.labels_, a.labels_)
    # without the sizes there is no split
    take_hierarchy(b, tg, par, si, feats["com"])
    assert b.sibling_splits_ is None and b.hierarchy_.n_labels == a.hierarchy_.n_labels - 1


def test_bad_sibling_split():
    feats, si, par, tg, _ = _guitar_repository(2)
    for v in (-0.1, 1.5, "half"):
        with pytest.raises(Exception, match="sibling_split"):
            PartAnalyzer(sibling_split=v).fit(feats, si, par, tg, ["body", "neck"])


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_pair_threshold_equals_loop(seed):
    from partminer.analysis.siblings import pair_threshold, pair_threshold_naive

    rng = np.random.default_rng(seed)
    size = np.round(rng.normal(0, 1, 80), 1)  # ties among the sizes
    a, b = rng.choice(80, 25), rng.choice(80, 25)
    rows = np.arange(80)
    for share in (0.1, 0.3):
        t, r = pair_threshold(size, a, b, rows, share)
        et, er = pair_threshold_naive(size, a, b, rows, share)
        assert t == pytest.approx(et) and r == pytest.approx(er)
    # no size leaves a tenth of the nodes on each side
    assert pair_threshold(np.r_[np.zeros(19), 1.0], [0], [19], np.arange(20), 0.1) == (None, 0.0)


def test_pair_threshold_mode_of_the_split():
    """With SIBLING_THRESHOLD="pairs" the threshold parts the most pairs, where 2-means of
    all sizes is pulled by outliers; SIBLING_TAG_RATIO keeps a label whose sides are tagged
    alike whole."""
    import partminer.analysis.siblings as SB

    lab, size, tagged, par, kind = _necks()
    size = size.copy()
    tiny = np.flatnonzero(kind == "tuner")
    lab = lab.copy()
    # the two tuners of the first four guitars, made tiny, join label 2: each of those necks
    # now holds headstock, shaft, tuner, tuner (pairs h-s, s-t, t-t): 38 pairs
    lab[tiny[:8]] = 2
    size[tiny[:8]] = np.log(1e-4)
    old = SB.SIBLING_THRESHOLD, SB.SIBLING_TAG_RATIO
    try:
        SB.SIBLING_THRESHOLD = "pairs"
        split, thr, _, stats = sibling_splits(lab, size, tagged, par, 4, rate=0.8)
        # between headstocks and shafts: 30 h-s and 4 s-t pairs apart
        assert split.tolist() == [2] and np.log(0.3) < thr[0] < np.log(0.9)
        assert stats[0]["pairs"] == 38 and stats[0]["pair_rate"] == pytest.approx(34 / 38)
        # headstocks tagged as often as shafts (15 of 30): no split with a tag-rate ratio
        tagged2 = tagged | ((kind == "headstock") & (np.arange(len(lab)) // 6 % 2 == 1))
        SB.SIBLING_TAG_RATIO = 0.25
        assert not len(sibling_splits(lab, size, tagged2, par, 4, rate=0.8)[0])
        assert len(sibling_splits(lab, size, tagged, par, 4, rate=0.8)[0]) == 1
    finally:
        SB.SIBLING_THRESHOLD, SB.SIBLING_TAG_RATIO = old
    # 2-means of all sizes cuts the tiny outliers off: only the 4 s-t pairs are apart
    assert not len(sibling_splits(lab, size, tagged, par, 4, rate=0.8)[0])


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_extreme_sibling_pairs_equal_loop(seed):
    rng = np.random.default_rng(seed)
    lab, par, _ = random_labeled_forest(rng, n_shapes=8, n_labels=3, sizes=(2, 15))
    size = np.round(rng.normal(0, 1, len(lab)), 1)  # ties among the sizes
    for v in (1, 2):
        a, b = sibling_pairs(lab, par, v, size)
        ea, eb = sibling_pairs_naive(lab, par, v, size)
        np.testing.assert_array_equal(a, ea)
        np.testing.assert_array_equal(b, eb)
    # by hand: one pair per parent, smallest then largest (the first and the last node of a
    # tied size)
    lab2 = np.array([0, 1, 1, 1, 1, 0, 1, 1, 0, 1])
    par2 = np.array([-1, 0, 0, 0, 0, -1, 5, 5, -1, 8])
    size2 = np.array([9.0, 2.0, 0.5, 2.0, 0.5, 9.0, 1.0, 1.0, 9.0, 3.0])
    a, b = sibling_pairs(lab2, par2, 1, size2)
    assert a.tolist() == [2, 6] and b.tolist() == [3, 7]


def test_extreme_pairs_mode_of_the_split():
    """With SIBLING_PAIRS="extremes" a parent holding one large part and several small
    repeated ones counts once, as apart; consecutive pairs count each repeated child."""
    import partminer.analysis.siblings as SB

    rng = np.random.default_rng(0)
    lab, size, tagged, par = [0], [0.0], [False], [-1]
    for s in range(30):  # a body node under the root: one shell and three knobs of label 1
        body = len(lab)
        lab.append(0)
        size.append(0.0)
        tagged.append(False)
        par.append(0)
        for k in range(4):
            lab.append(1)
            size.append(np.log(0.8 if k == 0 else 0.05) + 0.01 * rng.normal())
            tagged.append(k == 0 and s % 2 == 0)
            par.append(body)
    lab, size, tagged, par = np.array(lab), np.array(size), np.array(tagged), np.array(par)
    # consecutive pairs: shell-knob apart, knob-knob not (1 of 3)
    split, _, _, stats = sibling_splits(lab, size, tagged, par, 2, rate=0.9)
    assert not len(split)
    old = SB.SIBLING_PAIRS
    try:
        SB.SIBLING_PAIRS = "extremes"
        split, thr, large, stats = sibling_splits(lab, size, tagged, par, 2, rate=0.9)
    finally:
        SB.SIBLING_PAIRS = old
    assert split.tolist() == [1] and large.tolist() == [False]  # the knobs split off
    assert np.log(0.05) < thr[0] < np.log(0.8)
    assert stats == [{"label": 1, "nodes": 120, "split_nodes": 90, "pairs": 30, "pair_rate": 1.0,
                      "tagged": 15, "split_tagged": 0}]
