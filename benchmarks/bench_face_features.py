"""Speed of the per-face features y (App. B) against face count, on ONE core.

Procedural test meshes (seeded):

* ``components``: many small closed hexagonal prisms (20 faces each) scattered in the unit box
  with random sizes and orientations -- 1k faces = 50 components, 10k = 500 (the segmentation
  speed target: a 10k-face, 500-component mesh in <= 1 s end to end), 100k = 5000;
* ``sphere``: one closed UV sphere with about the same face counts (one smooth component).

Every timing is the best and the median of ``--repeat`` runs after one warm-up, with
``OMP_NUM_THREADS=1`` (and the other BLAS thread variables) set before numpy is imported and
``cKDTree`` workers = 1. Also timed: the training use (1,000 faces of a 10k-face mesh via
``face_index``), each mode ("faces" / "samples") at 100k faces, and a cProfile of the 10k-face
components mesh (top functions by cumulative time).

Usage::

    python benchmarks/bench_face_features.py [--repeat 5] [--out benchmarks/results/face_features.json]
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse
import cProfile
import io
import platform
import pstats
import statistics
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

from partminer.config import FaceFeatureConfig
from partminer.features.face import face_feature_dims, face_features
from partminer.runinfo import atomic_write_json, write_run_record
from partminer.scene import Mesh

SEED = 0


def prisms(n_components: int, sides: int = 6, seed: int = SEED) -> Mesh:
    """``n_components`` closed prisms with ``4 * sides - 4`` faces each, randomly placed."""
    rng = np.random.default_rng(seed)
    a = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    ring = np.stack([np.cos(a), np.sin(a), np.zeros(sides)], 1)
    base_v = np.concatenate([ring + [0, 0, -0.5], ring + [0, 0, 0.5]])
    j = np.arange(sides)
    side = np.concatenate([np.stack([j, (j + 1) % sides, sides + (j + 1) % sides], 1),
                           np.stack([j, sides + (j + 1) % sides, sides + j], 1)])
    t = np.arange(1, sides - 1)
    caps = np.concatenate([np.stack([np.zeros_like(t), t + 1, t], 1),
                           np.stack([np.full_like(t, sides), sides + t, sides + t + 1], 1)])
    base_f = np.concatenate([side, caps])
    # random rotations (QR of Gaussian matrices), radii, lengths, positions
    q, r = np.linalg.qr(rng.normal(size=(n_components, 3, 3)))
    q = q * np.sign(np.diagonal(r, axis1=1, axis2=2))[:, None, :]
    scale = np.stack([rng.uniform(0.005, 0.03, n_components)] * 2 + [rng.uniform(0.02, 0.2, n_components)], 1)
    pos = rng.uniform(-0.5, 0.5, (n_components, 3))
    v = np.einsum("cij,cvj->cvi", q, base_v[None] * scale[:, None, :]) + pos[:, None, :]
    f = base_f[None] + (np.arange(n_components) * len(base_v))[:, None, None]
    return Mesh(v.reshape(-1, 3), f.reshape(-1, 3))


def uv_sphere(n_faces: int) -> Mesh:
    """A closed UV sphere with about ``n_faces`` faces."""
    n_lat = max(3, round(np.sqrt(n_faces / 4)))
    n_lon = 2 * n_lat
    th = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    t, p = np.meshgrid(th, ph, indexing="ij")
    v = np.stack([np.sin(t) * np.cos(p), np.cos(t), np.sin(t) * np.sin(p)], -1).reshape(-1, 3)
    v = np.concatenate([v, [[0, 1, 0], [0, -1, 0]]])
    i = np.arange(n_lat - 2)[:, None]
    j = np.arange(n_lon)[None, :]
    a, b = i * n_lon + j, i * n_lon + (j + 1) % n_lon
    c, d = a + n_lon, b + n_lon
    quads = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    top, bot = len(v) - 2, len(v) - 1
    jj = np.arange(n_lon)
    fans = np.concatenate([np.stack([np.full(n_lon, top), (jj + 1) % n_lon, jj], 1),
                           np.stack([np.full(n_lon, bot), (n_lat - 2) * n_lon + jj,
                                     (n_lat - 2) * n_lon + (jj + 1) % n_lon], 1)])
    return Mesh(v, np.concatenate([quads, fans]))


def timed(fn, repeat: int) -> dict:
    """Wall and CPU seconds (best, median). The CPU time of this single-threaded process is
    the honest figure on a machine shared with other jobs; both are reported."""
    fn()  # warm-up
    ts, cs = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    return {"best_s": round(min(ts), 4), "median_s": round(statistics.median(ts), 4),
            "cpu_best_s": round(min(cs), 4), "cpu_median_s": round(statistics.median(cs), 4),
            "runs": len(ts)}


def profile_top(fn, n: int = 15) -> list[dict]:
    pr = cProfile.Profile()
    pr.enable()
    fn()
    pr.disable()
    s = pstats.Stats(pr, stream=io.StringIO())
    rows = []
    for (file, line, name), (_, _, tt, ct, _) in s.stats.items():
        rows.append({"function": f"{Path(file).name}:{line}({name})", "tottime_s": round(tt, 4),
                     "cumtime_s": round(ct, 4)})
    rows.sort(key=lambda r: -r["tottime_s"])
    return rows[:n]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1_000, 10_000, 100_000])
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "face_features.json"))
    args = ap.parse_args(argv)
    cfg = FaceFeatureConfig(workers=1)
    rows = []
    for n in args.sizes:
        for kind, mesh in (("components", prisms(max(1, n // 20))), ("sphere", uv_sphere(n))):
            row = {"mesh": kind, "faces": mesh.n_faces, "components": int(mesh.n_components)}
            row.update(timed(partial(face_features, mesh, cfg), args.repeat))
            rows.append(row)
            print(f"{kind:10s} {mesh.n_faces:7d} faces {row['components']:5d} cc: "
                  f"wall best {row['best_s']:.3f} s median {row['median_s']:.3f} s | "
                  f"cpu best {row['cpu_best_s']:.3f} s median {row['cpu_median_s']:.3f} s")
    extra = {}
    m10 = prisms(500)
    sub = np.random.default_rng(SEED).choice(m10.n_faces, 1000, replace=False)
    extra["training_1000_of_10k"] = timed(lambda: face_features(m10, cfg, face_index=sub), args.repeat)
    m100 = prisms(5000)
    for mode in ("faces", "samples"):
        extra[f"100k_{mode}"] = timed(
            partial(face_features, m100, cfg.replace(evaluate=mode)), max(1, args.repeat // 2)
        )
    print("extra:", extra)
    prof = profile_top(lambda: face_features(m10, cfg))
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    result = {
        "benchmark": "face_features",
        "command": "python benchmarks/bench_face_features.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "load_average_at_end": load,
        "target": "<= ~0.4 s for a 10k-face mesh on one core (the segmenter's 1 s budget)",
        "threads": {"OMP_NUM_THREADS": os.environ["OMP_NUM_THREADS"], "ckdtree_workers": cfg.workers},
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "cpu_count": os.cpu_count(), "python": platform.python_version(),
                    "numpy": np.__version__},
        "dims": face_feature_dims(cfg),
        "rows": rows,
        "extra": extra,
        "profile_10k_components": prof,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out, result)
    write_run_record(out.parent, "bench_face_features", cfg.to_dict(), SEED, sizes=args.sizes,
                     repeat=args.repeat)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
