"""Benchmark of the part-based analysis: the paper's experiments (Sec. 6) on synthetic
repositories (noise ``paper``) for the nine categories and on the real vehicles, plus the
speed / peak-memory check of one fit on many shapes.

Writes ``benchmarks/results/analysis.json`` (merged with what is already there, one entry per
category, so categories can be run one at a time)::

    python benchmarks/bench_analysis.py --n 300                       # all nine categories
    python benchmarks/bench_analysis.py --categories car chair --n 200
    python benchmarks/bench_analysis.py --real ../shared/data/real    # real vehicles only
    python benchmarks/bench_analysis.py --speed 2000 --categories car # 2000-shape fit: time, RSS
    python benchmarks/bench_analysis.py --merge a.json b.json        # runs split over processes

Every entry records the command's arguments, the seed, timings and peak RSS.
"""

from __future__ import annotations

import argparse
import json
import logging
import resource
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "analysis.json"


def _write(path: Path, results: dict) -> None:
    """``results`` to ``path`` atomically (a killed run leaves the last whole file)."""
    from partminer.runinfo import atomic_write_json

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, json.loads(json.dumps(results, default=float)))


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def prepare_synthetic(category: str, n: int, work: Path, seed: int, jobs: int | None):
    """Generate, ingest, tag and featurise ``n`` synthetic shapes; return (workspace, synth root)."""
    from partminer.features.part import compute_part_features
    from partminer.synth import generate
    from partminer.tags import TagDictionary, apply_tags
    from partminer.workspace import Workspace, ingest

    t = {}
    t0 = time.perf_counter()
    root = generate(category, n, work / "synth", seed=seed, noise="paper", jobs=jobs, progress=False)
    t["generate_s"] = time.perf_counter() - t0
    wsp = work / "ws" / category
    t0 = time.perf_counter()
    ingest([root / "models"], wsp, jobs=jobs, category=category, progress=False)
    ws = Workspace.open(wsp)
    t["ingest_s"] = time.perf_counter() - t0
    apply_tags(ws, TagDictionary.from_yaml(root / "tags.yaml"))
    t0 = time.perf_counter()
    compute_part_features(ws, jobs=jobs, progress=False)
    t["features_s"] = time.perf_counter() - t0
    return ws, root, t


def prepare_real(real: Path, work: Path, jobs: int | None):
    """The real vehicles (Kenney car kit + Quaternius cars/buses) tagged with the car dictionary."""
    from importlib import resources

    from partminer.features.part import compute_part_features
    from partminer.tags import TagDictionary, apply_tags
    from partminer.workspace import Workspace, ingest

    paths = [real / "kenney-car-kit"]
    q = real / "quaternius"
    if q.is_dir():
        paths += [p for p in q.rglob("*") if p.is_file() and p.suffix.lower() == ".fbx"
                  and any(w in p.as_posix().lower() for w in ("car", "bus", "taxi", "ambulance", "suv", "truck", "police"))]
    wsp = work / "ws" / "real_vehicles"
    ingest(paths, wsp, jobs=jobs, category="car", progress=False)
    ws = Workspace.open(wsp)
    text = (resources.files("partminer") / "data" / "tags" / "car.yaml").read_text()
    apply_tags(ws, TagDictionary.from_yaml(text))
    compute_part_features(ws, jobs=jobs, progress=False)
    return ws


PAPER_ROWS = ("chance", "lfd", "x", "no_ec", "no_em", "ours")


def _row_means(results: dict, cats, path, rows, drop_missing: bool = False) -> dict:
    """Mean over ``cats`` of ``results[cat][path...][row]`` for every row (missing and NaN
    values skipped); a row with no value is None, or left out with ``drop_missing``."""
    import numpy as np

    out = {}
    for row in rows:
        v = []
        for c in cats:
            d = results[c]
            for key in path:
                d = (d or {}).get(key)
            x = (d or {}).get(row)
            if x is not None and x == x:
                v.append(x)
        if v or not drop_missing:
            out[row] = float(np.mean(v)) if v else None
    return out


def summarise(results: dict) -> dict:
    """Means over the synthetic categories, and the paper's row-ordering check."""
    import numpy as np

    cats = [c for c, r in results.items() if not c.startswith("_") and "tag_accuracy" in r
            and c != "real_vehicles"]
    out = {}
    for key in ("tag_accuracy", "nmi"):
        extra = ("ours_label", "no_em_label", "supervised_rf") if key == "tag_accuracy" else ()
        r = out[key] = _row_means(results, cats, (key,), PAPER_ROWS + extra)
        if all(r.get(k) is not None for k in ("ours", "no_em", "no_ec", "x", "lfd")):
            out[key + "_paper_order"] = bool(r["ours"] >= r["no_em"] >= r["no_ec"] >= max(r["x"], r["lfd"]))
    # beyond the paper (synthetic ground truth): the rows on the held-out parts whose tag is
    # right, the share of wrong held-out tags, and NMI against the ground-truth labels
    right = _row_means(results, cats, ("tag_accuracy", "right_tags"),
                       PAPER_ROWS + ("ours_label", "no_em_label", "supervised_rf"), drop_missing=True)
    if right:
        out["tag_accuracy_right_tags"] = right
        noise = [results[c]["tag_accuracy"].get("heldout_tag_noise") for c in cats]
        noise = [x for x in noise if x is not None]
        out["heldout_tag_noise"] = float(np.mean(noise)) if noise else None
    nmi_gt = _row_means(results, cats, ("nmi", "ground_truth"), PAPER_ROWS, drop_missing=True)
    if nmi_gt:
        out["nmi_ground_truth"] = nmi_gt
    pr = [results[c]["ground_truth"]["parent_recovery"] for c in cats if "ground_truth" in results[c]]
    na = [results[c]["ground_truth"]["node_accuracy"] for c in cats if "ground_truth" in results[c]]
    nn = [results[c]["ground_truth"]["never_named_found"] for c in cats if "ground_truth" in results[c]]
    out["parent_recovery"] = float(np.mean(pr)) if pr else None
    orc = {}
    for c in cats:
        for w, v in results[c].get("ground_truth", {}).get("parent_recovery_oracle", {}).items():
            orc.setdefault(w, []).append(v)
    out["parent_recovery_oracle"] = {w: float(np.mean(v)) for w, v in orc.items()}
    out["node_accuracy"] = float(np.mean(na)) if na else None
    out["never_named_found"] = float(np.nanmean(nn)) if nn else None
    out["categories"] = cats
    return out


def main(argv=None) -> int:
    from partminer.config import AnalysisConfig
    from partminer.evaluation.protocols import evaluate_analysis
    from partminer.synth import CATEGORIES

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--categories", nargs="*", default=None, help="default: all nine")
    ap.add_argument("--n", type=int, default=300, help="synthetic shapes per category")
    ap.add_argument("--n-per", nargs="*", default=[], metavar="CATEGORY=N",
                    help="per-category shape counts overriding --n (e.g. airplane=1000)")
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--work", type=Path, default=Path("/tmp/partminer_bench_analysis"))
    ap.add_argument("--real", type=Path, default=None, help="../shared/data/real: run the real vehicles")
    ap.add_argument("--speed", type=int, default=0, help="time one fit on this many shapes instead")
    ap.add_argument("--prepare-only", action="store_true",
                    help="with --speed: generate, ingest and featurise only (a later --speed run reuses it)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads of the --speed fit")
    ap.add_argument("--out", type=Path, default=RESULTS)
    ap.add_argument("--merge", type=Path, nargs="*", default=None,
                    help="merge these result files (runs split over processes) into --out")
    ap.add_argument("--config", default="{}", help="JSON overrides of AnalysisConfig, e.g. '{\"merge_tagged\": true}'")
    ap.add_argument("--experiments", nargs="+", default=["tag_accuracy", "nmi", "tag_frequency"],
                    help="subset of tag_accuracy nmi tag_frequency (the ground-truth checks run with any)")
    ap.add_argument("--reuse", action="store_true",
                    help="use WORK/ws/CATEGORY and WORK/synth/CATEGORY from an earlier run as they are")
    ap.add_argument("-v", action="store_true")
    a = ap.parse_args(argv)
    if a.merge:
        results = json.loads(a.out.read_text()) if a.out.is_file() else {}
        for f in a.merge:
            results.update({k: v for k, v in json.loads(f.read_text()).items() if k != "_summary"})
        results["_summary"] = summarise(results)
        _write(a.out, results)
        print(json.dumps(results["_summary"], indent=2))
        return 0
    logging.basicConfig(level=logging.INFO if a.v else logging.WARNING,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    results = json.loads(a.out.read_text()) if a.out.is_file() else {}
    cfg = AnalysisConfig(n_epochs=a.epochs).replace(**json.loads(a.config))
    cats = a.categories if a.categories is not None else (list(CATEGORIES) if a.real is None else [])

    if a.speed:
        import warnings

        from partminer.analysis import collect_part_data
        from partminer.analysis.em import PartAnalyzer

        cat = cats[0] if cats else "car"
        work = a.work / f"speed{a.speed}"
        done = work / "prepared.json"
        if done.is_file():  # prepared by an earlier --prepare-only run
            from partminer.workspace import Workspace

            prep = json.loads(done.read_text())
            ws, t = Workspace.open(prep["workspace"]), prep["timings"]
        else:
            ws, root, t = prepare_synthetic(cat, a.speed, work, a.seed, a.jobs)
            done.write_text(json.dumps({"workspace": str(ws.path), "timings": t}))
        if a.prepare_only:
            print(json.dumps(t, indent=2))
            return 0
        data = collect_part_data(ws)
        cfg = cfg.replace(n_threads=a.threads)
        rss0 = _rss_mb()
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = PartAnalyzer(**cfg.to_dict(), random_state=a.seed).fit(
                data.features, data.shape_index, data.parent, data.tags, data.tag_names)
        fit_s = time.perf_counter() - t0
        results["_speed"] = {"category": cat, "n_shapes": len(data.shape_ids), "n_nodes": len(data),
                             "epochs": a.epochs, "threads": a.threads, "fit_s": fit_s,
                             "epoch_s": [round(h["seconds"], 2) for h in m.history_], "peak_rss_mb": _rss_mb(),
                             "rss_before_fit_mb": rss0, "converged": bool(m.converged_),
                             "features_shapes_per_s": a.speed / t["features_s"], **t,
                             "command": " ".join(sys.argv)}
        print(json.dumps(results["_speed"], indent=2))
    else:
        n_per = {k: int(v) for k, v in (x.split("=", 1) for x in a.n_per)}
        for cat in cats:
            t0 = time.perf_counter()
            n_cat = n_per.get(cat, a.n)
            if a.reuse and (a.work / "ws" / cat).is_dir():
                from partminer.workspace import Workspace

                ws, root, t = Workspace.open(a.work / "ws" / cat), a.work / "synth" / cat, {}
            else:
                ws, root, t = prepare_synthetic(cat, n_cat, a.work, a.seed, a.jobs)
            res = evaluate_analysis(ws, cfg, seed=a.seed, synth_root=root, experiments=tuple(a.experiments))
            res.update(t, total_s=time.perf_counter() - t0, peak_rss_mb=_rss_mb(), n_requested=n_cat,
                       epochs=a.epochs, seed=a.seed, command=" ".join(sys.argv))
            results[cat] = res
            res["config"] = cfg.to_dict()
            print(cat, json.dumps({k: res.get(k) for k in ("tag_accuracy", "nmi")}), flush=True)
            if "ground_truth" in res:
                g = res["ground_truth"]
                print(f"  node acc {g['node_accuracy']:.3f} parents {g['parent_recovery']:.3f} "
                      f"never-named found {g['never_named_found']}", flush=True)
            results["_summary"] = summarise(results)
            _write(a.out, results)
        if a.real is not None:
            t0 = time.perf_counter()
            ws = prepare_real(a.real, a.work, a.jobs)
            res = evaluate_analysis(ws, cfg, seed=a.seed, ground_truth=False)
            res.update(total_s=time.perf_counter() - t0, peak_rss_mb=_rss_mb(), epochs=a.epochs,
                       seed=a.seed, command=" ".join(sys.argv))
            results["real_vehicles"] = res
            print("real_vehicles", json.dumps({k: res.get(k) for k in ("tag_accuracy", "nmi", "tag_frequency")}))
    results["_summary"] = summarise(results)
    _write(a.out, results)
    print(json.dumps(results["_summary"], indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
