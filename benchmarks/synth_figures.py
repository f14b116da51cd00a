"""Render the pictures of docs/synth.md: a few generated shapes per category, coloured by
ground-truth part, and their scene graphs as text (headless, matplotlib Agg).

Usage::

    python benchmarks/synth_figures.py [--per 3] [--out docs/img]

Writes ``docs/img/synth_<category>.png`` and ``docs/img/synth_scenegraphs.md``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from partminer.synth import CATEGORIES, GRAMMARS, make_shape

REPO = Path(__file__).resolve().parents[1]


def draw(ax, s, max_faces: int = 12000):
    m = s.shape.mesh
    h = GRAMMARS[s.shape.category].hierarchy()
    f = np.arange(m.n_faces)
    if len(f) > max_faces:  # keep the picture light: a deterministic subsample
        f = np.linspace(0, m.n_faces - 1, max_faces).astype(int)
    tri = m.vertices[m.faces[f]][:, :, [0, 2, 1]]  # plot (x, z, y): +Y up on the page
    cmap = plt.get_cmap("tab20")
    col = np.array([cmap(i % 20) for i in s.face_leaf[f]])
    n = m.face_normals[f]
    shade = 0.55 + 0.45 * np.clip(n @ np.array([0.3, 0.8, 0.5]) / np.linalg.norm([0.3, 0.8, 0.5]), 0, 1)
    col[:, :3] *= shade[:, None]
    ax.add_collection3d(Poly3DCollection(tri, facecolors=col, edgecolors="none"))
    ax.set_xlim(-0.33, 0.33)
    ax.set_ylim(-0.33, 0.33)
    ax.set_zlim(-0.33, 0.33)
    ax.view_init(elev=20, azim=55)  # from the front-right (+Z is the front)
    ax.set_axis_off()
    leaves = sorted(set(s.face_leaf.tolist()))
    ax.set_title(f"{s.shape.id}: {m.n_faces} faces, {s.shape.graph.n_nodes} nodes\n"
                 + ", ".join(h.labels[x] for x in leaves[:9]) + (" ..." if len(leaves) > 9 else ""), fontsize=6)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--per", type=int, default=3)
    ap.add_argument("--out", default=str(REPO / "docs" / "img"))
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    text = ["# Scene graphs of the pictured shapes (noise preset `paper`, seed 0)", ""]
    for c in CATEGORIES:
        fig = plt.figure(figsize=(3.2 * args.per, 3.4), dpi=110)
        for k in range(args.per):
            s = make_shape(c, [0, 4, 9, 13][k % 4] + 20 * (k // 4))
            ax = fig.add_subplot(1, args.per, k + 1, projection="3d")
            draw(ax, s)
            g = s.shape.graph
            desc = g.describe().splitlines()
            text += [f"## {s.shape.id} (author {s.author}; tags carried: {', '.join(s.carried) or 'none'})", "",
                     "```"] + desc[:60] + ([f"... ({len(desc) - 60} more nodes)"] if len(desc) > 60 else []) + ["```", ""]
        fig.tight_layout()
        fig.savefig(out / f"synth_{c}.png")
        plt.close(fig)
    (out / "synth_scenegraphs.md").write_text("\n".join(text) + "\n")


if __name__ == "__main__":
    main()
