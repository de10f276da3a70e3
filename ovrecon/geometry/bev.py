"""The bird's-eye-view grid.

Convention:
    The grid lives in the ego frame: 200 x 200 cells over [-50 m, 50 m] in x and y, 0.5 m
    each. Row 0 is the front (+x), column 0 the left (+y), as CVT's view matrix (forward is up
    in the image). The centre of cell (row i, col j) is x = 50 - 0.5 (i + 0.5),
    y = 50 - 0.5 (j + 0.5). A cell belongs to a box when its centre lies inside the footprint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ovrecon.errors import InvalidValueError
from ovrecon.geometry.checks import require_shape


@dataclass(frozen=True)
class BEVGrid:
    """A square ego-frame grid of `size` x `size` cells covering [-half_extent, half_extent]."""

    half_extent: float = 50.0
    resolution: float = 0.5

    def __post_init__(self):
        if not (self.half_extent > 0 and self.resolution > 0):
            raise InvalidValueError(f"BEVGrid: half_extent and resolution must be > 0, got {self}")
        cells = 2 * self.half_extent / self.resolution
        if abs(cells - round(cells)) > 1e-6:
            raise InvalidValueError(f"BEVGrid: 2*half_extent/resolution = {cells} is not an integer")

    @property
    def size(self) -> int:
        return int(round(2 * self.half_extent / self.resolution))

    @property
    def shape(self) -> tuple[int, int]:
        return (self.size, self.size)

    def cell_to_xy(self, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the ego (x, y) in metres of (fractional) cell indices; integer indices give centres."""
        x = self.half_extent - self.resolution * (np.asarray(rows, float) + 0.5)
        y = self.half_extent - self.resolution * (np.asarray(cols, float) + 0.5)
        return x, y

    def xy_to_cell(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return fractional (row, col) of ego (x, y); `floor` of them is the containing cell."""
        rows = (self.half_extent - np.asarray(x, float)) / self.resolution - 0.5
        cols = (self.half_extent - np.asarray(y, float)) / self.resolution - 0.5
        return rows, cols

    def points_to_cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return integer (rows, cols) of the cells holding points xy [N, 2], and an in-grid mask."""
        xy = require_shape("xy", xy, (None, 2))
        rows = np.floor((self.half_extent - xy[:, 0]) / self.resolution).astype(np.int64)
        cols = np.floor((self.half_extent - xy[:, 1]) / self.resolution).astype(np.int64)
        inside = (rows >= 0) & (rows < self.size) & (cols >= 0) & (cols < self.size)
        return rows, cols, inside

    def cell_centers(self) -> np.ndarray:
        """Return the ego (x, y) of every cell centre [H, W, 2]."""
        idx = np.arange(self.size)
        x, y = self.cell_to_xy(idx[:, None].repeat(self.size, 1), idx[None, :].repeat(self.size, 0))
        return np.stack([x, y], axis=-1)

    def to_dict(self) -> dict:
        return {
            "extent": [-self.half_extent, self.half_extent],
            "resolution": self.resolution,
            "axes": "row 0 = +x (front), col 0 = +y (left), ego frame",
        }
