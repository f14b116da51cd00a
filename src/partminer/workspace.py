"""The on-disk store of one category: shapes, node table, cached per-shape arrays, models.

Layout of a workspace folder ``WS`` (see ``docs/workspace.md``)::

    WS/manifest.json            format version, category, partminer version, ingest config,
                                source path -> content hash of every stored shape
    WS/records/<id>.json        one per stored shape: source, hash, reader facts, node rows
    WS/arrays/mesh/<id>.npz     vertices, faces, face_node, face_cc, parent, names (JSON)
    WS/arrays/<stage>/<id>.npz  arrays later stages cache (features, predictions, ...)
    WS/shapes.parquet           one row per shape (rebuilt from the records)
    WS/nodes.parquet            one row per scene-graph node (rebuilt from the records + tags)
    WS/rejected.json            files that could not be read, with the reason
    WS/tags.yaml                the tag dictionary last applied (``partminer tags apply``)
    WS/models/<name>/           fitted models (analysis, segmentation, ...)
    WS/run_<stage>.json         run records (config, version, seed) of the last run of a stage

Consistency under a kill
------------------------
A shape is *stored* once its record exists. :func:`ingest` writes, per shape, first the arrays
(``arrays/mesh/<id>.npz``), then the record, each atomically (temporary file + rename), so a kill
at any moment leaves each shape either fully stored or absent (at worst an orphan npz, which
the next ingest overwrites). The Parquet tables and the manifest are *derived* from the records:
they are rewritten (atomically) every few seconds during an ingest and at its end, and
:meth:`Workspace.open` rebuilds them whenever they do not list exactly the stored records. A
re-run skips every file whose content hash (SHA-1) is already stored with the same ingest
config, so a killed ingest resumes where it stopped. One ingest at a time holds ``WS/.lock``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io as _io
import json
import logging
import os
import re
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .config import IngestConfig
from .errors import IngestError, PartminerError, WorkspaceError
from .runinfo import atomic_save_npz, atomic_write_bytes, atomic_write_json, to_json

log = logging.getLogger(__name__)

#: version of the on-disk layout; bumped on incompatible changes
FORMAT_VERSION = 1
_MANIFEST = "manifest.json"
_STAGE_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
_ID_RE = re.compile(r"[0-9a-f]{16}")
#: seconds between two table checkpoints during an ingest
CHECKPOINT_SECONDS = 10.0

SHAPE_COLUMNS = [
    "shape_id", "source", "format", "n_faces", "n_vertices", "n_nodes", "n_named_nodes",
    "n_components", "max_depth", "area", "up_axis", "n_source_meshes", "dropped_degenerate",
    "dropped_duplicate", "sha1", "size_bytes",
]
NODE_COLUMNS = [
    "shape_id", "node", "parent", "raw_name", "norm_name", "depth", "n_faces", "n_own_faces",
    "area", "tag",
]


def _check_stage(stage: str) -> str:
    if not isinstance(stage, str) or not _STAGE_RE.fullmatch(stage):
        raise WorkspaceError(f"stage name {stage!r} must be letters, digits, '_', '-' or '.'")
    return stage


def _check_id(shape_id: str) -> str:
    if not isinstance(shape_id, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", shape_id):
        raise WorkspaceError(f"bad shape id {shape_id!r}")
    return shape_id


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


class Workspace:
    """The on-disk store of one category (layout in the module docstring).

    Use :meth:`create` or :meth:`open`; the constructor does not touch the disk.
    """

    def __init__(self, path: str | Path, manifest: dict):
        self.path = Path(path)
        self._manifest = manifest
        self._shapes = None
        self._nodes = None

    # ------------------------------------------------------------------ construction
    @classmethod
    def create(cls, path: str | Path, category: str, exist_ok: bool = False) -> Workspace:
        """Make a new, empty workspace for ``category`` (or open it, with ``exist_ok``)."""
        from . import __version__

        path = Path(path)
        if not category or not isinstance(category, str):
            raise WorkspaceError(f"{path}: a workspace needs a category name, got {category!r}")
        if (path / _MANIFEST).exists():
            if not exist_ok:
                raise WorkspaceError(f"{path}: a workspace already exists here")
            ws = cls.open(path)
            if ws.category != category:
                raise WorkspaceError(
                    f"{path}: the workspace holds category {ws.category!r}, not {category!r}"
                )
            return ws
        if path.exists() and not path.is_dir():
            raise WorkspaceError(f"{path}: exists and is not a folder")
        if path.is_dir() and any(path.iterdir()):
            raise WorkspaceError(f"{path}: folder is not empty and is not a partminer workspace")
        for sub in ("records", "arrays/mesh", "models"):
            (path / sub).mkdir(parents=True, exist_ok=True)
        manifest = {
            "format": "partminer-workspace",
            "format_version": FORMAT_VERSION,
            "category": category,
            "partminer_version": __version__,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "config": {},
            "sources": {},
        }
        atomic_write_json(path / _MANIFEST, manifest)
        ws = cls(path, manifest)
        ws._write_tables(*ws._build_tables(ws._load_records()))
        return ws

    @classmethod
    def open(cls, path: str | Path, check_tables: bool = True) -> Workspace:
        """Open an existing workspace; rebuild its tables if an ingest was interrupted.

        ``check_tables=False`` skips reading the tables (for per-shape worker jobs, which only
        touch one shape's record and arrays: the check reads both parquet tables and would make
        a stage over N shapes cost O(N²))."""
        path = Path(path)
        mpath = path / _MANIFEST
        if not mpath.is_file():
            raise WorkspaceError(
                f"{path}: not a partminer workspace (no {_MANIFEST}); make one with "
                f"`partminer ingest FILES... --category NAME --workspace {path}`"
            )
        try:
            manifest = json.loads(mpath.read_text())
        except (OSError, ValueError) as e:
            raise WorkspaceError(f"{mpath}: unreadable manifest: {e}") from e
        if manifest.get("format") != "partminer-workspace":
            raise WorkspaceError(f"{mpath}: not a partminer workspace manifest")
        if manifest.get("format_version", 0) > FORMAT_VERSION:
            raise WorkspaceError(
                f"{path}: workspace format {manifest['format_version']} is newer than this "
                f"partminer understands ({FORMAT_VERSION}); upgrade partminer"
            )
        ws = cls(path, manifest)
        if check_tables:
            ws._ensure_tables()
        return ws

    def __repr__(self) -> str:
        return f"Workspace({str(self.path)!r}, category={self.category!r}, {len(self.shape_ids())} shapes)"

    # ------------------------------------------------------------------ basic facts
    @property
    def category(self) -> str:
        return self._manifest["category"]

    @property
    def manifest(self) -> dict:
        return json.loads(json.dumps(self._manifest))

    def shape_ids(self) -> list[str]:
        """Ids of the stored shapes, sorted."""
        d = self.path / "records"
        if not d.is_dir():
            return []
        return sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".json")
                      and not p.name.startswith("."))

    def __len__(self) -> int:
        return len(self.shape_ids())

    def record(self, shape_id: str) -> dict:
        """The stored record of one shape (source, hash, reader facts, node rows)."""
        p = self.path / "records" / f"{_check_id(shape_id)}.json"
        try:
            return json.loads(p.read_text())
        except FileNotFoundError:
            raise WorkspaceError(f"{self.path}: no shape {shape_id!r} in this workspace") from None
        except ValueError as e:
            raise WorkspaceError(f"{p}: corrupt record: {e}") from e

    # ------------------------------------------------------------------ shapes
    def load_shape(self, shape_id: str):
        """The stored :class:`~partminer.scene.Shape` (canonical frame, scene graph, meta)."""
        from .scene import Mesh, SceneGraph, Shape

        rec = self.record(shape_id)
        a = self.load_arrays("mesh", shape_id)
        mesh = Mesh(a["vertices"], a["faces"].astype(np.int64))
        cc = a["face_cc"].astype(np.int64)
        cc.setflags(write=False)
        mesh.__dict__["face_cc"] = cc  # prefill the cached property: computed at ingest
        names = json.loads(str(a["names"]))
        graph = SceneGraph(a["parent"].astype(np.int64), names, a["face_node"].astype(np.int64))
        return Shape(shape_id, self.category, mesh, graph, rec.get("source"), dict(rec.get("meta", {})))

    def iter_shapes(self, ids: Iterable[str] | None = None):
        for sid in self.shape_ids() if ids is None else ids:
            yield self.load_shape(sid)

    # ------------------------------------------------------------------ arrays
    def _array_path(self, stage: str, shape_id: str) -> Path:
        return self.path / "arrays" / _check_stage(stage) / f"{_check_id(shape_id)}.npz"

    def save_arrays(self, stage: str, shape_id: str, **arrays: np.ndarray) -> Path:
        """Store per-shape arrays of a stage (atomically) in ``arrays/<stage>/<id>.npz``."""
        p = self._array_path(stage, shape_id)
        atomic_save_npz(p, **arrays)
        return p

    def load_arrays(self, stage: str, shape_id: str) -> dict[str, np.ndarray]:
        p = self._array_path(stage, shape_id)
        try:
            with np.load(p, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise WorkspaceError(
                f"{self.path}: no {stage!r} arrays for shape {shape_id!r} ({p.name} missing)"
            ) from None
        except (OSError, ValueError) as e:
            raise WorkspaceError(f"{p}: corrupt array file: {e}") from e

    def has_arrays(self, stage: str, shape_id: str) -> bool:
        return self._array_path(stage, shape_id).is_file()

    def model_dir(self, name: str) -> Path:
        """``WS/models/<name>`` (created)."""
        p = self.path / "models" / _check_stage(name)
        p.mkdir(parents=True, exist_ok=True)
        return p

    # ------------------------------------------------------------------ tables
    def shapes_table(self):
        """pandas DataFrame, one row per shape (columns :data:`SHAPE_COLUMNS`)."""
        if self._shapes is None:
            self._shapes = _read_parquet(self.path / "shapes.parquet", SHAPE_COLUMNS)
        return self._shapes.copy()

    def nodes_table(self):
        """pandas DataFrame, one row per node (columns :data:`NODE_COLUMNS`, maybe more)."""
        if self._nodes is None:
            self._nodes = _read_parquet(self.path / "nodes.parquet", NODE_COLUMNS)
        return self._nodes.copy()

    def write_nodes_table(self, df) -> None:
        """Replace the nodes table; it must hold the same (shape_id, node) rows."""
        missing = [c for c in NODE_COLUMNS if c not in df.columns]
        if missing:
            raise WorkspaceError(f"{self.path}: nodes table lacks columns {missing}")
        cur = self.nodes_table()
        if len(df) != len(cur) or not (
            df["shape_id"].to_numpy() == cur["shape_id"].to_numpy()
        ).all() or not (df["node"].to_numpy() == cur["node"].to_numpy()).all():
            raise WorkspaceError(
                f"{self.path}: the new nodes table must keep the rows (shape_id, node) of the "
                f"stored one ({len(cur)} rows), in order; got {len(df)} rows"
            )
        df = df.reset_index(drop=True)
        _write_parquet(self.path / "nodes.parquet", df)
        self._nodes = df.copy()

    def rejected(self) -> list[dict]:
        """Files the last ingests could not read: ``{"path", "reason", "kind"}``."""
        p = self.path / "rejected.json"
        if not p.is_file():
            return []
        return json.loads(p.read_text())

    def tag_dictionary(self):
        """The :class:`~partminer.tags.TagDictionary` last applied, or None."""
        from .tags import TagDictionary

        p = self.path / "tags.yaml"
        return TagDictionary.from_yaml(p) if p.is_file() else None

    # ------------------------------------------------------------------ internals
    def _load_records(self) -> dict[str, dict]:
        out = {}
        for sid in self.shape_ids():
            try:
                out[sid] = self.record(sid)
            except WorkspaceError as e:  # a corrupt record: drop it, the next ingest redoes it
                log.warning("%s", e)
        return out

    def _build_tables(self, records: dict[str, dict]):
        import pandas as pd

        rows = [records[s]["shape"] for s in sorted(records)]
        shapes = pd.DataFrame(rows, columns=SHAPE_COLUMNS)
        parts = []
        for s in sorted(records):
            nd = records[s]["nodes"]
            k = len(nd["parent"])
            parts.append(pd.DataFrame({
                "shape_id": [s] * k,
                "node": np.arange(k, dtype=np.int64),
                "parent": np.asarray(nd["parent"], dtype=np.int64),
                "raw_name": pd.Series(nd["raw_name"], dtype=object),
                "norm_name": pd.Series(nd["norm_name"], dtype=object),
                "depth": np.asarray(nd["depth"], dtype=np.int64),
                "n_faces": np.asarray(nd["n_faces"], dtype=np.int64),
                "n_own_faces": np.asarray(nd["n_own_faces"], dtype=np.int64),
                "area": np.asarray(nd["area"], dtype=np.float64),
            }))
        nodes_cols = [c for c in NODE_COLUMNS if c != "tag"]
        nodes = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=nodes_cols)
        for c, dt in (("node", "int64"), ("parent", "int64"), ("depth", "int64"),
                      ("n_faces", "int64"), ("n_own_faces", "int64"), ("area", "float64")):
            nodes[c] = nodes[c].astype(dt)
        for c, dt in (("n_faces", "int64"), ("n_vertices", "int64"), ("n_nodes", "int64"),
                      ("n_named_nodes", "int64"), ("n_components", "int64"), ("max_depth", "int64"),
                      ("n_source_meshes", "int64"), ("dropped_degenerate", "int64"),
                      ("dropped_duplicate", "int64"), ("size_bytes", "int64"), ("area", "float64")):
            shapes[c] = shapes[c].astype(dt)
        # tags: re-derived from the stored dictionary, so a rebuild never loses them
        tags = self.tag_dictionary()
        if tags is not None:
            nodes["tag"] = pd.Series([tags.tag_of(n) for n in nodes["raw_name"].tolist()], dtype=object)
        else:
            nodes["tag"] = pd.Series([None] * len(nodes), dtype=object)
        # extra columns other stages added to the old table are carried over by (shape_id, node)
        old = None
        if (self.path / "nodes.parquet").is_file():
            try:
                old = _read_parquet(self.path / "nodes.parquet", NODE_COLUMNS)
            except WorkspaceError:
                old = None
        if old is not None:
            extra = [c for c in old.columns if c not in nodes.columns]
            if extra and len(nodes):
                nodes = nodes.merge(old[["shape_id", "node", *extra]], on=["shape_id", "node"],
                                    how="left")
        return shapes, _nullable_names(nodes)

    def _write_tables(self, shapes, nodes, records: dict | None = None) -> None:
        _write_parquet(self.path / "shapes.parquet", shapes)
        _write_parquet(self.path / "nodes.parquet", nodes)
        self._shapes, self._nodes = shapes, nodes
        if records is not None:
            self._manifest["sources"] = {
                r["source"]: r["sha1"] for r in sorted(records.values(), key=lambda r: r["source"])
            }
            atomic_write_json(self.path / _MANIFEST, self._manifest)

    def _ensure_tables(self) -> None:
        ids = self.shape_ids()
        try:
            cur = _read_parquet(self.path / "shapes.parquet", SHAPE_COLUMNS)["shape_id"].tolist()
            ncur = _read_parquet(self.path / "nodes.parquet", NODE_COLUMNS)
            stale = cur != ids or sorted(set(ncur["shape_id"])) != sorted(set(cur))
        except WorkspaceError:
            stale = True
        if stale:
            log.warning("%s: tables do not match the stored shapes (interrupted ingest?); "
                        "rebuilding them", self.path)
            recs = self._load_records()
            self._write_tables(*self._build_tables(recs), records=recs)

    def rebuild_tables(self) -> None:
        """Rewrite the tables and the manifest's source list from the stored records."""
        recs = self._load_records()
        self._write_tables(*self._build_tables(recs), records=recs)


def _read_parquet(path: Path, columns: Sequence[str]):
    import pandas as pd

    try:
        df = pd.read_parquet(path)
    except FileNotFoundError:
        raise WorkspaceError(f"{path.parent}: {path.name} missing") from None
    except Exception as e:  # pyarrow raises several kinds on a corrupt file
        raise WorkspaceError(f"{path}: unreadable table: {e}") from e
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise WorkspaceError(f"{path}: table lacks columns {missing}")
    return _nullable_names(df)


def _nullable_names(df):
    """Name columns as object arrays with ``None`` for missing (pandas 3 reads NaN otherwise)."""
    import pandas as pd

    for c in ("raw_name", "norm_name", "tag"):
        if c in df.columns:
            df[c] = pd.Series([x if isinstance(x, str) else None for x in df[c].tolist()],
                              dtype=object, index=df.index)
    return df


def _write_parquet(path: Path, df) -> None:
    buf = _io.BytesIO()
    df.to_parquet(buf, index=False)
    atomic_write_bytes(path, buf.getvalue())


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
