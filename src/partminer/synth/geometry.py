"""Procedural geometry for the synthetic repository: primitives, revolved and swept profiles.

Every function returns one *connected component* as a pair ``(vertices (n, 3) float,
faces (m, 3) int)``; the faces of one call always form one connected surface (neighbouring
faces share vertices), and two calls never share vertices, so the connected components of a
generated shape are exactly the components built here (unless vertices of two calls land on
the same point, which the builders avoid by letting parts interpenetrate instead of touching).

All constructions are vectorised over vertices and faces (numpy); the only Python loops are over
a handful of profile points or components, never over faces.

Frame: +Y up, +Z front (the canonical frame of :mod:`partminer.geometry`); ``lathe`` revolves
around +Y, ``tube`` follows any 3-D path.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

Component = tuple[np.ndarray, np.ndarray]


# ---------------------------------------------------------------------------- grids
def grid_faces(nu: int, nv: int, wrap_u: bool = False) -> np.ndarray:
    return _grid_faces(int(nu), int(nv), bool(wrap_u))


@lru_cache(maxsize=4096)
def _grid_faces(nu: int, nv: int, wrap_u: bool) -> np.ndarray:
    """Triangles of a ``(nv + 1) x nu'`` vertex grid (row-major, ``nu' = nu`` if wrapped else ``nu + 1``).

    Parameters
    ----------
    nu, nv : int
        Number of quads along u (columns) and v (rows).
    wrap_u : bool
        Column ``nu`` is column 0 (a closed ring, as in a lathe).

    Returns
    -------
    faces : (2 * nu * nv, 3) int
    """
    cols = nu if wrap_u else nu + 1
    u = np.arange(nu)
    v = np.arange(nv)
    uu, vv = np.meshgrid(u, v)
    a = vv * cols + uu
    b = vv * cols + (uu + 1) % cols if wrap_u else a + 1
    c = a + cols
    d = b + cols
    t1 = np.stack([a, b, d], axis=-1).reshape(-1, 3)
    t2 = np.stack([a, d, c], axis=-1).reshape(-1, 3)
    out = np.concatenate([t1, t2]).astype(np.int64)
    out.setflags(write=False)  # cached: callers add offsets, never write in place
    return out


@lru_cache(maxsize=1024)
def _circle(s: int) -> tuple[np.ndarray, np.ndarray]:
    th = np.linspace(0, 2 * np.pi, s, endpoint=False)
    c, sn = np.cos(th), np.sin(th)
    c.setflags(write=False)
    sn.setflags(write=False)
    return c, sn


@lru_cache(maxsize=1024)
def _unit_box(nx: int, ny: int, nz: int) -> tuple[np.ndarray, np.ndarray]:
    """Lattice points of the surface of [-1, 1]^3, side by side, and their faces."""
    verts, faces, off = [], [], 0
    sides = [  # (axis of normal, sign, u axis, v axis, nu, nv)
        (0, 1, 2, 1, nz, ny), (0, -1, 1, 2, ny, nz),
        (1, 1, 0, 2, nx, nz), (1, -1, 2, 0, nz, nx),
        (2, 1, 1, 0, ny, nx), (2, -1, 0, 1, nx, ny),
    ]
    for ax, sgn, ua, va, nu, nv in sides:  # six sides, not per face
        uu, vv = np.meshgrid(np.linspace(-1, 1, nu + 1), np.linspace(-1, 1, nv + 1))
        p = np.zeros((uu.size, 3))
        p[:, ax] = sgn
        p[:, ua] = uu.ravel()
        p[:, va] = vv.ravel()
        verts.append(p)
        faces.append(grid_faces(nu, nv) + off)
        off += len(p)
    v, f = np.concatenate(verts), np.concatenate(faces)
    v.setflags(write=False)
    f.setflags(write=False)
    return v, f


def _fan(center: int, ring: np.ndarray, reverse: bool = False) -> np.ndarray:
    """Triangle fan from ``center`` to a closed ring of vertex indices."""
    nxt = np.concatenate([ring[1:], ring[:1]])
    c = np.full(len(ring), center)
    f = np.stack([c, nxt, ring] if reverse else [c, ring, nxt], axis=1)
    return f.astype(np.int64)


# ---------------------------------------------------------------------------- primitives
def box(size, divisions=(1, 1, 1), roundness: float = 0.0) -> Component:
    """An axis-aligned box centred at the origin, each side a subdivided grid.

    Parameters
    ----------
    size : (3,) float
        Edge lengths along x, y, z.
    divisions : (3,) int
        Quads per edge along x, y, z.
    roundness : float
        0 gives a sharp box; larger values (up to about 1) round the edges and corners by a
        superellipsoid projection (exponent ``2 + 10 * (1 - roundness)``).

    Returns
    -------
    vertices : (n, 3) float
    faces : (m, 3) int
    """
    size = np.asarray(size, dtype=np.float64)
    nx, ny, nz = (max(1, int(d)) for d in divisions)
    # shared edges are duplicated vertices at identical coordinates (welded into one component)
    v, f = _unit_box(nx, ny, nz)
    if roundness > 0:
        e = 2.0 + 10.0 * (1.0 - min(roundness, 1.0))
        norm = (np.abs(v) ** e).sum(axis=1, keepdims=True) ** (1.0 / e)
        v = v / np.maximum(norm, 1e-12)
    return v * (size / 2.0), f


def lathe(radius, height, segments: int) -> Component:
    """Revolve a profile around the +Y axis.

    Parameters
    ----------
    radius, height : (p,) float
        The profile, bottom to top. ``radius`` must be positive except possibly at the first and
        last point, where 0 closes the surface with a single pole vertex.
    segments : int
        Vertices per ring (>= 3).

    Returns
    -------
    vertices, faces
    """
    r = np.asarray(radius, dtype=np.float64)
    y = np.asarray(height, dtype=np.float64)
    s = max(3, int(segments))
    pole0 = r[0] <= 1e-12
    pole1 = r[-1] <= 1e-12
    ring_r = r[int(pole0) : len(r) - int(pole1)]
    ring_y = y[int(pole0) : len(r) - int(pole1)]
    cs, sn = _circle(s)
    ring = np.stack(
        [np.outer(ring_r, cs), np.repeat(ring_y[:, None], s, 1), np.outer(ring_r, sn)],
        axis=-1,
    ).reshape(-1, 3)
    faces = [grid_faces(s, len(ring_r) - 1, wrap_u=True)] if len(ring_r) > 1 else []
    verts = [ring]
    n = len(ring)
    if pole0:
        verts.append([[0.0, y[0], 0.0]])
        faces.append(_fan(n, np.arange(s), reverse=True))
        n += 1
    if pole1:
        verts.append([[0.0, y[-1], 0.0]])
        faces.append(_fan(n, np.arange(s) + len(ring) - s))
        n += 1
    return np.concatenate([np.asarray(a, float) for a in verts]), np.concatenate(faces)


def cylinder(radius: float, height: float, segments: int, rings: int = 1, caps: bool = True) -> Component:
    """A capped cylinder along +Y, centred at the origin."""
    ys = np.linspace(-height / 2, height / 2, max(1, rings) + 1)
    rs = np.full(len(ys), float(radius))
    if caps:
        ys = np.concatenate([[ys[0]], ys, [ys[-1]]])
        rs = np.concatenate([[0.0], rs, [0.0]])
    return lathe(rs, ys, segments)


def cone(r0: float, r1: float, height: float, segments: int) -> Component:
    """A capped truncated cone along +Y (radius ``r0`` at the bottom, ``r1`` at the top)."""
    h = height / 2
    return lathe([0.0, r0, r1, 0.0], [-h, -h, h, h], segments)


def ellipsoid(radii, segments: int, rings: int | None = None) -> Component:
    """An ellipsoid centred at the origin with semi-axes ``radii`` (x, y, z)."""
    rings = max(2, int(rings or segments // 2))
    phi = np.linspace(-np.pi / 2, np.pi / 2, rings + 1)
    v, f = lathe(np.cos(phi).clip(0), np.sin(phi), segments)
    v[np.abs(v[:, 0]) + np.abs(v[:, 2]) < 1e-12, 0] = 0.0
    return v * np.asarray(radii, float), f


def torus(major: float, minor: float, seg_major: int, seg_minor: int, flat: float = 1.0) -> Component:
    """A torus around +Y (a tyre): ring radius ``major``, tube radius ``minor``.

    ``flat`` > 1 stretches the tube cross-section along the axis (a wide tyre).
    """
    t = np.linspace(0, 2 * np.pi, max(3, seg_minor), endpoint=False)
    r = major + minor * np.cos(t)
    y = minor * flat * np.sin(t)
    s = max(3, int(seg_major))
    cs, sn = _circle(s)
    v = np.stack([np.outer(r, cs), np.repeat(y[:, None], s, 1), np.outer(r, sn)], -1)
    v = v.reshape(-1, 3)
    p = len(t)
    f = grid_faces(s, p, wrap_u=True)
    f = f % (p * s)  # the last row wraps to the first: a closed tube
    return v, f


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product (np.cross has a large fixed overhead on short arrays)."""
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


def tube(path, radius, segments: int, caps: bool = True) -> Component:
    """Sweep a circle along a 3-D polyline (bars, pipes, handlebars, exhausts).

    Parameters
    ----------
    path : (k, 3) float
        At least two points.
    radius : float or (k,) float
    segments : int
        Vertices per ring.
    caps : bool
        Close both ends with a pole vertex.
    """
    p = np.asarray(path, dtype=np.float64)
    k = len(p)
    r = np.broadcast_to(np.asarray(radius, dtype=np.float64), (k,))
    t = np.empty_like(p)  # central differences (np.gradient is slow on short arrays)
    t[1:-1] = p[2:] - p[:-2]
    t[0] = p[1] - p[0]
    t[-1] = p[-1] - p[-2]
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
    ref = np.where(np.abs(t[:, 1:2]) < 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    n = _cross(t, ref)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    b = _cross(t, n)
    s = max(3, int(segments))
    cs, sn = _circle(s)
    ring = (
        p[:, None, :]
        + r[:, None, None] * (cs[None, :, None] * n[:, None, :] + sn[None, :, None] * b[:, None, :])
    ).reshape(-1, 3)
    faces = [grid_faces(s, k - 1, wrap_u=True)]
    verts = [ring]
    if caps:
        base = len(ring)
        verts.append(p[[0, -1]])
        faces.append(_fan(base, np.arange(s), reverse=True))
        faces.append(_fan(base + 1, np.arange(s) + (k - 1) * s))
    return np.concatenate(verts), np.concatenate(faces)


def bars(p0, p1, radius: float, segments: int = 8) -> list[Component]:
    """Many straight capped tubes at once (one vectorised computation, one component each).

    Parameters
    ----------
    p0, p1 : (b, 3) float
        End points.
    radius : float
    segments : int

    Returns
    -------
    list of b components, equal to ``[bar(p0[i], p1[i], radius, segments) for i in range(b)]``.
    """
    p0 = np.asarray(p0, dtype=np.float64).reshape(-1, 3)
    p1 = np.asarray(p1, dtype=np.float64).reshape(-1, 3)
    s = max(3, int(segments))
    t = p1 - p0
    t = t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
    ref = np.where(np.abs(t[:, 1:2]) < 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    n = _cross(t, ref)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    b = _cross(t, n)
    cs, sn = _circle(s)
    off = radius * (cs[None, :, None] * n[:, None, :] + sn[None, :, None] * b[:, None, :])  # (b, s, 3)
    verts = np.concatenate([p0[:, None] + off, p1[:, None] + off, p0[:, None], p1[:, None]], axis=1)
    faces = np.concatenate([grid_faces(s, 1, wrap_u=True), _fan(2 * s, np.arange(s), reverse=True),
                            _fan(2 * s + 1, np.arange(s) + s)])
    return [(verts[i], faces) for i in range(len(p0))]


def bar(p0, p1, radius: float, segments: int = 8) -> Component:
    """A straight capped tube from ``p0`` to ``p1``."""
    return tube(np.stack([np.asarray(p0, float), np.asarray(p1, float)]), radius, segments)


def extrude(outline, depth: float, rings: int = 1) -> Component:
    """Extrude a star-shaped 2-D outline (in x, y) along z, centred at z = 0, with capped ends.

    Parameters
    ----------
    outline : (p, 2) float
        Counter-clockwise, star-shaped around its mean (caps are fans from the mean).
    depth : float
    rings : int
        Subdivisions of the side wall along z.
    """
    o = np.asarray(outline, dtype=np.float64)
    p = len(o)
    zs = np.linspace(-depth / 2, depth / 2, max(1, rings) + 1)
    side = np.concatenate([np.column_stack([o, np.full(p, z)]) for z in zs])
    f = [grid_faces(p, len(zs) - 1, wrap_u=True)]
    c = o.mean(axis=0)
    n0 = len(side)
    centers = np.array([[c[0], c[1], zs[0]], [c[0], c[1], zs[-1]]])
    f.append(_fan(n0, np.arange(p), reverse=True))
    f.append(_fan(n0 + 1, np.arange(p) + (len(zs) - 1) * p))
    return np.concatenate([side, centers]), np.concatenate(f)


def panel(width: float, height: float, thickness: float, nu: int, nv: int, curve: float = 0.0) -> Component:
    """A thin slab in the x-y plane (a door, a window pane, a seat back), optionally bulged.

    ``curve`` bends it along x (displacement along +z of ``curve * (1 - (2x/width)^2)``).
    """
    v, f = box((width, height, thickness), (nu, nv, 1))
    if curve:
        v[:, 2] += curve * (1 - (2 * v[:, 0] / width) ** 2)
    return v, f


# ---------------------------------------------------------------------------- transforms
def rotation(axis: str | np.ndarray, angle: float) -> np.ndarray:
    """A 3x3 rotation matrix about ``axis`` ("x", "y", "z" or a vector) by ``angle`` radians."""
    if isinstance(axis, str):
        a = np.eye(3)["xyz".index(axis)]
    else:
        a = np.asarray(axis, float) / np.linalg.norm(axis)
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = a
    return np.array(
        [
            [c + x * x * (1 - c), x * y * (1 - c) - z * s, x * z * (1 - c) + y * s],
            [y * x * (1 - c) + z * s, c + y * y * (1 - c), y * z * (1 - c) - x * s],
            [z * x * (1 - c) - y * s, z * y * (1 - c) + x * s, c + z * z * (1 - c)],
        ]
    )


def place(comp: Component, translate=(0, 0, 0), rotate: np.ndarray | None = None, scale=1.0) -> Component:
    """Scale, then rotate, then translate a component (returns a new one)."""
    v, f = comp
    v = v * np.asarray(scale, float)
    if rotate is not None:
        v = v @ np.asarray(rotate).T
    return v + np.asarray(translate, float), f


def taper(comp: Component, axis: int, amount: float) -> Component:
    """Shrink the two other coordinates linearly along ``axis`` (1 - amount at the max end)."""
    v, f = comp
    v = v.copy()
    lo, hi = v[:, axis].min(), v[:, axis].max()
    t = (v[:, axis] - lo) / max(hi - lo, 1e-12)
    k = 1 - amount * t
    for a in range(3):
        if a != axis:
            v[:, a] *= k
    return v, f


def mirror_x(comp: Component) -> Component:
    """Mirror across x = 0 (faces re-wound to keep normals outward)."""
    v, f = comp
    return v * np.array([-1.0, 1.0, 1.0]), f[:, ::-1].copy()


def concat(components: list[Component]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Concatenate components into one soup.

    Returns
    -------
    vertices : (n, 3) float
    faces : (m, 3) int
    component : (m,) int
        Index of the component every face came from.
    """
    if not components:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    nv = np.array([len(c[0]) for c in components])
    nf = np.array([len(c[1]) for c in components])
    off = np.concatenate([[0], np.cumsum(nv)[:-1]])
    v = np.concatenate([c[0] for c in components])
    f = np.concatenate([c[1] for c in components]) + np.repeat(off, nf)[:, None]
    comp = np.repeat(np.arange(len(components)), nf)
    return v, f, comp
