"""Tests of partminer.io: writers, the reader, bad input, and real artist files."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from partminer.io import SUPPORTED_EXTENSIONS, read, write_glb, write_obj
from partminer.scene import Mesh, SceneGraph, Shape

from .conftest import boxes_shape


def tree(shape):
    """(name, parent, subtree face count) per node: the tree as the tests compare it."""
    g = shape.graph
    return [(g.name[i], int(g.parent[i]), int(g.face_count[i])) for i in range(g.n_nodes)]


# ------------------------------------------------------------------------------ writers
def test_glb_round_trip_toy_car(toy_car, tmp_path):
    p = tmp_path / "car.glb"
    write_glb(toy_car, p)
    r = read(p, category="car")
    assert tree(r) == [
        ("car", -1, 72),
        ("body", 0, 24),
        ("spoiler", 1, 12),
        ("wheel-front-left", 0, 12),
        ("wheel-front-right", 0, 12),
        ("wheel-back-left", 0, 12),
        ("wheel-back-right", 0, 12),
    ]
    assert r.graph.own_face_count.tolist() == [0, 12, 12, 12, 12, 12, 12]
    assert r.category == "car"
    assert r.id == hashlib.sha1(p.read_bytes()).hexdigest()[:16]
    assert r.meta["format"] == "glb" and r.meta["up_axis"] == "+y"
    assert r.meta["dropped_faces"] == {"degenerate": 0, "duplicate": 0}
    assert r.meta["n_source_meshes"] == 6
    assert r.meta["norm_names"][3] == "wheel front left"
    # same faces in the same order: canonical(read) maps back to the written coordinates
    to_file = np.array(r.meta["to_file"])
    back = r.mesh.vertices @ to_file[:3, :3].T + to_file[:3, 3]
    np.testing.assert_allclose(back[r.mesh.faces], toy_car.mesh.vertices[toy_car.mesh.faces], atol=1e-6)


def test_glb_bytes_deterministic_and_extras(toy_car, tmp_path):
    a, b = tmp_path / "a.glb", tmp_path / "b.glb"
    extras = [{"part": i} for i in range(toy_car.graph.n_nodes)]
    write_glb(toy_car, a, node_extras=extras)
    write_glb(toy_car, b, node_extras=extras)
    assert a.read_bytes() == b.read_bytes()
    import pygltflib

    g = pygltflib.GLTF2().load(str(a))
    assert [n.name for n in g.nodes] == list(toy_car.graph.name)
    assert [n.extras for n in g.nodes] == extras
    assert [n.mesh for n in g.nodes] == [None, 0, 1, 2, 3, 4, 5]  # one mesh per node owning faces
    assert g.nodes[0].children == [1, 3, 4, 5, 6] and g.scenes[0].nodes == [0]


def test_glb_round_trip_of_read_is_exact(toy_car, tmp_path):
    write_glb(toy_car, tmp_path / "a.glb")
    r1 = read(tmp_path / "a.glb")
    write_glb(r1, tmp_path / "b.glb")
    r2 = read(tmp_path / "b.glb")
    assert tree(r2) == tree(r1)
    np.testing.assert_array_equal(r2.mesh.faces, r1.mesh.faces)
    np.testing.assert_allclose(r2.mesh.vertices, r1.mesh.vertices, atol=1e-6)


def test_glb_unnamed_nodes_read_as_none(tmp_path):
    boxes = [((0, 0, 0), (1, 1, 1)), ((2, 0, 0), (3, 1, 1)), ((4, 0, 0), (5, 1, 1))]
    s = boxes_shape(boxes, [-1, 0, 1, 0], [None, "arm", None, "arm"], [0, 2, 3])
    write_glb(s, tmp_path / "u.glb")
    r = read(tmp_path / "u.glb")
    assert tree(r) == [(None, -1, 36), ("arm", 0, 12), (None, 1, 12), ("arm", 0, 12)]
    assert r.graph.own_face_count.tolist() == [12, 0, 12, 12]


def test_obj_writer_groups(toy_car, tmp_path):
    p = tmp_path / "car.obj"
    write_obj(toy_car, p)
    text = p.read_text()
    assert [ln for ln in text.splitlines() if ln.startswith("g")] == [
        "g body", "g spoiler", "g wheel-front-left", "g wheel-front-right",
        "g wheel-back-left", "g wheel-back-right",
    ]
    r = read(p)
    # flat: every group under an unnamed root
    assert tree(r) == [(None, -1, 72)] + [
        (n, 0, 12)
        for n in ["body", "spoiler", "wheel-front-left", "wheel-front-right",
                  "wheel-back-left", "wheel-back-right"]
    ]
    assert r.meta["format"] == "obj"


def test_supported_extensions():
    assert SUPPORTED_EXTENSIONS[:3] == (".glb", ".gltf", ".fbx")
    assert all(e == e.lower() and e.startswith(".") for e in SUPPORTED_EXTENSIONS)
