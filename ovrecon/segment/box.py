"""The `box` segmenter: the filled projected hull, a cheap baseline that needs no image content."""

from __future__ import annotations

import numpy as np

from ovrecon.segment.base import BoxPrompt, MaskResult, Segmenter, check_image, check_prompts, prior_mask


class BoxSegmenter(Segmenter):
    """Return each prompt's projected hull (clipped to its box; the box itself without a hull), score 1."""

    name = "box"

    def segment(self, image: np.ndarray, prompts: list[BoxPrompt]) -> list[MaskResult]:
        """Return one filled-hull `MaskResult` per prompt."""
        image = check_image(image)
        height, width = image.shape[:2]
        boxes = check_prompts(prompts, width, height)
        return [MaskResult(prior_mask(p, b, width, height), 1.0) for p, b in zip(prompts, boxes)]
