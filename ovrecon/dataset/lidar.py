"""Reading nuScenes ``.pcd.bin`` LiDAR files and aggregating sweeps."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ovrecon.errors import CorruptFileError, MissingFileError
from ovrecon.geometry import PointCloud, RigidTransform

if TYPE_CHECKING:
    from ovrecon.dataset.model import Sample

PCD_BIN_COLUMNS = 5  # x, y, z, intensity, ring (float32)


def load_pcd_bin(path: str | os.PathLike, columns: int = PCD_BIN_COLUMNS) -> np.ndarray:
    """Return the raw points [N, columns] float32 of a nuScenes ``.pcd.bin`` file (LiDAR frame)."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "LiDAR file not found")
    raw = path.read_bytes()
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


def load_sweeps(sample: "Sample", nsweeps: int = 1, remove_ego_radius: float = 0.0) -> PointCloud:
    """Aggregate the keyframe and up to ``nsweeps - 1`` earlier sweeps into the sample's ego frame."""
    if nsweeps < 1:
        raise ValueError(f"nsweeps must be >= 1, got {nsweeps}")
    clouds = []
    T_ego_global = sample.T_global_ego.inverse()
    for sweep in (sample.lidar, *sample.sweeps[: nsweeps - 1]):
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

