"""GrabCut masks initialised from the projected 3D box and its LiDAR points (needs no weights)."""

from __future__ import annotations

import numpy as np

from ovrecon.errors import InvalidValueError
from ovrecon.segment.base import (
    BoxPrompt, MaskResult, Segmenter, box_mask, check_image, check_prompts, pixel_range, prior_mask,
)

# cv2.GC_BGD, GC_FGD, GC_PR_BGD, GC_PR_FGD (fixed by OpenCV; spelled out so cv2 loads lazily).
GC_BGD, GC_FGD, GC_PR_BGD, GC_PR_FGD = 0, 1, 2, 3


class GrabCutSegmenter(Segmenter):
    """OpenCV GrabCut on a downscaled crop around each box, seeded by the 3D box and LiDAR.

    Initial labels (in the crop): outside the box dilated by `box_margin` = sure background;
    inside it, the projected hull = probable foreground and the rest = probable background;
    disks of radius `point_radius` around the box's own LiDAR points = sure foreground, and
    around LiDAR points outside every box = sure background. The crop spans the box plus
    `context` of its size on each side (GrabCut learns the background colours there) and is
    downscaled so that its long side is at most `max_side` pixels. The result is upsampled
    back and clipped to the box.

    Score: the IoU between the mask and the prior region (hull within the box), i.e. how much
    of the geometric prior GrabCut kept; 1 for masks that fall back to the prior (boxes under
    `min_side` pixels, where GrabCut has too little to learn from).

    Args:
        iterations: GrabCut iterations (DESIGN.md: ~0.12 s for 1, ~0.23 s for 5 at 400x225). 1
            (measured on data_samples' exact GT masks, GT boxes as prompts, keyframes 0/3/6/9, 155
            instances): mean mask IoU 0.694 vs 0.686 with 2, segmentation 0.38 vs 0.55 s per keyframe:
            the LiDAR point seeds already fix most labels, a second pass adds nothing.
        max_side: long side of the working crop, pixels. 160 (measured on data_samples' exact GT masks,
            GT boxes as prompts): mean mask IoU 0.678 vs 0.687 at 256, and the real keyframe labels in
            1.59 s instead of 2.85 s on one core (128: 0.669, 1.30 s).
        context: background margin around the box, as a fraction of the box's size.
        box_margin: dilation of the box before "outside = sure background", working pixels.
        point_radius: radius of the disks drawn around point prompts, working pixels.
        min_side: boxes whose short side (full-resolution pixels) is below this get the prior.
    """

    name = "grabcut"

    def __init__(self, iterations: int = 1, max_side: int = 160, context: float = 0.25, box_margin: int = 2,
                 point_radius: int = 2, min_side: int = 6):
        if int(iterations) < 1:
            raise InvalidValueError(f"grabcut: iterations must be >= 1, got {iterations}")
        if int(max_side) < 16:
            raise InvalidValueError(f"grabcut: max_side must be >= 16 pixels, got {max_side}")
        if not 0 <= float(context) <= 4:
            raise InvalidValueError(f"grabcut: context must be in [0, 4], got {context}")
        if int(box_margin) < 0 or int(point_radius) < 0 or int(min_side) < 1:
            raise InvalidValueError("grabcut: box_margin and point_radius must be >= 0 and min_side >= 1")
        self.iterations = int(iterations)
        self.max_side = int(max_side)
        self.context = float(context)
        self.box_margin = int(box_margin)
        self.point_radius = int(point_radius)
        self.min_side = int(min_side)

    def config(self) -> dict:
        return {"name": self.name, "iterations": self.iterations, "max_side": self.max_side, "context": self.context,
                "box_margin": self.box_margin, "point_radius": self.point_radius, "min_side": self.min_side}

    def segment(self, image: np.ndarray, prompts: list[BoxPrompt]) -> list[MaskResult]:
        """Return one GrabCut `MaskResult` per prompt (full-size masks clipped to each box)."""
        image = check_image(image)
        height, width = image.shape[:2]
        boxes = check_prompts(prompts, width, height)
        # cv2 works on BGR; the colour order does not change GrabCut's result, only its cost.
        return [self._segment_one(image, prompt, box) for prompt, box in zip(prompts, boxes)]

    def _segment_one(self, image: np.ndarray, prompt: BoxPrompt, box: tuple[float, float, float, float]) -> MaskResult:
        import cv2

        height, width = image.shape[:2]
        u0, v0, u1, v1 = box
        # Crop (integer pixel window) = box + context, clipped to the image. Everything below
        # works in this window; only the returned mask is full-size.
        pad_u, pad_v = self.context * (u1 - u0), self.context * (v1 - v0)
        c0, c1 = pixel_range(max(u0 - pad_u, 0.0), min(u1 + pad_u, float(width)))
        r0, r1 = pixel_range(max(v0 - pad_v, 0.0), min(v1 + pad_v, float(height)))
        crop_w, crop_h = c1 - c0, r1 - r0
        box_crop = (u0 - c0, v0 - r0, u1 - c0, v1 - r0)
        hull_crop = None if prompt.hull is None else prompt.hull - [c0, r0]
        prior = prior_mask(BoxPrompt(box_crop, hull_crop), box_crop, crop_w, crop_h)

        def full_size(mask_crop: np.ndarray) -> np.ndarray:
            mask = np.zeros((height, width), dtype=bool)
            mask[r0:r1, c0:c1] = mask_crop
            return mask

        if min(u1 - u0, v1 - v0) < self.min_side or not prior.any():
            return MaskResult(full_size(prior), 1.0)

        scale = min(1.0, self.max_side / max(crop_w, crop_h))
        work_w, work_h = max(1, int(round(crop_w * scale))), max(1, int(round(crop_h * scale)))
        sx, sy = work_w / crop_w, work_h / crop_h
        crop = np.ascontiguousarray(image[r0:r1, c0:c1, ::-1])
        work = crop if (work_w, work_h) == (crop_w, crop_h) else cv2.resize(crop, (work_w, work_h), interpolation=cv2.INTER_AREA)

        # Initial labels in working pixels; the box maps by (u - c0) * sx.
        def to_work(uv: np.ndarray) -> np.ndarray:
            return (uv - [c0, r0]) * [sx, sy]

        labels = np.full((work_h, work_w), GC_BGD, np.uint8)
        wu0, wv0 = to_work(np.array([u0, v0]))
        wu1, wv1 = to_work(np.array([u1, v1]))
        m = self.box_margin
        inside = box_mask((wu0 - m, wv0 - m, wu1 + m, wv1 + m), work_w, work_h)
        labels[inside] = GC_PR_BGD
        hull_work = prior_mask(
            BoxPrompt((wu0, wv0, wu1, wv1), None if prompt.hull is None else to_work(prompt.hull)),
            (wu0, wv0, wu1, wv1), work_w, work_h,
        )
        labels[hull_work] = GC_PR_FGD
        if not hull_work.any():  # a hull thinner than a working pixel: seed the box centre
            labels[min(int((wv0 + wv1) / 2), work_h - 1), min(int((wu0 + wu1) / 2), work_w - 1)] = GC_PR_FGD
        self._draw_points(labels, prompt.bg_points, to_work, GC_BGD)
        self._draw_points(labels, prompt.fg_points, to_work, GC_FGD)
        if not np.isin(labels, (GC_BGD, GC_PR_BGD)).any():
            # The box fills the whole image: give GrabCut's background model the crop's frame.
            labels[[0, -1], :] = GC_PR_BGD
            labels[:, [0, -1]] = GC_PR_BGD

        bgd_model = np.zeros((1, 65), np.float64)
        fgd_model = np.zeros((1, 65), np.float64)
        cv2.setRNGSeed(0)  # GrabCut's GMM init uses k-means with cv2's global RNG
        cv2.grabCut(work, labels, None, bgd_model, fgd_model, self.iterations, cv2.GC_INIT_WITH_MASK)
        fg_work = ((labels == GC_FGD) | (labels == GC_PR_FGD)).astype(np.uint8) * 255

        fg_crop = fg_work if (work_w, work_h) == (crop_w, crop_h) else cv2.resize(
            fg_work, (crop_w, crop_h), interpolation=cv2.INTER_LINEAR)
        mask_crop = (fg_crop >= 128) & box_mask(box_crop, crop_w, crop_h)
        union = np.count_nonzero(mask_crop | prior)
        score = np.count_nonzero(mask_crop & prior) / union if union else 0.0
        return MaskResult(full_size(mask_crop), float(score))

    def _draw_points(self, labels: np.ndarray, points: np.ndarray | None, to_work, value: int) -> None:
        import cv2

        if points is None or len(points) == 0:
            return
        height, width = labels.shape
        uv = to_work(points) - 0.5  # cv2's integer coordinates are pixel centres
        keep = (uv[:, 0] > -self.point_radius - 1) & (uv[:, 0] < width + self.point_radius) & \
               (uv[:, 1] > -self.point_radius - 1) & (uv[:, 1] < height + self.point_radius)
        centres = np.round(uv[keep]).astype(np.int64)
        if self.point_radius == 0:
            inside = (centres[:, 0] >= 0) & (centres[:, 0] < width) & (centres[:, 1] >= 0) & (centres[:, 1] < height)
            labels[centres[inside, 1], centres[inside, 0]] = value
            return
        for x, y in np.unique(centres, axis=0):
            cv2.circle(labels, (int(x), int(y)), self.point_radius, int(value), thickness=-1)


__all__ = ["GrabCutSegmenter"]
