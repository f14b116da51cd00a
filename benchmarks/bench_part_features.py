"""Speed of the part features x (App. A): shapes per second, per stage, per back end.

Target (issue 4): >= 10 shapes per second for typical synthetic shapes (~1k-50k faces, ~10-100
nodes) on the project machine.

Shape sources (``--source``, several allowed):

* ``procedural`` (default): seeded shapes like the synthetic repository's -- 10 to 100 nodes in a
  tree of depth 2 to 4 (root > groups > parts, some parts split again), each part a box,
  cylinder, torus-like ring or ellipsoid with its own tessellation, so that the face count is
  log-uniform in 1k..50k per shape;
* ``synth``: shapes written by ``partminer.synth.generate`` (category car, noise "paper"), read
  back with ``partminer.io.read`` (skipped with a note when synth is not available);
* ``real``: the CC0 artist models in ``../shared/data/real`` read with ``partminer.io.read``.

Timings are in-process on ONE core (``OMP_NUM_THREADS=1`` etc. set before numpy is imported),
after one warm-up shape, as wall time of :func:`partminer.features.part.part_features` per shape;
also given: CPU time, the split into stages (surface moments + PCA, bounding boxes, voxels,
silhouettes, HOG), both silhouette back ends, the number of pixels where the two back ends
disagree, and the throughput of ``--jobs`` worker processes through ``partminer.parallel``.

Usage::

    python benchmarks/bench_part_features.py [--n 60] [--source procedural synth real] [--jobs 2]
        [--workspace] [--out benchmarks/results/part_features.json]

``--workspace`` also times ``compute_part_features`` end to end (load from the workspace,
compute, store) on ingested synthetic GLBs with 1 and 2 worker processes.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from partminer.config import PartFeatureConfig
from partminer.features import render
from partminer.features.part import (
    feature_dims,
    lfd_descriptors,
    part_features,
    pca_frames,
    surface_moments,
    voxel_occupancy,
)
from partminer.geometry import apply_transform, normalization_matrix
from partminer.runinfo import atomic_write_json, write_run_record
from partminer.scene import Mesh, SceneGraph, Shape

SEED = 0
REPO = Path(__file__).resolve().parents[1]
REAL = REPO.parent / "shared" / "data" / "real"


# ----------------------------------------------------------------------------- procedural shapes
def _grid_tube(nu, nv, fn):
    """A closed-ish parametric surface on an nu x nv grid (wrapped in u); fn(u, v) -> points."""
    u = np.arange(nu) / nu
    v = np.linspace(0, 1, nv)
    U, V = np.meshgrid(u, v, indexing="ij")
    pts = fn(U.ravel(), V.ravel())
    i, j = np.meshgrid(np.arange(nu), np.arange(nv - 1), indexing="ij")
    a = i * nv + j
    b = ((i + 1) % nu) * nv + j
    f = np.concatenate([np.stack([a, b, b + 1], -1).reshape(-1, 3), np.stack([a, b + 1, a + 1], -1).reshape(-1, 3)])
    return pts, f


def _part(rng, n_faces):
    kind = rng.integers(4)
    n = max(int(np.sqrt(n_faces / 2)), 3)
    if kind == 0:  # ellipsoid
        return _grid_tube(n, n, lambda u, v: np.stack(
            [np.sin(np.pi * v) * np.cos(2 * np.pi * u), np.cos(np.pi * v), np.sin(np.pi * v) * np.sin(2 * np.pi * u)], 1))
    if kind == 1:  # cylinder (open ends closed by the grid collapsing)
        return _grid_tube(n, n, lambda u, v: np.stack(
            [np.cos(2 * np.pi * u) * np.minimum(1, 4 * np.minimum(v, 1 - v) + 1e-3), 2 * v - 1,
             np.sin(2 * np.pi * u) * np.minimum(1, 4 * np.minimum(v, 1 - v) + 1e-3)], 1))
    if kind == 2:  # ring (torus)
        return _grid_tube(n, n, lambda u, v: np.stack(
            [(1 + 0.3 * np.cos(2 * np.pi * v)) * np.cos(2 * np.pi * u), 0.3 * np.sin(2 * np.pi * v),
             (1 + 0.3 * np.cos(2 * np.pi * v)) * np.sin(2 * np.pi * u)], 1))
    # rounded box: a superellipsoid
    def sbox(u, v):
        t, p = 2 * np.pi * u, np.pi * v
        e = 0.2
        sg = lambda x: np.sign(x) * np.abs(x) ** e
        return np.stack([sg(np.sin(p)) * sg(np.cos(t)), sg(np.cos(p)), sg(np.sin(p)) * sg(np.sin(t))], 1)
    return _grid_tube(n, n, sbox)


def procedural_shape(seed: int) -> Shape:
    rng = np.random.default_rng(seed)
    n_faces = int(np.exp(rng.uniform(np.log(1000), np.log(50000))))
    n_parts = int(rng.integers(8, 80))
    n_groups = int(rng.integers(2, 8))
    parent = [-1] + [0] * n_groups
    vs, fs, fn, off = [], [], [], 0
    weights = rng.dirichlet(np.ones(n_parts))
    for p in range(n_parts):
        parent.append(int(rng.integers(1, n_groups + 1)) if rng.random() < 0.85 else 0)
        node = len(parent) - 1
        pts, f = _part(rng, max(weights[p] * n_faces, 20))
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        pts = (pts * rng.uniform(0.05, 0.5, 3)) @ q + rng.uniform(-1, 1, 3)
        if rng.random() < 0.2 and len(f) > 40:  # split the part into two child nodes (depth 3-4)
            parent += [node, node]
            half = len(f) // 2
            fn.append(np.r_[np.full(half, len(parent) - 2), np.full(len(f) - half, len(parent) - 1)])
        else:
            fn.append(np.full(len(f), node))
        vs.append(pts)
        fs.append(f + off)
        off += len(pts)
    v = np.concatenate(vs)
    v = apply_transform(v, normalization_matrix(v))
    g = SceneGraph(parent, [None] * len(parent), np.concatenate(fn))
    return Shape(f"proc{seed}", "bench", Mesh(v, np.concatenate(fs)), g, source=f"procedural:{seed}")


SYNTH_CATEGORIES = ("car", "airplane", "chair", "table", "motorbike", "bus", "guitar", "rifle", "sofa")


def synth_shapes(n: int, tmp: Path) -> tuple[list[Shape], str]:
    """``n`` shapes of the synthetic repository, spread over its nine categories."""
    try:
        from partminer import io as pio
        from partminer.synth import generate
    except Exception as e:  # noqa: BLE001 -- synth not available: reported, skipped
        return [], f"synth unavailable: {type(e).__name__}: {e}"
    per = max(1, -(-n // len(SYNTH_CATEGORIES)))
    shapes = []
    try:
        for c in SYNTH_CATEGORIES:
            out = Path(generate(c, per, tmp, seed=SEED, noise="paper", fmt="glb", jobs=1))
            shapes += [pio.read(p) for p in sorted(out.rglob("*.glb"))[:per]]
    except Exception as e:  # noqa: BLE001 -- a synth failure is reported, not fatal
        return shapes[:n], f"synth failed after {len(shapes)} shapes: {type(e).__name__}: {e}"
    return shapes[:n], f"{min(n, len(shapes))} synth shapes (noise 'paper'), {per} per category"


def real_shapes(n: int) -> tuple[list[Shape], str]:
    try:
        from partminer import io as pio
    except Exception as e:  # noqa: BLE001 -- io not available: reported, skipped
        return [], f"io unavailable: {e}"
    if not REAL.is_dir():
        return [], f"no real data at {REAL}"
    files = sorted(p for p in REAL.rglob("*") if p.suffix.lower() in (".glb", ".fbx"))
    rng = np.random.default_rng(SEED)
    files = [files[i] for i in rng.permutation(len(files))]
    out, bad = [], 0
    for p in files:
        if len(out) >= n:
            break
        try:
            out.append(pio.read(p))
        except Exception:  # noqa: BLE001 -- unreadable files are counted and skipped
            bad += 1
    return out, f"{len(out)} real files ({bad} unreadable skipped)"


# ----------------------------------------------------------------------------- timing
def stage_times(shape: Shape, cfg: PartFeatureConfig) -> dict[str, float]:
    """The stages of part_features, timed separately (same code path)."""
    m, g = shape.mesh, shape.graph
    t0 = time.perf_counter()
    v = apply_transform(m.vertices, normalization_matrix(m.vertices))
    area, first, second = surface_moments(v, m.faces, g.face_node, g)
    com = first / np.maximum(area, 1e-300)[:, None]
    pca_frames(second / np.maximum(area, 1e-300)[:, None, None] - com[:, :, None] * com[:, None, :])
    t1 = time.perf_counter()
    lo, hi, _ = render.node_frames(v, m.faces, g.face_node, g.parent)
    t2 = time.perf_counter()
    voxel_occupancy(v, m.faces, g.face_node, g.parent, cfg.voxel_grid)
    t3 = time.perf_counter()
    sil = render.node_silhouettes(v, m.faces, g.face_node, g.parent, cfg.resolution, cfg.backend,
                                  frames=render.lfd_normalisation(lo, hi))
    t4 = time.perf_counter()
    lfd_descriptors(sil, cfg)
    t5 = time.perf_counter()
    return {"moments_pca": t1 - t0, "bboxes": t2 - t1, "voxels": t3 - t2, "silhouettes": t4 - t3, "hog": t5 - t4}


def time_set(shapes: list[Shape], cfg: PartFeatureConfig) -> dict:
    part_features(shapes[0], cfg)  # warm-up
    walls, cpus = [], []
    for s in shapes:
        c0, w0 = time.process_time(), time.perf_counter()
        part_features(s, cfg)
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    stages = [stage_times(s, cfg) for s in shapes]
    tot = sum(walls)
    return {
        "backend": render.silhouette_backend(cfg.backend),
        "shapes": len(shapes),
        "wall_s": tot,
        "shapes_per_s": len(shapes) / tot,
        "shapes_per_cpu_s": len(shapes) / sum(cpus),
        "median_ms": 1000 * statistics.median(walls),
        "max_ms": 1000 * max(walls),
        "stage_share": {k: sum(d[k] for d in stages) / sum(sum(d.values()) for d in stages) for k in stages[0]},
    }


def _job(shape):
    return part_features(shape)["lfd"].shape[0]


def time_pool(shapes: list[Shape], jobs: int) -> dict:
    from partminer.parallel import map_shapes

    t0 = time.perf_counter()
    n = sum(r for _, r, e in map_shapes(_job, shapes, jobs=jobs, progress=False) if e is None)
    wall = time.perf_counter() - t0
    return {"jobs": jobs, "shapes": len(shapes), "nodes": n, "wall_s": wall, "shapes_per_s": len(shapes) / wall}


def time_workspace(n: int, jobs_list=(1, 2)) -> dict:
    """End to end as ``partminer features WS`` runs it: load, compute, store (synthetic GLBs)."""
    import tempfile

    try:
        from partminer.features.part import compute_part_features
        from partminer.synth import generate
        from partminer.workspace import Workspace, ingest
    except Exception as e:  # noqa: BLE001 -- a missing stage is reported, not fatal
        return {"skipped": f"{type(e).__name__}: {e}"}
    tmp = Path(tempfile.mkdtemp(prefix="bench_pf_ws_"))
    per = max(1, -(-n // len(SYNTH_CATEGORIES)))
    files = []
    for c in SYNTH_CATEGORIES:
        out = Path(generate(c, per, tmp / "repo", seed=SEED, noise="paper", fmt="glb", jobs=1))
        files += sorted(out.rglob("*.glb"))[:per]
    files = files[:n]
    ws = Workspace.create(tmp / "ws", "mixed")
    ingest(files, ws, jobs=1, progress=False)
    res = {"shapes": len(Workspace.open(ws.path).shape_ids())}
    for jobs in jobs_list:
        t0 = time.perf_counter()
        rep = compute_part_features(ws.path, jobs=jobs, force=True, progress=False)
        wall = time.perf_counter() - t0
        res[f"jobs_{jobs}"] = {"wall_s": wall, "shapes_per_s": len(rep["computed"]) / wall,
                               "failed": len(rep["failed"])}
    return res


def backend_agreement(shapes: list[Shape], resolution: int) -> dict:
    if not render.has_embree():
        return {"note": "embreex not installed"}
    diff = total = 0
    for s in shapes:
        m, g = s.mesh, s.graph
        a = render.node_silhouettes(m.vertices, m.faces, g.face_node, g.parent, resolution, "numpy")
        b = render.node_silhouettes(m.vertices, m.faces, g.face_node, g.parent, resolution, "embree")
        diff += int((a != b).sum())
        total += a.size
    return {"pixels": total, "differing_pixels": diff, "fraction": diff / max(total, 1)}


def describe(shapes: list[Shape]) -> dict:
    f = [s.mesh.n_faces for s in shapes]
    k = [s.graph.n_nodes for s in shapes]
    return {"n": len(shapes), "faces_median": float(np.median(f)), "faces_min": int(min(f)), "faces_max": int(max(f)),
            "nodes_median": float(np.median(k)), "nodes_min": int(min(k)), "nodes_max": int(max(k)),
            "depth_max": int(max(s.graph.max_depth for s in shapes))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=60, help="shapes per source")
    ap.add_argument("--source", nargs="+", default=["procedural", "real", "synth"],
                    choices=["procedural", "real", "synth"])
    ap.add_argument("--jobs", type=int, default=2, help="worker processes for the pool timing (0: skip)")
    ap.add_argument("--workspace", action="store_true",
                    help="also time compute_part_features end to end on a workspace of synthetic shapes")
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "part_features.json")
    args = ap.parse_args(argv)

    cfg = PartFeatureConfig()
    result = {
        "target": ">= 10 typical synthetic shapes (1k-50k faces, 10-100 nodes) per second",
        "config": cfg.to_dict(),
        "dims": feature_dims(cfg),
        "machine": {"platform": platform.platform(), "python": sys.version.split()[0], "cpu_count": os.cpu_count(),
                    "loadavg_start": os.getloadavg()},
        "note": "wall-clock rates depend on what else runs on the machine (see loadavg); "
                "shapes_per_cpu_s is this process's CPU time and is the comparable figure",
        "sources": {},
    }
    for src in args.source:
        note = ""
        if src == "procedural":
            shapes = [procedural_shape(SEED + i) for i in range(args.n)]
        elif src == "real":
            shapes, note = real_shapes(args.n)
        else:
            import tempfile

            shapes, note = synth_shapes(args.n, Path(tempfile.mkdtemp(prefix="bench_pf_")))
        if not shapes:
            result["sources"][src] = {"skipped": note}
            print(f"[{src}] skipped: {note}", flush=True)
            continue
        entry = {"note": note, "shapes": describe(shapes), "backends": {}}
        for b in ("numpy", "embree"):
            if b == "embree" and not render.has_embree():
                continue
            entry["backends"][b] = time_set(shapes, cfg.replace(backend=b))
            r = entry["backends"][b]
            print(f"[{src}] {b}: {r['shapes_per_s']:.1f} shapes/s (1 core), median {r['median_ms']:.0f} ms, "
                  f"max {r['max_ms']:.0f} ms; stages {({k: round(v, 2) for k, v in r['stage_share'].items()})}",
                  flush=True)
        entry["auto_backend"] = render.silhouette_backend("auto")
        entry["agreement"] = backend_agreement(shapes[: min(20, len(shapes))], cfg.resolution)
        print(f"[{src}] embree vs numpy: {entry['agreement']}", flush=True)
        if args.jobs > 0:
            entry["pool"] = time_pool(shapes, args.jobs)
            print(f"[{src}] pool of {args.jobs}: {entry['pool']['shapes_per_s']:.1f} shapes/s", flush=True)
        result["sources"][src] = entry
    result["machine"]["loadavg_end"] = os.getloadavg()
    if args.workspace:
        result["workspace"] = time_workspace(args.n)
        print(f"[workspace] {result['workspace']}", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.out, result)
    write_run_record(args.out.parent, "bench_part_features", cfg.to_dict(), SEED, command=" ".join(sys.argv))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
