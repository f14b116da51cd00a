"""HierarchicalSegmenter: fit/predict on toy cars, persistence, export round trips, large meshes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from partminer.config import SegmentationConfig
from partminer.errors import NotFittedError, ValidationError, WorkspaceError
from partminer.io.partnet import read_partnet_json
from partminer.segmentation.segmenter import HierarchicalSegmenter, Segmentation

from ._seg_toy import HIER, toy_car, toy_collection

EXPECTED_TREE = (
    "root\n  body\n  wheel\n    tire\n    rim\n  wheel\n    tire\n    rim\n"
    "  wheel\n    tire\n    rim\n  wheel\n    tire\n    rim"
)


@pytest.fixture(scope="module")
def data():
    return toy_collection(10, seed=0)


@pytest.fixture(scope="module")
def fitted(data):
    cfg = SegmentationConfig(mode="auto", epochs=12, faces_per_shape=2000, patience=4, batch_size=512)
    seg = HierarchicalSegmenter(cfg, features="basic", progress=False)
    return seg.fit([d[0] for d in data], [d[1] for d in data], HIER)


@pytest.fixture(scope="module")
def test_car():
    return toy_car(np.random.default_rng(99), sid="test")


def test_cc_mode_exact_on_toy(fitted, test_car):
    shape, _, gt = test_car
    res = fitted.predict(shape)
    assert isinstance(res, Segmentation) and res.mode == "cc"  # auto: 9 components >= 8
    assert (res.face_label == gt).all()
    assert res.graph.describe(face_count=False) == EXPECTED_TREE
    assert res.node_label.tolist() == [0, 1, 2, 2, 2, 2, 3, 4, 3, 4, 3, 4, 3, 4]  # BFS order
    assert res.face_proba.shape == (shape.mesh.n_faces, 3)
    assert ((res.node_confidence > 0) & (res.node_confidence <= 1 + 1e-9)).all()
    assert res.node_confidence[0] == pytest.approx(1.0)
    res.graph.validate(shape.mesh.n_faces)
    assert set(fitted.lambda_) == {"cc", "face"} and fitted.lambda_["cc"] in SegmentationConfig().lambda_grid


def test_face_mode_and_auto(fitted, test_car):
    shape, _, gt = test_car
    res = fitted.predict(shape.mesh, mode="face")
    # per-face stand-in features are weaker than the component means: rims are the hard part
    assert res.mode == "face" and (res.face_label == gt).mean() > 0.85
    # 9 components >= auto_min_components (8): auto picks cc
    assert fitted.predict(shape, mode="auto").mode == "cc"


def test_save_load_same_prediction(fitted, test_car, tmp_path):
    shape = test_car[0]
    fitted.save(tmp_path / "m")
    doc = json.loads((tmp_path / "m" / "model.json").read_text())
    assert doc["hierarchy"]["labels"] == HIER.labels and doc["features"] == "basic"
    seg2 = HierarchicalSegmenter.load(tmp_path / "m")
    a, b = fitted.predict(shape), seg2.predict(shape)
    np.testing.assert_array_equal(a.face_label, b.face_label)
    np.testing.assert_allclose(a.face_proba, b.face_proba, atol=1e-6)
    assert seg2.lambda_ == fitted.lambda_
    with pytest.raises(WorkspaceError, match="no segmentation model"):
        HierarchicalSegmenter.load(tmp_path / "nothing")


def test_not_fitted_and_bad_input(data):
    seg = HierarchicalSegmenter(features="basic", progress=False)
    with pytest.raises(NotFittedError):
        seg.predict(data[0][0])
    with pytest.raises(ValidationError, match="labels for"):
        seg.fit([data[0][0]], [np.array([0, 1])], HIER)
    with pytest.raises(ValidationError, match="shapes but"):
        seg.fit([data[0][0]], [], HIER)
    with pytest.raises(ValidationError, match="no face has a known label"):
        seg.fit([data[0][0]], [np.full(data[0][0].graph.n_nodes, -1)], HIER)


def test_large_mesh_subsample_path(fitted, test_car):
    shape, _, gt = test_car
    small = HierarchicalSegmenter(fitted.config.replace(max_feature_faces=200), features="basic")
    small.classifier_, small.hierarchy_, small.lambda_ = fitted.classifier_, fitted.hierarchy_, fitted.lambda_
    res = small.predict(shape)
    assert res.info["n_feature_faces"] == 200
    assert (res.face_label == gt).all()
    resf = small.predict(shape, mode="face")
    assert resf.info["n_feature_faces"] == 200 and (resf.face_label == gt).mean() > 0.75
    assert resf.face_proba.shape == (shape.mesh.n_faces, 3)


def test_partnet_json_round_trip(fitted, test_car, tmp_path):
    shape, _, gt = test_car
    res = fitted.predict(shape)
    res.write_json(tmp_path / "result.json")
    doc = json.loads((tmp_path / "result.json").read_text())
    assert doc[0]["name"] == "root" and [c["name"] for c in doc[0]["children"]] == ["body"] + ["wheel"] * 4
    tire = doc[0]["children"][1]["children"][0]
    assert tire["text"] == "Tire" and tire["label_path"] == "root/wheel/tire" and "faces" in tire
    parent, names, face_node = read_partnet_json(tmp_path / "result.json")
    assert parent.tolist() == res.graph.parent.tolist() or len(parent) == res.graph.n_nodes
    assert sorted(names) == sorted(res.graph.name)
    np.testing.assert_array_equal(np.array(names)[face_node], np.array(res.graph.name)[res.graph.face_node])
    res.write_npy(tmp_path / "labels.npy")
    np.testing.assert_array_equal(np.load(tmp_path / "labels.npy"), gt)


def test_glb_export_round_trip(fitted, test_car, tmp_path):
    from partminer.io import read

    shape, _, gt = test_car
    res = fitted.predict(shape)
    res.write_glb(shape.mesh, tmp_path / "seg.glb")
    back = read(tmp_path / "seg.glb")
    assert back.graph.describe(face_count=False) == EXPECTED_TREE
    assert back.mesh.n_faces == shape.mesh.n_faces
    # every leaf of the read tree holds the faces of one ground-truth part type
    names = np.array(back.graph.name, dtype=object)[back.graph.face_node]
    leaf_of_gt = np.array(HIER.labels, dtype=object)[gt]
    # faces are regrouped per node on write; compare the label histograms
    assert sorted(names.tolist()) == sorted(leaf_of_gt.tolist())


def test_app_b_features_fit_predict():
    data = toy_collection(4, seed=3, n_sub=1)
    cfg = SegmentationConfig(epochs=3, faces_per_shape=300, mrf_lambda=0.3)
    seg = HierarchicalSegmenter(cfg, features="app_b", progress=False)
    seg.fit([d[0] for d in data], [d[1] for d in data], HIER)
    assert set(seg.classifier_.feature_dims_) == {"curvature", "lpca", "lvar", "si", "sc", "dd", "pp", "pn"}
    res = seg.predict(data[0][0])
    assert res.face_label.shape == (data[0][0].mesh.n_faces,) and seg.lambda_ == {"cc": 0.3}


def test_cli_segment_formats_and_bad_input(fitted, test_car, tmp_path):
    from typer.testing import CliRunner

    from partminer.cli import app
    from partminer.io import read, write_glb
    from partminer.workspace import Workspace

    ws = Workspace.create(tmp_path / "ws", "car")
    fitted.save(ws.model_dir("segmentation"))
    shape = test_car[0]
    inp = tmp_path / "car.glb"
    write_glb(shape, inp)  # has a scene graph: segment ignores it
    run = CliRunner().invoke
    for fmt in ("glb", "json", "npy"):
        r = run(app, ["segment", str(inp), "-w", str(ws.path), "-o", str(tmp_path / "out"), "--format", fmt])
        assert r.exit_code == 0, r.output
    back = read(tmp_path / "out" / "car.seg.glb")
    assert back.graph.describe(face_count=False) == EXPECTED_TREE
    assert json.loads((tmp_path / "out" / "car.seg.json").read_text())[0]["name"] == "root"
    assert np.load(tmp_path / "out" / "car.seg.npy").shape == (shape.mesh.n_faces,)
    bad = tmp_path / "broken.glb"
    bad.write_bytes(b"glTF not really")
    r = run(app, ["segment", str(bad), "-w", str(ws.path), "-o", str(tmp_path / "o2.glb")])
    assert r.exit_code == 1 and str(bad) in r.output
    r = run(app, ["segment", str(inp), "-w", str(tmp_path / "ws"), "-o", str(tmp_path / "o3.glb"), "--format", "obj"])
    assert r.exit_code != 0


# ---------------------------------------------------------------- polygon-soup input
def _soup_side(o, u, v, out, n, shift):
    """n x n triangles of a box side, each touching its neighbours at corners only."""
    i, j = (a.ravel() for a in np.meshgrid(np.arange(n), np.arange(n), indexing="ij"))

    def P(a, b):
        return o + out * shift + (a / n)[:, None] * u + (b / n)[:, None] * v

    a, b, c = P(i, j), P(i, j + 1), P(i + 1, j)
    if np.dot(np.cross(v, u), out) < 0:  # outward normals, as the training boxes
        b, c = c, b
    return np.stack([a, b, c], 1)


def _soup_box(lo, hi, n=4, shift=0.005):
    """A box exported as a soup: six sides shifted ``shift`` apart, faces share no edge."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    d = hi - lo
    tris = []
    for ax in range(3):
        e = np.eye(3)
        u, v = e[(ax + 1) % 3] * d[(ax + 1) % 3], e[(ax + 2) % 3] * d[(ax + 2) % 3]
        for side in (0, 1):
            o = lo.copy()
            o[ax] = hi[ax] if side else lo[ax]
            tris.append(_soup_side(o, u, v, e[ax] * (1 if side else -1), n, shift))
    return np.concatenate(tris)


def test_polygon_soup_gives_one_node_per_part(fitted):
    """car_00034.glb: 557 components whose faces touch only at corners, patches shifted
    slightly apart -> 3480 labeled parts. Now: one node per adjacent same-label group."""
    from partminer.scene import Mesh

    rng = np.random.default_rng(99)
    parts = [((-1, 0.3, -2), (1, 1, 2))]
    for x in (-1.2, 1.0):
        for z in (-1.5, 1.0):
            parts.append(((x, 0, z), (x + 0.2, 0.5, z + 0.5)))
            rx = (x + 0.2, x + 0.25) if x > 0 else (x - 0.05, x)
            parts.append(((rx[0], 0.1, z + 0.1), (rx[1], 0.4, z + 0.4)))
    T = np.concatenate([_soup_box(np.array(lo) + rng.normal(0, 0.03, 3),
                                  np.array(hi) + rng.normal(0, 0.03, 3)) for lo, hi in parts])
    mesh = Mesh(T.reshape(-1, 3), np.arange(3 * len(T)).reshape(-1, 3))
    assert (mesh.n_faces, mesh.n_components, len(mesh.face_adjacency)) == (864, 54, 0)
    res = fitted.predict(mesh, mode="cc")
    assert res.graph.describe(face_count=False) == EXPECTED_TREE
    assert res.graph.n_nodes == 14
    res.graph.validate(mesh.n_faces)


def test_training_features_in_parallel_are_deterministic(data, test_car):
    """jobs=2 (process pool) and jobs=1 (in-process) give the same model."""
    cfg = SegmentationConfig(epochs=2, faces_per_shape=300, batch_size=512, mrf_lambda=0.3)
    a = HierarchicalSegmenter(cfg, features="basic", progress=False).fit(
        [d[0] for d in data[:6]], [d[1] for d in data[:6]], HIER, jobs=1)
    b = HierarchicalSegmenter(cfg, features="basic", progress=False).fit(
        [d[0] for d in data[:6]], [d[1] for d in data[:6]], HIER, jobs=2)
    np.testing.assert_array_equal(a.classifier_.A_, b.classifier_.A_)
    pa, pb = a.predict_proba(test_car[0]), b.predict_proba(test_car[0])
    np.testing.assert_array_equal(pa, pb)


def test_component_pseudo_labels_against_a_loop(fitted, data):
    from partminer.segmentation.segmenter import component_pseudo_labels

    shape = data[0][0]
    rng = np.random.default_rng(3)
    fi = np.sort(rng.choice(shape.mesh.n_faces, 300, replace=False))
    X = fitted.face_features(shape.mesh, fi)
    comp = shape.mesh.face_cc[fi] * 7 + 5  # any integer ids
    got = component_pseudo_labels(fitted.classifier_, X, comp)
    P = fitted.classifier_.predict_proba(X)
    want = np.empty(len(fi), np.int64)
    for c in np.unique(comp):  # naive reference: mean probability of the component's faces
        m = comp == c
        want[m] = fitted.classifier_.leaves_[int(np.argmax(P[m].mean(axis=0)))]
    assert got.tolist() == want.tolist()
    assert set(got.tolist()) <= set(HIER.leaves.tolist())


def test_self_training_round(data, test_car):
    cfg = SegmentationConfig(mode="cc", epochs=12, faces_per_shape=2000, batch_size=512,
                             val_fraction=0.0, mrf_lambda=0.0, self_training_rounds=1)
    seg = HierarchicalSegmenter(cfg, features="basic", progress=False)
    seg.fit([d[0] for d in data], [d[1] for d in data], HIER)
    (rec,) = seg.self_training_
    # every face is a training face; exactly the faces labeled with the inner 'wheel' (8 of
    # the 9 equal boxes in the 5 shapes with unsplit wheels) get a leaf, every other keeps its
    inner = np.mean(np.concatenate([d[1][d[0].graph.face_node] == 2 for d in data]))
    assert inner == pytest.approx(4 / 9)
    assert rec["round"] == 1 and rec["changed"] == pytest.approx(inner)
    assert rec["outside"] == 0.0  # each became a leaf below 'wheel'; no label was contradicted
    shape, _, gt = test_car
    assert (seg.predict(shape).face_label == gt).all()
    with pytest.raises(Exception, match="self_training_rounds"):
        SegmentationConfig(self_training_rounds=-1)
