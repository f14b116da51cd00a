"""Per-face geometric features ``y`` for hierarchical mesh segmentation (App. B of the paper).

The paper lists spin images (SI), shape context (SC), distance distribution (DD), local PCA
(LPCA, the six eigenvalue ratios), local point-position variance (LVar), curvature, point position
(PP) and normal (PN), computed from 10,000 points sampled on the shape with a local radius taken
from the 50 nearest neighbours (App. ``appx:featuresfaces``). It gives no bin counts, radii or
curvature estimator; the choices below are ours and are documented in ``docs/face_features.md``.
The output groups are exactly the towers of :data:`partminer.analysis.embedding.FACE_TOWERS`.

Pipeline (vectorised: no per-face Python loops)
-----------------------------------------------
1. The mesh is mapped to its normalised frame (bbox centred, unit bbox diagonal), so every
   feature is invariant to translation and uniform scale of the input.
2. ``n_samples`` points are sampled area-weighted (:func:`partminer.geometry.sample_surface`,
   seeded); each sample carries the normal of its face. The samples are i.i.d., so the prefix
   of ``n_samples / 4**l`` samples is itself a uniform sample: it is *level l* of a scale
   pyramid, whose ``n_neighbors``-NN radius is about ``2**l`` times the level-0 local radius.
3. A face is described at its centroid ``q`` with its face normal ``n``. For each scale level
   the ``k = n_neighbors`` nearest samples of the level come from one ``cKDTree.query``; the
   local radius ``rho`` is the distance to the k-th, and the neighbours' offsets are expressed
   in the frame ``(t1, t2, n)`` in units of ``rho`` (``local``, shape ``(m, k, 3)``). Local
   PCA, LVar, curvature (quadric fit) and spin images are all computed from ``local``.
4. Levels ``>= coarse_from_level`` (the wider scales, which vary slowly along the surface)
   are evaluated once at the level's own samples, and every face takes the values of its
   nearest sample of that level whose normal agrees with the face normal
   (:func:`map_faces_to_samples`). SC and DD (global support) are evaluated likewise at the
   samples of ``global_level`` against ``sc_points`` reference samples. With
   ``evaluate="samples"`` (or ``"auto"`` and more than ``samples_mode_ratio * n_samples``
   requested faces) the fine levels are handled the same way. PP and PN always come from the
   face itself. The face -> sample maps of the coarse levels are mostly read off the level-0
   neighbour lists already found (levels are prefixes, :func:`map_from_neighbors`); only the
   faces left undecided get a query of their own. Which sites are used depends only on the config (and, in "auto", on the number
   of requested faces), so the rows of a subset equal the same faces' rows of the full result.
5. Histograms use ``np.bincount`` on flattened ``row * n_bins + bin`` indices; moments and
   normal equations use batched ``matmul``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from .. import geometry
from ..config import FaceFeatureConfig
from ..errors import ValidationError
from ..scene import Mesh, Shape

log = logging.getLogger(__name__)

#: feature groups, in the order of :data:`partminer.analysis.embedding.FACE_TOWERS`
FACE_FEATURE_GROUPS: tuple[str, ...] = ("curvature", "lpca", "lvar", "si", "sc", "dd", "pp", "pn")
#: the groups computed per scale level (concatenated over ``scale_levels``)
SCALE_GROUPS: tuple[str, ...] = ("curvature", "lpca", "lvar", "si")

_CURV_PER_SCALE = 4  # kappa_max, kappa_min, mean curvature, normal variation
_LPCA_PER_SCALE = 6  # the six eigenvalue ratios of App. B
_LVAR_PER_SCALE = 5  # total var, height var, centroid offset, signed height offset, radius ratio
_RIDGE_WEIGHTS = np.array([1.0, 0.5, 1.0, 1.0, 1.0, 1.0])
#: added before flooring a bin coordinate: a value within this of a bin edge goes to the upper
#: bin, so that points exactly coplanar with the query (axis-aligned CAD faces) do not scatter
#: between two bins with rounding noise
BIN_EDGE_EPS = 1e-6


def face_feature_dims(config: FaceFeatureConfig | None = None) -> dict[str, int]:
    """Width of every feature group (the ``input_dims`` of ``face_network``).

    Returns
    -------
    dims : dict
        ``{"curvature": 4*S, "lpca": 6*S, "lvar": 5*S, "si": S*A*B, "sc": R*E*Z, "dd": D,
        "pp": 3, "pn": 3}`` for ``S`` scale levels, ``A x B`` spin-image cells, ``R x E x Z``
        shape-context bins and ``D`` distance bins: 243 values with the defaults.
    """
    c = config or FaceFeatureConfig()
    s = len(c.scale_levels)
    return {
        "curvature": _CURV_PER_SCALE * s,
        "lpca": _LPCA_PER_SCALE * s,
        "lvar": _LVAR_PER_SCALE * s,
        "si": s * c.si_alpha_bins * c.si_beta_bins,
        "sc": c.sc_radial_bins * c.sc_elevation_bins * c.sc_azimuth_bins,
        "dd": c.dd_bins,
        "pp": 3,
        "pn": 3,
    }


# ---------------------------------------------------------------------------------------------
# kernels. ``local`` is (m, k, 3): the k neighbours of each query in the frame (t1, t2, n) of
# the query normal, divided by the local radius rho (so |local| <= 1); column 2 is the height.


def tangent_frame(n: np.ndarray) -> np.ndarray:
    """Orthonormal frames ``(m, 3, 3)`` whose columns are ``t1, t2, n`` (right-handed).

    ``t1`` is ``helper x n`` normalised, with ``helper = +X`` unless ``|n_x| >= 0.9`` (then
    ``+Y``); ``t2 = n x t1``. A zero normal (degenerate face) gets the frame of ``+Y``.
    """
    n = np.asarray(n)
    ok = (n * n).sum(axis=1) > 0
    n = np.where(ok[:, None], n, np.array([0, 1, 0], dtype=n.dtype))
    helper = np.zeros_like(n)
    use_x = np.abs(n[:, 0]) < 0.9
    helper[use_x, 0] = 1
    helper[~use_x, 1] = 1
    t1 = np.cross(helper, n)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    return np.stack([t1, t2, n], axis=2)


def local_coordinates(
    points: np.ndarray, idx: np.ndarray, q: np.ndarray, n: np.ndarray, rho: np.ndarray
) -> np.ndarray:
    """``(points[idx] - q) @ frame / rho``: neighbours in the local frame, ``(m, k, 3)``."""
    local = np.matmul(points[idx] - q[:, None, :], tangent_frame(n))
    local /= rho[:, None, None]
    return local


def _row_sum(x: np.ndarray) -> np.ndarray:
    """Sum over axis 1 of ``(m, k, c)`` as a batched matmul (much faster than ``sum(axis=1)``)."""
    ones = np.ones((1, x.shape[1]), dtype=x.dtype)
    return np.matmul(ones, x)[:, 0, :]


def local_moments(local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean ``(m, 3)`` and covariance ``(m, 3, 3)`` (about the mean) of the neighbours."""
    k = local.shape[1]
    mu = _row_sum(local) / k
    cov = np.matmul(local.transpose(0, 2, 1), local) / k
    cov -= mu[:, :, None] * mu[:, None, :]
    return mu, cov


def lpca_ratios(cov: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Local PCA: the six eigenvalue ratios of App. B.

    Parameters
    ----------
    cov : (m, 3, 3) float
        Neighbour covariance.
    eps : float
        Guard added to every denominator, relative to ``sum(lambda)``.

    Returns
    -------
    r : (m, 6) float
        ``l1/S, l2/S, l3/S, l2/l1, l3/l1, l3/l2`` with ``l1 >= l2 >= l3 >= 0`` the eigenvalues
        and ``S = l1 + l2 + l3``.
    """
    lam = np.maximum(np.linalg.eigvalsh(cov)[:, ::-1], 0)
    l1, l2, l3 = lam[:, 0], lam[:, 1], lam[:, 2]
    s = l1 + l2 + l3
    g = eps * s + np.finfo(lam.dtype).tiny
    out = np.empty((len(lam), 6), dtype=lam.dtype)
    out[:, 0] = l1 / (s + g)
    out[:, 1] = l2 / (s + g)
    out[:, 2] = l3 / (s + g)
    out[:, 3] = l2 / (l1 + g)
    out[:, 4] = l3 / (l1 + g)
    out[:, 5] = l3 / (l2 + g)
    return out


def lvar_features(mu: np.ndarray, cov: np.ndarray, radius_ratio: np.ndarray) -> np.ndarray:
    """Local point-position variance (LVar) of one scale, from the local moments.

    Returns
    -------
    f : (m, 5) float
        ``trace(cov)`` (total position variance), ``cov[2, 2]`` (variance of the heights along
        the normal: thickness / double-sidedness), ``|mu|`` (offset of the neighbourhood's
        centroid: large at boundaries, creases and tips), ``mu[2]`` (signed height of the
        centroid: negative on convex parts), and ``radius_ratio`` (the local radius over the
        radius expected for uniform sampling of the whole surface, ``sqrt(k * area / (pi *
        n_level))``: 1 on a flat sheet, about 0.7 on thin double-sided parts, > 1 at tips);
        lengths in units of the local radius.
    """
    out = np.empty((len(mu), 5), dtype=mu.dtype)
    out[:, 0] = np.maximum(np.trace(cov, axis1=1, axis2=2), 0)
    out[:, 1] = np.maximum(cov[:, 2, 2], 0)
    out[:, 2] = np.sqrt((mu * mu).sum(axis=1))
    out[:, 3] = mu[:, 2]
    out[:, 4] = radius_ratio
    return out


def quadric_curvature(local: np.ndarray, ridge: float = 1e-6) -> np.ndarray:
    """Principal curvatures of a least-squares quadric height field over the neighbours.

    The heights ``h`` are fitted by ``h ~ a u^2 + b uv + c v^2 + d u + e v + f`` (normal
    equations with a ridge term, solved in one batch) and the curvatures of the Monge patch
    ``(u, v, h(u, v))`` at ``u = v = 0`` are returned (first and second fundamental forms).
    Signs follow the normal: positive where the surface bends away from it (convex for outward
    normals; a sphere of radius R gives ``1/R``).

    Parameters
    ----------
    local : (m, k, 3) float
        Neighbours in the local frame (``u, v, h``), in units of the local radius; the result
        is then in 1/radius units.
    ridge : float
        Tikhonov term (> 0, relative to k), weighted ``(1, 1/2, 1, 1, 1, 1)`` so that the
        fit does not depend on the tangent frame.

    Returns
    -------
    kappa : (m, 3) float
        ``kappa_max, kappa_min, (kappa_max + kappa_min) / 2``.
    """
    m, k, _ = local.shape
    u, v = local[:, :, 0], local[:, :, 1]
    x = np.empty((m, k, 6), dtype=local.dtype)
    x[:, :, 0] = u * u
    x[:, :, 1] = u * v
    x[:, :, 2] = v * v
    x[:, :, 3] = u
    x[:, :, 4] = v
    x[:, :, 5] = 1
    xt = x.transpose(0, 2, 1)
    ata = np.matmul(xt, x)
    # ridge on a^2 + b^2/2 + c^2 (a quarter of the squared Frobenius norm of the Hessian) and
    # the other coefficients: invariant to the choice of tangent frame
    ata += (ridge * k) * np.diag(_RIDGE_WEIGHTS).astype(local.dtype)
    atb = np.matmul(xt, local[:, :, 2:3])
    coef = np.linalg.solve(ata, atb)[:, :, 0]
    a, b, c, hu, hv = coef[:, 0], coef[:, 1], coef[:, 2], coef[:, 3], coef[:, 4]
    e_, f_, g_ = 1 + hu * hu, hu * hv, 1 + hv * hv
    w = np.sqrt(1 + hu * hu + hv * hv)
    l_, m_, n_ = 2 * a / w, b / w, 2 * c / w
    det = e_ * g_ - f_ * f_
    gauss = (l_ * n_ - m_ * m_) / det
    # minus: a surface bending away from +n has negative second derivatives of h
    mean = -(e_ * n_ - 2 * f_ * m_ + g_ * l_) / (2 * det)
    disc = np.sqrt(np.maximum(mean * mean - gauss, 0))
    out = np.empty((m, 3), dtype=local.dtype)
    out[:, 0] = mean + disc
    out[:, 1] = mean - disc
    out[:, 2] = mean
    return out


def normal_variation(neighbor_normals: np.ndarray, n: np.ndarray) -> np.ndarray:
    """``1 - mean_i |n_i . n|`` over the neighbours, ``(m,)``: 0 on a plane, independent of the
    (often inconsistent) orientation of repository meshes."""
    dots = np.matmul(neighbor_normals, n[:, :, None])[:, :, 0]
    return 1 - np.abs(dots).mean(axis=1)


def spin_images(local: np.ndarray, alpha_bins: int, beta_bins: int) -> np.ndarray:
    """Spin images (Johnson & Hebert 1999) with bilinear interpolation.

    Each neighbour maps to ``alpha = sqrt(u^2 + v^2)`` (distance from the normal axis) and
    ``beta = h`` (height along the normal); ``alpha in [0, 1]`` is cut into ``alpha_bins``
    cells and ``beta in [-1, 1]`` into ``beta_bins`` cells (units of the support radius = the
    local radius). A neighbour's unit mass is spread bilinearly over the four cells whose
    centres surround it; at the borders the coordinate is clamped to the outer cell centres.

    Returns
    -------
    si : (m, alpha_bins * beta_bins) float
        Row-major ``[alpha, beta]`` image, each row summing to 1.
    """
    k = local.shape[1]
    u, v = local[:, :, 0], local[:, :, 1]
    alpha = np.sqrt(u * u + v * v)
    return bilinear_histogram(alpha, local[:, :, 2], alpha_bins, beta_bins) / k


def bilinear_histogram(alpha: np.ndarray, beta: np.ndarray, na: int, nb: int) -> np.ndarray:
    """Per-row bilinear 2-D histogram of ``alpha in [0, 1]`` x ``beta in [-1, 1]``.

    The continuous cell coordinates ``x = alpha * na - 0.5`` and ``y = (beta + 1) * nb / 2 -
    0.5`` are clamped to ``[0, na - 1]`` and ``[0, nb - 1]``; the mass goes to the cells
    ``floor``/``floor + 1`` with weights ``1 - frac``/``frac``.

    Parameters
    ----------
    alpha, beta : (m, k) float

    Returns
    -------
    hist : (m, na * nb) float64
        Row sums equal k.
    """
    m = alpha.shape[0]
    xa = np.clip(alpha * na - 0.5, 0, na - 1)
    xb = np.clip((beta + 1) * (0.5 * nb) - 0.5, 0, nb - 1)
    ia = np.minimum(np.floor(xa), na - 2) if na > 1 else np.zeros_like(xa)
    ib = np.minimum(np.floor(xb), nb - 2) if nb > 1 else np.zeros_like(xb)
    wa = xa - ia  # weight of cell ia + 1 (in [0, 1]; 1 exactly at the upper border)
    wb = xb - ib
    base = (np.arange(m, dtype=np.int64) * (na * nb))[:, None]
    i00 = (base + (ia * nb + ib).astype(np.int64)).ravel()
    da, db = (nb if na > 1 else 0), (1 if nb > 1 else 0)
    n_bins = m * na * nb
    ua, ub = 1 - wa, 1 - wb
    hist = np.bincount(i00, weights=(ua * ub).ravel(), minlength=n_bins)
    hist += np.bincount(i00 + db, weights=(ua * wb).ravel(), minlength=n_bins)[:n_bins]
    hist += np.bincount(i00 + da, weights=(wa * ub).ravel(), minlength=n_bins)[:n_bins]
    hist += np.bincount(i00 + da + db, weights=(wa * wb).ravel(), minlength=n_bins)[:n_bins]
    return hist.reshape(m, na * nb)


def shape_context_dd(
    q: np.ndarray, refs: np.ndarray, config: FaceFeatureConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Shape context (Belongie et al. 2002, in 3-D) and distance distribution (Osada et al. 2002).

    The reference points are binned by distance and direction in the canonical frame (the
    paper's shapes are consistently oriented: +Y up, +Z front). Radial bins: the ball of radius
    ``sc_r_min``, then shells with edges ``sc_r_min * 2**j``, the last one open. Elevation bins:
    uniform in the cosine of the angle to +Y (equal solid angles). Azimuth bins: uniform in
    ``atan2(dz, dx)``, starting at -pi (4 bins = the left/right x back/front quadrants). Bin
    coordinates within :data:`BIN_EDGE_EPS` below an edge count in the upper bin. The
    distance distribution histograms the same distances in ``dd_bins`` uniform bins on
    ``[0, 1]`` bbox diagonal (the last bin closed). Both are fractions of the references.

    Parameters
    ----------
    q : (m, 3) float
        Query points in the normalised frame.
    refs : (M, 3) float
        Reference points.

    Returns
    -------
    sc : (m, R*E*Z) float
        Row-major ``[radial, elevation, azimuth]``.
    dd : (m, dd_bins) float
    """
    c = config
    nr, ne, nz, nd = c.sc_radial_bins, c.sc_elevation_bins, c.sc_azimuth_bins, c.dd_bins
    nsc = nr * ne * nz
    m, mref = len(q), len(refs)
    up, front = geometry.UP_AXIS, geometry.FRONT_AXIS
    right = 3 - up - front
    dt = q.dtype
    dx = refs[None, :, right] - q[:, right, None]
    dy = refs[None, :, up] - q[:, up, None]
    dz = refs[None, :, front] - q[:, front, None]
    d2 = dx * dx + dy * dy + dz * dz
    dist = np.sqrt(d2)
    # radial: floor(log2(dist / r_min)) + 1 clipped to [0, nr - 1]; dist < r_min -> 0
    rb = np.log2(np.maximum(d2, np.finfo(dt).tiny)) * 0.5 + (1 - np.log2(c.sc_r_min))
    np.floor(rb, out=rb)
    np.clip(rb, 0, nr - 1, out=rb)
    # elevation: cos = dy / dist (0 for a coincident point)
    eb = np.divide(dy, dist, out=np.zeros_like(dy), where=dist > 0)
    eb += 1
    eb *= 0.5 * ne
    eb += BIN_EDGE_EPS
    np.floor(eb, out=eb)
    np.clip(eb, 0, ne - 1, out=eb)
    zb = np.arctan2(dz, dx)
    zb += np.pi
    zb *= nz / (2 * np.pi)
    zb += BIN_EDGE_EPS
    np.floor(zb, out=zb)
    zb[zb >= nz] -= nz  # the angle wraps around: +pi and -pi are the same direction
    rb *= ne
    rb += eb
    rb *= nz
    rb += zb  # small exact integers in float
    base = (np.arange(m, dtype=np.int64) * nsc)[:, None]
    idx = rb.astype(np.int64)
    idx += base
    sc = np.bincount(idx.ravel(), minlength=m * nsc).reshape(m, nsc) / mref
    db = dist * nd
    np.floor(db, out=db)
    np.clip(db, 0, nd - 1, out=db)
    idx = db.astype(np.int64)
    idx += (np.arange(m, dtype=np.int64) * nd)[:, None]
    dd = np.bincount(idx.ravel(), minlength=m * nd).reshape(m, nd) / mref
    return sc.astype(dt), dd.astype(dt)


# ---------------------------------------------------------------------------------------------
# the sampled point cloud and the evaluation sites


class PointCloud:
    """The area-weighted samples of one shape in its normalised frame, with the scale pyramid.

    Attributes
    ----------
    points, normals : (n_samples, 3) float
        Samples and the unit normals of the faces they lie on.
    vertices : (n, 3) float64
        The mesh vertices in the normalised frame.
    face_normals : (m, 3) float64
    area : float
        Total surface area in the normalised frame.
    """

    def __init__(self, mesh, config: FaceFeatureConfig, rng: np.random.Generator, dtype):
        c = self.config = config
        self.dtype = np.dtype(dtype)
        v = np.asarray(mesh.vertices, dtype=np.float64)
        f = np.asarray(mesh.faces, dtype=np.int64)
        lo, hi = v.min(axis=0), v.max(axis=0)
        diag = float(np.linalg.norm(hi - lo))
        if not np.isfinite(diag) or diag <= 0:
            raise ValidationError(
                "Mesh", [f"cannot compute face features: the bounding-box diagonal is {diag}"]
            )
        self.center, self.scale = (lo + hi) / 2, 1.0 / diag
        self.vertices = (v - self.center) * self.scale
        self.faces = f
        cross = geometry.face_cross(self.vertices, f)
        dbl_area = np.linalg.norm(cross, axis=1)
        self.area = float(dbl_area.sum()) / 2
        if not self.area > 0:
            raise ValidationError("Mesh", ["cannot compute face features: the surface area is zero"])
        pts, fi = geometry.sample_surface(self.vertices, f, c.n_samples, rng)
        self.face_normals = np.divide(cross, dbl_area[:, None], out=np.zeros_like(cross), where=dbl_area[:, None] > 0)
        self.points = pts.astype(self.dtype)
        self.normals = self.face_normals[fi].astype(self.dtype)
        self._trees: dict[int, cKDTree] = {}

    def level_size(self, level: int) -> int:
        """Number of samples of a pyramid level: ``n_samples // 4**level``, at least k + 1."""
        return int(min(self.config.n_samples, max(self.config.n_neighbors + 1, self.config.n_samples // 4**level)))

    def tree(self, level: int) -> cKDTree:
        if level not in self._trees:
            self._trees[level] = cKDTree(self.points[: self.level_size(level)])
        return self._trees[level]


def map_faces_to_samples(
    tree: cKDTree, q: np.ndarray, n: np.ndarray, sample_normals: np.ndarray, config: FaceFeatureConfig
) -> np.ndarray:
    """For every face, the nearest of its ``map_neighbors`` nearest samples whose normal has
    ``cos >= map_min_cos`` with the face normal (the nearest sample when none has). The signed
    cosine keeps the two sides of a thin sheet apart.

    Returns
    -------
    src : (m,) int
        Sample index per face.
    """
    k = min(config.map_neighbors, tree.n)
    _, idx = tree.query(q, k=k, workers=config.workers)
    if k == 1:
        return np.asarray(idx, dtype=np.int64)
    cos = np.matmul(sample_normals[idx], n[:, :, None])[:, :, 0]
    ok = cos >= config.map_min_cos
    first = np.where(ok.any(axis=1), ok.argmax(axis=1), 0)
    return idx[np.arange(len(q)), first].astype(np.int64)


def scale_features(
    cloud: PointCloud,
    level: int,
    q: np.ndarray,
    n: np.ndarray,
    exclude_self: bool,
    keep_neighbors: bool = False,
) -> dict[str, np.ndarray]:
    """Curvature, LPCA, LVar and SI of one scale level at query points ``q`` (normals ``n``).

    ``exclude_self``: the queries are samples of the level itself; their own point (the first
    neighbour) is dropped so that every query sees k other samples, as a face centroid does.
    ``keep_neighbors``: also return ``"_idx"`` (m, k), the neighbours' sample indices nearest
    first, and ``"_cos"`` (m, k), their normals' cosines with ``n`` (used to map faces to the
    samples of coarser levels without another query, see :func:`map_from_neighbors`).
    """
    c = cloud.config
    n_l = cloud.level_size(level)
    k = min(c.n_neighbors, n_l - 1)
    dist, idx = cloud.tree(level).query(q, k=k + 1 if exclude_self else k, workers=c.workers)
    if exclude_self:
        dist, idx = dist[:, 1:], idx[:, 1:]
    rho = np.maximum(dist[:, -1], 1e-12).astype(cloud.dtype)
    local = local_coordinates(cloud.points, idx, q, n, rho)
    mu, cov = local_moments(local)
    rho_exp = np.sqrt(k * cloud.area / (np.pi * n_l))
    kap = quadric_curvature(local, c.quadric_ridge) / rho[:, None]
    np.clip(kap, -c.curvature_clip, c.curvature_clip, out=kap)
    curv = np.empty((len(q), _CURV_PER_SCALE), dtype=cloud.dtype)
    curv[:, :3] = kap
    cos = np.matmul(cloud.normals[idx], n[:, :, None])[:, :, 0]
    curv[:, 3] = 1 - np.abs(cos).mean(axis=1)  # = normal_variation(cloud.normals[idx], n)
    out = {
        "curvature": curv,
        "lpca": lpca_ratios(cov, c.lpca_eps),
        "lvar": lvar_features(mu, cov, (rho / rho_exp).astype(cloud.dtype)),
        "si": spin_images(local, c.si_alpha_bins, c.si_beta_bins).astype(cloud.dtype),
    }
    if keep_neighbors:
        out["_idx"], out["_cos"] = idx, cos
    return out


def map_from_neighbors(
    idx: np.ndarray, cos: np.ndarray, n_level: int, config: FaceFeatureConfig
) -> tuple[np.ndarray, np.ndarray]:
    """The rule of :func:`map_faces_to_samples`, decided from already known nearest samples.

    ``idx`` are the nearest samples of a finer level (nearest first); the samples of a level
    of ``n_level`` points are those with ``idx < n_level`` (levels are prefixes), and those
    within the known ball are the level's nearest. The answer is determined when a compatible
    sample occurs among the first ``map_neighbors`` level samples, or when at least
    ``map_neighbors`` level samples are known (none compatible: the nearest one).

    Returns
    -------
    src : (m,) int
        The chosen sample (valid where ``known``).
    known : (m,) bool
    """
    cand = idx < n_level
    rank = np.cumsum(cand, axis=1)
    allowed = cand & (cos >= config.map_min_cos) & (rank <= config.map_neighbors)
    has = allowed.any(axis=1)
    enough = rank[:, -1] >= config.map_neighbors
    col = np.where(has, allowed.argmax(axis=1), cand.argmax(axis=1))
    src = idx[np.arange(len(idx)), col].astype(np.int64)
    return src, has | enough


def _chunked(fn: Callable[..., dict], m: int, chunk: int, *arrays: np.ndarray) -> dict:
    """Apply ``fn`` to row chunks of ``arrays`` (bounded memory) and concatenate the results."""
    if m <= chunk:
        return fn(*arrays)
    parts = [fn(*(a[s : s + chunk] for a in arrays)) for s in range(0, m, chunk)]
    return {g: np.concatenate([p[g] for p in parts]) for g in parts[0]}


def _check_face_index(face_index, m: int) -> np.ndarray:
    if face_index is None:
        return np.arange(m, dtype=np.int64)
    fi = np.asarray(face_index)
    if fi.dtype == bool:
        if fi.shape != (m,):
            raise ValidationError(
                "face_index", [f"a boolean mask must have shape ({m},), got {fi.shape}"]
            )
        return np.flatnonzero(fi)
    if fi.ndim != 1 or (fi.size and not np.issubdtype(fi.dtype, np.integer)):
        raise ValidationError(
            "face_index", [f"expected a 1-d array of face indices, got {fi.dtype} with shape {fi.shape}"]
        )
    fi = fi.astype(np.int64)
    if fi.size and (fi.min() < -m or fi.max() >= m):
        raise ValidationError(
            "face_index", [f"indices span {int(fi.min())}..{int(fi.max())} but the mesh has {m} faces"]
        )
    return np.where(fi < 0, fi + m, fi)


def face_features(
    mesh,
    config: FaceFeatureConfig | None = None,
    face_index: np.ndarray | None = None,
    rng: np.random.Generator | int | None = None,
) -> dict[str, np.ndarray]:
    """Per-face features ``y`` of App. B, one array per tower of ``face_network``.

    Parameters
    ----------
    mesh : partminer.scene.Mesh or Shape
        In any frame: features are computed in the normalised frame (bbox centred, unit
        diagonal); orientation is assumed canonical (+Y up, +Z front) for SC and PP/PN.
    config : FaceFeatureConfig, optional
    face_index : (m',) int or (m,) bool, optional
        Compute only these faces (e.g. those sampled for training). The rows equal the same
        faces' rows of a full computation with the same seed and the same evaluation sites.
    rng : numpy Generator or int, optional
        Seed of the surface sampling; default ``config.seed``, so results are deterministic.

    Returns
    -------
    y : dict of str -> (m', d) float
        Keys :data:`FACE_FEATURE_GROUPS` with widths :func:`face_feature_dims`, dtype
        ``config.dtype`` (float32 by default).

    Raises
    ------
    ValidationError
        A mesh with no faces, out-of-range indices, non-finite vertices or zero area, or a bad
        ``face_index``.
    """
    c = config or FaceFeatureConfig()
    dtype = np.dtype(c.dtype)
    if isinstance(mesh, Shape):
        mesh = mesh.mesh
    if not isinstance(mesh, Mesh):
        raise TypeError(f"face_features expects a partminer Mesh (or Shape), got {type(mesh).__name__}")
    problems = mesh.validate(raise_=False)
    if problems:
        raise ValidationError("Mesh", problems)
    fi = _check_face_index(face_index, mesh.n_faces)
    cloud = PointCloud(mesh, c, np.random.default_rng(c.seed if rng is None else rng), dtype)
    mq = len(fi)
    if mq == 0:
        dims = face_feature_dims(c)
        return {g: np.zeros((0, dims[g]), dtype=dtype) for g in FACE_FEATURE_GROUPS}
    q = cloud.vertices[cloud.faces[fi]].mean(axis=1).astype(dtype)
    n = cloud.face_normals[fi].astype(dtype)
    fine_at_samples = c.evaluate == "samples" or (
        c.evaluate == "auto" and mq > c.samples_mode_ratio * c.n_samples
    )
    at_faces = sorted(lev for lev in set(c.scale_levels) if lev < c.coarse_from_level and not fine_at_samples)
    known: dict[str, np.ndarray] = {}  # nearest samples of the finest level evaluated at faces
    maps: dict[int, np.ndarray] = {}

    def face_map(level: int) -> np.ndarray:
        if level not in maps:
            n_l = cloud.level_size(level)
            if known and n_l <= cloud.level_size(at_faces[0]):
                src, ok = map_from_neighbors(known["_idx"], known["_cos"], n_l, c)
                if not ok.all():
                    rest = ~ok
                    src[rest] = map_faces_to_samples(cloud.tree(level), q[rest], n[rest], cloud.normals[:n_l], c)
            else:
                src = map_faces_to_samples(cloud.tree(level), q, n, cloud.normals[:n_l], c)
            maps[level] = src
        return maps[level]

    per_level = []
    for lev in c.scale_levels:
        if lev in at_faces:
            keep = lev == at_faces[0] and not known
            fn = partial(scale_features, cloud, lev, exclude_self=False, keep_neighbors=keep)
            f = _chunked(fn, mq, c.chunk_size, q, n)
            if keep:
                known["_idx"], known["_cos"] = f.pop("_idx"), f.pop("_cos")
        else:
            n_l = cloud.level_size(lev)
            fn = partial(scale_features, cloud, lev, exclude_self=True)
            at = _chunked(fn, n_l, c.chunk_size, cloud.points[:n_l], cloud.normals[:n_l])
            src = face_map(lev)
            f = {g: a[src] for g, a in at.items()}
        per_level.append(f)
    out = {g: np.concatenate([f[g] for f in per_level], axis=1) for g in SCALE_GROUPS}
    refs = cloud.points[-min(c.sc_points, len(cloud.points)) :]

    def sc_fn(a: np.ndarray) -> dict[str, np.ndarray]:
        return dict(zip(("sc", "dd"), shape_context_dd(a, refs, c)))

    gl = c.global_level
    if gl < 0:
        out.update(_chunked(sc_fn, mq, c.chunk_size, q))
    else:
        n_l = cloud.level_size(gl)
        at = _chunked(sc_fn, n_l, c.chunk_size, cloud.points[:n_l])
        src = face_map(gl)
        out.update({g: a[src] for g, a in at.items()})
    out["pp"] = q
    out["pn"] = n
    log.debug("face features of %d faces (fine levels at %s)", mq, "samples" if fine_at_samples else "faces")
    return {g: np.ascontiguousarray(out[g], dtype=dtype) for g in FACE_FEATURE_GROUPS}


def feature_matrix(y: dict[str, np.ndarray]) -> np.ndarray:
    """Concatenate the groups of :func:`face_features` in :data:`FACE_FEATURE_GROUPS` order."""
    return np.concatenate([y[g] for g in FACE_FEATURE_GROUPS], axis=1)


def describe(config: FaceFeatureConfig | None = None) -> dict[str, Any]:
    """A JSON-able summary of the feature layout (to store beside cached features)."""
    c = config or FaceFeatureConfig()
    return {"groups": list(FACE_FEATURE_GROUPS), "dims": face_feature_dims(c), "config": c.to_dict()}
