"""Dense depth priors for BAGS: `lidar` (projected LiDAR + IP-Basic depth completion) and `mono`
(a transformers monocular depth model aligned to LiDAR by least-squares scale and shift).

Convention:
    A depth map is [H, W] float32 metres along the camera's optical axis (camera z), 0 where
    unknown, at the size of the `Camera` it was made for (use `Camera.scaled` for reduced
    resolution).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ovrecon.errors import InvalidValueError, OvreconError

DEPTH_PRIORS = ("lidar", "mono")
MAX_DEPTH = 100.0  # metres; IP-Basic's inversion constant


def sparse_lidar_depth(points_ego: np.ndarray, camera) -> np.ndarray:
    """Return the [H, W] z-buffered depth of ego points [N, 3] projected into `camera` (0 = no return)."""
    proj = camera.project(points_ego)
    depth = np.zeros((camera.height, camera.width), np.float32)
    if not proj.valid.any():
        return depth
    u = proj.uv[proj.valid, 0].astype(np.int64)
    v = proj.uv[proj.valid, 1].astype(np.int64)
    z = proj.depth[proj.valid]
    order = np.argsort(-z)  # far first, so the nearest return is written last
    depth[v[order], u[order]] = z[order]
    return depth


def _diamond(width: int, height: int) -> np.ndarray:
    """Return a uint8 diamond kernel of odd `width` x odd `height`."""
    ys = np.abs(np.arange(height) - height // 2) / max(height // 2, 1)
    xs = np.abs(np.arange(width) - width // 2) / max(width // 2, 1)
    return (xs[None, :] + ys[:, None] <= 1.0 + 1e-9).astype(np.uint8)


@dataclass(frozen=True)
class CompletionConfig:
    """IP-Basic kernels. The default dilation diamond is taller than wide (7 x 11) because a
    32-beam LiDAR (nuScenes) leaves larger vertical than horizontal gaps between its rings."""

    dilate_width: int = 7
    dilate_height: int = 11
    close_size: int = 5
    fill_size: int = 9
    median: int = 5
    bilateral: tuple[int, float, float] = (5, 1.5, 2.0)


def complete_depth(sparse: np.ndarray, config: CompletionConfig = CompletionConfig()) -> np.ndarray:
    """Return a dense [H, W] depth from a sparse one (0 = empty) by IP-Basic-style morphology.

    Steps (Ku et al. 2018): invert (near values become large so dilation favours the nearest
    surface), diamond dilate, close, fill remaining holes with a large dilation, median and
    bilateral blur, invert back. Pixels left empty stay 0.
    """
    import cv2

    depth = np.asarray(sparse, np.float32).copy()
    valid = depth > 0.1
    depth[valid] = MAX_DEPTH - depth[valid]
    depth[~valid] = 0
    depth = cv2.dilate(depth, _diamond(config.dilate_width, config.dilate_height))
    depth = cv2.morphologyEx(depth, cv2.MORPH_CLOSE, np.ones((config.close_size, config.close_size), np.uint8))
    empty = depth < 0.1
    filled = cv2.dilate(depth, np.ones((config.fill_size, config.fill_size), np.uint8))
    depth[empty] = filled[empty]
    blurred = cv2.medianBlur(depth, config.median)
    keep = depth > 0.1
    depth[keep] = blurred[keep]
    d, sc, ss = config.bilateral
    blurred = cv2.bilateralFilter(depth, d, sc, ss)
    depth[keep] = blurred[keep]
    out = np.zeros_like(depth)
    valid = depth > 0.1
    out[valid] = MAX_DEPTH - depth[valid]
    return np.clip(out, 0, MAX_DEPTH).astype(np.float32)


def align_scale_shift(prediction: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Return (s * prediction + t, s, t) with s, t the least-squares fit to `target` where target > 0."""
    valid = (target > 0) & np.isfinite(prediction)
    if valid.sum() < 2:
        raise InvalidValueError("align_scale_shift: fewer than 2 pixels with a LiDAR depth to align to")
    A = np.stack([prediction[valid], np.ones(int(valid.sum()))], axis=1).astype(np.float64)
    (s, t), *_ = np.linalg.lstsq(A, target[valid].astype(np.float64), rcond=None)
    return (s * prediction + t).astype(np.float32), float(s), float(t)


class MonoDepth:
    """A transformers depth-estimation model loaded from a local directory or a cached hub id (offline)."""

    def __init__(self, model: str | os.PathLike, device: str = "cpu"):
        try:
            from transformers import AutoModelForDepthEstimation
        except ImportError as exc:
            raise OvreconError("depth prior 'mono' needs transformers: pip install 'ovrecon[models]'") from exc
        try:
            self.model = AutoModelForDepthEstimation.from_pretrained(str(model), local_files_only=True).to(device).eval()
        except OSError as exc:
            raise OvreconError(f"depth model '{model}': not found locally (no download is attempted): {exc}") from None
        self.device = device
        size = getattr(self.model.config, "image_size", None) or 518
        self.patch = int(getattr(self.model.config, "patch_size", None)
                         or getattr(getattr(self.model.config, "backbone_config", None), "patch_size", 14) or 14)
        self.size = int(size) if isinstance(size, int) else int(size[0])

    def predict(self, image: np.ndarray) -> np.ndarray:
        """Return the model's raw [H, W] prediction for an RGB image [H, W, 3] in [0, 1] (resized back)."""
        import torch
        import torch.nn.functional as F

        h, w = image.shape[:2]
        side = max(self.patch, (self.size // self.patch) * self.patch)
        x = torch.as_tensor(image, dtype=torch.float32).permute(2, 0, 1)[None]
        x = F.interpolate(x, size=(side, side), mode="bilinear", align_corners=False)
        mean = torch.tensor([0.485, 0.456, 0.406])[:, None, None]
        std = torch.tensor([0.229, 0.224, 0.225])[:, None, None]
        with torch.no_grad():
            out = self.model(pixel_values=((x - mean) / std).to(self.device)).predicted_depth
        pred = F.interpolate(out[:, None].float().cpu(), size=(h, w), mode="bilinear", align_corners=False)
        return pred[0, 0].numpy()


def depth_prior(kind: str, points_ego: np.ndarray, camera, image: np.ndarray | None = None, mono: MonoDepth | None = None,
                completion: CompletionConfig = CompletionConfig()) -> np.ndarray:
    """Return the dense [H, W] prior of `kind` ("lidar" or "mono") for `camera`.

    Raises `InvalidValueError` when no LiDAR point projects into the camera (neither prior can
    be made or aligned without one).
    """
    if kind not in DEPTH_PRIORS:
        raise InvalidValueError(f"depth prior: expected one of {DEPTH_PRIORS}, got {kind!r}")
    sparse = sparse_lidar_depth(points_ego, camera)
    if not (sparse > 0).any():
        raise InvalidValueError(f"{camera.name}: no LiDAR point projects into the camera, no valid depth")
    if kind == "lidar":
        return complete_depth(sparse, completion)
    if mono is None or image is None:
        raise InvalidValueError("depth prior 'mono' needs a MonoDepth model and the image")
    aligned, _, _ = align_scale_shift(mono.predict(image), sparse)
    return np.clip(aligned, 0, MAX_DEPTH)
