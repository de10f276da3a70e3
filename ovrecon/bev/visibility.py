"""A nuScenes-style visibility token for pseudo-boxes, from a LiDAR depth test in the six cameras.

Convention:
    The visible fraction of a box is the share of points sampled on its camera-facing faces
    that are seen by at least one camera: a sample point is seen by camera c when it lies on
    a face whose outward normal points towards c's centre, projects inside c's image, and is
    not behind the LiDAR depth at that pixel by more than ``margin`` (no LiDAR return in the
    pixel's cell counts as free space). LiDAR depth per camera is the minimum depth of the
    projected points in cells of ``cell`` x ``cell`` pixels; empty cells take the minimum of their 3 x 3 neighbourhood.
    Fractions bin as nuScenes does: [0, 0.4) -> 1, [0.4, 0.6) -> 2, [0.6, 0.8) -> 3, [0.8, 1] -> 4.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ovrecon.geometry import Box3D, Camera, require_shape

VISIBILITY_BINS = (0.4, 0.6, 0.8)  # upper bounds of tokens 1, 2, 3


def visibility_token(fraction: float) -> int:
    """Return the nuScenes visibility token 1..4 of a visible fraction in [0, 1]."""
    return 1 + int(np.searchsorted(VISIBILITY_BINS, float(fraction), side="right"))


@dataclass(frozen=True, eq=False)
class DepthMap:
    """A coarse LiDAR depth image of one camera: min depth per cell [Hc, Wc] (inf = no return)."""

    camera: Camera
    depth: np.ndarray
    cell: int


def lidar_depth_maps(cameras: Sequence[Camera], points_ego: np.ndarray, cell: int = 8) -> list[DepthMap]:
    """Return one `DepthMap` per camera from ego-frame LiDAR points [N, 3]."""
    from scipy.ndimage import minimum_filter

    points_ego = require_shape("points_ego", points_ego, (None, 3))
    maps = []
    for camera in cameras:
        hc, wc = -(-camera.height // cell), -(-camera.width // cell)
        depth = np.full(hc * wc, np.inf)
        proj = camera.project(points_ego)
        uv = proj.uv[proj.valid]
        idx = (uv[:, 1] // cell).astype(np.int64) * wc + (uv[:, 0] // cell).astype(np.int64)
        np.minimum.at(depth, idx, proj.depth[proj.valid])
        depth = depth.reshape(hc, wc)
        # Only empty cells (gaps between LiDAR rings) take their neighbourhood's minimum: spreading
        # into cells that have returns would hide the receding side faces of unoccluded boxes.
        depth = np.where(np.isinf(depth), minimum_filter(depth, size=3, mode="nearest"), depth)
        maps.append(DepthMap(camera, depth, cell))
    return maps


def box_surface_samples(box: Box3D, per_face: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Return points [6 * per_face^2, 3] on a box's six faces (grid centres) and their outward normals."""
    t = (np.arange(per_face) + 0.5) / per_face - 0.5
    u, v = (g.reshape(-1) for g in np.meshgrid(t, t))
    points, normals = [], []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        for sign in (-1.0, 1.0):
            local = np.zeros((len(u), 3))
            local[:, axis] = 0.5 * sign
            local[:, others[0]], local[:, others[1]] = u, v
            normal = np.zeros(3)
            normal[axis] = sign
            points.append(local)
            normals.append(np.tile(normal, (len(u), 1)))
    size_lwh = box.wlh[[1, 0, 2]]
    local = np.concatenate(points) * size_lwh
    return local @ box.rotation.T + box.center, np.concatenate(normals) @ box.rotation.T


def visible_fraction(box: Box3D, depth_maps: Sequence[DepthMap], margin: float = 0.5, per_face: int = 8) -> float:
    """Return the fraction (0..1) of a box's camera-facing surface samples that some camera sees."""
    points, normals = box_surface_samples(box, per_face)
    facing_any = np.zeros(len(points), bool)
    seen = np.zeros(len(points), bool)
    for dm in depth_maps:
        to_camera = dm.camera.center_ego - points
        facing = np.einsum("ij,ij->i", normals, to_camera) > 0
        facing_any |= facing
        proj = dm.camera.project(points)
        ok = facing & proj.valid
        if not ok.any():
            continue
        uv = proj.uv[ok]
        lidar = dm.depth[(uv[:, 1] // dm.cell).astype(np.int64), (uv[:, 0] // dm.cell).astype(np.int64)]
        visible = proj.depth[ok] <= lidar + margin
        seen[np.flatnonzero(ok)[visible]] = True
    if not facing_any.any():
        return 0.0
    return float(seen[facing_any].mean())


def estimate_visibility(boxes: Sequence[Box3D], cameras: Sequence[Camera], points_ego: np.ndarray,
                        margin: float = 0.5, cell: int = 8, per_face: int = 8) -> list[int]:
    """Return the nuScenes visibility token (1..4) of each box (ego frame) seen by `cameras`."""
    maps = lidar_depth_maps(cameras, points_ego, cell)
    return [visibility_token(visible_fraction(b, maps, margin, per_face)) for b in boxes]
