"""File formats: extensions, header checks run before the importer, and glTF/FBX header facts.

The importer (assimp) is C++ code running in this process: malformed input must not reach it
when a cheap check can recognise it first, so that the user gets a clear
:class:`~partminer.errors.IngestError` naming the file and the problem instead of an importer
message (or, for some inputs, a crash). :func:`precheck` does these checks per format:

* GLB: magic, version 2, the declared length against the file size (truncation), the JSON chunk;
* glTF (GLB and ``.gltf``): ``KHR_draco_mesh_compression`` (assimp cannot decode Draco), the
  node hierarchy is a tree (no node with two parents, no cycle), node/mesh references in range,
  external buffers present and long enough;
* FBX: binary magic or ASCII header, the binary footer (truncation);
* PLY/OFF/STL/OBJ/COLLADA/AC3D: magic words and non-empty content.
"""

from __future__ import annotations

import json
import re
import struct
from pathlib import Path

from ..errors import (
    CorruptFileError,
    DracoCompressedError,
    NotATreeError,
    UnsupportedFormatError,
)

#: lower-case file extensions :func:`partminer.io.read` accepts
SUPPORTED_EXTENSIONS = (
    ".glb", ".gltf", ".fbx", ".obj", ".dae", ".ac", ".ac3d", ".off", ".ply", ".stl",
)

_FORMAT_OF_EXT = {
    ".glb": "glb", ".gltf": "gltf", ".fbx": "fbx", ".obj": "obj", ".dae": "collada",
    ".ac": "ac3d", ".ac3d": "ac3d", ".off": "off", ".ply": "ply", ".stl": "stl",
}

_DRACO = "KHR_draco_mesh_compression"
_DRACO_HINT = (
    "the glTF uses Draco mesh compression (KHR_draco_mesh_compression), which the importer "
    "cannot decode; decompress it first, e.g. `npx @gltf-transform/cli copy IN.glb OUT.glb` "
    "(gltf-transform writes uncompressed meshes unless asked to compress) or "
    "`npx gltf-pipeline -i IN.glb -o OUT.glb` (without -d), then ingest OUT.glb"
)

FBX_BINARY_MAGIC = b"Kaydara FBX Binary  \x00"


def format_of(path: Path) -> str:
    """The format name of ``path`` from its extension, or raise UnsupportedFormatError."""
    ext = path.suffix.lower()
    fmt = _FORMAT_OF_EXT.get(ext)
    if fmt is None:
        raise UnsupportedFormatError(
            path,
            f"unsupported file extension {ext or '(none)'!r}; supported: "
            + ", ".join(SUPPORTED_EXTENSIONS),
        )
    return fmt


def precheck(path: Path, data: bytes, fmt: str) -> dict:
    """Check ``data`` (the file's bytes) before the importer sees it.

    Returns
    -------
    facts : dict
        Format facts the reader needs: ``format`` (refined: ``fbx-binary``/``fbx-ascii``,
        ``ply-ascii``/``ply-binary``, ...), for glTF ``n_scene_roots``.

    Raises
    ------
    CorruptFileError, DracoCompressedError, NotATreeError, UnsupportedFormatError
    """
    if len(data) == 0:
        raise CorruptFileError(path, "the file is empty")
    if fmt == "glb":
        return _check_glb(path, data)
    if fmt == "gltf":
        try:
            doc = json.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise CorruptFileError(path, f"not valid glTF JSON ({e})") from None
        return _check_gltf_json(path, doc, None)
    if fmt == "fbx":
        return _check_fbx(path, data)
    if fmt == "ply":
        if not data.startswith(b"ply"):
            raise CorruptFileError(path, "not a PLY file (it does not start with 'ply')")
        head = data[:512]
        kind = "ply-ascii" if b"format ascii" in head else "ply-binary"
        return {"format": kind}
    if fmt == "off":
        first = data.lstrip()[:4]
        if not (first.startswith(b"OFF") or first[:1].isdigit() or first[:2] in (b"CO", b"NO", b"ST", b"4O", b"nO")):
            raise CorruptFileError(path, "not an OFF file (no 'OFF' header)")
        return {"format": "off"}
    if fmt == "stl":
        return _check_stl(path, data)
    if fmt == "ac3d":
        if not data.startswith(b"AC3D"):
            raise CorruptFileError(path, "not an AC3D file (it does not start with 'AC3D')")
        return {"format": "ac3d"}
    if fmt == "collada":
        head = data[:4096].lower()
        if b"<collada" not in head:
            raise CorruptFileError(path, "not a COLLADA file (no <COLLADA> element)")
        return {"format": "collada"}
    if fmt == "obj":
        if b"\0" in data[:4096]:
            raise CorruptFileError(path, "not a text OBJ file (binary data)")
        return {"format": "obj"}
    return {"format": fmt}


# ---------------------------------------------------------------------------------- glTF
def _check_glb(path: Path, data: bytes) -> dict:
    if len(data) < 12 or data[:4] != b"glTF":
        if data.lstrip()[:1] == b"{":
            raise CorruptFileError(path, "a .glb file holding glTF JSON text: rename it to .gltf")
        raise CorruptFileError(path, "not a GLB file (no 'glTF' magic)")
    version, length = struct.unpack_from("<II", data, 4)
    if version != 2:
        raise UnsupportedFormatError(path, f"GLB version {version}; only glTF 2.0 is supported")
    if length > len(data):
        raise CorruptFileError(
            path, f"truncated GLB: the header declares {length} bytes, the file has {len(data)}"
        )
    if len(data) < 20:
        raise CorruptFileError(path, "truncated GLB: no JSON chunk")
    clen, ctype = struct.unpack_from("<II", data, 12)
    if ctype != 0x4E4F534A or 20 + clen > length:
        raise CorruptFileError(path, "corrupt GLB: the first chunk is not a valid JSON chunk")
    try:
        doc = json.loads(data[20 : 20 + clen].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CorruptFileError(path, f"corrupt GLB: its JSON chunk does not parse ({e})") from None
    bin_len = None
    off = 20 + clen  # chunk lengths are padded to 4 bytes by the spec
    if off + 8 <= length:
        blen, btype = struct.unpack_from("<II", data, off)
        if btype == 0x004E4942:
            bin_len = blen
            if off + 8 + blen > length:
                raise CorruptFileError(path, "truncated GLB: the binary chunk runs past the end")
    return _check_gltf_json(path, doc, bin_len, fmt="glb")


def _check_gltf_json(path: Path, doc, bin_len: int | None, fmt: str = "gltf") -> dict:
    if not isinstance(doc, dict) or not isinstance(doc.get("asset"), dict):
        raise CorruptFileError(path, "not a glTF document (no 'asset' object)")
    ver = str(doc["asset"].get("version", ""))
    if not ver.startswith("2"):
        raise UnsupportedFormatError(path, f"glTF version {ver or '?'}; only glTF 2.0 is supported")
    used = set(doc.get("extensionsUsed", []) or []) | set(doc.get("extensionsRequired", []) or [])
    draco = _DRACO in used or any(
        _DRACO in (p.get("extensions") or {})
        for m in doc.get("meshes", []) or []
        for p in (m.get("primitives", []) or [])
        if isinstance(p, dict)
    )
    if draco:
        raise DracoCompressedError(path, _DRACO_HINT)
    nodes = doc.get("nodes", []) or []
    k = len(nodes)
    n_meshes = len(doc.get("meshes", []) or [])
    parent = [-1] * k
    for i, nd in enumerate(nodes):
        if not isinstance(nd, dict):
            raise CorruptFileError(path, f"glTF node {i} is not an object")
        m = nd.get("mesh")
        if m is not None and not (isinstance(m, int) and 0 <= m < n_meshes):
            raise CorruptFileError(path, f"glTF node {i} refers to mesh {m}, but there are {n_meshes}")
        for c in nd.get("children", []) or []:
            if not (isinstance(c, int) and 0 <= c < k):
                raise CorruptFileError(
                    path, f"glTF node {i} has child {c}, but the file has {k} nodes"
                )
            if c == i:
                raise NotATreeError(path, f"the scene graph is not a tree: node {i} is its own child")
            if parent[c] != -1:
                raise NotATreeError(
                    path,
                    f"the scene graph is not a tree: node {c} ({_nm(nodes[c])}) has two parents, "
                    f"nodes {parent[c]} and {i}",
                )
            parent[c] = i
    # cycles: walking up from any node must reach a node without parent within k steps
    for i in range(k):
        j, steps = i, 0
        while parent[j] != -1:
            j = parent[j]
            steps += 1
            if steps > k:
                raise NotATreeError(
                    path, f"the scene graph is not a tree: node {i} ({_nm(nodes[i])}) lies on a cycle"
                )
    scenes = doc.get("scenes", []) or []
    si = doc.get("scene", 0)
    roots = []
    if scenes:
        if not (isinstance(si, int) and 0 <= si < len(scenes)):
            raise CorruptFileError(path, f"glTF 'scene' is {si}, but there are {len(scenes)} scenes")
        roots = scenes[si].get("nodes", []) or []
        for r in roots:
            if not (isinstance(r, int) and 0 <= r < k):
                raise CorruptFileError(path, f"glTF scene root {r} is not a node (the file has {k})")
            if parent[r] != -1:
                raise NotATreeError(
                    path, f"the scene graph is not a tree: scene root {r} is also a child of node {parent[r]}"
                )
        if len(set(roots)) != len(roots):
            raise NotATreeError(path, "the scene graph is not a tree: a scene lists a root twice")
    # buffers: GLB-embedded or external files
    for b, buf in enumerate(doc.get("buffers", []) or []):
        need = int(buf.get("byteLength", 0))
        uri = buf.get("uri")
        if uri is None:
            if fmt != "glb":
                raise CorruptFileError(path, f"glTF buffer {b} has no uri")
            have = bin_len or 0
            if have < need:
                raise CorruptFileError(
                    path, f"truncated GLB: buffer {b} needs {need} bytes, the binary chunk has {have}"
                )
        elif not uri.startswith("data:"):
            from urllib.parse import unquote

            ext = path.parent / unquote(uri)
            if not ext.is_file():
                raise CorruptFileError(path, f"glTF buffer {b} refers to {uri!r}, which does not exist")
            if ext.stat().st_size < need:
                raise CorruptFileError(
                    path, f"truncated buffer {uri!r}: needs {need} bytes, has {ext.stat().st_size}"
                )
    return {"format": fmt, "n_scene_roots": len(roots), "n_nodes": k}


def _nm(node: dict) -> str:
    n = node.get("name")
    return repr(n) if n else "unnamed"


# ---------------------------------------------------------------------------------- FBX
def _check_fbx(path: Path, data: bytes) -> dict:
    if data.startswith(FBX_BINARY_MAGIC):
        if len(data) < 27:
            raise CorruptFileError(path, "truncated binary FBX (header only)")
        version = struct.unpack_from("<I", data, 23)[0]
        # a complete binary FBX ends with a 16-byte footer magic after the top-level records;
        # its footer holds the version again; truncation almost always loses it
        tail = data[-160:]
        if b"\xf8\x5a\x8c\x6a\xde\xf5\xd9\x7e\xec\xe9\x0c\xe3\x75\x8f\x29\x0b" not in tail:
            raise CorruptFileError(
                path, f"truncated or corrupt binary FBX {version}: the file footer is missing"
            )
        return {"format": "fbx-binary", "fbx_version": int(version)}
    head = data[:2048]
    try:
        text = head.decode("utf-8", errors="strict")
    except UnicodeDecodeError:
        text = None
    if text is not None and ("FBXHeaderExtension" in text or text.lstrip().startswith(";")):
        m = re.search(r"FBXVersion:\s*(\d+)", data[:8192].decode("utf-8", "replace"))
        ver = int(m.group(1)) if m else None
        if ver is not None and ver < 7000:
            raise UnsupportedFormatError(
                path, f"ASCII FBX version {ver}; FBX before 7.0 (2011) is not supported"
            )
        return {"format": "fbx-ascii", "fbx_version": ver}
    raise CorruptFileError(path, "not an FBX file (neither the binary magic nor an ASCII FBX header)")


# ---------------------------------------------------------------------------------- STL
def _check_stl(path: Path, data: bytes) -> dict:
    if data.lstrip()[:5].lower() == b"solid" and b"facet" in data[:4096]:
        return {"format": "stl-ascii"}
    if len(data) < 84:
        raise CorruptFileError(path, f"truncated STL: {len(data)} bytes, less than the 84-byte header")
    n = struct.unpack_from("<I", data, 80)[0]
    need = 84 + 50 * n
    if len(data) < need:
        raise CorruptFileError(
            path, f"truncated binary STL: the header declares {n} triangles ({need} bytes), "
            f"the file has {len(data)} bytes"
        )
    return {"format": "stl-binary"}
