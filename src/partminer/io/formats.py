"""File formats: extensions, header checks run before the importer, and glTF/FBX header facts.

The importer (assimp) is C++ code running in this process: malformed input must not reach it
when a cheap check can recognise it first, so that the user gets a clear
:class:`~partminer.errors.IngestError` naming the file and the problem instead of an importer
message (or, for some inputs, a crash). :func:`precheck` does these checks per format:

* GLB: magic, version 2, the declared length against the file size (truncation), the JSON chunk;
* glTF (GLB and ``.gltf``): ``KHR_draco_mesh_compression`` (assimp cannot decode Draco), the
  node hierarchy is a tree (no node with two parents, no cycle), node/mesh references in range,
  external buffers present and long enough;
* FBX: binary magic or ASCII header, the binary footer (truncation), the Model hierarchy of
  the ``Connections`` is a tree;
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
    InvalidGeometryError,
    NoGeometryError,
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
        return _check_ply(path, data)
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
        # assimp cuts `o` names at the first space (and merges objects whose first words
        # agree): the reader then imports a copy with those spaces protected
        spaced = re.search(rb"(?m)^[ \t]*o[ \t]+\S+[ \t]+\S", data) is not None
        return {"format": "obj", "obj_spaced_names": spaced}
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
    bin_chunk = None
    off = 20 + clen  # chunk lengths are padded to 4 bytes by the spec
    if off + 8 <= length:
        blen, btype = struct.unpack_from("<II", data, off)
        if btype == 0x004E4942:
            if off + 8 + blen > length:
                raise CorruptFileError(path, "truncated GLB: the binary chunk runs past the end")
            bin_chunk = memoryview(data)[off + 8 : off + 8 + blen]
    return _check_gltf_json(path, doc, bin_chunk, fmt="glb")


def _check_gltf_json(path: Path, doc, bin_chunk, fmt: str = "gltf") -> dict:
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
    if n_meshes == 0 or not any(
        (p.get("attributes") or {}).get("POSITION") is not None
        for m in doc.get("meshes", []) or []
        for p in (m.get("primitives", []) or [])
        if isinstance(p, dict)
    ):
        raise NoGeometryError(path, f"the glTF has no meshes with vertex positions ({k} nodes, "
                              "e.g. cameras, lights or empty nodes)")
    buffers = _gltf_buffers(path, doc, bin_chunk, fmt)
    _check_gltf_indices(path, doc, buffers)
    return {"format": fmt, "n_scene_roots": len(roots), "n_nodes": k}


def _gltf_buffers(path: Path, doc, bin_chunk, fmt) -> list:
    """The bytes of every glTF buffer (GLB chunk, data URI or external file), length-checked."""
    out = []
    for b, buf in enumerate(doc.get("buffers", []) or []):
        need = int(buf.get("byteLength", 0))
        uri = buf.get("uri")
        if uri is None:
            if fmt != "glb":
                raise CorruptFileError(path, f"glTF buffer {b} has no uri")
            data = bin_chunk if bin_chunk is not None else b""
            what = "the binary chunk"
        elif uri.startswith("data:"):
            import base64

            try:
                data = base64.b64decode(uri.split(",", 1)[1], validate=False)
            except (ValueError, IndexError):
                raise CorruptFileError(path, f"glTF buffer {b}: its data URI does not decode") from None
            what = "its data URI"
        else:
            from urllib.parse import unquote

            ext = path.parent / unquote(uri)
            if not ext.is_file():
                raise CorruptFileError(path, f"glTF buffer {b} refers to {uri!r}, which does not exist")
            data = ext.read_bytes()
            what = repr(uri)
        if len(data) < need:
            raise CorruptFileError(
                path, f"truncated glTF: buffer {b} needs {need} bytes, {what} has {len(data)}"
            )
        out.append(data)
    return out


_COMPONENT = {5121: "<u1", 5123: "<u2", 5125: "<u4"}
_COMPONENT_SIZE = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
_TYPE_SIZE = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


def _accessor_range(path, doc, buffers, a: int):
    """(buffer bytes, offset, stride, count, accessor) of accessor ``a``, range-checked."""
    accs = doc.get("accessors", []) or []
    if not (isinstance(a, int) and 0 <= a < len(accs)):
        raise CorruptFileError(path, f"glTF refers to accessor {a}, but there are {len(accs)}")
    acc = accs[a]
    bvi = acc.get("bufferView")
    if bvi is None:
        return None  # all zeros (or sparse): nothing to read out of range
    views = doc.get("bufferViews", []) or []
    if not (0 <= bvi < len(views)):
        raise CorruptFileError(path, f"glTF accessor {a} refers to bufferView {bvi}, but there are {len(views)}")
    bv = views[bvi]
    bi = bv.get("buffer", 0)
    if not (0 <= bi < len(buffers)):
        raise CorruptFileError(path, f"glTF bufferView {bvi} refers to buffer {bi}, but there are {len(buffers)}")
    elem = _COMPONENT_SIZE.get(acc.get("componentType"), 4) * _TYPE_SIZE.get(acc.get("type"), 1)
    stride = bv.get("byteStride") or elem
    count = int(acc.get("count", 0))
    off = int(bv.get("byteOffset", 0)) + int(acc.get("byteOffset", 0))
    end = off + (stride * (count - 1) + elem if count else 0)
    if end > int(bv.get("byteOffset", 0)) + int(bv.get("byteLength", 0)) or end > len(buffers[bi]):
        raise CorruptFileError(
            path, f"corrupt glTF: accessor {a} ({count} elements) runs past the end of its buffer"
        )
    return buffers[bi], off, stride, count, acc


def _check_gltf_indices(path: Path, doc, buffers) -> None:
    """Every triangle index must address a vertex (assimp silently drops faces that do not)."""
    import numpy as np

    for mi, m in enumerate(doc.get("meshes", []) or []):
        for pi, prim in enumerate(m.get("primitives", []) or []):
            pos = (prim.get("attributes") or {}).get("POSITION")
            if pos is None:
                continue
            r = _accessor_range(path, doc, buffers, pos)
            n_vert = int((doc["accessors"][pos]).get("count", 0))
            if prim.get("indices") is None:
                continue
            r = _accessor_range(path, doc, buffers, prim["indices"])
            if r is None:
                continue
            buf, off, stride, count, acc = r
            dt = _COMPONENT.get(acc.get("componentType"))
            if dt is None:
                raise CorruptFileError(
                    path, f"glTF mesh {mi} primitive {pi}: index component type "
                    f"{acc.get('componentType')} is not an unsigned integer type"
                )
            size = int(dt[-1])
            if count == 0:
                continue
            if stride == size:
                idx = np.frombuffer(buf, dtype=dt, count=count, offset=off)
            else:
                idx = np.frombuffer(buf, dtype=np.uint8, count=stride * (count - 1) + size, offset=off)
                idx = np.lib.stride_tricks.as_strided(idx, (count, size), (stride, 1)).copy().view(dt).ravel()
            hi = int(idx.max())
            if hi >= n_vert:
                bad = int((idx >= n_vert).sum())
                name = m.get("name")
                raise InvalidGeometryError(
                    path, f"glTF mesh {mi}{f' ({name!r})' if name else ''} primitive {pi}: {bad} "
                    f"face indices out of range (up to {hi}, but only {n_vert} vertices)"
                )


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
        check_fbx_tree(path, data, binary=True)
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
        check_fbx_tree(path, data, binary=False)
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


# ---------------------------------------------------------------------------------- PLY
_PLY_SIZES = {
    "char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2,
    "uint16": 2, "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4,
    "double": 8, "float64": 8,
}
_PLY_NP = {1: "u1", 2: "u2", 4: "u4"}


def _check_ply(path: Path, data: bytes) -> dict:
    """Header check; for binary PLY also the exact body size (assimp crashes on truncated ones).

    A binary body whose size cannot be verified cheaply (faces that are not all triangles, or
    unusual list properties) is marked ``isolate``: the importer then runs in a child process.
    """
    end = data.find(b"end_header")
    if end < 0:
        raise CorruptFileError(path, "corrupt PLY: no 'end_header' line")
    nl = data.find(b"\n", end)
    if nl < 0:
        raise CorruptFileError(path, "truncated PLY: nothing after the header")
    header = data[:nl].decode("ascii", errors="replace").splitlines()
    fmt_line = next((ln for ln in header if ln.startswith("format ")), "")
    if "ascii" in fmt_line:
        return {"format": "ply-ascii"}
    if "binary" not in fmt_line:
        raise CorruptFileError(path, f"corrupt PLY: unknown format line {fmt_line!r}")
    little = "little" in fmt_line
    elements: list[list] = []  # [name, count, props]; prop = (size,) or (count_size, item_size)
    for ln in header:
        t = ln.split()
        if not t:
            continue
        try:
            if t[0] == "element":
                elements.append([t[1], int(t[2]), []])
            elif t[0] == "property" and elements:
                if t[1] == "list":
                    elements[-1][2].append((_PLY_SIZES[t[2]], _PLY_SIZES[t[3]]))
                else:
                    elements[-1][2].append((_PLY_SIZES[t[1]],))
        except (KeyError, IndexError, ValueError):
            raise CorruptFileError(path, f"corrupt PLY header line {ln!r}") from None
    import numpy as np

    pos = nl + 1
    for name, count, props in elements:
        lists = [p for p in props if len(p) == 2]
        fixed = sum(p[0] for p in props if len(p) == 1)
        if not lists:
            pos += count * fixed
            continue
        if len(props) == 1 and count > 0:
            csz, isz = lists[0]
            rec = csz + 3 * isz
            if pos + count * rec > len(data):
                raise CorruptFileError(
                    path, f"truncated binary PLY: element {name!r} ({count} triangles) needs "
                    f"{count * rec} bytes after offset {pos}, the file has {len(data)} bytes"
                )
            counts = np.frombuffer(data, dtype=("<" if little else ">") + _PLY_NP[csz],
                                   count=count * rec // csz, offset=pos)[:: rec // csz] if rec % csz == 0 else None
            if counts is not None and (counts == 3).all():
                pos += count * rec
                continue
        return {"format": "ply-binary", "isolate": True}
    if pos > len(data):
        raise CorruptFileError(
            path, f"truncated binary PLY: the header's elements need {pos} bytes, the file has {len(data)}"
        )
    return {"format": "ply-binary"}


# ---------------------------------------------------------------------------------- FBX tree
def fbx_model_links(data: bytes, binary: bool) -> tuple[set[int], list[tuple[int, int]]]:
    """Model ids and object-object connections ``(child, parent)`` of an FBX file.

    Parent 0 is the scene root. Only ``Objects/Model`` records and ``Connections/C "OO"``
    records are decoded (a few hundred per file); geometry arrays are skipped by offset.
    """
    if not binary:
        text = data.decode("utf-8", errors="replace")
        models = {int(m) for m in re.findall(r'(?m)^\s*Model:\s*(-?\d+)\s*,\s*"Model::', text)}
        links = [(int(c), int(p)) for c, p in
                 re.findall(r'(?m)^\s*C:\s*"OO"\s*,\s*(-?\d+)\s*,\s*(-?\d+)', text)]
        return models, links
    version = struct.unpack_from("<I", data, 23)[0]
    wide = version >= 7500
    head = struct.Struct("<QQQB" if wide else "<IIIB")
    null = head.size

    def records(start: int, stop: int):
        pos = start
        while pos + null <= stop:
            end, nprops, plen, nlen = head.unpack_from(data, pos)
            if end == 0:
                return
            if end > len(data) or end <= pos:
                raise ValueError(f"record at {pos} ends at {end}")
            name = data[pos + null : pos + null + nlen]
            props = pos + null + nlen
            yield name, nprops, props, props + plen, end
            pos = end

    def first_props(p: int, n: int) -> list:
        out = []
        for _ in range(n):
            t = data[p : p + 1]
            if t == b"L":
                out.append(struct.unpack_from("<q", data, p + 1)[0])
                p += 9
            elif t in (b"S", b"R"):
                ln = struct.unpack_from("<I", data, p + 1)[0]
                out.append(data[p + 5 : p + 5 + ln])
                p += 5 + ln
            else:
                break
        return out

    models: set[int] = set()
    links: list[tuple[int, int]] = []
    for name, _n, _p, _pe, end in records(27, len(data)):
        if name == b"Objects":
            for cname, n, p, pe, cend in records(_pe, end):
                if cname == b"Model" and n:
                    pr = first_props(p, 1)
                    if pr:
                        models.add(int(pr[0]))
        elif name == b"Connections":
            for cname, n, p, pe, cend in records(_pe, end):
                if cname == b"C" and n >= 3:
                    pr = first_props(p, 3)
                    if len(pr) == 3 and pr[0] == b"OO":
                        links.append((int(pr[1]), int(pr[2])))
    return models, links


def check_fbx_tree(path: Path, data: bytes, binary: bool) -> None:
    """Raise NotATreeError when a Model has two parent Models or the Models form a cycle.

    assimp would silently duplicate a node with two parents (and its geometry), and fail
    without a message on a cycle.
    """
    try:
        models, links = fbx_model_links(data, binary)
    except (ValueError, struct.error, IndexError):
        return  # unparsable structure: the importer's own error will say so
    parents: dict[int, list[int]] = {}
    for c, p in links:
        if c in models and (p in models or p == 0):
            parents.setdefault(c, []).append(p)
    for c, ps in parents.items():
        if len(set(ps)) > 1:
            raise NotATreeError(
                path, f"the scene graph is not a tree: FBX model {c} has {len(set(ps))} parents "
                f"({', '.join(map(str, sorted(set(ps))))}; 0 is the scene root)"
            )
    parent = {c: ps[0] for c, ps in parents.items()}
    for c in parent:
        seen = {c}
        j = parent.get(c, 0)
        while j in parent:
            if j in seen:
                raise NotATreeError(path, f"the scene graph is not a tree: FBX model {c} lies on a cycle")
            seen.add(j)
            j = parent[j]
