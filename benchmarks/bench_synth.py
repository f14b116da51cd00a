"""Benchmark of partminer.synth: generation speed and repository statistics.

Writes ``benchmarks/results/synth.json``: the time to generate ``--n`` shapes of ``--category``
with ``--jobs`` workers (GLB + sidecars), the per-category generation rate, and the statistics of
generated repositories (nodes per shape, hierarchy depth, connected components, faces, largest
component's share of the area), read back from the written files with ``partminer.io.read``,
beside the paper's ShapeNet figures (Sec. 6, Figs. ``fig:histogramnode`` and
``fig:histogramhierarchy``) and the real artist models in ``../shared/data/real``.

Usage::

    python benchmarks/bench_synth.py [--n 2000] [--category car] [--jobs 2] [--sample 60]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from partminer import __version__
from partminer.io import SUPPORTED_EXTENSIONS, read
from partminer.synth import CATEGORIES, generate

REPO = Path(__file__).resolve().parents[1]
REAL = REPO.parent / "shared" / "data" / "real"

PAPER = {
    "source": "Yi et al. 2017, Sec. 6 and Figs. fig:histogramnode, fig:histogramhierarchy (ShapeNetCore scene graphs)",
    "nodes_per_shape": "between one and thousands (histogram, Fig. fig:histogramnode)",
    "depth": "flat to deep (histogram of levels, Fig. fig:histogramhierarchy)",
    "components_mean": 4169,
    "largest_component_area_share_mean": 0.0958,
    "cc_majority_label_accuracy": 0.94,
}
NODE_BINS = [1, 2, 11, 101, 1001, 10**9]
NODE_BIN_NAMES = ["1", "2-10", "11-100", "101-1000", ">1000"]


def shape_stats(shapes) -> dict:
    """Statistics of a list of Shapes (as read from files)."""
    if not shapes:
        return {"n_shapes": 0}
    nodes = np.array([s.graph.n_nodes for s in shapes])
    depth = np.array([s.graph.max_depth for s in shapes])
    faces = np.array([s.mesh.n_faces for s in shapes])
    ccs, big, named = [], [], []
    for s in shapes:
        cc = s.mesh.face_cc
        ccs.append(int(cc.max()) + 1)
        a = np.bincount(cc, weights=s.mesh.face_areas)
        big.append(float(a.max() / max(a.sum(), 1e-30)))
        named.append(float(np.mean([n is not None for n in s.graph.name])))
    ccs = np.array(ccs)
    hist = np.histogram(nodes, bins=NODE_BINS)[0]
    return {
        "n_shapes": len(shapes),
        "nodes": {"mean": float(nodes.mean()), "median": float(np.median(nodes)), "min": int(nodes.min()),
                  "max": int(nodes.max()), "histogram": dict(zip(NODE_BIN_NAMES, hist.tolist()))},
        "depth": {"mean": float(depth.mean()), "max": int(depth.max()),
                  "histogram": {str(d): int((depth == d).sum()) for d in range(int(depth.max()) + 1)}},
        "components": {"mean": float(ccs.mean()), "median": float(np.median(ccs)), "min": int(ccs.min()),
                       "max": int(ccs.max())},
        "faces": {"mean": float(faces.mean()), "median": float(np.median(faces)), "p5": float(np.percentile(faces, 5)),
                  "p95": float(np.percentile(faces, 95)), "min": int(faces.min()), "max": int(faces.max())},
        "largest_component_area_share_mean": float(np.mean(big)),
        "named_node_fraction_mean": float(np.mean(named)),
    }


def real_models(limit: int | None = None):
    shapes, failed = [], []
    if not REAL.is_dir():
        return shapes, ["../shared/data/real not found"]
    files = sorted(p for p in REAL.rglob("*") if p.suffix.lower() in (".glb", ".fbx", ".obj")
                   and p.suffix.lower() in SUPPORTED_EXTENSIONS)
    # one format per model: prefer GLB, then FBX, then OBJ
    best = {}
    for p in files:
        key = (p.parent, p.stem)
        rank = {".glb": 0, ".fbx": 1, ".obj": 2}[p.suffix.lower()]
        if key not in best or rank < best[key][0]:
            best[key] = (rank, p)
    for _, p in sorted(best.values(), key=lambda x: str(x[1]))[:limit]:
        try:
            shapes.append(read(p))
        except Exception as e:  # noqa: BLE001 - a benchmark reports, not raises
            failed.append(f"{p.relative_to(REAL)}: {type(e).__name__}")
    return shapes, failed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--category", default="car")
    ap.add_argument("--jobs", type=int, default=os.cpu_count())
    ap.add_argument("--sample", type=int, default=60, help="shapes per category for the statistics")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    tmp = Path(args.out or tempfile.mkdtemp(prefix="bench_synth_"))
    result = {"version": __version__, "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                                                  "load_average_at_start": list(os.getloadavg())},
              "command": f"python benchmarks/bench_synth.py --n {args.n} --category {args.category} --jobs {args.jobs} "
                         f"--sample {args.sample}"}
    # 1. speed: n shapes of one category, files and sidecars, with a process pool
    t = time.perf_counter()
    generate(args.category, args.n, tmp / "speed", seed=0, jobs=args.jobs, progress=False)
    dt = time.perf_counter() - t
    result["speed"] = {"category": args.category, "n": args.n, "jobs": args.jobs, "seconds": round(dt, 2),
                       "shapes_per_second": round(args.n / dt, 2), "target": "2000 shapes in <= 120 s",
                       "seconds_per_2000": round(2000 * dt / args.n, 1)}
    shutil.rmtree(tmp / "speed", ignore_errors=True)
    # 1b. CPU time per shape and stage, serial in this process (robust to other load on the machine)
    from partminer.io.writers import glb_bytes
    from partminer.synth.generate import _npz_bytes, make_shape, sidecar_arrays

    cpu = {"make_shape": 0.0, "glb": 0.0, "sidecar": 0.0}
    m = min(args.n, 100)
    for i in range(m):
        t0 = time.process_time()
        s = make_shape(args.category, i)
        t1 = time.process_time()
        glb_bytes(s.shape)
        t2 = time.process_time()
        _npz_bytes(sidecar_arrays(s))
        t3 = time.process_time()
        cpu["make_shape"] += t1 - t0
        cpu["glb"] += t2 - t1
        cpu["sidecar"] += t3 - t2
    per = {k: round(1000 * v / m, 1) for k, v in cpu.items()}
    total = sum(cpu.values()) / m
    result["speed"]["cpu_ms_per_shape"] = per
    result["speed"]["cpu_ms_per_shape_total"] = round(1000 * total, 1)
    result["speed"]["estimated_seconds_per_2000_on_2_idle_cores"] = round(2000 * total / 2, 1)
    # 2. per category: rate and statistics of the files read back
    per_cat, all_shapes = {}, []
    for c in CATEGORIES:
        t = time.perf_counter()
        generate(c, args.sample, tmp / "stats", seed=0, jobs=args.jobs, progress=False)
        gen = time.perf_counter() - t
        shapes = [read(p, category=c) for p in sorted((tmp / "stats" / c / "models").glob("*.glb"))]
        st = shape_stats(shapes)
        st["shapes_per_second"] = round(args.sample / gen, 2)
        per_cat[c] = st
        all_shapes += shapes
    result["synthetic"] = {"per_category": per_cat, "all": shape_stats(all_shapes), "noise": "paper", "seed": 0}
    shutil.rmtree(tmp / "stats", ignore_errors=True)
    # 3. the real artist models
    real, failed = real_models()
    result["real"] = {"folder": "../shared/data/real", "all": shape_stats(real), "unreadable": failed}
    result["paper_shapenet"] = PAPER
    result["machine"]["load_average_at_end"] = list(os.getloadavg())
    out = REPO / "benchmarks" / "results" / "synth.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({"speed": result["speed"], "synthetic_all": result["synthetic"]["all"],
                      "real_all": result["real"]["all"]}, indent=2))


if __name__ == "__main__":
    main()
