"""Projection of 3D Gaussians to 2D screen-space Gaussians (pinhole EWA and orthographic BEV).

Convention:
    Gaussians live in the ego frame ("world" = ego). A Gaussian has a mean [3], a unit
    quaternion ``wxyz`` (scalar first), log-scales [3] and a logit opacity; its covariance is
    ``R diag(exp(2 log_scale)) R^T``. Screen space uses the pixel convention of
    `ovrecon.geometry.camera`: pixel (row i, col j) has its centre at (u, v) = (j + 0.5, i + 0.5).
    A 2D Gaussian is (mean2d [2] in pixels, conic [3] = (A, B, C) of the inverse covariance,
    depth); a pixel's Gaussian weight is ``exp(-0.5 (A dx^2 + C dy^2) - B dx dy)`` with
    (dx, dy) = pixel centre - mean2d. Every 2D covariance gets a low-pass of 0.3 px^2 on its
    diagonal (3DGS/gsplat "classic"). Pinhole depth is camera z; BEV depth is
    ``BEVCamera.height - z`` (the BEV camera looks down from `height` metres, so higher splats
    come first).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ovrecon.errors import InvalidValueError, ShapeError

LOW_PASS = 0.3  # px^2 added to the diagonal of each 2D covariance
NEAR_PLANE = 0.01  # metres; gsplat's default near plane
ALPHA_MIN = 1.0 / 255.0  # contributions below this are skipped (3DGS)
FOV_CLAMP = 1.3  # the EWA Jacobian is evaluated at x/z clamped to 1.3 x the half field of view (3DGS)


@dataclass(frozen=True, eq=False)
class Projected:
    """Screen-space Gaussians of one view (torch tensors, differentiable where marked).

    Attributes:
        means2d: [N, 2] pixel coordinates (differentiable).
        conics: [N, 3] (A, B, C) inverse 2D covariance (differentiable).
        depths: [N] sort key and depth output (differentiable).
        opacities: [N] in (0, 1) (differentiable).
        extents: [N, 2] half-width and half-height (pixels, not differentiable) of the box
            outside which the Gaussian's alpha is below 1/255.
        valid: [N] bool, in front of the near plane, overlapping the image, alpha can reach 1/255.
        front: [N] bool, in front of the near plane with a proper covariance (what the dense
            reference composites: `valid` only adds the exact image-overlap culling).
        width, height: image size in pixels.
    """

    means2d: "object"
    conics: "object"
    depths: "object"
    opacities: "object"
    extents: "object"
    valid: "object"
    front: "object"
    width: int
    height: int


@dataclass(frozen=True)
class BEVCamera:
    """An orthographic camera looking down -z onto a `BEVGrid` (one pixel per cell).

    Convention:
        Pixel (row i, col j) is BEV cell (i, j): u = (half_extent - y) / resolution,
        v = (half_extent - x) / resolution (row 0 = +x front, column 0 = +y left, as
        DESIGN.md's BEV axes). The projection marginalises z: a Gaussian's 2D covariance is
        the xy block of its 3D covariance, mapped by the (x, y) -> (v, u) swap and scaled to cells.
    """

    half_extent: float = 50.0
    resolution: float = 0.5
    height_m: float = 10.0  # the camera plane; depth = height_m - z

    @classmethod
    def from_grid(cls, grid, height_m: float = 10.0) -> "BEVCamera":
        """Return the BEV camera of an `ovrecon.geometry.BEVGrid`."""
        return cls(float(grid.half_extent), float(grid.resolution), height_m)

    @property
    def size(self) -> int:
        return int(round(2 * self.half_extent / self.resolution))


def require_gaussians(means, quats, log_scales, opacity_logits, features):
    """Return the number of Gaussians after checking the five parameter tensors' shapes."""
    import torch

    for name, t in (("means", means), ("quats", quats), ("log_scales", log_scales),
                    ("opacity_logits", opacity_logits), ("features", features)):
        if not isinstance(t, torch.Tensor):
            raise InvalidValueError(f"{name}: expected a torch.Tensor, got {type(t).__name__}")
    n = means.shape[0] if means.ndim == 2 else -1
    expected = {"means": (n, 3), "quats": (n, 4), "log_scales": (n, 3), "opacity_logits": (n,)}
    for name, t in (("means", means), ("quats", quats), ("log_scales", log_scales), ("opacity_logits", opacity_logits)):
        if tuple(t.shape) != expected[name]:
            want = "(N, " + ", ".join(str(s) for s in expected[name][1:]) + ")" if name != "opacity_logits" else "(N,)"
            raise ShapeError(f"{name}: expected shape {want}, got {tuple(t.shape)}")
    if features.ndim != 2 or features.shape[0] != n:
        raise ShapeError(f"features: expected shape (N, D), got {tuple(features.shape)}")
    return n


def quat_scale_to_covariance(quats, log_scales):
    """Return the 3D covariances [N, 3, 3] of Gaussians with wxyz `quats` [N, 4] and `log_scales` [N, 3]."""
    import torch

    q = quats / quats.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    R = torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(-1, 3, 3)
    M = R * torch.exp(log_scales)[:, None, :]  # R S
    return M @ M.transpose(1, 2)


def _conic_and_extent(cov2d, opacities):
    """Return conics [N, 3], extents [N, 2] and a positive-definite mask [N] of 2D covariances [N, 2, 2]."""
    import torch

    a = cov2d[:, 0, 0] + LOW_PASS
    b = cov2d[:, 0, 1]
    c = cov2d[:, 1, 1] + LOW_PASS
    det = a * c - b * b
    ok = det > 1e-12
    safe_det = torch.where(ok, det, torch.ones_like(det))
    conics = torch.stack([c / safe_det, -b / safe_det, a / safe_det], dim=-1)
    with torch.no_grad():
        # alpha = o exp(-q/2) >= 1/255  <=>  q <= 2 ln(255 o): the ellipse q = 2 ln(255 o) bounds
        # every pixel that can contribute; its bounding box has half-sides sqrt(q a), sqrt(q c).
        q = 2.0 * torch.log(torch.clamp(opacities.detach() / ALPHA_MIN, min=1.0))
        extents = torch.stack([torch.sqrt(q * a.clamp(min=0)), torch.sqrt(q * c.clamp(min=0))], dim=-1)
        extents = extents * 1.001 + 1e-3  # margin against rounding at the cut-off
        ok = ok & (opacities.detach() >= ALPHA_MIN)
    return conics, extents.detach(), ok


def _overlaps_image(means2d, extents, width, height):
    import torch

    m = means2d.detach()
    return (
        (m[:, 0] + extents[:, 0] > 0) & (m[:, 0] - extents[:, 0] < width)
        & (m[:, 1] + extents[:, 1] > 0) & (m[:, 1] - extents[:, 1] < height)
        & torch.isfinite(m).all(dim=-1)
    )


def project_pinhole(means, quats, log_scales, opacity_logits, camera) -> Projected:
    """Return the EWA projection of ego-frame Gaussians into an `ovrecon.geometry.Camera`.

    Args:
        means: [N, 3] ego-frame centres.
        quats: [N, 4] wxyz rotations (normalised here).
        log_scales: [N, 3] log standard deviations along the rotated axes.
        opacity_logits: [N] logits of the opacities.
        camera: pinhole `Camera` (K, width, height, T_ego_cam).
    """
    import numpy as np
    import torch

    dtype, device = means.dtype, means.device
    T_cam_ego = torch.tensor(np.array(camera.T_cam_ego.matrix), dtype=dtype, device=device)
    K = torch.tensor(np.array(camera.K), dtype=dtype, device=device)
    R, t = T_cam_ego[:3, :3], T_cam_ego[:3, 3]
    means_cam = means @ R.T + t
    x, y, z = means_cam.unbind(-1)
    in_front = z > NEAR_PLANE
    z_safe = torch.where(in_front, z, torch.ones_like(z))
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    u = fx * x / z_safe + cx
    v = fy * y / z_safe + cy
    # Jacobian of the perspective map at the (fov-clamped) point, as 3DGS/gsplat.
    lim_x_pos = (camera.width - float(cx)) / float(fx) * FOV_CLAMP + 0.0
    lim_x_neg = float(cx) / float(fx) * FOV_CLAMP
    lim_y_pos = (camera.height - float(cy)) / float(fy) * FOV_CLAMP
    lim_y_neg = float(cy) / float(fy) * FOV_CLAMP
    tx = z_safe * torch.clamp(x / z_safe, -lim_x_neg, lim_x_pos)
    ty = z_safe * torch.clamp(y / z_safe, -lim_y_neg, lim_y_pos)
    zeros = torch.zeros_like(z)
    J = torch.stack(
        [fx / z_safe, zeros, -fx * tx / (z_safe * z_safe), zeros, fy / z_safe, -fy * ty / (z_safe * z_safe)], dim=-1
    ).reshape(-1, 2, 3)
    cov_ego = quat_scale_to_covariance(quats, log_scales)
    cov_cam = R @ cov_ego @ R.T
    cov2d = J @ cov_cam @ J.transpose(1, 2)
    opacities = torch.sigmoid(opacity_logits)
    conics, extents, ok = _conic_and_extent(cov2d, opacities)
    means2d = torch.stack([u, v], dim=-1)
    valid = in_front & ok & _overlaps_image(means2d, extents, camera.width, camera.height)
    return Projected(means2d, conics, z, opacities, extents, valid, in_front & ok, camera.width, camera.height)


def project_bev(means, quats, log_scales, opacity_logits, bev: BEVCamera) -> Projected:
    """Return the orthographic top-down projection of ego-frame Gaussians onto the BEV grid (z marginalised)."""
    import torch

    if not (bev.half_extent > 0 and bev.resolution > 0 and math.isfinite(bev.height_m)):
        raise InvalidValueError(f"BEVCamera: half_extent and resolution must be > 0, got {bev}")
    inv_res = 1.0 / bev.resolution
    u = (bev.half_extent - means[:, 1]) * inv_res
    v = (bev.half_extent - means[:, 0]) * inv_res
    cov_ego = quat_scale_to_covariance(quats, log_scales)
    # (u, v) = (-y, -x) / res: the xy block with x and y swapped; signs cancel on the diagonal
    # and multiply to +1 on the off-diagonal.
    cov2d = torch.stack(
        [cov_ego[:, 1, 1], cov_ego[:, 0, 1], cov_ego[:, 1, 0], cov_ego[:, 0, 0]], dim=-1
    ).reshape(-1, 2, 2) * (inv_res * inv_res)
    opacities = torch.sigmoid(opacity_logits)
    conics, extents, ok = _conic_and_extent(cov2d, opacities)
    means2d = torch.stack([u, v], dim=-1)
    size = bev.size
    valid = ok & _overlaps_image(means2d, extents, size, size)
    return Projected(means2d, conics, bev.height_m - means[:, 2], opacities, extents, valid, ok, size, size)
