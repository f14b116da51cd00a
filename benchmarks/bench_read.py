"""Benchmark of :func:`partminer.io.read`: files/s, faces/s and peak memory, on one core.

Two workloads:

* ``real``: every model file under the real-data folder (../shared/data/real: Kenney GLB, OBJ,
  binary FBX, Kenney furniture ASCII FBX, Quaternius binary FBX), each read ``--repeat`` times;
* ``typical``: "typical" files of about 10k faces (the issue's target: >= 20 such files per
  second per core) -- 12 parts of ~830 faces each (UV spheres placed apart), written with
  ``write_glb`` and ``write_obj`` into a temporary folder.

Runs in this one process (one core). Reports wall-clock and CPU time; files per CPU-second is
the per-core figure and is robust to other load on the machine. Peak memory: the largest
tracemalloc peak of one read (numpy and Python allocations) and the process's peak RSS
(which also counts assimp's C++ allocations).

Usage::

    python benchmarks/bench_read.py [--data ../shared/data/real] [--repeat 3] [--out benchmarks/results/read.json]
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _sphere(n_lat: int, n_lon: int, centre, r: float):
    th = np.linspace(0, np.pi, n_lat + 1)
    ph = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    t, p = np.meshgrid(th, ph, indexing="ij")
    v = np.stack([np.sin(t) * np.cos(p), np.cos(t), np.sin(t) * np.sin(p)], -1).reshape(-1, 3)
    i = np.arange(n_lat)[:, None] * n_lon
    j = np.arange(n_lon)[None, :]
    a, b = i + j, i + (j + 1) % n_lon
    c, d = a + n_lon, b + n_lon
    f = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)])
    return v * r + centre, f


def typical_shape(n_parts: int = 12, faces_per_part: int = 840, seed: int = 0):
    """A shape of about 10k faces: root > 3 groups > 4 parts each (UV spheres)."""
    from partminer.scene import Mesh, SceneGraph, Shape

    rng = np.random.default_rng(seed)
    n_lon = 30
    n_lat = faces_per_part // (2 * n_lon)
    vs, fs, fn = [], [], []
    off = 0
    parent = [-1] + [0, 0, 0] + [1 + k // 4 for k in range(n_parts)]
    names = ["model", "group_a", "group_b", "group_c"] + [f"part_{k}" for k in range(n_parts)]
    for k in range(n_parts):
        v, f = _sphere(n_lat, n_lon, rng.uniform(-3, 3, 3), rng.uniform(0.3, 1.0))
        vs.append(v)
        fs.append(f + off)
        fn.append(np.full(len(f), 4 + k))
        off += len(v)
    return Shape("typical", "bench", Mesh(np.concatenate(vs), np.concatenate(fs)),
                 SceneGraph(parent, names, np.concatenate(fn)))


def _measure(files: list[Path], repeat: int) -> dict:
    from partminer.io import read

    for p in files[: min(5, len(files))]:  # warm up (imports, caches)
        read(p)
    n_faces = 0
    per_format: dict[str, dict] = {}
    peak_py = 0
    w0, c0 = time.perf_counter(), time.process_time()
    for _ in range(repeat):
        for p in files:
            s = read(p)
            n_faces += s.mesh.n_faces
            d = per_format.setdefault(s.meta["format"], {"files": 0, "faces": 0})
            d["files"] += 1
            d["faces"] += s.mesh.n_faces
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    # peak memory of one read, on the largest file (separately: tracemalloc slows reads)
    big = max(files, key=lambda q: q.stat().st_size)
    tracemalloc.start()
    read(big)
    peak_py = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    n = len(files) * repeat
    return {
        "files": len(files),
        "reads": n,
        "faces_per_read": n_faces / n,
        "wall_s": wall,
        "cpu_s": cpu,
        "files_per_s_wall": n / wall,
        "files_per_cpu_s": n / cpu,
        "faces_per_s_wall": n_faces / wall,
        "faces_per_cpu_s": n_faces / cpu,
        "peak_tracemalloc_mb_one_read": peak_py / 2**20,
        "largest_file": str(big.name),
        "by_format": {k: {**v, "faces_per_file": v["faces"] / v["files"]} for k, v in per_format.items()},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data" / "real")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--typical-files", type=int, default=40)
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "read.json")
    args = ap.parse_args(argv)

    from partminer.io import SUPPORTED_EXTENSIONS, write_glb, write_obj
    from partminer.runinfo import atomic_write_json, run_record

    out: dict = {"target": ">= 20 typical files (~10k faces) per second per core"}
    if args.data.is_dir():
        files = sorted(p for p in args.data.rglob("*")
                       if p.is_file() and p.suffix.lower() in SUPPORTED_EXTENSIONS)
        out["real"] = _measure(files, args.repeat)
    else:
        print(f"real data not found at {args.data}; skipping that workload", file=sys.stderr)
    with tempfile.TemporaryDirectory() as tmp:
        tglb, tobj = [], []
        for i in range(args.typical_files):
            s = typical_shape(seed=i)
            write_glb(s, Path(tmp) / f"t{i}.glb")
            write_obj(s, Path(tmp) / f"t{i}.obj")
            tglb.append(Path(tmp) / f"t{i}.glb")
            tobj.append(Path(tmp) / f"t{i}.obj")
        out["typical_glb"] = _measure(tglb, args.repeat)
        out["typical_obj"] = _measure(tobj, args.repeat)
    out["peak_rss_mb_process"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out["run"] = run_record("bench_read", {"repeat": args.repeat, "typical_files": args.typical_files,
                                           "data": str(args.data)}, seed=0)
    atomic_write_json(args.out, out)
    for k in ("real", "typical_glb", "typical_obj"):
        if k in out:
            r = out[k]
            print(f"{k:12s} {r['reads']:5d} reads  {r['faces_per_read']:8.0f} faces/file  "
                  f"{r['files_per_cpu_s']:7.1f} files/cpu-s  {r['faces_per_cpu_s'] / 1e3:7.0f}k faces/cpu-s  "
                  f"({r['files_per_s_wall']:.1f} files/s wall)  peak {r['peak_tracemalloc_mb_one_read']:.1f} MB")
    print(f"peak RSS {out['peak_rss_mb_process']:.0f} MB; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
