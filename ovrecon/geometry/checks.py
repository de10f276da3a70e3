"""Validation helpers for the public boundary: they raise `ShapeError`/`InvalidValueError`."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ovrecon.errors import InvalidValueError, ShapeError


def require_shape(name: str, array: np.ndarray, shape: Sequence[int | None]) -> np.ndarray:
    """Return `array` as an ndarray after checking it matches `shape` (None matches any size).

    Example: ``require_shape("points", points, (None, 3))``.
    """
    array = np.asarray(array)
    if array.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(array.shape, shape)
    ):
        expected = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ShapeError(f"{name}: expected shape {expected}, got {tuple(array.shape)}")
    return array


def require_finite(name: str, array: np.ndarray) -> np.ndarray:
    """Return `array` after checking that it holds no NaN or infinity."""
    array = np.asarray(array)
    if not np.all(np.isfinite(array)):
        bad = int(np.size(array) - np.count_nonzero(np.isfinite(array)))
        raise InvalidValueError(f"{name}: {bad} non-finite value(s) (NaN or inf)")
    return array


def require_positive(name: str, array: np.ndarray) -> np.ndarray:
    """Return `array` after checking that every value is finite and > 0."""
    array = require_finite(name, array)
    if np.any(array <= 0):
        raise InvalidValueError(f"{name}: values must be > 0, got {np.asarray(array).tolist()}")
    return array
