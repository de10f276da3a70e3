"""LiDAR files: the point budget checked from file sizes, and paths that are not regular files."""

from __future__ import annotations

import os

import numpy as np
import pytest

from ovrecon.dataset.lidar import (MAX_POINTS_ENV, MAX_POINTS_PER_FILE, lidar_file_size, load_pcd_bin,
                                   max_points_per_file)
from ovrecon.errors import ConfigError, CorruptFileError, MissingFileError


def _points(path, n):
    np.zeros((n, 5), "<f4").tofile(path)
    return path


def test_budget_default_and_override(tmp_path, monkeypatch):
    assert max_points_per_file() == MAX_POINTS_PER_FILE == 700_000
    path = _points(tmp_path / "a.pcd.bin", 100)
    assert load_pcd_bin(path).shape == (100, 5)
    monkeypatch.setenv(MAX_POINTS_ENV, "50")
    with pytest.raises(CorruptFileError, match=r"a.pcd.bin: LiDAR file of 2,000 bytes holds 100 points, above the "
                                               r"budget of 50 per file \(\$OVRECON_MAX_LIDAR_POINTS raises it\)"):
        load_pcd_bin(path)
    monkeypatch.setenv(MAX_POINTS_ENV, "many")
    with pytest.raises(ConfigError, match="OVRECON_MAX_LIDAR_POINTS: expected a positive integer, got 'many'"):
        load_pcd_bin(path)


def test_a_sparse_file_is_refused_from_its_size(tmp_path):
    path = tmp_path / "big.pcd.bin"
    with open(path, "wb") as f:
        f.truncate(2_000_000_000)
    with pytest.raises(CorruptFileError, match="holds 100,000,000 points, above the budget"):
        lidar_file_size(path)


@pytest.mark.parametrize("make, kind", [
    (os.mkfifo, "a FIFO (named pipe)"),
    (lambda p: p.mkdir(), "a folder"),
    (lambda p: p.symlink_to("/dev/zero"), "a character device"),
])
def test_not_a_regular_file(tmp_path, make, kind):
    path = tmp_path / "x.pcd.bin"
    make(path)
    with pytest.raises(CorruptFileError) as info:
        load_pcd_bin(path)
    assert str(info.value) == f"{path}: LiDAR file is {kind}, not a regular file"


def test_missing_and_dangling(tmp_path):
    with pytest.raises(MissingFileError, match="LiDAR file not found"):
        load_pcd_bin(tmp_path / "none.pcd.bin")
    (tmp_path / "dangling.pcd.bin").symlink_to(tmp_path / "gone")
    with pytest.raises(MissingFileError, match="LiDAR file not found"):
        load_pcd_bin(tmp_path / "dangling.pcd.bin")
