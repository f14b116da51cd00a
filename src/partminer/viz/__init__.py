"""partminer.viz: hierarchy plots, mesh renders and the HTML workspace report.

An optional extra (``pip install 'partminer[viz]'``, matplotlib): importing this package is
cheap and needs nothing; the functions import matplotlib (headless Agg) when called, and say
which extra to install when it is missing.

Modules: :mod:`~partminer.viz.render` (z-buffered per-face-label renders of meshes),
:mod:`~partminer.viz.hierarchy` (canonical-hierarchy and scene-graph pictures),
:mod:`~partminer.viz.report` (``partminer report``).
"""

from __future__ import annotations

_EXPORTS = {
    "render_figure": "render", "render_png": "render", "render_image": "render",
    "render_shape": "render", "render_view": "render", "label_colors": "render", "View": "render",
    "plot_hierarchy": "hierarchy", "plot_scene_graph": "hierarchy", "plot_tree": "hierarchy",
    "build_report": "report", "write_report": "report", "ReportConfig": "report",
}


def __getattr__(name):  # lazy: `import partminer.viz` never imports matplotlib
    mod = _EXPORTS.get(name)
    if mod is None:
        raise AttributeError(f"module 'partminer.viz' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(f".{mod}", __name__), name)


__all__ = list(_EXPORTS)
