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
