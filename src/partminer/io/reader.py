"""Read a model file into a :class:`~partminer.scene.Shape`: one importer (assimp) for every format.

assimp (through ``assimp_py``) is the one maintained importer that reads glTF/GLB, FBX (binary
and ASCII), OBJ groups, COLLADA, AC3D, OFF, PLY and STL *and keeps the node tree and the node
names*. (trimesh drops OBJ group names unless asked, flattens COLLADA and renames glTF
multi-primitive nodes.) This module turns assimp's scene into partminer's containers:

1. :func:`partminer.io.formats.precheck` validates the file's header first (truncation, Draco,
   glTF trees), so malformed input gets a clear :class:`~partminer.errors.IngestError`.
2. The node tree is walked depth-first (children in file order): every node's world transform
   is the product of its ancestors' transforms; FBX pivot helpers assimp invents
   (``Name_$AssimpFbx$_Translation`` ...) are folded into their child.
3. Per node, each of its meshes (a node holding several meshes -- material splits -- owns all
   their faces) is transformed to the file's world frame; polygons were triangulated by assimp,
   point and line primitives are skipped (counted in ``meta["skipped_primitives"]``).
4. Vertices at exactly the same position are merged; degenerate faces (repeated vertex or zero
   area) and duplicate faces (same three positions, in any order, within one node) are dropped
   and counted in ``meta["dropped_faces"]``.
5. Nodes with no faces in their subtree (cameras, lights, empty helpers) are dropped; wrapper
   nodes with geometry below them are kept. An importer-invented root (FBX ``RootNode``, the
   OBJ file name, glTF's ``ROOT`` above several scene roots) gets the name ``None``; when it
   owns no faces and has one child, the child becomes the root.
6. The canonical frame (:mod:`partminer.geometry`): the file's up axis is rotated onto +Y, then
   the bounding box is centred and scaled to a unit diagonal. ``meta["to_file"]`` is the 4x4
   matrix mapping canonical coordinates back to the file's world coordinates.

Up axis per format: glTF is +Y by specification; FBX and COLLADA state theirs in the header
(FBX ``GlobalSettings.UpAxis``/``UpAxisSign``, COLLADA ``<up_axis>``), which assimp turns into the
root node's transform -- that rotation is the file-to-+Y rotation used here; OBJ, OFF, PLY, STL
and AC3D do not state one and are taken as +Y. ``IngestConfig.up_axis`` overrides it (the file's
up axis in its own world coordinates, e.g. ``"+z"``).
"""

from __future__ import annotations

import hashlib
import logging
import re
import struct
from pathlib import Path

import numpy as np

from ..config import IngestConfig
from ..errors import (
    CorruptFileError,
    IngestError,
    InvalidGeometryError,
    MissingFileError,
    NoGeometryError,
    UnsupportedFormatError,
)
from ..geometry import normalization_matrix
from ..scene import Mesh, SceneGraph, Shape
from .formats import SUPPORTED_EXTENSIONS, format_of, precheck

log = logging.getLogger(__name__)

__all__ = ["SUPPORTED_EXTENSIONS", "read", "up_rotation"]

_FBX_HELPER = "_$AssimpFbx$_"
_GLTF_UNNAMED = re.compile(r"^nodes\[\d+\]$")
#: placeholders assimp gives unnamed nodes and roots (<OFFRoot>, <STL_BINARY>, <PLY_ROOT>, ...)
_PLACEHOLDER = re.compile(r"^(<[^<>]*>|\$ColladaAutoName\$_\d+|ACWorld_\d+)$")

#: rotation taking the file's signed up axis to +Y (right-handed)
_UP_ROT = {
    "+y": np.eye(3),
    "-y": np.array([[1, 0, 0], [0, -1, 0], [0, 0, -1]], float),
    "+z": np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], float),
    "-z": np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float),
    "+x": np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float),
    "-x": np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1]], float),
}


_EYE = np.eye(4)


def up_rotation(axis: str) -> np.ndarray:
    """4x4 rotation taking the signed file axis ``axis`` (``"+z"``, ...) onto +Y."""
    m = np.eye(4)
    m[:3, :3] = _UP_ROT[axis]
    return m


def _axis_name(v: np.ndarray) -> str | list[float]:
    """Signed axis name of an (almost) axis-aligned unit vector, else the rounded vector."""
    i = int(np.argmax(np.abs(v)))
    if abs(abs(v[i]) - 1) < 1e-6:
        return ("+" if v[i] > 0 else "-") + "xyz"[i]
    return [round(float(x), 6) for x in v]


def _normalizer():
    try:
        from ..tags import normalize_name
    except ImportError:  # pragma: no cover - tags is part of the package

        def normalize_name(name):
            return " ".join(re.sub(r"[^0-9a-zA-Z]+", " ", name or "").lower().split())

    return normalize_name




def _flags() -> int:
    import assimp_py

    return assimp_py.Process_Triangulate | assimp_py.Process_SortByPType


def _assimp(path: Path):
    """assimp's scene, or the exception it raised."""
    import assimp_py

    return assimp_py.import_file(str(path), _flags())


def extract(scene) -> dict:
    """assimp's scene as plain, picklable data (what :func:`read` needs of it).

    Returns
    -------
    dict
        ``parent``, ``name``, ``local`` (4x4 transforms relative to the kept parent),
        ``mesh_ids`` (per node), and ``meshes``: per assimp mesh a tuple ``(num_faces,
        num_indices, vertices (n, 3) float32, indices (num_indices,) uint32)``.
    """
    if scene is None or scene.root_node is None:
        return {"parent": [], "name": [], "local": [], "mesh_ids": [], "meshes": []}
    parent, names, local, mesh_ids = _walk(scene.root_node)
    meshes = []
    for m in scene.meshes:
        nf, ni = m.num_faces, m.num_indices
        if nf == 0 or ni != 3 * nf:
            meshes.append((nf, ni, None, None))
            continue
        v = np.array(m.vertices, dtype=np.float32, copy=True).reshape(-1, 3)
        f = np.array(m.indices, dtype=np.uint32, copy=True)
        meshes.append((nf, ni, v, f))
    return {"parent": parent, "name": names, "local": local, "mesh_ids": mesh_ids, "meshes": meshes}


def _import_isolated(path: Path, fmt: str) -> dict:
    """Run the importer in a child process: a crash there is an error here, not a dead process."""
    import pickle
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "partminer.io._sandbox", str(path)]
    try:
        r = subprocess.run(cmd, capture_output=True, timeout=600, check=False)
    except subprocess.TimeoutExpired:
        raise CorruptFileError(path, f"the {fmt} importer did not finish within 600 s") from None
    if r.returncode != 0:
        how = f"signal {-r.returncode}" if r.returncode < 0 else f"exit status {r.returncode}"
        raise CorruptFileError(
            path, f"corrupt {fmt} file: the importer crashed on it ({how}) in an isolated process"
        )
    ok, payload = pickle.loads(r.stdout)
    if not ok:
        raise _importer_error(path, fmt, payload)
    return payload


def _importer_error(path: Path, fmt: str, msg: str) -> IngestError:
    msg = (msg or "").strip()
    msg = re.sub(r"^Assimp error loading '.*?':\s*", "", msg)
    if "assumes triangulated faces" in msg:
        return UnsupportedFormatError(
            path, f"the {fmt} file holds point or line primitives, which the importer binding "
            "(assimp_py) cannot return; remove them (e.g. export meshes only)"
        )
    if "index out of range" in msg:
        return InvalidGeometryError(path, f"face indices out of range ({msg})")
    if not msg:
        return CorruptFileError(path, f"the {fmt} importer could not read it (no scene)")
    return CorruptFileError(path, f"the {fmt} importer could not read it: {msg}")


def _import(path: Path, facts: dict) -> dict:
    """Import with assimp (isolated when the precheck asks); failures become IngestErrors."""
    fmt = facts["format"]
    if facts.get("isolate"):
        return _import_isolated(path, fmt)
    if facts.get("obj_spaced_names"):
        return _import_obj_copy(path, protect_spaces=True)
    try:
        scene = _assimp(path)
    except (RuntimeError, ValueError, TypeError, OSError) as e:  # what assimp_py raises
        msg = str(e)
        if "assumes triangulated faces" in msg:
            if fmt == "obj":
                return _import_obj_without_lines(path)
            if fmt in ("glb", "gltf"):
                return _import_gltf_without_lines(path, fmt)
        if isinstance(e, TypeError):  # the binding trips over a scene without meshes
            raise NoGeometryError(path, f"the {fmt} file has no meshes") from None
        raise _importer_error(path, fmt, msg) from None
    return extract(scene)


def _import_gltf_without_lines(path: Path, fmt: str) -> dict:
    """glTF with point/line primitives (modes 0-3): import a copy without those primitives."""
    import json
    import struct

    data = path.read_bytes()
    if fmt == "glb":
        jlen = struct.unpack_from("<I", data, 12)[0]
        doc = json.loads(data[20 : 20 + jlen])
        rest = data[20 + jlen :]
    else:
        doc = json.loads(data)
        rest = b""
    for m in doc.get("meshes", []):
        m["primitives"] = [p for p in m.get("primitives", []) if p.get("mode", 4) >= 4]
    empty = {i for i, m in enumerate(doc.get("meshes", [])) if not m["primitives"]}
    for nd in doc.get("nodes", []):
        if nd.get("mesh") in empty:
            del nd["mesh"]
    if fmt == "gltf":  # external buffers and images: absolute paths, the copy lives elsewhere
        for key in ("buffers", "images"):
            for b in doc.get(key, []):
                uri = b.get("uri")
                if uri and not uri.startswith("data:"):
                    from urllib.parse import unquote

                    b["uri"] = (path.parent / unquote(uri)).resolve().as_uri()
    j = json.dumps(doc).encode()
    j += b" " * (-len(j) % 4)
    if fmt == "glb":
        body = struct.pack("<II", len(j), 0x4E4F534A) + j + rest
        out = b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body
    else:
        out = j
    return _import_rewritten(path, out, fmt)


def _import_rewritten(path: Path, data: bytes, fmt: str) -> dict:
    """Import a rewritten copy (``data``) of the file at ``path`` through a temporary file;
    importer errors name the original file."""
    import os
    import tempfile

    fd, tmp = tempfile.mkstemp(suffix="." + fmt)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        try:
            scene = _assimp(Path(tmp))
        except (RuntimeError, ValueError, TypeError, OSError) as e:
            raise _importer_error(path, fmt, str(e)) from None
        return extract(scene)
    finally:
        os.unlink(tmp)


_SPACE = "\u2423pm\u2423"  # stands for a space inside a protected OBJ object name


def _import_obj_without_lines(path: Path) -> dict:
    """OBJ with ``l``/``p`` elements (or faces of < 3 vertices): import a copy without them."""
    return _import_obj_copy(path, drop_lines=True)


def _import_obj_copy(path: Path, protect_spaces: bool = False, drop_lines: bool = False) -> dict:
    """Import a rewritten copy of an OBJ file (regex passes over the text, no per-line Python).

    ``protect_spaces``: ``o`` names with spaces get a marker instead (assimp would cut them at
    the first space and merge objects that share their first word); the marker is turned back
    into spaces in the node names. ``drop_lines``: point/line elements and faces of fewer than
    three vertices are removed (the binding cannot return them).
    """

    text = path.read_bytes()
    if drop_lines or protect_spaces:  # (a copy is being made anyway: strip these too)
        # drop point and line elements and faces with fewer than three vertex references
        text = re.sub(rb"(?m)^[ \t]*(?:l|p)[ \t][^\n]*\n?", b"", text)
        text = re.sub(rb"(?m)^[ \t]*f[ \t]+\S+(?:[ \t]+\S+)?[ \t]*(?:\r?\n|$)", b"", text)
    if protect_spaces:
        mark = _SPACE.encode("utf-8")

        def protect(m):
            return m.group(1) + re.sub(rb"[ \t]", mark, m.group(2).rstrip(b" \t\r"))

        text = re.sub(rb"(?m)^([ \t]*o[ \t]+)([^\r\n]*)", protect, text)
    data = _import_rewritten(path, text, "obj")
    if data["name"]:
        data["name"][0] = path.name
        if protect_spaces:
            data["name"] = [n.replace(_SPACE, " ") for n in data["name"]]
    return data


def _walk(root):
    """Depth-first walk of assimp's nodes (children in file order).

    Returns
    -------
    parent : list of int
    names : list of str
    local : list of (4, 4) float
        Each node's transform relative to its kept parent (helpers folded in).
    mesh_ids : list of tuple of int
    """
    parent, names, local, mesh_ids = [], [], [], []
    stack = [(root, -1, np.eye(4))]
    while stack:
        node, p, pre = stack.pop()
        t = pre @ np.asarray(node.transformation, dtype=np.float64)
        name = node.name
        kids = list(node.children)
        if _FBX_HELPER in name and not node.mesh_indices and len(kids) == 1:
            # assimp's FBX pivot helper chain: fold its transform into the one child
            stack.append((kids[0], p, t))
            continue
        idx = len(parent)
        parent.append(p)
        names.append(name)
        local.append(t)
        mesh_ids.append(tuple(node.mesh_indices))
        for c in reversed(kids):
            stack.append((c, idx, np.eye(4)))
    return parent, names, local, mesh_ids


_H = np.array([0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9, 0x27D4EB2F165667C5],
              dtype=np.uint64)


def _group_rows(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Group equal rows of an integer array; groups numbered by first occurrence.

    One 64-bit hash per row, one stable argsort, then equal neighbours merged (exact compare).
    A hash collision can only split a group (a missed merge), never merge different rows.

    Parameters
    ----------
    keys : (n, c) int64 or uint64, c <= 4

    Returns
    -------
    gid : (n,) int
        Group of every row, ``0..g-1`` in order of each group's first row.
    first : (g,) int
        Index of every group's first row (increasing).
    """
    n = len(keys)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    k = keys.view(np.uint64) if keys.dtype == np.int64 else keys.astype(np.uint64)
    h = np.zeros(n, dtype=np.uint64)
    with np.errstate(over="ignore"):
        for j in range(k.shape[1]):  # c columns, not n rows
            h = (h ^ k[:, j]) * _H[j]
            h ^= h >> np.uint64(29)
    order = np.argsort(h, kind="stable")
    s = k[order]
    new = np.ones(n, dtype=bool)
    new[1:] = np.any(s[1:] != s[:-1], axis=1)
    sorted_gid = np.cumsum(new) - 1
    first = order[new]  # stable sort: the first row of each run is its first occurrence
    rank = np.empty(len(first), dtype=np.int64)
    by_first = np.argsort(first, kind="stable")
    rank[by_first] = np.arange(len(first))
    gid = np.empty(n, dtype=np.int64)
    gid[order] = rank[sorted_gid]
    return gid, first[by_first]


def _unique_rows_first(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact duplicate rows of ``v`` merged; ids numbered by first occurrence.

    Returns
    -------
    uniq : (u, 3) float
    inv : (n,) int
        ``v[i] == uniq[inv[i]]``.
    """
    v = np.ascontiguousarray(v + 0.0)  # -0.0 -> 0.0 so that both weld
    inv, first = _group_rows(v.view(np.int64))
    return v[first], inv


def read(path: str | Path, config: IngestConfig | None = None, category: str | None = None) -> Shape:
    """Read a model file into a :class:`~partminer.scene.Shape` in the canonical frame.

    Parameters
    ----------
    path : str or Path
        A glTF/GLB, FBX (binary or ASCII), OBJ, COLLADA (.dae), AC3D (.ac), OFF, PLY or STL file.
    config : IngestConfig, optional
        ``up_axis`` overrides the file's up axis; ``max_faces`` refuses huge files.
    category : str, optional
        Stored as ``shape.category``.

    Returns
    -------
    Shape
        ``id`` = first 16 hex digits of the SHA-1 of the file's bytes (of a ``.gltf``: its JSON
        file). Faces ordered by node (depth-first, children in file order), then by mesh within
        a node, then file order.
        ``meta``: ``format``, ``to_file`` (4x4 canonical -> file, list of lists), ``up_axis``
        (the file's, signed axis), ``up_axis_source`` (``"spec"``, ``"header"``, ``"assumed"``
        or ``"config"``), ``dropped_faces`` {``degenerate``, ``duplicate``},
        ``n_source_meshes``, ``node_meshes`` (meshes per node), ``skipped_primitives``
        (points/lines), ``norm_names`` (per node, ``""`` for unnamed nodes).

    Raises
    ------
    MissingFileError, UnsupportedFormatError, DracoCompressedError, CorruptFileError,
    NoGeometryError, InvalidGeometryError, NotATreeError
        All :class:`~partminer.errors.IngestError`; the message names the file and the problem.
    """
    cfg = config or IngestConfig()
    path = Path(path)
    if not path.exists():
        raise MissingFileError(path, "no such file")
    if not path.is_file():
        raise MissingFileError(path, "not a regular file (a folder?)")
    fmt = format_of(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise IngestError(path, f"cannot read the file: {e.strerror or e}") from None
    try:
        facts = precheck(path, data, fmt)
    except IngestError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError, IndexError, LookupError,
            struct.error) as e:  # a malformed header the checks did not anticipate
        raise CorruptFileError(path, f"malformed {fmt} file ({type(e).__name__}: {e})") from None
    sha = hashlib.sha1(data).hexdigest()[:16]
    if fmt == "collada":
        facts["collada_names"] = _collada_names(path, data)
    del data
    scene = _import(path, facts)
    return _to_shape(path, scene, facts, cfg, sha, category)


def _collada_names(path: Path, data: bytes) -> dict:
    """COLLADA node id -> name (assimp names nodes by id; the artist's name is ``name``)."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(data)
    except (ET.ParseError, LookupError, ValueError) as e:
        raise CorruptFileError(path, f"corrupt COLLADA: the XML does not parse ({e})") from None
    out = {}
    for el in root.iter():
        if el.tag.rsplit("}", 1)[-1] == "node" and el.get("id") and el.get("name") is not None:
            out[el.get("id")] = el.get("name")
    return out


def _to_shape(path: Path, scene: dict, facts: dict, cfg: IngestConfig, sha: str, category) -> Shape:
    fmt = facts["format"]
    parent, raw_names, local, mesh_ids = scene["parent"], scene["name"], scene["local"], scene["mesh_ids"]
    k = len(parent)
    if k == 0:
        raise NoGeometryError(path, "the importer found no scene nodes")
    if facts.get("collada_names"):
        cn = facts["collada_names"]
        raw_names = [cn.get(n, n) if i else n for i, n in enumerate(raw_names)]

    # --- which root transform is a format-level axis conversion, and is the root invented?
    family = fmt.split("-")[0]
    root_invented = family in ("fbx", "obj", "collada", "ply", "stl", "off", "ac3d") or (
        family in ("gltf", "glb") and facts.get("n_scene_roots", 1) != 1
    )
    if root_invented:
        conv = local[0].copy()  # assimp puts the header's axis conversion (if any) here
        local[0] = np.eye(4)
    else:
        conv = np.eye(4)
    if cfg.up_axis != "auto":
        a = up_rotation(cfg.up_axis)
        up_source = "config"
    else:
        a = conv
        up_source = {"gltf": "spec", "glb": "spec", "fbx": "header", "collada": "header"}.get(
            family, "assumed"
        )
    # world transforms (file frame), parents first (DFS preorder)
    world = [None] * k
    for i in range(k):
        world[i] = local[i] if parent[i] < 0 else world[parent[i]] @ local[i]

    # --- geometry: per node, per mesh (meshes are few; faces are handled in arrays)
    meshes = scene["meshes"]
    vs, fs, fnode = [], [], []
    off = 0
    n_src = 0
    skipped = 0
    node_meshes = [0] * k
    for i in range(k):
        for mi in mesh_ids[i]:
            nf, _ni, v, f = meshes[mi]
            if nf == 0:
                continue
            if v is None:
                skipped += nf  # points or lines (SortByPType keeps primitive types apart)
                continue
            v = v.astype(np.float64)
            f = f.astype(np.int64).reshape(-1, 3)
            if not np.isfinite(v).all():
                bad = int((~np.isfinite(v).all(axis=1)).sum())
                raise InvalidGeometryError(
                    path,
                    f"{bad} of {len(v)} vertices of mesh {mi} (node {raw_names[i]!r}) have NaN or "
                    "infinite coordinates",
                )
            if len(f) and (f.min() < 0 or f.max() >= len(v)):
                raise InvalidGeometryError(
                    path,
                    f"mesh {mi} (node {raw_names[i]!r}) has face indices up to {int(f.max())}, but "
                    f"only {len(v)} vertices",
                )
            w = world[i]
            if not np.array_equal(w, _EYE):
                v = v @ w[:3, :3].T + w[:3, 3]
            vs.append(v)
            fs.append(f + off)
            fnode.append(np.full(len(f), i, dtype=np.int64))
            off += len(v)
            n_src += 1
            node_meshes[i] += 1
    if not fs:
        what = f"{skipped} point/line primitives but " if skipped else ""
        raise NoGeometryError(path, f"the file has {what}no triangles or polygons")
    v = np.concatenate(vs)
    f = np.concatenate(fs)
    fn = np.concatenate(fnode)
    if not np.isfinite(v).all():
        raise InvalidGeometryError(path, "node transforms give NaN or infinite coordinates")
    if cfg.max_faces and len(f) > cfg.max_faces:
        raise IngestError(
            path, f"{len(f)} faces, more than IngestConfig.max_faces = {cfg.max_faces}"
        )

    # --- weld exact duplicates, drop degenerate and duplicate faces
    uv, inv = _unique_rows_first(v)
    f = inv[f]
    fsort = np.sort(f, axis=1)
    degen = (fsort[:, 0] == fsort[:, 1]) | (fsort[:, 1] == fsort[:, 2])
    tri = uv[f]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    degen |= ~(area2 > 0)
    cand = np.flatnonzero(~degen)
    _, first = _group_rows(np.column_stack([fn[cand], fsort[cand]]))
    keep = cand[first]  # first occurrences, in face order
    dropped = {"degenerate": int(degen.sum()), "duplicate": int(len(cand) - len(keep))}
    if len(keep) == 0:
        raise NoGeometryError(
            path, f"all {len(f)} faces are degenerate or duplicates (no surface left)"
        )
    f, fn = f[keep], fn[keep]
    used, finv = np.unique(f.ravel(), return_inverse=True)
    f = finv.reshape(-1, 3)
    v = uv[used]

    # --- prune nodes without geometry below them; renumber (order kept: still DFS preorder)
    par = np.asarray(parent, dtype=np.int64)
    sub = np.bincount(fn, minlength=k).astype(np.int64)
    for i in range(k - 1, 0, -1):  # children after parents: one pass bottom-up (k nodes)
        sub[par[i]] += sub[i]
    kept = sub > 0
    names = [None if _invented(raw_names[i], i, family, root_invented) else raw_names[i]
             for i in range(k)]
    own = np.bincount(fn, minlength=k)
    root = 0
    if root_invented and names[0] is None and own[0] == 0:
        kids = [i for i in range(1, k) if par[i] == 0 and kept[i]]
        if len(kids) == 1:  # collapse the invented root into its only child
            root = kids[0]
            kept[0] = False
    new_id = np.full(k, -1, dtype=np.int64)
    kept_idx = np.flatnonzero(kept)
    new_id[kept_idx] = np.arange(len(kept_idx))
    new_parent = np.where(kept_idx == root, -1, new_id[np.maximum(par[kept_idx], 0)])
    new_names = [names[i] for i in kept_idx]
    face_node = new_id[fn]
    # faces ordered by node (DFS preorder), then mesh order, then file order: already true
    # because meshes were concatenated node by node

    # --- canonical frame
    va = v @ a[:3, :3].T + a[:3, 3]
    nrm = normalization_matrix(va)
    to_canon = nrm @ a
    vc = va @ nrm[:3, :3].T + nrm[:3, 3]
    to_file = np.linalg.inv(to_canon)
    up_file = np.linalg.inv(a[:3, :3]) @ np.array([0.0, 1.0, 0.0])

    normalize_name = _normalizer()
    graph = SceneGraph(new_parent, new_names, face_node)
    meta = {
        "format": fmt,
        "to_file": to_file.tolist(),
        "up_axis": _axis_name(up_file),
        "up_axis_source": up_source,
        "dropped_faces": dropped,
        "n_source_meshes": n_src,
        "node_meshes": [node_meshes[i] for i in kept_idx],
        "skipped_primitives": skipped,
        "norm_names": [normalize_name(n) for n in new_names],
    }
    shape = Shape(sha, category, Mesh(vc, f), graph, str(path), meta)
    problems = shape.validate(raise_=False)
    if problems:  # a reader bug, not a user error, but still name the file
        raise CorruptFileError(path, "; ".join(problems))
    log.debug("read %s: %d faces, %d nodes", path, len(f), graph.n_nodes)
    return shape


def _invented(name: str, i: int, family: str, root_invented: bool) -> bool:
    """Is ``name`` a placeholder the importer made up for an unnamed node?"""
    if name is None or name.strip() == "" or _PLACEHOLDER.match(name):
        return True
    if i == 0 and root_invented:
        return True
    if family in ("gltf", "glb"):
        return bool(_GLTF_UNNAMED.match(name))
    if family == "obj":
        return name == "defaultobject"
    return False
