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


# ---------------------------------------------------------------------------- segmentation


# ---------------------------------------------------------------------------- evaluation
#: ``partminer eval ...``: the paper's experiments (``eval analysis``, ``eval segmentation``)
eval_app = typer.Typer(help="Run the paper's experiments (Sec. 6) on a workspace.", no_args_is_help=True)
app.add_typer(eval_app, name="eval")


# ---------------------------------------------------------------------------- demo


def main() -> None:  # console-script entry point
    app()
