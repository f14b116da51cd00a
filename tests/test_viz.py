"""Tests of partminer.viz: the z-buffer rasterizer against a naive reference, exact colours at
the expected image regions, tree layouts, the HTML report (sections, valid embedded PNGs) and the
``report`` CLI command."""

from __future__ import annotations

import base64
import io
import re
import struct
import sys
import zlib

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from partminer.analysis.hierarchy import CanonicalHierarchy
from partminer.scene import Mesh
from partminer.viz import render
from partminer.viz.hierarchy import plot_hierarchy, plot_scene_graph, tree_layout
from partminer.viz.render import (
    PALETTE,
    UNKNOWN_COLOR,
    View,
    label_colors,
    lambert,
    project,
    rasterize,
    render_image,
    render_view,
)

from .conftest import boxes_shape


def _rgb255(hex_color):
    h = hex_color.lstrip("#")
    return np.array([int(h[i:i + 2], 16) for i in (0, 2, 4)], np.uint8)


# ---------------------------------------------------------------------------- rasterizer
def rasterize_naive(xy, depth, faces, width, height):
    """Per pixel, per triangle: barycentric weights by the textbook formula."""
    out = np.full((height, width), -1, np.int64)
    zb = np.full((height, width), -np.inf)
    for i in range(height):
        for j in range(width):
            p = np.array([j + 0.5, height - i - 0.5])
            for fi, (a, b, c) in enumerate(faces):
                A, B, C = xy[a], xy[b], xy[c]
                den = (B[0] - A[0]) * (C[1] - A[1]) - (B[1] - A[1]) * (C[0] - A[0])
                if abs(den) <= 1e-12:
                    continue
                w1 = ((p[0] - A[0]) * (C[1] - A[1]) - (p[1] - A[1]) * (C[0] - A[0])) / den
                w2 = ((B[0] - A[0]) * (p[1] - A[1]) - (B[1] - A[1]) * (p[0] - A[0])) / den
                w0 = 1 - w1 - w2
                if min(w0, w1, w2) < -1e-9:
                    continue
                z = w0 * depth[a] + w1 * depth[b] + w2 * depth[c]
                if z > zb[i, j] or (z == zb[i, j] and fi > out[i, j]):
                    zb[i, j], out[i, j] = z, fi
    return out


def test_rasterize_matches_naive_reference():
    rng = np.random.default_rng(3)
    W, H = 23, 17
    n_tri = 25
    xy = rng.uniform(-4, 27, size=(3 * n_tri, 2))  # some triangles leave the image
    depth = rng.uniform(0, 10, size=3 * n_tri)
    faces = np.arange(3 * n_tri).reshape(-1, 3)
    faces = np.vstack([faces, [[0, 1, 1]], [[2, 2, 2]]])  # degenerate faces cover nothing
    got = rasterize(xy, depth, faces, W, H, chunk=64)  # many small chunks
    want = rasterize_naive(xy, depth, faces, W, H)
    assert (got >= 0).sum() > 50
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(rasterize(xy, depth, faces, W, H), want)  # one chunk


def test_rasterize_exact_coverage_and_depth_order():
    # a square of two triangles (shared diagonal through pixel centres) covers exactly its
    # 4 x 4 pixels, with no crack; a nearer triangle in front wins where it covers
    xy = np.array([[2, 2], [6, 2], [6, 6], [2, 6], [0, 0], [8, 0], [0, 8.0]])
    depth = np.array([1, 1, 1, 1, 0.5, 0.5, 0.5])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    img = rasterize(xy, depth, faces, 8, 8)
    want = np.full((8, 8), -1)
    want[2:6, 2:6] = 1  # rows counted from the top: y in (2, 6) -> rows 2..5
    lower = np.array([[i, j] for i in range(2, 6) for j in range(2, 6)
                      if (j + 0.5) - 2 >= (8 - i - 0.5) - 2])  # below or on the diagonal
    want[lower[:, 0], lower[:, 1]] = 0
    # on-diagonal pixel centres are in both triangles: the tie goes to the higher face index
    for k in range(2, 6):
        want[7 - k, k] = 1
    np.testing.assert_array_equal(img, want)
    # the far triangle 2 is hidden behind the square, visible around it
    img2 = rasterize(xy, depth, np.vstack([faces, [[4, 5, 6]]]), 8, 8)
    np.testing.assert_array_equal(img2[2:6, 2:6], want[2:6, 2:6])
    assert img2[7, 0] == 2 and img2[0, 7] == -1


# ---------------------------------------------------------------------------- views, shading
def test_view_basis_and_projection():
    front = View(0, 0)
    np.testing.assert_allclose(front.basis(), np.eye(3), atol=1e-12)  # right=+X, up=+Y, eye=+Z
    xy, d = project([[1, 2, 3]], View(90, 0))  # from +X: right = -Z, up = +Y, depth = x
    np.testing.assert_allclose(xy, [[-3, 2]], atol=1e-12)
    np.testing.assert_allclose(d, [1], atol=1e-12)
    xy, d = project([[1, 2, 3]], View(0, 90))  # from above: right = +X, up = -Z (front at bottom)
    np.testing.assert_allclose(xy, [[1, -3]], atol=1e-12)
    np.testing.assert_allclose(d, [2], atol=1e-12)


def test_lambert_exact():
    v = View(0, 0)
    r, u, c = v.basis()
    light = (c + 0.4 * u - 0.3 * r) / np.linalg.norm(c + 0.4 * u - 0.3 * r)
    n = np.array([light, -light, [0, 0, 0], [1, 0, 0]])
    np.testing.assert_allclose(lambert(n, v, ambient=0.25),
                               [1.0, 1.0, 0.25, 0.25 + 0.75 * abs(light[0])], atol=1e-12)


def test_label_colors():
    c = label_colors([0, 1, -1, len(PALETTE) + 1])
    np.testing.assert_array_equal(np.round(c * 255).astype(np.uint8),
                                  [_rgb255(PALETTE[0]), _rgb255(PALETTE[1]), _rgb255(UNKNOWN_COLOR),
                                   _rgb255(PALETTE[1])])


# ---------------------------------------------------------------------------- renders
def _two_colour_mesh():
    # two unit quads in the plane z = 0: label 0 on x in [-1, 0], label 1 on x in [0, 1]
    v = np.array([[-1, -0.5, 0], [0, -0.5, 0], [0, 0.5, 0], [-1, 0.5, 0], [1, -0.5, 0], [1, 0.5, 0]])
    f = np.array([[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]])
    return Mesh(v, f), np.array([0, 0, 1, 1])


def test_render_view_two_colours_exact():
    mesh, lab = _two_colour_mesh()
    img = render_view(mesh, label_colors(lab), View(0, 0), 100, shade=False)
    assert img.shape == (100, 100, 3)
    c0, c1, bg = _rgb255(PALETTE[0]), _rgb255(PALETTE[1]), np.array([255, 255, 255])
    # the mesh spans 2 x 1 units in a 2.08-unit-wide image: cols 2..97, rows 26..73
    np.testing.assert_array_equal(img[30:70, 5:47], np.broadcast_to(c0, (40, 42, 3)))
    np.testing.assert_array_equal(img[30:70, 53:95], np.broadcast_to(c1, (40, 42, 3)))
    np.testing.assert_array_equal(img[:20], np.broadcast_to(bg, (20, 100, 3)))
    np.testing.assert_array_equal(img[80:], np.broadcast_to(bg, (20, 100, 3)))
    # seen from behind (azimuth 180) the left/right order flips
    back = render_view(mesh, label_colors(lab), View(180, 0), 100, shade=False)
    np.testing.assert_array_equal(back[50, 10], c1)
    np.testing.assert_array_equal(back[50, 90], c0)


def test_render_figure_two_colours_in_expected_regions():
    mesh, lab = _two_colour_mesh()
    img = render_image(mesh, lab, label_names=["left", "right"], views=[(0, 0), (180, 0)],
                       size=1.5, shade=False, dpi=100)
    H, W, _ = img.shape
    assert W == 300
    c0, c1 = _rgb255(PALETTE[0]), _rgb255(PALETTE[1])
    panel = img[: int(H - 40)]  # above the legend row
    is0 = (panel == c0).all(-1)
    is1 = (panel == c1).all(-1)
    cols = np.arange(W)[None, :].repeat(len(panel), 0)
    # front panel (cols 0..149): label 0 left of label 1; back panel (150..299): mirrored
    assert is0[:, :75].sum() > 1000 and is1[:, 75:150].sum() > 1000
    assert is1[:, 150:225].sum() > 1000 and is0[:, 225:].sum() > 1000
    assert is0[:, 75:225].sum() == 0 and is1[:, :75].sum() == 0 and is1[:, 225:].sum() == 0
    assert cols[is0].size and cols[is1].size


def test_render_shape_legend_names(toy_car):
    fig = render.render_shape(toy_car, np.array([0, 1, 2, 3, 3, 3, 3]),
                              ["root", "body", "spoiler", "wheel"], views=[(0, 0)])
    names = [t.get_text() for t in fig.legends[0].get_texts()]
    assert names == ["body", "spoiler", "wheel"]  # labels of the faces (root owns none)
    fig = render.render_shape(toy_car)  # default: one colour per top-level node, named
    names = [t.get_text() for t in fig.legends[0].get_texts()]
    assert names == ["body", "wheel-front-left", "wheel-front-right", "wheel-back-left",
                     "wheel-back-right"]


def test_render_speed_50k_faces():
    # a 50k-face grid of triangles, one 300 px view, 2x supersampling: well under a second
    # on an idle core (tests allow 10 s on a loaded machine)
    import time

    k = 158
    g = np.stack(np.meshgrid(np.linspace(-1, 1, k + 1), np.linspace(-1, 1, k + 1)), -1).reshape(-1, 2)
    v = np.c_[g, np.sin(3 * g[:, 0]) * 0.2]
    i, j = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
    a = (i * (k + 1) + j).ravel()
    f = np.r_[np.c_[a, a + 1, a + k + 2], np.c_[a, a + k + 2, a + k + 1]]
    assert len(f) > 49_000
    t = time.perf_counter()
    img = render_view((v, f), label_colors(np.arange(len(f)) % 5), View(-35, 25), 300)
    assert time.perf_counter() - t < 10
    assert (img != 255).any(-1).mean() > 0.3


def test_import_is_lazy():
    # importing the package, its modules and the CLI never loads matplotlib
    import subprocess

    code = ("import sys, partminer.viz, partminer.viz.render, partminer.viz.hierarchy, "
            "partminer.viz.report, partminer.cli; print('matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_require_matplotlib_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(ImportError, match=r"partminer\[viz\]"):
        render.require_matplotlib()


# ---------------------------------------------------------------------------- trees
def test_tree_layout_exact():
    #        0
    #      /   \
    #     2     1
    #    / \     \
    #   3   4     5      (any node order; children in index order)
    parent = [-1, 0, 0, 2, 2, 1]
    row, depth, order = tree_layout(parent)
    assert order == [0, 1, 5, 2, 3, 4]
    np.testing.assert_array_equal(depth, [0, 1, 1, 2, 2, 2])
    np.testing.assert_array_equal(row, [0.75, 0, 1.5, 1, 2, 0])  # root: between rows 0 and 1.5
    with pytest.raises(ValueError, match="one rooted tree"):
        tree_layout([-1, 2, 1])  # 1 and 2 form a cycle, unreachable from the root


def _texts(fig):
    return [t.get_text() for ax in fig.axes for t in ax.texts]


def test_plot_hierarchy_texts_and_colours():
    h = CanonicalHierarchy(["root", "wheel", "tire", "rim", "body"], [-1, 0, 1, 1, 0])
    fig = plot_hierarchy(h, {"wheel": 4, "tire": 3, "rim": 2, "body": 1})
    assert _texts(fig) == ["root (0)", "wheel (4)", "tire (3)", "rim (2)", "body (1)"]
    from matplotlib.colors import to_hex

    boxes = [p for p in fig.axes[0].patches]
    assert [to_hex(b.get_edgecolor()) for b in boxes] == [PALETTE[i] for i in range(5)]
    # widest text per depth column; boxes of one column share the left edge
    x = [b.get_x() for b in boxes]
    assert x[1] == x[4] and x[2] == x[3] and x[0] < x[1] < x[2]


def test_plot_scene_graph_texts(toy_car):
    fig = plot_scene_graph(toy_car.graph, [0, 1, -1, 2, 2, 2, 2], ["root", "body", "wheel"])
    assert _texts(fig) == ["car \u2192 root [72]", "body [24]", "spoiler [12]",
                           "wheel-front-left \u2192 wheel [12]", "wheel-front-right \u2192 wheel [12]",
                           "wheel-back-left \u2192 wheel [12]", "wheel-back-right \u2192 wheel [12]"]


# ---------------------------------------------------------------------------- report
def _png_ok(data: bytes) -> tuple[int, int]:
    """Validate a PNG by its chunks (signature, CRCs, IHDR, decompressible IDAT); (w, h)."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, chunks, idat = 8, [], b""
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        (crc,) = struct.unpack(">I", data[pos + 8 + n:pos + 12 + n])
        assert zlib.crc32(kind + body) == crc
        chunks.append(kind)
        if kind == b"IDAT":
            idat += body
        pos += 12 + n
    assert chunks[0] == b"IHDR" and chunks[-1] == b"IEND"
    w, h, bits, ctype = struct.unpack(">IIBB", data[16:26])
    raw = zlib.decompress(idat)
    bpp = {2: 3, 6: 4}[ctype]
    assert bits == 8 and len(raw) == h * (1 + w * bpp)
    return w, h


@pytest.fixture(scope="module")
def _toy_workspace_base(tmp_path_factory):
    """A workspace of three toy cars (tagged) with a hand-made analysis (built once)."""
    import pandas as pd

    from partminer.io import write_glb
    from partminer.runinfo import atomic_write_bytes
    from partminer.workspace import Workspace, ingest

    tmp_path = tmp_path_factory.mktemp("vizws")
    files = []
    for i in range(3):
        dz = 0.3 * i
        s = boxes_shape([((-1, 0.2, -2 - dz), (1, 1, 2 + dz)), ((-1.2, 0, -1.5), (-1, 0.4, -1)),
                         ((1, 0, 1), (1.2, 0.4, 1.5))], [-1, 0, 0, 0],
                        ["car", "body", "wheel" if i < 2 else "Mesh.001", "tire"], [1, 2, 3],
                        f"car{i}", "car")
        p = tmp_path / "models" / f"car{i}.glb"
        p.parent.mkdir(parents=True, exist_ok=True)
        write_glb(s, p)
        files.append(p)
    ws = Workspace.create(tmp_path / "ws", "car")
    ingest([tmp_path / "models"], ws, jobs=1, progress=False)
    nodes = ws.nodes_table()
    nodes["tag"] = nodes["raw_name"].map({"wheel": "wheel", "tire": "wheel", "body": "body"})
    ws.write_nodes_table(nodes)
    h = CanonicalHierarchy(["root", "body", "wheel", "cluster_3"], [-1, 0, 0, 2])
    d = ws.model_dir("analysis")
    h.save(d / "hierarchy.json")
    lab = np.select([nodes["node"] == 0, nodes["raw_name"] == "body"], [0, 1], 2)
    df = pd.DataFrame({"shape_id": nodes["shape_id"], "node": nodes["node"], "label": lab,
                       "label_name": [h.labels[i] for i in lab], "confidence": 1.0})
    buf = io.BytesIO()
    df.to_parquet(buf, index=False)
    atomic_write_bytes(d / "labels.parquet", buf.getvalue())
    return ws.path, h


@pytest.fixture
def toy_workspace(_toy_workspace_base, tmp_path):
    """A fresh copy of the toy workspace: (Workspace, hierarchy, tmp_path)."""
    import shutil

    from partminer.workspace import Workspace

    src, h = _toy_workspace_base
    shutil.copytree(src, tmp_path / "ws")
    return Workspace.open(tmp_path / "ws"), h, tmp_path


def _images(text):
    return [base64.b64decode(b) for b in re.findall(r'src="data:image/png;base64,([^"]+)"', text)]


def test_tag_frequencies_exact(toy_workspace):
    import pandas as pd

    from partminer.viz.report import tag_frequencies

    ws, _, _ = toy_workspace
    nodes = ws.nodes_table()
    labels = pd.read_parquet(ws.path / "models" / "analysis" / "labels.parquet")
    f = tag_frequencies(nodes, labels, ["wheel", "body", "door"])
    # wheel: tagged in all three shapes ("tire" is a synonym) -> 100; the label wheel covers
    # every non-body node -> 100; door: nowhere
    assert f == {"wheel": {"init": 100.0, "final": 100.0}, "body": {"init": 100.0, "final": 100.0},
                 "door": {"init": 0.0, "final": 0.0}}
    nodes.loc[nodes["raw_name"].isin(["wheel", "tire"]) & (nodes["shape_id"] == ws.shape_ids()[0]),
              "tag"] = None
    assert tag_frequencies(nodes, None, ["wheel"]) == {"wheel": {"init": 66.67, "final": None}}


def test_report_sections_and_pngs(toy_workspace):
    from partminer.io import write_glb
    from partminer.viz.report import ReportConfig, build_report, segmented_face_labels, write_report

    ws, h, tmp = toy_workspace
    # a segmentation result: node names = labels (as Segmentation.write_glb writes them)
    seg = boxes_shape([((0, 0, 0), (1, 1, 1)), ((2, 0, 0), (3, 1, 1))], [-1, 0, 0],
                      ["root", "body", "cluster_3"], [1, 2], "seg", "car")
    (tmp / "seg").mkdir()
    write_glb(seg, tmp / "seg" / "a.glb")
    from partminer.io import read

    back = read(tmp / "seg" / "a.glb")
    fl = segmented_face_labels(back, h.labels)
    assert sorted(np.bincount(fl, minlength=4).tolist()) == [0, 0, 12, 12]
    assert set(fl.tolist()) == {1, 3}

    out = write_report(ws, tmp / "out" / "report.html", segmented=tmp / "seg",
                       config=ReportConfig(n=2, views=((0, 0), (-35, 25)), size=1.5))
    text = out.read_text()
    assert (tmp / "out" / "run_report.json").is_file()
    ids = re.findall(r"<section id='(\w+)'>", text)
    assert ids == ["summary", "tags", "hierarchy", "shapes", "segmented"]
    assert "<td>shapes</td><td class=\"n\">3</td>" in text
    assert "<td>nodes</td><td class=\"n\">12</td>" in text
    # the tag cell carries the swatch of the hierarchy label "wheel" (label 2)
    assert (f'<td><span class="sw" style="background:{PALETTE[2]}"></span>wheel</td>'
            '<td class="n">100.0</td><td class="n">100.0</td>') in text
    imgs = _images(text)
    # tag chart, hierarchy, 2 x (render + scene graph), 1 x (render + scene graph)
    assert len(imgs) == 1 + 1 + 2 * 2 + 2
    sizes = [_png_ok(b) for b in imgs]
    assert sizes[2][0] == 300  # two 1.5-inch panels at 100 dpi
    assert "a.glb" in text and "src=" not in re.sub(r'src="data:image/png;base64,[^"]+"', "", text)

    # without analysis and segmentation: no hierarchy, Init only, shapes coloured by tag
    import shutil

    shutil.rmtree(ws.path / "models" / "analysis")
    text = build_report(ws.path, config=ReportConfig(n=1, views=((0, 0),), size=1.0,
                                                     scene_graphs=False))
    assert re.findall(r"<section id='(\w+)'>", text) == ["summary", "tags", "shapes"]
    assert "Final %" not in text and "coloured by input tag" in text
    assert len(_images(text)) == 2


def test_report_cli(toy_workspace, monkeypatch):
    from typer.testing import CliRunner

    from partminer.cli import app

    monkeypatch.setattr(render, "DEFAULT_VIEWS", (View(0, 0, "front"),))  # one view: faster
    ws, _, tmp = toy_workspace
    r = CliRunner().invoke(app, ["report", str(ws.path), "-o", str(tmp / "r.html"), "--n", "1"])
    assert r.exit_code == 0, r.output
    assert "r.html" in r.output
    assert len(_images((tmp / "r.html").read_text())) == 1 + 1 + 2
    r = CliRunner().invoke(app, ["report", str(tmp / "nope")])
    assert r.exit_code == 2 and "nope" in r.output
    r = CliRunner().invoke(app, ["report", str(ws.path), "--segmented", str(tmp / "nodir")])
    assert r.exit_code == 2 and "nodir" in r.output
