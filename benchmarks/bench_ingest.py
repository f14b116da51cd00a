"""Benchmark of :func:`partminer.workspace.ingest`: files/s, faces/s, peak memory, jobs=1 and jobs=2.

After a one-file warm-up ingest (imports; reported as ``startup_s``), the whole ingest is
measured (hashing, reading, connected components, compressing the arrays,
atomic writes, tables), on two workloads:

* ``real``: every model file under the real-data folder (../shared/data/real: Kenney GLB, OBJ,
  binary FBX, Kenney furniture ASCII FBX, Quaternius binary FBX; 368 files);
* ``typical``: 60 "typical" files of about 10k faces (the issue's target: >= 20 such files per
  second per core): 12 parts of 864 faces each (UV spheres placed apart), written with
  ``write_glb`` into a temporary folder.

Each (workload, jobs) run is a fresh subprocess ingesting into a fresh workspace, so peak RSS is
per run: the parent's (``ru_maxrss``) and the largest worker's (sampled with psutil). A second ingest of the same
files measures the re-run (everything skipped by content hash). CPU time (parent + workers) gives
files per CPU-second, the per-core figure that is robust to other load on the machine.

Usage::

    python benchmarks/bench_ingest.py [--data ../shared/data/real] [--jobs 1 2] [--out benchmarks/results/ingest.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _sphere(n_lat: int, n_lon: int, centre, r: float):
    th = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    t, p = np.meshgrid(th, ph, indexing="ij")
    v = np.stack([np.sin(t) * np.cos(p), np.cos(t), np.sin(t) * np.sin(p)], -1).reshape(-1, 3)
    v = np.concatenate([[[0, 1, 0]], v, [[0, -1, 0]]]) * r + np.asarray(centre, float)
    nb = len(th)
    def idx(i, j):
        return 1 + i * n_lon + (j % n_lon)

    f = []
    for j in range(n_lon):
        f.append([0, idx(0, j + 1), idx(0, j)])
        f.append([len(v) - 1, idx(nb - 1, j), idx(nb - 1, j + 1)])
    for i in range(nb - 1):
        for j in range(n_lon):
            a, b, c, d = idx(i, j), idx(i, j + 1), idx(i + 1, j), idx(i + 1, j + 1)
            f += [[a, b, d], [a, d, c]]
    return v, np.asarray(f)


def write_typical(folder: Path, n: int = 60) -> list[Path]:
    """``n`` GLB files of 12 parts x 864 faces (10,368 faces), each file different."""
    from partminer.io import write_glb
    from partminer.scene import Mesh, SceneGraph, Shape

    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for k in range(n):
        vs, fs, fn, off = [], [], [], 0
        for part in range(12):
            v, f = _sphere(19, 24, (part % 4 * 3.0, part // 4 * 3.0, 0.01 * k), 1.0 + 0.01 * part)
            vs.append(v)
            fs.append(f + off)
            fn.append(np.full(len(f), 1 + part))
            off += len(v)
        parent = [-1] + [0] * 12
        names = ["model"] + [f"Part_{p}.00{k % 3}" for p in range(12)]
        s = Shape(f"t{k}", None, Mesh(np.concatenate(vs), np.concatenate(fs)),
                  SceneGraph(parent, names, np.concatenate(fn)))
        p = folder / f"typical_{k:03d}.glb"
        write_glb(s, p)
        out.append(p)
    return out


class _ChildSampler:
    """Samples the CPU time and RSS of every descendant process (pool workers, the forkserver)
    every 20 ms; worker processes are not waited-for children of this one, so ``os.times`` and
    ``RUSAGE_CHILDREN`` would miss them."""

    def __init__(self):
        import threading

        import psutil

        self.psutil = psutil
        self.me = psutil.Process()
        self.cpu: dict[int, float] = {}
        self.rss_max = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self.stop.is_set():
            for c in self.me.children(recursive=True):
                try:
                    t = c.cpu_times()
                    self.cpu[c.pid] = t.user + t.system
                    self.rss_max = max(self.rss_max, c.memory_info().rss)
                except self.psutil.Error:
                    pass
            self.stop.wait(0.02)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join()


def run_one(paths: list[str], ws: str, jobs: int) -> dict:
    """One ingest in this process (called in a fresh subprocess)."""
    from partminer.workspace import ingest

    # warm-up: imports (assimp, pandas, pyarrow, torch for the run record) are a one-off cost
    t0 = time.perf_counter()
    warm = Path(ws).parent / f"warm_{Path(ws).name}"
    write_typical(warm / "src", 1)
    ingest([warm / "src"], warm / "ws", jobs=1, category="bench", progress=False)
    startup = time.perf_counter() - t0

    c0 = os.times()
    t0 = time.perf_counter()
    with _ChildSampler() as kids:
        rep = ingest(paths, ws, jobs=jobs, category="bench", progress=False)
    wall = time.perf_counter() - t0
    c1 = os.times()
    cpu = (c1.user - c0.user) + (c1.system - c0.system)
    cpu_children = sum(kids.cpu.values())
    t0 = time.perf_counter()
    rep2 = ingest(paths, ws, jobs=jobs, progress=False)
    rerun = time.perf_counter() - t0
    n = len(rep.ingested)
    return {
        "jobs": jobs,
        "files": rep.n_files,
        "ingested": n,
        "rejected": len(rep.rejected),
        "faces": rep.n_faces,
        "wall_s": round(wall, 3),
        "files_per_s": round(n / wall, 2),
        "faces_per_s": round(rep.n_faces / wall),
        "cpu_s": round(cpu + cpu_children, 3),
        "files_per_cpu_s": round(n / max(cpu + cpu_children, 1e-9), 2),
        "faces_per_cpu_s": round(rep.n_faces / max(cpu + cpu_children, 1e-9)),
        "peak_rss_parent_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "peak_rss_worker_mb": round(kids.rss_max / 2**20, 1) if kids.cpu else None,
        "startup_s": round(startup, 3),
        "rerun_s": round(rerun, 3),
        "rerun_skipped": len(rep2.skipped),
        "workspace_mb": round(sum(f.stat().st_size for f in Path(ws).rglob("*") if f.is_file()) / 2**20, 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data" / "real")
    ap.add_argument("--jobs", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--typical", type=int, default=60, help="number of ~10k-face files")
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "ingest.json")
    ap.add_argument("--_one", nargs=3, metavar=("PATHS_JSON", "WS", "JOBS"), help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a._one:
        paths = json.loads(Path(a._one[0]).read_text())
        print(json.dumps(run_one(paths, a._one[1], int(a._one[2]))))
        return

    from partminer import __version__
    from partminer.workspace import find_model_files

    results = {"partminer_version": __version__, "python": sys.version.split()[0],
               "platform": platform.platform(), "cpu_count": os.cpu_count(),
               "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
               "load_average_before": list(os.getloadavg()),
               "command": "python benchmarks/bench_ingest.py " + " ".join(sys.argv[1:]),
               "runs": {}}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        workloads = {}
        if a.data.is_dir():
            files, _ = find_model_files([a.data])
            workloads["real"] = [str(f) for f in files]
        else:
            print(f"real data not found at {a.data}; skipping that workload", file=sys.stderr)
        if a.typical:
            workloads["typical"] = [str(p) for p in write_typical(tmp / "typical", a.typical)]
        for name, paths in workloads.items():
            pj = tmp / f"{name}.json"
            pj.write_text(json.dumps(paths))
            for jobs in a.jobs:
                ws = tmp / f"ws_{name}_{jobs}"
                out = subprocess.run(
                    [sys.executable, __file__, "--_one", str(pj), str(ws), str(jobs)],
                    check=True, capture_output=True, text=True,
                )
                r = json.loads(out.stdout.strip().splitlines()[-1])
                results["runs"][f"{name}/jobs={jobs}"] = r
                print(f"{name:8s} jobs={jobs}: {r['ingested']} files, {r['faces']} faces in "
                      f"{r['wall_s']:.2f}s -> {r['files_per_s']:.1f} files/s, "
                      f"{r['faces_per_s']:,} faces/s; {r['files_per_cpu_s']:.1f} files/CPU-s; "
                      f"peak RSS parent {r['peak_rss_parent_mb']} MB, worker "
                      f"{r['peak_rss_worker_mb']} MB; re-run {r['rerun_s']:.2f}s "
                      f"({r['rerun_skipped']} skipped)", flush=True)
    results["load_average_after"] = list(os.getloadavg())
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
