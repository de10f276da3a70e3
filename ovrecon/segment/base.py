"""The segmentation interface: box prompts in, one mask per prompt out.

Convention:
    Pixel coordinates follow `ovrecon.geometry.camera`: (u, v) with u along the width, (0, 0)
    the top-left corner of the top-left pixel, so pixel (row i, col j) has its centre at
    (u, v) = (j + 0.5, i + 0.5). A pixel belongs to a box ``(u0, v0, u1, v1)`` when its centre
    lies in ``[u0, u1) x [v0, v1)``, and to a polygon when its centre lies inside it. Every
    backend returns masks of the full image size, clipped to the prompt's box (one 2D
    instance per 3D box: a mask never reaches outside the box it was prompted with).
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass

import numpy as np

from ovrecon.errors import InvalidValueError
from ovrecon.geometry.checks import require_finite, require_shape


@dataclass(frozen=True, eq=False)
class BoxPrompt:
    """One object to segment: its 2D box, projected hull and LiDAR point prompts (pixels).

    Attributes:
        box_xyxy: (u0, v0, u1, v1), the projected box's 2D extent in pixels.
        hull: [M, 2] the projected 3D box's convex hull (pixels), or None (then the box is the prior).
        fg_points: [P, 2] pixels of the box's own LiDAR points (sure foreground), or None.
        bg_points: [Q, 2] pixels of LiDAR points outside every box (sure background), or None.
    """

    box_xyxy: tuple[float, float, float, float]
    hull: np.ndarray | None = None
    fg_points: np.ndarray | None = None
    bg_points: np.ndarray | None = None

    def __post_init__(self):
        box = require_finite("box_xyxy", require_shape("box_xyxy", np.asarray(self.box_xyxy, float), (4,)))
        object.__setattr__(self, "box_xyxy", tuple(float(x) for x in box))
        for name in ("hull", "fg_points", "bg_points"):
            value = getattr(self, name)
            if value is not None:
                value = require_finite(name, require_shape(name, np.asarray(value, float), (None, 2)))
                object.__setattr__(self, name, value)


@dataclass(frozen=True, eq=False)
class MaskResult:
    """A segmentation: the mask [H, W] bool (full image) and the backend's confidence in [0, 1]."""

    mask: np.ndarray
    score: float

    @property
    def area(self) -> int:
        return int(np.count_nonzero(self.mask))


class Segmenter(abc.ABC):
    """A box-prompted segmenter: ``segment(image, prompts) -> one MaskResult per prompt``."""

    name: str = ""

    @abc.abstractmethod
    def segment(self, image: np.ndarray, prompts: list[BoxPrompt]) -> list[MaskResult]:
        """Return one `MaskResult` per prompt, in order, for the RGB uint8 image [H, W, 3]."""

    def config(self) -> dict:
        """Return the resolved options of this backend (saved in the run manifest)."""
        return {"name": self.name}


def check_image(image: np.ndarray) -> np.ndarray:
    """Return `image` after checking it is an RGB uint8 array [H, W, 3] with H, W > 0."""
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise InvalidValueError(f"image: expected dtype uint8 (RGB 0..255), got {image.dtype}")
    image = require_shape("image", image, (None, None, 3))
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise InvalidValueError(f"image: empty image of shape {image.shape}")
    return image


def check_prompts(prompts: list[BoxPrompt], width: int, height: int) -> list[tuple[float, float, float, float]]:
    """Return each prompt's box clipped to the image, after checking it is non-empty and overlaps it."""
    boxes = []
    for k, prompt in enumerate(prompts):
        if not isinstance(prompt, BoxPrompt):
            raise InvalidValueError(f"prompts[{k}]: expected a BoxPrompt, got {type(prompt).__name__}")
        u0, v0, u1, v1 = prompt.box_xyxy
        if u1 <= u0 or v1 <= v0:
            raise InvalidValueError(f"prompts[{k}].box_xyxy: empty box (needs u1 > u0 and v1 > v0), got {prompt.box_xyxy}")
        cu0, cv0, cu1, cv1 = max(u0, 0.0), max(v0, 0.0), min(u1, float(width)), min(v1, float(height))
        if not covers_pixel_centre((cu0, cv0, cu1, cv1)):
            raise InvalidValueError(
                f"prompts[{k}].box_xyxy: {prompt.box_xyxy} covers no pixel centre of the {width}x{height} image"
            )
        boxes.append((cu0, cv0, cu1, cv1))
    return boxes


def covers_pixel_centre(box_xyxy: tuple[float, float, float, float]) -> bool:
    """Return whether a box (u0, v0, u1, v1) holds at least one pixel centre (i + 0.5, j + 0.5)."""
    (c0, c1), (r0, r1) = pixel_range(box_xyxy[0], box_xyxy[2]), pixel_range(box_xyxy[1], box_xyxy[3])
    return c1 > c0 and r1 > r0


def pixel_range(a: float, b: float) -> tuple[int, int]:
    """Return the half-open index range [i0, i1) of pixels whose centres i + 0.5 lie in [a, b)."""
    return int(math.ceil(a - 0.5)), int(math.ceil(b - 0.5))


def box_mask(box_xyxy: tuple[float, float, float, float], width: int, height: int) -> np.ndarray:
    """Return the bool mask [H, W] of the pixels whose centres lie in the box."""
    u0, v0, u1, v1 = box_xyxy
    c0, c1 = (min(max(i, 0), width) for i in pixel_range(u0, u1))
    r0, r1 = (min(max(i, 0), height) for i in pixel_range(v0, v1))
    mask = np.zeros((height, width), dtype=bool)
    mask[r0:r1, c0:c1] = True
    return mask


def polygon_mask(polygon: np.ndarray, width: int, height: int, offset: tuple[float, float] = (0.0, 0.0),
                 scale: float = 1.0) -> np.ndarray:
    """Return the bool mask [H, W] of the pixels whose centres lie inside `polygon` [M, 2] (pixels).

    The polygon is first mapped by ``(uv - offset) * scale`` (to draw it into a crop). Exact
    even-odd scanline fill at pixel-centre rows, with half-open spans ``[x_in, x_out)``, so
    adjacent polygons never share a pixel (cv2.fillPoly also paints pixels its outline
    touches, about one extra pixel per boundary row).
    """
    polygon = require_shape("polygon", np.asarray(polygon, float), (None, 2))
    mask = np.zeros((height, width), dtype=bool)
    if len(polygon) < 3:
        return mask
    pts = (polygon - np.asarray(offset, float)) * scale
    r0, r1 = (min(max(i, 0), height) for i in pixel_range(pts[:, 1].min(), pts[:, 1].max() + 1e-9))
    if r1 <= r0:
        return mask
    y = np.arange(r0, r1, dtype=np.float64)[:, None] + 0.5  # [R, 1] row centres
    a, b = pts, np.roll(pts, -1, axis=0)  # edges a -> b, [M, 2]
    ya, yb = a[None, :, 1], b[None, :, 1]
    crosses = ((ya <= y) & (y < yb)) | ((yb <= y) & (y < ya))  # [R, M], half-open in y
    with np.errstate(divide="ignore", invalid="ignore"):
        x = a[None, :, 0] + (y - ya) * (b[None, :, 0] - a[None, :, 0]) / (yb - ya)
    x = np.sort(np.where(crosses, x, np.inf), axis=1)  # crossings first, in order along each row
    # Even-odd pairs (x[0], x[1]), (x[2], x[3]), ...; a difference array per row fills the spans.
    starts, stops = x[:, 0::2], x[:, 1::2][:, : x[:, 0::2].shape[1]]
    if stops.shape[1] < starts.shape[1]:
        starts = starts[:, : stops.shape[1]]
    valid = np.isfinite(starts) & np.isfinite(stops)
    rows = np.broadcast_to(np.arange(r1 - r0)[:, None], starts.shape)[valid]
    c_start = np.clip(np.ceil(starts[valid] - 0.5), 0, width).astype(np.int64)
    c_stop = np.clip(np.ceil(stops[valid] - 0.5), 0, width).astype(np.int64)
    diff = np.zeros((r1 - r0, width + 1), np.int32)
    np.add.at(diff, (rows, c_start), 1)
    np.add.at(diff, (rows, c_stop), -1)
    mask[r0:r1] = np.cumsum(diff, axis=1)[:, :width] > 0
    return mask


def prior_mask(prompt: BoxPrompt, box_xyxy: tuple[float, float, float, float], width: int, height: int) -> np.ndarray:
    """Return the prompt's prior region [H, W] bool: its hull clipped to its box (the box if no hull)."""
    inside_box = box_mask(box_xyxy, width, height)
    if prompt.hull is None or len(prompt.hull) < 3:
        return inside_box
    return polygon_mask(prompt.hull, width, height) & inside_box
