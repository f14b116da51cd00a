"""PartNet-style ``result.json`` for a hierarchical segmentation.

The file holds a list with one root record; every record has ``id`` (node index in the
segmentation's scene graph), ``name`` (the label, e.g. ``wheel``), ``text`` (a readable name,
e.g. ``Wheel``), ``label_path`` (``root/wheel``), ``confidence``, and ``children`` (inner nodes)
or ``faces`` (leaves: the sorted indices of the mesh faces they own). Inner nodes that also own
faces directly (not produced by the segmenter, but allowed in a scene graph) list them in
``faces`` too. This mirrors PartNet's ``result.json`` (nested ``name``/``text``/``children``,
leaves naming their geometry), with face indices instead of ``.obj`` part files.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import CorruptFileError, MissingFileError


def _text(name: str) -> str:
    return name.replace("_", " ").strip().capitalize() if name else ""


def partnet_tree(graph, names=None, paths=None, confidence=None) -> list[dict]:
    """The nested PartNet records of a scene graph.

    Parameters
    ----------
    graph : SceneGraph
    names : (k,) str, optional
        Label of every node (default ``graph.name``).
    paths : (k,) str, optional
    confidence : (k,) float, optional
    """
    k = graph.n_nodes
    names = [str(n) if n is not None else "" for n in (graph.name if names is None else names)]
    order = np.argsort(graph.face_node, kind="stable")
    bounds = np.searchsorted(graph.face_node[order], np.arange(k + 1))
    recs = []
    for i in range(k):  # per node
        r = {"id": i, "name": names[i], "text": _text(names[i])}
        if paths is not None:
            r["label_path"] = paths[i]
        if confidence is not None:
            r["confidence"] = round(float(confidence[i]), 4)
        own = order[bounds[i]:bounds[i + 1]]
        if len(own) or graph.is_leaf[i]:
            r["faces"] = np.sort(own).tolist()
        recs.append(r)
    for i in range(k - 1, 0, -1):  # attach children (topological order: parent < child)
        recs[int(graph.parent[i])].setdefault("children", []).insert(0, recs[i])
    return [recs[0]] if k else []


def write_partnet_json(segmentation, path: str | Path, name: str | None = None) -> None:
    """Write a :class:`~partminer.segmentation.segmenter.Segmentation` as ``result.json``."""
    from ..runinfo import atomic_write_json

    names = [segmentation.hierarchy.labels[int(i)] for i in segmentation.node_label]
    if name is not None and names:
        names[0] = name
    tree = partnet_tree(segmentation.graph, names, segmentation.node_paths(),
                        segmentation.node_confidence)
    atomic_write_json(path, tree)


def read_partnet_json(path: str | Path) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Read a ``result.json`` back into arrays.

    Returns
    -------
    parent : (k,) int
        In the file's depth-first order (root first, parent before child).
    names : list of str
    face_node : (m,) int
        Owning node of each face (faces are ``0..m-1`` as listed in the file).
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "file not found")
    try:
        doc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CorruptFileError(path, f"not valid JSON ({e})") from None
    if not isinstance(doc, list) or len(doc) != 1 or not isinstance(doc[0], dict):
        raise CorruptFileError(path, "expected a list holding one root record")
    parent, names, owner = [], [], {}
    stack = [(doc[0], -1)]
    while stack:
        rec, p = stack.pop()
        if "name" not in rec:
            raise CorruptFileError(path, f"record {rec.get('id')} has no 'name'")
        i = len(parent)
        parent.append(p)
        names.append(str(rec["name"]))
        for f in rec.get("faces", []):
            if int(f) in owner:
                raise CorruptFileError(path, f"face {f} is listed by two nodes")
            owner[int(f)] = i
        for ch in reversed(rec.get("children", [])):
            stack.append((ch, i))
    m = max(owner) + 1 if owner else 0
    if len(owner) != m:
        missing = sorted(set(range(m)) - set(owner))[:5]
        raise CorruptFileError(path, f"faces {missing} are not listed by any node")
    face_node = np.zeros(m, dtype=np.int64)
    face_node[list(owner)] = list(owner.values())
    return np.asarray(parent, dtype=np.int64), names, face_node
