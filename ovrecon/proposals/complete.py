"""Scene-level proposals: cluster every keyframe, track the clusters, and complete each track's boxes amodally.

    boxes = propose_scene_boxes(scene.samples, ClusterConfig(), vocab)   # {sample token: [Proposal]}

Per keyframe, `detect_clusters` gives each cluster's visible footprint, shape features and (from
the sweeps' time lags) velocity. The clusters are tracked across keyframes in the global frame
(`ovrecon.proposals.track`). Per track:

1. **Axis.** A moving track's length lies along its motion (so its heading has no pi flip); a
   static track takes the long side of its best view (most points).
2. **Fused evidence.** Visible extents along and across the axis are fused over the track's
   hits (the largest, or the second largest with three or more hits, against outliers); the
   shape features come from the best view, speed and ring roughness from the median over the
   views that measured them.
3. **Naming and rejection.** The `ShapeModel` scores the fused features against the vocabulary
   and background; tracks more likely background than any object are dropped.
4. **Completion.** The amodal size is the posterior mean of the true size of the most likely
   class given the visible (lower-bound) extents; the visible rectangle grows about its centre
   by what even a full view of the class falls short (`ShapePrior.full_view_ratio`: a
   pedestrian's returns span 0.78 of its box's width), and by the rest of the missing length
   on its sides away from the sensor (the LiDAR sees the near faces), unless the keyframe
   sweep's rays run through that space (`ovrecon.proposals.freespace`): then towards it.
5. **Boxes per keyframe.** A static track gets one box in the global frame (from its best view),
   placed into every keyframe between its first and last hit, gaps included; a moving track
   gets one box per hit, and interpolated boxes in its gaps. UNION's size and shape filters are
   applied to the completed boxes.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Sequence

import numpy as np

from ovrecon.geometry import Box3D
from ovrecon.proposals.cluster import (Detection, detect_clusters, grow_away_from_sensor, motion_shift_threshold,
                                      passes_filters, sweep_count)
from ovrecon.proposals.config import ClusterConfig
from ovrecon.proposals.freespace import RayCaster, keyframe_caster
from ovrecon.proposals.model import Proposal
from ovrecon.proposals.shape import ShapeFeatures, ShapeModel, ShapePrior, ray_angle
from ovrecon.proposals.track import Track, TrackConfig, TrackInput, heading_of, track_detections

if TYPE_CHECKING:
    from ovrecon.dataset.model import Sample

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CompletionConfig:
    """How tracks become proposals.

    Attributes:
        background_threshold: tracks whose posterior of being no object of the vocabulary
            (clutter or an unlisted kind) is at least this are dropped. Chosen on the tuning
            datasets (docs/quality.md): 0.25-0.35 name best, 0.5 keeps more doubtful tracks.
        free_space_min_passes: a box whose hidden sides grew away from the sensor is checked
            against the keyframe sweep's rays (`ovrecon.proposals.freespace`): where at least this
            many, and most of those that reach its core, run through it, a side grows towards the
            sensor instead when that halves them. 0 disables the check.
        fill_gaps: place a track's box into the keyframes between its hits where it was missed.
        gap_score: score factor of a box placed into a gap (no points of its own there).
        extend_min_returns: a track's box is also placed into the keyframes before its first hit
            and after its last (a standing track's one box; a moving one's at constant velocity
            from its nearest placed box) where at least this many of that keyframe's clustered
            returns lie inside it and its rays do not run through it (`_track_boxes`): an object
            merged with what stands beside it in those keyframes (a parked trailer with a kiosk
            0.5 m behind it, a car with a barrier in line with its side, a bus with the truck
            it follows) is not there as a detection of its own, and its track starts where it
            parts from them. 0 disables. Only tracks with
            detections of their own in at least `extend_min_hits` keyframes extend (MOT's
            confirmed tracks): on the tuning scenes a box extended from a track seen in one or two
            keyframes was clutter more often than not, from one seen in three or more, one time in seven.
        nms_iou, nms_cover: a keyframe's proposal is dropped when its footprint IoU with a better one
            exceeds `nms_iou`, or more than `nms_cover` of the smaller footprint lies inside it.
    """

    background_threshold: float = 0.35
    free_space_min_passes: int = 5
    fill_gaps: bool = True
    gap_score: float = 0.8
    extend_min_returns: int = 10
    extend_min_hits: int = 3
    nms_iou: float = 0.3
    nms_cover: float = 0.6

    def to_dict(self) -> dict:
        import dataclasses

        return dataclasses.asdict(self)


@dataclass(frozen=True, eq=False)
class SceneProposals:
    """What `propose_scene_boxes` gives: proposals per sample token, the tracks, and counts of what was dropped."""

    proposals: dict[str, list[Proposal]]
    tracks: int
    counts: dict[str, int]


def suppress_overlaps(proposals: list[Proposal], max_iou: float, max_cover: float,
                      min_evict_score: float = 0.0) -> list[Proposal]:
    """Return the proposals best first, without any that overlaps a better one (greedy NMS).

    A proposal goes when its footprint IoU with a kept one exceeds `max_iou`, or when more than
    `max_cover` of the smaller footprint lies inside the other: one object split into two clusters
    and completed twice, or a track's box placed over a neighbour's. Where only the cover test
    binds and the later proposal is the larger, the smaller ones inside it go instead: a
    fragment (a trailer's landing gear, a bus's mirror) scores high on few points, and the
    completed object it belongs to must not give way to it. Only a proposal scoring at least
    `min_evict_score` (the label stage's threshold) takes their place: a pole completed into a
    doubtful excavator that ``boxes/`` will not hold must not remove the pedestrian beside it.
    """
    from ovrecon.geometry.footprint import footprint_overlap

    kept: list[Proposal] = []
    area = lambda b: float(b.wlh[0] * b.wlh[1])  # noqa: E731
    for p in sorted(proposals, key=lambda p: (-p.score, -p.num_points)):
        reach = np.hypot(*p.box.wlh[:2]) / 2
        overlapping = [(q, footprint_overlap(p.box, q.box)) for q in kept
                       if np.hypot(*(q.box.center[:2] - p.box.center[:2])) < reach + np.hypot(*q.box.wlh[:2]) / 2]
        conflicts = [(q, o) for q, o in overlapping if o[0] > max_iou or o[1] > max_cover]
        if not conflicts:
            kept.append(p)
        elif p.score >= min_evict_score and all(o[0] <= max_iou and area(q.box) < area(p.box) for q, o in conflicts):
            # Only smaller boxes lying inside it: fragments of this object (its wheels, a part
            # seen apart), however well scored; the completed object stays.
            drop = {id(q) for q, _ in conflicts}
            kept = [q for q in kept if id(q) not in drop] + [p]
    return sorted(kept, key=lambda p: (-p.score, -p.num_points))


def _confidence_model(config: ClusterConfig):
    """The confidence model `config.confidence` names (`ovrecon.proposals.confidence`), or None for raw scores."""
    if config.confidence == "raw":
        return None
    from ovrecon.proposals.confidence import load_confidence

    return load_confidence(None if config.confidence == "shipped" else config.confidence)


def _static_speed_bound(det: Detection, config: ClusterConfig) -> float:
    """Return the speed (m/s) a small or thin detection moves below where its own sweeps span enough
    time to show motion and showed none (the shift they would have shown over their span), else infinity."""
    lag = det.time_lag
    if det.velocity.any() or lag is None or len(lag) == 0:
        return math.inf
    span = float(np.ptp(lag))
    if span < config.speed_min_span:  # a single sweep (the real keyframe) needs no principal axes
        return math.inf
    threshold = motion_shift_threshold(det.points, config)
    # A large object's visible centroid is no measure of its motion: a bus passing beside the ego
    # shows 2.8 of its 5.4 m/s as the side it shows is cut by the view.
    return math.inf if threshold >= config.motion_min_shift else threshold / span


def _length_axis(det: Detection, yaw_global_ego: float, config: TrackConfig) -> float:
    """Return the global yaw of a detection's visible long side where it must be the object's length, else NaN."""
    fit = det.fit
    if fit.length < config.axis_min_length or fit.length < config.axis_min_aspect * fit.width:
        return math.nan
    return float(fit.yaw + yaw_global_ego)


def _velocity_in_ego(sample, velocity_global: np.ndarray) -> np.ndarray:
    """Return a global xy velocity [2] in a keyframe's ego frame."""
    return sample.T_global_ego.matrix[:2, :2].T @ np.asarray(velocity_global, float)


def _yaw_of(T) -> float:
    m = T.matrix
    return math.atan2(m[1, 0], m[0, 0])


def _extents(points_xy: np.ndarray, yaw: float) -> tuple[np.ndarray, float, float]:
    """Return (centre [2], length, width) of the rectangle along `yaw` enclosing points [N, 2]."""
    e1 = np.array([math.cos(yaw), math.sin(yaw)])
    e2 = np.array([-e1[1], e1[0]])
    c1, c2 = points_xy @ e1, points_xy @ e2
    center = e1 * (c1.max() + c1.min()) / 2 + e2 * (c2.max() + c2.min()) / 2
    return center, float(np.ptp(c1)), float(np.ptp(c2))


def _robust_max(values: list[float]) -> float:
    values = sorted(values)
    return values[-2] if len(values) >= 3 else values[-1]


def amodal_footprint(points_xy: np.ndarray, yaw: float, length: float, width: float,
                     sensor_xy: np.ndarray, full_view_ratio: tuple[float, float] = (1.0, 1.0),
                     toward: tuple[bool, bool] = (False, False), far_share: tuple[float, float] = (1.0, 1.0)
                     ) -> tuple[np.ndarray, float, float]:
    """Return (centre [2], length, width) of the amodal footprint of visible points along `yaw`.

    The points' rectangle along (yaw, yaw + 90 deg) grows to at least (length, width). It first
    grows about its centre to its extents over `full_view_ratio` (length, width): what any
    view falls short of the whole object on every side (`ShapePrior.full_view_ratio`). The
    rest grows away from the sensor, which sees only the near faces, by `far_share` (length,
    width; `ShapePrior.far_share`): the share of it on the far side.
    """
    center, vis_l, vis_w = _extents(points_xy, yaw)
    full_l = min(max(length, vis_l), vis_l / full_view_ratio[0])
    full_w = min(max(width, vis_w), vis_w / full_view_ratio[1])
    return grow_away_from_sensor(center, yaw, full_l, full_w, length, width, sensor_xy, toward, far_share)


def propose_scene_boxes(samples: Sequence["Sample"], config: ClusterConfig | None = None, vocab=None,
                        track_config: TrackConfig | None = None, completion: CompletionConfig | None = None,
                        prior: ShapePrior | None = None, source: str = "cluster") -> SceneProposals:
    """Return amodal, tracked proposals for every keyframe of a scene (in the order given).

    Args:
        samples: the scene's keyframes in time order.
        config: clustering parameters (``nsweeps`` sweeps per keyframe, fewer where the data has fewer).
        vocab: the vocabulary whose size priors complete the boxes (default: the built-in one).
        track_config, completion, prior: tracker, completion and shape-model parameters.
    """
    from ovrecon.progress import progress
    from ovrecon.vocab import Vocabulary

    config = config or ClusterConfig()
    track_config = track_config or TrackConfig()
    completion = completion or CompletionConfig()
    vocab = vocab or Vocabulary.load()
    model = ShapeModel(vocab, prior)
    counts = Counter()
    detections: list[list[Detection]] = []
    frames: list[list[TrackInput]] = []
    casters: list[RayCaster] | None = [] if completion.free_space_min_passes > 0 else None
    for sample in progress(samples, desc="cluster", unit="keyframe"):
        cloud = sample.load_lidar(nsweeps=sweep_count(sample, config))
        sensor = sample.T_ego_lidar.matrix[:3, 3]
        dets = detect_clusters(cloud.xyz, config, cloud.time_lag, cloud.ring, sensor) if len(cloud) else []
        detections.append(dets)
        if casters is not None:
            casters.append(keyframe_caster(cloud, sensor))
        R = sample.T_global_ego.matrix[:3, :3]
        centers = np.array([[*d.fit.center, 0.0] for d in dets]).reshape(-1, 3)
        centers_global = sample.T_global_ego.apply(centers)[:, :2] if len(dets) else np.zeros((0, 2))
        yaw = _yaw_of(sample.T_global_ego)
        frames.append([TrackInput(c, (R[:2, :2] @ d.velocity) if d.velocity.any() else np.zeros(2),
                                  d.fit.length * d.fit.width, _static_speed_bound(d, config),
                                  d.features.visible_lwh[2], _length_axis(d, yaw, track_config))
                       for c, d in zip(centers_global, dets)])
        counts["clusters"] += len(dets)
    times = [(s.timestamp - samples[0].timestamp) / 1e6 for s in samples] if samples else []
    tracks = track_detections(frames, times, track_config)
    out: dict[str, list[Proposal]] = {s.token: [] for s in samples}
    summaries = [_summarise_track(tr, samples, detections, track_config) for tr in tracks]
    features = [s.features for s in summaries]
    views = [[detections[k][i].features for k, i in tr.hits] for tr in tracks]
    axis_known = np.array([s.axis_known for s in summaries], bool)
    background_prior = model.fit_background_prior(features, views=views, axis_known=axis_known)
    counts["background_share_percent"] = int(round(100 * background_prior))
    scores = model.score(features, background_prior, views, axis_known) if summaries else None
    for n, (track, summary) in enumerate(zip(tracks, summaries)):
        p_bg = float(scores.background[n])
        if p_bg >= completion.background_threshold:
            # an object of a kind the vocabulary does not list (a wheelchair), or clutter
            counts["unlisted_kind" if scores.unlisted[n] > p_bg / 2 else "background"] += 1
            continue
        c = int(np.argmax(scores.posterior[n, :-1]))
        swapped = False if summary.axis_known else bool(scores.swapped[n, c])
        length, width, height = model.complete(summary.features.visible_lwh, c, swapped)
        if swapped:
            summary = summary.turned()
        turned = _turned_hypothesis(model, summary, c, swapped)
        boxes = _track_boxes(track, summary, samples, detections, length, width, height, completion,
                             tuple(model.full_ratio_lw[c]), casters, tuple(model.far_share_lw[c]), turned, counts)
        kept = 0
        for k, box, num_points, lowest in boxes:
            distance = float(np.hypot(*box.center[:2]))
            if not passes_filters(box.wlh[1], box.wlh[0], box.wlh[2], lowest, distance, config):
                counts["filtered"] += 1
                continue
            score = (1.0 - p_bg) * min(1.0, summary.features.num_points / config.score_points)
            if num_points == 0:
                score *= completion.gap_score
            velocity = None
            if summary.moving:
                velocity = tuple(float(v) for v in _velocity_in_ego(samples[k], summary.velocity))
            features = {**summary.features.to_dict(), "axis_known": summary.axis_known,
                        "object_posterior": round(1.0 - p_bg, 6), "raw_score": round(score, 6),
                        "class_posterior": {name: round(float(v), 6)
                                            for name, v in zip(vocab.names, scores.posterior[n, :-1])}}
            out[samples[k].token].append(Proposal(box, score, source, num_points, velocity=velocity,
                                                  track_id=track.id, features=features))
            kept += 1
        counts["kept_tracks"] += bool(kept)
    calibrated = _confidence_model(config)
    for token in out:
        if calibrated is not None and out[token]:
            out[token] = [replace(p, score=round(float(c), 6),
                                  features={**p.features, "confidence_threshold": calibrated.threshold})
                          for p, c in zip(out[token], calibrated.score(out[token]))]
        kept_boxes = suppress_overlaps(out[token], completion.nms_iou, completion.nms_cover,
                                       calibrated.threshold if calibrated is not None else 0.0)
        counts["suppressed"] += len(out[token]) - len(kept_boxes)
        out[token] = kept_boxes
    counts["tracks"] = len(tracks)
    return SceneProposals(out, len(tracks), dict(counts))


@dataclass(frozen=True, eq=False)
class _TrackSummary:
    """A track's fused evidence: features, axis (global yaw), whether the axis is known from motion."""

    features: ShapeFeatures
    yaw_global: float
    axis_known: bool
    moving: bool
    velocity: np.ndarray  # [2] global
    best: tuple[int, int]  # (keyframe, detection) of the best view
    placeable: frozenset = frozenset()  # keyframes whose detection is consistent with the track

    def turned(self) -> "_TrackSummary":
        """Return the summary with the axis turned by 90 degrees (the visible long side is the width)."""
        return _TrackSummary(_turned_features(self.features), self.yaw_global + math.pi / 2,
                             self.axis_known, self.moving, self.velocity, self.best, self.placeable)


def _turned_features(f: ShapeFeatures) -> ShapeFeatures:
    """Return features with the visible long and short sides exchanged (their ray angles turn with them)."""
    l, w, h = f.visible_lwh
    return f.replace(visible_lwh=(w, l, h), ray_angles=tuple(90.0 - a for a in f.ray_angles))


SIDE_MERGE = 2.0  # m: a view this much wider than the track's typical one along its short axis is merged


def _summarise_track(track: Track, samples, detections, config: TrackConfig) -> _TrackSummary:
    hits = [(k, detections[k][i]) for k, i in track.hits]
    best_j = max(range(len(hits)), key=lambda j: len(hits[j][1].points))
    best_k, best = hits[best_j]
    moving = _is_moving(track, hits, samples, config)
    velocity = track.mean_velocity() if moving else np.zeros(2)
    if moving:
        yaw_global = heading_of(velocity)
    else:
        yaw_global = best.fit.yaw + _yaw_of(samples[best_k].T_global_ego)
    along, across, tops, angles = [], [], [], []
    for k, det in hits:
        yaw_ego = yaw_global - _yaw_of(samples[k].T_global_ego)
        angles.append(ray_angle(yaw_ego, det.fit.center, samples[k].T_ego_lidar.matrix[:2, 3]))
        # A moving track's extents from its points moved with its velocity: a bus at 5.5 m/s whose
        # sweeps gave 4.8 m/s stays smeared, and its length would make it a trailer.
        velocity_ego = _velocity_in_ego(samples[k], velocity) if moving else np.zeros(2)
        _, l, w = _extents(_keyframe_xy(det, velocity_ego), yaw_ego)
        along.append(l)
        across.append(w)
        tops.append(det.features.visible_lwh[2])
    # A detection much larger than the track's typical one is the object merged with a neighbour
    # in that keyframe: it neither sizes the track nor places its box.
    ml, mw = float(np.median(along)), float(np.median(across))
    consistent = [a <= 2 * ml + 1.0 and b <= 2 * mw + 1.0 for a, b in zip(along, across)]
    # Along the track's short axis a merged view is a neighbour side by side (cars in a car-park
    # row 0.4-1 m apart): wider than the typical view by a car's width and more.
    short = across if mw <= ml else along
    ms = min(ml, mw)
    narrow = [ok and s <= ms + SIDE_MERGE for ok, s in zip(consistent, short)]
    consistent = narrow if any(narrow) else consistent
    if float(np.median([a * b for a, b in zip(along, across)])) <= config.height_gate_area:
        # A small track's detection of another height (a pedestrian merged with a pole or a
        # hedge in that keyframe) is the tracker's height gate applied after the fact.
        mh = float(np.median(tops))
        same_height = [ok and abs(h - mh) <= config.height_gate for ok, h in zip(consistent, tops)]
        consistent = same_height if any(same_height) else consistent
    keep = [j for j, ok in enumerate(consistent) if ok]
    if not consistent[best_j]:  # the best view of the features is the fullest consistent one
        best_j = max(keep, key=lambda j: len(hits[j][1].points))
        best_k, best = hits[best_j]
    along, across, tops, angles = ([v[j] for j in keep] for v in (along, across, tops, angles))
    f = best.features
    lwh = (max(_robust_max(along), 0.05), max(_robust_max(across), 0.05), _robust_max(tops))
    high = int(np.median([d.features.high_points for _, d in hits]))
    speeds = [d.features.speed for _, d in hits if d.features.speed >= 0]  # scored per view; the median is the record
    speed = float(np.median(speeds)) if speeds else f.speed
    rough = [d.features.roughness for _, d in hits if d.features.roughness >= 0]
    roughness = float(np.median(rough)) if rough else f.roughness
    features = ShapeFeatures(lwh, f.clearance, f.top_spread, high, len(best.points), f.range, f.edge_fit, speed,
                             roughness, tuple(angles))
    if not moving and lwh[1] > lwh[0]:  # keep the convention: a static axis is the visible long side
        features = _turned_features(features)
        yaw_global += math.pi / 2
    placeable = frozenset(track.hits[j][0] for j in keep)
    return _TrackSummary(features, yaw_global, moving, moving, velocity, track.hits[best_j], placeable)


def _is_moving(track: Track, hits, samples, config: TrackConfig) -> bool:
    """Return whether a track moves: most of its detections moved within their sweeps, or its
    centre travelled further than its visible extent grew.

    A parked trailer that the ego passes shows 2 m of itself, then 14 m: the centre of what is
    visible shifts by half the growth, which is viewpoint, not motion.
    """
    measured = sum(bool(det.velocity.any()) for _, det in hits)
    if 2 * measured > len(hits):
        return True
    if len(track.times) < 2 or track.times[-1] <= track.times[0]:
        return False
    shift = track.centers[-1] - track.centers[0]
    travelled = float(np.hypot(*shift))
    if travelled < 1e-6:
        return False
    axis = math.atan2(shift[1], shift[0])
    (k0, first), (k1, last) = hits[0], hits[-1]
    growth = abs(_extents(last.points[:, :2], axis - _yaw_of(samples[k1].T_global_ego))[1]
                 - _extents(first.points[:, :2], axis - _yaw_of(samples[k0].T_global_ego))[1])
    corrected = travelled - growth / 2
    speed = corrected / (track.times[-1] - track.times[0])
    if float(np.median([det.features.visible_lwh[0] for _, det in hits])) <= config.small_extent:
        return corrected >= config.small_moving_distance and speed >= config.small_moving_speed
    return corrected >= config.moving_distance and speed >= config.moving_speed


def _keyframe_xy(det: Detection, velocity_ego: np.ndarray | None) -> np.ndarray:
    """Return a detection's points' xy [N, 2] at the keyframe's time.

    With `velocity_ego` [2] (m/s, its track's; 0 for a standing track), its sweeps are moved
    with that velocity instead of the one (if any) they gave themselves, where that aligns them
    better: the points span less along the motion (the track's, or for a standing track the
    detection's own). A walking pedestrian's sweeps show too little motion to be moved in one
    keyframe; a parked object that a track took for moving (associated with a passer-by) must
    not be smeared by the track's velocity, nor a parked trailer by a false velocity its own
    sweeps measured. None leaves the points as the detection moved them.
    """
    xy = det.points[:, :2]
    if velocity_ego is None or det.time_lag is None or len(det.time_lag) != len(xy):
        return xy
    velocity_ego = np.asarray(velocity_ego, float)
    change = velocity_ego - det.velocity
    if float(np.hypot(*change)) < 1e-6:
        return xy
    moved = xy + change[None] * det.time_lag[:, None]
    # a standing track (velocity 0) undoes the velocity its detection gave itself, along that one
    motion = velocity_ego if float(np.hypot(*velocity_ego)) >= 1e-6 else det.velocity
    axis = motion / float(np.hypot(*motion))
    return moved if np.ptp(moved @ axis) < np.ptp(xy @ axis) else xy


_TOWARD = ((True, False), (False, True), (True, True))


def _box_from_points(det: Detection, yaw_ego: float, length: float, width: float, height: float,
                     sensor_xy: np.ndarray, velocity_ego: np.ndarray | None = None,
                     full_view_ratio: tuple[float, float] = (1.0, 1.0), caster: RayCaster | None = None,
                     completion: CompletionConfig | None = None, far_share: tuple[float, float] = (1.0, 1.0)) -> Box3D:
    """Return a detection's amodal box from its points at the keyframe's time (`_keyframe_xy`).

    The hidden sides grow away from the sensor; with `caster` (the keyframe sweep's rays), where
    rays cross that box's core (`CompletionConfig.free_space_min_passes` or more, most that
    reach it), a side grows towards the sensor instead when that halves the crossing rays.
    """
    xy = _keyframe_xy(det, velocity_ego)
    center, l, w = amodal_footprint(xy, yaw_ego, length, width, sensor_xy, full_view_ratio, far_share=far_share)
    h = max(height, det.top - det.bottom)
    if caster is not None and completion is not None and completion.free_space_min_passes > 0:
        passes, reach = caster.count(center, det.bottom, (l, w, h), yaw_ego)
        if _crossed(passes, reach, completion):
            best = passes
            for toward in _TOWARD:
                c2, l2, w2 = amodal_footprint(xy, yaw_ego, length, width, sensor_xy, full_view_ratio, toward,
                                              far_share)
                p2, _ = caster.count(c2, det.bottom, (l2, w2, h), yaw_ego)
                if 2 * p2 <= passes and p2 < best:
                    best, center, l, w = p2, c2, l2, w2
    return Box3D.from_yaw([center[0], center[1], det.bottom + h / 2], [w, l, h], yaw_ego, "ego")


def _turned_hypothesis(model: ShapeModel, summary: "_TrackSummary", c: int, swapped: bool,
                       max_sigma: float = 3.0) -> tuple[float, float, float, float] | None:
    """Return (yaw offset, length, width, height) of a standing track's other footprint orientation,
    or None where it is not worth trying.

    Only rigid classes (`ShapePrior.rigid_classes`: rays that cross a car's box did not meet
    it, where a bicycle or an excavator's boom lets them through) and only where the visible
    extents fit that orientation within `max_sigma` of the class's size (the label stage's
    size gate): a 4.5 m side is no car's width.
    """
    if summary.axis_known or model.names[c] not in model.prior.rigid_classes:
        return None
    along, across = summary.features.visible_lwh[:2]  # along the chosen length axis and across it
    bound = model.mean_lwh[c] + max_sigma * model.std_lwh[c]
    if across > bound[0] or along > bound[1]:
        return None
    visible = summary.features.visible_lwh
    if swapped:  # the summary was turned: its visible extents are (width side, long side)
        visible = (visible[1], visible[0], visible[2])
    return (math.pi / 2, *model.complete(visible, c, not swapped))


def _crossed(passes: int, reach: int, completion: CompletionConfig) -> bool:
    """Whether the rays through a box's core (`RayCaster.count`) say it is not there: at least
    `free_space_min_passes` of them, and most of those that reach it."""
    return passes >= completion.free_space_min_passes and 2 * passes > reach


def _free_space_conflict(caster: RayCaster, box: Box3D, completion: CompletionConfig) -> tuple[int, bool]:
    """Return (passes, `_crossed`) of an ego-frame box against a keyframe's rays."""
    l, w, h = box.wlh[1], box.wlh[0], box.wlh[2]
    passes, reach = caster.count(box.center[:2], box.center[2] - h / 2, (l, w, h), box.yaw)
    return passes, _crossed(passes, reach, completion)


def _standing_box(det: Detection, yaw_ego: float, lwh: tuple[float, float, float], sensor_xy: np.ndarray,
                  full_view_ratio: tuple[float, float], caster: RayCaster | None, completion: CompletionConfig,
                  far_share: tuple[float, float], turned: tuple[float, float, float, float] | None = None
                  ) -> tuple[Box3D, bool]:
    """Return (box, turned?) of a standing object's detection: `_box_from_points` along `yaw_ego`,
    or along its `turned` orientation (yaw offset, length, width, height) where the keyframe's
    rays still run through the first box and the turned one halves them (`_track_boxes`)."""
    box = _box_from_points(det, yaw_ego, *lwh, sensor_xy, np.zeros(2), full_view_ratio=full_view_ratio,
                           caster=caster, completion=completion, far_share=far_share)
    if turned is None or caster is None or completion.free_space_min_passes <= 0:
        return box, False
    passes, conflict = _free_space_conflict(caster, box, completion)
    if not conflict:
        return box, False
    offset, *other_lwh = turned
    other = _box_from_points(det, yaw_ego + offset, *other_lwh, sensor_xy, np.zeros(2),
                             full_view_ratio=full_view_ratio, caster=caster, completion=completion, far_share=far_share)
    if 2 * _free_space_conflict(caster, other, completion)[0] <= passes:
        return other, True
    return box, False


def _returns_inside(dets: Sequence[Detection], box: Box3D, margin: float = 0.1) -> int:
    """Return how many of a keyframe's clustered returns (its detections' points) lie inside an
    ego-frame box's footprint grown by `margin` (m; completion puts its seen faces on the
    returns) and below its top."""
    half = box.wlh[[1, 0, 2]] / 2.0 + [margin, margin, 0.0]  # along, across, up (`Box3D.contains`' frame)
    rotation = box.rotation
    reach = math.hypot(half[0], half[1])
    n = 0
    for d in dets:
        if math.hypot(*(np.asarray(d.fit.center, float) - box.center[:2])) > reach + math.hypot(d.fit.length, d.fit.width) / 2:
            continue
        local = (d.points - box.center) @ rotation
        n += int(np.count_nonzero(np.all(np.abs(local[:, :2]) <= half[:2], axis=1) & (local[:, 2] <= half[2])))
    return n


def _extend_track(boxes_global: dict[int, Box3D], samples, detections, casters, completion: CompletionConfig,
                  lowest: float, counts: Counter | None) -> list[tuple[int, Box3D, int, float]]:
    """Return those of a track's boxes beyond its hits (keyframe -> global box) that the keyframe
    supports: at least `CompletionConfig.extend_min_returns` clustered returns inside it, and
    (with the keyframes' rays) no free-space conflict. Each box counts the returns it holds."""
    out = []
    for k, box_global in sorted(boxes_global.items()):
        box = box_global.transform(samples[k].T_global_ego.inverse())
        n = _returns_inside(detections[k], box)
        if n < completion.extend_min_returns:
            continue
        if casters and completion.free_space_min_passes > 0 and _free_space_conflict(casters[k], box, completion)[1]:
            continue
        out.append((k, box, n, lowest))
        if counts is not None:
            counts["extended_track"] += 1
    return out


def _track_boxes(track: Track, summary: _TrackSummary, samples, detections, length, width, height,
                 completion: CompletionConfig, full_view_ratio: tuple[float, float] = (1.0, 1.0),
                 casters: Sequence[RayCaster] | None = None, far_share: tuple[float, float] = (1.0, 1.0),
                 turned: tuple[float, float, float, float] | None = None, counts: Counter | None = None
                 ) -> list[tuple[int, Box3D, int, float]]:
    """Return (keyframe, box in its ego frame, points of its own, lowest point height) of a track's keyframes.

    `turned` (yaw offset, length, width, height): the standing track's other footprint
    orientation. Where the keyframe's rays still run through the box after its sides were
    grown towards the sensor (`_box_from_points`), and the turned box halves them, the turned
    box is placed: a car seen end-on shows a 1.6 m face that could be its rear or a cut side,
    and what the LiDAR sees beyond says which (counted as ``turned_by_free_space``).
    """
    hit_of = {k: detections[k][i] for k, i in track.hits}
    first, last = track.hits[0][0], track.hits[-1][0]
    span = range(first, last + 1) if completion.fill_gaps else sorted(hit_of)
    out = []
    if not summary.moving:
        k, i = summary.best
        det = detections[k][i]
        sample = samples[k]
        sensor = sample.T_ego_lidar.matrix[:2, 3]
        box, was_turned = _standing_box(det, summary.yaw_global - _yaw_of(sample.T_global_ego), (length, width, height),
                                        sensor, full_view_ratio, casters[k] if casters else None, completion,
                                        far_share, turned)
        if was_turned and counts is not None:
            counts["turned_by_free_space"] += 1
        box_global = box.transform(sample.T_global_ego)
        # One object in one place: where a keyframe sees only its upper part (a trailer's wheels
        # hidden behind parked cars), its lowest return in the view that saw it lowest stands.
        lowest = float(min(d.lowest for d in hit_of.values()))
        for k in span:
            if k not in hit_of and not completion.fill_gaps:
                continue
            box = box_global.transform(samples[k].T_global_ego.inverse())
            det_k = hit_of.get(k)
            out.append((k, box, len(det_k.points) if det_k is not None else 0, lowest))
        if completion.extend_min_returns > 0 and len(hit_of) >= completion.extend_min_hits:
            beyond = {k: box_global for k in range(len(samples)) if not first <= k <= last}
            out += _extend_track(beyond, samples, detections, casters, completion, lowest, counts)
        return out
    placed: dict[int, Box3D] = {}
    for k, det in hit_of.items():
        if k not in summary.placeable:
            continue
        sample = samples[k]
        sensor = sample.T_ego_lidar.matrix[:2, 3]
        # The track's velocity (over keyframes 0.5 s apart) moves the points of its sweeps to the
        # keyframe's time: a walking pedestrian's sweeps span less than the motion threshold of
        # one keyframe, and without it the box lags 0.1 s behind (0.12 m at 1.2 m/s).
        velocity_ego = _velocity_in_ego(sample, summary.velocity)
        box = _box_from_points(det, summary.yaw_global - _yaw_of(sample.T_global_ego), length, width, height, sensor,
                               velocity_ego, full_view_ratio, casters[k] if casters else None, completion, far_share)
        placed[k] = box.transform(sample.T_global_ego)
        out.append((k, box, len(det.points), det.lowest))
    ks = sorted(placed)
    times = [s.timestamp / 1e6 for s in samples]
    lowest = float(min(d.lowest for d in hit_of.values()))
    for k in span:
        if k in placed or (k not in hit_of and not completion.fill_gaps):
            continue
        before = [a for a in ks if a < k]
        after = [b for b in ks if b > k]
        if before and after:  # between two placed boxes: interpolate
            a, b = before[-1], after[0]
            t = (times[k] - times[a]) / (times[b] - times[a])
            center = (1 - t) * placed[a].center + t * placed[b].center
            ref = placed[a]
        elif before or after:  # past the last (or before the first) placed box: constant velocity
            ref = placed[before[-1] if before else after[0]]
            ref_k = before[-1] if before else after[0]
            center = ref.center + np.r_[summary.velocity * (times[k] - times[ref_k]), 0.0]
        else:
            continue
        det_k = hit_of.get(k)
        box_global = Box3D(center, ref.wlh, ref.wxyz, "global")
        out.append((k, box_global.transform(samples[k].T_global_ego.inverse()),
                    len(det_k.points) if det_k is not None else 0, lowest))
    if completion.extend_min_returns > 0 and len(hit_of) >= completion.extend_min_hits and ks:
        # before the first hit and after the last: constant velocity from the nearest placed box
        beyond = {}
        for k in range(len(samples)):
            if first <= k <= last:
                continue
            ref_k = ks[0] if k < first else ks[-1]
            ref = placed[ref_k]
            beyond[k] = Box3D(ref.center + np.r_[summary.velocity * (times[k] - times[ref_k]), 0.0], ref.wlh,
                              ref.wxyz, "global")
        out += _extend_track(beyond, samples, detections, casters, completion, lowest, counts)
    return sorted(out, key=lambda x: x[0])


__all__ = ["CompletionConfig", "SceneProposals", "amodal_footprint", "propose_scene_boxes", "suppress_overlaps"]
