"""Synthetic LiDAR scenes for proposal tests: a flat ground, boxes seen from the origin, a Sample on disk."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ovrecon.dataset.model import Annotation, LidarSweep, Sample, Scene
from ovrecon.geometry import Box3D, RigidTransform

T_EGO_LIDAR = RigidTransform.from_rt(np.eye(3), np.array([0.9, 0.0, 1.8]), "ego", "lidar")


def ground_points(rng, n=20000, radius=50.0, noise=0.02):
    r = radius * np.sqrt(rng.uniform(0.01, 1, n))
    a = rng.uniform(-np.pi, np.pi, n)
    return np.stack([r * np.cos(a), r * np.sin(a), rng.normal(0, noise, n)], 1)


def box_surface_points(box: Box3D, rng, spacing=0.08, visible_from=np.zeros(2)):
    """Points on the vertical faces of `box` that face `visible_from` (an L-shaped view), plus its top."""
    w, l, h = box.wlh
    pts = []
    for axis, half, other in ((0, l / 2, w / 2), (1, w / 2, l / 2)):
        for sign in (-1, 1):
            normal_local = np.zeros(3)
            normal_local[axis] = sign
            normal = box.rotation @ normal_local
            face_center = box.center + normal * half
            if normal[:2] @ (visible_from - face_center[:2]) <= 0:
                continue
            t = np.arange(-other, other, spacing)
            z = np.arange(-h / 2 + 0.05, h / 2, spacing)
            tt, zz = np.meshgrid(t, z)
            local = np.zeros((tt.size, 3))
            local[:, axis] = sign * half
            local[:, 1 - axis] = tt.ravel()
            local[:, 2] = zz.ravel()
            pts.append(local)
    local = np.concatenate(pts)
    local += rng.normal(0, 0.01, local.shape)
    return local @ box.rotation.T + box.center


def scene_points(boxes, seed=0):
    rng = np.random.default_rng(seed)
    return np.concatenate([ground_points(rng)] + [box_surface_points(b, rng) for b in boxes])


def write_pcd_bin(path: Path, points_lidar: np.ndarray) -> Path:
    raw = np.zeros((len(points_lidar), 5), np.float32)
    raw[:, :3] = points_lidar
    path.write_bytes(raw.astype("<f4").tobytes())
    return path


def make_scene(tmp_path: Path, boxes, n_samples=2, yaw_global=0.3, name="scene-synth") -> Scene:
    """Return a Scene whose samples all see `boxes` (ego frame) as LiDAR points and GT annotations."""
    samples = []
    points_ego = scene_points(boxes)
    points_lidar = T_EGO_LIDAR.inverse().apply(points_ego)
    for i in range(n_samples):
        path = write_pcd_bin(tmp_path / f"lidar_{i}.pcd.bin", points_lidar)
        T_global_ego = RigidTransform.from_rt(
            Box3D.from_yaw([0, 0, 0], [1, 1, 1], yaw_global + 0.1 * i, "x").rotation,
            np.array([100.0 + 5 * i, 200.0, 0.0]), "global", "ego")
        anns = tuple(Annotation(f"ann{i}_{k}", b, "vehicle.car", num_lidar_pts=100, visibility=4)
                     for k, b in enumerate(boxes))
        samples.append(Sample(f"tok{i}", name, i, 1_000_000 * i, T_global_ego,
                              LidarSweep(path, 1_000_000 * i, T_global_ego, T_EGO_LIDAR), annotations=anns))
    return Scene(name, "scene-token", tuple(samples))


CARS = [
    Box3D.from_yaw([10.0, 4.0, 0.8], [1.9, 4.5, 1.6], 1.17, "ego"),
    Box3D.from_yaw([-12.0, -6.0, 0.8], [1.9, 4.4, 1.6], -1.9, "ego"),
    Box3D.from_yaw([3.0, -15.0, 1.5], [2.5, 9.0, 3.0], 1.3, "ego"),
]
