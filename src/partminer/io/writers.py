"""Writers: a :class:`~partminer.scene.Shape` to GLB (with its scene graph) and to OBJ groups.

Both writers write the shape in its own (canonical) frame: no node transforms, the vertices
exactly as stored (GLB stores them as float32, as glTF requires). They are deterministic: the same
shape gives the same bytes, so content hashes of written files are stable.

GLB layout
----------
* one glTF node per scene-graph node, in the graph's (topological) order, node 0 the only scene
  root; ``name`` = the node's name (omitted when ``None``); optional ``extras`` per node;
* one glTF mesh (one triangle primitive) per node that owns faces directly, holding exactly the
  faces it owns, in face order; the primitive's vertices are the ones its faces use, in
  increasing index order;
* a single binary buffer: per mesh, the uint32 indices then the float32 positions.

Reading the file back with :func:`partminer.io.read` gives the same tree (names, parents, face
counts) and the same faces in the same order.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np

from ..errors import ValidationError
from ..runinfo import atomic_write_bytes

log = logging.getLogger(__name__)

__all__ = ["glb_bytes", "obj_text", "write_glb", "write_obj"]

_GENERATOR = "partminer"


def _node_meshes(shape):
    """Per node owning faces: (node, face indices, used vertex indices, local faces)."""
    fn = np.asarray(shape.graph.face_node)
    faces = np.asarray(shape.mesh.faces)
    order = np.argsort(fn, kind="stable")  # faces grouped by node, file order kept within a node
    nodes, starts = np.unique(fn[order], return_index=True)
    bounds = np.append(starts, len(order))
    out = []
    for i, n in enumerate(nodes):  # per node, not per face
        fidx = order[bounds[i] : bounds[i + 1]]
        f = faces[fidx]
        used, inv = np.unique(f.ravel(), return_inverse=True)
        out.append((int(n), fidx, used, inv.reshape(-1, 3).astype(np.uint32)))
    return out


def _plain(extras, node: int) -> dict:
    """``extras`` as plain JSON data (numpy scalars and arrays converted)."""
    import json

    from ..runinfo import to_json

    if not isinstance(extras, dict):
        raise ValidationError("node_extras", [f"entry {node} is a {type(extras).__name__}, not a dict"])
    return json.loads(to_json(extras, indent=None))


def glb_bytes(shape, node_extras: list[dict] | None = None) -> bytes:
    """The GLB file :func:`write_glb` writes, as bytes.

    Parameters
    ----------
    shape : Shape
    node_extras : list of dict, optional
        One dict (or ``None``) per scene-graph node, stored as the glTF node's ``extras``.
    """
    import pygltflib as g

    shape.validate()
    k = shape.graph.n_nodes
    if node_extras is not None and len(node_extras) != k:
        raise ValidationError(
            "node_extras", [f"has {len(node_extras)} entries, but the graph has {k} nodes"]
        )
    verts = np.asarray(shape.mesh.vertices, dtype=np.float32)
    blob = bytearray()
    accessors, views, meshes = [], [], []
    mesh_of_node: dict[int, int] = {}
    for n, _fidx, used, local in _node_meshes(shape):
        idx = np.ascontiguousarray(local.ravel(), dtype="<u4").tobytes()
        pos_arr = np.ascontiguousarray(verts[used], dtype="<f4")
        pos = pos_arr.tobytes()
        # indices
        views.append(g.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(idx),
                                  target=g.ELEMENT_ARRAY_BUFFER))
        blob += idx
        blob += b"\0" * (-len(blob) % 4)
        accessors.append(g.Accessor(bufferView=len(views) - 1, componentType=g.UNSIGNED_INT,
                                    count=int(local.size), type=g.SCALAR,
                                    min=[int(local.min())], max=[int(local.max())]))
        i_acc = len(accessors) - 1
        views.append(g.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(pos),
                                  target=g.ARRAY_BUFFER))
        blob += pos
        blob += b"\0" * (-len(blob) % 4)
        accessors.append(g.Accessor(bufferView=len(views) - 1, componentType=g.FLOAT,
                                    count=len(used), type=g.VEC3,
                                    min=[float(x) for x in pos_arr.min(axis=0)],
                                    max=[float(x) for x in pos_arr.max(axis=0)]))
        p_acc = len(accessors) - 1
        nm = shape.graph.name[n]
        meshes.append(g.Mesh(name=None if nm is None else str(nm), primitives=[
            g.Primitive(attributes=g.Attributes(POSITION=p_acc), indices=i_acc, mode=g.TRIANGLES)
        ]))
        mesh_of_node[n] = len(meshes) - 1
    nodes = []
    for n in range(k):
        nm = shape.graph.name[n]
        extras = {} if node_extras is None or node_extras[n] is None else _plain(node_extras[n], n)
        nodes.append(g.Node(name=None if nm is None else str(nm), mesh=mesh_of_node.get(n),
                            children=[int(c) for c in shape.graph.children(n)], extras=extras))
    gl = g.GLTF2(
        asset=g.Asset(version="2.0", generator=_GENERATOR),
        scene=0,
        scenes=[g.Scene(nodes=[0])],
        nodes=nodes,
        meshes=meshes,
        accessors=accessors,
        bufferViews=views,
        buffers=[g.Buffer(byteLength=len(blob))],
    )
    gl.set_binary_blob(bytes(blob))
    return b"".join(gl.save_to_bytes())


def write_glb(shape, path: str | Path, node_extras: list[dict] | None = None) -> None:
    """Write ``shape`` with its scene graph as a binary glTF (GLB) file, atomically.

    Parameters
    ----------
    shape : Shape
        Written in its own frame; node names = ``shape.graph.name``.
    path : str or Path
    node_extras : list of dict, optional
        Per node, stored as glTF node ``extras`` (e.g. ground-truth part ids of a synthetic shape).
    """
    data = glb_bytes(shape, node_extras)
    atomic_write_bytes(path, data)
    log.debug("wrote %s (%d bytes, %d nodes)", path, len(data), shape.graph.n_nodes)


def _obj_name(name) -> str:
    if name is None:
        return ""
    return re.sub(r"[\r\n]+", " ", str(name))  # an OBJ name cannot hold a line break


def obj_text(shape) -> str:
    """The OBJ text :func:`write_obj` writes."""
    shape.validate()
    v = np.asarray(shape.mesh.vertices, dtype=np.float64)
    lines = [f"# written by {_GENERATOR}: one group per scene-graph node owning faces"]
    # %.9g keeps float32-exact round trips and is deterministic
    vtxt = "\n".join("v " + " ".join(f"{x:.9g}" for x in row) for row in v.tolist())
    parts = [("\n".join(lines) + "\n"), vtxt + ("\n" if len(v) else "")]
    faces = np.asarray(shape.mesh.faces) + 1
    for n, fidx, _used, _local in _node_meshes(shape):
        nm = _obj_name(shape.graph.name[n])
        f = faces[fidx]
        ftxt = "\n".join(f"f {a} {b} {c}" for a, b, c in f.tolist())
        parts.append(f"g {nm}\n{ftxt}\n" if nm else f"g\n{ftxt}\n")
    return "".join(parts)


def write_obj(shape, path: str | Path) -> None:
    """Write ``shape`` as a Wavefront OBJ with one ``g`` group per node owning faces.

    OBJ groups are flat, so the hierarchy is lost: read back, every group is a child of an
    unnamed root. Names are written verbatim (line breaks become spaces); an unnamed node gets
    a bare ``g`` line (read back as ``None``). ``g`` rather than ``o`` because assimp cuts ``o``
    names at the first space. Groups with the same name are one group to OBJ readers (assimp
    merges them), so nodes with equal names come back as one node.
    """
    atomic_write_bytes(path, obj_text(shape).encode("utf-8"))
