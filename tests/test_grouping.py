"""Bottom-up grouping (Sec. 5.2): exact trees on hand-made labelings."""

from __future__ import annotations

import numpy as np

from partminer.segmentation.grouping import group_labels

from ._seg_toy import HIER

# five components of two faces each: body, tire, rim, tire, rim
FACE_CC = np.repeat(np.arange(5), 2)
ADJ = np.array([[0, 1], [2, 3], [4, 5], [6, 7], [8, 9]])  # faces sharing edges (within a CC)
CC_ADJ = np.array([[1, 2], [3, 4], [0, 1], [0, 3]])  # tire-rim, tire-rim, body-tire x2


def test_two_wheels_and_a_body():
    lab = np.repeat([1, 3, 4, 3, 4], 2)
    g, nl = group_labels(lab, HIER, ADJ, FACE_CC, CC_ADJ)
    assert g.parent.tolist() == [-1, 0, 0, 0, 2, 2, 3, 3]
    assert list(g.name) == ["root", "body", "wheel", "wheel", "tire", "rim", "tire", "rim"]
    assert nl.tolist() == [0, 1, 2, 2, 3, 4, 3, 4]
    assert g.face_node.tolist() == [1, 1, 4, 4, 5, 5, 6, 6, 7, 7]
    g.validate(10)


def test_non_adjacent_same_label_stay_apart_and_adjacent_merge():
    # the two tires touch each other (CC 1 - CC 3): one tire group; rims separate
    lab = np.repeat([1, 3, 4, 3, 4], 2)
    g, nl = group_labels(lab, HIER, ADJ, FACE_CC, np.vstack([CC_ADJ, [[1, 3]]]))
    # tire+tire merge at leaf level; the wheel group then holds the tire group and both rims
    assert list(g.name) == ["root", "body", "wheel", "tire", "rim", "rim"]
    assert g.parent.tolist() == [-1, 0, 0, 2, 2, 2]
    assert g.face_node.tolist() == [1, 1, 3, 3, 4, 4, 3, 3, 5, 5]


def test_without_adjacency_every_piece_is_its_own_node():
    lab = np.array([1, 1, 3, 4])
    g, nl = group_labels(lab, HIER)
    assert list(g.name) == ["root", "body", "body", "wheel", "wheel", "tire", "rim"]
    assert g.parent.tolist() == [-1, 0, 0, 0, 0, 3, 4]
    assert g.face_node.tolist() == [1, 2, 5, 6]


def test_faces_labeled_root_are_owned_by_the_root_and_inner_labels_are_leaves():
    lab = np.array([0, 0, 2, 2, 3])
    adj = np.array([[0, 1], [1, 2], [2, 3], [3, 4]])
    g, nl = group_labels(lab, HIER, adj)
    assert list(g.name) == ["root", "wheel", "wheel", "tire"]
    # faces 2,3 are a "wheel" leaf node; face 4's tire gets its own wheel parent
    # (groups merge only with nodes at the same level: the wheel leaf is one level up)
    assert g.parent.tolist() == [-1, 0, 0, 2]
    assert g.face_node.tolist() == [0, 0, 1, 1, 3]
    assert nl.tolist() == [0, 2, 2, 3]


def test_deterministic_and_single_label():
    lab = np.full(6, 1)
    adj = np.array([[0, 1], [1, 2], [3, 4], [4, 5]])
    g, nl = group_labels(lab, HIER, adj)
    assert list(g.name) == ["root", "body", "body"] and g.face_node.tolist() == [1, 1, 1, 2, 2, 2]
    g2, _ = group_labels(lab, HIER, adj)
    assert g2.parent.tolist() == g.parent.tolist()


# ---------------------------------------------------------------- polygon-soup components
def _sawtooth(x0, n, y=0.0):
    """A "soup" patch: n triangles along x whose consecutive faces share one vertex, no edge
    (the layout of car_00034.glb). One connected component, empty edge adjacency."""
    p = np.stack([x0 + np.arange(n + 1), np.full(n + 1, y), np.zeros(n + 1)], 1)
    q = np.stack([x0 + np.arange(n) + 0.5, np.full(n, y + 1.0), np.zeros(n)], 1)
    v = np.vstack([p, q])
    f = np.stack([np.arange(n), np.arange(1, n + 1), n + 1 + np.arange(n)], 1)
    return v, f


def _soup_mesh(patches):
    from partminer.scene import Mesh

    vs, fs, off = [], [], 0
    for x0, n in patches:
        v, f = _sawtooth(x0, n)
        vs.append(v)
        fs.append(f + off)
        off += len(v)
    return Mesh(np.vstack(vs), np.vstack(fs))


def test_face_vertex_adjacency_matches_naive_reference():
    from partminer.segmentation.grouping import face_vertex_adjacency

    rng = np.random.default_rng(0)
    faces = rng.integers(0, 12, size=(15, 3))
    faces[3] = [5, 5, 7]  # a face listing a vertex twice
    got = face_vertex_adjacency(faces)
    # naive: all pairs sharing a vertex -> connected components must agree; pairs ⊆ naive
    naive = {(i, j) for i in range(15) for j in range(i + 1, 15) if set(faces[i]) & set(faces[j])}
    assert {tuple(p) for p in got.tolist()} <= naive
    from scipy.sparse.csgraph import connected_components
    from scipy.sparse import coo_matrix

    def cc(pairs):
        p = np.array(sorted(pairs)).reshape(-1, 2)
        return connected_components(coo_matrix((np.ones(len(p)), (p[:, 0], p[:, 1])), shape=(15, 15)),
                                    directed=False)[1]

    a, b = cc(got.tolist()), cc(naive)
    assert (a[:, None] == a[None, :]).tolist() == (b[:, None] == b[None, :]).tolist()
    # exact chain on the sawtooth: consecutive faces share one vertex
    v, f = _sawtooth(0.0, 4)
    assert face_vertex_adjacency(f).tolist() == [[0, 1], [1, 2], [2, 3]]
    # welding map: two copies of vertex 0 merged
    assert face_vertex_adjacency([[0, 1, 2], [3, 4, 5]], vertex_rep=[0, 1, 2, 0, 4, 5]).tolist() == [[0, 1]]


def test_soup_components_give_one_node_per_adjacent_same_label_group():
    """car_00034: faces of a component touch only at corners and the patches are shifted
    slightly apart; grouping must give one node per adjacent group of same-label components
    (it gave one node per face: 3480 nodes for 3344 faces)."""
    from partminer.geometry import weld_vertices
    from partminer.segmentation import mrf
    from partminer.segmentation.grouping import face_vertex_adjacency

    gap = 0.01
    # body, body (touching: gap), tire, rim | far away: tire, rim
    patches = [(-2 - gap, 2), (0.0, 4), (4 + gap, 2), (6 + 2 * gap, 2), (20.0, 2), (22 + gap, 2)]
    lab_cc = np.array([1, 1, 3, 4, 3, 4])
    mesh = _soup_mesh(patches)
    assert mesh.n_components == 6 and len(mesh.face_adjacency) == 0
    lab = lab_cc[mesh.face_cc]
    _, _, _, cc_adj = mrf.component_graph(mesh.vertices, mesh.faces, mesh.face_cc, rng=0,
                                          adjacency_distance=0.02 * mesh.diagonal)
    assert cc_adj.tolist() == [[0, 1], [1, 2], [2, 3], [4, 5]]
    vadj = face_vertex_adjacency(mesh.faces, weld_vertices(mesh.vertices))
    g, nl = group_labels(lab, HIER, vadj, mesh.face_cc, cc_adj)
    assert g.describe(face_count=False) == "root\n  body\n  wheel\n    tire\n    rim\n  wheel\n    tire\n    rim"
    assert g.parent.tolist() == [-1, 0, 0, 0, 2, 2, 3, 3]
    assert nl.tolist() == [0, 1, 2, 2, 3, 4, 3, 4]
    assert g.face_node.tolist() == [1] * 6 + [4] * 2 + [5] * 2 + [6] * 2 + [7] * 2
    g.validate(mesh.n_faces)
    # edge adjacency alone (the old behaviour) splits every soup face into its own piece
    g_old, _ = group_labels(lab, HIER, mesh.face_adjacency, mesh.face_cc, cc_adj)
    assert g_old.n_nodes > g.n_nodes
