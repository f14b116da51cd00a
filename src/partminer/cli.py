"""The ``partminer`` command-line interface (typer).

One library call per command; the CLI parses arguments, prints, and sets the exit status. The
library itself never prints (it logs).

Commands are grouped in sections below, one per stage of the pipeline.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Optional

import typer

from . import __version__
from .config import AnalysisConfig

#: the analysis defaults the help texts quote
_ANALYSIS = AnalysisConfig()

app = typer.Typer(
    name="partminer",
    help="Learn part hierarchies from online 3D repositories and segment new meshes (Yi et al. 2017).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool):
    if value:
        typer.echo(f"partminer {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Optional[bool] = typer.Option(
        None, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
    verbose: int = typer.Option(0, "--verbose", "-v", count=True, help="More log output (-v, -vv)."),
):
    level = logging.WARNING - 10 * min(verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")


# ---------------------------------------------------------------------------- ingest / tags
# (workspace, ingest, tags commands are registered below this line)


def _fail(err: Exception | str, code: int = 2):
    typer.echo(f"error: {err}", err=True)
    raise typer.Exit(code)


@app.command("ingest")
def ingest_cmd(
    paths: list[Path] = typer.Argument(..., help="Model files and folders (searched recursively)."),
    category: Optional[str] = typer.Option(
        None, "--category", "-c", help="Category of the shapes (required for a new workspace)."
    ),
    workspace: Path = typer.Option(..., "--workspace", "-w", help="Workspace folder (created if new)."),
    jobs: Optional[int] = typer.Option(None, "--jobs", "-j", help="Worker processes (default: all cores)."),
    scheduler: Optional[str] = typer.Option(
        None, "--scheduler", help="Dask scheduler tcp://HOST:PORT (default: $PARTMINER_SCHEDULER)."
    ),
    strict: bool = typer.Option(False, "--strict", help="Stop with an error at the first bad file."),
    as_json: bool = typer.Option(False, "--json", help="Print a machine-readable summary."),
    up_axis: str = typer.Option("auto", "--up-axis", help="Up axis of the files: auto, +y, +z, ..."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
):
    """Read model files into a workspace (skips files already stored; resumes after a kill).

    Exit status: 0 when at least one shape of PATHS is stored (read now or earlier), 1 when none
    is, or with --strict on the first bad file; 2 on a usage or workspace error.
    """
    import json as _json

    from .config import IngestConfig
    from .errors import IngestError, PartminerError
    from .ingest import ingest
    from .workspace import Workspace

    try:
        cfg = IngestConfig(up_axis=up_axis)
        if (workspace / "manifest.json").exists():
            ws = Workspace.open(workspace)
            if category and category != ws.category:
                _fail(f"{workspace}: the workspace holds category {ws.category!r}, not {category!r}")
        elif category:
            ws = Workspace.create(workspace, category)
        else:
            _fail(f"{workspace}: no workspace here yet; give --category to create one")
        report = ingest(paths, ws, jobs=jobs, scheduler=scheduler, strict=strict, config=cfg,
                        progress=not quiet)
    except IngestError as e:  # --strict
        if as_json:
            typer.echo(_json.dumps({"error": str(e), "strict": True}))
        _fail(e, 1)
    except PartminerError as e:
        _fail(e)
    d = report.to_dict()
    if as_json:
        typer.echo(_json.dumps(d, indent=2))
    else:
        typer.echo(
            f"{ws.path}: {d['ingested']} ingested, {d['skipped']} unchanged, "
            f"{len(d['rejected'])} rejected, {d['faces']} faces in {d['elapsed_s']:.1f}s "
            f"({len(ws.shape_ids())} shapes in the workspace)"
        )
        for r in d["rejected"]:
            typer.echo(f"  rejected [{r['kind']}] {r['reason']}")
        for r in d["duplicates"]:
            typer.echo(f"  same content as {r['same_as']}: {r['path']}")
    if d["ingested"] + d["skipped"] == 0:
        raise typer.Exit(1)


tags_app = typer.Typer(help="Tag dictionary: suggest one from the names, apply it.", no_args_is_help=True)
app.add_typer(tags_app, name="tags")


@tags_app.command("suggest")
def tags_suggest_cmd(
    workspace: Path = typer.Argument(..., help="Workspace folder."),
    output: Optional[Path] = typer.Option(None, "--output", "-o", help="Write the YAML here (default: print)."),
    min_shapes: int = typer.Option(2, "--min-shapes", help="Keep names found in at least N shapes."),
    min_fraction: float = typer.Option(0.0, "--min-fraction", help="... and in this fraction of shapes."),
    max_tags: int = typer.Option(100, "--max-tags", help="Keep at most this many tags."),
):
    """Suggest an editable tag dictionary from the node names of every shape.

    Counts each name token by the percentage of shapes having it (the paper's 'Init' column);
    generic names (Mesh, Cube, Group, ...) and cameras/lights are left out.
    """
    from .errors import PartminerError
    from .runinfo import write_run_record
    from .tags import TagDictionary, names_by_shape
    from .workspace import Workspace

    try:
        ws = Workspace.open(workspace)
        groups = names_by_shape(ws.nodes_table())
        d = TagDictionary.suggest(groups, category=ws.category, min_shapes=min_shapes,
                                  min_fraction=min_fraction, max_tags=max_tags)
    except PartminerError as e:
        _fail(e)
    params = {"min_shapes": min_shapes, "min_fraction": min_fraction, "max_tags": max_tags}
    if output is not None:
        d.save(output)
        write_run_record(output.parent, "tags_suggest", params, None, workspace=str(ws.path),
                         output=str(output), n_shapes=d.n_shapes, n_tags=len(d))
        typer.echo(f"{output}: {len(d)} tags suggested from {d.n_shapes} shapes; edit it, then "
                   f"`partminer tags apply {workspace} {output}`")
    else:
        write_run_record(ws.path, "tags_suggest", params, None, n_shapes=d.n_shapes, n_tags=len(d))
        typer.echo(d.to_yaml(), nl=False)


@tags_app.command("apply")
def tags_apply_cmd(
    workspace: Path = typer.Argument(..., help="Workspace folder."),
    dictionary: Path = typer.Argument(..., help="Tag dictionary YAML."),
):
    """Write the tag of every node into the workspace's nodes table."""
    from .errors import PartminerError
    from .tags import TagDictionary, apply_tags, names_by_shape
    from .workspace import Workspace

    try:
        ws = Workspace.open(workspace)
        d = TagDictionary.from_yaml(dictionary)
        nodes = apply_tags(ws, d)
    except PartminerError as e:
        _fail(e)
    n_tagged = int(nodes["tag"].notna().sum())
    freq = d.frequency(names_by_shape(nodes))
    typer.echo(f"{ws.path}: {n_tagged} of {len(nodes)} nodes tagged; % of shapes with each tag:")
    for t, f in sorted(freq.items(), key=lambda x: -x[1]):
        typer.echo(f"  {t:<20} {f:5.1f}")


# ---------------------------------------------------------------------------- synth


@app.command("synth")
def synth_cmd(
    category: Optional[str] = typer.Option(None, "--category", "-c", help="car, airplane, chair, table, sofa, "
                                           "rifle, bus, guitar, motorbike, or all."),
    n: int = typer.Option(2000, "--n", "-n", help="Shapes per category."),
    seed: int = typer.Option(0, "--seed", help="Random seed (each shape is seeded from seed, category, index)."),
    noise: str = typer.Option("paper", "--noise", help="clean | paper | hard (docs/synth.md)."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output folder (gets <category>/models, ...)."),
    fmt: str = typer.Option("glb", "--format", help="glb (node tree with names) or obj (flat groups)."),
    jobs: Optional[int] = typer.Option(None, "--jobs", "-j", help="Worker processes (default: all cores)."),
    weld: bool = typer.Option(False, "--weld", help="Weld parts together (components span parts)."),
    describe: Optional[str] = typer.Option(None, "--describe", help="Print a category's grammar, synonyms and "
                                           "noise figures, and exit."),
    measure: int = typer.Option(0, "--measure", help="With --describe: also measure tag frequencies on N shapes."),
):
    """Generate a synthetic online repository with ground truth (issue 3)."""
    from . import synth

    if describe:
        try:
            typer.echo(synth.describe(describe, measure=measure, seed=seed))
        except (KeyError, ValueError) as e:
            _fail(e)
        return
    if category is None or out is None:
        _fail("synth needs --category and --out (or --describe CATEGORY)")
    try:
        path = synth.generate(category, n, out, seed=seed, noise=noise, fmt=fmt, jobs=jobs, weld=weld)
    except (KeyError, ValueError) as e:
        _fail(e)
    typer.echo(f"wrote {n} shapes per category under {path}")


# ---------------------------------------------------------------------------- analysis


@app.command("features")
def features_cmd(
    workspace: Path = typer.Argument(..., help="Workspace folder."),
    jobs: Optional[int] = typer.Option(None, "--jobs", "-j", help="Worker processes (default: all cores)."),
    force: bool = typer.Option(False, "--force", help="Recompute shapes whose features are cached."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Dask scheduler tcp://HOST:PORT."),
    backend: str = typer.Option("auto", "--backend", help="Silhouettes: auto, embree or numpy."),
):
    """Compute the part features x (App. A) of every shape and cache them in the workspace."""
    from .config import PartFeatureConfig
    from .errors import PartminerError
    from .features.part import compute_part_features

    try:
        rep = compute_part_features(workspace, jobs=jobs, scheduler=scheduler, force=force,
                                    config=PartFeatureConfig(backend=backend))
    except (PartminerError, ValueError) as e:
        _fail(e, 1)
    dims = ", ".join(f"{k} {v}" for k, v in rep["dims"].items())
    typer.echo(f"part features: {len(rep['computed'])} shapes computed ({rep['nodes']} nodes), "
               f"{len(rep['skipped'])} cached, {len(rep['failed'])} failed; back end {rep['backend']}")
    typer.echo(f"dimensions: {dims}")
    for sid, msg in sorted(rep["failed"].items()):
        typer.echo(f"  failed {sid}: {msg}", err=True)
    if rep["failed"]:
        raise typer.Exit(1)


@app.command("analyze")
def analyze_cmd(
    workspace: Path = typer.Argument(..., help="Workspace folder (with part features computed)."),
    seed: int = typer.Option(0, "--seed", help="Random seed of the fit."),
    epochs: Optional[int] = typer.Option(None, "--epochs", help="Passes over the data (default 30)."),
    clusters: Optional[str] = typer.Option(
        None, "--clusters", help="Number of clusters D, or 'auto' (default: 2 x tags + 5, at least 16)."),
    threads: Optional[int] = typer.Option(None, "--threads", help="torch threads."),
    keep_whole: bool = typer.Option(
        False, "--keep-whole-nodes",
        help="Keep nodes that hold every face of their shape (wrappers) as parts, as the paper "
             "does; by default they are taken as the whole object."),
    fit_fragments: bool = typer.Option(
        False, "--fit-fragments",
        help="Fit the fragments of exploded parts (leaf children of a node with "
             f"{_ANALYSIS.fragment_min_children} or more children, all leaves) in the EM, as the paper does; by default they are left "
             "out and take their container's label."),
    paper_tree: bool = typer.Option(
        False, "--paper-tree",
        help="Take the canonical tree from M as the paper does; by default an edge u -> v "
             "weighs the share of v parts under a u among the shapes that have a u."),
    no_nest_split: bool = typer.Option(
        False, "--no-nest-split",
        help="Keep a label whose nodes hold nodes of the same label as one label, as the paper "
             "does; by default such a label is split into an outer label and an inner one "
             "(a seat group holding a seat surface). --paper-tree implies it."),
    no_alike_merge: bool = typer.Option(
        False, "--no-alike-merge",
        help="Keep two group labels apart even when their children carry the same labels and "
             "no shape has both; by default they are folded into one (a guitar body split "
             "over two clusters). --paper-tree implies it."),
    no_position_split: bool = typer.Option(
        False, "--no-position-split",
        help="Keep a tagged label whole even when its tags all sit in one of two places; by "
             "default the untagged place splits off as <label>_twin (taillights that look "
             "like headlights). --paper-tree implies it."),
    no_sibling_split: bool = typer.Option(
        False, "--no-sibling-split",
        help="Keep a label whole even when the two nodes of it that one parent holds are "
             "nearly always one large and one small; by default the less tagged size splits "
             "off as <label>_large or <label>_small (a guitar's headstock and neck shaft). "
             "--paper-tree implies it."),
    no_height_split: bool = typer.Option(
        False, "--no-height-split",
        help="Keep a label whole even when, of two nodes of it that one parent holds, one "
             "nearly always sits below the other; by default the lower (or upper) ones split "
             "off as <label>_lower or <label>_upper (a chair's seat frame under the seat "
             "surface). --paper-tree implies it."),
    match_any_share: bool = typer.Option(
        False, "--match-any-share",
        help="Let a tag name any cluster that holds one of its input tags, as the paper's "
             "linear assignment does (and before session 23); by default a tag does not name a "
             f"cluster whose input tags show it below {_ANALYSIS.match_min_share:g} of them "
             "(95% upper bound: a few wrong tags do not name a cluster of another part)."),
    fragments_by_count: bool = typer.Option(
        False, "--fragments-by-count",
        help=f"Take every node with {_ANALYSIS.fragment_min_children} or more children, all "
             "leaves, for an exploded part, as before session 19; by default its children must "
             f"also overlap in the voxel grid (summed area >= {_ANALYSIS.fragment_min_overlap:g} "
             "times its own), so a group of side-by-side parts (a bus "
             "body's shell, windows and doors) keeps its parts."),
    merge_any_rate: bool = typer.Option(
        False, "--merge-any-rate",
        help="Fold a cluster into a tag's label whenever most of its tagged parts carry that "
             "tag, as before session 18; by default it must also carry the tag at "
             f"{_ANALYSIS.merge_min_rate:g} times the rate of the tag's own cluster (a few wrong names do not rename a part)."),
):
    """Part-based analysis (Sec. 4): learn clusters, canonical hierarchy and a label per node.

    Prints the objective's terms after every epoch; writes WS/models/analysis/.
    """
    from .analysis import run_analysis
    from .errors import PartminerError

    def show(epoch, rec):
        typer.echo(
            f"epoch {epoch:3d}  E={rec['total']:.5g}  Ec={rec['Ec']:.4g}  Es={rec['Es']:.4g}  "
            f"Ed={rec['Ed']:.4g}  Em={rec['Em']:.4g}  H={rec['H']:.4g}  ({rec['seconds']:.1f}s)")

    try:
        if clusters not in (None, "auto"):
            try:
                clusters_v = int(clusters)
            except ValueError:
                raise typer.BadParameter(f"--clusters must be an integer or 'auto', got {clusters!r}")
        else:
            clusters_v = clusters
        cfg = AnalysisConfig() if threads is None else AnalysisConfig(n_threads=threads)
        if fit_fragments:
            cfg = cfg.replace(fragments="fit")
        if paper_tree:
            cfg = cfg.replace(hierarchy_rule="paper")
        if paper_tree or no_nest_split:
            cfg = cfg.replace(nest_share=None)
        if paper_tree or no_alike_merge:
            cfg = cfg.replace(alike_overlap=None)
        if paper_tree or no_position_split:
            cfg = cfg.replace(position_split=None)
        if paper_tree or no_sibling_split:
            cfg = cfg.replace(sibling_split=None)
        if paper_tree or no_height_split:
            cfg = cfg.replace(height_split=None)
        if merge_any_rate:
            cfg = cfg.replace(merge_min_rate=None)
        if match_any_share:
            cfg = cfg.replace(match_min_share=None)
        if fragments_by_count:
            cfg = cfg.replace(fragment_min_overlap=None)
        model = run_analysis(workspace, cfg, seed=seed, epochs=epochs, clusters=clusters_v,
                             callback=show, whole_as_root=not keep_whole)
    except PartminerError as e:
        _fail(e)
    h = model.hierarchy_
    typer.echo(f"{h.n_labels - 1} part labels ({len(model.tag_map_)} named by tags), "
               f"converged={model.converged_}; written to {Path(workspace) / 'models' / 'analysis'}")
    for line in rule_lines(model):
        typer.echo(line)


def rule_lines(model) -> list[str]:
    """What the rules after the fit did to a fitted PartAnalyzer, a line each: the folds, the
    position splits' twins, the sibling splits' and the height splits' new labels (these come
    last in the hierarchy, in that order)."""
    h = model.hierarchy_
    out = [f"folded {a} into {b} (group labels of one role)"
           for a, b in (getattr(model, "folded_labels_", None) or {}).items()]
    start = model.split_label_starts()
    ps, ss, hs = (getattr(model, f"{k}_splits_", None) for k in ("position", "sibling", "height"))
    for i, st in enumerate([] if ps is None else ps["stats"]):
        twin = h.labels[start["position"] + i]
        out.append(f"split {twin} off {h.labels[st['label']]} by position ({st['twin_nodes']} of "
                   f"{st['nodes']} nodes, {st['twin_tagged']} of {st['tagged'] + st['twin_tagged']} tags)")
    for i, st in enumerate([] if ss is None else ss["stats"]):
        new = h.labels[start["sibling"] + i]
        out.append(f"split {new} off {h.labels[st['label']]} by size ({st['split_nodes']} of "
                   f"{st['nodes']} nodes; {st['pair_rate']:.0%} of {st['pairs']} sibling pairs apart)")
    for i, st in enumerate([] if hs is None else hs["stats"]):
        new = h.labels[start["height"] + i]
        out.append(f"split {new} off {h.labels[st['label']]} by height ({st['split_nodes']} of "
                   f"{st['nodes']} nodes; {st['pair_rate']:.0%} of {st['pairs']} parents' two "
                   "children apart)")
    return out


@app.command("hierarchy")
def hierarchy_cmd(
    workspace: Path = typer.Argument(..., help="Analysed workspace."),
):
    """Print the canonical hierarchy with the number of parts carrying each label."""
    from .analysis import load_analysis
    from .errors import PartminerError

    try:
        model, labels = load_analysis(workspace)
    except PartminerError as e:
        _fail(e)
    counts = labels["label_name"].value_counts().to_dict()
    typer.echo(model.hierarchy_.describe({k: int(v) for k, v in counts.items()}))




# ---------------------------------------------------------------------------- segmentation
@app.command("train-seg")
def train_seg_cmd(
    workspace: Path = typer.Argument(..., help="Analysed workspace."),
    mode: str = typer.Option("auto", "--mode", help="cc (connected components), face, or auto (default: cross-validate lambda for both, so `segment --mode auto` can use either)."),
    holdout: float = typer.Option(0.2, "--holdout", help="Fraction of shapes held out for `eval segmentation`."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
    epochs: Optional[int] = typer.Option(None, "--epochs", help="Maximum classifier epochs (default 30)."),
    faces_per_shape: Optional[int] = typer.Option(None, "--faces-per-shape", help="Training faces per shape."),
    labels: str = typer.Option("analysis", "--labels", help="analysis (default) or groundtruth (synthetic only)."),
    synth_root: Optional[Path] = typer.Option(None, "--synth-root", help="Synthetic repository (for --labels groundtruth)."),
    features: str = typer.Option("app_b", "--features", help="app_b (App. B face features) or basic."),
    self_training: Optional[int] = typer.Option(None, "--self-training", help="Rounds of retraining on the classifier's own component labels (beyond the paper; default 1 with --labels analysis, 0 with groundtruth; see docs/segmentation.md)."),
    jobs: Optional[int] = typer.Option(None, "--jobs", "-j", help="Worker processes for the training face features (default: all cores)."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Dask scheduler tcp://HOST:PORT."),
):
    """Train the hierarchical segmenter (Sec. 5) on the analysis labels of a workspace."""
    from .config import SegmentationConfig
    from .errors import PartminerError
    from .segmentation.pipeline import train_workspace

    try:
        kw = {"mode": mode}
        if epochs is not None:
            kw["epochs"] = epochs
        if faces_per_shape is not None:
            kw["faces_per_shape"] = faces_per_shape
        if self_training is not None:
            kw["self_training_rounds"] = self_training
        elif labels != "analysis":  # clean labels: self-training only costs (docs/segmentation.md)
            kw["self_training_rounds"] = 0
        cfg = SegmentationConfig(**kw)
        seg = train_workspace(workspace, cfg, holdout=holdout, seed=seed, features=features,
                              labels=labels, synth_root=synth_root, jobs=jobs, scheduler=scheduler)
    except PartminerError as e:
        _fail(e)
    lam = ", ".join(f"{k}: {v:g}" for k, v in seg.lambda_.items())
    typer.echo(f"trained on {seg.n_train_shapes_} shapes, {len(seg.classifier_.leaves_)} leaf labels, "
               f"lambda {lam}; written to {Path(workspace) / 'models' / 'segmentation'}")
    for r in seg.self_training_:
        typer.echo(f"self-training round {r['round']}: {100 * r['changed']:.1f}% of the training faces "
                   f"took the classifier's component label ({100 * r.get('outside', float('nan')):.1f}% "
                   "one outside their old label)")


@app.command("segment")
def segment_cmd(
    inputs: list[Path] = typer.Argument(..., help="Model files (any format `partminer ingest` reads)."),
    workspace: Path = typer.Option(..., "--workspace", "-w", help="Workspace with a trained segmenter."),
    out: Path = typer.Option(..., "-o", "--out", help="Output file (one input) or folder."),
    mode: str = typer.Option("auto", "--mode", help="cc, face or auto (cc when the mesh has enough components)."),
    fmt: str = typer.Option("glb", "--format", help="glb (labeled node tree), json (PartNet-style) or npy (per-face labels)."),
):
    """Segment bare meshes into the labeled part hierarchy (scene graphs are ignored)."""
    from .errors import IngestError, PartminerError
    from .segmentation.pipeline import load_workspace_model, output_path, segment_file

    if fmt not in ("glb", "json", "npy"):
        raise typer.BadParameter(f"--format must be glb, json or npy, got {fmt!r}")
    if mode not in ("cc", "face", "auto"):
        raise typer.BadParameter(f"--mode must be cc, face or auto, got {mode!r}")
    try:
        seg = load_workspace_model(workspace)
    except PartminerError as e:
        _fail(e)
    failed = 0
    for inp in inputs:
        try:
            dst = output_path(inp, out, fmt, len(inputs) > 1)
            res, info = segment_file(seg, inp, dst, fmt, mode)
        except (IngestError, PartminerError) as e:
            typer.echo(f"error: {e}", err=True)
            failed += 1
            continue
        typer.echo(f"{inp}: {info['n_faces']} faces, {res.graph.n_nodes} parts ({res.mode} mode), "
                   f"{info['total_with_io_s']:.2f} s -> {dst}")
    if failed:
        raise typer.Exit(1)




# ---------------------------------------------------------------------------- evaluation
#: ``partminer eval ...``: the paper's experiments (``eval analysis``, ``eval segmentation``)
eval_app = typer.Typer(help="Run the paper's experiments (Sec. 6) on a workspace.", no_args_is_help=True)
app.add_typer(eval_app, name="eval")


@eval_app.command("analysis")
def eval_analysis_cmd(
    workspace: Path = typer.Argument(..., help="Workspace folder (with part features computed)."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
    epochs: Optional[int] = typer.Option(None, "--epochs", help="Epochs of every fit (default 30)."),
    as_json: bool = typer.Option(False, "--json", help="Print the results as JSON."),
):
    """Tag accuracy, NMI and tag frequency experiments (Tables tab:tagacc, tab:embedeva,
    tab:labelfrequency), plus ground-truth checks on synthetic workspaces."""

    from .errors import PartminerError
    from .evaluation.protocols import ROWS, evaluate_analysis
    from .runinfo import to_json

    try:
        res = evaluate_analysis(workspace, seed=seed, epochs=epochs)
    except PartminerError as e:
        _fail(e)
    if as_json:
        typer.echo(to_json(res))
        return
    typer.echo(f"category {res['category']}: {res['n_shapes']} shapes, {res['n_nodes']} nodes, "
               f"{res['n_tagged']} tagged")
    typer.echo(f"{'row':8s} {'tag acc':>8s} {'NMI':>8s}")
    for r in ROWS:
        ta = res.get("tag_accuracy", {}).get(r, float("nan"))
        nm = res.get("nmi", {}).get(r, float("nan"))
        typer.echo(f"{r:8s} {ta:8.3f} {nm:8.3f}")
    ta = res.get("tag_accuracy", {})
    if "ours_label" in ta:
        typer.echo(f"labeling of the collection (argmax label): ours {ta['ours_label']:.3f}, "
                   f"no_em {ta.get('no_em_label', float('nan')):.3f}; supervised reference "
                   f"(random forest on x) {ta.get('supervised_rf', float('nan')):.3f}")
    rt = ta.get("right_tags")
    if rt and rt.get("n"):
        typer.echo(f"held-out tags wrong by the ground truth: {ta['heldout_tag_noise']:.3f}; on the "
                   f"{rt['n']} rightly tagged: " + ", ".join(
                       f"{r} {rt[r]:.3f}" for r in (*ROWS, "ours_label", "supervised_rf") if r in rt))
    nm_gt = res.get("nmi", {}).get("ground_truth")
    if nm_gt:
        typer.echo("NMI against the ground-truth labels: " + ", ".join(
            f"{r} {v:.3f}" for r, v in nm_gt.items()))
    typer.echo(f"{'tag':16s} {'init %':>7s} {'final %':>7s}")
    for t, v in res.get("tag_frequency", {}).items():
        typer.echo(f"{t:16s} {v['init']:7.1f} {v['final']:7.1f}")
    gt = res.get("ground_truth")
    if gt:
        typer.echo(f"ground truth: node accuracy {gt['node_accuracy']:.3f}, right parents "
                   f"{gt['parent_recovery']:.3f}, never-named parts found {gt['never_named_found']:.3f}")


# ---------------------------------------------------------------------------- report (viz)


@app.command("report")
def report_cmd(
    workspace: Path = typer.Argument(..., help="Workspace folder."),
    output: Optional[Path] = typer.Option(None, "--output", "-o", help="HTML file (default: WS/report.html)."),
    segmented: Optional[Path] = typer.Option(
        None, "--segmented", help="Folder of segmentation results (GLB files) to render too."),
    n: int = typer.Option(6, "--n", "-n", help="Shapes to render (training shapes, segmented shapes)."),
):
    """Write a self-contained HTML report: counts, Init/Final tag frequencies, the canonical
    hierarchy, renders of training shapes by analysis label and of segmented shapes (needs the
    viz extra: pip install 'partminer[viz]')."""
    from .errors import PartminerError

    try:
        from .viz.report import ReportConfig, write_report

        path = write_report(workspace, output, segmented=segmented, config=ReportConfig(n=n))
    except ImportError as e:
        _fail(e, 1)
    except PartminerError as e:
        _fail(e)
    typer.echo(f"report written to {path} ({path.stat().st_size // 1024} KiB)")


# segmentation
@eval_app.command("segmentation")
def eval_segmentation_cmd(
    workspace: Path = typer.Argument(..., help="Workspace with a trained segmenter."),
    as_json: bool = typer.Option(False, "--json", help="Print the results as JSON."),
    synth_root: Optional[Path] = typer.Option(None, "--synth-root", help="Synthetic repository (ground truth); default: the shapes' source folders."),
    labeled: Optional[Path] = typer.Option(None, "--labeled", help="Folder of real files whose node names give the ground truth."),
    tags: Optional[Path] = typer.Option(None, "--tags", help="Tag dictionary (YAML) for --labeled."),
    curve: bool = typer.Option(False, "--curve", help="Also run the supervised comparison (Fig. fig:segeva)."),
    max_shapes: Optional[int] = typer.Option(None, "--max-shapes", help="Score at most this many held-out shapes."),
    mode: Optional[str] = typer.Option(None, "--mode", help="Only this mode (cc or face)."),
    exclude: Optional[list[str]] = typer.Option(None, "--exclude", help="With --labeled: skip files whose name starts with this (repeatable)."),
):
    """Segmentation accuracy: per-face leaf and per-level accuracy and mIoU on held-out synthetic
    shapes (CC and face mode), the supervised curve, or real labeled files (--labeled)."""
    from .errors import PartminerError
    from .evaluation import segmentation as es
    from .runinfo import to_json
    from .segmentation.pipeline import load_workspace_model

    try:
        seg = load_workspace_model(workspace)
        if labeled is not None:
            from .tags import TagDictionary

            if tags is None:
                raise typer.BadParameter("--labeled needs --tags tags.yaml")
            res = es.evaluate_labeled(seg, labeled, TagDictionary.from_yaml(tags), mode=mode,
                                      exclude=tuple(exclude or ()))
            flat = {"face_accuracy": res.get("face_accuracy"), "level_accuracy": [res.get("face_accuracy")],
                    "level_miou": [res.get("miou")], "seconds_per_shape": res.get("seconds_per_shape"), **res}
        else:
            root = synth_root or _synth_root_of(workspace)
            modes = (mode,) if mode else ("cc", "face")
            res = es.evaluate_groundtruth(workspace, root, modes=modes, max_shapes=max_shapes, segmenter=seg)
            first = res["modes"].get("cc") or next(iter(res["modes"].values()), {})
            flat = {"face_accuracy": first.get("face_accuracy"), "level_accuracy": first.get("level_accuracy"),
                    "level_miou": first.get("level_miou"), "seconds_per_shape": first.get("seconds_per_shape"),
                    **res}
            if curve:
                flat["supervised_curve"] = es.supervised_curve(workspace, root, segmenter=seg)
    except PartminerError as e:
        _fail(e)
    if as_json:
        typer.echo(to_json(flat))
        return
    if labeled is not None:
        typer.echo(f"{res['n_files']} labeled files: face accuracy {res.get('face_accuracy', float('nan')):.3f}, "
                   f"mIoU {res.get('miou', float('nan')):.3f}")
        for f in res["files"]:
            typer.echo(f"  {f['file']:40s} {f['accuracy']:.3f} ({f['faces']} faces)")
        return
    typer.echo(f"{res['n_shapes']} held-out shapes")
    for m, sc in res["modes"].items():
        typer.echo(f"  {m:4s} mode: leaf accuracy {sc['face_accuracy']:.3f}; per level "
                   + " ".join(f"{a:.3f}" for a in sc["level_accuracy"]) + "; mIoU "
                   + " ".join(f"{a:.3f}" for a in sc["level_miou"]) + f"; {sc['seconds_per_shape']:.2f} s/shape")
        if "matched" in sc:
            mt = sc["matched"]
            typer.echo(f"        matched labels (majority on training shapes): leaf accuracy {mt['face_accuracy']:.3f}; "
                       "per level " + " ".join(f"{a:.3f}" for a in mt["level_accuracy"]) + "; mIoU "
                       + " ".join(f"{a:.3f}" for a in mt["level_miou"]))
            worst = sorted(mt.get("per_part", {}).items(), key=lambda kv: -kv[1]["lost"])[:3]
            if worst and worst[0][1]["lost"] > 0:
                typer.echo("        most faces lost: " + ", ".join(
                    f"{k} {v['lost']:.3f} (accuracy {v['accuracy']:.2f}, taken for {v['taken_for']})"
                    for k, v in worst if v["lost"] > 0))
    if "own_labels" in res:
        typer.echo(f"  the held-out shapes' own training labels, matched: leaf accuracy "
                   f"{res['own_labels']['face_accuracy']:.3f}")
    if curve:
        c = flat["supervised_curve"]
        typer.echo("  supervised: " + ", ".join(f"N={k}: {v:.3f}" for k, v in c["supervised"].items())
                   + f"; ours direct {c['ours_direct']:.3f}"
                   + (f"; ours matched {c['ours_matched']:.3f}" if "ours_matched" in c else "")
                   + f"; ours 5-shot {c['ours_5shot']:.3f}")


def _synth_root_of(workspace: Path) -> Path:
    """The synthetic repository a workspace was ingested from (models/<file> -> ../..)."""
    from .workspace import Workspace

    ws = Workspace.open(workspace)
    ids = ws.shape_ids()
    if not ids:
        return Path(workspace)
    src = ws.record(ids[0]).get("source")
    return Path(src).resolve().parent.parent if src else Path(workspace)


# ---------------------------------------------------------------------------- demo
@app.command("demo")
def demo_cmd(
    out: Path = typer.Option(Path("partminer-demo"), "--out", "-o", help="Output folder."),
    category: str = typer.Option("car", "--category", help="Synthetic category."),
    n: int = typer.Option(150, "--n", help="Synthetic shapes to generate."),
    seed: int = typer.Option(0, "--seed", help="Random seed of every stage."),
    jobs: Optional[int] = typer.Option(None, "--jobs", "-j", help="Worker processes (default: all cores)."),
    fresh: bool = typer.Option(False, "--fresh", help="Delete OUT first instead of reusing finished stages."),
):
    """Run the whole pipeline on built-in synthetic data: generate, ingest, tags, part features,
    analysis, segmentation training, segmentation of held-out bare meshes, evaluation, report."""
    from .demo import DemoConfig, format_summary, run_demo
    from .errors import PartminerError

    try:
        summary = run_demo(out, DemoConfig(category=category, n_shapes=n, seed=seed, jobs=jobs),
                           fresh=fresh, echo=typer.echo)
    except PartminerError as e:
        _fail(e)
    typer.echo(format_summary(summary))




def main() -> None:  # console-script entry point
    app()
