"""Render speed: partminer.viz (numpy z-buffer) against a depth-sorted PolyCollection and mplot3d.

Usage: python benchmarks/bench_viz.py [--faces 50000] [--out benchmarks/results/viz.json]
One process, one thread; a sphere-like mesh of ~N faces coloured by 8 labels, three 3-inch views
at 100 dpi, saved to PNG bytes.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def sphere(n_faces: int):
    # UV sphere with about n_faces triangles
    k = int(np.sqrt(n_faces / 2))
    th, ph = np.meshgrid(np.linspace(0, np.pi, k + 1), np.linspace(0, 2 * np.pi, k + 1), indexing="ij")
    v = np.stack([np.sin(th) * np.cos(ph), np.cos(th), np.sin(th) * np.sin(ph)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
    a = (i * (k + 1) + j).ravel()
    b, c, d = a + 1, a + k + 1, a + k + 2
    f = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)])
    return v, f


def ours(v, f, lab, views):
    from partminer.viz.render import render_png

    return render_png((v, f), lab, views=views, legend=True)


def polycollection(v, f, lab, views):
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import PolyCollection
    from matplotlib.figure import Figure

    from partminer.geometry import face_normals
    from partminer.viz.render import View, label_colors, lambert, project

    fig = Figure(figsize=(3 * len(views), 3), dpi=100)
    FigureCanvasAgg(fig)
    n = face_normals(v, f)
    for i, (az, el) in enumerate(views):
        view = View(az, el)
        ax = fig.add_axes([i / len(views), 0, 1 / len(views), 1])
        xy, d = project(v, view)
        order = np.argsort(d[f].mean(1))
        col = (label_colors(lab) * lambert(n, view)[:, None])[order]
        ax.add_collection(PolyCollection(xy[f[order]], facecolors=col, edgecolors=col, linewidths=0.25))
        ax.set_xlim(-1.05, 1.05)
        ax.set_ylim(-1.05, 1.05)
        ax.set_axis_off()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def mplot3d(v, f, lab, views):
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from partminer.viz.render import label_colors

    fig = Figure(figsize=(3 * len(views), 3), dpi=100)
    FigureCanvasAgg(fig)
    for i, (az, el) in enumerate(views):
        ax = fig.add_axes([i / len(views), 0, 1 / len(views), 1], projection="3d")
        ax.add_collection3d(Poly3DCollection(v[f], facecolors=label_colors(lab), edgecolors=None,
                                             shade=True))
        ax.view_init(elev=el, azim=az)
        ax.set_xlim(-1, 1)
        ax.set_ylim(-1, 1)
        ax.set_zlim(-1, 1)
        ax.set_box_aspect((1, 1, 1), zoom=1.6)  # fill the panel like the other two
        ax.set_axis_off()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--faces", type=int, default=50_000)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    v, f = sphere(a.faces)
    lab = (np.floor((v[f].mean(1)[:, 0] + 1) * 4).astype(int)).clip(0, 7)
    views = [(-35, 25), (90, 0), (0, 90)]
    res = {"faces": len(f), "views": len(views)}
    for name, fn in (("partminer_zbuffer", ours), ("polycollection_painter", polycollection),
                     ("mplot3d_poly3dcollection", mplot3d)):
        fn(v, f[:2], lab[:2], views)  # imports, fonts
        ts = []
        for _ in range(a.repeat):
            t = time.perf_counter()
            png = fn(v, f, lab, views)
            ts.append(time.perf_counter() - t)
        res[name] = {"seconds": round(min(ts), 3), "png_bytes": len(png)}
        print(name, res[name])
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
