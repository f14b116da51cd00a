"""Part features x (App. A): hand-computed values on a cube, a box and a cylinder, and a naive
reference for every vectorised kernel (rasterizer, Embree ray casting, HOG, voxel occupancy,
surface moments)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from partminer.config import PartFeatureConfig
from partminer.errors import ConfigError, ValidationError
from partminer.features import render
from partminer.features.hog import hog, hog_dim
from partminer.features.part import (
    FEATURE_KEYS,
    feature_dims,
    part_features,
    pca_frames,
    surface_moments,
    voxel_occupancy,
)
from partminer.features.render import node_silhouettes, rasterize_triangles
from partminer.scene import Mesh, SceneGraph, Shape

from .conftest import box, boxes_shape

needs_embree = pytest.mark.skipif(not render.has_embree(), reason="embreex is not installed")
BACKENDS = ["numpy", pytest.param("embree", marks=needs_embree)]


# ----------------------------------------------------------------------------- fixtures
def flat_shape(v, f, sid="s") -> Shape:
    return Shape(sid, "test", Mesh(v, f), SceneGraph.flat(len(f)))


def cylinder(r=0.5, half_height=1.0, n=256):
    """A closed cylinder along +Y (n-gon cross-section, a vertex at angle 0)."""
    t = 2 * np.pi * np.arange(n) / n
    ring = np.stack([r * np.cos(t), np.zeros(n), r * np.sin(t)], 1)
    bot = ring + [0, -half_height, 0]
    top = ring + [0, half_height, 0]
    v = np.concatenate([bot, top, [[0, -half_height, 0], [0, half_height, 0]]])
    i = np.arange(n)
    j = (i + 1) % n
    side = np.concatenate([np.stack([i, j, n + j], 1), np.stack([i, n + j, n + i], 1)])
    caps = np.concatenate([np.stack([np.full(n, 2 * n), j, i], 1),
                           np.stack([np.full(n, 2 * n + 1), n + i, n + j], 1)])
    return v, np.concatenate([side, caps])


def random_tree_shape(seed=0, n_parts=8) -> Shape:
    """Random boxes and cylinders under two group nodes, randomly rotated (generic positions)."""
    rng = np.random.default_rng(seed)
    parent = [-1, 0, 0, 1]  # root, two groups, a sub-group
    vs, fs, fn, off = [], [], [], 0
    for p in range(n_parts):
        v, f = box((-0.5, -0.5, -0.5), (0.5, 0.5, 0.5)) if p % 2 else cylinder(0.5, 0.5, 24)
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        v = (v * rng.uniform(0.1, 0.5, 3)) @ q + rng.uniform(-1, 1, 3)
        parent.append(int(rng.integers(1, 4)))
        vs.append(v)
        fs.append(f + off)
        fn.append(np.full(len(f), len(parent) - 1))
        off += len(v)
    # the sub-group (node 3) also owns faces of its own
    fn[0][:] = 3
    graph = SceneGraph(parent, [None] * len(parent), np.concatenate(fn))
    return Shape(f"rand{seed}", "test", Mesh(np.concatenate(vs), np.concatenate(fs)), graph)


# ----------------------------------------------------------------------------- naive references
def brute_raster(tri, target, n_targets, R):
    """Every pixel centre against every triangle (edge functions, inclusive)."""
    out = np.zeros((n_targets, R, R), bool)
    for (p0, p1, p2), t in zip(tri, target):
        (x0, y0), (x1, y1), (x2, y2) = p0, p1, p2
        if (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0) == 0:
            continue
        for i in range(R):
            for j in range(R):
                e = [(x1 - x0) * (i - y0) - (y1 - y0) * (j - x0),
                     (x2 - x1) * (i - y1) - (y2 - y1) * (j - x1),
                     (x0 - x2) * (i - y2) - (y0 - y2) * (j - x2)]
                if all(a >= 0 for a in e) or all(a <= 0 for a in e):
                    out[t, i, j] = True
    return out


def hog_loop(img, cell=8, block=2, bins=9, eps=1e-5):
    """Dalal-Triggs HOG, one pixel at a time (the scikit-image recipe)."""
    R = img.shape[0]
    img = img.astype(float)
    nc = R // cell
    hist = np.zeros((nc, nc, bins))
    for r in range(nc * cell):
        for c in range(nc * cell):
            gr = img[r + 1, c] - img[r - 1, c] if 0 < r < R - 1 else 0.0
            gc = img[r, c + 1] - img[r, c - 1] if 0 < c < R - 1 else 0.0
            mag = math.hypot(gr, gc)
            if mag == 0:
                continue
            ang = math.degrees(math.atan2(gr, gc)) % 180.0
            b = int(ang // (180.0 / bins)) % bins
            hist[r // cell, c // cell, b] += mag / (cell * cell)
    out = []
    for bi in range(nc - block + 1):
        for bj in range(nc - block + 1):
            v = hist[bi : bi + block, bj : bj + block].ravel()
            v = v / math.sqrt((v**2).sum() + eps**2)
            v = np.minimum(v, 0.2)
            v = v / math.sqrt((v**2).sum() + eps**2)
            out.append(v)
    return np.concatenate(out)


def voxel_loop(v, f, fnode, parent, G):
    lo, hi = v.min(0), v.max(0)
    side = (hi - lo).max()
    origin = (lo + hi) / 2 - side / 2
    h = side / G
    k = len(parent)
    sets = [set() for _ in range(k)]
    for t, corners in enumerate(v[f]):
        lens = [np.linalg.norm(corners[(e + 1) % 3] - corners[e]) for e in range(3)]
        e = int(np.argmax(lens))
        q0, q1, q2 = corners[e], corners[(e + 1) % 3], corners[(e + 2) % 3]
        L = lens[e]
        pts = []
        if L <= h / 2:
            pts = list(corners)
        else:
            height = np.linalg.norm(np.cross(q1 - q0, q2 - q0)) / L
            nh = max(math.ceil(height / (h / 2)), 1)
            for j in range(nh + 1):
                tt = j / nh
                a, b = q0 + tt * (q2 - q0), q1 + tt * (q2 - q1)
                nj = max(math.ceil(L * (1 - tt) / (h / 2)), 1)
                pts += [a + (i / nj) * (b - a) for i in range(nj + 1)]
        for p in pts:
            x, y, z = (min(max(math.floor(c), 0), G - 1) for c in (p - origin) / h)
            node = fnode[t]
            while node >= 0:
                sets[node].add((x * G + y) * G + z)
                node = parent[node]
    return sets


# ----------------------------------------------------------------------------- the unit cube
CUBE_SQUARE = np.zeros((32, 32), bool)
# pixel centres (i + 0.5) / 32 - 0.5 within +-0.5/sqrt(3) = 0.2887: i = 7 .. 24
CUBE_SQUARE[7:25, 7:25] = True


@pytest.mark.parametrize("backend", BACKENDS)
def test_cube_silhouettes_are_centred_squares(backend):
    v, f = box()
    sil = node_silhouettes(v, f, np.zeros(len(f), int), np.array([-1]), 32, backend)
    assert sil.shape == (1, 3, 32, 32)
    for a in range(3):
        np.testing.assert_array_equal(sil[0, a], CUBE_SQUARE)


@pytest.mark.parametrize("backend", BACKENDS)
def test_cube_features_hand_computed(backend):
    v, f = box((0, 0, 0), (2, 2, 2))  # side 2: the whole-shape normalisation makes it 1/sqrt(3)
    x = part_features(flat_shape(v, f), PartFeatureConfig(backend=backend))
    assert set(x) == set(FEATURE_KEYS)
    assert all(a.dtype == np.float32 and a.shape[0] == 1 for a in x.values())
    np.testing.assert_allclose(x["com"], [[0, 0, 0]], atol=1e-7)
    np.testing.assert_allclose(x["diameter"], [[1.0]], rtol=1e-6)
    # isotropic covariance: the canonical axes in index order, all positive
    np.testing.assert_array_equal(x["pca"], np.eye(3).reshape(1, 9))
    # the cube fills the 30^3 grid: its surface occupies the outer shell, 30^3 - 28^3 voxels
    assert x["area"][0, 0] == np.float32((30**3 - 28**3) / 30**3)
    ref = np.concatenate([hog_loop(CUBE_SQUARE)] * 3)
    np.testing.assert_allclose(x["lfd"][0], ref, atol=1e-6)


def test_box_pca_axes_by_decreasing_extent():
    v, f = box((0, 0, 0), (1, 2, 3))
    x = part_features(flat_shape(v, f))
    np.testing.assert_allclose(x["pca"].reshape(3, 3), [[0, 0, 1], [0, 1, 0], [1, 0, 0]], atol=1e-6)
    np.testing.assert_allclose(x["diameter"], [[1.0]], rtol=1e-6)


def test_pca_axes_flipped_towards_up():
    v, f = box((0, 0, 0), (1, 2, 3))
    c, s = math.cos(0.5), math.sin(0.5)
    rot = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])  # about X: mixes Y and Z
    x = part_features(flat_shape(v @ rot.T, f))
    frame = x["pca"].reshape(3, 3)
    # longest axis = rotated Z = (0, -s, c): flipped to (0, s, -c) so that its y is positive
    np.testing.assert_allclose(frame[0], [0, s, -c], atol=1e-6)
    np.testing.assert_allclose(frame[1], [0, c, s], atol=1e-6)
    np.testing.assert_allclose(frame[2], [1, 0, 0], atol=1e-6)
    for mirrored in (v * [1, -1, 1], v * [1, 1, -1]):  # mirror images give the same frame
        y = part_features(flat_shape(mirrored @ rot.T, f[:, ::-1]))
        assert (y["pca"].reshape(3, 3)[:2, 1] > 0).all()


def test_pca_frames_sign_rule_and_zero():
    cov = np.zeros((2, 3, 3))
    cov[0] = np.diag([1.0, 2.0, 3.0])
    out = pca_frames(cov)
    np.testing.assert_array_equal(out[0], [[0, 0, 1], [0, 1, 0], [1, 0, 0]])
    np.testing.assert_array_equal(out[1], np.zeros((3, 3)))


# ----------------------------------------------------------------------------- the cylinder
def _disc(R, radius_px):
    c = np.arange(R) - (R / 2 - 0.5)
    d2 = c[:, None] ** 2 + c[None, :] ** 2
    # no pixel centre within 0.005 px of the circle, so the 256-gon gives the circle's image
    assert np.abs(np.sqrt(d2) - radius_px).min() > 0.005
    return d2 <= radius_px**2


@pytest.mark.parametrize("backend", BACKENDS)
def test_cylinder_circle_along_axis_rectangle_across(backend):
    v, f = cylinder(0.5, 1.0, 256)  # bbox 1 x 2 x 1, diagonal sqrt(6)
    x = part_features(flat_shape(v, f), PartFeatureConfig(backend=backend))
    sil = node_silhouettes(v, f, np.zeros(len(f), int), np.array([-1]), 32, backend)
    r_px = 0.5 / math.sqrt(6) * 32  # 6.532 px
    np.testing.assert_array_equal(sil[0, 1], _disc(32, r_px))  # along Y: a disc
    # along X: columns = Y (half-height 13.06 px: 3..28), rows = Z (radius 6.53 px: 9..22)
    rect_x = np.zeros((32, 32), bool)
    rect_x[9:23, 3:29] = True
    np.testing.assert_array_equal(sil[0, 0], rect_x)
    # along Z: columns = X (9..22), rows = Y (3..28)
    np.testing.assert_array_equal(sil[0, 2], rect_x.T)
    np.testing.assert_allclose(x["com"], [[0, 0, 0]], atol=1e-7)
    np.testing.assert_allclose(x["diameter"], [[1.0]], rtol=1e-6)
    # the axis (variance 1/3 on the side, 1 on the caps) beats the radius: Y first, then X, Z
    np.testing.assert_allclose(x["pca"].reshape(3, 3), [[0, 1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-6)
    ref = np.concatenate([hog_loop(s) for s in sil[0]])
    np.testing.assert_allclose(x["lfd"][0], ref, atol=1e-6)


# ----------------------------------------------------------------------------- the tree
def test_child_values_in_whole_shape_frame_and_union():
    # root > a (box [0,1]^3), b (box [1.5,3] x [0,1] x [0,1]); whole bbox 3 x 1 x 1
    shape = boxes_shape([((0, 0, 0), (1, 1, 1)), ((1.5, 0, 0), (3, 1, 1))], [-1, 0, 0],
                        ["root", "a", "b"], [1, 2])
    x = part_features(shape)
    d = math.sqrt(11)  # whole-shape diagonal
    np.testing.assert_allclose(x["diameter"][:, 0], [1, math.sqrt(3) / d, math.sqrt(1.5**2 + 2) / d], rtol=1e-6)
    com_a = np.array([0.5 - 1.5, 0, 0]) / d
    com_b = np.array([2.25 - 1.5, 0, 0]) / d
    np.testing.assert_allclose(x["com"][1], com_a, atol=1e-7)
    np.testing.assert_allclose(x["com"][2], com_b, atol=1e-7)
    area_a, area_b = 6.0, 2 * 1 + 4 * 1.5
    np.testing.assert_allclose(x["com"][0], (area_a * com_a + area_b * com_b) / (area_a + area_b), atol=1e-7)
    # the inner node's LFD is that of its subtree's faces alone (own normalisation)
    alone = part_features(flat_shape(shape.mesh.vertices, shape.mesh.faces))
    np.testing.assert_allclose(x["lfd"][0], alone["lfd"][0], atol=1e-6)
    sub = shape.mesh.submesh(shape.graph.face_node == 2)
    np.testing.assert_allclose(x["lfd"][2], part_features(flat_shape(sub.vertices, sub.faces))["lfd"][0], atol=1e-6)


def test_inner_node_is_union_of_children():
    shape = random_tree_shape(3)
    g, m = shape.graph, shape.mesh
    x = part_features(shape)
    v = m.vertices
    v = (v - (v.min(0) + v.max(0)) / 2) / np.linalg.norm(v.max(0) - v.min(0))
    occ = voxel_occupancy(v, m.faces, g.face_node, g.parent, 30)
    for n in range(g.n_nodes):
        fa = g.faces_of(n)
        own = np.flatnonzero(g.face_node == n)
        expect = occ_of(v, m.faces, own) if len(own) else np.zeros(30**3, bool)
        for c in g.children(n):
            expect |= occ[c]
        np.testing.assert_array_equal(occ[n], expect)
        assert x["area"][n, 0] == np.float32(occ[n].sum() / 30**3)
        if len(fa) == 0:  # an empty group: zeros (see test_empty_node_gets_zeros)
            assert not x["com"][n].any() and x["diameter"][n, 0] == 0
            continue
        w = m.face_areas[fa]
        cen = v[m.faces[fa]].mean(axis=1)
        np.testing.assert_allclose(x["com"][n], (w[:, None] * cen).sum(0) / w.sum(), atol=1e-6)
        pts = v[m.faces[fa]].reshape(-1, 3)
        np.testing.assert_allclose(x["diameter"][n, 0], np.linalg.norm(pts.max(0) - pts.min(0)), rtol=1e-5)


def occ_of(v, faces, own):
    """Occupancy of some faces in the whole object's grid (mark them as node 1 of 2)."""
    fn = np.zeros(len(faces), int)
    fn[own] = 1
    return voxel_occupancy(v, faces, fn, np.array([-1, 0]), 30)[1]


@pytest.mark.parametrize("backend", BACKENDS)
def test_wrapper_nodes_share_their_childs_features(backend):
    # root > wrapper > wrapper > {a, b}; root also owns a box, so only nodes 1 and 2 are wrappers
    shape = boxes_shape([((0, 0, 0), (1, 1, 1)), ((1.5, 0, 0), (3, 1, 1)), ((0, 2, 0), (0.5, 3, 2))],
                        [-1, 0, 1, 2, 2], ["root", "w1", "w2", "a", "b"], [3, 4, 0])
    from partminer.features.render import geometry_representative

    g = shape.graph
    np.testing.assert_array_equal(geometry_representative(g.face_node, g.parent), [0, 2, 2, 3, 4])
    x = part_features(shape, PartFeatureConfig(backend=backend))
    m = shape.mesh
    sil = node_silhouettes(m.vertices, m.faces, g.face_node, g.parent, 32, backend)
    # node 2's geometry is a + b: the same as a flat shape of those faces
    sub = m.submesh(g.face_node >= 3)
    alone = node_silhouettes(sub.vertices, sub.faces, np.zeros(sub.n_faces, int), np.array([-1]), 32, backend)
    np.testing.assert_array_equal(sil[2], alone[0])
    np.testing.assert_array_equal(sil[1], sil[2])
    for key in FEATURE_KEYS:
        np.testing.assert_array_equal(x[key][1], x[key][2])
    ref = np.concatenate([hog_loop(v) for v in sil[1]])
    np.testing.assert_allclose(x["lfd"][1], ref, atol=1e-6)


def test_empty_node_gets_zeros():
    v, f = box()
    graph = SceneGraph([-1, 0, 0], ["root", "full", "empty"], np.ones(len(f), int))
    x = part_features(Shape("e", "t", Mesh(v, f), graph))
    for key in FEATURE_KEYS:
        assert not x[key][2].any(), key
        np.testing.assert_array_equal(x[key][0], x[key][1])


# ----------------------------------------------------------------------------- kernels vs naive
def test_rasterizer_matches_brute_force():
    rng = np.random.default_rng(0)
    R = 16
    tri = rng.uniform(-3, R + 2, (200, 3, 2))
    tri[:20] = rng.uniform(0, R, (20, 3, 2)) * 0.1 + rng.uniform(0, R, (20, 1, 2))  # tiny ones
    tri[20, 2] = tri[20, 1]  # degenerate
    tgt = rng.integers(0, 3, 200)
    np.testing.assert_array_equal(rasterize_triangles(tri, tgt, 3, R), brute_raster(tri, tgt, 3, R))


def test_rasterizer_has_no_cracks_on_shared_edges():
    # a square split along its diagonal: the diagonal passes through pixel centres
    tri = np.array([[[2, 2], [10, 2], [10, 10]], [[2, 2], [10, 10], [2, 10]]], float)
    img = rasterize_triangles(tri, np.zeros(2, int), 1, 12)
    expect = np.zeros((12, 12), bool)
    expect[2:11, 2:11] = True
    np.testing.assert_array_equal(img[0], expect)


def test_numpy_silhouettes_match_brute_force_projection():
    shape = random_tree_shape(1, 4)
    g, m = shape.graph, shape.mesh
    R = 12
    sil = node_silhouettes(m.vertices, m.faces, g.face_node, g.parent, R, "numpy")
    lo, hi, _ = render.node_frames(m.vertices, m.faces, g.face_node, g.parent)
    centre, diag = render.lfd_normalisation(lo, hi)
    for n in range(g.n_nodes):
        fa = g.faces_of(n)
        p = (m.vertices[m.faces[fa]] - centre[n]) / diag[n]
        for a, (cu, cv) in enumerate(render.VIEW_AXES):
            t2 = (p[:, :, [cu, cv]] + 0.5) * R - 0.5
            ref = brute_raster(t2, np.zeros(len(fa), int), 1, R)[0]
            np.testing.assert_array_equal(sil[n, a], ref)


@needs_embree
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_embree_and_numpy_silhouettes_agree(seed):
    shape = random_tree_shape(seed)
    g, m = shape.graph, shape.mesh
    a = node_silhouettes(m.vertices, m.faces, g.face_node, g.parent, 32, "numpy")
    b = node_silhouettes(m.vertices, m.faces, g.face_node, g.parent, 32, "embree")
    assert a.any()
    np.testing.assert_array_equal(a, b)


def test_chunked_paths_give_the_same_images(monkeypatch):
    shape = random_tree_shape(4)
    g, m = shape.graph, shape.mesh
    whole = node_silhouettes(m.vertices, m.faces, g.face_node, g.parent, 32, "numpy")
    monkeypatch.setattr(render, "_CHUNK", 7)  # many chunks of (face, node) pairs and of rows
    np.testing.assert_array_equal(node_silhouettes(m.vertices, m.faces, g.face_node, g.parent, 32, "numpy"), whole)


def test_backend_selection():
    assert render.silhouette_backend("numpy") == "numpy"
    assert render.silhouette_backend("auto") == "numpy"  # measured faster, same images
    if render.has_embree():
        assert render.silhouette_backend("embree") == "embree"
    with pytest.raises(ValueError, match="back end"):
        render.silhouette_backend("opengl")


def test_hog_matches_loop_reference():
    rng = np.random.default_rng(0)
    imgs = rng.random((3, 32, 32)).astype(np.float32)
    imgs[1] = imgs[1] > 0.5
    imgs[2] = 0.0  # empty silhouette -> zeros
    out = hog(imgs)
    assert out.shape == (3, hog_dim(32)) and hog_dim(32) == 324
    for i in range(3):
        np.testing.assert_allclose(out[i], hog_loop(imgs[i]), atol=1e-6)
    assert not out[2].any()
    out16 = hog(imgs[:1], cell=4, block=3, bins=6)
    np.testing.assert_allclose(out16[0], hog_loop(imgs[0], 4, 3, 6), atol=1e-6)


def test_voxel_occupancy_matches_loop_reference():
    shape = random_tree_shape(2, 5)
    g, m = shape.graph, shape.mesh
    for G in (7, 30):
        occ = voxel_occupancy(m.vertices, m.faces, g.face_node, g.parent, G)
        ref = voxel_loop(m.vertices, m.faces, g.face_node, g.parent, G)
        for n in range(g.n_nodes):
            assert set(np.flatnonzero(occ[n]).tolist()) == ref[n]


def test_surface_moments_of_a_triangle():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    area, first, second = surface_moments(v, np.array([[0, 1, 2]]), np.array([0]), SceneGraph.flat(1))
    assert area[0] == 0.5
    np.testing.assert_allclose(first[0] / area[0], [1 / 3, 1 / 3, 0])
    # E[x^2] = 1/6 and E[xy] = 1/12 on the standard simplex
    np.testing.assert_allclose(second[0] / area[0], [[1 / 6, 1 / 12, 0], [1 / 12, 1 / 6, 0], [0, 0, 0]])


# ----------------------------------------------------------------------------- interfaces
def test_dims_match_the_embedding_network():
    import torch

    from partminer.analysis.embedding import PART_TOWERS, part_embedding

    dims = feature_dims()
    assert dims == {"lfd": 972, "pca": 9, "com": 3, "diameter": 1, "area": 1}
    assert set(dims) == set(PART_TOWERS)
    x = part_features(random_tree_shape(0))
    assert {k: a.shape[1] for k, a in x.items()} == dims
    net = part_embedding(dims)
    out = net({k: torch.from_numpy(a) for k, a in x.items()})
    assert out.shape == (len(x["lfd"]), 64)
    cfg = PartFeatureConfig(resolution=64, hog_cell=16)
    assert feature_dims(cfg)["lfd"] == 972
    assert part_features(random_tree_shape(0), cfg)["lfd"].shape[1] == 972


def test_config_checks():
    with pytest.raises(ConfigError, match="fewer than one block"):
        PartFeatureConfig(resolution=8, hog_cell=8)
    with pytest.raises(ConfigError, match="backend"):
        PartFeatureConfig(backend="gl")
    assert PartFeatureConfig.from_dict(PartFeatureConfig().to_dict()) == PartFeatureConfig()


def test_bad_shape_is_a_clear_error():
    v, f = box()
    bad = Shape("bad", "t", Mesh(v, f + 10), SceneGraph.flat(len(f)), source="/data/bad.glb")
    with pytest.raises(ValidationError, match="bad.glb"):
        part_features(bad)


# ----------------------------------------------------------------------------- workspace + CLI
def _toy_workspace(tmp_path, n=3):
    ws_mod = pytest.importorskip("partminer.workspace")
    from partminer.io import write_glb

    files = []
    for i in range(n):
        s = random_tree_shape(10 + i, 4)
        p = tmp_path / "models" / f"m{i}.glb"
        p.parent.mkdir(parents=True, exist_ok=True)
        write_glb(s, p)
        files.append(p)
    ws = ws_mod.Workspace.create(tmp_path / "ws", "test")
    ws_mod.ingest(files, ws, jobs=1, progress=False)
    return ws_mod.Workspace.open(tmp_path / "ws")


def test_workspace_cache_skip_and_force(tmp_path):
    from partminer.errors import WorkspaceError
    from partminer.features.part import STAGE, compute_part_features, load_part_features

    ws = _toy_workspace(tmp_path)
    ids = ws.shape_ids()
    assert len(ids) == 3
    with pytest.raises(WorkspaceError, match="partminer features"):
        load_part_features(ws)
    rep = compute_part_features(ws, jobs=1, progress=False)
    assert rep["computed"] == ids and rep["skipped"] == [] and rep["failed"] == {}
    feats = load_part_features(ws)
    for sid in ids:
        direct = part_features(ws.load_shape(sid))
        for key in FEATURE_KEYS:
            np.testing.assert_array_equal(feats[sid][key], direct[key])
    assert (ws.path / "arrays" / STAGE / f"run_{STAGE}.json").is_file()
    rep2 = compute_part_features(ws, jobs=1, progress=False)
    assert rep2["computed"] == [] and rep2["skipped"] == ids
    rep3 = compute_part_features(ws, jobs=1, force=True, progress=False)
    assert rep3["computed"] == ids
    # a different configuration invalidates the cache
    rep4 = compute_part_features(ws, jobs=1, config=PartFeatureConfig(resolution=64, hog_cell=16), progress=False)
    assert rep4["computed"] == ids


def test_cli_features(tmp_path):
    from typer.testing import CliRunner

    from partminer.cli import app

    ws = _toy_workspace(tmp_path, 2)
    runner = CliRunner()
    res = runner.invoke(app, ["features", str(ws.path), "--jobs", "1"])
    assert res.exit_code == 0, res.output
    assert "2 shapes computed" in res.output and "lfd 972" in res.output
    res = runner.invoke(app, ["features", str(ws.path), "--jobs", "1"])
    assert res.exit_code == 0 and "0 shapes computed" in res.output and "2 cached" in res.output
    res = runner.invoke(app, ["features", str(tmp_path / "nope")])
    assert res.exit_code == 1 and "not a partminer workspace" in res.output


@pytest.mark.realdata
def test_real_models_give_finite_features(real_data):
    from partminer import io as pio

    files = sorted(real_data.glob("kenney-car-kit/**/*.glb"))[:4] + sorted(real_data.glob("quaternius/**/*.fbx"))[:2]
    assert files
    for p in files:
        s = pio.read(p)
        x = part_features(s)
        for key in FEATURE_KEYS:
            assert np.isfinite(x[key]).all(), (p, key)
        assert x["diameter"][0, 0] == pytest.approx(1.0, abs=1e-6)  # the root in its own frame
        assert (x["area"] > 0).all() and (x["area"] <= x["area"][0, 0] + 1e-7).all()
