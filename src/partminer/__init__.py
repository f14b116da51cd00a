"""partminer: learn part dictionaries, canonical part hierarchies and hierarchical mesh
segmentation from the scene graphs of online 3D repositories.

Implements Yi, Guibas, Hertzmann, Kim, Su, Yumer, "Learning Hierarchical Shape Segmentation and
Labeling from Online Repositories", SIGGRAPH 2017.

The public API is re-exported here lazily, so ``import partminer`` stays cheap (torch and the
importers load on first use).
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

# public name -> module that defines it
_EXPORTS = {
    "Mesh": "partminer.scene",
    "SceneGraph": "partminer.scene",
    "Shape": "partminer.scene",
    "read": "partminer.io",
    "write_glb": "partminer.io",
    "Workspace": "partminer.workspace",
    "TagDictionary": "partminer.tags",
    "CanonicalHierarchy": "partminer.analysis.hierarchy",
    "PartAnalyzer": "partminer.analysis.em",
    "FaceClassifier": "partminer.segmentation.classifier",
    "HierarchicalSegmenter": "partminer.segmentation.segmenter",
    "Segmentation": "partminer.segmentation.segmenter",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str) -> Any:
    mod = _EXPORTS.get(name)
    if mod is None:
        raise AttributeError(f"module 'partminer' has no attribute {name!r}")
    return getattr(importlib.import_module(mod), name)
