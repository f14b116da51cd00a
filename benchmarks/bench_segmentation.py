"""Segmentation benchmark (issue 5): quality on synthetic cars, the supervised curve, Kenney cars,
speed. Writes ``benchmarks/results/segmentation.json``.

    python benchmarks/bench_segmentation.py [--n 150] [--work /tmp/pm_bench_seg] [--skip-kenney]

Sections
--------
quality      synthetic ``car`` repository (noise ``paper``), ingested; segmenter trained on the
             training split with per-node labels from ``--labels`` (``groundtruth``: the
             sidecar node labels, -1 where a node mixes parts, i.e. the artists' granularity
             and grouping noise kept; ``analysis``: the output of ``partminer analyze`` when the
             workspace has it); per-face leaf accuracy, per-level accuracy and mIoU on the
             held-out shapes in CC and face mode.
curve        Fig. fig:segeva: supervised classifier on N = 5..100 fully labeled shapes vs ours
             (direct mapping) vs ours + 5-shot SVM (CC-averaged unary, no MRF).
kenney       the model trained on synthetic cars plus the Quaternius cars (labeled through
             their node names and the tag dictionary), scored on the Kenney Car Kit GLBs.
speed        one core: read + features + classify + MRF + grouping of a 10k-face,
             500-component GLB; time against 1k / 10k / 100k faces; training time per shape and
             per face-epoch, extrapolated to 2000 shapes.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

HERE = Path(__file__).resolve().parent


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def prepare(work: Path, n: int, seed: int):
    from partminer.synth import generate
    from partminer.workspace import Workspace, ingest

    synth = work / "synth"
    if not (synth / "car" / "models").is_dir() or len(list((synth / "car" / "models").glob("*.glb"))) < n:
        generate("car", n, synth, seed=seed, noise="paper", jobs=2, progress=False)
    wsp = work / "ws_car"
    if not (wsp / "workspace.json").exists() and not wsp.exists():
        ws = Workspace.create(wsp, "car")
        ingest([synth / "car" / "models"], ws, jobs=2)
    return Workspace.open(wsp), synth


def grid_mesh(n_components: int, faces_per_cc: int = 20, seed: int = 0):
    """``n_components`` small folded strips (``faces_per_cc`` triangles each) in a unit box."""
    from partminer.scene import Mesh, SceneGraph, Shape

    rng = np.random.default_rng(seed)
    q = faces_per_cc // 2  # quads per strip
    xs = np.linspace(0, 1, q + 1)
    base = np.stack([np.r_[xs, xs], np.r_[np.zeros(q + 1), np.ones(q + 1)], np.r_[np.sin(xs * 3), np.sin(xs * 3)] * 0.2], 1)
    i = np.arange(q)
    tri = np.concatenate([np.stack([i, i + 1, i + q + 1], 1), np.stack([i + 1, i + q + 2, i + q + 1], 1)])
    vs, fs = [], []
    for c in range(n_components):  # setup only, not timed
        R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        vs.append(base @ R.T * 0.05 + rng.random(3))
        fs.append(tri + c * len(base))
    mesh = Mesh(np.concatenate(vs), np.concatenate(fs))
    return Shape("grid", "car", mesh, SceneGraph.flat(mesh.n_faces))


def bench_speed(seg, work: Path, res: dict):
    import torch

    from partminer.config import SegmentationConfig
    from partminer.io import write_glb
    from partminer.segmentation.pipeline import read_bare

    torch.set_num_threads(1)
    # a model saved under an older default keeps its cc_samples; time the current default
    seg.config = seg._cfg.replace(cc_samples=SegmentationConfig().cc_samples)
    out = {"threads": 1, "cc_samples": seg.config.cc_samples, "by_faces": {}}
    for n_cc in (50, 500, 5000):
        shape = grid_mesh(n_cc)
        p = work / f"speed_{n_cc}.glb"
        write_glb(shape, p)
        times, cpu = [], []
        for rep in range(3):
            t0, c0 = time.perf_counter(), time.process_time()
            s = read_bare(p)
            r = seg.predict(s, mode="cc")
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        info = {k: round(v, 4) if isinstance(v, float) else v for k, v in r.info.items()}
        out["by_faces"][str(shape.mesh.n_faces)] = {
            "components": n_cc, "wall_seconds_median": float(np.median(times)), "wall_seconds": times,
            "cpu_seconds_median": float(np.median(cpu)), "cpu_seconds": cpu, "breakdown_last_wall": info,
            "load_average": os.getloadavg()}
        log(f"speed {shape.mesh.n_faces} faces / {n_cc} cc: wall {np.median(times):.3f} s, "
            f"cpu {np.median(cpu):.3f} s ({info})")
    # face mode on the 10k mesh too
    p = work / "speed_500.glb"
    t0 = time.perf_counter()
    r = seg.predict(read_bare(p), mode="face")
    out["face_mode_10k_seconds"] = time.perf_counter() - t0
    res["speed"] = out


def real_car_training(hier, dictionary, files):
    """(Shape, node_labels) for real files: node tag -> hierarchy label by name."""
    from partminer.io import read

    out = []
    for f in files:
        try:
            s = read(f)
        except Exception as e:
            log(f"skip {f}: {e}")
            continue
        lab = np.array([hier.labels.index(t) if (t := dictionary.tag_of(n)) in hier.labels else -1
                        for n in s.graph.name], dtype=np.int64)
        lab[0] = 0
        if (lab > 0).any():
            out.append((s, lab))
    return out


def bench_kenney(ws, synth, cfg, seed, res, work):
    from partminer.evaluation.segmentation import evaluate_labeled
    from partminer.segmentation.pipeline import train_workspace
    from partminer.tags import TagDictionary

    real = Path(os.environ.get("PARTMINER_REAL_DATA", HERE.parent.parent / "shared" / "data" / "real"))
    kenney = real / "kenney-car-kit" / "Models"
    if not kenney.is_dir():
        res["kenney"] = {"skipped": f"{kenney} not found"}
        return
    text = (synth / "car" / "tags.yaml").read_text()
    d = TagDictionary.from_yaml(text)
    # Kenney names its body "body"; the synthetic car dictionary has no body tag (the paper's
    # car dictionary neither); add one so that body faces are scored too
    extra = "  body:\n    synonyms: [body, carbody, chassis]\n"
    text2 = text.replace("tags:\n", "tags:\n" + extra, 1)
    d = TagDictionary.from_yaml(text2)
    (work / "kenney_tags.yaml").write_text(text2)
    qcars = sorted(p for p in (real / "quaternius").rglob("*.fbx") if "Car" in str(p.parent.parent.name) or "car" in p.stem.lower())
    from partminer.synth import ground_truth

    hier = ground_truth(ws.load_shape(ws.shape_ids()[0]), synth).hierarchy
    extra_shapes = real_car_training(hier, d, qcars)
    log(f"kenney: {len(extra_shapes)} quaternius cars as extra training shapes")
    t0 = time.perf_counter()
    seg = train_workspace(ws, cfg, holdout=0.2, seed=seed, labels="groundtruth", synth_root=synth,
                          extra_shapes=extra_shapes, progress=False)
    glbs = kenney / "GLB format"
    r = evaluate_labeled(seg, glbs if glbs.is_dir() else kenney, d, mode="cc", extensions=(".glb",),
                         exclude=("debris-", "wheel-", "cone", "box"))
    # the vehicles only: files with at least two tags scored (loose wheels, debris, props left out)
    res["kenney"] = {"train_seconds": time.perf_counter() - t0, "n_quaternius": len(extra_shapes),
                     "tags_yaml": str(work / "kenney_tags.yaml"), **r}
    log(f"kenney: accuracy {r.get('face_accuracy')}, mIoU {r.get('miou')}, {r['n_files']} files")


def _train_and_score(ws, synth, cfg, a, res):
    from partminer.evaluation.segmentation import evaluate_groundtruth
    from partminer.segmentation.pipeline import train_workspace

    t0 = time.perf_counter()
    seg = train_workspace(ws, cfg, holdout=0.2, seed=a.seed, labels=a.labels, synth_root=synth, progress=False)
    tt = time.perf_counter() - t0
    n_train = seg.n_train_shapes_ + round(cfg.val_fraction * 0)  # shapes used by the classifier
    n_faces_trained = seg.classifier_.n_train_faces_
    epochs_run = len(seg.classifier_.history_)
    per_shape_feat = seg.timing_["features_s"] / max(len(json.loads((ws.path / "models" / "segmentation" / "split.json").read_text())["train"]), 1)
    per_face_epoch = seg.timing_["classifier_s"] / max(n_faces_trained * epochs_run, 1)
    est_2000 = 2000 * per_shape_feat + 2000 * 0.85 * a.faces_per_shape * cfg.epochs * per_face_epoch
    res["training"] = {"labels": a.labels, "seconds": tt, "timing": seg.timing_, "lambda": seg.lambda_, "cv": seg.cv_,
                       "n_train_shapes": n_train, "n_train_faces": n_faces_trained, "epochs_run": epochs_run,
                       "feature_seconds_per_shape": per_shape_feat, "classifier_seconds_per_face_epoch": per_face_epoch,
                       "extrapolated_2000_shapes_seconds_all_epochs": est_2000}
    log(f"trained in {tt:.1f} s: {seg.timing_}; lambda {seg.lambda_}; 2000-shape estimate {est_2000 / 60:.1f} min")
    _dump(a.out, res)
    t0 = time.perf_counter()
    q = evaluate_groundtruth(ws, synth, max_shapes=a.max_test, segmenter=seg)
    res["quality"] = {**q, "seconds": time.perf_counter() - t0}
    for m, sc in q["modes"].items():
        log(f"{m}: leaf acc {sc['face_accuracy']:.3f} levels {sc['level_accuracy']} mIoU {sc['level_miou']}")
    _dump(a.out, res)
    return seg


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=150)
    ap.add_argument("--work", type=Path, default=Path("/tmp/pm_bench_seg"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--labels", default="groundtruth")
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--faces-per-shape", type=int, default=500)
    ap.add_argument("--max-test", type=int, default=15)
    ap.add_argument("--skip-kenney", action="store_true")
    ap.add_argument("--skip-curve", action="store_true")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "segmentation.json")
    ap.add_argument("--reuse", action="store_true",
                    help="Keep training/quality from --out and the model in the workspace; run the rest.")
    ap.add_argument("--speed-only", type=Path, default=None,
                    help="Only the speed section, with the model in this folder; merged into --out.")
    a = ap.parse_args()
    if a.speed_only is not None:
        from partminer.segmentation.segmenter import HierarchicalSegmenter

        res = json.loads(a.out.read_text()) if a.out.is_file() else {}
        a.work.mkdir(parents=True, exist_ok=True)
        bench_speed(HierarchicalSegmenter.load(a.speed_only), a.work, res)
        _dump(a.out, res)
        return

    import torch

    from partminer import __version__
    from partminer.config import SegmentationConfig
    from partminer.evaluation.segmentation import supervised_curve

    torch.set_num_threads(1)
    a.work.mkdir(parents=True, exist_ok=True)
    res = {"partminer_version": __version__, "args": {k: str(v) for k, v in vars(a).items()},
           "machine": {"cpus": os.cpu_count(), "load_at_start": os.getloadavg()}}
    t0 = time.perf_counter()
    ws, synth = prepare(a.work, a.n, a.seed)
    res["data"] = {"category": "car", "noise": "paper", "n_shapes": len(ws.shape_ids()),
                   "prepare_seconds": time.perf_counter() - t0}
    cfg = SegmentationConfig(mode="auto", epochs=a.epochs, faces_per_shape=a.faces_per_shape, batch_size=512)
    if a.reuse and a.out.is_file():
        from partminer.segmentation.pipeline import load_workspace_model

        prev = json.loads(a.out.read_text())
        res.update({k: prev[k] for k in ("training", "quality") if k in prev})
        res["reused"] = "training and quality from the previous run of this script"
        seg = load_workspace_model(ws)
    else:
        seg = _train_and_score(ws, synth, cfg, a, res)
    bench_speed(seg, a.work, res)
    _dump(a.out, res)
    if not a.skip_curve:
        t0 = time.perf_counter()
        c = supervised_curve(ws, synth, max_test=a.max_test, seed=a.seed, segmenter=seg,
                             config=cfg.replace(mode="cc", mrf_lambda=1.0))
        res["curve"] = {**c, "seconds": time.perf_counter() - t0}
        log(f"curve: {c}")
        _dump(a.out, res)
    if not a.skip_kenney:
        bench_kenney(ws, synth, cfg.replace(mode="cc"), a.seed, res, a.work)
        _dump(a.out, res)
    log(f"wrote {a.out}")


def _dump(path: Path, res: dict):
    from partminer.runinfo import atomic_write_json

    atomic_write_json(path, res)


if __name__ == "__main__":
    main()
