"""A self-contained HTML report of a workspace (``partminer report WS``).

Sections, each present when its input exists:

``summary``
    shapes, nodes, faces, named and tagged nodes, rejected files.
``tags``
    the paper's Init/Final tag frequencies (Table ``tab:labelfrequency``): the percentage of
    shapes with at least one node carrying each tag in the input (Init, nodes table ``tag``)
    and after the analysis (Final: a node whose analysis label is the tag), as a table and a
    bar chart. Without an analysis, Init only.
``hierarchy``
    the canonical hierarchy (``WS/models/analysis/hierarchy.json``) with the number of parts
    carrying each label (``labels.parquet``), as :func:`~partminer.viz.hierarchy.plot_hierarchy`.
``shapes``
    renders of ``n`` training shapes (evenly spread over the sorted shape ids) coloured by their
    analysis label (each face takes the label of its deepest owning node), or by input tag when
    the workspace has not been analysed; each with its labeled scene graph (collapsed).
``segmented``
    with ``segmented=DIR``: renders of the first ``n`` segmentation results in DIR — GLB files
    as :meth:`~partminer.segmentation.segmenter.Segmentation.write_glb` writes them (node names
    = label names); faces are coloured by the label of their deepest node, with the colour of
    that label in the hierarchy picture.

Every picture is a PNG embedded as base64 (``data:image/png;base64,...``); the file needs
nothing else to be viewed. Colours: label id ``i`` of the canonical hierarchy has the palette
colour ``i`` everywhere (:func:`partminer.viz.render.color_hex`).
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .render import color_hex, figure_png, render_figure, render_shape, require_matplotlib

log = logging.getLogger(__name__)

#: section ids, in page order
SECTIONS = ("summary", "tags", "hierarchy", "shapes", "segmented")

_CSS = """
body{font-family:-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:24px auto;max-width:1150px;
color:#222;line-height:1.4;padding:0 12px}
h1{font-size:24px;margin-bottom:4px} h2{font-size:19px;border-bottom:1px solid #ddd;padding-bottom:4px;
margin-top:32px} h3{font-size:15px;margin:14px 0 4px}
.sub{color:#666;font-size:13px} table{border-collapse:collapse;font-size:13px;margin:8px 0}
td,th{border:1px solid #ddd;padding:3px 9px;text-align:left} th{background:#f4f4f4}
td.n{text-align:right;font-variant-numeric:tabular-nums}
img{max-width:100%;height:auto;display:block} .card{margin:10px 0 18px}
.note{color:#666;font-size:13px;font-style:italic} details summary{cursor:pointer;color:#1f5fa0;font-size:13px}
.sw{display:inline-block;width:10px;height:10px;margin-right:5px;vertical-align:baseline;border-radius:2px}
.scroll{overflow-x:auto} .scroll img{max-width:none}
"""


@dataclass
class ReportConfig:
    """What :func:`build_report` includes.

    Attributes
    ----------
    n : int
        Training shapes rendered (and segmentation results).
    views : tuple of (azimuth, elevation), optional
        Render views (default :data:`partminer.viz.render.DEFAULT_VIEWS`).
    size : float
        Inches per render panel (100 dpi).
    scene_graphs : bool
        Add each rendered shape's labeled scene graph (collapsed).
    max_graph_nodes : int
        Skip the scene-graph picture of a shape with more nodes than this.
    """

    n: int = 6
    views: tuple | None = None
    size: float = 2.6
    scene_graphs: bool = True
    max_graph_nodes: int = 150

    def to_dict(self) -> dict:
        return {"n": self.n, "views": None if self.views is None else [list(v) for v in self.views],
                "size": self.size, "scene_graphs": self.scene_graphs,
                "max_graph_nodes": self.max_graph_nodes}


# ---------------------------------------------------------------------------- html helpers
def png_data_uri(png: bytes) -> str:
    """``data:image/png;base64,...`` of PNG bytes."""
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def _img(fig, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="{png_data_uri(figure_png(fig))}">'


def _table(header: list[str] | None, rows: list[list], numeric: set[int] = frozenset()) -> str:
    h = "".join(f"<th>{html.escape(str(c))}</th>" for c in header or [])
    body = []
    for r in rows:
        cells = []
        for i, c in enumerate(r):
            cls = ' class="n"' if i in numeric else ""
            cells.append(f"<td{cls}>{c if isinstance(c, _Raw) else html.escape(str(c))}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    head = f"<tr>{h}</tr>" if h else ""
    return f"<table>{head}{''.join(body)}</table>"


class _Raw(str):
    """Table cell content that is already HTML."""


def _swatch(label: int) -> _Raw:
    return _Raw(f'<span class="sw" style="background:{color_hex(label)}"></span>')


# ---------------------------------------------------------------------------- data
def tag_frequencies(nodes, labels=None, tags: list[str] | None = None) -> dict[str, dict]:
    """Init/Final percentage of shapes with each tag (Table ``tab:labelfrequency``).

    Parameters
    ----------
    nodes : DataFrame
        Nodes table (``shape_id``, ``tag``).
    labels : DataFrame, optional
        ``labels.parquet`` of the analysis (``shape_id``, ``label_name``).
    tags : list of str, optional
        Tags to report (default: the tags in ``nodes``, sorted).

    Returns
    -------
    dict tag -> {"init": %, "final": % or None}
        Percentages of the number of shapes in ``nodes``, rounded to 0.01.
    """
    n_shapes = max(int(nodes["shape_id"].nunique()), 1)
    tagged = nodes[nodes["tag"].notna()]
    if tags is None:
        tags = sorted(tagged["tag"].unique().tolist())
    init = tagged.groupby("tag")["shape_id"].nunique().to_dict()
    final = labels.groupby("label_name")["shape_id"].nunique().to_dict() if labels is not None else None
    out = {}
    for t in tags:
        out[t] = {"init": round(100.0 * init.get(t, 0) / n_shapes, 2),
                  "final": None if final is None else round(100.0 * final.get(t, 0) / n_shapes, 2)}
    return out


def plot_tag_frequency(freq: dict, title: str | None = None, dpi: int = 100):
    """Horizontal bar chart of :func:`tag_frequencies` (Init, and Final when present)."""
    require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    tags = list(freq)
    init = np.array([freq[t]["init"] for t in tags], float)
    has_final = any(freq[t]["final"] is not None for t in tags)
    final = np.array([freq[t]["final"] or 0.0 for t in tags], float)
    h = 0.7 + 0.2 * max(len(tags), 1) * (1.5 if has_final else 1.0)
    fig = Figure(figsize=(6.0, h), dpi=dpi, facecolor="white")
    FigureCanvasAgg(fig)
    ax = fig.add_axes([0.2, 0.55 / h, 0.76, 1 - 0.7 / h])
    yy = np.arange(len(tags))
    bh = 0.4 if has_final else 0.7
    ax.barh(yy - (bh / 2 if has_final else 0), init, height=bh, color="#9ecae1", label="Init")
    if has_final:
        ax.barh(yy + bh / 2, final, height=bh, color="#3182bd", label="Final")
    ax.set_yticks(yy, tags, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlim(0, 100)
    ax.set_xlabel("% of shapes with the tag", fontsize=8)
    ax.tick_params(axis="x", labelsize=8)
    ax.grid(axis="x", color="#eeeeee")
    ax.set_axisbelow(True)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    ax.legend(fontsize=8, loc="lower right", frameon=False)
    if title:
        ax.set_title(title, fontsize=10)
    return fig


def _analysis(ws):
    """(hierarchy, labels DataFrame) of the workspace's analysis, or (None, None)."""
    import pandas as pd

    from ..analysis.hierarchy import CanonicalHierarchy

    d = ws.path / "models" / "analysis"
    if not (d / "hierarchy.json").is_file() or not (d / "labels.parquet").is_file():
        return None, None
    return CanonicalHierarchy.load(d / "hierarchy.json"), pd.read_parquet(d / "labels.parquet")


def pick_shapes(shape_ids: list[str], n: int) -> list[str]:
    """``n`` ids evenly spread over ``shape_ids`` (deterministic; all when there are fewer)."""
    if n <= 0 or not shape_ids:
        return []
    if n >= len(shape_ids):
        return list(shape_ids)
    return [shape_ids[i] for i in np.linspace(0, len(shape_ids) - 1, n).round().astype(int)]


def _node_labels(labels, shape_id: str, n_nodes: int) -> np.ndarray:
    rows = labels[labels["shape_id"] == shape_id]
    nl = np.full(n_nodes, -1, np.int64)
    node = rows["node"].to_numpy(np.int64)
    ok = (node >= 0) & (node < n_nodes)
    nl[node[ok]] = rows["label"].to_numpy(np.int64)[ok]
    return nl


def find_segmented(folder: Path) -> list[Path]:
    """Segmentation results in a folder: its ``*.glb`` files (recursively), sorted."""
    folder = Path(folder)
    if not folder.is_dir():
        from ..errors import WorkspaceError

        raise WorkspaceError(f"{folder}: no such segmentation output folder")
    return sorted(p for p in folder.rglob("*.glb") if p.is_file())


def segmented_face_labels(shape, label_names: list[str]) -> np.ndarray:
    """(m,) label id of every face of a segmentation GLB: its deepest node's name looked up in
    ``label_names`` (``-1`` where the name is not a label)."""
    index = {n: i for i, n in enumerate(label_names)}
    nl = np.array([index.get(n, -1) if n is not None else -1 for n in shape.graph.name], np.int64)
    return nl[np.asarray(shape.graph.face_node, np.int64)]


# ---------------------------------------------------------------------------- report
def build_report(workspace, segmented=None, config: ReportConfig | None = None,
                 title: str | None = None) -> str:
    """The HTML text of a workspace report (see the module docstring).

    Parameters
    ----------
    workspace : Workspace or path
    segmented : path, optional
        Folder with segmentation results (GLB files).
    config : ReportConfig, optional
    title : str, optional

    Returns
    -------
    str
        A complete HTML document; every section has ``id`` = its name in :data:`SECTIONS`.
    """
    require_matplotlib()
    from .. import __version__
    from ..workspace import Workspace
    from .hierarchy import plot_hierarchy, plot_scene_graph

    cfg = config or ReportConfig()
    ws = workspace if isinstance(workspace, Workspace) else Workspace.open(workspace)
    shapes = ws.shapes_table()
    nodes = ws.nodes_table()
    hier, labels = _analysis(ws)
    parts: list[str] = []
    title = title or f"partminer report: {ws.category} ({ws.path.name})"
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    parts.append(f"<h1>{html.escape(title)}</h1><div class='sub'>workspace {html.escape(str(ws.path))}"
                 f" &middot; partminer {__version__} &middot; {now}</div>")

    # ---- summary
    n_named = int(nodes["raw_name"].notna().sum()) if "raw_name" in nodes else 0
    n_tagged = int(nodes["tag"].notna().sum()) if "tag" in nodes else 0
    rows = [["category", ws.category], ["shapes", len(shapes)], ["nodes", len(nodes)],
            ["faces", int(shapes["n_faces"].sum()) if len(shapes) else 0],
            ["named nodes", n_named], ["tagged nodes", n_tagged],
            ["rejected files", len(ws.rejected())]]
    if len(shapes):
        rows.insert(3, ["nodes per shape (median, max)",
                        f"{int(shapes['n_nodes'].median())}, {int(shapes['n_nodes'].max())}"])
        rows.insert(5, ["scene-graph depth (max)", int(shapes["max_depth"].max())])
    if hier is not None:
        rows.append(["analysis labels (named by tags)",
                     f"{hier.n_labels - 1} ({sum(1 for l in hier.labels[1:] if not l.startswith('cluster_'))})"])
    parts.append("<section id='summary'><h2>Summary</h2>" + _table(None, rows, {1}) + "</section>")

    # ---- tags
    if n_tagged:
        d = ws.tag_dictionary()
        tag_list = list(d.tags) if d is not None else None
        freq = tag_frequencies(nodes, labels, tag_list)
        has_final = labels is not None
        hdr = ["tag", "Init %"] + (["Final %"] if has_final else [])
        lab_index = {n: i for i, n in enumerate(hier.labels)} if hier is not None else {}

        def tag_cell(t):  # the colour of the tag's label in the renders, when it has one
            if t in lab_index:
                return _Raw(_swatch(lab_index[t]) + html.escape(t))
            return t

        trows = [[tag_cell(t), f"{v['init']:.1f}"] + ([f"{v['final']:.1f}"] if has_final else [])
                 for t, v in freq.items()]
        note = "" if has_final else "<p class='note'>No analysis yet (run `partminer analyze`): Init only.</p>"
        parts.append("<section id='tags'><h2>Tag frequencies</h2><p class='sub'>Percentage of shapes "
                     "with at least one part carrying the tag: in the input scene graphs (Init) and "
                     "after the analysis (Final).</p>" + note + "<div style='display:flex;gap:24px;"
                     "align-items:flex-start'><div>" + _table(hdr, trows, {1, 2}) + "</div><div style="
                     "'flex:1'>" + _img(plot_tag_frequency(freq), "tag frequencies") + "</div></div></section>")

    # ---- hierarchy
    if hier is not None:
        counts = labels["label_name"].value_counts().to_dict()
        parts.append("<section id='hierarchy'><h2>Canonical hierarchy</h2><p class='sub'>"
                     f"{hier.n_labels} labels, {len(hier.leaves)} leaves; (N) = parts carrying the "
                     "label in the training shapes.</p><div class='scroll'>"
                     + _img(plot_hierarchy(hier, counts), "canonical hierarchy") + "</div></section>")

    # ---- training shapes
    ids = pick_shapes(ws.shape_ids(), cfg.n)
    if ids:
        tag_names = sorted(nodes["tag"].dropna().unique().tolist()) if n_tagged else []
        how = ("analysis label" if hier is not None else
               "input tag (no analysis yet)" if tag_names else "top-level scene-graph node")
        body = [(f"<section id='shapes'><h2>Training shapes</h2><p class='sub'>{len(ids)} of "
                 f"{len(shapes)} shapes, coloured by {how}.</p>")]
        for sid in ids:
            shape = ws.load_shape(sid)
            src = Path(shape.source).name if shape.source else sid
            if hier is not None:
                nl, names = _node_labels(labels, sid, shape.graph.n_nodes), hier.labels
            elif tag_names:
                rows_ = nodes[nodes["shape_id"] == sid].sort_values("node")
                ti = {t: i for i, t in enumerate(tag_names)}
                nl = np.full(shape.graph.n_nodes, -1, np.int64)
                nl[rows_["node"].to_numpy(np.int64)] = [ti.get(t, -1) if isinstance(t, str) else -1
                                                         for t in rows_["tag"]]
                names = tag_names
            else:
                nl, names = None, None
            fig = render_shape(shape, nl, names, views=cfg.views, size=cfg.size,
                               title=f"{src}  ({shape.mesh.n_faces} faces, {shape.graph.n_nodes} nodes)")
            card = [f"<div class='card'>{_img(fig, src)}"]
            if cfg.scene_graphs and shape.graph.n_nodes <= cfg.max_graph_nodes:
                g = plot_scene_graph(shape.graph, nl, names)
                card.append(f"<details><summary>scene graph of {html.escape(src)} (names \u2192 "
                            f"labels, [faces])</summary><div class='scroll'>{_img(g, 'scene graph')}"
                            "</div></details>")
            body.append("".join(card) + "</div>")
        parts.append("".join(body) + "</section>")

    # ---- segmented shapes
    if segmented is not None:
        from ..io import read

        files = find_segmented(Path(segmented))
        body = [(f"<section id='segmented'><h2>Segmented shapes</h2><p class='sub'>{len(files)} "
                 f"results in {html.escape(str(segmented))}; {min(len(files), cfg.n)} shown, "
                 "coloured by predicted leaf label.</p>")]
        if not files:
            body.append("<p class='note'>No GLB files found.</p>")
        names = list(hier.labels) if hier is not None else None
        for p in files[: cfg.n]:
            try:
                shape = read(p)
            except Exception as e:  # noqa: BLE001 - one unreadable result must not sink the report
                log.warning("report: cannot read %s: %s", p, e)
                body.append(f"<p class='note'>{html.escape(p.name)}: not readable ({html.escape(str(e))})</p>")
                continue
            lab_names = names
            if lab_names is None:  # no analysis: the labels are the names found in the results
                lab_names = sorted({n for n in shape.graph.name if n})
            fl = segmented_face_labels(shape, lab_names)
            fig = render_figure(shape.mesh, fl, lab_names, views=cfg.views, size=cfg.size,
                                title=f"{p.name}  ({shape.mesh.n_faces} faces, {shape.graph.n_nodes} nodes)")
            card = [f"<div class='card'>{_img(fig, p.name)}"]
            if cfg.scene_graphs and shape.graph.n_nodes <= cfg.max_graph_nodes:
                index = {n: i for i, n in enumerate(lab_names)}
                nl = np.array([index.get(n, -1) if n else -1 for n in shape.graph.name], np.int64)
                g = plot_scene_graph(shape.graph, nl, lab_names)
                card.append(f"<details><summary>labeled scene graph of {html.escape(p.name)}</summary>"
                            f"<div class='scroll'>{_img(g, 'scene graph')}</div></details>")
            body.append("".join(card) + "</div>")
        parts.append("".join(body) + "</section>")

    return ("<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'><title>"
            f"{html.escape(title)}</title><style>{_CSS}</style></head><body>\n"
            + "\n".join(parts) + "\n</body></html>\n")


def write_report(workspace, output=None, segmented=None, config: ReportConfig | None = None,
                 title: str | None = None) -> Path:
    """Write :func:`build_report` to ``output`` (default ``WS/report.html``) atomically, with a
    run record ``run_report.json`` beside it; return the path."""
    from ..runinfo import atomic_write_bytes, write_run_record
    from ..workspace import Workspace

    ws = workspace if isinstance(workspace, Workspace) else Workspace.open(workspace)
    out = Path(output) if output is not None else ws.path / "report.html"
    cfg = config or ReportConfig()
    text = build_report(ws, segmented=segmented, config=cfg, title=title)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out, text.encode("utf-8"))
    write_run_record(out.parent, "report", cfg.to_dict(), None, workspace=str(ws.path),
                     output=str(out), segmented=None if segmented is None else str(segmented))
    log.info("report written to %s (%d bytes)", out, len(text))
    return out


__all__ = [
    "SECTIONS",
    "ReportConfig",
    "build_report",
    "find_segmented",
    "pick_shapes",
    "plot_tag_frequency",
    "png_data_uri",
    "segmented_face_labels",
    "tag_frequencies",
    "write_report",
]
