"""Training and inference inputs of the student: camera images at the student's size, BEV targets.

Convention (the open-vocabulary protocol):
    Targets are [K, S, S] on the student's BEV grid, one channel per training class, with a
    per-channel supervision mask. Base classes come from GT: only the annotations whose
    detection class is a base class are rasterized (novel GT is never read), and cells covered
    only by base boxes below ``min_visibility`` are unsupervised for every base channel, as in
    evaluation. Novel classes come only from the PBL pseudo-label raster of the label run
    (``bev/<sample>.npz``), every cell supervised; without pseudo-labels (``base_only``) the
    novel channels are unsupervised and learn nothing but what the text embeddings share.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ovrecon.errors import InvalidValueError


@dataclass(frozen=True, eq=False)
class StudentInput:
    """One sample's images at the student's size and its cameras (ego frame of the sample)."""

    token: str
    images: "object"  # [V, 3, H, W] float32 tensor in [0, 1]
    cameras: list


def resized_images(sample, width: int, height: int):
    """Return (images [V, 3, H, W] uint8 resized bilinearly to width x height, the V cameras scaled to that size)."""
    from PIL import Image

    from ovrecon.images import read_camera_image

    if not sample.cameras:
        raise InvalidValueError(f"sample {sample.token}: no camera images (the student is camera-only)")
    images, cameras = [], []
    for channel in sample.cameras:
        cam = sample.cameras[channel]
        pixels = Image.fromarray(read_camera_image(cam, "RGB")).resize((width, height), Image.BILINEAR)
        images.append(np.asarray(pixels, np.uint8).transpose(2, 0, 1))
        cameras.append(cam.camera.scaled(width, height))
    return np.stack(images), cameras


def load_student_input(sample, width: int, height: int) -> StudentInput:
    """Return the `StudentInput` of a dataset sample: its camera images resized to width x height."""
    import torch

    images, cameras = resized_images(sample, width, height)
    return StudentInput(sample.token, torch.as_tensor(images).float().div_(255.0), cameras)


def depth_targets(lidar: np.ndarray, views: int, width: int, height: int, feat_height: int, feat_width: int,
                  bins, affines=None) -> np.ndarray:
    """Return the depth-bin target [V, h, w] int64 of each feature pixel (-1 = no LiDAR return), BEVDepth's recipe.

    Args:
        lidar: [N, 4] (view, u, v, depth) of the returns in the (cached) images of width x height.
        views, width, height: the V images' count and size; feat_height, feat_width: the feature map.
        bins: [B] depth-bin centres (evenly spaced, as `ovrecon.distill.lifting.depth_bins`).
        affines: optional [V, 3, 3] image-augmentation affines applied to (u, v) first.

    A return at pixel (u, v) falls into feature pixel (floor(v h / H), floor(u w / W)); a feature
    pixel takes its nearest return, binned to the nearest centre; depths beyond half a bin outside
    [bins[0], bins[-1]] are ignored.
    """
    bins = np.asarray(bins, np.float64)
    step = (bins[-1] - bins[0]) / (len(bins) - 1)
    out = np.full(views * feat_height * feat_width, np.inf)
    if len(lidar):
        view = lidar[:, 0].astype(np.int64)
        uv = lidar[:, 1:3].astype(np.float64)
        depth = lidar[:, 3].astype(np.float64)
        if affines is not None:
            A = np.asarray(affines, np.float64)[view]  # [N, 3, 3]
            uv = np.einsum("nij,nj->ni", A[:, :2, :2], uv) + A[:, :2, 2]
        keep = ((uv[:, 0] >= 0) & (uv[:, 0] < width) & (uv[:, 1] >= 0) & (uv[:, 1] < height)
                & (depth >= bins[0] - step / 2) & (depth < bins[-1] + step / 2) & (view >= 0) & (view < views))
        i = np.floor(uv[keep, 1] * feat_height / height).astype(np.int64)
        j = np.floor(uv[keep, 0] * feat_width / width).astype(np.int64)
        flat = (view[keep] * feat_height + i) * feat_width + j
        np.minimum.at(out, flat, depth[keep])
    target = np.full(out.shape, -1, np.int64)
    hit = np.isfinite(out)
    target[hit] = np.clip(np.floor((out[hit] - bins[0]) / step + 0.5), 0, len(bins) - 1).astype(np.int64)
    return target.reshape(views, feat_height, feat_width)


def training_targets(sample, classes, base, grid, pseudo=None, min_visibility: int = 2):
    """Return (targets [K, S, S] float32, supervised [K, S, S] bool) of one sample (see the module's Convention).

    Args:
        sample: dataset sample with GT annotations.
        classes: the K training class names (channel order).
        base: the names among `classes` taken from GT.
        grid: the student's `BEVGrid`.
        pseudo: the PBL `BEVRaster` of the sample (the label run's, on the default grid) or None.
    """
    from ovrecon.bev.rasterize import rasterize_boxes
    from ovrecon.evaluate import evaluation_mask

    base = [c for c in classes if c in set(base)]
    if not sample.has_annotations and base:
        raise InvalidValueError(f"sample {sample.token}: no GT annotations for the base classes")
    keep = [a for a in sample.annotations if a.detection_class in set(base)]
    gt = rasterize_boxes([a.box for a in keep], [a.detection_class for a in keep], base, grid,
                         [a.visibility for a in keep])
    valid = evaluation_mask(gt.visibility, min_visibility)
    S = grid.size
    targets = np.zeros((len(classes), S, S), np.float32)
    supervised = np.zeros((len(classes), S, S), bool)
    for k, name in enumerate(classes):
        if name in base:
            targets[k] = gt.channel(name)
            supervised[k] = valid
        elif pseudo is not None:
            if name not in pseudo.classes:
                raise InvalidValueError(f"pseudo-labels of sample {sample.token} have no class '{name}' "
                                        f"(they have {', '.join(pseudo.classes)})")
            targets[k] = resample_raster(pseudo.channel(name), pseudo.grid, grid)
            supervised[k] = True
    return targets, supervised


def nearest_source_cells(dst_grid, src_grid, R: np.ndarray | None = None) -> np.ndarray:
    """Return [S_dst, S_dst] int64: for each cell centre p' of `dst_grid`, the flat index in `src_grid` of the cell
    nearest to R^T p' (R an orthogonal BEV matrix, None = identity), -1 where that point is outside `src_grid`."""
    rows, cols = np.meshgrid(np.arange(dst_grid.size), np.arange(dst_grid.size), indexing="ij")
    x, y = dst_grid.cell_to_xy(rows, cols)
    if R is not None:
        x, y = np.asarray(R)[:2, :2].T @ np.stack([x.ravel(), y.ravel()])  # R^-1 = R^T
    r, c = src_grid.xy_to_cell(x, y)
    r, c = np.floor(r + 0.5).astype(np.int64), np.floor(c + 0.5).astype(np.int64)
    inside = (r >= 0) & (r < src_grid.size) & (c >= 0) & (c < src_grid.size)
    return np.where(inside, r * src_grid.size + c, -1).reshape(dst_grid.shape)


def resample_raster(channel: np.ndarray, src_grid, dst_grid) -> np.ndarray:
    """Return a {0, 1} raster [S, S] on `src_grid` resampled to `dst_grid` (cell centres, nearest cell)."""
    if src_grid == dst_grid:
        return channel.astype(np.float32)
    src = nearest_source_cells(dst_grid, src_grid)
    out = np.zeros(dst_grid.shape, np.float32)
    out[src >= 0] = channel.reshape(-1)[src[src >= 0]]
    return out
