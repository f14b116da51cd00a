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
    overlap_mapping,
    part_scores,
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


def test_part_scores_exact():
    true = np.array([1, 1, 3, 3, 4, 4, 4, -1])
    pred = np.array([1, 3, 3, 4, 4, -1, 4, 2])
    ps = part_scores(pred, true, HIER)
    assert list(ps) == ["body", "tire", "rim"]  # the ground truth's parts, in label order
    assert ps["body"] == {"share": 2 / 7, "accuracy": 0.5, "lost": 1 / 7, "taken_for": "tire"}
    assert ps["tire"] == {"share": 2 / 7, "accuracy": 0.5, "lost": 1 / 7, "taken_for": "rim"}
    # rim: one face unmapped (-1); nothing else wrong -> taken for None
    assert ps["rim"] == pytest.approx({"share": 3 / 7, "accuracy": 2 / 3, "lost": 1 / 7, "taken_for": None})
    # the losses add up to the accuracy's shortfall
    assert sum(v["lost"] for v in ps.values()) == pytest.approx(1 - level_scores(pred, true, HIER)["face_accuracy"])
    assert part_scores(pred[:2], true[:2], HIER)["body"]["taken_for"] == "tire"
    assert part_scores(np.array([1]), np.array([-1]), HIER) == {}


def test_name_mapping_between_hierarchies():
    ours = CanonicalHierarchy(["root", "wheel", "cluster_1", "body"], [-1, 0, 1, 0])
    assert name_mapping(ours, HIER).tolist() == [0, 2, 2, 1]
    assert name_mapping(HIER, HIER).tolist() == [0, 1, 2, 3, 4]
    # a nest split's inner label `<tag>_part` stands for its tag; `tire` keeps its own name
    split = CanonicalHierarchy(["root", "wheel", "wheel_part", "body_part", "tire", "x_part"],
                               [-1, 0, 1, 0, 2, 0])
    assert name_mapping(split, HIER).tolist() == [0, 2, 2, 1, 3, 0]


def test_face_tags_from_node_names():
    from partminer.tags import TagDictionary

    d = TagDictionary.from_yaml("category: car\ntags:\n  wheel:\n    synonyms: [wheel]\n  body:\n    synonyms: [body]\n")
    g = SceneGraph([-1, 0, 1, 0], ["car", "body", "thing", "wheel-front-left"], np.array([0, 1, 2, 3]))
    s = Shape("x", "car", Mesh(np.zeros((3, 3)), np.zeros((4, 3), int)), g)
    # tags sorted: body=0, wheel=1; "thing" inherits body; root untagged
    assert face_tags(s, d).tolist() == [-1, 0, 0, 1]


# ours: wheel with two discovered sub-parts (cluster_2, cluster_3), body, and a cluster_5 under
# body that no training face carries
OURS = CanonicalHierarchy(["root", "wheel", "cluster_2", "cluster_3", "body", "cluster_5"],
                          [-1, 0, 1, 1, 0, 4])


def test_overlap_mapping_majority_on_training_faces():
    # training faces: (our label, ground-truth leaf in HIER: body 1, tire 3, rim 4)
    ours_l = np.array([4, 4, 4, 2, 2, 2, 2, 3, 3, 3, 1, 1])
    true_l = np.array([1, 1, 3, 3, 3, 3, 4, 4, 4, 3, 3, 4])
    mp = overlap_mapping(ours_l, true_l, OURS, HIER)
    # root->root; wheel: tie tire/rim -> tire (smaller index); cluster_2 -> tire (3 of 4);
    # cluster_3 -> rim (2 of 3); body -> body; cluster_5: no faces anywhere -> -1
    assert mp.tolist() == [0, 3, 3, 4, 1, -1]
    # fallback for labels without faces: the name mapping (cluster_5 -> its ancestor body)
    names = name_mapping(OURS, HIER)
    assert names.tolist() == [0, 2, 2, 2, 1, 1]
    assert overlap_mapping(ours_l, true_l, OURS, HIER, fallback=names).tolist() == [0, 3, 3, 4, 1, 1]
    # lists of per-shape arrays are concatenated; negative labels ignored
    mp2 = overlap_mapping([ours_l[:5], ours_l[5:]], [true_l[:5], np.r_[true_l[5:-1], -1]], OURS, HIER)
    assert mp2.tolist() == [0, 3, 3, 4, 1, -1]  # wheel: one tire face left -> tire


def test_overlap_mapping_inner_label_uses_its_subtree():
    ours_l = np.array([2, 2, 3, 3, 3, 4])
    true_l = np.array([3, 3, 4, 4, 3, 1])
    # wheel has no face of its own: majority of cluster_2 + cluster_3 faces (tire 3, rim 2)
    assert overlap_mapping(ours_l, true_l, OURS, HIER).tolist() == [0, 3, 3, 4, 1, -1]


def test_matched_vs_names_scores_on_held_out_faces():
    mp = overlap_mapping(np.array([4, 4, 2, 2, 3, 3]), np.array([1, 1, 3, 3, 4, 4]), OURS, HIER)
    pred_ours, true = np.array([2, 2, 3, 4]), np.array([3, 3, 4, 1])
    names = level_scores(name_mapping(OURS, HIER)[pred_ours], true, HIER)
    matched = level_scores(mp[pred_ours], true, HIER)
    # names: cluster_2/3 -> wheel, wrong at the leaf level; right at depth 1
    assert names["face_accuracy"] == pytest.approx(1 / 4) and names["level_accuracy"] == pytest.approx([1.0, 1 / 4])
    assert matched["face_accuracy"] == 1.0 and matched["level_accuracy"] == [1.0, 1.0]


# ---------------------------------------------------------------- workspace protocol
def _renamed_workspace(tmp_path):
    """6 synthetic cars, "analysis" outputs = the ground-truth node labels in a copy of the
    ground-truth hierarchy whose leaves are renamed cluster_N (parts nobody named)."""
    import pandas as pd

    from partminer.synth import generate, ground_truth
    from partminer.workspace import Workspace, ingest

    root = generate("car", 6, tmp_path / "repo", seed=0, noise="clean", jobs=1) / "car"
    if not (root / "models").is_dir():
        root = root.parent
    ws = Workspace.create(tmp_path / "ws", "car")
    ingest([root / "models"], ws, jobs=1)
    rows, gh = [], None
    for sid in ws.shape_ids():
        gt = ground_truth(ws.load_shape(sid), root)
        gh = gt.hierarchy
        rows += [{"shape_id": sid, "node": n, "label": int(l), "label_name": "", "confidence": 1.0}
                 for n, l in enumerate(gt.node_label) if l >= 0]
    names = [n if i == 0 or not gh.is_leaf[i] else f"cluster_{i}" for i, n in enumerate(gh.labels)]
    ours = CanonicalHierarchy(names, gh.parent, gh.cluster)
    d = ws.path / "models" / "analysis"
    d.mkdir(parents=True, exist_ok=True)
    ours.save(d / "hierarchy.json")
    pd.DataFrame(rows).to_parquet(d / "labels.parquet", index=False)
    return ws, root, ours, gh


def test_evaluate_groundtruth_names_and_matched_mappings(tmp_path):
    import json

    from typer.testing import CliRunner

    from partminer.cli import app
    from partminer.config import SegmentationConfig
    from partminer.evaluation.segmentation import evaluate_groundtruth, matched_mapping
    from partminer.segmentation.classifier import deepest_known_labels
    from partminer.segmentation.pipeline import train_workspace

    ws, root, ours, gh = _renamed_workspace(tmp_path)
    cfg = SegmentationConfig(epochs=2, faces_per_shape=200, mrf_lambda=0.0, val_fraction=0.0)
    seg = train_workspace(ws, cfg, holdout=0.34, features="basic", progress=False, jobs=1)
    split = json.loads((ws.path / "models" / "segmentation" / "split.json").read_text())
    assert (len(split["train"]), len(split["holdout"])) == (4, 2)
    mp = matched_mapping(ws, root, seg)
    # every renamed leaf seen on a training face maps back to itself; the name mapping
    # sends it to its nearest named ancestor instead
    seen = set()
    from partminer.synth import ground_truth

    for sid in split["train"]:
        s = ws.load_shape(sid)
        gt = ground_truth(s, root)
        b = deepest_known_labels(s.graph.face_node, s.graph.parent, gt.node_label)
        seen |= set(np.unique(b[gh.is_leaf[b]]).tolist())
    assert len(seen) >= 5
    assert all(mp[i] == i for i in seen)
    names = name_mapping(ours, gh)
    assert all(names[i] == gh.parent[i] for i in seen)
    # inner labels map to a leaf below them (or root -> root)
    assert mp[0] == 0 and all(gh.ancestor_matrix[i, mp[i]] for i in range(len(mp)) if not gh.is_leaf[i] and mp[i] >= 0)
    res = evaluate_groundtruth(ws, root, modes=("cc",), segmenter=seg)
    cc = res["modes"]["cc"]
    assert cc["mapping"] == "names" and cc["matched"]["mapping"] == "matched"
    assert res["mapping_train_shapes"] == 4 and res["n_shapes"] == 2
    assert cc["n_faces"] == cc["matched"]["n_faces"] > 0
    assert res["matched_mapping"][f"cluster_{sorted(seen)[0]}"] == gh.labels[sorted(seen)[0]]
    # the same scores recomputed by hand from the held-out predictions
    pred, true = [], []
    for sid in split["holdout"]:
        s = ws.load_shape(sid)
        pred.append(seg.predict(s.bare(), mode="cc").face_label)
        true.append(ground_truth(s, root).face_leaf)
    pred, true = np.concatenate(pred), np.concatenate(true)
    exp_m, exp_n = level_scores(mp[pred], true, gh), level_scores(names[pred], true, gh)
    assert cc["matched"]["face_accuracy"] == exp_m["face_accuracy"] > 0
    assert cc["matched"]["level_accuracy"] == exp_m["level_accuracy"]
    assert cc["face_accuracy"] == exp_n["face_accuracy"] and cc["level_miou"] == exp_n["level_miou"]
    # per ground-truth part, by a loop over the faces
    pm = mp[pred]
    for g in np.unique(true):
        m = true == g
        got = cc["matched"]["per_part"][gh.labels[g]]
        assert got["accuracy"] == pytest.approx(np.mean(pm[m] == g))
        assert got["lost"] == pytest.approx(np.sum(pm[m] != g) / len(true))
    assert set(cc["matched"]["per_part"]) == {gh.labels[g] for g in np.unique(true)}
    # names can only reach the leaf level through a named leaf: none here
    assert cc["face_accuracy"] == 0.0
    # the held-out shapes' own labels (here the ground truth's node labels, renamed), mapped
    # and scored by hand
    own = []
    for sid in split["holdout"]:
        s = ws.load_shape(sid)
        own.append(deepest_known_labels(s.graph.face_node, s.graph.parent, ground_truth(s, root).node_label))
    exp_c = level_scores(mp[np.concatenate(own)], true, gh)
    assert res["own_labels"]["face_accuracy"] == exp_c["face_accuracy"]
    assert res["own_labels"]["level_miou"] == exp_c["level_miou"]
    # a clean repository: every face's node has its true part, so these labels are exact, and
    # above the 2-epoch classifier
    assert res["own_labels"]["face_accuracy"] == 1.0 > cc["matched"]["face_accuracy"]
    assert res["own_labels"]["n_faces"] == cc["n_faces"]
    # the CLI's --json carries both
    r = CliRunner().invoke(app, ["eval", "segmentation", str(ws.path), "--json", "--synth-root", str(root),
                                 "--mode", "cc"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output)
    assert doc["face_accuracy"] == cc["face_accuracy"]
    assert doc["modes"]["cc"]["matched"]["face_accuracy"] == pytest.approx(cc["matched"]["face_accuracy"])
    # the supervised comparison reports the matched mapping too (names never reach a leaf here)
    from partminer.evaluation.segmentation import supervised_curve

    c = supervised_curve(ws, root, ns=(2,), n_shot=2, segmenter=seg)
    assert c["ours_direct"] == 0.0 and c["ours_matched"] > 0.0 and set(c["supervised"]) == {"2"}


def test_cli_train_seg_self_training(tmp_path):
    import json

    from typer.testing import CliRunner

    from partminer.cli import app

    ws, root, ours, gh = _renamed_workspace(tmp_path)
    base = ["train-seg", str(ws.path), "--epochs", "2", "--faces-per-shape", "100", "--features", "basic",
            "--jobs", "1", "--mode", "cc"]
    runner = CliRunner()
    r = runner.invoke(app, base + ["--self-training", "0"])
    assert r.exit_code == 0, r.output
    assert "trained on" in r.output and "self-training round" not in r.output
    model = json.loads((ws.path / "models" / "segmentation" / "model.json").read_text())
    assert model["self_training"] == [] and model["config"]["self_training_rounds"] == 0
    r = runner.invoke(app, base)  # the default: one round
    assert r.exit_code == 0, r.output
    assert "self-training round 1:" in r.output and "self-training round 2" not in r.output
    model = json.loads((ws.path / "models" / "segmentation" / "model.json").read_text())
    (rec,) = model["self_training"]
    assert rec["round"] == 1 and 0 <= rec["outside"] <= rec["changed"] <= 1
    # ground-truth labels are clean: no self-training unless asked for
    r = runner.invoke(app, base + ["--labels", "groundtruth", "--synth-root", str(root)])
    assert r.exit_code == 0, r.output
    model = json.loads((ws.path / "models" / "segmentation" / "model.json").read_text())
    assert model["self_training"] == [] and model["config"]["self_training_rounds"] == 0
    r = runner.invoke(app, base + ["--self-training", "-1"])
    assert r.exit_code != 0 and "self_training_rounds must be >= 0" in r.output
