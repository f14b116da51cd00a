"""Resumable ingest of model files into a :class:`~partminer.workspace.Workspace`.

Per shape, :func:`ingest` writes first the arrays (``arrays/mesh/<id>.npz``), then the record,
each atomically (temporary file + rename), so a kill at any moment leaves each shape either
fully stored or absent. The derived tables are checkpointed every few seconds and at the end; a
re-run skips every file whose content hash is already stored with the same ingest config. One
ingest at a time holds ``WS/.lock``. See the ``workspace`` module for the layout.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io as _io
import json
import logging
import os
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .config import IngestConfig
from .errors import IngestError, PartminerError, WorkspaceError
from .runinfo import atomic_write_json, to_json
from .workspace import _MANIFEST, FORMAT_VERSION, Workspace

log = logging.getLogger(__name__)

#: seconds between checkpoints of the derived tables during an ingest
CHECKPOINT_SECONDS = 10.0

def file_sha1(path: str | Path, chunk: int = 1 << 20) -> str:
    """Hex SHA-1 of a file's bytes (the shape id is its first 16 digits)."""
    h = hashlib.sha1()
    with open(path, "rb") as fh:
        while True:
            b = fh.read(chunk)
            if not b:
                break
            h.update(b)
    return h.hexdigest()


class _Lock:
    """An exclusive advisory lock on ``WS/.lock`` (released by the OS if the process dies)."""

    def __init__(self, path: Path):
        self.path = path
        self.fh = None

    def __enter__(self):
        try:
            import fcntl
        except ImportError:  # pragma: no cover - non-POSIX: no locking
            return self
        self.fh = open(self.path, "a+")
        try:
            fcntl.flock(self.fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.fh.seek(0)
            who = self.fh.read().strip()
            self.fh.close()
            self.fh = None
            raise WorkspaceError(
                f"{self.path.parent}: another ingest is writing to this workspace ({who or 'unknown pid'})"
            ) from None
        self.fh.seek(0)
        self.fh.truncate()
        self.fh.write(f"pid {os.getpid()}\n")
        self.fh.flush()
        return self

    def __exit__(self, *exc):
        if self.fh is not None:
            self.fh.close()
            self.fh = None


# ---------------------------------------------------------------------------- ingest
@dataclass
class IngestReport:
    """What :func:`ingest` did.

    Attributes
    ----------
    ingested : list of str
        Ids of the shapes read and stored by this run.
    skipped : list of str
        Paths of files whose content was already stored (same hash and config).
    rejected : list of dict
        ``{"path", "reason", "kind"}`` for every file that could not be read.
    duplicates : list of dict
        ``{"path", "same_as"}``: files with the same bytes as another file of this run.
    """

    workspace: str
    ingested: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    rejected: list[dict] = field(default_factory=list)
    duplicates: list[dict] = field(default_factory=list)
    n_files: int = 0
    n_faces: int = 0
    elapsed_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """The machine-readable summary (``partminer ingest --json``)."""
        return {
            "workspace": self.workspace,
            "files": self.n_files,
            "ingested": len(self.ingested),
            "skipped": len(self.skipped),
            "rejected": list(self.rejected),
            "duplicates": list(self.duplicates),
            "faces": self.n_faces,
            "elapsed_s": round(self.elapsed_s, 3),
            "shape_ids": list(self.ingested),
        }


def find_model_files(paths: Iterable[str | Path]) -> tuple[list[Path], list[dict]]:
    """Expand files and folders (recursively, by extension) into model files.

    Returns the files (absolute, sorted, without repeats; files named explicitly are kept even
    with an unknown extension, so that :func:`partminer.io.read` says what is wrong) and the
    rejections for paths that do not exist.
    """
    from .io import SUPPORTED_EXTENSIONS

    exts = tuple(e.lower() for e in SUPPORTED_EXTENSIONS)
    out: dict[Path, None] = {}
    missing = []
    for p in paths:
        p = Path(p).expanduser()
        if p.is_dir():
            found = []
            for root, dirs, files in os.walk(p, followlinks=False):
                dirs[:] = sorted(d for d in dirs if not d.startswith("."))
                for f in files:
                    if not f.startswith(".") and f.lower().endswith(exts):
                        found.append(Path(root) / f)
            for f in sorted(found):
                out.setdefault(f.resolve(), None)
        elif p.exists():
            out.setdefault(p.resolve(), None)
        else:
            missing.append({"path": str(p), "reason": f"{p}: no such file or folder", "kind": "missing"})
    return list(out), missing


def _ingest_one(path: str, config: dict, category: str, sha1: str) -> dict:
    """Worker: read one file and return its record and compressed arrays (never raises)."""
    try:
        return _ingest_one_inner(path, config, category, sha1)
    except IngestError as e:
        return {"status": "rejected", "path": path, "reason": str(e), "kind": e.kind}
    except PartminerError as e:
        return {"status": "rejected", "path": path, "reason": f"{path}: {e}", "kind": "invalid"}
    except MemoryError:
        return {"status": "rejected", "path": path, "reason": f"{path}: out of memory", "kind": "memory"}
    except Exception as e:  # noqa: BLE001 - an importer or reader bug: one line naming the file
        return {"status": "rejected", "path": path,
                "reason": f"{path}: unexpected {type(e).__name__}: {e}", "kind": "error"}


def _ingest_one_inner(path: str, config: dict, category: str, sha1: str) -> dict:
    from . import io as pio
    from .tags import normalize_name

    cfg = IngestConfig.from_dict(config)
    shape = pio.read(path, cfg, category=category)
    if shape.id != sha1[:16]:
        # the file changed between hashing and reading: store it under the id of what was read
        raise IngestError(path, "the file changed while it was being ingested; run again")
    mesh, g = shape.mesh, shape.graph
    cc = mesh.face_cc
    areas = mesh.face_areas
    names = [None if n is None else str(n) for n in g.name]
    idt = np.int32 if max(mesh.n_vertices, mesh.n_faces, g.n_nodes) < 2**31 - 1 else np.int64
    npz = npz_bytes(
        vertices=np.asarray(mesh.vertices, dtype=np.float64),
        faces=mesh.faces.astype(idt),
        face_node=g.face_node.astype(idt),
        face_cc=cc.astype(idt),
        parent=g.parent.astype(idt),
        names=np.array(json.dumps(names)),
    )
    meta = dict(shape.meta)
    dropped = meta.get("dropped_faces", {}) or {}
    n_comp = int(cc.max()) + 1 if len(cc) else 0
    rec = {
        "format_version": FORMAT_VERSION,
        "shape_id": shape.id,
        "source": path,
        "sha1": sha1,
        "size_bytes": os.path.getsize(path),
        "config": config,
        "arrays_bytes": len(npz),
        "meta": meta,
        "shape": {
            "shape_id": shape.id,
            "source": path,
            "format": meta.get("format"),
            "n_faces": int(mesh.n_faces),
            "n_vertices": int(mesh.n_vertices),
            "n_nodes": int(g.n_nodes),
            "n_named_nodes": int(sum(n is not None for n in names)),
            "n_components": n_comp,
            "max_depth": int(g.max_depth),
            "area": float(mesh.area),
            "up_axis": json.dumps(meta.get("up_axis")) if not isinstance(meta.get("up_axis"), str)
            else meta.get("up_axis"),
            "n_source_meshes": int(meta.get("n_source_meshes", 0) or 0),
            "dropped_degenerate": int(dropped.get("degenerate", 0)),
            "dropped_duplicate": int(dropped.get("duplicate", 0)),
            "sha1": sha1,
            "size_bytes": os.path.getsize(path),
        },
        "nodes": {
            "parent": g.parent.tolist(),
            "raw_name": names,
            "norm_name": [normalize_name(n) for n in names],
            "depth": g.depth.tolist(),
            "n_faces": g.face_count.tolist(),
            "n_own_faces": g.own_face_count.tolist(),
            "area": g.subtree_area(areas).tolist(),
        },
    }
    return {"status": "ok", "path": path, "record": rec, "npz": npz}


def npz_bytes(level: int = 1, **arrays: np.ndarray) -> bytes:
    """An ``.npz`` file's bytes (readable by ``np.load``): deterministic, fast deflate.

    ``np.savez_compressed`` deflates at level 6 and stamps the current time; level 1 is about 3x
    faster for mesh arrays at a few percent more bytes, and fixed timestamps make the bytes a
    function of the arrays alone.
    """
    import zipfile

    buf = _io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=level) as zf:
        for name, arr in arrays.items():
            zi = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            zi.compress_type = zipfile.ZIP_DEFLATED
            for attr in ("compress_level", "_compresslevel"):  # 3.13+ / older name
                try:
                    setattr(zi, attr, level)
                except AttributeError:
                    pass
            with zf.open(zi, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(arr), allow_pickle=False)
    return buf.getvalue()


def _write_nosync(path: Path, data: bytes) -> None:
    """Atomic (temporary file + rename) but without fsync: safe against a killed process.

    Durability against power loss comes from :func:`_sync` at checkpoints and from the size
    check on re-runs (a record whose arrays do not have the recorded size is read again).
    """
    tmp = path.parent / f".{path.name}.{os.getpid()}.tmp"
    with open(tmp, "wb") as fh:
        fh.write(data)
    os.replace(tmp, path)


def _sync() -> None:
    if hasattr(os, "sync"):
        os.sync()


def ingest(
    paths: Iterable[str | Path] | str | Path,
    workspace: Workspace | str | Path,
    jobs: int | None = None,
    scheduler: str | None = None,
    strict: bool = False,
    config: IngestConfig | None = None,
    category: str | None = None,
    progress: bool = True,
) -> IngestReport:
    """Read model files and folders into a workspace.

    Parameters
    ----------
    paths : path or iterable of paths
        Files and folders; folders are searched recursively for
        :data:`partminer.io.SUPPORTED_EXTENSIONS` (hidden files and folders are skipped).
    workspace : Workspace or path
        An open workspace, or the path of one (created when ``category`` is given and it does
        not exist yet).
    jobs, scheduler
        Where the reading runs (:func:`partminer.parallel.map_shapes`).
    strict : bool
        Stop at the first file that cannot be read and raise its :class:`IngestError` (the shapes
        stored until then stay stored).
    config : IngestConfig, optional
    category : str, optional
        Category of a new workspace; must match an existing one.

    Returns
    -------
    IngestReport
    """
    from . import __version__
    from .parallel import map_shapes
    from .runinfo import write_run_record

    t0 = time.perf_counter()
    cfg = config or IngestConfig()
    cfg_d = cfg.to_dict()
    if isinstance(paths, (str, Path)):
        paths = [paths]
    if not isinstance(workspace, Workspace):
        wp = Path(workspace)
        if (wp / _MANIFEST).exists():
            workspace = Workspace.open(wp)
        elif category:
            workspace = Workspace.create(wp, category)
        else:
            raise WorkspaceError(f"{wp}: no workspace here; give a category to create one")
    ws = workspace
    if category and category != ws.category:
        raise WorkspaceError(f"{ws.path}: the workspace holds category {ws.category!r}, not {category!r}")
    report = IngestReport(workspace=str(ws.path))
    files, missing = find_model_files(paths)
    report.n_files = len(files) + len(missing)
    rejected: dict[str, dict] = {r["path"]: r for r in ws.rejected()}
    for r in missing:
        rejected[r["path"]] = r
    if strict and missing:
        raise IngestError(missing[0]["path"], "no such file or folder")

    with _Lock(ws.path / ".lock"):
        _clean_temporaries(ws.path)
        records = ws._load_records()
        todo: list[tuple[str, str]] = []
        seen: dict[str, str] = {}  # sha1 -> the path of this run that stands for it
        run_files = {str(f) for f in files}
        for f in files:
            fs = str(f)
            try:
                sha = file_sha1(f)
            except OSError as e:
                rejected[fs] = {"path": fs, "reason": f"{fs}: cannot read the file: {e.strerror or e}",
                                "kind": "unreadable"}
                continue
            sid = sha[:16]
            rec = records.get(sid)
            first = seen.get(sha)
            if first is None and rec is not None and rec.get("source") != fs \
                    and rec.get("source") in run_files:
                first = rec.get("source")  # the stored file is in this run: it stands for the bytes
            if first is not None:
                report.duplicates.append({"path": fs, "same_as": first})
                rejected.pop(fs, None)
                continue
            seen[sha] = fs
            if rec is not None and rec.get("config") == cfg_d and _arrays_intact(ws, sid, rec):
                report.skipped.append(fs)
                rejected.pop(fs, None)
                continue
            todo.append((fs, sha))
        log.info("%s: %d files, %d to read, %d unchanged", ws.path, len(files), len(todo),
                 len(report.skipped))

        ws._manifest["config"] = cfg_d
        ws._manifest["partminer_version"] = __version__
        last_ckpt = time.monotonic()
        interval = CHECKPOINT_SECONDS
        fn = _IngestTask(cfg_d, ws.category)
        try:
            for (path, _sha), res, err in map_shapes(fn, todo, jobs=jobs, scheduler=scheduler,
                                                     desc=f"ingest {ws.category}", progress=progress):
                if err is not None:  # the task itself failed (worker died, pickling, ...)
                    res = {"status": "rejected", "path": path, "kind": "error",
                           "reason": f"{path}: {type(err).__name__}: {err}"}
                if res["status"] != "ok":
                    rejected[path] = {"path": path, "reason": res["reason"], "kind": res["kind"]}
                    log.warning("rejected %s", res["reason"])
                    if strict:
                        raise IngestError(path, res["reason"].removeprefix(f"{path}: "))
                    continue
                rec = res["record"]
                sid = rec["shape_id"]
                # arrays first, record second: the record marks the shape as stored
                _write_nosync(ws._array_path("mesh", sid), res["npz"])
                _write_nosync(ws.path / "records" / f"{sid}.json", to_json(rec).encode())
                records[sid] = rec
                rejected.pop(path, None)
                report.ingested.append(sid)
                report.n_faces += rec["shape"]["n_faces"]
                if time.monotonic() - last_ckpt > interval:
                    t_ck = time.monotonic()
                    _sync()
                    ws._write_tables(*ws._build_tables(records), records=records)
                    atomic_write_json(ws.path / "rejected.json", _sorted_rejections(rejected))
                    last_ckpt = time.monotonic()
                    # a checkpoint rewrites whole tables: keep it under ~10% of the time
                    interval = max(CHECKPOINT_SECONDS, 10 * (last_ckpt - t_ck))
        finally:
            # tables, manifest and rejections always describe what is stored, even on an error
            _sync()
            ws._write_tables(*ws._build_tables(records), records=records)
            atomic_write_json(ws.path / "rejected.json", _sorted_rejections(rejected))
            mine = {str(f) for f in files} | {m["path"] for m in missing}
            report.rejected = [rejected[k] for k in sorted(rejected) if k in mine]
            report.elapsed_s = time.perf_counter() - t0
            write_run_record(ws.path, "ingest", cfg_d, None, report=report.to_dict(),
                             jobs=jobs, scheduler=scheduler)
    log.info("%s: %d ingested, %d skipped, %d rejected in %.1fs", ws.path, len(report.ingested),
             len(report.skipped), len(report.rejected), report.elapsed_s)
    return report


@dataclasses.dataclass(frozen=True)
class _IngestTask:
    """Picklable per-file task of :func:`ingest`; items are ``(path, sha1)``."""

    config: dict
    category: str

    def __call__(self, item: tuple[str, str]) -> dict:
        return _ingest_one(item[0], self.config, self.category, item[1])


def _arrays_intact(ws: Workspace, sid: str, rec: dict) -> bool:
    p = ws._array_path("mesh", sid)
    try:
        size = p.stat().st_size
    except FileNotFoundError:
        return False
    return rec.get("arrays_bytes") in (None, size)


def _sorted_rejections(rejected: dict[str, dict]) -> list[dict]:
    return [rejected[k] for k in sorted(rejected)]


def _clean_temporaries(root: Path) -> None:
    """Remove temporary files a killed writer left behind (only called under the lock)."""
    for sub in ("", "records", "arrays/mesh"):
        d = root / sub
        if not d.is_dir():
            continue
        for p in d.iterdir():
            if p.name.startswith(".") and p.name.endswith(".tmp"):
                try:
                    p.unlink()
                except OSError:
                    pass
