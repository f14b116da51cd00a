"""Frozen dataclass configurations, one per stage.

Every field is documented; defaults are the paper's values where the paper gives one. Configs
serialise to plain dicts (``to_dict``) so that every run can write the config it used beside its
outputs, and load back with ``from_dict`` (unknown keys are an error, not silently ignored).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, TypeVar

from .errors import ConfigError

T = TypeVar("T", bound="StageConfig")


@dataclass(frozen=True)
class StageConfig:
    """Base class: dict round trip and range checks."""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls: type[T], d: dict[str, Any]) -> T:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(f"{cls.__name__}: unknown keys {unknown}; expected some of {sorted(names)}")
        return cls(**d)

    def replace(self: T, **changes: Any) -> T:
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class IngestConfig(StageConfig):
    """How model files are read into the canonical frame."""

    #: up axis of files that do not state one: "auto" (the format's convention: +Y for glTF,
    #: FBX/OBJ/COLLADA per their header, else +Y), or one of "+x", "+y", "+z", "-x", "-y", "-z"
    up_axis: str = "auto"
    #: vertex weld tolerance for connected components, relative to the bounding-box diagonal
    weld_tolerance: float = 1e-5
    #: refuse files with more faces than this (0 = no limit)
    max_faces: int = 2_000_000

    def __post_init__(self):
        if self.up_axis not in {"auto", "+x", "+y", "+z", "-x", "-y", "-z"}:
            raise ConfigError(f"up_axis must be auto or a signed axis like '+z', got {self.up_axis!r}")
        if not (0 < self.weld_tolerance < 0.1):
            raise ConfigError(f"weld_tolerance must be in (0, 0.1), got {self.weld_tolerance}")
        if self.max_faces < 0:
            raise ConfigError(f"max_faces must be >= 0, got {self.max_faces}")


@dataclass(frozen=True)
class SegmentationConfig(StageConfig):
    """Hierarchical mesh segmentation (Sec. 5): face classifier, MRF, grouping.

    Defaults are the paper's values where it states one (K, kappa1, kappa2, lambda_t); the
    rest are ours and documented in ``docs/segmentation.md``.
    """

    #: labeling unit: "cc" (connected components, Eq. ``eqn:mrfseg``), "face" (per-face MRF with
    #: the edge term after ``eqn:mrfseg``) or "auto" (cc when the mesh has at least
    #: ``auto_min_components`` components, else face)
    mode: str = "cc"
    #: meshes with fewer components than this are segmented per face in mode "auto"
    auto_min_components: int = 8
    # ---- classifier g (Sec. 5.1, App. B)
    #: training faces sampled per shape, area-weighted (without replacement, at most m)
    faces_per_shape: int = 1000
    #: maximum SGD epochs (Adam); early stopping on the validation faces
    epochs: int = 30
    #: epochs without validation improvement before stopping
    patience: int = 3
    batch_size: int = 512
    learning_rate: float = 1e-3
    weight_decay: float = 1e-5
    #: fraction of the training shapes held out for early stopping and the choice of lambda
    val_fraction: float = 0.15
    #: pseudo-count added to every allowed entry of the table A(a, b) before normalising
    #: (0 = the paper's plain co-counts)
    a_pseudocount: float = 0.0
    # ---- MRF (Eq. ``eqn:mrfseg``)
    #: K = min(k_max, ceil(k_fraction * N)) nearest components (CC mode) or face centroids
    k_max: int = 30
    k_fraction: float = 0.01
    #: K cap for the face-mode centroid graph (the paper's 30 costs seconds per 10k faces)
    face_k_max: int = 30
    #: the face-mode edge term: kappa1, kappa2, lambda_t for faces sharing an edge
    kappa1: float = 5.0
    kappa2: float = 2.5
    lambda_t: float = 10.0
    #: MRF weight lambda; None = chosen by cross-validation over ``lambda_grid`` during fit
    mrf_lambda: float | None = None
    lambda_grid: tuple[float, ...] = (0.0, 0.1, 0.3, 1.0, 3.0)
    #: gco needs integer energies: every term is multiplied by this and rounded
    cost_scale: float = 1000.0
    #: probabilities are clipped below at this before -ln (bounds the unary term)
    min_probability: float = 1e-6
    #: surface samples per connected component for component distances
    cc_samples: int = 24
    #: components whose closest samples are within this fraction of the bounding-box diagonal
    #: count as adjacent for bottom-up grouping
    adjacency_tolerance: float = 0.02
    # ---- large meshes
    #: face features are computed on at most this many faces (a subsample with every
    #: component represented); labels propagate to the other faces (see docs)
    max_feature_faces: int = 20000
    #: number of CPU threads torch may use (0 = torch's default)
    torch_threads: int = 0

    def __post_init__(self):
        if self.mode not in {"cc", "face", "auto"}:
            raise ConfigError(f"mode must be 'cc', 'face' or 'auto', got {self.mode!r}")
        for name in ("faces_per_shape", "epochs", "batch_size", "k_max", "face_k_max",
                     "cc_samples", "max_feature_faces"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not (0.0 <= self.val_fraction < 1.0):
            raise ConfigError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.mrf_lambda is not None and self.mrf_lambda < 0:
            raise ConfigError(f"mrf_lambda must be >= 0 or None, got {self.mrf_lambda}")
        if any(x < 0 for x in self.lambda_grid) or not self.lambda_grid:
            raise ConfigError(f"lambda_grid must be non-empty and >= 0, got {self.lambda_grid}")
        if self.cost_scale <= 0 or not (0 < self.min_probability < 1):
            raise ConfigError("cost_scale must be > 0 and min_probability in (0, 1)")
        if self.learning_rate <= 0 or self.a_pseudocount < 0:
            raise ConfigError("learning_rate must be > 0 and a_pseudocount >= 0")

    @classmethod
    def from_dict(cls, d):
        d = dict(d)
        if "lambda_grid" in d:
            d["lambda_grid"] = tuple(d["lambda_grid"])
        return super().from_dict.__func__(cls, d)
