"""partminer.synth: a procedural "online repository" with ground truth.

Nine categories (the paper's, Sec. 6) with ground-truth part grammars (``grammar``,
``categories``), procedural geometry (``geometry``), a population of authors with naming,
hierarchy and granularity habits (``authors``, ``structure``), and the driver that writes GLB/OBJ
files plus ground-truth sidecars (``generate``). Evaluation reads the ground truth only through
:func:`ground_truth`. See docs/synth.md.
"""

from __future__ import annotations

from .authors import PRESETS
from .categories import CATEGORIES, GRAMMARS
from .generate import (
                       GroundTruth,
                       SynthShape,
                       describe,
                       generate,
                       ground_truth,
                       make_shape,
                       measure_tags,
                       node_labels,
                       shape_name,
)

__all__ = [
                       "CATEGORIES",
                       "GRAMMARS",
                       "PRESETS",
                       "GroundTruth",
                       "SynthShape",
                       "describe",
                       "generate",
                       "ground_truth",
                       "make_shape",
                       "measure_tags",
                       "node_labels",
                       "shape_name",
]
