"""Synthetic images with known objects for the segmentation tests (and the benchmark)."""

from __future__ import annotations

import numpy as np


def textured_background(height: int, width: int, seed: int = 0) -> np.ndarray:
    """Return an RGB uint8 [H, W, 3] background: blurred noise, stripes and a road-grey gradient."""
    import cv2

    rng = np.random.default_rng(seed)
    noise = rng.normal(0, 1, (height, width, 3)).astype(np.float32)
    noise = cv2.GaussianBlur(noise, (0, 0), 3.0)
    noise /= noise.std() + 1e-6
    v = np.linspace(0, 1, height, dtype=np.float32)[:, None, None]
    u = np.arange(width, dtype=np.float32)[None, :, None]
    stripes = 12.0 * np.sin(u / 7.0)
    base = 110 + 40 * v + stripes + 14 * noise
    return np.clip(base, 0, 255).astype(np.uint8)


def object_scene(height: int = 225, width: int = 400, seed: int = 0, centre=(200, 120), axes=(80, 50),
                 colour=(190, 40, 35)):
    """Return (image [H, W, 3] uint8, truth [H, W] bool): a textured ellipse on a textured background."""
    import cv2

    rng = np.random.default_rng(seed + 1)
    image = textured_background(height, width, seed)
    truth = np.zeros((height, width), np.uint8)
    cv2.ellipse(truth, (int(centre[0]), int(centre[1])), (int(axes[0]), int(axes[1])), 0, 0, 360, 1, -1)
    truth = truth.astype(bool)
    texture = rng.normal(0, 12, (height, width, 3))
    obj = np.clip(np.asarray(colour, float) + texture, 0, 255).astype(np.uint8)
    image[truth] = obj[truth]
    return image, truth


def loose_hull(centre, axes, grow: float = 1.15) -> np.ndarray:
    """Return a hexagon [6, 2] around the ellipse, larger than it (as a projected 3D box hull is)."""
    cx, cy = centre
    ax, ay = axes[0] * grow, axes[1] * grow
    angles = np.deg2rad([0, 60, 120, 180, 240, 300])
    return np.stack([cx + ax / np.cos(np.pi / 6) * np.cos(angles), cy + ay / np.cos(np.pi / 6) * np.sin(angles)], 1)


def lidar_like_points(truth: np.ndarray, box, n_fg: int = 30, n_bg: int = 30, seed: int = 0):
    """Return (fg [P, 2], bg [Q, 2]) pixel points: inside the object, and inside the box but off the object."""
    rng = np.random.default_rng(seed + 2)
    height, width = truth.shape
    u0, v0, u1, v1 = max(box[0], 0), max(box[1], 0), min(box[2], width - 1e-6), min(box[3], height - 1e-6)
    rows, cols = np.nonzero(truth)
    pick = rng.choice(len(rows), size=min(n_fg, len(rows)), replace=False)
    fg = np.stack([cols[pick] + 0.5, rows[pick] + 0.5], 1)
    bg = []
    while len(bg) < n_bg:
        u, v = rng.uniform(u0, u1), rng.uniform(v0, v1)
        if not truth[int(v), int(u)]:
            bg.append((u, v))
    return fg, np.asarray(bg)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.count_nonzero(a | b)
    return np.count_nonzero(a & b) / union if union else 1.0
