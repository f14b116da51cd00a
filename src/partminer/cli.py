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


# ---------------------------------------------------------------------------- synth


# ---------------------------------------------------------------------------- analysis


def _analysis_error(err: Exception):
    typer.echo(f"error: {err}", err=True)
    raise typer.Exit(2)


@app.command("analyze")
def analyze_cmd(
    workspace: Path = typer.Argument(..., help="Workspace folder (with part features computed)."),
    seed: int = typer.Option(0, "--seed", help="Random seed of the fit."),
    epochs: Optional[int] = typer.Option(None, "--epochs", help="Passes over the data (default 30)."),
    clusters: Optional[str] = typer.Option(
        None, "--clusters", help="Number of clusters D, or 'auto' (default: 2 x tags + 5)."),
    threads: Optional[int] = typer.Option(None, "--threads", help="torch threads."),
):
    """Part-based analysis (Sec. 4): learn clusters, canonical hierarchy and a label per node.

    Prints the objective's terms after every epoch; writes WS/models/analysis/.
    """
    from .analysis import run_analysis
    from .config import AnalysisConfig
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
        cfg = AnalysisConfig(n_threads=threads)
        model = run_analysis(workspace, cfg, seed=seed, epochs=epochs, clusters=clusters_v,
                             callback=show)
    except PartminerError as e:
        _analysis_error(e)
    h = model.hierarchy_
    typer.echo(f"{h.n_labels - 1} part labels ({len(model.tag_map_)} named by tags), "
               f"converged={model.converged_}; written to {Path(workspace) / 'models' / 'analysis'}")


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
        _analysis_error(e)
    counts = labels["label_name"].value_counts().to_dict()
    typer.echo(model.hierarchy_.describe({k: int(v) for k, v in counts.items()}))




# ---------------------------------------------------------------------------- segmentation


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
    import json as _json

    from .errors import PartminerError
    from .evaluation.protocols import ROWS, evaluate_analysis
    from .runinfo import to_json

    try:
        res = evaluate_analysis(workspace, seed=seed, epochs=epochs)
    except PartminerError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2)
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
    typer.echo(f"{'tag':16s} {'init %':>7s} {'final %':>7s}")
    for t, v in res.get("tag_frequency", {}).items():
        typer.echo(f"{t:16s} {v['init']:7.1f} {v['final']:7.1f}")
    gt = res.get("ground_truth")
    if gt:
        typer.echo(f"ground truth: node accuracy {gt['node_accuracy']:.3f}, right parents "
                   f"{gt['parent_recovery']:.3f}, never-named parts found {gt['never_named_found']:.3f}")


# ---------------------------------------------------------------------------- demo


def main() -> None:  # console-script entry point
    app()
