"""Metrics (exact values), the analysis experiments on a toy repository, and the workspace
pipeline (run_analysis, CLI analyze / hierarchy / eval analysis) on tiny GLB files."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from sklearn.metrics import normalized_mutual_info_score

from partminer.analysis import PartData
from partminer.config import AnalysisConfig
from partminer.evaluation import metrics
from partminer.evaluation.protocols import (
    holdout_split, nmi_experiment, tag_accuracy_experiment, tag_folds, tag_frequency_table,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _analysis_toy import TOY_TAGS, toy_repository  # noqa: E402
from conftest import boxes_shape  # noqa: E402


# ---------------------------------------------------------------------------- metrics
def test_accuracy_and_matched_accuracy():
    assert metrics.accuracy([1, 2, 3, 4], [1, 2, 0, 4]) == 0.75
    assert metrics.accuracy([1, 2, 3], [1, -1, 0], ignore=-1) == 0.5
    # labels 7 -> 1, 8 -> 2 one-to-one; 9 unmatched (2 is taken) counts as wrong
    assert metrics.matched_accuracy([7, 7, 8, 8, 9], [1, 1, 2, 2, 2]) == 0.8
    assert metrics.match_labels([7, 7, 8, 8, 9], [1, 1, 2, 2, 2]) == {7: 1, 8: 2}


def test_nmi_exact_and_equal_to_sklearn():
    assert metrics.nmi([0, 0, 1, 1], [5, 5, 3, 3]) == pytest.approx(1.0)
    assert metrics.nmi([0, 1, 0, 1], [0, 0, 1, 1]) == pytest.approx(0.0)
    assert metrics.nmi([0, 0, 0], [1, 2, 3]) == 0.0
    rng = np.random.default_rng(0)
    a, b = rng.integers(0, 4, 200), rng.integers(0, 3, 200)
    b[:100] = a[:100] % 3
    assert metrics.nmi(a, b) == pytest.approx(
        normalized_mutual_info_score(a, b, average_method="geometric"), abs=1e-12)


def test_parent_recovery_exact():
    # GT: 0 root, 1 body, 2 wheel, 3 hub (child of wheel); learned: 0 root, 1 wheel', 2 hub', 3 body'
    share, per = metrics.parent_recovery([-1, 0, 0, 2], [-1, 0, 0, 0], {1: 3, 2: 1, 3: 2})
    assert per == {1: True, 2: True, 3: False} and share == pytest.approx(2 / 3)


def test_tag_frequency_exact():
    si = np.array([0, 0, 1, 1, 2, 2, 3])
    tg = np.array([-1, 0, -1, 1, 0, 0, -1])
    np.testing.assert_allclose(metrics.tag_frequency(si, tg, 3), [50.0, 25.0, 0.0])


def test_tag_folds():
    assert tag_folds(1) == []
    assert tag_folds(2) == [[0, 1]]
    assert tag_folds(3) == [[1, 2], [0, 2], [0, 1]]
    f = tag_folds(7, seed=0)
    assert len(f) == 3 and sorted(sum(f, [])) == list(range(7)) and min(map(len, f)) >= 2
    for n in range(4, 12):  # a partition of the tags into folds of >= 2 tags
        f = tag_folds(n, seed=0)
        assert sorted(sum(f, [])) == list(range(n)) and min(map(len, f)) >= 2, (n, f)
    f = tag_folds(4, seed=0)
    assert sorted(sum(f, [])) == [0, 1, 2, 3] and min(map(len, f)) >= 2


# ---------------------------------------------------------------------------- experiments
def _toy_data(n=24, seed=0):
    feats, si, par, tg, typ = toy_repository(n, seed=seed)
    nodes = np.concatenate([np.arange((si == s).sum()) for s in np.unique(si)])
    return PartData(feats, si, par, tg, nodes, [f"s{i}" for i in range(n)], list(TOY_TAGS)), typ


#: the paper's settings, fewer epochs
CFG = AnalysisConfig(n_clusters=4, n_epochs=10)


def test_tag_accuracy_experiment_on_toy():
    data, typ = _toy_data()
    res = tag_accuracy_experiment(data, CFG, seed=0)
    tagged = np.flatnonzero(data.tags >= 0)
    assert res["n_heldout"] == round(0.3 * len(tagged))
    # every toy part type is geometrically distinct: every NN row, the fitted labeling and
    # the supervised reference are perfect
    for row in ("lfd", "x", "no_ec", "no_em", "ours", "ours_label", "supervised_rf"):
        assert res[row] == 1.0, row
    # without Em, nothing ties the never-named spoiler's cluster down; it may cost accuracy
    assert 0.5 < res["no_em_label"] <= res["ours_label"]
    # chance = sum_t q_t p_t, recomputed from the same held-out split
    rng = np.random.default_rng(0)
    held = rng.choice(tagged, res["n_heldout"], replace=False)
    train = np.setdiff1d(tagged, held)
    q = np.bincount(data.tags[train], minlength=3) / len(train)
    p = np.bincount(data.tags[held], minlength=3) / len(held)
    assert res["chance"] == pytest.approx(float((q * p).sum()))


def test_nmi_experiment_and_frequency_on_toy():
    data, typ = _toy_data()
    res = nmi_experiment(data, CFG, seed=0, rows=("chance", "lfd", "ours"))
    # 3 tags: every pair of them is tested once, with the third as the only training tag
    assert res["folds"] == [["wheel", "hub"], ["body", "hub"], ["body", "wheel"]]
    assert res["lfd"] == pytest.approx(1.0) and res["ours"] == pytest.approx(1.0)
    assert res["chance"] < 0.2
    from partminer.analysis.em import PartAnalyzer

    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = PartAnalyzer(**CFG.to_dict()).fit(data.features, data.shape_index, data.parent,
                                             data.tags, data.tag_names)
    freq = tag_frequency_table(data, m)
    init = metrics.tag_frequency(data.shape_index, data.tags, 3)
    assert {t: v["init"] for t, v in freq.items()} == {t: round(float(init[i]), 2)
                                                      for i, t in enumerate(TOY_TAGS)}
    # after the analysis every shape has a body, wheels and hubs
    assert all(v["final"] == 100.0 for v in freq.values())


# ---------------------------------------------------------------------------- workspace + CLI
def _toy_car(i, rng):
    w = 0.3 + 0.05 * rng.random()
    boxes = [((-1, 0.2, -2), (1, 1, 2)),                      # body
             ((-0.8, 1, 1.6), (0.8, 1.2 + 0.1 * rng.random(), 1.9))]  # spoiler
    for x in (-1.2, 1.0):
        for z in (-1.5, 1.0):
            boxes.append(((x, 0, z), (x + 0.2, w, z + 0.5)))  # wheels
    names = ["car", "body", "Object" if i % 2 else None] + (
        ["wheel_fl", "wheel_fr", "Mesh.3", "Mesh.4"] if i % 3 else ["Mesh.1", "wheel", "Mesh.3", "tire"])
    if i % 4 == 0:
        names[1] = "Box01"
    return boxes_shape(boxes, [-1, 0, 1, 0, 0, 0, 0], names, [1, 2, 3, 4, 5, 6], shape_id=f"car{i}")


@pytest.fixture(scope="module")
def toy_workspace(tmp_path_factory):
    pytest.importorskip("partminer.workspace")
    from partminer import io as pio
    from partminer.features.part import compute_part_features
    from partminer.tags import TagDictionary, apply_tags
    from partminer.workspace import Workspace, ingest

    root = tmp_path_factory.mktemp("ana")
    rng = np.random.default_rng(0)
    for i in range(12):
        pio.write_glb(_toy_car(i, rng), root / "models" / f"car{i}.glb") if (root / "models").mkdir(
            exist_ok=True) is None else None
    ingest([root / "models"], root / "ws", jobs=1, category="car", progress=False)
    ws = Workspace.open(root / "ws")
    compute_part_features(ws, jobs=1, progress=False)
    apply_tags(ws, TagDictionary({"body": ["body"], "wheel": ["wheel", "tire"]}, category="car"))
    return root / "ws"


def test_run_analysis_writes_outputs(toy_workspace):
    import pandas as pd

    from partminer.analysis import load_analysis, run_analysis
    from partminer.analysis.hierarchy import CanonicalHierarchy

    seen = []
    model = run_analysis(toy_workspace, CFG.replace(n_clusters=3, n_epochs=12), seed=0,
                         callback=lambda e, r: seen.append(e))
    assert seen == list(range(1, 13))
    out = toy_workspace / "models" / "analysis"
    for f in ("model.json", "weights.pt", "hierarchy.json", "labels.parquet", "run_analysis.json"):
        assert (out / f).is_file(), f
    h = CanonicalHierarchy.load(out / "hierarchy.json")
    assert h == model.hierarchy_
    labels = pd.read_parquet(out / "labels.parquet")
    assert list(labels.columns) == ["shape_id", "node", "label", "label_name", "confidence"]
    assert len(labels) == 12 * 7
    # every wheel node (nodes 3..6) is labeled wheel, every body (node 1) body
    assert set(labels[labels.node >= 3].label_name) == {"wheel"}
    assert set(labels[labels.node == 1].label_name) == {"body"}
    assert set(labels[labels.node == 0].label_name) == {"root"}
    names = h.labels
    par = {names[i]: names[h.parent[i]] for i in range(1, len(names))}
    spoiler = set(labels[labels.node == 2].label_name)
    assert len(spoiler) == 1 and next(iter(spoiler)).startswith("cluster_")
    assert par == {"body": "root", "wheel": "root", next(iter(spoiler)): "body"}
    rec = json.loads((out / "run_analysis.json").read_text())
    assert rec["seed"] == 0 and rec["config"]["n_clusters"] == 3
    assert rec["whole_as_root"] is True and rec["n_whole_nodes"] == 0  # no wrappers in the toy
    m2, lab2 = load_analysis(toy_workspace)
    assert m2.hierarchy_ == model.hierarchy_ and lab2.equals(labels)


def test_cli_analyze_hierarchy(toy_workspace):
    from typer.testing import CliRunner

    from partminer.cli import app

    r = CliRunner().invoke(app, ["analyze", str(toy_workspace), "--epochs", "6", "--clusters", "3"])
    assert r.exit_code == 0, r.output
    assert r.output.count("epoch ") == 6 and "Ec=" in r.output and "Em=" in r.output
    r = CliRunner().invoke(app, ["hierarchy", str(toy_workspace)])
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert lines[0] == "root  (12 parts)"
    assert "  body  (12 parts)" in lines and "  wheel  (48 parts)" in lines
    rec = toy_workspace / "models" / "analysis" / "run_analysis.json"
    assert json.loads(rec.read_text())["whole_as_root"] is True
    r = CliRunner().invoke(app, ["analyze", str(toy_workspace), "--epochs", "1", "--clusters", "3",
                                 "--keep-whole-nodes"])
    assert r.exit_code == 0, r.output
    assert json.loads(rec.read_text())["whole_as_root"] is False
    assert json.loads(rec.read_text())["config"]["fragments"] == "inherit"
    r = CliRunner().invoke(app, ["analyze", str(toy_workspace), "--epochs", "1", "--clusters", "3",
                                 "--fit-fragments"])
    assert r.exit_code == 0, r.output
    assert json.loads(rec.read_text())["config"]["fragments"] == "fit"
    assert json.loads(rec.read_text())["config"]["hierarchy_rule"] == "conditional"
    # each flag of a rule after the fit: what the run's config holds (the other rules at their defaults)
    for flag, want in [
        ("--paper-tree", {"hierarchy_rule": "paper", "nest_share": None, "alike_overlap": None,
                          "position_split": None, "sibling_split": None, "height_split": None}),
        ("--no-alike-merge", {"hierarchy_rule": "conditional", "nest_share": 0.25, "alike_overlap": None,
                              "position_split": 0.25}),
        ("--no-position-split", {"position_split": None, "alike_overlap": 0.5, "merge_min_rate": 0.2,
                                 "sibling_split": 0.9}),
        ("--no-sibling-split", {"sibling_split": None, "position_split": 0.25}),
        ("--no-height-split", {"height_split": None, "sibling_split": 0.9}),
        ("--merge-any-rate", {"merge_min_rate": None, "merge_tagged": True, "fragment_min_overlap": 1.5,
                              "match_min_share": 0.25}),
        ("--match-any-share", {"match_min_share": None, "merge_min_rate": 0.2}),
        ("--fragments-by-count", {"fragment_min_overlap": None, "fragment_min_children": 8}),
    ]:
        r = CliRunner().invoke(app, ["analyze", str(toy_workspace), "--epochs", "1", "--clusters", "3", flag])
        assert r.exit_code == 0, (flag, r.output)
        cfg = json.loads(rec.read_text())["config"]
        assert {k: cfg[k] for k in want} == want, flag
    r = CliRunner().invoke(app, ["analyze", str(toy_workspace / "nope")])
    assert r.exit_code == 2 and "error" in r.output


@pytest.mark.slow
def test_cli_eval_analysis_json(toy_workspace):
    from typer.testing import CliRunner

    from partminer.cli import app

    r = CliRunner().invoke(app, ["eval", "analysis", str(toy_workspace), "--json", "--epochs", "4"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.output)
    assert res["category"] == "car"
    for key in ("tag_accuracy", "nmi"):
        assert set(res[key]) >= {"chance", "lfd", "x", "no_ec", "no_em", "ours"}
    assert set(res["tag_frequency"]) == {"body", "wheel"}
    assert res["tag_frequency"]["wheel"]["final"] == 100.0
    assert {"ours_label", "no_em_label", "supervised_rf"} <= set(res["tag_accuracy"])
    r = CliRunner().invoke(app, ["eval", "analysis", str(toy_workspace), "--epochs", "4"])
    assert r.exit_code == 0, r.output
    assert "labeling of the collection (argmax label): ours " in r.output
    assert r.output.splitlines()[1].split() == ["row", "tag", "acc", "NMI"]


def test_purity_many_to_one_against_naive():
    from partminer.evaluation.metrics import purity

    pred = np.array([0, 0, 0, 1, 1, 2, 2, 2, 2])
    true = np.array([5, 5, 1, 1, 1, 5, 5, 0, 5])
    # cluster 0 -> 5 (2 of 3), cluster 1 -> 1 (2 of 2), cluster 2 -> 5 (3 of 4): 7 of 9
    assert purity(pred, true) == 7 / 9
    rng = np.random.default_rng(0)
    p, t = rng.integers(0, 7, 200), rng.integers(0, 4, 200)
    naive = sum(max(int(((p == c) & (t == g)).sum()) for g in range(4)) for c in range(7)) / 200
    assert purity(p, t) == naive


def test_oracle_parent_recovery_by_hand():
    from partminer.analysis.hierarchy import CanonicalHierarchy
    from partminer.evaluation.protocols import oracle_parent_recovery

    h = CanonicalHierarchy(["root", "body", "roof", "wheel"], [-1, 0, 1, 0])
    # two deep shapes (root > body > roof, root > wheel), three flat ones (root > roof, wheel)
    parent, label = [], []
    for _ in range(2):
        o = len(parent)
        parent += [-1, o, o + 1, o]
        label += [0, 1, 2, 3]
    for _ in range(3):
        o = len(parent)
        parent += [-1, o, o]
        label += [0, 2, 3]
    # M column of roof: body 2, root 3 -> the paper's tree puts roof under the root
    assert oracle_parent_recovery(label, parent, h, 1.0) == pytest.approx(2 / 3)
    assert oracle_parent_recovery(label, parent, h, 0.1) == 1.0


def test_tag_truth_by_hand():
    from partminer.analysis.hierarchy import CanonicalHierarchy
    from partminer.evaluation.protocols import tag_truth

    h = CanonicalHierarchy(["root", "body", "wheel", "tire", "gas_tank"], [-1, 0, 0, 2, 1])
    # nodes: root, tire tagged wheel (coarse, true), tire tagged tire, wheel tagged tire (too
    # fine: false), tire tagged body (wrong), gas_tank tagged gastank (separators ignored),
    # untagged wheel, a node mixing parts tagged wheel
    names = ["wheel", "tire", "body", "gastank"]
    tags = np.array([-1, 0, 1, 1, 2, 3, -1, 0])
    gt = np.array([0, 3, 3, 2, 3, 4, 2, -1])
    n = len(tags)
    data = PartData({"x": np.zeros((n, 1), np.float32)}, np.zeros(n, np.int64),
                    np.array([-1] + [0] * (n - 1)), tags, np.arange(n), ["s0"], names)
    assert tag_truth(data, gt, h).tolist() == [False, True, True, False, False, True, False, False]


def test_tag_accuracy_right_tags_and_nmi_ground_truth_on_toy():
    data, typ = _toy_data()
    tagged = np.flatnonzero(data.tags >= 0)
    right = np.zeros(len(data), bool)
    right[tagged[::2]] = True  # every other tagged part counts as rightly tagged
    res = tag_accuracy_experiment(data, CFG, seed=0, rows=("chance", "x"), supervised=False,
                                  tag_right=right)
    _, held = holdout_split(data.tags, 0)
    assert res["heldout_tag_noise"] == pytest.approx(1 - right[held].mean())
    assert res["right_tags"]["n"] == int(right[held].sum())
    assert res["right_tags"]["x"] == 1.0 and res["x"] == 1.0
    # NMI against a ground truth equal to the part types = NMI against the tags here (1.0)
    gt = np.where(data.parent >= 0, typ + 1, 0)
    out = nmi_experiment(data, CFG, seed=0, rows=("chance", "lfd"), gt_label=gt)
    assert out["ground_truth"]["lfd"] == pytest.approx(1.0)
    assert out["ground_truth"]["chance"] < 0.2


def test_whole_object_nodes_take_the_root_label(tmp_path):
    """Wrapper nodes holding every face of their shape are the whole object: left out of the
    analysis arrays, their children re-hung from the root, the root label in the outputs."""
    pytest.importorskip("partminer.workspace")
    import warnings

    from partminer import io as pio
    from partminer.analysis import collect_part_data, labels_frame
    from partminer.analysis.em import PartAnalyzer
    from partminer.features.part import compute_part_features
    from partminer.tags import TagDictionary, apply_tags
    from partminer.workspace import Workspace, ingest

    body, wheel = ((-1, 0.2, -2), (1, 1, 2)), ((-1.2, 0, -1.5), (-1, 0.4, -1))
    (tmp_path / "m").mkdir()
    # shape a: Scene > Sketchfab_model > root > {body, wheel}; shape b: car > {body, wheel}
    pio.write_glb(boxes_shape([body, wheel], [-1, 0, 1, 2, 2],
                              ["Scene", "Sketchfab_model", "root", "body", "wheel"], [3, 4],
                              shape_id="a"), tmp_path / "m" / "a.glb")
    pio.write_glb(boxes_shape([body, wheel], [-1, 0, 0], ["car", "body", "wheel"], [1, 2],
                              shape_id="b"), tmp_path / "m" / "b.glb")
    ingest([tmp_path / "m"], tmp_path / "ws", jobs=1, category="car", progress=False)
    ws = Workspace.open(tmp_path / "ws")
    compute_part_features(ws, jobs=1, progress=False)
    apply_tags(ws, TagDictionary({"body": ["body"], "wheel": ["wheel"]}, category="car"))
    nodes = ws.nodes_table()
    ids = ws.shape_ids()
    ia = [i for i, s in enumerate(ids) if nodes[nodes.shape_id == s].shape[0] == 5][0]
    full = collect_part_data(ws, whole_as_root=False)
    data = collect_part_data(ws, whole_as_root=True)
    assert len(full) == 8 and len(data) == 6
    assert data.whole_nodes.tolist() == [[ia, 1], [ia, 2]]
    a = data.shape_index == ia
    assert data.node[a].tolist() == [0, 3, 4]
    root = np.flatnonzero(a)[0]
    assert data.parent[a].tolist() == [-1, root, root]
    assert data.tag_names == ["body", "wheel"]
    assert data.tags[a].tolist() == [-1, 0, 1]
    for g, v in data.features.items():  # the kept rows, unchanged
        np.testing.assert_array_equal(v[a], full.features[g][full.shape_index == ia][[0, 3, 4]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = PartAnalyzer(n_clusters=2, n_epochs=2, warmup_steps=20).fit(
            data.features, data.shape_index, data.parent, data.tags, data.tag_names)
    fr = labels_frame(m, data)
    assert len(fr) == 8
    fa = fr[fr.shape_id == ids[ia]]
    assert fa.node.tolist() == [0, 1, 2, 3, 4]
    assert fa.label_name.tolist()[:3] == ["root", "root", "root"]
    assert fa.confidence.tolist()[:3] == [1.0, 1.0, 1.0]
    # the default leaves the wrappers out; a model fitted so cannot be scored on all nodes
    default = collect_part_data(ws)
    assert len(default) == 6 and default.whole_nodes.tolist() == [[ia, 1], [ia, 2]]
    from partminer.evaluation.protocols import tag_frequency_table

    assert set(tag_frequency_table(default, m)) == {"body", "wheel"}
    with pytest.raises(ValueError, match="labels 6 nodes but the data has 8"):
        tag_frequency_table(full, m)


def test_cli_eval_analysis_prints_ground_truth_rows(monkeypatch, tmp_path):
    from typer.testing import CliRunner

    import partminer.evaluation.protocols as prot
    from partminer.cli import app

    rows = {"chance": 0.1, "lfd": 0.5, "x": 0.6, "no_ec": 0.7, "no_em": 0.75, "ours": 0.8}
    res = {"category": "car", "n_shapes": 3, "n_nodes": 9, "n_tagged": 4,
           "tag_accuracy": {**rows, "ours_label": 0.5, "no_em_label": 0.4, "supervised_rf": 0.9,
                            "heldout_tag_noise": 0.25,
                            "right_tags": {"n": 3, **rows, "ours": 0.875, "ours_label": 0.625}},
           "nmi": {**rows, "ground_truth": {"x": 0.5, "ours": 0.625}},
           "tag_frequency": {}}
    monkeypatch.setattr(prot, "evaluate_analysis", lambda *a, **k: res)
    r = CliRunner().invoke(app, ["eval", "analysis", str(tmp_path)])
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert ("held-out tags wrong by the ground truth: 0.250; on the 3 rightly tagged: chance 0.100, "
            "lfd 0.500, x 0.600, no_ec 0.700, no_em 0.750, ours 0.875, ours_label 0.625") in lines
    assert "NMI against the ground-truth labels: x 0.500, ours 0.625" in lines


def test_oracle_parent_recovery_both_rules():
    from partminer.analysis.hierarchy import CanonicalHierarchy
    from partminer.evaluation.protocols import oracle_parent_recovery

    # ground truth: root -> body -> {roof, door}; 4 shapes with the body node, 6 flat ones
    gt = CanonicalHierarchy(["root", "body", "roof", "door"], [-1, 0, 1, 1])
    label, parent, shape = [], [], []
    for s, deep in enumerate([True] * 4 + [False] * 6):
        base = len(label)
        label += [0, 1, 2, 3] if deep else [0, 2, 3]
        parent += [-1, base, base + 1, base + 1] if deep else [-1, base, base]
        shape += [s] * (4 if deep else 3)
    label, parent = np.array(label), np.array(parent)
    # the paper's tree hangs roof and door from the root (6 of 10): body right, 1 of 3
    assert oracle_parent_recovery(label, parent, gt) == pytest.approx(1 / 3)
    assert oracle_parent_recovery(label, parent, gt, rule="conditional", shape_index=shape) == 1.0
    # leaving the deep shapes' doors out: door is then only under the root
    keep = ~((label == 3) & (parent >= 0) & (label[np.maximum(parent, 0)] == 1))
    assert oracle_parent_recovery(label, parent, gt, rule="conditional", shape_index=shape,
                                  keep=keep) == pytest.approx(2 / 3)
    with pytest.raises(ValueError, match="shape_index"):
        oracle_parent_recovery(label, parent, gt, rule="conditional")
