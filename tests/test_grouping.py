"""Bottom-up grouping (Sec. 5.2): exact trees on hand-made labelings."""

from __future__ import annotations

import numpy as np

from partminer.segmentation.grouping import group_labels

from ._seg_toy import HIER

# five components of two faces each: body, tire, rim, tire, rim
FACE_CC = np.repeat(np.arange(5), 2)
ADJ = np.array([[0, 1], [2, 3], [4, 5], [6, 7], [8, 9]])  # faces sharing edges (within a CC)
CC_ADJ = np.array([[1, 2], [3, 4], [0, 1], [0, 3]])  # tire-rim, tire-rim, body-tire x2


def test_two_wheels_and_a_body():
    lab = np.repeat([1, 3, 4, 3, 4], 2)
    g, nl = group_labels(lab, HIER, ADJ, FACE_CC, CC_ADJ)
    assert g.parent.tolist() == [-1, 0, 0, 0, 2, 2, 3, 3]
    assert list(g.name) == ["root", "body", "wheel", "wheel", "tire", "rim", "tire", "rim"]
    assert nl.tolist() == [0, 1, 2, 2, 3, 4, 3, 4]
    assert g.face_node.tolist() == [1, 1, 4, 4, 5, 5, 6, 6, 7, 7]
    g.validate(10)


def test_non_adjacent_same_label_stay_apart_and_adjacent_merge():
    # the two tires touch each other (CC 1 - CC 3): one tire group; rims separate
    lab = np.repeat([1, 3, 4, 3, 4], 2)
    g, nl = group_labels(lab, HIER, ADJ, FACE_CC, np.vstack([CC_ADJ, [[1, 3]]]))
    # tire+tire merge at leaf level; the wheel group then holds the tire group and both rims
    assert list(g.name) == ["root", "body", "wheel", "tire", "rim", "rim"]
    assert g.parent.tolist() == [-1, 0, 0, 2, 2, 2]
    assert g.face_node.tolist() == [1, 1, 3, 3, 4, 4, 3, 3, 5, 5]


def test_without_adjacency_every_piece_is_its_own_node():
    lab = np.array([1, 1, 3, 4])
    g, nl = group_labels(lab, HIER)
    assert list(g.name) == ["root", "body", "body", "wheel", "wheel", "tire", "rim"]
    assert g.parent.tolist() == [-1, 0, 0, 0, 0, 3, 4]
    assert g.face_node.tolist() == [1, 2, 5, 6]


def test_faces_labeled_root_are_owned_by_the_root_and_inner_labels_are_leaves():
    lab = np.array([0, 0, 2, 2, 3])
    adj = np.array([[0, 1], [1, 2], [2, 3], [3, 4]])
    g, nl = group_labels(lab, HIER, adj)
    assert list(g.name) == ["root", "wheel", "wheel", "tire"]
    # faces 2,3 are a "wheel" leaf node; face 4's tire gets its own wheel parent
    # (groups merge only with nodes at the same level: the wheel leaf is one level up)
    assert g.parent.tolist() == [-1, 0, 0, 2]
    assert g.face_node.tolist() == [0, 0, 1, 1, 3]
    assert nl.tolist() == [0, 2, 2, 3]


def test_deterministic_and_single_label():
    lab = np.full(6, 1)
    adj = np.array([[0, 1], [1, 2], [3, 4], [4, 5]])
    g, nl = group_labels(lab, HIER, adj)
    assert list(g.name) == ["root", "body", "body"] and g.face_node.tolist() == [1, 1, 1, 2, 2, 2]
    g2, _ = group_labels(lab, HIER, adj)
    assert g2.parent.tolist() == g.parent.tolist()
