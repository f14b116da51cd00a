"""Tree pictures: a :class:`~partminer.analysis.hierarchy.CanonicalHierarchy` with the number of
parts carrying each label, and a (labeled) :class:`~partminer.scene.SceneGraph`.

Trees are drawn left to right: one row per leaf in depth-first order (children in index order),
every inner node vertically centred on its first and last child, one column per depth whose
width is that of its widest text (measured with matplotlib's text layout, so boxes never
overlap), and elbow connectors in the gaps. Node boxes take the palette colour of their label
(:func:`partminer.viz.render.color_hex`), so a label has the same colour in a hierarchy picture
and in the mesh renders of a report.
"""

from __future__ import annotations

import logging

import numpy as np

from .render import UNKNOWN_COLOR, color_hex, require_matplotlib

log = logging.getLogger(__name__)

#: inches per leaf row, gap between depth columns, padding inside a node box (inches)
ROW_H, COL_GAP, BOX_PAD = 0.30, 0.35, 0.05


def tree_layout(parent) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Rows and depths of a left-to-right tree drawing.

    Parameters
    ----------
    parent : (k,) int
        Parent of every node, ``-1`` for the single root; any order.

    Returns
    -------
    row : (k,) float
        Leaves get rows 0, 1, 2, ... in depth-first order; an inner node sits midway between its
        first and last child.
    depth : (k,) int
    order : list of int
        Nodes in depth-first pre-order.

    Raises
    ------
    ValueError
        When ``parent`` is not one rooted tree.
    """
    par = np.asarray(parent, dtype=np.int64).reshape(-1)
    k = len(par)
    roots = np.flatnonzero(par < 0)
    if k == 0 or len(roots) != 1 or (par >= k).any():
        raise ValueError(f"parent must describe one rooted tree, got {par.tolist()}")
    children: list[list[int]] = [[] for _ in range(k)]
    for i, p in enumerate(par.tolist()):
        if p >= 0:
            children[p].append(i)
    depth = np.zeros(k, np.int64)
    order: list[int] = []
    stack = [int(roots[0])]
    while stack:
        n = stack.pop()
        order.append(n)
        for c in reversed(children[n]):
            depth[c] = depth[n] + 1
            stack.append(c)
    if len(order) != k:
        raise ValueError(f"parent must describe one rooted tree (nodes unreachable from the root), "
                         f"got {par.tolist()}")
    row = np.zeros(k, np.float64)
    nxt = 0
    for n in order:  # pre-order: leaves numbered top to bottom
        if not children[n]:
            row[n] = nxt
            nxt += 1
    for n in reversed(order):  # post-order: parents after their children
        if children[n]:
            row[n] = (row[children[n][0]] + row[children[n][-1]]) / 2
    return row, depth, order


def _text_width_in(texts: list[str], fontsize: float) -> np.ndarray:
    from matplotlib.font_manager import FontProperties
    from matplotlib.textpath import TextToPath

    prop = FontProperties(size=fontsize)
    t2p = TextToPath()
    w = [t2p.get_text_width_height_descent(t, prop, ismath=False)[0] for t in texts]  # points
    return np.asarray(w, np.float64) / 72.0


def _lighten(hex_color: str, amount: float = 0.55) -> tuple[float, float, float]:
    from matplotlib.colors import to_rgb

    r = np.asarray(to_rgb(hex_color))
    return tuple(r + (1 - r) * amount)


def plot_tree(parent, texts, colors=None, title: str | None = None, fontsize: float = 8.0,
              dpi: int = 100):
    """A left-to-right picture of a tree with one text box per node.

    Parameters
    ----------
    parent : (k,) int
        ``-1`` for the root; any order.
    texts : sequence of str, length k
    colors : sequence of colour, length k, optional
        Edge colour of every box (its fill is a lighter tint). Default grey.
    title : str, optional
    fontsize : float
    dpi : int

    Returns
    -------
    matplotlib.figure.Figure
    """
    require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    texts = [str(t) for t in texts]
    row, depth, _ = tree_layout(parent)
    k = len(texts)
    if k != len(row):
        raise ValueError(f"{k} texts for {len(row)} nodes")
    colors = [UNKNOWN_COLOR] * k if colors is None else list(colors)
    width = _text_width_in(texts, fontsize) + 2 * BOX_PAD
    n_depth = int(depth.max()) + 1
    col_w = np.array([width[depth == d].max() for d in range(n_depth)])
    col_x = np.r_[0.0, np.cumsum(col_w + COL_GAP)[:-1]]  # left edge of every column (inches)
    n_rows = int(row.max()) + 1
    title_h = 0.35 if title else 0.0
    W = float(col_x[-1] + col_w[-1]) + 0.2
    H = n_rows * ROW_H + 0.2 + title_h
    fig = Figure(figsize=(W, H), dpi=dpi, facecolor="white")
    FigureCanvasAgg(fig)
    ax = fig.add_axes([0, 0, 1, 1])
    ax.set_xlim(-0.1, W - 0.1)
    ax.set_ylim(H - 0.1 - title_h, -0.1)  # rows downwards, in inches
    ax.set_axis_off()
    y = row * ROW_H + ROW_H / 2
    x0 = col_x[depth]
    par = np.asarray(parent, np.int64).reshape(-1)
    segs = []
    for c in range(k):
        p = int(par[c])
        if p < 0:
            continue
        xm = x0[c] - COL_GAP / 2
        segs.append([(x0[p] + width[p], y[p]), (xm, y[p]), (xm, y[c]), (x0[c], y[c])])
    if segs:
        from matplotlib.collections import LineCollection

        ax.add_collection(LineCollection(segs, colors="#888888", linewidths=0.8))
    bh = ROW_H * 0.78
    from matplotlib.patches import FancyBboxPatch

    for n in range(k):
        ax.add_patch(FancyBboxPatch((x0[n], y[n] - bh / 2), width[n], bh,
                                    boxstyle="round,pad=0,rounding_size=0.05",
                                    facecolor=_lighten(colors[n]), edgecolor=colors[n], linewidth=1.0))
        ax.text(x0[n] + BOX_PAD, y[n], texts[n], ha="left", va="center_baseline", fontsize=fontsize,
                color="#111111")
    if title:
        fig.text(0.5, 1 - 0.05 / H, title, ha="center", va="top", fontsize=fontsize + 2)
    return fig


def plot_hierarchy(hierarchy, counts: dict | None = None, title: str | None = None, **kwargs):
    """Picture of a canonical hierarchy, one box per label (``wheel (412)`` with counts).

    Parameters
    ----------
    hierarchy : CanonicalHierarchy
    counts : dict str -> int, optional
        Parts carrying each label (e.g. ``labels["label_name"].value_counts()``); labels missing
        from it show 0.
    title : str, optional
    **kwargs
        :func:`plot_tree` arguments.

    Returns
    -------
    matplotlib.figure.Figure
    """
    labels = list(hierarchy.labels)
    if counts is not None:
        counts = {str(k): int(v) for k, v in dict(counts).items()}
        texts = [f"{lab} ({counts.get(lab, 0)})" for lab in labels]
    else:
        texts = labels
    colors = [color_hex(i) for i in range(len(labels))]
    return plot_tree(hierarchy.parent, texts, colors, title=title, **kwargs)


def plot_scene_graph(graph, node_label=None, label_names=None, title: str | None = None,
                     face_counts: bool = True, **kwargs):
    """Picture of a scene graph: node names (``-`` when unnamed), labels and face counts.

    Parameters
    ----------
    graph : SceneGraph
    node_label : (k,) int, optional
        Label id of every node (``-1`` unknown: grey box, bare name); boxes then take the
        label's colour and the text ``name -> label``.
    label_names : sequence of str, optional
        Names of the label ids (e.g. ``hierarchy.labels``).
    title : str, optional
    face_counts : bool
        Append ``[N faces]`` (subtree face counts).
    **kwargs
        :func:`plot_tree` arguments.

    Returns
    -------
    matplotlib.figure.Figure
    """
    k = graph.n_nodes
    names = ["-" if n is None or n == "" else str(n) for n in graph.name]
    texts = list(names)
    colors = None
    if node_label is not None:
        nl = np.asarray(node_label, np.int64).reshape(-1)
        if len(nl) != k:
            raise ValueError(f"node_label has {len(nl)} entries for {k} nodes")
        ln = list(label_names) if label_names is not None else None

        def lname(l):
            return ln[l] if ln is not None and l < len(ln) else str(l)

        # unlabeled nodes (-1) keep their bare name; a label equal to the name is not repeated
        texts = [t if l < 0 or t == lname(int(l)) else f"{t} \u2192 {lname(int(l))}"
                 for t, l in zip(texts, nl)]
        colors = [color_hex(int(l)) for l in nl]
    if face_counts:
        fc = np.asarray(graph.face_count)
        texts = [f"{t} [{int(c)}]" for t, c in zip(texts, fc)]
    return plot_tree(graph.parent, texts, colors, title=title, **kwargs)


__all__ = ["plot_hierarchy", "plot_scene_graph", "plot_tree", "tree_layout"]
