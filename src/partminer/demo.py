"""``partminer demo``: the whole pipeline on built-in synthetic data.

generate a synthetic online repository (:mod:`partminer.synth`) -> ingest it into a workspace ->
suggest a tag dictionary from the raw names and apply the category's curated one (the paper's
manual step, Sec. 6 "Input Data") -> part features (App. A) -> part-based analysis (Sec. 4) ->
train the segmenter (Sec. 5) -> segment held-out shapes given as bare meshes -> score them against
the generator's ground truth -> HTML report.

Every stage is the same library call the CLI command of that stage makes, so the demo is also
the integration test of the pipeline. Stages that already ran in ``out`` are reused (each stage
is resumable), so a second ``partminer demo`` finishes in seconds; ``fresh=True`` starts over.
"""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class DemoConfig:
    """What the demo runs. The defaults finish within 10 minutes on a 2-core machine."""

    #: synthetic category (one of partminer.synth.CATEGORIES)
    category: str = "car"
    #: shapes generated (a fifth is held out from segmentation training)
    n_shapes: int = 150
    #: noise preset of the repository (clean | paper | hard)
    noise: str = "paper"
    #: random seed of every stage
    seed: int = 0
    #: EM epochs of the analysis (the paper: 30)
    analysis_epochs: int = 30
    #: classifier epochs of the segmenter
    seg_epochs: int = 20
    #: held-out shapes written as segmented GLB + PartNet JSON
    n_segment_files: int = 4
    #: held-out shapes scored against the ground truth (per mode)
    n_eval_shapes: int = 12
    #: worker processes for per-shape stages (None: all cores)
    jobs: int | None = None


def run_demo(out: str | Path = "partminer-demo", config: DemoConfig | None = None,
             fresh: bool = False, echo: Callable[[str], None] | None = None) -> dict:
    """Run the pipeline; return the summary (also written to ``out/summary.json``).

    Parameters
    ----------
    out : path
        Output folder: ``repo/`` (generated files), ``ws/`` (the workspace with every stage's
        outputs), ``segmented/`` (labeled GLB and JSON of held-out shapes), ``summary.json``.
    echo : callable(str), optional
        Receives one line per step (the CLI prints them).
    """
    from . import __version__
    from .analysis import run_analysis
    from .evaluation.protocols import ground_truth_evaluation, tag_frequency_table
    from .evaluation.segmentation import evaluate_groundtruth
    from .features.part import compute_part_features
    from .runinfo import atomic_write_json, write_run_record
    from .segmentation.pipeline import segment_file, train_workspace
    from .config import SegmentationConfig
    from .synth import generate
    from .tags import TagDictionary, apply_tags, names_by_shape
    from .ingest import ingest
    from .workspace import Workspace

    cfg = config or DemoConfig()
    say = echo or (lambda s: logger.info("%s", s))
    out = Path(out)
    if fresh and out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    t_all = time.perf_counter()

    def stage(name):
        timings[name] = time.perf_counter()

    def done(name, msg=""):
        timings[name] = time.perf_counter() - timings[name]
        say(f"  {name}: {timings[name]:.1f} s{('  ' + msg) if msg else ''}")

    # 1. a synthetic online repository --------------------------------------------------
    repo = out / "repo"
    cat_dir = repo / cfg.category
    say(f"[1/8] generating {cfg.n_shapes} synthetic {cfg.category} models (noise {cfg.noise}) in {repo}")
    stage("synth")
    models = cat_dir / "models"
    have = len(list(models.glob("*.glb"))) if models.is_dir() else 0
    if have < cfg.n_shapes:
        generate(cfg.category, cfg.n_shapes, repo, seed=cfg.seed, noise=cfg.noise, fmt="glb",
                 jobs=cfg.jobs)
    done("synth")

    # 2. ingest ------------------------------------------------------------------------
    ws_path = out / "ws"
    say(f"[2/8] ingesting the model files into the workspace {ws_path}")
    stage("ingest")
    ws = Workspace.open(ws_path) if (ws_path / "manifest.json").is_file() else Workspace.create(
        ws_path, cfg.category)
    rep = ingest([models], ws, jobs=cfg.jobs)
    done("ingest", f"{len(rep.ingested)} ingested, {len(rep.skipped)} unchanged, "
                   f"{len(rep.rejected)} rejected")

    # 3. tags --------------------------------------------------------------------------
    say("[3/8] tag dictionary: suggested from the raw names, then the curated one applied")
    stage("tags")
    nodes = ws.nodes_table()
    suggested = TagDictionary.suggest(names_by_shape(nodes), category=cfg.category, max_tags=12)
    curated = TagDictionary.from_yaml(cat_dir / "tags.yaml")
    nodes = apply_tags(ws, curated)
    n_tagged = int(nodes["tag"].notna().sum())
    done("tags", f"{n_tagged} of {len(nodes)} nodes tagged")
    top = ", ".join(list(suggested.tags)[:12])
    say(f"  suggested (most frequent first): {top}")

    # 4. part features -----------------------------------------------------------------
    say("[4/8] part features (App. A: 3-view LFD + HOG, centre of mass, diameter, voxel area, PCA frame)")
    stage("features")
    compute_part_features(ws, jobs=cfg.jobs)
    done("features")

    # 5. analysis ----------------------------------------------------------------------
    say(f"[5/8] part-based analysis: generalized EM, {cfg.analysis_epochs} epochs (Sec. 4)")
    stage("analysis")
    model = run_analysis(ws, seed=cfg.seed, epochs=cfg.analysis_epochs)
    done("analysis", f"{model.n_clusters_} clusters, {model.hierarchy_.n_labels} labels")
    say("  canonical hierarchy:")
    for line in model.hierarchy_.describe().splitlines():
        say("    " + line)

    # 6. segmentation training ---------------------------------------------------------
    say("[6/8] training the hierarchical segmenter on the analysis labels (Sec. 5)")
    stage("train-seg")
    seg = train_workspace(ws, SegmentationConfig(epochs=cfg.seg_epochs), holdout=0.2,
                          seed=cfg.seed, progress=False, jobs=cfg.jobs)
    done("train-seg", f"{seg.n_train_shapes_} training shapes, "
                      f"{len(seg.classifier_.leaves_)} leaf labels")

    # 7. segment held-out bare meshes ---------------------------------------------------
    import json

    split = json.loads((ws.path / "models" / "segmentation" / "split.json").read_text())
    seg_dir = out / "segmented"
    say(f"[7/8] segmenting {cfg.n_segment_files} held-out shapes as bare meshes -> {seg_dir}")
    stage("segment")
    shapes_tbl = ws.shapes_table().set_index("shape_id")
    written = []
    for sid in split["holdout"][: cfg.n_segment_files]:
        src = Path(shapes_tbl.loc[sid, "source"])
        res, info = segment_file(seg, src, seg_dir / f"{src.stem}.glb", "glb")
        segment_file(seg, src, seg_dir / f"{src.stem}.json", "json")
        written.append(str(seg_dir / f"{src.stem}.glb"))
        say(f"  {src.name}: {info['n_faces']} faces -> {res.graph.n_nodes} labeled parts "
            f"({res.mode} mode, {info['total_with_io_s']:.2f} s)")
    done("segment")

    # 8. evaluation --------------------------------------------------------------------
    say("[8/8] evaluation against the generator's ground truth")
    stage("evaluate")
    from .analysis import collect_part_data

    data = collect_part_data(ws)
    ana = ground_truth_evaluation(ws, data, model, synth_root=cat_dir)
    freq = tag_frequency_table(data, model)
    segres = evaluate_groundtruth(ws, cat_dir, modes=("cc", "face"), max_shapes=cfg.n_eval_shapes,
                                  segmenter=seg)
    done("evaluate")
    report_path = None
    try:
        from .viz.report import write_report

        report_path = write_report(ws, out / "report.html", segmented=seg_dir)
    except ImportError as e:  # the viz extra is optional
        say(f"  (no HTML report: {e})")

    total = time.perf_counter() - t_all
    summary = {
        "partminer_version": __version__,
        "config": asdict(cfg),
        "seconds": round(total, 1),
        "stage_seconds": {k: round(v, 1) for k, v in timings.items()},
        "n_shapes": len(ws.shape_ids()),
        "n_nodes": int(len(nodes)),
        "n_tagged_nodes": n_tagged,
        "hierarchy": model.hierarchy_.to_dict(),
        "tag_frequency": freq,
        "analysis_ground_truth": {k: ana[k] for k in ("node_accuracy", "node_purity",
                                                      "parent_recovery", "never_named_found")},
        "segmentation": {m: {"face_accuracy": v.get("face_accuracy"),
                             "level_accuracy": v.get("level_accuracy"),
                             "seconds_per_shape": v.get("seconds_per_shape"),
                             "matched": {k: v["matched"][k] for k in ("face_accuracy", "level_accuracy")}
                             if "matched" in v else None}
                         for m, v in segres.get("modes", {}).items()},
        "outputs": {"workspace": str(ws.path), "segmented": written,
                    "report": str(report_path) if report_path else None},
    }
    atomic_write_json(out / "summary.json", summary)
    write_run_record(out, "demo", asdict(cfg), cfg.seed, seconds=total)
    return summary


def format_summary(summary: dict) -> str:
    """The short text summary the CLI prints at the end of the demo."""
    lines = ["", f"partminer demo finished in {summary['seconds']:.0f} s", ""]
    g = summary["analysis_ground_truth"]
    lines.append(f"part-based analysis ({summary['n_shapes']} shapes, {summary['n_nodes']} nodes, "
                 f"{summary['n_tagged_nodes']} tagged by name):")
    lines.append(f"  node-label accuracy vs ground truth  {g['node_accuracy']:.3f} one-to-one, "
                 f"{g['node_purity']:.3f} many-to-one (purity)")
    lines.append(f"  parts with the right parent          {g['parent_recovery']:.3f}")
    lines.append(f"  never-named parts found as clusters  {g['never_named_found']:.3f}")
    lines.append("  tag frequency, % of shapes (Init -> Final):")
    for t, v in summary["tag_frequency"].items():
        lines.append(f"    {t:14s} {v['init']:5.1f} -> {v['final']:5.1f}")
    lines.append("segmentation of held-out bare meshes (per-face leaf accuracy; labels mapped by name, "
                 "and matched by majority overlap on the training shapes):")
    for m, v in summary["segmentation"].items():
        mt = (v.get("matched") or {}).get("face_accuracy")
        lines.append(f"  {m:4s} mode  {v['face_accuracy']:.3f}   ({v['seconds_per_shape']:.2f} s per shape)"
                     + (f"   matched labels {mt:.3f}" if mt is not None else ""))
    o = summary["outputs"]
    lines += ["", "outputs:", f"  workspace   {o['workspace']}"]
    if o["segmented"]:
        lines.append(f"  segmented   {Path(o['segmented'][0]).parent}  (labeled GLB + PartNet JSON)")
    if o["report"]:
        lines.append(f"  report      {o['report']}")
    return "\n".join(lines)
