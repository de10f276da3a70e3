"""The student's input cache: each keyframe's six images decoded and resized once, with its LiDAR projected.

Convention:
    ``CACHE/<sha1(token)[:20]>-<H>x<W>.npz`` holds ``images`` [V, 3, H, W] uint8 (the camera
    images resized bilinearly to the student's size, channel order of the sample), ``lidar``
    [N, 4] float32 (view, u, v, depth) of the keyframe's LiDAR returns (one sweep) that project
    inside those images (pixel coordinates of the resized image, depth = camera z in metres), and
    ``key``, the JSON of what it was made from: format, size, and per image and the LiDAR file
    its path, byte size and modification time, plus a digest of the calibration. An entry whose
    key differs from the sample's current one (a replaced image, another size, new calibration)
    is rebuilt; writes are atomic, so an interrupted run leaves no half entry.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)
CACHE_FORMAT = "ovrecon-student-cache-1"


@dataclass(frozen=True, eq=False)
class CachedSample:
    """One keyframe at the student's size (see the module's Convention)."""

    token: str
    images: np.ndarray  # [V, 3, H, W] uint8
    cameras: list  # V `Camera`s scaled to W x H
    lidar: np.ndarray  # [N, 4] float32: view, u, v, depth

    def float_images(self):
        """Return the images as a float32 tensor [V, 3, H, W] in [0, 1]."""
        import torch

        return torch.as_tensor(self.images).float().div_(255.0)


def _stat(path: Path):
    st = path.stat()
    return [str(path), int(st.st_size), int(st.st_mtime_ns)]


def source_key(sample, width: int, height: int) -> str:
    """Return the cache key (JSON text) of a sample at width x height: what its entry is made from."""
    cams = [sample.cameras[c] for c in sample.cameras]
    calib = hashlib.sha1()
    for cam in cams:
        calib.update(np.ascontiguousarray(cam.camera.K, np.float64).tobytes())
        calib.update(np.ascontiguousarray(cam.camera.T_ego_cam.matrix, np.float64).tobytes())
    lidar = sample.lidar.path if sample.lidar is not None else None
    key = {"format": CACHE_FORMAT, "size": [int(width), int(height)],
           "images": [[name, *_stat(Path(c.path))] for name, c in zip(sample.cameras, cams)],
           "lidar": _stat(Path(lidar)) if lidar is not None and Path(lidar).is_file() else None,
           "calibration": calib.hexdigest()}
    return json.dumps(key, sort_keys=True)


def entry_path(cache_dir: Path, token: str, width: int, height: int) -> Path:
    """Return the cache file of a sample token (hashed: a token from data never names a path)."""
    return Path(cache_dir) / f"{hashlib.sha1(token.encode()).hexdigest()[:20]}-{height}x{width}.npz"


def project_lidar(points_ego: np.ndarray, cameras) -> np.ndarray:
    """Return [N, 4] float32 (view, u, v, depth) of the ego points that project inside each camera (in front)."""
    rows = []
    for v, cam in enumerate(cameras):
        proj = cam.project(points_ego)
        keep = proj.valid
        rows.append(np.column_stack([np.full(int(keep.sum()), v, np.float64), proj.uv[keep], proj.depth[keep]]))
    return np.concatenate(rows).astype(np.float32) if rows else np.zeros((0, 4), np.float32)


def build_entry(sample, width: int, height: int):
    """Return (images [V, 3, H, W] uint8, cameras, lidar [N, 4]) of a sample, decoded and resized now."""
    from ovrecon.distill.data import resized_images

    images, cameras = resized_images(sample, width, height)
    has_lidar = sample.lidar is not None and Path(sample.lidar.path).is_file()
    points = sample.load_lidar(1).xyz if has_lidar else np.zeros((0, 3))
    return images, cameras, project_lidar(points, cameras)


def cached_sample(sample, width: int, height: int, cache_dir: str | Path | None) -> CachedSample:
    """Return the `CachedSample` of a dataset sample: from CACHE when its key matches, else built (and stored)."""
    from ovrecon.atomic import write_npz

    if cache_dir is None:
        images, cameras, lidar = build_entry(sample, width, height)
        return CachedSample(sample.token, images, cameras, lidar)
    key = source_key(sample, width, height)
    path = entry_path(Path(cache_dir), sample.token, width, height)
    if path.is_file():
        try:
            with np.load(path, allow_pickle=False) as data:
                if str(data["key"]) == key:
                    cameras = [sample.cameras[c].camera.scaled(width, height) for c in sample.cameras]
                    return CachedSample(sample.token, data["images"], cameras, data["lidar"])
            log.info("%s: cache entry of sample %s is stale (source or size changed), rebuilt", path, sample.token)
        except (OSError, ValueError, KeyError, EOFError) as exc:
            log.warning("%s: unreadable cache entry (%s), rebuilt", path, type(exc).__name__)
    images, cameras, lidar = build_entry(sample, width, height)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_npz(path, images=images, lidar=lidar, key=np.array(key))
    return CachedSample(sample.token, images, cameras, lidar)
