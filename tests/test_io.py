"""Tests of partminer.io: writers, the reader, bad input, and real artist files."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from partminer.io import SUPPORTED_EXTENSIONS, read, write_glb, write_obj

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


# ------------------------------------------------------------------------------ other formats
DATA = __import__("pathlib").Path(__file__).parent / "data" / "io"
BOX_EXTENT = np.array([2.0, 1.0, 0.5]) / np.sqrt(5.25)  # the 2 x 1 x 0.5 box, unit diagonal


@pytest.mark.parametrize(
    "name, fmt, dropped",
    [
        ("box.ply", "ply-binary", {"degenerate": 0, "duplicate": 0}),
        ("box_dup_degen.ply", "ply-ascii", {"degenerate": 1, "duplicate": 1}),
        ("box.stl", "stl-binary", {"degenerate": 0, "duplicate": 0}),
        ("box_quads.off", "off", {"degenerate": 0, "duplicate": 0}),  # 6 quads -> 12 triangles
    ],
)
def test_single_mesh_formats(name, fmt, dropped):
    s = read(DATA / name)
    assert s.meta["format"] == fmt
    assert tree(s) == [(None, -1, 12)]  # importer placeholders (<STL_BINARY>, <OFFRoot>) -> None
    assert s.meta["dropped_faces"] == dropped
    assert s.mesh.n_vertices == 8  # exact duplicate positions merged (STL stores 36)
    np.testing.assert_allclose(s.mesh.bbox, [-BOX_EXTENT / 2, BOX_EXTENT / 2], atol=1e-7)
    assert s.mesh.diagonal == pytest.approx(1.0)
    assert s.meta["up_axis"] == "+y" and s.meta["up_axis_source"] == "assumed"
    # to_file maps the canonical box back onto the file's box [0, 2] x [0, 1] x [0, 0.5]
    m = np.array(s.meta["to_file"])
    back = s.mesh.vertices @ m[:3, :3].T + m[:3, 3]
    np.testing.assert_allclose(back.min(axis=0), [0, 0, 0], atol=1e-6)
    np.testing.assert_allclose(back.max(axis=0), [2, 1, 0.5], atol=1e-6)
    np.testing.assert_allclose(s.mesh.area, 2 * (2 + 1 + 0.5) / 5.25)


def test_ac3d_tree_and_transforms():
    s = read(DATA / "car.ac")
    assert s.meta["format"] == "ac3d"
    assert tree(s) == [("car", -1, 24), ("body", 0, 12), ("wheel left", 0, 12)]
    # body [0,2]x[0,1]x[0,0.5], wheel (unit/2 box) moved by loc 3 0 0 -> x up to 3.5
    ext = np.array([3.5, 1.0, 0.5])
    np.testing.assert_allclose(s.mesh.bbox[1] - s.mesh.bbox[0], ext / np.linalg.norm(ext), atol=1e-7)


def test_collada_zup_names_and_camera():
    s = read(DATA / "car_zup.dae")
    assert s.meta["format"] == "collada"
    # artist names (not COLLADA ids), the camera node dropped, the visual scene root collapsed
    assert tree(s) == [("car", -1, 24), ("body", 0, 12), ("wheel left", 0, 12)]
    assert s.meta["up_axis"] == "+z" and s.meta["up_axis_source"] == "header"
    ext = np.array([3.5, 0.5, 1.0])  # file z (0.5 high) is canonical y
    np.testing.assert_allclose(s.mesh.bbox[1] - s.mesh.bbox[0], ext / np.linalg.norm(ext), atol=1e-7)
    m = np.array(s.meta["to_file"])
    np.testing.assert_allclose(m[:3, :3] @ [0, 1, 0] / np.linalg.norm(m[:3, 1]), [0, 0, 1], atol=1e-12)


def test_fbx_ascii_and_binary_files():
    desk = read(DATA / "kenney-desk.fbx")
    assert desk.meta["format"] == "fbx-ascii"
    assert tree(desk) == [("desk", -1, 194), ("drawer 2", 0, 44)]
    assert desk.meta["node_meshes"] == [1, 2]  # the drawer: two materials, two meshes
    assert desk.meta["dropped_faces"] == {"degenerate": 4, "duplicate": 0}
    sp = read(DATA / "kenney-debris-spoiler-b.fbx")
    assert sp.meta["format"] == "fbx-binary" and sp.meta["up_axis"] == "+y"
    assert tree(sp) == [("debris-spoiler-b", -1, 88)]


def test_up_axis_override():
    from partminer.config import IngestConfig

    s = read(DATA / "box_quads.off", IngestConfig(up_axis="+z"))
    assert s.meta["up_axis"] == "+z" and s.meta["up_axis_source"] == "config"
    ext = np.array([2.0, 0.5, 1.0]) / np.sqrt(5.25)  # file z -> canonical y
    np.testing.assert_allclose(s.mesh.bbox[1] - s.mesh.bbox[0], ext, atol=1e-7)
    # the override replaces a header's axis: the Z-up COLLADA read as +y keeps file y up
    c = read(DATA / "car_zup.dae", IngestConfig(up_axis="+y"))
    ext = np.array([3.5, 1.0, 0.5])
    np.testing.assert_allclose(c.mesh.bbox[1] - c.mesh.bbox[0], ext / np.linalg.norm(ext), atol=1e-7)
    for ax in ["+x", "-x", "-y", "-z"]:
        r = read(DATA / "box_quads.off", IngestConfig(up_axis=ax))
        m = np.array(r.meta["to_file"])[:3, :3]
        assert np.linalg.det(m) > 0  # a rotation (times scale), never a mirror
        assert r.meta["up_axis"] == ax


def test_naive_reference_weld_and_drop(tmp_path):
    """The vectorised weld/drop against a per-face loop, on a soup with duplicates."""
    rng = np.random.default_rng(0)
    pts = rng.integers(0, 4, size=(30, 3)).astype(float)
    faces = rng.integers(0, 30, size=(200, 3))
    lines = ["v " + " ".join(f"{x:g}" for x in p) for p in pts]
    lines += ["g a"] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces[:100]]
    lines += ["g b"] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces[100:]]
    (tmp_path / "soup.obj").write_text("\n".join(lines) + "\n")
    s = read(tmp_path / "soup.obj")
    # naive: per face, by position tuples
    kept, deg, dup = [], 0, 0
    seen = set()
    for i, f in enumerate(faces):
        p = [tuple(pts[j]) for j in f]
        area = np.linalg.norm(np.cross(pts[f[1]] - pts[f[0]], pts[f[2]] - pts[f[0]]))
        if len(set(p)) < 3 or area == 0:
            deg += 1
            continue
        key = (i >= 100, tuple(sorted(p)))
        if key in seen:
            dup += 1
            continue
        seen.add(key)
        kept.append(i)
    assert s.meta["dropped_faces"] == {"degenerate": deg, "duplicate": dup}
    assert s.mesh.n_faces == len(kept)
    m = np.array(s.meta["to_file"])
    back = s.mesh.vertices @ m[:3, :3].T + m[:3, 3]
    np.testing.assert_allclose(back[s.mesh.faces], pts[faces[kept]], atol=1e-9)
    assert [n for n in s.graph.name] == [None, "a", "b"]


# ------------------------------------------------------------------------------ bad input
from partminer import errors as E


def _raises(cls, path, *words):
    with pytest.raises(cls) as ei:
        read(path)
    msg = str(ei.value)
    assert isinstance(ei.value, E.IngestError)
    assert msg.startswith(str(path)), msg  # names the file first
    for w in words:
        assert w in msg, msg
    assert "Traceback" not in msg and "Assimp error loading" not in msg
    return ei.value


def _glb_json(shape):
    """(json dict, bin bytes) of write_glb(shape)."""
    import json
    import struct

    from partminer.io.writers import glb_bytes

    b = glb_bytes(shape)
    jlen = struct.unpack_from("<I", b, 12)[0]
    doc = json.loads(b[20 : 20 + jlen])
    blen = struct.unpack_from("<I", b, 20 + jlen)[0]
    return doc, bytearray(b[28 + jlen : 28 + jlen + blen])


def _make_glb(path, doc, blob):
    import json
    import struct

    j = json.dumps(doc).encode()
    j += b" " * (-len(j) % 4)
    blob = bytes(blob) + b"\0" * (-len(blob) % 4)
    body = struct.pack("<II", len(j), 0x4E4F534A) + j + struct.pack("<II", len(blob), 0x004E4942) + blob
    path.write_bytes(b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body)
    return path


def test_missing_and_unsupported(tmp_path):
    e = _raises(E.MissingFileError, tmp_path / "nope.glb", "no such file")
    assert e.kind == "missing"
    _raises(E.MissingFileError, tmp_path, "not a regular file")
    (tmp_path / "model.xyz").write_text("hello")
    e = _raises(E.UnsupportedFormatError, tmp_path / "model.xyz", "unsupported file extension '.xyz'", ".glb")
    (tmp_path / "model.blend").write_bytes(b"BLENDER-v293")
    _raises(E.UnsupportedFormatError, tmp_path / "model.blend", "'.blend'")


def test_truncated_and_corrupt(tmp_path, toy_car):
    write_glb(toy_car, tmp_path / "ok.glb")
    data = (tmp_path / "ok.glb").read_bytes()
    (tmp_path / "half.glb").write_bytes(data[: len(data) // 2])
    _raises(E.CorruptFileError, tmp_path / "half.glb", "truncated GLB", str(len(data)))
    (tmp_path / "empty.glb").write_bytes(b"")
    _raises(E.CorruptFileError, tmp_path / "empty.glb", "empty")
    (tmp_path / "text.glb").write_bytes(b"not a model at all")
    _raises(E.CorruptFileError, tmp_path / "text.glb", "not a GLB file")
    bad_json = bytearray(data)
    bad_json[20:24] = b"{{{{"
    (tmp_path / "json.glb").write_bytes(bytes(bad_json))
    _raises(E.CorruptFileError, tmp_path / "json.glb", "JSON chunk does not parse")
    fbx = (DATA / "kenney-debris-spoiler-b.fbx").read_bytes()
    (tmp_path / "half.fbx").write_bytes(fbx[: len(fbx) // 2])
    _raises(E.CorruptFileError, tmp_path / "half.fbx", "truncated or corrupt binary FBX")
    (tmp_path / "noise.fbx").write_bytes(np.random.default_rng(0).bytes(3000))
    _raises(E.CorruptFileError, tmp_path / "noise.fbx", "not an FBX file")
    # corrupt inside the FBX body (footer intact): assimp's own message, wrapped
    (tmp_path / "cut.fbx").write_bytes(fbx[: len(fbx) // 2] + fbx[-200:])
    _raises(E.CorruptFileError, tmp_path / "cut.fbx", "importer could not read it", "FBX-Tokenize")
    stl = (DATA / "box.stl").read_bytes()
    (tmp_path / "half.stl").write_bytes(stl[:300])
    _raises(E.CorruptFileError, tmp_path / "half.stl", "truncated binary STL", "12 triangles")
    ply = (DATA / "box.ply").read_bytes()
    (tmp_path / "half.ply").write_bytes(ply[:-30])  # this one crashes assimp (SIGSEGV) unchecked
    _raises(E.CorruptFileError, tmp_path / "half.ply", "truncated binary PLY", "'face'")
    (tmp_path / "off.off").write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n")
    _raises(E.CorruptFileError, tmp_path / "off.off", "importer could not read it")


def test_importer_crash_is_isolated(tmp_path):
    """A binary PLY of quads cannot be size-checked cheaply: it is imported in a child process,
    so a truncated one that crashes assimp (measured: SIGSEGV) gives an error, not a dead process."""
    import struct

    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], "<f4")
    q = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    hdr = (
        b"ply\nformat binary_little_endian 1.0\nelement vertex 8\nproperty float x\n"
        b"property float y\nproperty float z\nelement face 6\n"
        b"property list uchar int vertex_indices\nend_header\n"
    )
    body = v.tobytes() + b"".join(struct.pack("<B4i", 4, *f) for f in q)
    (tmp_path / "quads.ply").write_bytes(hdr + body)
    assert tree(read(tmp_path / "quads.ply")) == [(None, -1, 12)]
    (tmp_path / "cut.ply").write_bytes(hdr + body[:-20])
    _raises(E.CorruptFileError, tmp_path / "cut.ply", "crashed", "isolated process")


def test_draco(tmp_path, toy_car):
    doc, blob = _glb_json(toy_car)
    doc["extensionsUsed"] = ["KHR_draco_mesh_compression"]
    doc["extensionsRequired"] = ["KHR_draco_mesh_compression"]
    doc["meshes"][0]["primitives"][0]["extensions"] = {
        "KHR_draco_mesh_compression": {"bufferView": 0, "attributes": {"POSITION": 0}}
    }
    e = _raises(E.DracoCompressedError, _make_glb(tmp_path / "d.glb", doc, blob), "Draco",
                "gltf-transform", "decompress")
    assert e.kind == "draco" and isinstance(e, E.UnsupportedFormatError)


def test_no_geometry(tmp_path, toy_car):
    doc, _ = _glb_json(toy_car)
    doc2 = {"asset": doc["asset"], "scene": 0, "scenes": [{"nodes": [0]}],
            "nodes": [{"name": "Camera", "camera": 0}],
            "cameras": [{"type": "perspective", "perspective": {"yfov": 1.0, "znear": 0.1}}]}
    _raises(E.NoGeometryError, _make_glb(tmp_path / "cam.glb", doc2, b""), "no meshes")
    (tmp_path / "v.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    _raises(E.NoGeometryError, tmp_path / "v.obj")
    (tmp_path / "lines.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2\nl 2 3\n")
    _raises(E.NoGeometryError, tmp_path / "lines.obj", "no triangles")
    (tmp_path / "flat.obj").write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\nf 1 1 2\n")
    _raises(E.NoGeometryError, tmp_path / "flat.obj", "degenerate")


def test_obj_with_lines_keeps_faces(tmp_path):
    (tmp_path / "mixed.obj").write_text(
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\ng wire\nl 1 2\ng tri\nf 1 2 3\nf 1 2 4\n"
    )
    assert tree(read(tmp_path / "mixed.obj")) == [("tri", -1, 2)]


def test_nan_inf(tmp_path, toy_car):
    (tmp_path / "nan.obj").write_text("v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    _raises(E.InvalidGeometryError, tmp_path / "nan.obj", "NaN or infinite")
    (tmp_path / "inf.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
        "inf 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"
    )
    _raises(E.InvalidGeometryError, tmp_path / "inf.ply", "NaN or infinite")
    doc, blob = _glb_json(toy_car)
    pos = doc["bufferViews"][doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]["bufferView"]]
    blob[pos["byteOffset"] : pos["byteOffset"] + 4] = np.float32(np.nan).tobytes()
    _raises(E.InvalidGeometryError, _make_glb(tmp_path / "nan.glb", doc, blob), "1 of 8 vertices", "'body'")


def test_indices_out_of_range(tmp_path, toy_car):
    (tmp_path / "oor.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    _raises(E.InvalidGeometryError, tmp_path / "oor.obj", "out of range")
    (tmp_path / "oor.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n"
    )
    _raises(E.InvalidGeometryError, tmp_path / "oor.ply", "indices up to 7", "only 3 vertices")
    doc, blob = _glb_json(toy_car)
    idx = doc["bufferViews"][doc["accessors"][doc["meshes"][2]["primitives"][0]["indices"]]["bufferView"]]
    blob[idx["byteOffset"] : idx["byteOffset"] + 4] = np.uint32(999).tobytes()
    # assimp would silently drop that face: the precheck catches it
    _raises(E.InvalidGeometryError, _make_glb(tmp_path / "oor.glb", doc, blob),
            "mesh 2 ('wheel-front-left')", "up to 999", "only 8 vertices")


def test_not_a_tree(tmp_path, toy_car):
    doc, blob = _glb_json(toy_car)
    doc["nodes"][3]["children"] = [2]  # spoiler under body and under wheel-front-left
    _raises(E.NotATreeError, _make_glb(tmp_path / "two.glb", doc, blob), "two parents", "node 2")
    doc, blob = _glb_json(toy_car)
    doc["nodes"][2]["children"] = [1]  # body > spoiler > body
    doc["nodes"][0]["children"] = [3, 4, 5, 6]
    _raises(E.NotATreeError, _make_glb(tmp_path / "cycle.glb", doc, blob), "cycle")
    doc, blob = _glb_json(toy_car)
    doc["scenes"][0]["nodes"] = [0, 1]  # body both a root and a child
    _raises(E.NotATreeError, _make_glb(tmp_path / "root.glb", doc, blob), "scene root 1")
    doc, blob = _glb_json(toy_car)
    doc["nodes"][1]["children"] = [1]
    _raises(E.NotATreeError, _make_glb(tmp_path / "self.glb", doc, blob), "its own child")


def test_max_faces(tmp_path, toy_car):
    from partminer.config import IngestConfig

    write_glb(toy_car, tmp_path / "c.glb")
    with pytest.raises(E.IngestError, match="72 faces, more than IngestConfig.max_faces = 10"):
        read(tmp_path / "c.glb", IngestConfig(max_faces=10))


# ------------------------------------------------------------------------------ real data
KENNEY_CAR = "kenney-car-kit/Models"
SEDAN_PARTS = [
    ("wheel-back-right", 332), ("body", 747), ("spoiler", 48), ("wheel-back-left", 332),
    ("wheel-front-left", 332), ("wheel-front-right", 332),
]


@pytest.mark.realdata
def test_real_kenney_sedan_glb_fbx_obj(real_data):
    glb = read(real_data / KENNEY_CAR / "GLB format" / "sedan-sports.glb")
    fbx = read(real_data / KENNEY_CAR / "FBX format" / "sedan-sports.fbx")
    obj = read(real_data / KENNEY_CAR / "OBJ format" / "sedan-sports.obj")
    # body > spoiler plus four wheels; the GLB has several scene roots (unnamed root), the FBX
    # one wrapper node named after the model (assimp's RootNode above it collapsed)
    parents = [0, 0, 2, 0, 0, 0]
    expect = [(n, p, c) for (n, c), p in zip(SEDAN_PARTS, parents)]
    assert tree(glb) == [(None, -1, 2075)] + expect
    assert tree(fbx) == [("sedan-sports", -1, 2075)] + expect
    # OBJ groups are flat: the same six parts, the body without its spoiler
    flat = [(n, 0, 699 if n == "body" else c) for n, c in SEDAN_PARTS]
    assert tree(obj) == [(None, -1, 2075)] + flat
    for s in (glb, fbx, obj):
        assert s.meta["dropped_faces"] == {"degenerate": 13, "duplicate": 0}
        assert s.meta["up_axis"] == "+y"
    assert fbx.meta["format"] == "fbx-binary" and fbx.meta["up_axis_source"] == "header"
    # the same orientation and geometry from all three files (the same faces, up to order)
    def faces_sorted(s):
        c = np.column_stack([s.mesh.face_centroids, s.mesh.face_normals]).round(4)
        return c[np.lexsort(c.T[::-1])]

    for s in (fbx, obj):
        np.testing.assert_allclose(faces_sorted(s), faces_sorted(glb), atol=1e-3)
    ext = glb.mesh.bbox[1] - glb.mesh.bbox[0]
    assert ext[1] < ext[0] < ext[2]  # a car: long along z (front), low along y (up)
    # the FBX is in centimetres, the GLB in metres: to_file says so
    assert np.array(fbx.meta["to_file"])[0, 0] == pytest.approx(100 * np.array(glb.meta["to_file"])[0, 0], rel=1e-5)


@pytest.mark.realdata
def test_real_quaternius_sportscar_zup(real_data):
    p = real_data / "quaternius/FreeModels by Quaternius[Patreon]/Vehicles/Realistic Car Pack - Nov 2018/FBX/SportsCar.fbx"
    s = read(p)
    assert tree(s) == [
        (None, -1, 3066),
        ("SportsCar", 0, 1386),
        ("SportsCar_BackWheels", 0, 840),
        ("SportsCar_FrontLeftWheel", 0, 420),
        ("SportsCar_FrontRightWheel", 0, 420),
    ]
    assert s.meta["node_meshes"] == [0, 6, 2, 2, 2]  # the body: six material meshes
    assert s.meta["n_source_meshes"] == 12
    assert s.meta["up_axis"] == "+z" and s.meta["up_axis_source"] == "header"
    ext = s.mesh.bbox[1] - s.mesh.bbox[0]
    assert ext[1] < ext[0] < ext[2]  # upright, long along z
    # canonical +Y is the file's +Z (the FBX header's UpAxis=2)
    m = np.array(s.meta["to_file"])[:3, :3]
    np.testing.assert_allclose(m @ [0, 1, 0] / np.linalg.norm(m[:, 1]), [0, 0, 1], atol=1e-12)
    # wheels below the body's centre
    wheel = np.isin(s.graph.face_node, [2, 3, 4])
    assert s.mesh.face_centroids[wheel, 1].mean() < s.mesh.face_centroids[~wheel, 1].mean()


@pytest.mark.realdata
def test_real_quaternius_basiccar_drops_lights_and_camera(real_data):
    p = real_data / "quaternius/FreeModels by Quaternius[Patreon]/Vehicles/Basic Car Pack - Jan 2017/FBX/BasicCar.fbx"
    s = read(p)
    # Sun.001, Sun, Lamp and Camera carry no geometry: dropped
    assert tree(s) == [(None, -1, 1868), ("BackWheels", 0, 512), ("FrontWheels", 0, 512), ("Car", 0, 844)]


@pytest.mark.realdata
def test_real_kenney_furniture_ascii(real_data):
    bunk = read(real_data / "kenney-furniture/Models/bedBunk.fbx")
    assert bunk.meta["format"] == "fbx-ascii"
    assert tree(bunk) == [
        ("bedBunk", -1, 567), ("coverBottom", 0, 64), ("coverTop", 0, 64),
        ("pillowBottom", 0, 50), ("pillowTop", 0, 50),
    ]
    desk = read(real_data / "kenney-furniture/Models/desk.fbx")
    assert tree(desk) == [("desk", -1, 194), ("drawer 2", 0, 44)]
    assert desk.meta["norm_names"] == ["desk", "drawer"]


@pytest.mark.realdata
def test_real_kenney_kart_obj_repeated_group(real_data):
    """The Kenney OBJ exporter writes the kart's body group twice: same faces -> duplicates."""
    glb = read(real_data / KENNEY_CAR / "GLB format" / "kart-oobi.glb")
    obj = read(real_data / KENNEY_CAR / "OBJ format" / "kart-oobi.obj")
    assert tree(glb)[0] == ("kart-oobi", -1, 2882)  # a single glTF scene root, owning the body
    assert glb.graph.own_face_count[0] == 578
    assert obj.meta["dropped_faces"]["duplicate"] == 578
    assert tree(obj)[1] == ("kart-oobi", 0, 578)


@pytest.mark.realdata
def test_real_every_model_file_reads(real_data):
    files = sorted(
        p for p in real_data.rglob("*") if p.suffix.lower() in SUPPORTED_EXTENSIONS and p.is_file()
    )
    assert len(files) == 368
    by_fmt: dict[str, int] = {}
    for p in files:
        s = read(p)
        by_fmt[s.meta["format"]] = by_fmt.get(s.meta["format"], 0) + 1
        assert s.mesh.n_faces > 0 and s.mesh.diagonal == pytest.approx(1.0)
        np.testing.assert_allclose(s.mesh.bbox.sum(axis=0), 0, atol=1e-9)  # centred
    assert by_fmt == {"glb": 50, "obj": 50, "fbx-binary": 148, "fbx-ascii": 120}


def test_gltf_multi_primitive_node_and_lines(tmp_path, toy_car):
    """A glTF mesh of several primitives (material splits) is owned whole by its node; point
    and line primitives are skipped (the binding cannot return them)."""
    doc, blob = _glb_json(toy_car)
    body = doc["meshes"][0]
    body["primitives"].append(doc["meshes"][1]["primitives"][0])  # spoiler geometry into body
    del doc["nodes"][2]["mesh"]  # the spoiler node is now empty: dropped
    r = read(_make_glb(tmp_path / "multi.glb", doc, blob))
    assert tree(r) == [
        ("car", -1, 72), ("body", 0, 24), ("wheel-front-left", 0, 12), ("wheel-front-right", 0, 12),
        ("wheel-back-left", 0, 12), ("wheel-back-right", 0, 12),
    ]
    assert r.meta["node_meshes"] == [0, 2, 1, 1, 1, 1]
    # a line primitive on a wheel
    doc, blob = _glb_json(toy_car)
    prim = dict(doc["meshes"][3]["primitives"][0])
    prim["mode"] = 1
    doc["meshes"][3]["primitives"].append(prim)
    r = read(_make_glb(tmp_path / "lines.glb", doc, blob))
    assert tree(r) == tree(read(_make_glb(tmp_path / "plain.glb", *_glb_json(toy_car))))


def test_gltf_external_buffer(tmp_path, toy_car):
    import json

    doc, blob = _glb_json(toy_car)
    doc["buffers"] = [{"byteLength": len(blob), "uri": "car data.bin"}]
    (tmp_path / "car data.bin").write_bytes(bytes(blob))
    (tmp_path / "car.gltf").write_text(json.dumps(doc))
    r = read(tmp_path / "car.gltf")
    assert r.meta["format"] == "gltf" and tree(r)[0] == ("car", -1, 72)
    (tmp_path / "car data.bin").write_bytes(bytes(blob[:100]))
    _raises(E.CorruptFileError, tmp_path / "car.gltf", "truncated glTF", "needs")
    (tmp_path / "car data.bin").unlink()
    _raises(E.CorruptFileError, tmp_path / "car.gltf", "does not exist")
    (tmp_path / "bad.gltf").write_text("{not json")
    _raises(E.CorruptFileError, tmp_path / "bad.gltf", "not valid glTF JSON")


def test_gltf_node_transforms_applied(tmp_path, toy_car):
    doc, blob = _glb_json(toy_car)
    doc["nodes"][2]["translation"] = [0.0, 10.0, 0.0]  # spoiler lifted by 10 (under body)
    doc["nodes"][1]["scale"] = [2.0, 2.0, 2.0]  # body scaled: the spoiler too
    r = read(_make_glb(tmp_path / "t.glb", doc, blob))
    m = np.array(r.meta["to_file"])
    back = r.mesh.vertices @ m[:3, :3].T + m[:3, 3]
    sp = back[r.mesh.faces[r.graph.face_node == 2]].reshape(-1, 3)
    np.testing.assert_allclose(sp.min(axis=0), [-1.6, 22.0, 3.2], atol=1e-5)
    np.testing.assert_allclose(sp.max(axis=0), [1.6, 22.4, 3.8], atol=1e-5)


def test_walk_folds_fbx_pivot_helpers():
    """assimp's FBX pivot helpers (Name_$AssimpFbx$_Translation ...) vanish into their child."""
    from types import SimpleNamespace as N

    from partminer.io.reader import _walk

    def t(x):
        m = np.eye(4)
        m[0, 3] = x
        return tuple(map(tuple, m))

    wheel = N(name="wheel", transformation=t(1), children=[], mesh_indices=[0])
    helper2 = N(name="wheel_$AssimpFbx$_Rotation", transformation=t(10), children=[wheel], mesh_indices=[])
    helper1 = N(name="wheel_$AssimpFbx$_Translation", transformation=t(100), children=[helper2], mesh_indices=[])
    body = N(name="body", transformation=t(0), children=[], mesh_indices=[1, 2])
    root = N(name="RootNode", transformation=t(0), children=[body, helper1], mesh_indices=[])
    parent, names, local, mesh_ids = _walk(root)
    assert parent == [-1, 0, 0] and names == ["RootNode", "body", "wheel"]
    assert local[2][0, 3] == 111 and mesh_ids == [(), (1, 2), (0,)]


@pytest.mark.slow
def test_fuzzed_files_never_crash(tmp_path):
    """Truncated and byte-flipped copies of every test file, read in a child process: the
    process never dies and every failure is an IngestError (measured on assimp alone: truncated
    binary PLY crash it with SIGSEGV in 9 of 12 cases)."""
    import random
    import subprocess
    import sys

    rng = random.Random(0)
    names = []
    for src in sorted(DATA.glob("*")):
        if src.suffix.lower() not in SUPPORTED_EXTENSIONS:
            continue
        d = src.read_bytes()
        for t in range(16):
            if t < 8:
                x = d[: int(len(d) * rng.random())]
            else:
                b = bytearray(d)
                for _ in range(8):
                    b[rng.randrange(len(b))] = rng.randrange(256)
                x = bytes(b)
            p = tmp_path / f"{src.stem}_{t}{src.suffix}"
            p.write_bytes(x)
            names.append(str(p))
    code = (
        "import sys\nfrom partminer.io import read\nfrom partminer.errors import IngestError\n"
        "for p in sys.argv[1:]:\n"
        "    try:\n        read(p); print('ok')\n"
        "    except IngestError as e:\n        print('ingest', type(e).__name__)\n"
        "    except Exception as e:\n        print('OTHER', p, type(e).__name__, e)\n"
    )
    r = subprocess.run([sys.executable, "-c", code, *names], capture_output=True, text=True,
                       timeout=600, check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    lines = r.stdout.splitlines()
    assert len(lines) == len(names)
    assert not [ln for ln in lines if ln.startswith("OTHER")]


def test_obj_object_names_with_spaces(tmp_path):
    """assimp alone reads `o Front Wheel` as 'Front' and merges it with `o Front Bumper`."""
    (tmp_path / "o.obj").write_text(
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n"
        "o Front Wheel\nf 1 2 3\no Front Bumper\nf 1 2 4\no Body\nf 1 3 4\nf 2 3 4\n"
    )
    r = read(tmp_path / "o.obj")
    assert tree(r) == [(None, -1, 4), ("Front Wheel", 0, 1), ("Front Bumper", 0, 1), ("Body", 0, 2)]


@pytest.mark.parametrize("binary", [False, True])
def test_fbx_not_a_tree(tmp_path, binary):
    """An FBX Model connected to two parents (assimp would duplicate it) or lying on a cycle
    (assimp fails without a message)."""
    if not binary:
        src = (DATA / "kenney-desk.fbx").read_text()
        drawer = '\tC: "OO",4925854567612379860,4704211377263120710\n'
        (tmp_path / "two.fbx").write_text(src.replace(drawer, drawer + '\tC: "OO",4925854567612379860,0\n'))
        (tmp_path / "cyc.fbx").write_text(src.replace(
            '\tC: "OO",4704211377263120710,0\n', '\tC: "OO",4704211377263120710,4925854567612379860\n'))
    else:
        import struct

        d = bytearray((DATA / "kenney-debris-spoiler-b.fbx").read_bytes())
        root_model = struct.pack("<q", 2261095647184)
        # the first C "OO" record links the model to the scene root (0): point it at itself
        i = d.find(b"\x02\x00\x00\x00OOL" + root_model + b"L" + struct.pack("<q", 0))
        assert i > 0
        j = i + len(b"\x02\x00\x00\x00OOL") + 8 + 1
        d[j : j + 8] = root_model
        (tmp_path / "cyc.fbx").write_bytes(bytes(d))
    if not binary:
        _raises(E.NotATreeError, tmp_path / "two.fbx", "FBX model 4925854567612379860 has 2 parents")
    _raises(E.NotATreeError, tmp_path / "cyc.fbx", "cycle")
