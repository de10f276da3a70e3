"""Training augmentation of the student with consistent geometry: image resize / crop / flip, BEV rotation / flip.

Convention:
    **Image augmentation** (per camera, BEVDet's image-view augmentation) is a 3 x 3 affine A on
    pixel coordinates (continuous, pixel centres at +0.5) taking a point of the cached image to
    the augmented one: resize by s, crop at (dx, dy), then an optional horizontal mirror
    ``u -> W - u``. The augmented image samples the cached one at ``A^-1 (u, v, 1)`` (bilinear,
    zeros outside), and the camera's intrinsics become ``A K`` (`ViewCamera`; a mirror gives a
    negative fx), so a 3D point projects onto the same image content before and after. Depth
    along the optical axis is unchanged.
    **BEV augmentation** (BEVDet's BDA) is an orthogonal 3 x 3 matrix R = Rz(theta) diag(+-1, +-1, 1)
    applied to the ego frame: the student's rays are moved by R (`Student.forward`'s
    ``bev_transform``), the target rasters and supervision masks are resampled (output cell centre
    p' takes the input cell nearest to R^T p'; outside the grid = unsupervised), and the teacher's
    per-cell Gaussians are resampled the same way and moved (mu -> R mu, Sigma -> R Sigma R^T).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

IMAGE_SCALE = (0.94, 1.10)  # resize factor range of the image augmentation (around the student's size)
IMAGE_FLIP = 0.5
BEV_ROTATION_DEG = 22.5  # |theta| bound of the BEV rotation
BEV_FLIP = 0.5  # probability of each of the x and y mirrors


@dataclass(frozen=True, eq=False)
class ViewCamera:
    """A camera of an augmented view: duck-typed like `ovrecon.geometry.Camera`, K may be mirrored (fx < 0)."""

    name: str
    K: np.ndarray
    width: int
    height: int
    T_ego_cam: object  # RigidTransform


def image_affine(rng: np.random.Generator, width: int, height: int, scale=IMAGE_SCALE, flip: float = IMAGE_FLIP) -> np.ndarray:
    """Return a random image-augmentation affine A [3, 3] (see the module's Convention)."""
    s = float(rng.uniform(*scale))
    lo_x, hi_x = sorted((0.0, s * width - width))
    lo_y, hi_y = sorted((0.0, s * height - height))
    dx, dy = float(rng.uniform(lo_x, hi_x)), float(rng.uniform(lo_y, hi_y))
    A = np.array([[s, 0.0, -dx], [0.0, s, -dy], [0.0, 0.0, 1.0]])
    if rng.random() < flip:
        A = np.array([[-1.0, 0.0, width], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) @ A
    return A


def warp_images(images, affines):
    """Return images [V, 3, H, W] (float tensor) resampled through per-view affines [V, 3, 3] (bilinear, zeros outside)."""
    import torch
    import torch.nn.functional as F

    V, _, H, W = images.shape
    N = np.array([[2.0 / W, 0.0, -1.0], [0.0, 2.0 / H, -1.0], [0.0, 0.0, 1.0]])
    theta = np.stack([(N @ np.linalg.inv(A) @ np.linalg.inv(N))[:2] for A in affines])
    grid = F.affine_grid(torch.as_tensor(theta, dtype=images.dtype), [V, 3, H, W], align_corners=False)
    return F.grid_sample(images, grid, mode="bilinear", padding_mode="zeros", align_corners=False)


def augmented_cameras(cameras, affines) -> list:
    """Return the `ViewCamera`s of `cameras` seen through per-view image affines (K -> A K)."""
    return [ViewCamera(c.name, A @ c.K, c.width, c.height, c.T_ego_cam) for c, A in zip(cameras, affines)]


def bev_matrix(rng: np.random.Generator, rotation_deg: float = BEV_ROTATION_DEG, flip: float = BEV_FLIP) -> np.ndarray:
    """Return a random BEV augmentation R [3, 3] = Rz(theta) diag(+-1, +-1, 1) (see the module's Convention)."""
    theta = math.radians(float(rng.uniform(-rotation_deg, rotation_deg)))
    c, s = math.cos(theta), math.sin(theta)
    mirror = np.diag([-1.0 if rng.random() < flip else 1.0, -1.0 if rng.random() < flip else 1.0, 1.0])
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ mirror


def source_cells(grid, R: np.ndarray) -> np.ndarray:
    """Return [S, S] long: for each cell of the augmented grid, the flat index of its source cell (-1 = outside)."""
    from ovrecon.distill.data import nearest_source_cells

    return nearest_source_cells(grid, grid, R)


def transform_targets(targets, supervised, grid, R: np.ndarray):
    """Return (targets, supervised) [K, S, S] tensors resampled into the BEV-augmented frame."""
    import torch

    src = torch.as_tensor(source_cells(grid, R).reshape(-1))
    inside = src >= 0
    K = targets.shape[0]
    flat_t, flat_s = targets.reshape(K, -1), supervised.reshape(K, -1)
    safe = src.clamp(min=0)
    t = torch.where(inside[None], flat_t[:, safe], torch.zeros_like(flat_t[:, safe]))
    s = flat_s[:, safe] & inside[None]
    return t.reshape(targets.shape), s.reshape(supervised.shape)


def transform_teacher(teacher, grid, R: np.ndarray):
    """Return `TeacherTargets` resampled into the BEV-augmented frame and moved by R (mu -> R mu, Sigma -> R Sigma R^T)."""
    import torch

    from ovrecon.distill.targets import TeacherTargets

    src = torch.as_tensor(source_cells(grid, R).reshape(-1))
    inside = src >= 0
    safe = src.clamp(min=0)
    Kt, S = teacher.index.shape[0], teacher.index.shape[1]
    Rt = torch.as_tensor(R, dtype=teacher.means.dtype)

    def cells(t):
        return t.reshape(Kt, S * S, *t.shape[3:])[:, safe]

    index = torch.where(inside[None], cells(teacher.index), torch.full_like(cells(teacher.index), -1))
    means = cells(teacher.means) @ Rt.T
    covs = Rt @ cells(teacher.covariances) @ Rt.T
    shape = lambda t: t.reshape(Kt, S, S, *t.shape[2:])  # noqa: E731
    return TeacherTargets(shape(means), shape(covs), shape(cells(teacher.opacities)), shape(cells(teacher.weights)),
                          shape(index))
