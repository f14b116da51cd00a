"""Toy training data for the segmentation tests: box "cars" (body + four wheels, each wheel a
tire box and a rim box), with the wheel split into tire/rim in some shapes only."""

from __future__ import annotations

import numpy as np

from partminer.analysis.hierarchy import CanonicalHierarchy
from partminer.scene import Mesh, SceneGraph, Shape

from .conftest import box

#: root > body, wheel > (tire, rim)
HIER = CanonicalHierarchy(["root", "body", "wheel", "tire", "rim"], [-1, 0, 0, 2, 2])


def subdivided_box(lo, hi, n=2):
    """A box whose 12 triangles are each split into 4**n (vertices not shared)."""
    v, f = box(lo, hi)
    for _ in range(n):
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
        tris = np.stack([np.stack(t, 1) for t in ([a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca])], 1)
        v = tris.reshape(-1, 3)
        f = np.arange(len(v)).reshape(-1, 3)
    return v, f


def toy_car(rng, split_wheel=True, sid="toy", n_sub=2, jitter=0.03):
    """Returns (shape, node_labels, gt_face_label)."""
    def j():
        return rng.normal(0, jitter, 3)

    parts = [((-1, 0.3, -2), (1, 1, 2), "body")]
    for x in (-1.2, 1.0):
        for z in (-1.5, 1.0):
            parts.append(((x, 0, z), (x + 0.2, 0.5, z + 0.5), "tire"))
            rx = (x + 0.2, x + 0.25) if x > 0 else (x - 0.05, x)
            parts.append(((rx[0], 0.1, z + 0.1), (rx[1], 0.4, z + 0.4), "rim"))
    vs, fs = [], []
    off = 0
    for lo, hi, _ in parts:
        v, f = subdivided_box(np.array(lo) + j(), np.array(hi) + j(), n_sub)
        vs.append(v)
        fs.append(f + off)
        off += len(v)
    parent, names, nl, fn = [-1, 0], ["car", "body"], [-1, 1], [np.full(len(fs[0]), 1)]
    for w in range(4):
        parent.append(0)
        names.append(f"wheel{w}")
        nl.append(2)
        wn = len(parent) - 1
        if split_wheel:
            parent += [wn, wn]
            names += ["tire", "rim"]
            nl += [3, 4]
            fn += [np.full(len(fs[1 + 2 * w]), wn + 1), np.full(len(fs[2 + 2 * w]), wn + 2)]
        else:
            fn += [np.full(len(fs[1 + 2 * w]), wn), np.full(len(fs[2 + 2 * w]), wn)]
    mesh = Mesh(np.concatenate(vs), np.concatenate(fs))
    graph = SceneGraph(parent, names, np.concatenate(fn))
    gt = np.concatenate([np.full(len(f), HIER.index(n)) for f, (_, _, n) in zip(fs, parts)])
    return Shape(sid, "car", mesh, graph), np.array(nl), gt


def toy_collection(n=10, seed=0, **kw):
    rng = np.random.default_rng(seed)
    return [toy_car(rng, split_wheel=(i % 2 == 0), sid=f"toy{i}", **kw) for i in range(n)]
