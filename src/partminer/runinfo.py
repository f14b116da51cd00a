"""Atomic file writes and the run record written beside every output.

A process that dies mid-write never leaves a half-written file under the final name: every
writer here writes to a temporary file in the same folder, flushes it to disk and renames it
into place (``os.replace`` is atomic on POSIX and Windows).
"""

from __future__ import annotations

import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _json_default(o: Any):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def to_json(obj: Any, indent: int | None = 2) -> str:
    return json.dumps(obj, indent=indent, default=_json_default, sort_keys=False)


def atomic_write_json(path: str | Path, obj: Any) -> None:
    atomic_write_bytes(path, (to_json(obj) + "\n").encode())


def atomic_save_npz(path: str | Path, **arrays: np.ndarray) -> None:
    """``np.savez_compressed`` with an atomic rename."""
    import io

    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def atomic_torch_save(path: str | Path, obj: Any) -> None:
    """``torch.save`` (state dicts, tensors) with an atomic rename; load with
    ``torch.load(path, weights_only=True)``."""
    import io

    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(path, buf.getvalue())


def run_record(stage: str, config: dict | None = None, seed: int | None = None, **extra) -> dict:
    """What a run writes beside its outputs: stage, config, version, seed, environment."""
    from . import __version__

    rec = {
        "stage": stage,
        "partminer_version": __version__,
        "seed": seed,
        "config": config or {},
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    # record torch's version only where the stage used it: importing it here would cost a
    # second and hundreds of MB in stages that never touch it
    torch = sys.modules.get("torch")
    if torch is not None:
        rec["torch"] = getattr(torch, "__version__", None)
    rec.update(extra)
    return rec


def write_run_record(folder: str | Path, stage: str, config: dict | None = None,
                     seed: int | None = None, **extra) -> Path:
    """Write ``run_<stage>.json`` in ``folder`` and return its path."""
    p = Path(folder) / f"run_{stage}.json"
    atomic_write_json(p, run_record(stage, config, seed, **extra))
    return p
