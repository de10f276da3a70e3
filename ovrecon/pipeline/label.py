"""Label one keyframe: proposals -> views -> masks -> pruning -> names -> labeled boxes."""

from __future__ import annotations

import logging
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from ovrecon.bev.visibility import lidar_depth_maps, visibility_token, visible_fraction
from ovrecon.images import check_camera_image
from ovrecon.labels import LabeledBox
from ovrecon.pipeline.config import LabelConfig
from ovrecon.pipeline.views import BoxView, best_views, box_views
from ovrecon.segment.base import covers_pixel_centre

log = logging.getLogger(__name__)

_CELL = 1.0  # metres: grid cell of own_box_points' one pass over the cloud
_MAX_CELLS = 1_000_000  # more (boxes over 1 km apart) and the grid is not allocated
PRUNE_REASONS = ("implausible-size", "low-confidence", "not-visible", "mask-too-small", "mask-too-large", "low-mask-score")


def plausible_sizes(wlh: np.ndarray, mean: np.ndarray, std: np.ndarray, max_sigma: float) -> np.ndarray:
    """Return a bool [N]: whether each size [N, 3] is within `max_sigma` of some class prior [C, 3].

    Width and length are tried in both orders (fitted boxes often swap them).
    """
    z = np.abs(wlh[:, None, :] - mean[None]) / std[None]  # [N, C, 3]
    z_swapped = np.abs(wlh[:, None, [1, 0, 2]] - mean[None]) / std[None]
    fits = (z.max(-1) <= max_sigma) | (z_swapped.max(-1) <= max_sigma)  # [N, C]
    return fits.any(axis=1)


def own_box_points(sample, boxes, config: LabelConfig, points: np.ndarray, inside: np.ndarray) -> list[np.ndarray]:
    """Return each box's own LiDAR points [P_i, 3] (ego frame), over `config.prompt_sweeps` sweeps where few.

    `points` and `inside` ([B, N]) are the `config.nsweeps` cloud and its box membership. Boxes
    with at least `config.prompt_min_points` own points there keep them; the others (distant or
    small objects) take every return inside them over `config.prompt_sweeps` sweeps.
    """
    own = [points[inside[i]] for i in range(len(boxes))]
    sparse = [i for i, p in enumerate(own) if len(p) < config.prompt_min_points]
    lidar = getattr(sample, "lidar", None)  # None: a stand-in sample that only loads clouds
    if config.prompt_sweeps <= config.nsweeps or not sparse or (lidar is not None and not lidar.path.exists()):
        return own
    cloud = sample.load_lidar(config.prompt_sweeps).xyz
    if len(cloud) <= len(points):
        return own
    # One pass over the cloud keeps the points in 1 m cells that some sparse box reaches; each
    # box then tests only those (a few thousand of 300k).
    reach = {i: float(np.hypot(*boxes[i].wlh[:2])) / 2 for i in sparse}
    lo = np.min([boxes[i].center[:2] - reach[i] for i in sparse], axis=0)
    hi = np.max([boxes[i].center[:2] + reach[i] for i in sparse], axis=0)
    shape = np.floor((hi - lo) / _CELL).astype(np.int64) + 1
    near = cloud  # imported boxes strewn over more than _MAX_CELLS: each is tested against the cloud
    if shape.prod() <= _MAX_CELLS:
        cells = np.floor((cloud[:, :2] - lo) / _CELL).astype(np.int64)
        inside_span = np.all((cells >= 0) & (cells < shape), axis=1)
        cells, near = cells[inside_span], cloud[inside_span]
        grid = np.zeros(shape, bool)
        for i in sparse:
            a = np.floor((boxes[i].center[:2] - reach[i] - lo) / _CELL).astype(np.int64)
            b = np.floor((boxes[i].center[:2] + reach[i] - lo) / _CELL).astype(np.int64)
            grid[a[0]:b[0] + 1, a[1]:b[1] + 1] = True
        near = near[grid[cells[:, 0], cells[:, 1]]]
    for i in sparse:
        d = np.abs(near[:, :2] - boxes[i].center[:2])
        cand = near[(d[:, 0] <= reach[i]) & (d[:, 1] <= reach[i])]
        own[i] = cand[boxes[i].contains(cand)]
    return own


def point_agreement(uv: np.ndarray | None, mask: np.ndarray) -> float:
    """Return the share of a box's projected LiDAR points [P, 2] (pixels) that land inside `mask` (0 without points)."""
    if uv is None or len(uv) == 0:
        return 0.0
    h, w = mask.shape
    u = np.clip(uv[:, 0].astype(np.int64), 0, w - 1)
    v = np.clip(uv[:, 1].astype(np.int64), 0, h - 1)
    return float(mask[v, u].mean())


@dataclass(eq=False)
class SampleLabels:
    """What labeling one keyframe gives.

    Attributes:
        sample_token: the keyframe.
        boxes: the kept, labeled boxes (ego frame), in proposal order.
        proposal_index: for each kept box, the index of its proposal.
        views: the kept view of each kept box (same order as `boxes`); None for a box labeled from
            its LiDAR points alone (a LiDAR-only keyframe, or no camera sees it: `LabelConfig.occluded_min_points`).
        masks: {channel: uint16 [H, W] instance ids}, id k + 1 = boxes[k]; every camera present.
        counts: proposals, kept, and one count per pruning reason.
        seconds: wall time per step (views, segment, classify, total).
        embeddings: {k: unit image embedding [D]} of kept box k, when the classifier yields them (clip).
    """

    sample_token: str
    boxes: list[LabeledBox]
    proposal_index: list[int]
    views: list[BoxView | None]
    masks: dict[str, np.ndarray]
    counts: dict[str, int]
    seconds: dict[str, float] = field(default_factory=dict)
    embeddings: dict = field(default_factory=dict)

    def report(self) -> dict:
        return {
            "sample_token": self.sample_token, "counts": dict(self.counts),
            "labels": dict(Counter(b.label for b in self.boxes)), "seconds": dict(self.seconds),
        }


def load_image(path) -> np.ndarray:
    """Return an image file as RGB uint8 [H, W, 3] (`ovrecon.images.read_image`: header checked first)."""
    from ovrecon.images import read_image

    return read_image(path, "RGB", what="camera image")


def label_sample(sample, proposals, segmenter, classifier, vocab, config: LabelConfig = LabelConfig()) -> SampleLabels:
    """Return the labeled boxes and instance masks of one keyframe.

    Args:
        sample: the keyframe (`ovrecon.dataset.Sample`).
        proposals: class-agnostic `Proposal` values in the sample's ego frame.
        segmenter: an `ovrecon.segment.Segmenter`.
        classifier: an `ovrecon.classify.Classifier`.
        vocab: the `ovrecon.vocab.Vocabulary` to name boxes with.
        config: the pipeline's parameters.
    """
    from ovrecon.classify import CropItem, make_masked_crop, run_pipelined
    from ovrecon.segment import BoxPrompt

    t_start = time.perf_counter()
    counts = Counter({"proposals": len(proposals), **{r: 0 for r in PRUNE_REASONS}, "small-mask-kept-by-lidar": 0,
                      "occluded-kept-by-lidar": 0})
    channels = list(sample.cameras)
    cameras = [sample.camera(c) for c in channels]
    # a camera-only keyframe (boxes imported, no LiDAR file): no occlusion test, no point prompts
    points = sample.load_lidar(config.nsweeps).xyz if sample.lidar.path.exists() else np.zeros((0, 3))
    boxes = [p.box for p in proposals]
    candidates = np.ones(len(boxes), bool)
    if config.prune.max_size_sigma is not None and boxes:
        mean, std = vocab.size_priors()
        candidates = plausible_sizes(np.stack([b.wlh for b in boxes]), mean, std, config.prune.max_size_sigma)
    counts["implausible-size"] = int((~candidates).sum())
    confident = np.array([p.score >= (config.min_score if config.min_score is not None
                                      else (p.features or {}).get("confidence_threshold", 0.0)) for p in proposals], bool)
    counts["low-confidence"] = int((candidates & ~confident).sum())
    candidates &= confident

    # 1. Views with occlusion; keep each box's largest view (one 2D instance per 3D box).
    views_config = config.views.scaled(cameras[0].width) if cameras else config.views
    depth_maps = lidar_depth_maps(cameras, points, views_config.cell_px)
    all_views = [v for dm in depth_maps for v in box_views(boxes, dm, views_config) if candidates[v.box_index]]
    best = best_views(all_views)
    counts["not-visible"] = int(candidates.sum()) - len(best)
    inside = np.zeros((len(boxes), len(points)), bool)
    for i, box in enumerate(boxes):
        inside[i] = box.contains(points)
    background = ~inside.any(axis=0)
    own_points = own_box_points(sample, boxes, config, points, inside)
    t_views = time.perf_counter()

    # 2. Producer: per camera, segment the boxes it holds and make their crops; the consumer
    #    batches crops through the classifier while the next camera is segmented.
    kept: dict[int, tuple[BoxView, np.ndarray, float]] = {}
    produced: list[int] = []  # box index of each produced item, in production order
    seconds = Counter()
    wants_crops = getattr(classifier, "uses_crops", True)

    # A LiDAR-only keyframe (its images absent, as in v0.x copies without camera files): every plausible
    # box is named from its LiDAR points alone; no masks, visibility from the calibrated cameras.
    lidar_only = not any(sample.cameras[c].path.exists() for c in channels)
    if lidar_only and wants_crops:
        from ovrecon.errors import InvalidValueError

        raise InvalidValueError(f"sample {sample.token}: no camera image on disk, and the classifier needs image "
                                "crops; name LiDAR-only keyframes with --classifier shape-prior or size-prior")
    if lidar_only:
        counts["not-visible"] = 0

    def produce_from_lidar(indices):
        for i in map(int, indices):
            kept[i] = (None, None, 1.0)
            produced.append(i)
            yield CropItem(boxes[i], crop=None, points=points[inside[i]], key=i, features=proposals[i].features)

    # Confident boxes that no camera sees but the LiDAR does: named from their points alone.
    occluded = []
    if not lidar_only and not wants_crops and config.occluded_min_points is not None:
        occluded = [int(i) for i in np.flatnonzero(candidates) if int(i) not in best
                    and int(inside[i].sum()) >= config.occluded_min_points]
        counts["not-visible"] -= len(occluded)
        counts["occluded-kept-by-lidar"] = len(occluded)

    def produce():
        if lidar_only:
            yield from produce_from_lidar(np.flatnonzero(candidates))
            return
        yield from produce_from_lidar(occluded)
        for channel, camera in zip(channels, cameras):
            views = [v for v in best.values() if v.channel == channel]
            if not views:
                continue
            t0 = time.perf_counter()
            check_camera_image(sample.cameras[channel])  # its header gives the declared size, or it is refused
            image = load_image(sample.cameras[channel].path)
            if image.shape[:2] != (camera.height, camera.width):
                camera_scaled = camera.scaled(image.shape[1], image.shape[0])
            else:
                camera_scaled = camera
            proj = camera_scaled.project(points)
            own_proj = [camera_scaled.project(own_points[v.box_index]) for v in views]
            sx, sy = image.shape[1] / camera.width, image.shape[0] / camera.height
            prompts, prompted = [], []
            for v, own in zip(views, own_proj):
                bbox = (v.bbox[0] * sx, v.bbox[1] * sy, v.bbox[2] * sx, v.bbox[3] * sy)
                if not covers_pixel_centre(bbox):  # an image stored smaller than calibrated shrank it
                    counts["not-visible"] += 1
                    continue
                prompted.append(v)
                fg = own.uv[own.valid] if own.valid.sum() >= config.min_visibility_points else None
                u0, v0, u1, v1 = bbox
                near_bg = proj.valid & background & (proj.uv[:, 0] >= u0) & (proj.uv[:, 0] < u1) \
                    & (proj.uv[:, 1] >= v0) & (proj.uv[:, 1] < v1)
                prompts.append(BoxPrompt(bbox, hull=v.hull * [sx, sy], fg_points=fg,
                                         bg_points=proj.uv[near_bg] if near_bg.any() else None))
            results = segmenter.segment(image, prompts) if prompts else []
            seconds["segment"] += time.perf_counter() - t0
            for v, prompt, result in zip(prompted, prompts, results):
                hull_area = v.hull_area * sx * sy
                ratio = result.area / max(hull_area, 1.0)
                if result.score < config.prune.min_mask_score:
                    counts["low-mask-score"] += 1
                    continue
                if ratio < config.prune.min_area_ratio:
                    if point_agreement(prompt.fg_points, result.mask) < config.prune.min_point_agreement:
                        counts["mask-too-small"] += 1
                        continue
                    counts["small-mask-kept-by-lidar"] += 1
                if ratio > config.prune.max_area_ratio:
                    counts["mask-too-large"] += 1
                    continue
                kept[v.box_index] = (v, result.mask, ratio)
                crop = make_masked_crop(image, result.mask, bbox) if wants_crops else None
                produced.append(v.box_index)
                yield CropItem(boxes[v.box_index], crop=crop, points=points[inside[v.box_index]], key=v.box_index,
                               features=proposals[v.box_index].features)

    def consume(batch):
        t0 = time.perf_counter()
        scores = classifier.classify(batch, vocab)
        seconds["classify"] += time.perf_counter() - t0
        return scores

    from ovrecon.lang.embeddings import clip_backend

    backend = clip_backend(classifier)
    if backend is not None:
        backend.take_embeddings()  # nothing left over from an earlier, interrupted keyframe
    score_of = dict(zip(produced, run_pipelined(produce(), consume, config.batch_size)))
    image_embeddings = backend.take_embeddings() if backend is not None else {}
    names = vocab.names

    # 3. Labeled boxes in proposal order, visibility tokens, instance masks near-over-far.
    order = sorted(kept)
    labeled, views = [], []
    for i in order:
        scores = np.asarray(score_of[i], float)
        c = int(np.argmax(scores))
        fraction = visible_fraction(boxes[i], depth_maps, views_config.occlusion_margin)
        labeled.append(LabeledBox(
            boxes[i], names[c], score=float(proposals[i].score * scores[c]),
            scores={n: round(float(s), 6) for n, s in zip(names, scores)},
            visibility=visibility_token(fraction), source=proposals[i].source, velocity=proposals[i].velocity,
        ))
        views.append(kept[i][0])
    masks = {} if lidar_only else {ch: np.zeros((cam.height, cam.width), np.uint16) for ch, cam in zip(channels, cameras)}
    with_view = [k for k in range(len(order) if masks else 0) if views[k] is not None]  # occluded: no mask
    for k in sorted(with_view, key=lambda k: -views[k].min_depth):
        mask = kept[order[k]][1]
        target = masks[views[k].channel]
        if mask.shape != target.shape:
            from PIL import Image

            mask = np.asarray(Image.fromarray(mask.astype(np.uint8) * 255).resize(target.shape[::-1], Image.NEAREST)) > 0
        target[mask] = k + 1
    counts["kept"] = len(labeled)
    seconds["views"] = t_views - t_start
    seconds["total"] = time.perf_counter() - t_start
    return SampleLabels(sample.token, labeled, order, views, masks, dict(counts),
                        {k: round(v, 4) for k, v in seconds.items()},
                        {k: image_embeddings[i] for k, i in enumerate(order) if i in image_embeddings})
