"""Tests of partminer.synth: geometry kernels, grammars, authors, the generator and ground truth."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from partminer import geometry as G
from partminer.scene import Mesh, SceneGraph, Shape
from partminer.synth import CATEGORIES, GRAMMARS, generate, ground_truth, make_shape, node_labels
from partminer.synth import geometry as sg
from partminer.synth.authors import carried_tags, make_authors, pick_author
from partminer.synth.generate import measure_tags, prune_empty

# Table tab:labelfrequency, "Init" column (percent of shapes)
PAPER_INIT = {
    "car": {"wheel": 17.4, "mirror": 6.9, "window": 9.5, "fender": 1.1, "bumper": 15.2, "roof": 2.4, "exhaust": 7.2,
            "floor": 2.6, "trunk": 4.5, "door": 19.9, "spoiler": 2.8, "rim": 4.1, "headlight": 14.6, "hood": 12.2,
            "tire": 5.3},
    "airplane": {"wing": 5.9, "engine": 5.5, "body": 2.3, "tail": 1.5, "missile": 0.4},
    "chair": {"arm": 1.5, "leg": 3.6, "back": 0.9, "seat": 2.4, "wheel": 1.4},
    "table": {"top": 1.9, "leg": 6.4},
    "sofa": {"backpillow": 4.7, "seat": 2.7, "feet": 3.1},
    "rifle": {"barrel": 1.2, "bipod": 1.7, "scope": 3.2, "stock": 3.2},
    "bus": {"seat": 4.8, "wheel": 8.3, "mirror": 1.7},
    "guitar": {"neck": 3.1, "body": 0.8},
    "motorbike": {"seat": 23.5, "engine": 21.7, "gastank": 14.6, "exhaust": 1.8, "handle": 8.9, "wheel": 41.6},
}


# ---------------------------------------------------------------------------- geometry kernels
def _naive_grid_faces(nu, nv, wrap):
    cols = nu if wrap else nu + 1
    out = []
    for j in range(nv):
        for i in range(nu):
            a = j * cols + i
            b = j * cols + ((i + 1) % cols if wrap else i + 1)
            out.append((a, b, b + cols, a + cols))
    t1 = [(a, b, d) for a, b, d, c in out]
    t2 = [(a, d, c) for a, b, d, c in out]
    return np.array(t1 + t2)


@pytest.mark.parametrize("nu,nv,wrap", [(1, 1, False), (3, 2, False), (5, 1, True), (4, 3, True)])
def test_grid_faces_matches_naive(nu, nv, wrap):
    assert np.array_equal(sg.grid_faces(nu, nv, wrap), _naive_grid_faces(nu, nv, wrap))


def test_concat_matches_naive():
    comps = [sg.box((1, 1, 1)), sg.cylinder(0.3, 1, 6), sg.torus(1, 0.2, 5, 4)]
    v, f, c = sg.concat(comps)
    off, fs, cs = 0, [], []
    for k, (vv, ff) in enumerate(comps):
        fs.append(ff + off)
        cs += [k] * len(ff)
        off += len(vv)
    assert np.array_equal(f, np.concatenate(fs))
    assert np.array_equal(c, cs)
    assert np.array_equal(v, np.concatenate([x[0] for x in comps]))


@pytest.mark.parametrize("name,comp,n_faces", [
    ("box", sg.box((1, 2, 3), (2, 3, 4)), 2 * 2 * (3 * 4 + 2 * 4 + 2 * 3)),
    ("rounded box", sg.box((1, 2, 3), (4, 4, 4), 0.5), 2 * 6 * 16),
    ("lathe", sg.lathe([0, 1, 1, 0], [0, 0, 1, 1], 12), 12 * 2 + 2 * 12),
    ("cylinder", sg.cylinder(1, 2, 10, 3), 2 * 10 * 3 + 2 * 10),
    ("ellipsoid", sg.ellipsoid((1, 2, 1), 12), 2 * 12 * 4 + 2 * 12),
    ("torus", sg.torus(1, 0.3, 16, 8), 2 * 16 * 8),
    ("tube", sg.tube([[0, 0, 0], [1, 0, 0], [1, 1, 0]], 0.1, 8), 2 * 8 * 2 + 2 * 8),
    ("extrude", sg.extrude(np.c_[np.cos(np.arange(20) * 0.314), np.sin(np.arange(20) * 0.314)], 0.3, 2), 2 * 20 * 2 + 2 * 20),
])
def test_primitive_is_one_clean_component(name, comp, n_faces):
    v, f = comp
    assert f.shape == (n_faces, 3)
    assert f.min() == 0 and f.max() == len(v) - 1
    assert G.connected_components(v, f).max() == 0, name
    assert (G.face_areas(v, f) > 1e-12).all(), name
    _, dropped = G.drop_bad_faces(f, v)
    assert dropped == {"degenerate": 0, "duplicate": 0}


def test_box_size_and_rotation():
    v, _ = sg.box((2, 4, 6), (1, 1, 1))
    assert np.allclose(v.min(0), [-1, -2, -3]) and np.allclose(v.max(0), [1, 2, 3])
    r = sg.rotation("z", np.pi / 2)
    assert np.allclose(r @ [0, 1, 0], [-1, 0, 0])
    v2, _ = sg.place((v, None), (1, 0, 0), r)
    assert np.allclose(v2.min(0), [-1, -1, -3]) and np.allclose(v2.max(0), [3, 1, 3])


# ---------------------------------------------------------------------------- grammars
@pytest.mark.parametrize("category", CATEGORIES)
def test_grammar_has_paper_tags_and_unnamed_parts(category):
    g = GRAMMARS[category]
    assert g.init == PAPER_INIT[category]
    h = g.hierarchy()
    assert h.labels[0] == "root" and len(h.labels) == len(g.parts) + 1
    d = g.dictionary()
    for p in g.parts:
        if p.tag:
            assert p.tag in d.tags
            assert d.tag_of(p.names[0]) == p.tag, (category, p.names[0])  # canonical word maps
    assert sum(p.never_named for p in g.parts) >= 2
    foreign = [w for p in g.parts if p.tag for ws in p.foreign.values() for w in ws]
    assert sum(d.tag_of(w) is None for w in foreign) >= len(foreign) // 2  # most foreign words are not in it


def test_car_grammar_nesting():
    h = GRAMMARS["car"].hierarchy()
    par = {lab: h.labels[p] if p >= 0 else None for lab, p in zip(h.labels, h.parent)}
    assert par["tire"] == "wheel" and par["rim"] == "wheel" and par["wheel"] == "root"
    for lab in ("door", "window", "hood", "trunk", "roof", "bumper", "headlight", "mirror", "spoiler", "exhaust",
                "fender", "floor"):
        assert par[lab] == "body"


def test_authors_heavy_tailed_and_deterministic():
    a = make_authors("car", 0)
    b = make_authors("car", 0)
    assert a == b
    w = np.sort([x.weight for x in a])[::-1]
    assert abs(w.sum() - 1) < 1e-9
    assert w[:10].sum() > 0.2 and w[0] > 20 * np.median(w)  # a few authors make many shapes
    assert pick_author(a, 0.0).diligence == max(x.diligence for x in a)


# ---------------------------------------------------------------------------- shapes
@pytest.mark.parametrize("category", CATEGORIES)
def test_shape_ground_truth_consistent(category):
    h = GRAMMARS[category].hierarchy()
    for i in range(4):
        s = make_shape(category, i)
        s.shape.validate()
        m = s.shape.mesh
        # every face exactly one ground-truth leaf
        assert s.face_leaf.shape == (m.n_faces,)
        assert h.is_leaf[s.face_leaf].all()
        # node labels: every face of a labelled node lies under the label
        g = s.shape.graph
        assert np.array_equal(s.node_label, node_labels(g, s.face_leaf, h))
        assert s.node_label[0] == 0  # the root node is the whole object
        for n in np.flatnonzero(s.node_label >= 0):
            leaves = s.face_leaf[g.faces_of(n)]
            assert h.ancestor_matrix[s.node_label[n]][leaves].all()
        # connected components never span two parts
        cc = m.face_cc
        assert len(np.unique(np.stack([cc, s.face_leaf], 1), axis=0)) == cc.max() + 1
        # canonical frame
        assert np.allclose((m.bbox[0] + m.bbox[1]) / 2, 0, atol=1e-9) and abs(m.diagonal - 1) < 1e-9


def test_node_labels_rule_exact():
    # hierarchy root > wheel > {tire, rim}, body
    from partminer.analysis.hierarchy import CanonicalHierarchy

    h = CanonicalHierarchy(["root", "wheel", "tire", "rim", "body"], [-1, 0, 1, 1, 0])
    face_leaf = np.array([2, 3, 2, 3, 4, 4])
    # root > A(tire+rim of wheel 1) , B(tire of wheel 2), C(rim 2 + body), D(body)
    g = SceneGraph([-1, 0, 0, 0, 0], ["r", "A", "B", "C", "D"], np.array([1, 1, 2, 3, 3, 4]))
    assert node_labels(g, face_leaf, h).tolist() == [0, 1, 2, -1, 4]


def test_make_shape_deterministic():
    a, b = make_shape("motorbike", 5), make_shape("motorbike", 5)
    assert np.array_equal(a.shape.mesh.vertices, b.shape.mesh.vertices)
    assert np.array_equal(a.shape.mesh.faces, b.shape.mesh.faces)
    assert list(a.shape.graph.name) == list(b.shape.graph.name)
    c = make_shape("motorbike", 6)
    assert c.shape.mesh.n_faces != a.shape.mesh.n_faces or list(c.shape.graph.name) != list(a.shape.graph.name)


def test_weld_makes_components_span_parts():
    s = make_shape("chair", 1, weld=True)
    cc = s.shape.mesh.face_cc
    assert len(np.unique(np.stack([cc, s.face_leaf], 1), axis=0)) > cc.max() + 1
    assert cc.max() + 1 < make_shape("chair", 1).shape.mesh.n_components


def test_up_and_front_are_consistent():
    for i in range(5):
        s = make_shape("car", i, noise="clean")
        lab = GRAMMARS["car"].hierarchy().labels
        c = s.shape.mesh.face_centroids
        fl = s.face_leaf
        assert c[fl == lab.index("headlight"), 2].mean() > 0.3  # headlights at the front (+Z)
        assert c[fl == lab.index("taillight"), 2].mean() < -0.3
        assert c[fl == lab.index("roof"), 1].mean() > c[fl == lab.index("tire"), 1].mean()  # +Y up


def test_face_counts_heavy_tailed():
    nf = np.array([make_shape("car", i).shape.mesh.n_faces for i in range(40)])
    assert nf.min() >= 1000 and nf.max() <= 200_000
    assert nf.max() > 3 * np.median(nf)


# ---------------------------------------------------------------------------- tag calibration
@pytest.mark.parametrize("category", CATEGORIES)
def test_carried_fractions_match_init(category):
    g = GRAMMARS[category]
    n = 1000
    counts = {t: 0 for t in g.init}
    for i in range(n):
        for t in carried_tags(g, 0, i, "paper"):
            counts[t] += 1
    for t, target in g.init.items():
        assert abs(100 * counts[t] / n - target) <= 1.5, (t, counts[t], target)


@pytest.mark.parametrize("category", CATEGORIES)
def test_names_carry_exactly_the_decided_tags(category):
    g = GRAMMARS[category]
    d = g.dictionary()
    for i in range(25):
        s = make_shape(category, i)
        got = {t for t in (d.tag_of(x) for x in s.shape.graph.name) if t}
        assert got == carried_tags(g, 0, i, "paper"), (category, i)


def test_clean_names_every_present_tag():
    s = make_shape("car", 2, noise="clean")
    present = {GRAMMARS["car"].hierarchy().labels[x] for x in np.unique(s.face_leaf)}
    tags = {p.tag for p in GRAMMARS["car"].parts if p.tag and (p.label in present or p.label == "wheel")}
    assert tags <= set(s.carried)


def test_small_sample_frequencies_near_init():
    freq = measure_tags("motorbike", 150)
    for t, target in PAPER_INIT["motorbike"].items():
        assert abs(freq[t] - target) <= 5, (t, freq[t])


@pytest.mark.slow
@pytest.mark.parametrize("category", CATEGORIES)
def test_paper_preset_1000_shapes_within_3_points(category):
    freq = measure_tags(category, 1000)
    for t, target in PAPER_INIT[category].items():
        assert abs(freq[t] - target) <= 3.0, (t, freq[t], target)


# ---------------------------------------------------------------------------- files
def _digests(root: Path) -> dict:
    return {str(p.relative_to(root)): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and not p.name.startswith("run_")}


def test_same_seed_byte_identical_files(tmp_path):
    generate("chair", 5, tmp_path / "a", seed=3, jobs=1, progress=False)
    generate("chair", 5, tmp_path / "b", seed=3, jobs=2, progress=False)
    da, db = _digests(tmp_path / "a"), _digests(tmp_path / "b")
    assert len(da) == 5 * 2 + 2 and da == db
    generate("chair", 2, tmp_path / "c", seed=4, jobs=1, progress=False)
    dc = _digests(tmp_path / "c")
    assert dc["chair/models/chair_00000.glb"] != da["chair/models/chair_00000.glb"]
    assert (tmp_path / "a" / "chair" / "run_synth.json").is_file()


def test_read_back_gives_intended_trees(tmp_path):
    from partminer.io import read

    generate("car", 4, tmp_path, seed=0, jobs=1, progress=False)
    generate("guitar", 3, tmp_path, seed=0, jobs=1, progress=False)
    for cat, n in (("car", 4), ("guitar", 3)):
        for i in range(n):
            f = tmp_path / cat / "models" / f"{cat}_{i:05d}.glb"
            sh = read(f, category=cat)
            s = make_shape(cat, i)
            exp = s.expected_graph()
            assert sh.graph.parent.tolist() == exp.parent.tolist()
            assert list(sh.graph.name) == list(exp.name)
            assert sh.graph.face_count.tolist() == exp.face_count.tolist()
            gt = ground_truth(sh, tmp_path)
            assert np.array_equal(gt.node_label, s.node_label[s.shape.graph.face_count > 0])
            assert np.bincount(gt.face_leaf, minlength=40).tolist() == np.bincount(s.face_leaf, minlength=40).tolist()
            assert gt.hierarchy == GRAMMARS[cat].hierarchy()


def test_obj_read_back(tmp_path):
    from partminer.io import read

    generate("table", 2, tmp_path, seed=0, fmt="obj", jobs=1, progress=False)
    for i in range(2):
        sh = read(tmp_path / "table" / "models" / f"table_{i:05d}.obj", category="table")
        s = make_shape("table", i)
        from collections import Counter

        def per_name(g):  # OBJ groups are flat, and readers merge groups of the same name
            c = Counter()
            for n, k in enumerate(g.own_face_count):
                if k:
                    c[g.name[n]] += int(k)
            return c

        assert per_name(s.shape.graph) == per_name(sh.graph)
        gt = ground_truth(sh, tmp_path / "table")
        assert np.bincount(gt.face_leaf).tolist() == np.bincount(s.face_leaf).tolist()


def test_ground_truth_ignores_face_order(tmp_path):
    generate("sofa", 1, tmp_path, seed=0, jobs=1, progress=False)
    s = make_shape("sofa", 0)
    m = s.shape.mesh
    perm = np.random.default_rng(0).permutation(m.n_faces)
    g = s.shape.graph
    sh = Shape("x", "sofa", Mesh(m.vertices, m.faces[perm]), SceneGraph(g.parent, g.name, g.face_node[perm]),
               str(tmp_path / "sofa" / "models" / "sofa_00000.glb"))
    gt = ground_truth(sh, tmp_path)
    assert np.array_equal(gt.face_leaf, s.face_leaf[perm])
    assert np.array_equal(gt.node_label, s.node_label)


def test_ground_truth_errors(tmp_path):
    from partminer.errors import ValidationError

    s = make_shape("sofa", 0)
    with pytest.raises(ValidationError, match="no ground-truth sidecar"):
        ground_truth(Shape("x", "sofa", s.shape.mesh, s.shape.graph, str(tmp_path / "sofa_00000.glb")), tmp_path)
    generate("sofa", 1, tmp_path, seed=1, jobs=1, progress=False)  # a different shape under that name
    with pytest.raises(ValidationError, match="match no face"):
        ground_truth(Shape("x", "sofa", s.shape.mesh, s.shape.graph, str(tmp_path / "sofa_00000.glb")), tmp_path)


def test_prune_empty():
    g = SceneGraph([-1, 0, 0, 2], ["r", "cam", "a", "b"], np.array([3, 3, 0]))
    p = prune_empty(g)
    assert p.parent.tolist() == [-1, 0, 1] and list(p.name) == ["r", "a", "b"] and p.face_node.tolist() == [2, 2, 0]


def test_cli_synth(tmp_path):
    from typer.testing import CliRunner

    from partminer.cli import app

    r = CliRunner().invoke(app, ["synth", "--describe", "chair"])
    assert r.exit_code == 0, r.output
    assert "TAG wheel (Init 1.4%)" in r.output and "never named" in r.output and "castor" in r.output
    r = CliRunner().invoke(app, ["synth", "--category", "rifle", "--n", "2", "--out", str(tmp_path), "--jobs", "1"])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in (tmp_path / "rifle" / "models").iterdir()) == ["rifle_00000.glb", "rifle_00001.glb"]
    assert (tmp_path / "rifle" / "tags.yaml").is_file() and (tmp_path / "rifle" / "hierarchy.json").is_file()
    r = CliRunner().invoke(app, ["synth", "--category", "boat", "--n", "1", "--out", str(tmp_path)])
    assert r.exit_code != 0 and "unknown synthetic category 'boat'" in r.output


@pytest.mark.parametrize("category", CATEGORIES)
def test_shipped_tag_yaml_matches_grammar(category):
    g = GRAMMARS[category]
    shipped = g.dictionary()
    assert shipped == g.grammar_dictionary()
    assert shipped.category == category and set(shipped.tags) == set(PAPER_INIT[category])


def test_bars_match_bar():
    p0 = np.array([[0, 0, 0], [1, 2, 3], [0, 1, 0]], float)
    p1 = np.array([[1, 0, 0], [1, 2, 4], [0, 3, 0]], float)
    many = sg.bars(p0, p1, 0.1, 7)
    for i in range(3):
        v, f = sg.bar(p0[i], p1[i], 0.1, 7)
        assert np.allclose(many[i][0], v) and np.array_equal(many[i][1], f)


def test_ingest_gives_intended_trees_and_ground_truth(tmp_path):
    from partminer.workspace import Workspace, ingest

    generate("bus", 3, tmp_path / "repo", seed=0, jobs=1, progress=False)
    ws = Workspace.create(tmp_path / "ws", "bus")
    ingest([tmp_path / "repo" / "bus" / "models"], ws, jobs=1)
    ids = ws.shape_ids()
    assert len(ids) == 3
    for sid in ids:
        sh = ws.load_shape(sid)
        i = int(Path(sh.source).stem.rsplit("_", 1)[1])
        s = make_shape("bus", i)
        exp = s.expected_graph()
        assert sh.graph.parent.tolist() == exp.parent.tolist() and list(sh.graph.name) == list(exp.name)
        gt = ground_truth(sh, tmp_path / "repo")
        assert np.array_equal(gt.node_label, s.node_label[s.shape.graph.face_count > 0])
