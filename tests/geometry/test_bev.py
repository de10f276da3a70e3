import numpy as np
import pytest

from ovrecon.errors import InvalidValueError
from ovrecon.geometry import BEVGrid


def test_default_grid_matches_design():
    grid = BEVGrid()
    assert grid.shape == (200, 200)
    x, y = grid.cell_to_xy(0, 0)
    assert (x, y) == (49.75, 49.75)  # row 0 front (+x), col 0 left (+y)
    x, y = grid.cell_to_xy(199, 199)
    assert (x, y) == (-49.75, -49.75)


def test_metres_cells_round_trip():
    grid = BEVGrid()
    rng = np.random.default_rng(0)
    xy = rng.uniform(-49.9, 49.9, (100, 2))
    rows, cols, inside = grid.points_to_cells(xy)
    assert inside.all()
    cx, cy = grid.cell_to_xy(rows, cols)
    assert np.all(np.abs(cx - xy[:, 0]) <= 0.25 + 1e-9) and np.all(np.abs(cy - xy[:, 1]) <= 0.25 + 1e-9)
    fr, fc = grid.xy_to_cell(cx, cy)
    np.testing.assert_allclose(fr, rows)
    np.testing.assert_allclose(fc, cols)


def test_points_outside_are_flagged():
    _, _, inside = BEVGrid().points_to_cells(np.array([[50.1, 0], [0, -50.1], [49.9, -49.9]]))
    assert inside.tolist() == [False, False, True]


def test_cell_centers_layout():
    centers = BEVGrid(half_extent=1.0, resolution=0.5).cell_centers()
    assert centers.shape == (4, 4, 2)
    np.testing.assert_allclose(centers[0, 0], [0.75, 0.75])
    np.testing.assert_allclose(centers[0, 3], [0.75, -0.75])
    np.testing.assert_allclose(centers[3, 0], [-0.75, 0.75])


def test_bad_grid():
    with pytest.raises(InvalidValueError, match="not an integer"):
        BEVGrid(half_extent=1.0, resolution=0.3)
