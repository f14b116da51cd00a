"""Headless renders of a mesh coloured per face by a label array.

Each view is an orthographic projection rasterized by a vectorised numpy z-buffer
(:func:`rasterize`: the nearest face through every pixel centre, 2x supersampled and averaged
for smooth edges), flat-shaded with a two-sided Lambert term (artist meshes have inconsistent
winding, so ``|n . l|``, :func:`lambert`). matplotlib (Agg, no pyplot) only lays out the view
images, titles and the legend. A depth-sorted ``PolyCollection`` (painter's algorithm) and
mplot3d's ``Poly3DCollection`` were measured too and are slower (Agg draws polygons one by one):
50k faces, three 300 px views to PNG, one core: 0.52 s here, 1.5 s painter's, 0.93 s mplot3d;
200k faces: 1.4 s, 4.1 s, 3.9 s (``benchmarks/bench_viz.py``, ``docs/viz.md``).
The z-buffer is also exact where a painter's sort is not (intersecting or long thin faces).

Conventions
-----------
* Canonical frame (:mod:`partminer.geometry`): +Y up, +Z front. A :class:`View` is a camera
  direction given by ``azimuth`` (degrees around +Y, 0 = looking at the front from +Z, 90 = from
  +X) and ``elevation`` (degrees above the horizontal plane); the screen's up follows +Y (for a
  view from straight above it follows -Z, so the front is at the bottom of the image).
* Colours come from :func:`label_colors`: label ``i`` gets ``PALETTE[i % len(PALETTE)]``; label
  ``-1`` (unknown / unlabeled) gets :data:`UNKNOWN_COLOR`. Colouring by hierarchy label ids gives
  the same colour to a label in every picture of a report (hierarchy plot included).
* :func:`project`, :func:`lambert`, :func:`label_colors`, :func:`rasterize` and
  :func:`render_view` are pure numpy; the figure functions import matplotlib lazily (the
  ``partminer[viz]`` extra, see :func:`require_matplotlib`).
"""

from __future__ import annotations

import io
import logging
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)

#: 20 distinguishable colours (strong ones first: matplotlib's tab10, then tab20's light half)
PALETTE: tuple[str, ...] = (
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#bcbd22",
    "#17becf", "#7f7f7f", "#aec7e8", "#ffbb78", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94",
    "#f7b6d2", "#dbdb8d", "#9edae5", "#393b79",
)
#: colour of faces whose label is -1
UNKNOWN_COLOR = "#d9d9d9"
#: background of renders
BACKGROUND = "#ffffff"


def require_matplotlib():
    """Import matplotlib with the headless Agg back end, or say which extra to install.

    Raises
    ------
    ImportError
        Naming the ``partminer[viz]`` extra when matplotlib is not installed.
    """
    try:
        import matplotlib
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError(
            "partminer.viz needs matplotlib: install the viz extra, `pip install 'partminer[viz]'`"
        ) from e
    # Figures are built with matplotlib.figure.Figure + the Agg canvas directly, never pyplot,
    # so the global back end (and an interactive session's) is left alone.
    return matplotlib


def _hex_to_rgb(h: str) -> np.ndarray:
    h = h.lstrip("#")
    return np.array([int(h[i:i + 2], 16) for i in (0, 2, 4)], dtype=np.float64) / 255.0


_PALETTE_RGB = np.stack([_hex_to_rgb(c) for c in PALETTE])
_UNKNOWN_RGB = _hex_to_rgb(UNKNOWN_COLOR)


def label_colors(labels) -> np.ndarray:
    """RGB colour of each label id.

    Parameters
    ----------
    labels : (m,) int
        Label ids; ``-1`` (any negative) = unknown.

    Returns
    -------
    (m, 3) float
        In [0, 1].
    """
    lab = np.asarray(labels, dtype=np.int64).reshape(-1)
    out = _PALETTE_RGB[np.mod(lab, len(PALETTE))]
    out[lab < 0] = _UNKNOWN_RGB
    return out


def color_hex(label: int) -> str:
    """The palette colour of one label id as ``#rrggbb``."""
    return UNKNOWN_COLOR if label < 0 else PALETTE[label % len(PALETTE)]


@dataclass(frozen=True)
class View:
    """An orthographic camera direction (see the module docstring for the angles)."""

    azimuth: float
    elevation: float
    name: str = ""

    def basis(self) -> np.ndarray:
        """(3, 3) float: rows = screen right, screen up, towards the camera."""
        az, el = np.deg2rad(self.azimuth), np.deg2rad(self.elevation)
        c = np.array([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])
        up = np.array([0.0, 1.0, 0.0])
        if abs(c[1]) > 1 - 1e-9:  # straight above/below: screen up follows -Z (front at the bottom)
            up = np.array([0.0, 0.0, -1.0]) * np.sign(c[1])
        r = np.cross(up, c)
        r /= np.linalg.norm(r)
        u = np.cross(c, r)
        return np.stack([r, u, c])


#: the default views: three-quarter (front and the -X side, from above; with +Y up and +Z front
#: -X is the object's own right), side (from +X), front (from +Z), top (front at the bottom)
DEFAULT_VIEWS: tuple[View, ...] = (
    View(-35.0, 25.0, "3/4"),
    View(90.0, 0.0, "side"),
    View(0.0, 0.0, "front"),
    View(0.0, 90.0, "top"),
)


def _views(views) -> list[View]:
    if views is None:
        return list(DEFAULT_VIEWS)
    out = []
    for v in views:
        if isinstance(v, View):
            out.append(v)
        else:
            az, el = v
            out.append(View(float(az), float(el), f"{az:g}/{el:g}"))
    if not out:
        raise ValueError("at least one view is needed")
    return out


def project(vertices, view: View) -> tuple[np.ndarray, np.ndarray]:
    """Orthographic projection of points onto a view.

    Parameters
    ----------
    vertices : (n, 3) float
    view : View

    Returns
    -------
    xy : (n, 2) float
        Screen coordinates (right, up), same units as the input.
    depth : (n,) float
        Distance along the direction towards the camera (larger = nearer).
    """
    p = np.asarray(vertices, dtype=np.float64).reshape(-1, 3) @ view.basis().T
    return p[:, :2], p[:, 2]


def lambert(normals, view: View, ambient: float = 0.35) -> np.ndarray:
    """Two-sided Lambert intensity of faces under a head light tilted up-left of the camera.

    ``I = ambient + (1 - ambient) * |n . l|``; zero-length normals (degenerate faces) get
    ``ambient``.

    Parameters
    ----------
    normals : (m, 3) float
        Unit face normals.
    view : View
    ambient : float

    Returns
    -------
    (m,) float
        In [ambient, 1].
    """
    r, u, c = view.basis()
    light = c + 0.4 * u - 0.3 * r
    light /= np.linalg.norm(light)
    d = np.abs(np.asarray(normals, dtype=np.float64).reshape(-1, 3) @ light)
    return ambient + (1.0 - ambient) * np.clip(d, 0.0, 1.0)


def _mesh_arrays(mesh):
    """(vertices, faces, normals) of a Mesh, a Shape, or a (vertices, faces[, normals]) tuple."""
    if hasattr(mesh, "mesh"):  # Shape
        mesh = mesh.mesh
    if hasattr(mesh, "vertices") and hasattr(mesh, "faces"):
        v, f = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
        n = getattr(mesh, "face_normals", None)
    else:
        parts = list(mesh)
        v, f = np.asarray(parts[0], np.float64), np.asarray(parts[1], np.int64)
        n = parts[2] if len(parts) > 2 else None
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"expected (n, 3) vertices and (m, 3) faces, got {v.shape} and {f.shape}")
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"faces index vertices 0..{len(v) - 1}, found {f.min()}..{f.max()}")
    if n is None:
        from ..geometry import face_normals

        n = face_normals(v, f)
    return v, f, np.asarray(n, np.float64)


def rasterize(xy, depth, faces, width: int, height: int, chunk: int = 1 << 18) -> np.ndarray:
    """Z-buffer rasterization: the nearest face seen through every pixel centre.

    Pixel ``(row i, col j)`` has its centre at ``(j + 0.5, height - i - 0.5)`` in the screen
    coordinates ``xy`` (x right, y up, in pixels; row 0 is the top of the image). A pixel centre
    belongs to a triangle when its three barycentric weights are ``>= -1e-9`` (shared edges leave
    no cracks); its depth is the barycentric interpolation of the vertex depths; the largest depth
    wins (nearest to the camera); ties go to the higher face index. Triangles seen edge-on cover
    no pixel.

    Vectorised: barycentric weights and depth are affine in the pixel centre, so each face gets
    a (3, 3) coefficient matrix once; every (face, pixel of its clipped bounding box) pair is a
    candidate, evaluated in chunks of about ``chunk`` candidates (small arrays stay in cache);
    the z-buffer is ``np.maximum.at`` of the covered fragments' depths, then the face of each
    pixel ``np.maximum.at`` of the face indices of the fragments at that depth.

    Parameters
    ----------
    xy : (n, 2) float
        Vertex positions in pixel units.
    depth : (n,) float
        Vertex depths (larger = nearer).
    faces : (m, 3) int
    width, height : int
    chunk : int

    Returns
    -------
    (height, width) int64
        Face index per pixel, ``-1`` where no face is seen.
    """
    xy = np.asarray(xy, np.float64)
    depth = np.asarray(depth, np.float64)
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    fbuf = np.full(height * width, -1, np.int64)
    if len(faces) == 0 or width <= 0 or height <= 0:
        return fbuf.reshape(height, width)
    zbuf = np.full(height * width, -np.inf)
    P = xy[faces]  # (m, 3, 2)
    Z = depth[faces]
    # pixel-centre index ranges of the bounding boxes (col j: centre j + 0.5; y = height - i - 0.5)
    j0 = np.clip(np.ceil(P[..., 0].min(1) - 0.5), 0, width).astype(np.int64)
    j1 = np.clip(np.floor(P[..., 0].max(1) - 0.5), -1, width - 1).astype(np.int64)
    i0 = np.clip(np.ceil(height - 0.5 - P[..., 1].max(1)), 0, height).astype(np.int64)
    i1 = np.clip(np.floor(height - 0.5 - P[..., 1].min(1)), -1, height - 1).astype(np.int64)
    nw, nh = np.maximum(j1 - j0 + 1, 0), np.maximum(i1 - i0 + 1, 0)
    a = P[:, 0]
    e1, e2 = P[:, 1] - a, P[:, 2] - a
    area2 = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    ok = (nw > 0) & (nh > 0) & (np.abs(area2) > 1e-12)
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return fbuf.reshape(height, width)
    # affine coefficients (x, y, 1) of b1, b2 (Cramer's rule) and of the depth, per face
    inv = 1.0 / area2[idx]
    ax_, ay_ = a[idx, 0], a[idx, 1]
    k1 = np.stack([e2[idx, 1], -e2[idx, 0], ay_ * e2[idx, 0] - ax_ * e2[idx, 1]], 1) * inv[:, None]
    k2 = np.stack([-e1[idx, 1], e1[idx, 0], ax_ * e1[idx, 1] - ay_ * e1[idx, 0]], 1) * inv[:, None]
    z0 = Z[idx, 0]
    kz = k1 * (Z[idx, 1] - z0)[:, None] + k2 * (Z[idx, 2] - z0)[:, None]
    kz[:, 2] += z0
    K = np.ascontiguousarray(np.concatenate([k1, k2, kz], 1).T)  # (9, p)
    count = (nw * nh)[idx]
    jj, ii, ww = j0[idx], i0[idx], nw[idx]
    csum = np.cumsum(count)
    # face ranges whose candidates add up to about `chunk` (a huge face is a chunk alone)
    cuts = np.unique(np.searchsorted(csum, np.arange(chunk, csum[-1], chunk), side="right"))
    starts, ends = np.r_[0, cuts], np.r_[cuts, len(idx)]
    frags = []
    for s, e in zip(starts.tolist(), ends.tolist()):
        if s >= e:
            continue
        cnt = count[s:e]
        # np.repeat of the per-face rows (contiguous) is much faster than a fancy gather
        off = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        w = np.repeat(ww[s:e], cnt)
        col = np.repeat(jj[s:e], cnt) + off % w
        row = np.repeat(ii[s:e], cnt) + off // w
        x = col + 0.5
        y = (height - 0.5) - row
        k = np.repeat(K[:, s:e], cnt, axis=1)
        b1 = k[0] * x + k[1] * y + k[2]
        b2 = k[3] * x + k[4] * y + k[5]
        inside = (b1 >= -1e-9) & (b2 >= -1e-9) & (b1 + b2 <= 1 + 1e-9)
        if not inside.any():
            continue
        z = (k[6] * x + k[7] * y + k[8])[inside]
        pix = (row * width + col)[inside]
        fid = np.repeat(idx[s:e], cnt)[inside]
        np.maximum.at(zbuf, pix, z)
        frags.append((pix, z, fid))
    if frags:
        # winners: fragments at their pixel's nearest depth; ties go to the higher face index
        pix, z, fid = (np.concatenate(c) for c in zip(*frags))
        win = z >= zbuf[pix]
        np.maximum.at(fbuf, pix[win], fid[win])
    return fbuf.reshape(height, width)


def render_view(mesh, face_rgb, view: View, width: int, height: int | None = None,
                shade: bool = True, supersample: int = 2, extent: float | None = None,
                center=None, background=BACKGROUND) -> np.ndarray:
    """Pixels of one view of a mesh (orthographic, z-buffered, flat-shaded faces).

    Parameters
    ----------
    mesh : Mesh, Shape or (vertices (n, 3), faces (m, 3))
    face_rgb : (m, 3) float
        Base colour of every face in [0, 1].
    view : View
    width, height : int
        Image size in pixels (height defaults to width).
    shade : bool
        Multiply colours by :func:`lambert`; ``False`` gives the exact base colours.
    supersample : int
        Rasterize at this many samples per pixel side and average (anti-aliased edges); interior
        pixels keep their face colour exactly.
    extent : float, optional
        Half-width of the square of screen space shown (default: fits the projected mesh with a
        4% margin; the longer image side spans ``2 * extent``).
    center : (2,) float, optional
        Screen point at the image centre (default: the projected bounding-box centre).
    background : colour

    Returns
    -------
    (height, width, 3) uint8
    """
    v, f, n = _mesh_arrays(mesh)
    rgb = np.asarray(face_rgb, dtype=np.float64).reshape(-1, 3)
    if len(rgb) != len(f):
        raise ValueError(f"face_rgb has {len(rgb)} rows for {len(f)} faces")
    height = width if height is None else int(height)
    width, ss = int(width), max(int(supersample), 1)
    xy, depth = project(v, view)
    if len(xy):
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        c = (lo + hi) / 2 if center is None else np.asarray(center, float)
        h = (hi - lo).max() / 2 * 1.04 if extent is None else float(extent)
    else:
        c, h = np.zeros(2), 1.0
    h = max(h, 1e-12)
    W, H = width * ss, height * ss
    scale = max(W, H) / (2 * h)  # pixels per screen unit
    pix = (xy - c) * scale + np.array([W / 2, H / 2])
    face_img = rasterize(pix, depth, f, W, H)
    if shade:
        rgb = rgb * lambert(n, view)[:, None]
    bg = _hex_to_rgb(background) if isinstance(background, str) else np.asarray(background, float)
    table = np.vstack([np.clip(rgb, 0, 1), bg[None]])  # index -1 -> background
    img = table[face_img]
    if ss > 1:
        img = img.reshape(height, ss, width, ss, 3).mean(axis=(1, 3))
    return np.round(img * 255).astype(np.uint8)


def draw_mesh(ax, mesh, face_rgb, view: View, shade: bool = True, pixels: int | None = None,
              **kwargs):
    """Draw one view of a mesh into a matplotlib axes (an image from :func:`render_view`).

    Parameters
    ----------
    ax : matplotlib Axes
    mesh, face_rgb, view, shade
        See :func:`render_view`.
    pixels : int, optional
        Image width and height (default: the axes' size in pixels).
    **kwargs
        More :func:`render_view` arguments (``supersample``, ``extent``, ``center``).

    Returns
    -------
    (H, W, 3) uint8
        The image drawn.
    """
    if pixels is None:
        bb = ax.get_window_extent()
        w, h = max(round(bb.width), 1), max(round(bb.height), 1)
    else:
        w = h = int(pixels)
    img = render_view(mesh, face_rgb, view, w, h, shade=shade, **kwargs)
    ax.imshow(img, interpolation="nearest", extent=(0, w, 0, h), aspect="equal")
    ax.set_xlim(0, w)
    ax.set_ylim(0, h)
    ax.set_axis_off()
    return img


def face_labels_of_nodes(graph, node_label) -> np.ndarray:
    """(m,) label of every face = label of the deepest node owning it (``graph.face_node``)."""
    nl = np.asarray(node_label, dtype=np.int64).reshape(-1)
    if len(nl) != graph.n_nodes:
        raise ValueError(f"node_label has {len(nl)} entries for {graph.n_nodes} nodes")
    return nl[np.asarray(graph.face_node, np.int64)]


def render_figure(mesh, face_label=None, label_names=None, views=None, size: float = 3.0,
                  shade: bool = True, legend: bool = True, title: str | None = None,
                  view_titles: bool = True, dpi: int = 100):
    """A matplotlib Figure with one panel per view and a legend of the labels present.

    Parameters
    ----------
    mesh : Mesh, Shape or (vertices, faces)
    face_label : (m,) int, optional
        Label id per face (``-1`` unknown); default: all faces label 0.
    label_names : sequence of str or dict int -> str, optional
        Names for the legend (default: the label ids).
    views : sequence of View or (azimuth, elevation), optional
        Default :data:`DEFAULT_VIEWS`.
    size : float
        Inches per panel.
    shade : bool
        See :func:`render_view`.
    legend : bool
    title : str, optional
    view_titles : bool
        Write each view's name above its panel.
    dpi : int
        Each panel is rendered at ``size * dpi`` pixels square.

    Returns
    -------
    matplotlib.figure.Figure
    """
    require_matplotlib()
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    v, f, n = _mesh_arrays(mesh)
    lab = np.zeros(len(f), np.int64) if face_label is None else np.asarray(face_label, np.int64).reshape(-1)
    if len(lab) != len(f):
        raise ValueError(f"face_label has {len(lab)} entries for {len(f)} faces")
    vs = _views(views)
    present = np.unique(lab)
    # rows of legend entries under the panels (3 columns per panel)
    ncol = max(1, 3 * len(vs))
    legend_rows = int(np.ceil(len(present) / ncol)) if legend else 0
    legend_h = 0.22 * legend_rows + (0.1 if legend_rows else 0.0)
    title_h = 0.35 if title else 0.0
    view_h = 0.22 if view_titles else 0.0
    W, H = size * len(vs), size + legend_h + title_h + view_h
    fig = Figure(figsize=(W, H), dpi=dpi, facecolor=BACKGROUND)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    rgb = label_colors(lab)
    bottom = legend_h / H
    px = round(size * dpi)
    for i, view in enumerate(vs):
        ax = fig.add_axes([i / len(vs), bottom, 1 / len(vs), size / H])
        draw_mesh(ax, (v, f, n), rgb, view, shade=shade, pixels=px)
        if view_titles and view.name:
            fig.text((i + 0.5) / len(vs), (legend_h + size + 0.03) / H, view.name, ha="center",
                     va="bottom", fontsize=8, color="#555555")
    if title:
        fig.text(0.5, 1 - 0.05 / H, title, ha="center", va="top", fontsize=10)
    if legend and len(present):
        names = _name_lookup(label_names)
        handles = [Patch(facecolor=color_hex(int(l)), edgecolor="none",
                         label=names(int(l))) for l in present]
        fig.legend(handles=handles, loc="lower center", ncol=min(ncol, len(handles)), fontsize=7,
                   frameon=False, bbox_to_anchor=(0.5, 0.0), handlelength=1.0,
                   columnspacing=1.0, borderaxespad=0.1)
    return fig


def _name_lookup(label_names):
    if label_names is None:
        return lambda l: "unlabeled" if l < 0 else str(l)
    if isinstance(label_names, dict):
        return lambda l: label_names.get(l, "unlabeled" if l < 0 else str(l))
    seq = list(label_names)
    return lambda l: "unlabeled" if l < 0 else (seq[l] if l < len(seq) else str(l))


def figure_png(fig, dpi: int | None = None) -> bytes:
    """PNG bytes of a Figure (Agg)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi or fig.dpi, facecolor=fig.get_facecolor())
    return buf.getvalue()


def figure_array(fig) -> np.ndarray:
    """(H, W, 3) uint8 RGB pixels of a Figure drawn with Agg."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def render_png(mesh, face_label=None, **kwargs) -> bytes:
    """PNG bytes of :func:`render_figure` (same arguments)."""
    return figure_png(render_figure(mesh, face_label, **kwargs))


def render_image(mesh, face_label=None, **kwargs) -> np.ndarray:
    """(H, W, 3) uint8 pixels of :func:`render_figure` (same arguments)."""
    return figure_array(render_figure(mesh, face_label, **kwargs))


def render_shape(shape, node_label=None, label_names=None, **kwargs):
    """Figure of a Shape coloured by a label per scene-graph node.

    Parameters
    ----------
    shape : Shape
    node_label : (k,) int, optional
        Label of every node; each face takes the label of its deepest owning node. Default:
        the node's child-of-root ancestor (one colour per top-level part), named after the
        nodes.
    label_names : sequence of str or dict, optional
    **kwargs
        :func:`render_figure` arguments.
    """
    g = shape.graph
    if node_label is None:
        top = np.arange(g.n_nodes)
        par = np.asarray(g.parent)
        for i in range(1, g.n_nodes):  # topological order: parents first
            if par[i] > 0:
                top[i] = top[par[i]]
        node_label = top
        if label_names is None:
            label_names = {int(i): (g.name[i] or f"node {i}") for i in np.unique(top)}
    kwargs.setdefault("title", f"{shape.id}")
    return render_figure(shape.mesh, face_labels_of_nodes(g, node_label), label_names, **kwargs)


__all__ = [
    "DEFAULT_VIEWS",
    "PALETTE",
    "UNKNOWN_COLOR",
    "View",
    "color_hex",
    "draw_mesh",
    "face_labels_of_nodes",
    "figure_array",
    "figure_png",
    "label_colors",
    "lambert",
    "project",
    "render_figure",
    "render_image",
    "render_png",
    "render_shape",
    "require_matplotlib",
]
