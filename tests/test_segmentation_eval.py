"""Segmentation metrics: per-level labels, accuracy and mIoU on hand-made labelings."""

from __future__ import annotations

import numpy as np
import pytest

from partminer.analysis.hierarchy import CanonicalHierarchy
from partminer.evaluation.segmentation import (
    face_tags,
    iou_per_class,
    level_labels,
    level_scores,
    name_mapping,
)
from partminer.scene import Mesh, SceneGraph, Shape

from ._seg_toy import HIER


def test_level_labels():
    # root, body, wheel, tire, rim ; -1 stays -1
    L = level_labels(np.array([1, 3, 4, 2, -1]), HIER)
    assert L.tolist() == [[0, 0, 0, 0, -1], [1, 2, 2, 2, -1], [1, 3, 4, 2, -1]]


def test_level_scores_exact():
    true = np.array([1, 1, 3, 3, 4, 4])
    pred = np.array([1, 3, 3, 4, 4, -1])
    sc = level_scores(pred, true, HIER)
    assert sc["face_accuracy"] == pytest.approx(3 / 6)
    # depth 1: body,wheel,wheel,wheel,wheel,-1 vs body,body,wheel,wheel,wheel,wheel -> 4/6
    assert sc["level_accuracy"] == pytest.approx([4 / 6, 3 / 6])
    # depth 1 IoU: body 1/2, wheel 3/5; depth 2: body 1/2 (faces {0} vs {0,1}), tire 1/3
    # ({1,2} vs {2,3}), rim 1/3 ({3,4} vs {4,5})
    assert sc["level_miou"] == pytest.approx([(1 / 2 + 3 / 5) / 2, (1 / 2 + 1 / 3 + 1 / 3) / 3])
    assert iou_per_class(pred, true) == pytest.approx({1: 1 / 2, 3: 1 / 3, 4: 1 / 3})


def test_name_mapping_between_hierarchies():
    ours = CanonicalHierarchy(["root", "wheel", "cluster_1", "body"], [-1, 0, 1, 0])
    assert name_mapping(ours, HIER).tolist() == [0, 2, 2, 1]
    assert name_mapping(HIER, HIER).tolist() == [0, 1, 2, 3, 4]


def test_face_tags_from_node_names():
    from partminer.tags import TagDictionary

    d = TagDictionary.from_yaml("category: car\ntags:\n  wheel:\n    synonyms: [wheel]\n  body:\n    synonyms: [body]\n")
    g = SceneGraph([-1, 0, 1, 0], ["car", "body", "thing", "wheel-front-left"], np.array([0, 1, 2, 3]))
    s = Shape("x", "car", Mesh(np.zeros((3, 3)), np.zeros((4, 3), int)), g)
    # tags sorted: body=0, wheel=1; "thing" inherits body; root untagged
    assert face_tags(s, d).tolist() == [-1, 0, 0, 1]
