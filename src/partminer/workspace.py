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
A shape is *stored* once its record exists. :func:`partminer.ingest.ingest` writes, per shape, first the arrays
(``arrays/mesh/<id>.npz``), then the record, each atomically (temporary file + rename), so a kill
at any moment leaves each shape either fully stored or absent (at worst an orphan npz, which
the next ingest overwrites). The Parquet tables and the manifest are *derived* from the records:
they are rewritten (atomically) every few seconds during an ingest and at its end, and
:meth:`Workspace.open` rebuilds them whenever they do not list exactly the stored records. A
re-run skips every file whose content hash (SHA-1) is already stored with the same ingest
config, so a killed ingest resumes where it stopped. One ingest at a time holds ``WS/.lock``.
"""

from __future__ import annotations

import io as _io
import json
import logging
import re
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from .errors import WorkspaceError
from .runinfo import atomic_save_npz, atomic_write_bytes, atomic_write_json

log = logging.getLogger(__name__)

#: version of the on-disk layout; bumped on incompatible changes
FORMAT_VERSION = 1
_MANIFEST = "manifest.json"
_STAGE_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
_ID_RE = re.compile(r"[0-9a-f]{16}")
#: seconds between two table checkpoints during an ingest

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


# Ingest lives in :mod:`partminer.ingest`; its names stay importable from here.
_INGEST_NAMES = {"ingest", "IngestReport", "find_model_files", "npz_bytes", "file_sha1", "_Lock",
                 "CHECKPOINT_SECONDS"}


def __getattr__(name: str):
    if name in _INGEST_NAMES:
        from . import ingest as _ingest

        return getattr(_ingest, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
