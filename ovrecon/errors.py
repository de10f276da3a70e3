"""The error hierarchy: every error ovrecon raises on purpose derives from `OvreconError`.

Each subclass also derives from the builtin a caller would expect (`ValueError` for bad
arguments, `OSError` for bad files, `LookupError` for unknown names), so generic handlers keep
working. The CLI turns any `OvreconError` into a one-line message and exit code 1.
"""

from __future__ import annotations

import os


class OvreconError(Exception):
    """Root of all errors raised by ovrecon on purpose."""


class ShapeError(OvreconError, ValueError):
    """An array has the wrong shape."""


class InvalidValueError(OvreconError, ValueError):
    """An argument has a value outside its domain (NaN, negative size, unknown option...)."""


class FrameMismatchError(OvreconError, ValueError):
    """Two frame-tagged objects were combined across different frames."""


class SceneNotFoundError(OvreconError, LookupError):
    """A scene or sample name that the dataset does not hold."""


class DatasetError(OvreconError, OSError):
    """A dataset root that is not usable (missing folder or table)."""

    def __init__(self, path: str | os.PathLike, problem: str):
        self.path = os.fspath(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class CorruptFileError(DatasetError):
    """A file exists but its content is invalid (truncated, NaN points, forbidden pickle...)."""


class MissingFileError(DatasetError, FileNotFoundError):
    """A file the dataset refers to does not exist."""


class ForbiddenPickleError(CorruptFileError):
    """A pickle asked for a class outside the allowed set (numpy arrays and builtins)."""


class ConfigError(OvreconError, ValueError):
    """A configuration value or file is invalid."""


class RunDirectoryError(OvreconError, OSError):
    """A run directory is inconsistent with the requested work."""


class UnsafePathError(OvreconError, ValueError):
    """A path built from data (scene name, token, channel) would leave its root folder."""


class RunLockedError(RunDirectoryError):
    """Another ovrecon process holds the run directory's lock."""


class OutputWriteError(OvreconError, OSError):
    """An output file could not be written (disk full, read-only folder, a file in the way...)."""

    def __init__(self, path: str | os.PathLike, problem: str, errno: int | None = None):
        self.path = os.fspath(path)
        self.problem = problem
        super().__init__(f"{self.path}: cannot write: {problem}")
        self.errno = errno


class ExtensionBuildError(OvreconError, RuntimeError):
    """A compiled extension (the C++ rasterizer) cannot be built or loaded here."""
