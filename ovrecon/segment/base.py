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
        c0, c1 = pixel_range(cu0, cu1)
        r0, r1 = pixel_range(cv0, cv1)
        if c1 <= c0 or r1 <= r0:
            raise InvalidValueError(
                f"prompts[{k}].box_xyxy: {prompt.box_xyxy} covers no pixel centre of the {width}x{height} image"
            )
        boxes.append((cu0, cv0, cu1, cv1))
    return boxes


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
    """Return the bool mask [H, W] of pixel centres inside `polygon` [M, 2] (pixels, convex or not).

    The polygon is first mapped by ``(uv - offset) * scale`` (to draw it into a crop). Uses
    cv2.fillPoly with 4 fractional bits; cv2 puts integer coordinates at pixel centres, so the
    half-pixel shift of the convention is applied here.
    """
    import cv2

    polygon = require_shape("polygon", np.asarray(polygon, float), (None, 2))
    mask = np.zeros((height, width), dtype=np.uint8)
    if len(polygon) < 3:
        return mask.astype(bool)
    pts = ((polygon - np.asarray(offset, float)) * scale - 0.5) * 16.0
    # Keep coordinates inside int32 range for boxes projected far off-image.
    pts = np.clip(np.round(pts), -(2**26), 2**26).astype(np.int32)
    cv2.fillPoly(mask, [pts.reshape(-1, 1, 2)], 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def prior_mask(prompt: BoxPrompt, box_xyxy: tuple[float, float, float, float], width: int, height: int) -> np.ndarray:
    """Return the prompt's prior region [H, W] bool: its hull clipped to its box (the box if no hull)."""
    inside_box = box_mask(box_xyxy, width, height)
    if prompt.hull is None or len(prompt.hull) < 3:
        return inside_box
    return polygon_mask(prompt.hull, width, height) & inside_box
