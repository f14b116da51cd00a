"""Shared fixtures: tiny meshes with exact expected values, and the real-data folder."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from partminer.scene import Mesh, SceneGraph, Shape

REPO = Path(__file__).resolve().parents[1]


def _find_real_data() -> Path | None:
    env = os.environ.get("PARTMINER_REAL_DATA")
    cands = [Path(env)] if env else []
    cands += [REPO.parent / "shared" / "data" / "real", REPO / "shared" / "data" / "real"]
    for c in cands:
        if c.is_dir():
            return c
    return None


REAL_DATA = _find_real_data()


@pytest.fixture
def real_data() -> Path:
    """The folder of real CC0 artist models (../shared/data/real); skips when absent."""
    if REAL_DATA is None:
        pytest.skip("real data not found: set PARTMINER_REAL_DATA or place it at ../shared/data/real")
    return REAL_DATA


def box(lo=(0, 0, 0), hi=(1, 1, 1)) -> tuple[np.ndarray, np.ndarray]:
    """An axis-aligned box: 8 vertices, 12 outward-facing triangles."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    v = lo + v * (hi - lo)
    f = np.array(
        [
            [0, 1, 3], [0, 3, 2],  # x = lo
            [4, 6, 7], [4, 7, 5],  # x = hi
            [0, 4, 5], [0, 5, 1],  # y = lo
            [2, 3, 7], [2, 7, 6],  # y = hi
            [0, 2, 6], [0, 6, 4],  # z = lo
            [1, 5, 7], [1, 7, 3],  # z = hi
        ]
    )
    return v, f


def boxes_shape(boxes, parent, names, owner, shape_id="toy", category="toy") -> Shape:
    """A shape made of boxes; ``owner[i]`` is the node owning box i."""
    vs, fs, fn = [], [], []
    off = 0
    for (lo, hi), o in zip(boxes, owner):
        v, f = box(lo, hi)
        vs.append(v)
        fs.append(f + off)
        fn.append(np.full(len(f), o))
        off += len(v)
    mesh = Mesh(np.concatenate(vs), np.concatenate(fs))
    graph = SceneGraph(parent, names, np.concatenate(fn))
    return Shape(shape_id, category, mesh, graph)


@pytest.fixture
def toy_car() -> Shape:
    """root > body > spoiler, plus four wheels under the root (the Kenney layout)."""
    boxes = [
        ((-1, 0.2, -2), (1, 1, 2)),  # body
        ((-0.8, 1, 1.6), (0.8, 1.2, 1.9)),  # spoiler
        ((-1.2, 0, -1.5), (-1, 0.4, -1)),
        ((1, 0, -1.5), (1.2, 0.4, -1)),
        ((-1.2, 0, 1), (-1, 0.4, 1.5)),
        ((1, 0, 1), (1.2, 0.4, 1.5)),
    ]
    parent = [-1, 0, 1, 0, 0, 0, 0]
    names = ["car", "body", "spoiler", "wheel-front-left", "wheel-front-right", "wheel-back-left", "wheel-back-right"]
    owner = [1, 2, 3, 4, 5, 6]
    return boxes_shape(boxes, parent, names, owner, "toy_car", "car")
