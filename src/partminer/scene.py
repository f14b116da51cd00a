"""Containers: :class:`Mesh`, :class:`SceneGraph` and :class:`Shape`.

A shape is a triangle mesh plus the artist's scene graph: a rooted tree of nodes, each with the
name the artist gave it (or ``None``), and for every face the deepest node that owns it. The
geometry of an inner node is the union of the geometry it owns directly and that of its
children (Sec. 4 of the paper).

Conventions
-----------
* Nodes are stored in **topological order**: node 0 is the root (``parent[0] == -1``) and
  ``parent[i] < i`` for every other node. :meth:`SceneGraph.from_parents` reorders any tree into
  this order. Vectorised algorithms over the tree (depths, subtree sums) rely on it.
* Arrays are read-only after construction; derived arrays are computed once and cached.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from . import geometry
from .errors import ValidationError


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    if a.flags.writeable:
        a = a.copy() if a.base is not None else a
        a.setflags(write=False)
    return a


class Mesh:
    """A triangle mesh.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    weld_tolerance : float, optional
        Absolute distance under which vertices count as coincident for connectivity
        (default: :data:`partminer.geometry.WELD_TOLERANCE` times the bounding-box diagonal).
    """

    def __init__(self, vertices, faces, weld_tolerance: float | None = None):
        v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        self.vertices = _readonly(v)
        self.faces = _readonly(f)
        self.weld_tolerance = weld_tolerance

    def __repr__(self) -> str:
        return f"Mesh({self.n_vertices} vertices, {self.n_faces} faces)"

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    @cached_property
    def face_areas(self) -> np.ndarray:
        """(m,) float."""
        return _readonly(geometry.face_areas(self.vertices, self.faces))

    @cached_property
    def face_normals(self) -> np.ndarray:
        """(m, 3) float, unit length (zero for degenerate faces)."""
        return _readonly(geometry.face_normals(self.vertices, self.faces))

    @cached_property
    def face_centroids(self) -> np.ndarray:
        """(m, 3) float."""
        return _readonly(geometry.face_centroids(self.vertices, self.faces))

    @cached_property
    def face_adjacency(self) -> np.ndarray:
        """(e, 2) int: pairs of faces sharing an edge after welding."""
        return _readonly(geometry.edge_adjacency(self.vertices, self.faces, self.weld_tolerance))

    @cached_property
    def face_cc(self) -> np.ndarray:
        """(m,) int: connected-component id of every face, after welding coincident vertices."""
        return _readonly(
            geometry.connected_components(self.vertices, self.faces, self.weld_tolerance)
        )

    @property
    def n_components(self) -> int:
        return int(self.face_cc.max()) + 1 if self.n_faces else 0

    @cached_property
    def area(self) -> float:
        return float(self.face_areas.sum())

    @cached_property
    def bbox(self) -> np.ndarray:
        """(2, 3) float: min and max corner."""
        if self.n_vertices == 0:
            return np.zeros((2, 3))
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    @property
    def diagonal(self) -> float:
        return float(np.linalg.norm(self.bbox[1] - self.bbox[0]))

    def validate(self, raise_: bool = True) -> list[str]:
        """Check the mesh; return (or raise) the list of problems found."""
        problems = []
        if self.n_faces == 0:
            problems.append("the mesh has no faces")
        bad = ~np.isfinite(self.vertices).all(axis=1)
        if bad.any():
            problems.append(
                f"{int(bad.sum())} of {self.n_vertices} vertices have NaN or infinite coordinates "
                f"(first: vertex {int(np.flatnonzero(bad)[0])})"
            )
        if self.n_faces:
            lo, hi = int(self.faces.min()), int(self.faces.max())
            if lo < 0 or hi >= self.n_vertices:
                out = (self.faces < 0) | (self.faces >= self.n_vertices)
                problems.append(
                    f"{int(out.any(axis=1).sum())} faces index vertices out of range "
                    f"(indices span {lo}..{hi}, but the mesh has {self.n_vertices} vertices)"
                )
        if problems and raise_:
            raise ValidationError("Mesh", problems)
        return problems

    def submesh(self, face_mask: np.ndarray) -> Mesh:
        """A new mesh made of the selected faces (unused vertices removed)."""
        f = self.faces[np.asarray(face_mask)]
        used, inv = np.unique(f.ravel(), return_inverse=True)
        return Mesh(self.vertices[used], inv.reshape(-1, 3), self.weld_tolerance)


class SceneGraph:
    """A rooted tree of named nodes owning faces.

    Parameters
    ----------
    parent : (k,) int
        Parent of every node, ``-1`` for the root. Must be in topological order (see module
        docstring); use :meth:`from_parents` for arbitrary order.
    name : (k,) str or None
        Node names exactly as the artist wrote them.
    face_node : (m,) int
        The deepest node owning each face.
    """

    def __init__(self, parent, name, face_node):
        self.parent = _readonly(np.asarray(parent, dtype=np.int64).reshape(-1))
        self.name = np.empty(len(self.parent), dtype=object)
        names = list(name)
        if len(names) == len(self.parent):
            self.name[:] = names
        else:  # validate() reports the mismatch
            self.name = np.array(names, dtype=object)
        self.name.setflags(write=False)
        self.face_node = _readonly(np.asarray(face_node, dtype=np.int64).reshape(-1))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_parents(cls, parent, name, face_node) -> tuple[SceneGraph, np.ndarray]:
        """Build a graph from nodes in any order, reordering them topologically (BFS).

        Returns
        -------
        graph : SceneGraph
        order : (k,) int
            ``order[new] = old``: the old index of every new node.

        Raises
        ------
        ValidationError
            When the parents do not form one rooted tree.
        """
        parent = np.asarray(parent, dtype=np.int64)
        k = len(parent)
        problems = _tree_problems(parent)
        if problems:
            raise ValidationError("SceneGraph", problems)
        children: list[list[int]] = [[] for _ in range(k)]
        for i, p in enumerate(parent):
            if p >= 0:
                children[p].append(i)
        root = int(np.flatnonzero(parent < 0)[0])
        order = [root]
        head = 0
        while head < len(order):
            order.extend(children[order[head]])
            head += 1
        order = np.asarray(order, dtype=np.int64)
        new_of_old = np.empty(k, dtype=np.int64)
        new_of_old[order] = np.arange(k)
        new_parent = np.where(parent[order] >= 0, new_of_old[np.maximum(parent[order], 0)], -1)
        names = [list(name)[i] for i in order]
        fn = np.asarray(face_node, dtype=np.int64)
        return cls(new_parent, names, new_of_old[fn] if len(fn) else fn), order

    @classmethod
    def flat(cls, n_faces: int, name: str | None = None) -> SceneGraph:
        """A single root node owning every face (a bare mesh)."""
        return cls([-1], [name], np.zeros(n_faces, dtype=np.int64))

    def __repr__(self) -> str:
        return f"SceneGraph({self.n_nodes} nodes, depth {self.max_depth}, {len(self.face_node)} faces)"

    # ------------------------------------------------------------------ structure
    @property
    def n_nodes(self) -> int:
        return len(self.parent)

    @cached_property
    def depth(self) -> np.ndarray:
        """(k,) int: depth of every node, 0 for the root."""
        d = np.zeros(self.n_nodes, dtype=np.int64)
        for i in range(1, self.n_nodes):  # topological order: parent already set
            d[i] = d[self.parent[i]] + 1
        return _readonly(d)

    @property
    def max_depth(self) -> int:
        return int(self.depth.max()) if self.n_nodes else 0

    @cached_property
    def _children(self) -> list[np.ndarray]:
        order = np.argsort(self.parent, kind="stable")
        p = self.parent[order]
        bounds = np.searchsorted(p, np.arange(self.n_nodes + 1))
        return [order[bounds[i] : bounds[i + 1]] for i in range(self.n_nodes)]

    def children(self, node: int) -> np.ndarray:
        """Children of ``node`` in index order."""
        return self._children[node]

    def ancestors(self, node: int, include_self: bool = False) -> list[int]:
        """Ancestors of ``node`` from its parent up to the root."""
        out = [node] if include_self else []
        p = int(self.parent[node])
        while p >= 0:
            out.append(p)
            p = int(self.parent[p])
        return out

    @cached_property
    def is_leaf(self) -> np.ndarray:
        """(k,) bool."""
        leaf = np.ones(self.n_nodes, dtype=bool)
        leaf[self.parent[self.parent >= 0]] = False
        return _readonly(leaf)

    def leaves(self) -> np.ndarray:
        return np.flatnonzero(self.is_leaf)

    @cached_property
    def ancestor_matrix(self) -> np.ndarray:
        """(k, k) bool: ``A[a, n]`` is True when ``a`` is ``n`` or an ancestor of ``n``."""
        k = self.n_nodes
        a = np.zeros((k, k), dtype=bool)
        a[np.arange(k), np.arange(k)] = True
        for i in range(1, k):
            a[:, i] |= a[:, self.parent[i]]
        return _readonly(a)

    def subtree_sum(self, values: np.ndarray) -> np.ndarray:
        """Sum a per-node quantity over every node's subtree (vectorised bottom-up pass).

        Parameters
        ----------
        values : (k, ...) array

        Returns
        -------
        (k, ...) array
        """
        v = np.asarray(values)
        out = v.astype(np.float64 if v.dtype.kind == "f" else np.int64, copy=True)
        depth = self.depth
        # one vectorised step per tree level, deepest first
        for d in range(self.max_depth, 0, -1):
            nodes = np.flatnonzero(depth == d)
            out += geometry.scatter_add(self.parent[nodes], out[nodes], len(out)).astype(out.dtype)
        return out

    @cached_property
    def own_face_count(self) -> np.ndarray:
        """(k,) int: faces owned directly by each node."""
        return _readonly(np.bincount(self.face_node, minlength=self.n_nodes).astype(np.int64))

    @cached_property
    def face_count(self) -> np.ndarray:
        """(k,) int: faces in each node's subtree."""
        return _readonly(self.subtree_sum(self.own_face_count))

    def subtree_area(self, face_areas: np.ndarray) -> np.ndarray:
        """(k,) float: surface area of each node's subtree."""
        own = np.bincount(self.face_node, weights=face_areas, minlength=self.n_nodes)
        return self.subtree_sum(own)

    def faces_of(self, node: int) -> np.ndarray:
        """Indices of the faces in ``node``'s subtree (the node's geometry, Sec. 4)."""
        return np.flatnonzero(self.ancestor_matrix[node][self.face_node])

    def face_depth_path(self, face_index: np.ndarray | None = None) -> np.ndarray:
        """Depth of the owning node of each face."""
        fn = self.face_node if face_index is None else self.face_node[face_index]
        return self.depth[fn]

    # ------------------------------------------------------------------ checks
    def validate(self, n_faces: int | None = None, raise_: bool = True) -> list[str]:
        """Check the tree and the face ownership; return (or raise) the problems found."""
        problems = []
        k = self.n_nodes
        if k == 0:
            problems.append("the graph has no nodes")
        if len(self.name) != k:
            problems.append(f"name has {len(self.name)} entries, but the graph has {k} nodes")
        if k:
            problems += _tree_problems(self.parent)
            if not problems and k > 1:
                bad = np.flatnonzero(self.parent[1:] >= np.arange(1, k)) + 1
                if self.parent[0] != -1:
                    problems.append(f"node 0 must be the root, but its parent is {self.parent[0]}")
                if len(bad):
                    problems.append(
                        f"nodes are not in topological order: node {int(bad[0])} has parent "
                        f"{int(self.parent[bad[0]])} (use SceneGraph.from_parents)"
                    )
        fn = self.face_node
        if len(fn):
            out = (fn < 0) | (fn >= k)
            if out.any():
                bad_nodes = np.unique(fn[out])
                problems.append(
                    f"face_node has {int(out.sum())} faces pointing at node "
                    f"{', '.join(map(str, bad_nodes[:5].tolist()))}"
                    f"{' ...' if len(bad_nodes) > 5 else ''}, but the graph has {k} nodes"
                )
        if n_faces is not None and len(fn) != n_faces:
            problems.append(f"face_node has {len(fn)} entries, but the mesh has {n_faces} faces")
        if problems and raise_:
            raise ValidationError("SceneGraph", problems)
        return problems

    # ------------------------------------------------------------------ conversions
    def to_dict(self) -> dict:
        return {"parent": self.parent.tolist(), "name": list(self.name)}

    def describe(self, face_count: bool = True) -> str:
        """An indented text rendering of the tree (for logs and the CLI)."""
        lines = []

        def rec(n, indent):
            nm = self.name[n] if self.name[n] is not None else "<unnamed>"
            extra = f"  [{int(self.face_count[n])} faces]" if face_count else ""
            lines.append("  " * indent + str(nm) + extra)
            for c in self.children(n):
                rec(int(c), indent + 1)

        if self.n_nodes:
            rec(0, 0)
        return "\n".join(lines)


def _tree_problems(parent: np.ndarray) -> list[str]:
    """Problems that keep ``parent`` from describing one rooted tree."""
    k = len(parent)
    problems = []
    roots = np.flatnonzero(parent < 0)
    if len(roots) != 1:
        problems.append(f"a tree needs exactly one root (parent -1), found {len(roots)}")
    out = parent >= k
    if out.any():
        problems.append(
            f"node {int(np.flatnonzero(out)[0])} has parent {int(parent[out][0])}, "
            f"but the graph has {k} nodes"
        )
        return problems
    if len(roots) >= 1:
        # every node must reach a root without revisiting a node
        state = np.zeros(k, dtype=np.int8)  # 0 unknown, 1 reaches root
        state[roots] = 1
        for i in range(k):
            path = []
            j = i
            while j >= 0 and state[j] == 0:
                if j in path:
                    problems.append(f"the scene graph has a cycle through node {j}")
                    return problems
                path.append(j)
                j = int(parent[j])
            for q in path:
                state[q] = 1
    return problems


@dataclass(eq=False)
class Shape:
    """One model: a mesh, its scene graph, and where it came from.

    Attributes
    ----------
    id : str
        Stable identifier (in a workspace: derived from the source file's content hash).
    category : str or None
    mesh : Mesh
        In the canonical frame (see :mod:`partminer.geometry`).
    graph : SceneGraph
    source : str or None
        Path of the file it was read from.
    meta : dict
        Reader facts: ``to_file`` (4x4 canonical-to-file matrix, list of lists), ``up_axis``,
        ``dropped_faces`` counts, format, and so on.
    """

    id: str
    category: str | None
    mesh: Mesh
    graph: SceneGraph
    source: str | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __repr__(self) -> str:
        return (
            f"Shape({self.id!r}, category={self.category!r}, {self.mesh.n_faces} faces, "
            f"{self.graph.n_nodes} nodes)"
        )

    def validate(self, raise_: bool = True) -> list[str]:
        """Check mesh and graph together; the message names the source file."""
        problems = self.mesh.validate(raise_=False)
        problems += self.graph.validate(n_faces=self.mesh.n_faces, raise_=False)
        if problems and raise_:
            raise ValidationError(f"Shape {self.id!r} ({self.source})", problems)
        return problems

    def bare(self) -> Shape:
        """The same geometry with the scene graph collapsed into one root node."""
        return Shape(
            self.id,
            self.category,
            self.mesh,
            SceneGraph.flat(self.mesh.n_faces),
            self.source,
            dict(self.meta),
        )
