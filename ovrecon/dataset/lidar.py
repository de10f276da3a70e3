"""Reading nuScenes ``.pcd.bin`` LiDAR files and aggregating sweeps."""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ovrecon.errors import CorruptFileError
from ovrecon.geometry import PointCloud, RigidTransform

if TYPE_CHECKING:
    from ovrecon.dataset.model import Sample

PCD_BIN_COLUMNS = 5  # x, y, z, intensity, ring (float32)
# The largest real nuScenes sweep holds about 35,000 points (34,688 in the scene-0061 keyframe);
# 20 times that bounds any one file, and 10 such sweeps one aggregation. The budget is checked
# from the files' sizes before anything is read, so a 2 GB sparse file fails at once, naming it.
MAX_POINTS_PER_FILE = 700_000
MAX_SWEEPS_BUDGET = 10
MAX_POINTS_ENV = "OVRECON_MAX_LIDAR_POINTS"  # overrides MAX_POINTS_PER_FILE (a denser LiDAR)


def max_points_per_file() -> int:
    """Return the point budget of one LiDAR file: ``$OVRECON_MAX_LIDAR_POINTS`` when set, else `MAX_POINTS_PER_FILE`."""
    from ovrecon.errors import ConfigError

    text = os.environ.get(MAX_POINTS_ENV, "").strip()
    if not text:
        return MAX_POINTS_PER_FILE
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise ConfigError(f"${MAX_POINTS_ENV}: expected a positive integer, got {text[:40]!r}")
    return value


def lidar_file_size(path: str | os.PathLike, columns: int = PCD_BIN_COLUMNS) -> int:
    """Return the size in bytes of a LiDAR file after checking it is a regular file within the point budget.

    A folder, a FIFO or a device (``/dev/zero`` behind a symbolic link) is refused by what it is,
    not as "not found"; a file above `max_points_per_file` points is refused before it is read.
    """
    from ovrecon.paths import check_regular_file

    path = Path(path)
    st = check_regular_file(path, "LiDAR file")
    budget = max_points_per_file()
    if st.st_size > budget * 4 * columns:
        raise CorruptFileError(path, f"LiDAR file of {st.st_size:,} bytes holds {st.st_size // (4 * columns):,} points, "
                                     f"above the budget of {budget:,} per file (${MAX_POINTS_ENV} raises it)")
    return st.st_size


def _read_bounded(path: Path, size: int) -> bytes:
    """Read a regular file of `size` bytes; never blocks on a FIFO swapped in, never reads past `size` + 1."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise CorruptFileError(path, f"cannot read the LiDAR file: {exc.strerror or exc}") from None
    with os.fdopen(fd, "rb") as f:
        if not stat.S_ISREG(os.fstat(fd).st_mode):  # swapped for a FIFO since it was checked
            raise CorruptFileError(path, "LiDAR file is not a regular file")
        raw = f.read(size + 1)
    if len(raw) != size:
        raise CorruptFileError(path, f"LiDAR file changed size while read ({size} bytes expected)")
    return raw


def load_pcd_bin(path: str | os.PathLike, columns: int = PCD_BIN_COLUMNS) -> np.ndarray:
    """Return the raw points [N, columns] float32 of a nuScenes ``.pcd.bin`` file (LiDAR frame).

    The file must be a regular file of at most `max_points_per_file` points (`lidar_file_size`).
    """
    path = Path(path)
    size = lidar_file_size(path, columns)
    raw = _read_bounded(path, size)
    record = 4 * columns
    if len(raw) % record:
        raise CorruptFileError(
            path, f"truncated .pcd.bin: {len(raw)} bytes is not a multiple of {record} ({columns} float32 per point)"
        )
    points = np.frombuffer(raw, dtype="<f4").reshape(-1, columns)
    finite = np.isfinite(points[:, :3]).all(axis=1)
    if not finite.all():
        raise CorruptFileError(path, f"{int((~finite).sum())} point(s) with NaN or inf coordinates")
    return points


def check_sweep_files(sample: "Sample", nsweeps: int) -> tuple:
    """Return the keyframe and up to ``nsweeps - 1`` earlier sweeps of `sample`, their files checked from their sizes.

    Each must be a regular file within the per-file budget, and all of them together within
    `MAX_SWEEPS_BUDGET` times it; nothing is read but the files' sizes.
    """
    chosen = (sample.lidar, *sample.sweeps[: max(nsweeps, 1) - 1])
    total, budget = 0, max_points_per_file() * MAX_SWEEPS_BUDGET
    for sweep in chosen:
        total += lidar_file_size(sweep.path) // (4 * PCD_BIN_COLUMNS)
        if total > budget:
            raise CorruptFileError(sweep.path, f"the {len(chosen)} LiDAR sweeps of sample {sample.token} hold more than "
                                               f"{budget:,} points together (reached at this file)")
    return chosen


def check_lidar_files(samples, nsweeps: int) -> None:
    """Check the LiDAR files `nsweeps` sweeps of every sample would read (`check_sweep_files`), before a first write."""
    for sample in samples:
        check_sweep_files(sample, nsweeps)


def load_sweeps(sample: "Sample", nsweeps: int = 1, remove_ego_radius: float = 0.0) -> PointCloud:
    """Aggregate the keyframe and up to ``nsweeps - 1`` earlier sweeps into the sample's ego frame."""
    if nsweeps < 1:
        raise ValueError(f"nsweeps must be >= 1, got {nsweeps}")
    clouds = []
    T_ego_global = sample.T_global_ego.inverse()
    chosen = check_sweep_files(sample, nsweeps)  # every file's size first: the budget fails before any point is read
    for sweep in chosen:
        raw = load_pcd_bin(sweep.path)
        xyz = raw[:, :3].astype(np.float64)
        keep = np.ones(len(xyz), bool)
        if remove_ego_radius > 0:
            keep = np.hypot(xyz[:, 0], xyz[:, 1]) >= remove_ego_radius
        # p_ego_kf = T_ego_global @ T_global_ego(t) @ T_ego_lidar @ p_lidar. The sweep's ego
        # frame at time t is not the keyframe's "ego", so the product is formed on matrices.
        M = T_ego_global.matrix @ sweep.T_global_ego.matrix @ sweep.T_ego_lidar.matrix
        T_egokf_lidar = RigidTransform(M, "ego", "lidar")
        lag = (sample.timestamp - sweep.timestamp) / 1e6
        clouds.append(
            PointCloud(
                T_egokf_lidar.apply(xyz[keep]),
                "ego",
                intensity=raw[keep, 3].astype(np.float32),
                ring=raw[keep, 4].astype(np.float32) if raw.shape[1] > 4 else None,
                time_lag=np.full(int(keep.sum()), lag, np.float32),
            )
        )
    return PointCloud.concatenate(clouds)

