"""Background-masked, object-centred square crops for vision-language classification."""

from __future__ import annotations

import numpy as np

from ovrecon.errors import InvalidValueError
from ovrecon.geometry.checks import require_finite, require_shape
from ovrecon.segment.base import check_image, pixel_range

GREY = (124, 116, 104)  # CLIP's normalisation mean (0.481, 0.458, 0.408) * 255: "no information" for CLIP


def make_masked_crop(image: np.ndarray, mask: np.ndarray, bbox: tuple[float, float, float, float],
                     context: float = 0.1, fill: str | tuple[int, int, int] = "mean") -> np.ndarray:
    """Return the square RGB uint8 crop [S, S, 3] centred on `bbox`, pixels outside `mask` filled.

    The crop is the box grown by `context` of its size on each side, then widened to a square
    around the box centre, so CLIP's resize-and-centre-crop keeps the whole object (a bus is
    not cut to its middle). Pixels outside the mask and outside the image get `fill`: "mean"
    (the image's mean colour: neutral, and no local background leaks into the crop), "grey"
    (CLIP's normalisation mean) or an RGB triple.

    Args:
        image: RGB uint8 [H, W, 3].
        mask: bool [H, W], the object's mask.
        bbox: (u0, v0, u1, v1) in pixels (the instance's 2D box).
        context: margin on each side, as a fraction of the box's longer side.
        fill: "mean", "grey" or (r, g, b).
    """
    image = check_image(image)
    height, width = image.shape[:2]
    mask = require_shape("mask", np.asarray(mask), (height, width)).astype(bool)
    u0, v0, u1, v1 = require_finite("bbox", require_shape("bbox", np.asarray(bbox, float), (4,)))
    if u1 <= u0 or v1 <= v0:
        raise InvalidValueError(f"bbox: empty box (needs u1 > u0 and v1 > v0), got {tuple(bbox)}")
    if context < 0:
        raise InvalidValueError(f"context: must be >= 0, got {context}")

    side = max(u1 - u0, v1 - v0) * (1.0 + 2.0 * context)
    cu, cv = (u0 + u1) / 2.0, (v0 + v1) / 2.0
    c0, c1 = pixel_range(cu - side / 2.0, cu + side / 2.0)
    r0, r1 = pixel_range(cv - side / 2.0, cv + side / 2.0)
    size = max(c1 - c0, r1 - r0, 1)
    c1, r1 = c0 + size, r0 + size

    # Window of the crop that lies inside the image.
    ic0, ic1, ir0, ir1 = max(c0, 0), min(c1, width), max(r0, 0), min(r1, height)
    window = image[ir0:ir1, ic0:ic1] if (ic1 > ic0 and ir1 > ir0) else image[:0, :0]
    window_mask = mask[ir0:ir1, ic0:ic1] if window.size else mask[:0, :0]

    if isinstance(fill, str):
        if fill == "grey":
            colour = np.asarray(GREY, np.uint8)
        elif fill == "mean":
            colour = np.round(image.reshape(-1, 3).mean(axis=0)).astype(np.uint8)
        else:
            raise InvalidValueError(f"fill: expected 'mean', 'grey' or an RGB triple, got {fill!r}")
    else:
        colour = np.asarray(fill)
        if colour.shape != (3,) or np.any(colour < 0) or np.any(colour > 255):
            raise InvalidValueError(f"fill: expected 'mean', 'grey' or an RGB triple in 0..255, got {fill!r}")
        colour = colour.astype(np.uint8)

    crop = np.empty((size, size, 3), np.uint8)
    crop[:] = colour
    if window.size:
        target = crop[ir0 - r0:ir1 - r0, ic0 - c0:ic1 - c0]
        target[window_mask] = window[window_mask]
    return crop

