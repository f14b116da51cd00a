"""Bottom-up grouping of a leaf labeling into a labeled scene graph (end of Sec. 5.2).

"Adjacent components with the same leaf label are first grouped together. Then, adjacent
groups with the same parent are grouped at the next level of the hierarchy, and so on."

Atoms are the maximal sets of faces with the same leaf label that are connected through shared
(welded) vertices — the connectivity that defines connected components, so a component whose
faces touch only at corners (a "polygon soup" export) is still one piece, see
:func:`face_vertex_adjacency` — or through *adjacent components* (pairs given by the caller;
see :func:`partminer.segmentation.mrf.component_graph` — components whose closest samples are
within a tolerance). Each atom becomes a leaf node labeled with its leaf label. Then, deepest
label level first, the current top nodes at that level whose parent label is the same and that
are adjacent (any face of one adjacent to any face of the other) are grouped under a new node
labeled with that parent label. The last level merges everything into one root. Every node
created is labeled, so every leaf has its full chain of labeled ancestors.

The loops run over hierarchy levels only; each level is one sparse connected-components call.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..analysis.hierarchy import CanonicalHierarchy
from ..errors import ValidationError
from ..scene import SceneGraph


def _components(n: int, edges: np.ndarray) -> np.ndarray:
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    if len(edges) == 0:
        return np.arange(n, dtype=np.int64)
    g = coo_matrix((np.ones(len(edges), dtype=np.int8), (edges[:, 0], edges[:, 1])), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    return lab.astype(np.int64)


def _relabel_by_first(ids: np.ndarray) -> np.ndarray:
    """Renumber group ids by the order of their first occurrence (determinism)."""
    _, first, inv = np.unique(ids, return_index=True, return_inverse=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    return rank[inv]


def face_vertex_adjacency(faces: np.ndarray, vertex_rep: np.ndarray | None = None) -> np.ndarray:
    """Pairs of faces that share a vertex, as a chain per vertex (not every pair).

    The faces around each (welded) vertex are joined in index order ``f1-f2, f2-f3, ...``: the
    same connectivity as all pairs with ``O(3 m)`` edges. Faces sharing an edge share its
    vertices, so this connects a superset of ``Mesh.face_adjacency``; its connected components
    are exactly ``Mesh.face_cc`` when ``vertex_rep`` is the welding map.

    Parameters
    ----------
    faces : (m, 3) int
    vertex_rep : (n,) int, optional
        Welding map (``geometry.weld_vertices``): vertex -> representative vertex.

    Returns
    -------
    (e, 2) int, ``u < v``, unique.
    """
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if vertex_rep is not None:
        f = np.asarray(vertex_rep, dtype=np.int64)[f]
    m = len(f)
    if m < 2:
        return np.zeros((0, 2), np.int64)
    v = f.ravel()
    fid = np.repeat(np.arange(m), 3)
    order = np.lexsort((fid, v))
    v, fid = v[order], fid[order]
    same = v[1:] == v[:-1]
    e = np.stack([fid[:-1][same], fid[1:][same]], axis=1)
    e = e[e[:, 0] != e[:, 1]]  # a face listing a vertex twice
    return np.unique(np.sort(e, axis=1), axis=0) if len(e) else np.zeros((0, 2), np.int64)


def group_labels(face_label: np.ndarray, hierarchy: CanonicalHierarchy,
                 face_adjacency: np.ndarray | None = None, face_cc: np.ndarray | None = None,
                 cc_adjacency: np.ndarray | None = None) -> tuple[SceneGraph, np.ndarray]:
    """Group a per-face leaf labeling bottom-up into a labeled scene graph.

    Parameters
    ----------
    face_label : (m,) int
        Hierarchy label id of each face (normally a leaf; an inner label works too and becomes
        a leaf node of the result).
    hierarchy : CanonicalHierarchy
    face_adjacency : (e, 2) int, optional
        Connected faces: faces sharing a welded vertex (:func:`face_vertex_adjacency`; what
        :class:`~partminer.segmentation.segmenter.HierarchicalSegmenter` passes) or an edge
        (``Mesh.face_adjacency``; then faces of one component that touch only at a corner are
        separate pieces).
    face_cc : (m,) int, optional
        Connected component of each face (needed with ``cc_adjacency``).
    cc_adjacency : (p, 2) int, optional
        Pairs of adjacent components.

    Returns
    -------
    graph : SceneGraph
        In topological order; node names are label names; node 0 is the root.
    node_label : (k,) int
        Hierarchy label id of every node (0 for the root).
    """
    lab = np.asarray(face_label, dtype=np.int64).reshape(-1)
    m = len(lab)
    L = hierarchy.n_labels
    if m and (lab.min() < 0 or lab.max() >= L):
        raise ValidationError("face labels", [f"must lie in 0..{L - 1}, found {lab.min()}..{lab.max()}"])
    edges = [np.zeros((0, 2), np.int64)]
    if face_adjacency is not None and len(face_adjacency):
        edges.append(np.asarray(face_adjacency, dtype=np.int64).reshape(-1, 2))
    if cc_adjacency is not None and len(cc_adjacency):
        if face_cc is None:
            raise ValidationError("grouping", ["cc_adjacency needs face_cc"])
        edges.append(_cc_pairs_to_face_edges(lab, np.asarray(face_cc, np.int64),
                                             np.asarray(cc_adjacency, np.int64).reshape(-1, 2)))
    E = np.concatenate(edges)
    E = E[E[:, 0] != E[:, 1]]

    # level 0: atoms = connected same-label faces
    same = lab[E[:, 0]] == lab[E[:, 1]]
    atom = _relabel_by_first(_components(m, E[same]))
    n_atoms = int(atom.max()) + 1 if m else 0
    atom_label = np.zeros(n_atoms, dtype=np.int64)
    atom_label[atom] = lab
    AE = np.unique(np.sort(atom[E], axis=1), axis=0) if len(E) else np.zeros((0, 2), np.int64)
    AE = AE[AE[:, 0] != AE[:, 1]]

    # nodes: parent list grown as we go; top[a] = current top node of atom a
    node_label = list(atom_label)
    node_parent = [-1] * n_atoms
    top = np.arange(n_atoms)
    depth = hierarchy.depth
    max_d = int(depth[atom_label].max()) if n_atoms else 0
    for d in range(max_d, 0, -1):
        tops = np.unique(top)
        tl = np.asarray(node_label)[tops]
        sel = depth[tl] == d
        if not sel.any():
            continue
        pl = hierarchy.parent[tl]
        idx_of = -np.ones(len(node_label), dtype=np.int64)
        idx_of[tops] = np.arange(len(tops))
        s_idx = np.flatnonzero(sel)
        local = -np.ones(len(tops), dtype=np.int64)
        local[s_idx] = np.arange(len(s_idx))
        if d == 1:  # every group under the root joins the one root
            grp = np.zeros(len(s_idx), dtype=np.int64)
        else:
            te = idx_of[top[AE]] if len(AE) else np.zeros((0, 2), np.int64)
            ok = sel[te[:, 0]] & sel[te[:, 1]] & (pl[te[:, 0]] == pl[te[:, 1]]) & (te[:, 0] != te[:, 1])
            grp = _components(len(s_idx), local[te[ok]])
            # number groups by their smallest atom, for a deterministic tree
            atoms_in = np.flatnonzero(sel[idx_of[top]])
            first_atom = np.full(len(s_idx), n_atoms, dtype=np.int64)
            np.minimum.at(first_atom, local[idx_of[top[atoms_in]]], atoms_in)
            g_first = np.full(int(grp.max()) + 1, n_atoms, dtype=np.int64)
            np.minimum.at(g_first, grp, first_atom)
            rank = np.empty(len(g_first), dtype=np.int64)
            rank[np.argsort(g_first, kind="stable")] = np.arange(len(g_first))
            grp = rank[grp]
        n_new = int(grp.max()) + 1
        base = len(node_label)
        g_label = np.zeros(n_new, dtype=np.int64)
        g_label[grp] = pl[s_idx]
        node_label.extend(g_label.tolist())
        node_parent.extend([-1] * n_new)
        for t, g in zip(tops[s_idx].tolist(), grp.tolist()):  # per node, not per face
            node_parent[t] = base + g
        moved = idx_of[top]
        hit = sel[moved]
        top = np.where(hit, base + grp[np.maximum(local[moved], 0)], top)

    node_label = np.asarray(node_label, dtype=np.int64)
    node_parent = np.asarray(node_parent, dtype=np.int64)
    face_node = atom.copy()
    # the root: the node made at level 1, else a new one; atoms labeled root itself (faces the
    # labeling leaves at the root) are owned by the root directly
    roots = np.flatnonzero((node_parent < 0) & (node_label == 0) & (np.arange(len(node_label)) >= n_atoms))
    if len(roots):
        root = int(roots[0])
    else:
        root = len(node_label)
        node_label = np.append(node_label, 0)
        node_parent = np.append(node_parent, -1)
    at_root = np.zeros(len(node_label), dtype=bool)
    at_root[:n_atoms] = atom_label == 0
    face_node = np.where(at_root[face_node], root, face_node)
    orphan = (node_parent < 0) & (np.arange(len(node_label)) != root) & ~at_root
    node_parent[orphan] = root
    keep = ~at_root
    new_id = np.cumsum(keep) - 1
    node_parent = np.where(node_parent[keep] >= 0, new_id[np.maximum(node_parent[keep], 0)], -1)
    node_label = node_label[keep]
    face_node = new_id[face_node]
    names = [hierarchy.labels[i] for i in node_label]
    graph, order = SceneGraph.from_parents(node_parent, names, face_node)
    return graph, node_label[order]


def _cc_pairs_to_face_edges(lab: np.ndarray, face_cc: np.ndarray, cc_pairs: np.ndarray) -> np.ndarray:
    """One representative face edge per (component, label) pair of adjacent components.

    Two adjacent components ``c1, c2`` connect every label piece of ``c1`` with every label
    piece of ``c2`` (components normally carry one label each, so this is small).
    """
    m = len(lab)
    if m == 0 or len(cc_pairs) == 0:
        return np.zeros((0, 2), np.int64)
    n_lab = int(lab.max()) + 1
    key = face_cc * n_lab + lab
    ukey, rep = np.unique(key, return_index=True)  # one face per (cc, label)
    rep_cc = ukey // n_lab
    order = np.argsort(rep_cc, kind="stable")
    rep_cc, rep = rep_cc[order], rep[order]
    n_cc = int(face_cc.max()) + 1
    start = np.searchsorted(rep_cc, np.arange(n_cc), side="left")
    cnt = np.bincount(rep_cc, minlength=n_cc)
    a, b = cc_pairs[:, 0], cc_pairs[:, 1]
    ok = (a >= 0) & (a < n_cc) & (b >= 0) & (b < n_cc)
    a, b = a[ok], b[ok]
    na, nb = cnt[a], cnt[b]
    tot = na * nb
    pair = np.repeat(np.arange(len(a)), tot)
    off = np.arange(tot.sum()) - np.repeat(np.cumsum(tot) - tot, tot)
    ia = off // nb[pair]
    ib = off % nb[pair]
    return np.stack([rep[start[a[pair]] + ia], rep[start[b[pair]] + ib]], axis=1)
