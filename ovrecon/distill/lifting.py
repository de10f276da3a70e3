"""GaussianLSS lifting: a depth distribution per feature pixel -> one 3D Gaussian per pixel (ego frame).

Convention:
    Depth is camera z (metres), discretised into ``bins`` centres (default 64 from 1 to 61 m).
    A feature pixel (row i, col j) of an h x w map over a W x H image looks along the ray through
    the image point (u, v) = ((j + 0.5) W / w, (i + 0.5) H / h): ``r_cam = K^-1 [u, v, 1]`` (z = 1,
    so the point at depth d is ``d r``), ``r_ego = R_ego_cam r_cam``. With p = softmax(depth
    logits), the pixel's Gaussian has mean ``o + E[d] r_ego`` and covariance the depth-weighted
    covariance of the bin points, ``Var[d] r_ego r_ego^T``, plus ``floor * I``. That covariance
    has the axis a = r_ego / |r_ego| (variance ``Var[d] |r|^2 + floor``) and two perpendicular
    axes (variance ``floor``), so it is passed to the rasterizer exactly as a quaternion taking
    +x to +-a (the sign with a non-negative x, which keeps the quaternion away from its
    singularity) and log-scales. Gaussians with opacity <= `min_opacity` are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ovrecon.errors import InvalidValueError, ShapeError

DEPTH_MIN = 1.0
DEPTH_MAX = 61.0
DEPTH_BINS = 64
LIFT_FLOOR = 0.01  # m^2 added to every pixel Gaussian's covariance
MIN_OPACITY = 0.01


def depth_bins(count: int = DEPTH_BINS, near: float = DEPTH_MIN, far: float = DEPTH_MAX) -> np.ndarray:
    """Return `count` depth-bin centres [count] evenly spaced from `near` to `far` metres."""
    if count < 2 or not 0 < near < far:
        raise InvalidValueError(f"depth bins: need count >= 2 and 0 < near < far, got {count}, {near}, {far}")
    return np.linspace(near, far, count)


@dataclass(frozen=True, eq=False)
class PixelRays:
    """The rays of the feature pixels of V cameras (ego frame, float tensors).

    Attributes:
        origins: [V, 3] camera centres.
        directions: [V, P, 3] r_ego (camera z = 1 scaling), P = h * w, row-major.
    """

    origins: "object"
    directions: "object"


def pixel_rays(cameras, feat_height: int, feat_width: int, dtype=None, device="cpu") -> PixelRays:
    """Return the `PixelRays` of an h x w feature map over each `Camera` (all of one image size)."""
    import torch

    if feat_height < 1 or feat_width < 1:
        raise InvalidValueError(f"feature map: expected a positive size, got {feat_height}x{feat_width}")
    dtype = dtype or torch.float32
    origins, dirs = [], []
    for cam in cameras:
        jj, ii = np.meshgrid(np.arange(feat_width), np.arange(feat_height), indexing="xy")
        u = (jj.reshape(-1) + 0.5) * cam.width / feat_width
        v = (ii.reshape(-1) + 0.5) * cam.height / feat_height
        r_cam = np.linalg.solve(cam.K, np.stack([u, v, np.ones_like(u)]))  # [3, P]
        dirs.append((cam.T_ego_cam.rotation @ r_cam).T)
        origins.append(cam.T_ego_cam.translation)
    return PixelRays(torch.as_tensor(np.stack(origins), dtype=dtype, device=device),
                     torch.as_tensor(np.stack(dirs), dtype=dtype, device=device))


@dataclass(frozen=True, eq=False)
class PixelGaussians:
    """The lifted Gaussians of all kept feature pixels (differentiable torch tensors).

    Attributes:
        means: [N, 3] ego frame; covariances: [N, 3, 3]; quats: [N, 4] wxyz; log_scales: [N, 3];
        opacity_logits: [N]; features: [N, C]; pixel: [N] long, index into the V * P pixels.
    """

    means: "object"
    covariances: "object"
    quats: "object"
    log_scales: "object"
    opacity_logits: "object"
    features: "object"
    pixel: "object"


def ray_quaternions(directions):
    """Return unit wxyz quaternions [..., 4] rotating +x onto +-directions [..., 3] (the sign with x >= 0)."""
    import torch

    a = directions / directions.norm(dim=-1, keepdim=True)
    s = torch.where(a[..., :1] < 0, -torch.ones_like(a[..., :1]), torch.ones_like(a[..., :1]))
    b = a * s
    # q = (1 + e_x . b, e_x x b) normalised: e_x x b = (0, -b_z, b_y); 1 + b_x >= 1, never singular.
    q = torch.stack([1.0 + b[..., 0], torch.zeros_like(b[..., 0]), -b[..., 2], b[..., 1]], dim=-1)
    return q / q.norm(dim=-1, keepdim=True)


def lift(depth_logits, features, opacity_logits, rays: PixelRays, bins, floor: float = LIFT_FLOOR,
         min_opacity: float = MIN_OPACITY) -> PixelGaussians:
    """Return the `PixelGaussians` of V views' feature pixels (see the module's Convention).

    Args:
        depth_logits: [V, B, h, w] logits over the B depth bins.
        features: [V, C, h, w] per-pixel features splatted into BEV.
        opacity_logits: [V, h, w] logits of the per-pixel opacity.
        rays: `PixelRays` with P = h * w.
        bins: [B] depth-bin centres (metres, tensor or array).
        floor: isotropic variance (m^2) added to every covariance.
        min_opacity: pixels with sigmoid(opacity_logits) <= this are dropped.
    """
    import torch

    if depth_logits.ndim != 4:
        raise ShapeError(f"depth_logits: expected shape (V, B, h, w), got {tuple(depth_logits.shape)}")
    V, B, h, w = depth_logits.shape
    P = h * w
    if features.ndim != 4 or tuple(features.shape[::2]) != (V, h) or features.shape[3] != w:
        raise ShapeError(f"features: expected shape ({V}, C, {h}, {w}), got {tuple(features.shape)}")
    if tuple(opacity_logits.shape) != (V, h, w):
        raise ShapeError(f"opacity_logits: expected shape ({V}, {h}, {w}), got {tuple(opacity_logits.shape)}")
    if tuple(rays.directions.shape) != (V, P, 3):
        raise ShapeError(f"rays: expected directions of shape ({V}, {P}, 3), got {tuple(rays.directions.shape)}")
    if floor <= 0:
        raise InvalidValueError(f"floor: must be > 0, got {floor}")
    d = torch.as_tensor(bins, dtype=depth_logits.dtype, device=depth_logits.device)
    if d.shape != (B,):
        raise ShapeError(f"bins: expected shape ({B},), got {tuple(d.shape)}")
    p = torch.softmax(depth_logits, dim=1).reshape(V, B, P)  # [V, B, P]
    mean_d = (p * d[None, :, None]).sum(1)  # [V, P]
    var_d = (p * (d[None, :, None] - mean_d[:, None, :]) ** 2).sum(1)
    r = rays.directions  # [V, P, 3]
    means = rays.origins[:, None, :] + mean_d[..., None] * r
    eye = torch.eye(3, dtype=r.dtype, device=r.device)
    covs = var_d[..., None, None] * (r[..., :, None] * r[..., None, :]) + floor * eye
    r_norm2 = (r * r).sum(-1)
    log_par = 0.5 * torch.log(var_d * r_norm2 + floor)
    log_perp = torch.full_like(log_par, 0.5 * float(np.log(floor)))
    log_scales = torch.stack([log_par, log_perp, log_perp], dim=-1)
    quats = ray_quaternions(r)
    feats = features.reshape(V, -1, P).transpose(1, 2)  # [V, P, C]
    op = opacity_logits.reshape(V, P)
    keep = (torch.sigmoid(op.detach()) > min_opacity).reshape(-1)
    pixel = torch.nonzero(keep).reshape(-1)
    flat = lambda t: t.reshape(V * P, *t.shape[2:])[pixel]  # noqa: E731
    return PixelGaussians(flat(means), flat(covs), flat(quats), flat(log_scales), flat(op), flat(feats), pixel)
