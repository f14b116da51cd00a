"""Shared procedural pieces of the category builders (wheels, casters, bolts)."""

from __future__ import annotations

import numpy as np

from .. import geometry as g

#: rotation that turns +Y (the lathe axis) into +X (a wheel axle across the object)
AXLE_X = g.rotation("z", np.pi / 2)
#: rotation that turns +Y into +Z (a barrel pointing front)
AXIS_Z = g.rotation("x", np.pi / 2)


def tire(b, center, radius: float, width: float, axis=AXLE_X):
    """A tyre: one torus component with the tube flattened to ``width``."""
    minor = 0.15 * radius
    comp = g.torus(radius - minor, minor, b.seg(28, 8), b.seg(10, 4), flat=width / (2 * minor))
    return g.place(comp, center, axis)


def rim_parts(b, center, radius: float, width: float, spokes: int, axis=AXLE_X, bolts: bool = True):
    """A rim: a disc, separate spokes and a hub (and lug bolts at high resolution): many components."""
    rim_r = 0.74 * radius
    h = width * 0.35
    out = [g.place(g.lathe([rim_r * 0.8, rim_r, rim_r, rim_r * 0.8], [-h, -h, h, h], b.seg(24, 8)), center, axis)]
    out.append(g.place(g.cylinder(0.18 * rim_r, width * 0.8, b.seg(12, 6)), center, axis))
    axis = np.asarray(axis)
    e1, e2, axle = axis @ np.array([1.0, 0, 0]), axis @ np.array([0, 0, 1.0]), axis @ np.array([0, 1.0, 0])
    ang0 = b.uniform(0, np.pi)
    if spokes:  # each spoke its own component, built in one vectorised call
        a = ang0 + 2 * np.pi * np.arange(spokes) / spokes
        d = np.cos(a)[:, None] * e1 + np.sin(a)[:, None] * e2  # in the wheel plane
        c = np.asarray(center, dtype=np.float64)
        out += g.bars(c + 0.22 * rim_r * d, c + 0.9 * rim_r * d, 0.06 * rim_r, b.seg(6, 4))
    if bolts and b.res > 1.2:
        for k in range(5):
            a = 2 * np.pi * k / 5
            d = np.cos(a) * e1 + np.sin(a) * e2
            c = np.asarray(center) + 0.12 * rim_r * d + axle * width * 0.42
            out.append(g.place(g.cylinder(0.025 * rim_r, 0.05 * width, 6), c, axis))
    return out


def ring_positions(n: int, radius: float, phase: float = 0.0) -> np.ndarray:
    """(n, 2) points on a circle in the x-z plane."""
    a = phase + 2 * np.pi * np.arange(n) / n
    return np.stack([radius * np.cos(a), radius * np.sin(a)], axis=1)
