"""Error and warning classes of partminer.

Every error raised on bad user input derives from :class:`PartminerError`. Errors about an input
file derive from :class:`IngestError`, whose message always starts with the file's path, so a batch
job can log ``str(err)`` and a reader knows which file and what is wrong with it.
"""

from __future__ import annotations

from pathlib import Path


class PartminerError(Exception):
    """Base class of every partminer error."""


class ConfigError(PartminerError, ValueError):
    """A configuration value or hyperparameter is out of its documented range."""


class ValidationError(PartminerError, ValueError):
    """A container (Mesh, SceneGraph, Shape, ...) is internally inconsistent.

    ``problems`` lists every inconsistency found, not only the first.
    """

    def __init__(self, what: str, problems: list[str]):
        self.what = what
        self.problems = list(problems)
        super().__init__(f"{what} is invalid: " + "; ".join(self.problems))


class NotFittedError(PartminerError, AttributeError):
    """An estimator was used before ``fit`` (or ``load``)."""


class WorkspaceError(PartminerError):
    """A workspace is missing, incomplete for the requested stage, or corrupt."""


class IngestError(PartminerError):
    """A model file cannot be read. The message names the file and the problem."""

    #: short machine-readable kind, stored in the workspace's rejection list
    kind = "ingest"

    def __init__(self, path: str | Path | None, problem: str):
        self.path = None if path is None else str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}" if self.path else problem)


class MissingFileError(IngestError, FileNotFoundError):
    kind = "missing"


class UnsupportedFormatError(IngestError):
    kind = "unsupported-format"


class CorruptFileError(IngestError):
    """Truncated, corrupt or otherwise unparsable file."""

    kind = "corrupt"


class DracoCompressedError(UnsupportedFormatError):
    """glTF using KHR_draco_mesh_compression, which the importer cannot decode."""

    kind = "draco"


class NoGeometryError(IngestError):
    kind = "no-geometry"


class InvalidGeometryError(IngestError):
    """NaN/inf coordinates, face indices out of range, and similar."""

    kind = "invalid-geometry"


class NotATreeError(IngestError):
    """The scene graph has a cycle, several roots, or a node with two parents."""

    kind = "not-a-tree"


class PartminerWarning(UserWarning):
    """Base class of partminer's warnings."""


class ConvergenceWarning(PartminerWarning):
    """An iterative fit stopped before meeting its convergence criterion."""
