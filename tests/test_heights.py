"""Two parts of one parent told apart by which sits lower (analysis/heights.py): the height split."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from partminer.analysis.em import PartAnalyzer
from partminer.analysis.heights import (
    apply_height_splits,
    apply_height_splits_naive,
    extreme_pairs,
    height_names,
    height_splits,
    node_heights,
    split_heights,
)
from partminer.analysis.hierarchy import CanonicalHierarchy
from partminer.errors import ValidationError

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _analysis_toy import PrototypeRepository, fit_toy, load_as_saved_before, random_labeled_forest


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_apply_height_splits_equals_loop(seed):
    rng = np.random.default_rng(seed)
    lab, par, _ = random_labeled_forest(rng, n_shapes=10, n_labels=4, sizes=(3, 14))
    height = np.round(rng.normal(0, 0.05, len(lab)), 2)  # ties among the heights
    size = np.round(rng.normal(0, 0.01, len(lab)), 3)  # and some sizes alike
    follow = rng.random(len(lab)) < 0.3
    split, lower = np.array([1, 3]), np.array([True, False])
    for fl in (None, follow):
        for tau in (0.0, 0.02):
            got = apply_height_splits(lab, height, size, par, split, lower, 4, tau, follow=fl)
            want = apply_height_splits_naive(lab, height, size, par, split, lower, 4, tau, follow=fl)
            np.testing.assert_array_equal(got, want)
    assert apply_height_splits(lab, height, size, par, [], [], 4).tolist() == lab.tolist()


def _seats(n=30, paired=None, lone="surface", frame_tag=False):
    """Per shape: a root holding a seat (label 1) holding a surface (label 2, 0.04 above the
    seat's centre, tagged in every third shape) and a frame 0.04 below it (label 2, 2% wider,
    tagged only with ``frame_tag``, in every other shape), and two legs (label 3) side by side
    at one height, copies of one size. Shapes from ``paired`` on (default: none) hold only a
    ``lone`` surface or frame. Returns label, height, size, tagged, parent, kind."""
    lab, h, size, tagged, par, kind = [], [], [], [], [], []

    def node(label, parent, height, sz, k, tag=False):
        lab.append(label), h.append(height), size.append(sz), tagged.append(tag), par.append(parent)
        kind.append(k)
        return len(lab) - 1

    for s in range(n):
        r = node(0, -1, 0.0, 0.0, "root")
        seat = node(1, r, 0.5, np.log(0.6), "seat")
        both = paired is None or s < paired
        if both or lone == "surface":
            node(2, seat, 0.54, np.log(0.6), "surface", tag=s % 3 == 0)
        if both or lone == "frame":
            node(2, seat, 0.46, np.log(0.612), "frame", tag=frame_tag and s % 2 == 0)
        node(3, r, 0.25, np.log(0.45), "leg")
        node(3, r, 0.25, np.log(0.45), "leg")
    return tuple(np.array(x) for x in (lab, h, size, tagged, par, kind))


def test_extreme_pairs_and_the_split_by_hand():
    lab, h, size, tagged, par, kind = _seats()
    lo, hi, apart = extreme_pairs(lab, par, h, size, 2, 0.02)
    assert (kind[lo] == "frame").all() and (kind[hi] == "surface").all() and apart.all()
    # the legs: copies side by side, never apart
    lo, hi, apart = extreme_pairs(lab, par, h, size, 3, 0.02)
    assert len(lo) == 30 and not apart.any()
    # a parent with three children of the label gives no pair (a row of knobs at three heights)
    lab3 = np.array([0, 1, 1, 1, 0, 1, 1])
    par3 = np.array([-1, 0, 0, 0, -1, 4, 4])
    h3, size3 = np.array([0, 0.1, 0.2, 0.3, 0, 0.1, 0.2]), np.array([0, 0.1, 0.2, 0.3, 0, 0.1, 0.2])
    lo, hi, apart = extreme_pairs(lab3, par3, h3, size3, 1, 0.02)
    assert lo.tolist() == [5] and hi.tolist() == [6] and apart.tolist() == [True]
    split, lower, stats = height_splits(lab, h, size, tagged, par, 4)
    assert split.tolist() == [2] and lower.tolist() == [True]
    assert stats == [{"label": 2, "nodes": 60, "split_nodes": 30, "pairs": 30, "pair_rate": 1.0,
                      "tagged": 10, "split_tagged": 0}]
    new = apply_height_splits(lab, h, size, par, split, lower, 4)
    assert (new[kind == "frame"] == 4).all() and (new[kind == "surface"] == 2).all()
    assert (new[kind == "leg"] == 3).all()
    # the frames 0.08 below the surfaces: no split at a gap of 0.1; copies of one size never apart
    assert not len(height_splits(lab, h, size, tagged, par, 4, tau=0.1)[0])
    assert not len(height_splits(lab, h, np.zeros(len(lab)), tagged, par, 4)[0])
    # too few parents, too low a rate, too small a side
    assert not len(height_splits(lab, h, size, tagged, par, 4, min_pairs=31)[0])
    h2 = h.copy()
    h2[np.flatnonzero(kind == "frame")[:4]] = 0.54  # 4 of 30 frames as high as their surfaces
    assert not len(height_splits(lab, h2, size, tagged, par, 4)[0])
    assert len(height_splits(lab, h2, size, tagged, par, 4, rate=0.85)[0]) == 1
    assert not len(height_splits(lab, h, size, tagged, par, 4, min_share=0.6)[0])


def test_which_side_splits_off():
    # seats with a lone surface hold it where the paired surfaces are: the frames, farther from
    # the label's other nodes, split off, whatever the tags
    for ft in (False, True):
        lab, h, size, tagged, par, kind = _seats(40, paired=30, frame_tag=ft)
        split, lower, stats = height_splits(lab, h, size, tagged, par, 4)
        assert lower.tolist() == [True] and stats[0]["split_nodes"] == 30
    # lone frames instead: the paired surfaces split off, as <name>_upper
    lab, h, size, tagged, par, kind = _seats(40, paired=30, lone="frame")
    split, lower, stats = height_splits(lab, h, size, tagged, par, 4)
    assert lower.tolist() == [False] and stats[0]["split_nodes"] == 30
    new = apply_height_splits(lab, h, size, par, split, lower, 4)
    assert (new[kind == "surface"] == 4).all() and (new[kind == "frame"] == 2).all()
    # no other nodes: the side with the lower tag rate, the lower one on a tie
    lab, h, size, tagged, par, kind = _seats(30, frame_tag=True)  # frames tagged 15, surfaces 10
    assert height_splits(lab, h, size, tagged, par, 4)[1].tolist() == [False]
    assert height_splits(lab, h, size, np.zeros_like(tagged), par, 4)[1].tolist() == [True]
    assert height_names(["root", "seat", "seat_part"], [2, 1], [False, True]) == [
        "root", "seat", "seat_part", "seat_part_upper", "seat_lower"]
    assert node_heights([[1.0, 2.0, 3.0]]).tolist() == [2.0]


def test_split_heights_retakes_the_tree():
    lab, h, size, tagged, par, kind = _seats()
    si = np.cumsum(par < 0) - 1
    hier = CanonicalHierarchy(["root", "seat", "seat_part", "leg"], np.array([-1, 0, 1, 0]))
    h2, rec = split_heights(hier, lab, h, size, tagged, par, si)
    assert h2.labels == ["root", "seat", "seat_part", "leg", "seat_part_lower"]
    assert h2.parent.tolist() == [-1, 0, 1, 0, 1]
    assert h2.cluster.tolist()[-1] == -1 and rec["split"].tolist() == [2] and rec["tau"] == 0.02
    # the nodes left out (the soups) are out of the decision
    h3, rec3 = split_heights(hier, lab, h, size, tagged, par, si, exclude=kind == "frame")
    assert h3 is hier and not len(rec3["split"])


def _chair_repository(n_shapes=24, seed=0):
    """Per shape: a seat (tagged `seat` in half the shapes) holding a surface and, 0.08 below
    it, a frame of one look and nearly one size (never tagged), and a back (tagged `back` in
    half)."""
    b = PrototypeRepository(("root", "seat", "back", "board"), seed=seed, proto_seed=51)
    for s in range(n_shapes):
        r = b.add(s, "root", -1, -1, com=[0, 0, 0], diameter=1.0)
        seat = b.add(s, "seat", r, 0 if s % 2 else -1, com=[0, 0.45, 0], diameter=0.6)
        b.add(s, "surface", seat, -1, proto="board", com=[0, 0.49, 0], diameter=0.6)
        b.add(s, "frame", seat, -1, proto="board", com=[0, 0.41, 0], diameter=0.612)
        b.add(s, "back", r, 1 if s % 2 == 0 else -1, com=[0, 0.8, -0.25], diameter=0.5)
    return b.arrays()


@pytest.fixture(scope="module")
def chair_data():
    return _chair_repository()


def test_analyzer_splits_the_frames_off_and_predicts_them(chair_data, tmp_path):
    kind = chair_data[4]
    plain = fit_toy(chair_data, ["seat", "back"], height_split=None)
    names = np.array(plain.hierarchy_.labels)
    assert plain.height_splits_ is None
    board = names[plain.labels_[kind == "surface"][0]]
    assert (names[plain.labels_[(kind == "surface") | (kind == "frame")]] == board).all()

    a = fit_toy(chair_data, ["seat", "back"], height_split=0.02)
    h = a.hierarchy_
    assert {h.labels[i]: h.labels[p] for i, p in enumerate(h.parent) if i} == {
        "seat": "root", "back": "root", board: "seat", f"{board}_lower": "seat"}
    names = np.array(h.labels)
    expect = {"root": "root", "seat": "seat", "back": "back", "surface": board, "frame": f"{board}_lower"}
    assert [names[x] for x in a.labels_] == [expect[k] for k in kind]
    assert dict(zip(h.labels, a.label_tags()))[f"{board}_lower"] is None
    from partminer.cli import rule_lines

    assert rule_lines(a) == [(f"split {board}_lower off {board} by height (24 of 48 nodes; 100% of 24 "
                              "parents' two children apart)")]
    # new shapes: the same rule; and it travels with the saved model
    f2, s2, p2, _, k2 = _chair_repository(3, seed=5)
    pred = a.predict(f2, s2, p2)
    assert [names[x] for x in pred] == [expect[k] for k in k2]
    a.save(tmp_path / "m")
    b = PartAnalyzer.load(tmp_path / "m")
    assert b.height_splits_["lower"].tolist() == [True] and b.height_splits_["tau"] == 0.02
    np.testing.assert_array_equal(b.predict(f2, s2, p2), pred)
    with pytest.raises(ValidationError, match="height"):
        b._with_heights(np.zeros(len(p2), np.int64), None, None, p2)
    # a model saved before session 25 loads with the split off and no splits
    old = load_as_saved_before(tmp_path / "m", "height", plain)
    assert old.height_split is None and old.height_splits_ is None


def test_bad_height_split():
    feats, si, par, tg, _ = _chair_repository(2)
    for v in (-0.1, 1.5, "half"):
        with pytest.raises(Exception, match="height_split"):
            PartAnalyzer(height_split=v).fit(feats, si, par, tg, ["seat", "back"])
