"""Tests of the per-face features y (App. B): a naive loop reference of every descriptor, exact
values on tiny inputs (plane, sphere, cylinder, hand-placed points), invariances, determinism,
subsets and input errors."""

from __future__ import annotations

import numpy as np
import pytest

from partminer import geometry
from partminer.analysis.embedding import FACE_TOWERS, face_network
from partminer.config import FaceFeatureConfig
from partminer.errors import ConfigError, ValidationError
from partminer.features.face import (
    FACE_FEATURE_GROUPS,
    bilinear_histogram,
    face_feature_dims,
    face_features,
    feature_matrix,
    lpca_ratios,
    quadric_curvature,
    shape_context_dd,
)
from partminer.scene import Mesh

from .conftest import box

# ----------------------------------------------------------------------------- test meshes


def grid_plane(n=24, size=1.0):
    """A flat square in the XZ plane (normal +Y), 2 n^2 faces."""
    t = np.linspace(0, size, n + 1)
    x, z = np.meshgrid(t, t, indexing="ij")
    v = np.stack([x.ravel(), np.zeros(x.size), z.ravel()], axis=1)
    i = np.arange(n)[:, None] * (n + 1) + np.arange(n)[None, :]
    a, b, c, d = i, i + 1, i + n + 1, i + n + 2
    f = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    return v, f


def uv_sphere(n_lat=40, n_lon=80, r=1.0):
    """A closed UV sphere with outward normals."""
    th = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    t, p = np.meshgrid(th, ph, indexing="ij")
    v = np.stack([np.sin(t) * np.cos(p), np.cos(t), np.sin(t) * np.sin(p)], -1).reshape(-1, 3) * r
    v = np.concatenate([v, [[0, r, 0], [0, -r, 0]]])
    top, bot = len(v) - 2, len(v) - 1
    faces = []
    ring = lambda i, j: i * n_lon + (j % n_lon)
    for j in range(n_lon):
        faces.append([top, ring(0, j + 1), ring(0, j)])
        faces.append([bot, ring(n_lat - 2, j), ring(n_lat - 2, j + 1)])
        for i in range(n_lat - 2):
            faces.append([ring(i, j), ring(i, j + 1), ring(i + 1, j + 1)])
            faces.append([ring(i, j), ring(i + 1, j + 1), ring(i + 1, j)])
    f = np.array(faces)
    # make the orientation outward (the winding above is checked, not assumed)
    fn = geometry.face_normals(v, f)
    flip = (fn * geometry.face_centroids(v, f)).sum(1) < 0
    f[flip] = f[flip][:, ::-1]
    return v, f


def cylinder(r=0.05, h=1.0, n_around=64, n_along=64):
    """An open cylinder along +X (no caps), outward normals."""
    a = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    x = np.linspace(-h / 2, h / 2, n_along + 1)
    X, A = np.meshgrid(x, a, indexing="ij")
    v = np.stack([X.ravel(), r * np.cos(A).ravel(), r * np.sin(A).ravel()], 1)
    idx = lambda i, j: i * n_around + (j % n_around)
    f = []
    for i in range(n_along):
        for j in range(n_around):
            f.append([idx(i, j), idx(i, j + 1), idx(i + 1, j + 1)])
            f.append([idx(i, j), idx(i + 1, j + 1), idx(i + 1, j)])
    f = np.array(f)
    fn = geometry.face_normals(v, f)
    c = geometry.face_centroids(v, f)
    radial = c.copy()
    radial[:, 0] = 0
    flip = (fn * radial).sum(1) < 0
    f[flip] = f[flip][:, ::-1]
    return v, f


def small_scene():
    """Two boxes and a coarse sphere: 12 + 12 + 112 faces, several components."""
    v1, f1 = box((0, 0, 0), (1, 0.2, 0.6))
    v2, f2 = box((0.2, 0.2, 0.1), (0.4, 0.9, 0.3))
    v3, f3 = uv_sphere(8, 8, 0.2)
    v3 = v3 + [0.75, 0.45, 0.3]
    v = np.concatenate([v1, v2, v3])
    f = np.concatenate([f1, f2 + len(v1), f3 + len(v1) + len(v2)])
    return Mesh(v, f)


SMALL = FaceFeatureConfig(n_samples=400, n_neighbors=12, sc_points=64, dtype="float64")

# ----------------------------------------------------------------------------- naive reference


def _naive_cloud(mesh, c, seed):
    v = np.asarray(mesh.vertices, float)
    lo, hi = v.min(0), v.max(0)
    vn = (v - (lo + hi) / 2) * (1.0 / np.linalg.norm(hi - lo))
    rng = np.random.default_rng(seed)
    pts, fi = geometry.sample_surface(vn, mesh.faces, c.n_samples, rng)
    fnorm = geometry.face_normals(vn, mesh.faces)
    area = geometry.face_areas(vn, mesh.faces).sum()
    return vn, pts, fnorm[fi], fnorm, area


def _naive_scale(points, normals, q, nq, k, self_index, area, c):
    """All per-scale descriptors of one query point, with plain loops."""
    d = np.linalg.norm(points - q, axis=1)
    order = [i for i in np.argsort(d, kind="stable") if i != self_index][:k]
    rho = d[order[-1]]
    off = [(points[i] - q) / rho for i in order]
    off = np.array(off)
    mean = off.mean(0)
    cov = sum(np.outer(o - mean, o - mean) for o in off) / k
    lam = sorted(np.linalg.eigvalsh(cov), reverse=True)
    lam = [max(x, 0) for x in lam]
    s = sum(lam)
    g = c.lpca_eps * s + np.finfo(float).tiny
    lpca = [lam[0] / (s + g), lam[1] / (s + g), lam[2] / (s + g),
            lam[1] / (lam[0] + g), lam[2] / (lam[0] + g), lam[2] / (lam[1] + g)]
    heights = [float(np.dot(o, nq)) for o in off]
    n_level = len(points)
    lvar = [np.trace(cov), np.var(heights), np.linalg.norm(mean), float(np.dot(mean, nq)),
            rho / np.sqrt(k * area / (np.pi * n_level))]
    # curvature: least squares quadric in a tangent frame from an SVD (frame-independent result)
    _, _, vt = np.linalg.svd(np.eye(3) - np.outer(nq, nq))
    t1, t2 = vt[0], vt[1]
    rows, hs = [], []
    for o in off:
        u, w = np.dot(o, t1), np.dot(o, t2)
        rows.append([u * u, u * w, w * w, u, w, 1.0])
        hs.append(np.dot(o, nq))
    # the ridge as extra rows sqrt(ridge * k * w) e_i with target 0
    w = np.sqrt(c.quadric_ridge * k * np.array([1, 0.5, 1, 1, 1, 1]))
    A = np.concatenate([np.array(rows), np.diag(w)])
    hs = np.concatenate([hs, np.zeros(6)])
    a, b, cc, hu, hv, _ = np.linalg.lstsq(A, hs, rcond=None)[0]
    # shape operator of the Monge patch, eigenvalues = principal curvatures
    I = np.array([[1 + hu * hu, hu * hv], [hu * hv, 1 + hv * hv]])
    II = np.array([[2 * a, b], [b, 2 * cc]]) / np.sqrt(1 + hu * hu + hv * hv)
    kap = np.sort(np.real(np.linalg.eigvals(-np.linalg.solve(I, II))))[::-1] / rho
    kap = np.clip(kap, -c.curvature_clip, c.curvature_clip)
    nv = 1 - np.mean([abs(np.dot(normals[i], nq)) for i in order])
    curv = [kap[0], kap[1], (kap[0] + kap[1]) / 2, nv]
    # spin image, bilinear
    na, nb = c.si_alpha_bins, c.si_beta_bins
    si = np.zeros((na, nb))
    for o in off:
        beta = np.dot(o, nq)
        alpha = np.sqrt(max(np.dot(o, o) - beta * beta, 0))
        x = min(max(alpha * na - 0.5, 0), na - 1)
        y = min(max((beta + 1) * nb / 2 - 0.5, 0), nb - 1)
        i0, j0 = min(int(np.floor(x)), na - 2), min(int(np.floor(y)), nb - 2)
        fx, fy = x - i0, y - j0
        si[i0, j0] += (1 - fx) * (1 - fy)
        si[i0, j0 + 1] += (1 - fx) * fy
        si[i0 + 1, j0] += fx * (1 - fy)
        si[i0 + 1, j0 + 1] += fx * fy
    return {"curvature": curv, "lpca": lpca, "lvar": lvar, "si": list(si.ravel() / k)}


def _naive_sc_dd(q, refs, c):
    edges = [c.sc_r_min * 2**j for j in range(c.sc_radial_bins - 1)]
    sc = np.zeros((c.sc_radial_bins, c.sc_elevation_bins, c.sc_azimuth_bins))
    dd = np.zeros(c.dd_bins)
    for p in refs:
        dx, dy, dz = p - q  # right = x, up = y, front = z
        dist = np.sqrt(dx * dx + dy * dy + dz * dz)
        r = sum(dist >= e for e in edges)
        cos = dy / dist if dist > 0 else 0.0
        e = min(int(np.floor((cos + 1) / 2 * c.sc_elevation_bins + 1e-6)), c.sc_elevation_bins - 1)
        ang = np.arctan2(dz, dx) + np.pi
        z = int(np.floor(ang / (2 * np.pi) * c.sc_azimuth_bins + 1e-6)) % c.sc_azimuth_bins
        sc[r, e, z] += 1
        dd[min(int(np.floor(dist * c.dd_bins)), c.dd_bins - 1)] += 1
    return list(sc.ravel() / len(refs)), list(dd / len(refs))


def _naive_map(q, nq, points, normals, c):
    d = np.linalg.norm(points - q, axis=1)
    order = np.argsort(d, kind="stable")[: c.map_neighbors]
    for i in order:
        if np.dot(normals[i], nq) >= c.map_min_cos:
            return i
    return order[0]


def naive_face_features(mesh, c, seed, fine_at_samples=False):
    vn, pts, pnorm, fnorm, area = _naive_cloud(mesh, c, seed)
    out = {g: [] for g in FACE_FEATURE_GROUPS}
    refs = pts[-c.sc_points:]
    for f in range(mesh.n_faces):
        q = vn[mesh.faces[f]].mean(0)
        nq = fnorm[f]
        row = {g: [] for g in ("curvature", "lpca", "lvar", "si")}
        for lev in c.scale_levels:
            n_l = min(c.n_samples, max(c.n_neighbors + 1, c.n_samples // 4**lev))
            P, N = pts[:n_l], pnorm[:n_l]
            if lev < c.coarse_from_level and not fine_at_samples:
                r = _naive_scale(P, N, q, nq, c.n_neighbors, -1, area, c)
            else:
                s = _naive_map(q, nq, P, N, c)
                r = _naive_scale(P, N, P[s], N[s], c.n_neighbors, s, area, c)
            for g in row:
                row[g] += list(r[g])
        for g, val in row.items():
            out[g].append(val)
        n_l = min(c.n_samples, max(c.n_neighbors + 1, c.n_samples // 4**c.global_level))
        s = _naive_map(q, nq, pts[:n_l], pnorm[:n_l], c)
        sc, dd = _naive_sc_dd(pts[s], refs, c)
        out["sc"].append(sc)
        out["dd"].append(dd)
        out["pp"].append(q)
        out["pn"].append(nq)
    return {g: np.array(v, dtype=float) for g, v in out.items()}


@pytest.mark.parametrize("evaluate", ["faces", "samples"])
def test_matches_naive_reference(evaluate):
    mesh = small_scene()
    c = SMALL.replace(evaluate=evaluate)
    y = face_features(mesh, c, rng=3)
    ref = naive_face_features(mesh, c, 3, fine_at_samples=(evaluate == "samples"))
    for g in FACE_FEATURE_GROUPS:
        assert y[g].shape == ref[g].shape, g
        # curvature: the naive fit has no ridge term and uses another tangent frame
        tol = 1e-7 if g == "curvature" else 1e-9  # curvature: lstsq vs normal equations
        np.testing.assert_allclose(y[g], ref[g], rtol=tol, atol=tol * 10, err_msg=g)


def test_global_descriptors_at_faces_match_naive():
    mesh = small_scene()
    c = SMALL.replace(global_level=-1)
    y = face_features(mesh, c, rng=1)
    vn, pts, *_ = _naive_cloud(mesh, c, 1)
    for f in (0, 7, 30, 100):
        sc, dd = _naive_sc_dd(vn[mesh.faces[f]].mean(0), pts[-c.sc_points:], c)
        np.testing.assert_allclose(y["sc"][f], sc, atol=1e-12)
        np.testing.assert_allclose(y["dd"][f], dd, atol=1e-12)


def test_float32_close_to_float64():
    mesh = small_scene()
    y32 = face_features(mesh, SMALL.replace(dtype="float32"), rng=0)
    y64 = face_features(mesh, SMALL, rng=0)
    for g in FACE_FEATURE_GROUPS:
        assert y32[g].dtype == np.float32
        tol = 1e-2 if g == "curvature" else 2e-3
        # a rare point right on a bin edge may switch bins in float32: compare row means
        np.testing.assert_allclose(y32[g].mean(0), y64[g].mean(0), rtol=tol, atol=tol, err_msg=g)


# ----------------------------------------------------------------------------- exact values


def test_kernels_exact_values():
    # bilinear histogram: one point at alpha = 0.5, beta = 0 in a 4 x 8 image -> cells (1|2, 3|4)
    h = bilinear_histogram(np.array([[0.5]]), np.array([[0.0]]), 4, 8).reshape(4, 8)
    expect = np.zeros((4, 8))
    expect[1:3, 3:5] = 0.25
    np.testing.assert_allclose(h, expect)
    # at the corner alpha = 1, beta = 1 the whole mass lands in the last cell
    h = bilinear_histogram(np.array([[1.0]]), np.array([[1.0]]), 4, 8).reshape(4, 8)
    assert h[3, 7] == 1 and h.sum() == 1
    # alpha = 0 is clamped to the first cell centre; beta = -0.5 is the centre of cell 2 (of 8)
    h = bilinear_histogram(np.array([[0.0]]), np.array([[-0.5 + 1 / 8]]), 4, 8).reshape(4, 8)
    assert h[0, 2] == pytest.approx(1.0)
    # LPCA of three orthogonal spreads 3:2:1 (variance 9, 4, 1)
    pts = np.array([[3, 0, 0], [-3, 0, 0], [0, 2, 0], [0, -2, 0], [0, 0, 1], [0, 0, -1]], float)
    cov = (pts.T @ pts / 6)[None]
    r = lpca_ratios(cov, eps=0)[0]
    np.testing.assert_allclose(r, [9 / 14, 4 / 14, 1 / 14, 4 / 9, 1 / 9, 1 / 4])
    # quadric: heights h = -(u^2 + v^2) / 2 (a unit sphere seen from its top) -> kappa = 1
    g = np.linspace(-0.5, 0.5, 7)
    u, v = [a.ravel() for a in np.meshgrid(g, g)]
    local = np.stack([u, v, -(u * u + v * v) / 2], 1)[None]
    np.testing.assert_allclose(quadric_curvature(local, 0.0)[0], [1, 1, 1], atol=1e-12)
    # a cylinder bent along u only: kappa = (2, 0), mean 1
    local = np.stack([u, v, -u * u], 1)[None]
    np.testing.assert_allclose(quadric_curvature(local, 0.0)[0], [2, 0, 1], atol=1e-12)


def test_shape_context_hand_placed_points():
    c = FaceFeatureConfig(dtype="float64")
    q = np.zeros((1, 3))
    refs = np.array([
        [0.0, 0.01, 0.0],   # r < 1/16 -> radial 0; straight up -> elevation 3; atan2(0,0)=0 -> az 2
        [0.3, 0.0, 0.0],    # 1/4 <= r < 1/2 -> radial 3; horizontal -> elevation 2; az 2
        [0.0, -0.6, 0.0],   # r >= 1/2 -> radial 4; down -> elevation 0; az 2
        [-0.1, 0.0, -0.1],  # r = 0.141 -> radial 2; elevation 2; atan2(-0.1,-0.1) = -3pi/4 -> az 0
    ])
    sc, dd = shape_context_dd(q, refs, c)
    sc = sc.reshape(5, 4, 4)
    expect = np.zeros((5, 4, 4))
    expect[0, 3, 2] = expect[3, 2, 2] = expect[4, 0, 2] = expect[2, 2, 0] = 0.25
    np.testing.assert_array_equal(sc, expect)
    expect_dd = np.zeros(16)
    for dist in (0.01, 0.3, 0.6, np.sqrt(0.02)):
        expect_dd[int(dist * 16)] += 0.25
    np.testing.assert_array_equal(dd[0], expect_dd)


def _interior(mesh, margin):
    c = mesh.face_centroids
    lo, hi = mesh.bbox
    return np.all((c[:, [0, 2]] > lo[[0, 2]] + margin) & (c[:, [0, 2]] < hi[[0, 2]] - margin), axis=1)


def test_plane_exact():
    mesh = Mesh(*grid_plane(24))
    c = FaceFeatureConfig(n_samples=4000, dtype="float64")
    inner = _interior(mesh, 0.35)  # at least the level-2 radius from the border
    y = face_features(mesh, c, face_index=inner)
    s = len(c.scale_levels)
    np.testing.assert_allclose(y["curvature"], 0, atol=1e-9)
    lp = y["lpca"].reshape(-1, s, 6)
    np.testing.assert_allclose(lp[:, :, [2, 4, 5]], 0, atol=1e-9)  # lambda3 = 0
    np.testing.assert_allclose(lp[:, :, 0] + lp[:, :, 1], 1, atol=2e-6)  # 1 / (1 + lpca_eps)
    lv = y["lvar"].reshape(-1, s, 5)
    np.testing.assert_allclose(lv[:, :, [1, 3]], 0, atol=1e-9)  # no height spread, no offset
    si = y["si"].reshape(-1, s, 4, 8)  # beta = 0 -> the two middle beta cells, half each
    np.testing.assert_allclose(si[..., [3, 4]].sum(axis=2), 0.5, atol=1e-9)
    np.testing.assert_allclose(si.sum(axis=(2, 3)), 1, atol=1e-9)
    np.testing.assert_allclose(y["pn"], np.tile([0, 1, 0], (len(y["pn"]), 1)), atol=1e-12)
    np.testing.assert_allclose(y["pp"][:, 1], 0, atol=1e-12)  # the plane is y = 0 after centring


def test_sphere_curvature_is_inverse_radius():
    v, f = uv_sphere(60, 120)
    mesh = Mesh(v, f)
    y = face_features(mesh, FaceFeatureConfig(dtype="float64"), face_index=np.arange(0, mesh.n_faces, 7))
    r = 1.0 / mesh.diagonal  # the radius in the normalised frame
    k = y["curvature"].reshape(-1, 3, 4)
    # level 0 (local radius ~ 0.14 r): kappa_max, kappa_min and mean within 3 % of 1/r
    np.testing.assert_allclose(np.median(k[:, 0, :3], axis=0), 1 / r, rtol=0.03)
    assert np.all(np.abs(k[:, 0, 2] * r - 1) < 0.15)
    assert np.all(k[:, 0, 3] < 0.01) and np.all(k[:, :, 3] < 0.15)  # 1 - cos, grows with scale
    lv = y["lvar"].reshape(-1, 3, 5)
    assert np.all(lv[:, :, 3] < 0)  # the neighbours' centroid lies below the tangent plane
    np.testing.assert_allclose(y["pn"], y["pp"] / np.linalg.norm(y["pp"], axis=1, keepdims=True), atol=0.02)


def test_cylinder_principal_curvatures():
    v, f = cylinder(r=0.05, h=1.0)
    mesh = Mesh(v, f)
    c = mesh.face_centroids
    mid = np.abs(c[:, 0]) < 0.2
    y = face_features(mesh, FaceFeatureConfig(dtype="float64"), face_index=mid)
    r = 0.05 / mesh.diagonal
    k0 = y["curvature"][:, :4]
    assert np.median(k0[:, 0]) * r == pytest.approx(1.0, rel=0.05)  # kappa_max = 1 / r
    assert np.median(np.abs(k0[:, 1])) * r < 0.05  # kappa_min = 0 along the axis


# ----------------------------------------------------------------------------- properties


def test_dims_keys_dtype_and_network():
    mesh = small_scene()
    y = face_features(mesh, SMALL.replace(dtype="float32"))
    dims = face_feature_dims(SMALL)
    assert tuple(y) == FACE_FEATURE_GROUPS and set(y) == set(FACE_TOWERS)
    assert dims == {"curvature": 12, "lpca": 18, "lvar": 15, "si": 96, "sc": 80, "dd": 16, "pp": 3, "pn": 3}
    for g in FACE_FEATURE_GROUPS:
        assert y[g].shape == (mesh.n_faces, dims[g]) and y[g].dtype == np.float32
        assert np.isfinite(y[g]).all()
    np.testing.assert_allclose(y["sc"].sum(1), 1, atol=1e-5)
    np.testing.assert_allclose(y["dd"].sum(1), 1, atol=1e-5)
    assert feature_matrix(y).shape == (mesh.n_faces, 243)
    import torch

    net = face_network(dims)
    out = net({g: torch.from_numpy(y[g]) for g in y})
    assert out.shape == (mesh.n_faces, 128)


def test_deterministic_and_seeded():
    mesh = small_scene()
    a = face_features(mesh, SMALL)
    b = face_features(mesh, SMALL)
    c = face_features(mesh, SMALL, rng=SMALL.seed)
    d = face_features(mesh, SMALL, rng=12345)
    for g in FACE_FEATURE_GROUPS:
        np.testing.assert_array_equal(a[g], b[g])
        np.testing.assert_array_equal(a[g], c[g])
    assert not np.array_equal(a["si"], d["si"])
    np.testing.assert_array_equal(a["pp"], d["pp"])


@pytest.mark.parametrize("evaluate", ["faces", "samples"])
def test_subset_rows_equal_full_rows(evaluate):
    mesh = small_scene()
    c = SMALL.replace(evaluate=evaluate)
    full = face_features(mesh, c)
    idx = np.array([5, 0, 100, 17, 17, -1])
    sub = face_features(mesh, c, face_index=idx)
    mask = np.zeros(mesh.n_faces, bool)
    mask[[3, 50, 120]] = True
    sub_mask = face_features(mesh, c, face_index=mask)
    for g in FACE_FEATURE_GROUPS:
        np.testing.assert_array_equal(sub[g], full[g][idx % mesh.n_faces])
        np.testing.assert_array_equal(sub_mask[g], full[g][mask])
    empty = face_features(mesh, c, face_index=np.zeros(0, int))
    assert all(empty[g].shape == (0, face_feature_dims(c)[g]) for g in FACE_FEATURE_GROUPS)


def test_scale_and_translation_invariant():
    mesh = small_scene()
    moved = Mesh(mesh.vertices * 37.5 + [100, -20, 3], mesh.faces)
    a = face_features(mesh, SMALL)
    b = face_features(moved, SMALL)
    for g in FACE_FEATURE_GROUPS:
        tol = 1e-5 if g == "curvature" else 1e-8
        np.testing.assert_allclose(a[g], b[g], rtol=tol, atol=tol, err_msg=g)


def test_auto_switches_to_samples_for_many_faces():
    mesh = small_scene()
    c = SMALL.replace(samples_mode_ratio=0.1)  # 136 faces > 0.1 * 400 -> samples
    auto = face_features(mesh, c)
    samples = face_features(mesh, c.replace(evaluate="samples"))
    faces = face_features(mesh, c.replace(evaluate="faces"))
    np.testing.assert_array_equal(auto["si"], samples["si"])
    assert not np.array_equal(auto["si"], faces["si"])


def test_bad_input():
    v, f = box()
    with pytest.raises(ValidationError, match="zero"):
        face_features(Mesh(v * [1, 0, 0], f), SMALL)  # flat in two axes: zero area
    with pytest.raises(ValidationError, match="no faces"):
        face_features(Mesh(v, np.zeros((0, 3), int)), SMALL)
    with pytest.raises(ValidationError, match="12 faces"):
        face_features(Mesh(v, f), SMALL, face_index=[0, 12])
    with pytest.raises(ValidationError, match="boolean mask"):
        face_features(Mesh(v, f), SMALL, face_index=np.ones(5, bool))
    with pytest.raises(ValidationError, match="1-d"):
        face_features(Mesh(v, f), SMALL, face_index=np.array([0.5]))
    bad = v.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValidationError, match="NaN"):
        face_features(Mesh(bad, f), SMALL)
    with pytest.raises(TypeError):
        face_features(v, SMALL)  # arrays, not a Mesh


def test_config_validation_and_round_trip():
    c = FaceFeatureConfig.from_dict({"scale_levels": [0, 2], "dtype": "float64"})
    assert c.scale_levels == (0, 2)
    assert FaceFeatureConfig.from_dict(c.to_dict()) == c
    assert face_feature_dims(c)["si"] == 2 * 32
    for bad in ({"n_neighbors": 3}, {"evaluate": "everywhere"}, {"dtype": "float16"},
                {"sc_r_min": 2.0}, {"scale_levels": []}, {"workers": 0}, {"global_level": -2}, {"quadric_ridge": 0.0},
                {"n_samples": 40, "n_neighbors": 50}):
        with pytest.raises(ConfigError):
            FaceFeatureConfig(**bad)
    with pytest.raises(ConfigError, match="unknown"):
        FaceFeatureConfig.from_dict({"n_sample": 3})


def test_degenerate_face_gets_finite_features():
    v, f = box()
    v = np.concatenate([v, [[0.5, 0.5, 0.0], [0.5, 0.5, 0.0], [0.5, 0.5, 0.0]]])
    f = np.concatenate([f, [[8, 9, 10]]])  # zero-area face
    y = face_features(Mesh(v, f), SMALL)
    assert all(np.isfinite(y[g]).all() for g in FACE_FEATURE_GROUPS)
    np.testing.assert_array_equal(y["pn"][12], 0)
