"""BEV evaluation of proposals and pseudo-labels against ground truth.

Convention:
    - **BEV IoU** per class is accumulated over every evaluated cell of every sample of the run
      (intersection and union summed, then divided), predictions thresholded at a fixed 0.5
      (rasters are {0, 1}, so a cell is predicted when it is covered). Cells covered only by GT
      boxes with a visibility token below ``min_visibility`` (the GT visibility raster is 1..
      min_visibility-1 there) are ignored, neither hit nor miss, as CVT and GaussianLSS do.
      A class whose union is 0 has IoU None and stays out of the means (base, novel, all).
    - **Vehicle IoU** is class-agnostic: predicted cells of any vehicle class (labeled runs) or of
      any proposal (proposal-only runs) against the union of GT vehicles (car, truck, bus,
      trailer, construction_vehicle). In proposal-only runs cells covered by non-vehicle GT
      (and no vehicle) are also ignored, since a class-agnostic proposal there is no error.
      **Object IoU** compares all predictions with all GT boxes of the ten detection classes.
    - **Box recall / precision**: predictions and GT within ``max_distance`` (50 m, xy from the
      ego origin) are matched greedily by descending score, one GT per prediction, by BEV IoU
      >= 0.3 or by centre distance <= 2 m (two separate matchings). GT counts (is "eligible")
      when it has >= ``min_points`` LiDAR points (10; unknown counts as eligible). A prediction
      matched to a non-eligible GT is ignored; in proposal-only runs one matched to a non-vehicle
      GT is ignored for the vehicle figures. Recall = TP / eligible GT, precision = TP / (TP + FP).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ovrecon.bev.rasterize import BEVRaster, rasterize_boxes
from ovrecon.errors import InvalidValueError
from ovrecon.geometry import BEVGrid, Box3D
from ovrecon.geometry.footprint import bev_iou

log = logging.getLogger(__name__)

DEFAULT_SPLIT = {
    "base": ("car", "trailer", "construction_vehicle", "pedestrian", "bicycle"),
    "novel": ("truck", "bus", "motorcycle"),
}
VEHICLE_CLASSES = ("car", "truck", "bus", "trailer", "construction_vehicle")
DETECTION_CLASSES = ("car", "truck", "trailer", "bus", "construction_vehicle", "bicycle", "motorcycle",
                     "pedestrian", "traffic_cone", "barrier")
PROPOSAL_LABEL = "object"


@dataclass(frozen=True, eq=False)
class EvalBox:
    """A box to evaluate: ego-frame box, label (None for class-agnostic), score, visibility, LiDAR points."""

    box: Box3D
    label: str | None = None
    score: float = 1.0
    visibility: int = 0
    num_points: int = -1


@dataclass(frozen=True, eq=False)
class SampleEval:
    """One sample's GT and predictions."""

    token: str
    gt: Sequence[EvalBox]
    predictions: Sequence[EvalBox]
    raster: object = None  # a BEVRaster of predicted segmentation (raster runs, e.g. `ovrecon predict`): no boxes


def parse_split(text: str | None) -> dict[str, tuple[str, ...]]:
    """Return {"base": classes, "novel": classes} of ``base=a,b;novel=c`` (``:`` or ``;`` between groups)."""
    if not text:
        return dict(DEFAULT_SPLIT)
    split = {"base": (), "novel": ()}
    import re

    for part in re.split(r"[;:]|\s+(?=(?:base|novel)=)", text.strip()):
        if not part.strip():
            continue
        if "=" not in part:
            raise InvalidValueError(f"--split: expected 'base=a,b;novel=c', got {text!r}")
        key, value = part.split("=", 1)
        key = key.strip().lower()
        if key not in split:
            raise InvalidValueError(f"--split: unknown group '{key}' (use base and novel)")
        split[key] = tuple(c.strip() for c in value.split(",") if c.strip())
    if not split["base"] and not split["novel"]:
        raise InvalidValueError(f"--split: no classes in {text!r}")
    overlap = set(split["base"]) & set(split["novel"])
    if overlap:
        raise InvalidValueError(f"--split: class(es) {sorted(overlap)} in both base and novel")
    return split


# Geometry: footprint IoU lives with the boxes (ovrecon.geometry.footprint).
bev_box_iou = bev_iou


def match_greedy(preds: Sequence[EvalBox], gts: Sequence[EvalBox], criterion: str, threshold: float) -> list[int]:
    """Return, for each prediction, the index of its matched GT or -1 (greedy by descending score).

    `criterion` is ``"iou"`` (match when BEV IoU >= threshold, best IoU first) or ``"distance"``
    (match when the xy centre distance <= threshold, nearest first).
    """
    match = [-1] * len(preds)
    if not preds or not gts:
        return match
    gc = np.array([g.box.center[:2] for g in gts])
    gr = np.array([np.hypot(*g.box.wlh[:2]) / 2 for g in gts])
    taken = np.zeros(len(gts), bool)
    for i in sorted(range(len(preds)), key=lambda k: -preds[k].score):
        p = preds[i]
        dist = np.hypot(*(gc - p.box.center[:2]).T)
        if criterion == "distance":
            cand = np.where(~taken & (dist <= threshold), dist, np.inf)
            j = int(np.argmin(cand))
            if np.isfinite(cand[j]):
                match[i], taken[j] = j, True
        elif criterion == "iou":
            reach = np.hypot(*p.box.wlh[:2]) / 2 + gr
            best, best_j = threshold, -1
            for j in np.flatnonzero(~taken & (dist < reach)):
                iou = bev_box_iou(p.box, gts[j].box)
                if iou >= best:
                    best, best_j = iou, int(j)
            if best_j >= 0:
                match[i], taken[best_j] = best_j, True
        else:
            raise InvalidValueError(f"criterion: expected 'iou' or 'distance', got {criterion!r}")
    return match


# Accumulation ----------------------------------------------------------------------------------
@dataclass
class _Counts:
    tp: int = 0
    fp: int = 0
    gt: int = 0

    def to_dict(self) -> dict:
        return {"recall": self.tp / self.gt if self.gt else None,
                "precision": self.tp / (self.tp + self.fp) if (self.tp + self.fp) else None,
                "tp": self.tp, "fp": self.fp, "gt": self.gt}


@dataclass
class _Accumulator:
    classes: tuple[str, ...]
    inter: np.ndarray = None
    union: np.ndarray = None
    extra: dict = field(default_factory=lambda: {"vehicle": [0, 0], "object": [0, 0]})
    boxes: dict = field(default_factory=dict)
    gt_count: dict = field(default_factory=dict)
    pred_count: dict = field(default_factory=dict)
    per_sample: dict = field(default_factory=dict)  # token -> vehicle IoU of that sample (None: no vehicle cells)

    def __post_init__(self):
        self.inter = np.zeros(len(self.classes), np.int64)
        self.union = np.zeros(len(self.classes), np.int64)

    def add_iou(self, key, pred, gt, valid):
        self.extra[key][0] += int((pred & gt & valid).sum())
        self.extra[key][1] += int(((pred | gt) & valid).sum())


def evaluation_mask(gt_visibility: np.ndarray, min_visibility: int) -> np.ndarray:
    """Return the cells [H, W] that count: no GT (0) or GT visibility >= min_visibility."""
    return (gt_visibility == 0) | (gt_visibility >= min_visibility)


def rasterize_gt(gt: Sequence[EvalBox], classes, grid: BEVGrid) -> BEVRaster:
    """Return the GT raster `evaluate_samples` scores against: `gt` over `classes` then the detection
    classes, each box with its visibility."""
    eval_classes = tuple(dict.fromkeys(tuple(classes) + DETECTION_CLASSES))
    return rasterize_boxes([g.box for g in gt], [g.label or "" for g in gt], eval_classes, grid,
                           [g.visibility for g in gt])


def evaluate_samples(samples: Sequence[SampleEval], split: dict | None = None, min_visibility: int = 2,
                     grid: BEVGrid | None = None, max_distance: float = 50.0, min_points: int = 10,
                     iou_threshold: float = 0.3, distance_threshold: float = 2.0) -> dict:
    """Return the evaluation report (one JSON-ready dict) of samples' predictions against their GT.

    Predictions with ``label=None`` make a proposal-only (class-agnostic) evaluation: per-class
    IoU and its means are then None. Samples with a predicted ``raster`` (all or none) make a
    raster evaluation: the raster's channels are the predictions, box-level figures and
    pseudo instance counts stay empty. See the module's Convention for every figure.
    """
    split = split or dict(DEFAULT_SPLIT)
    grid = grid or BEVGrid()
    if not 1 <= min_visibility <= 4:
        raise InvalidValueError(f"min_visibility: must be 1..4, got {min_visibility}")
    classes = tuple(split.get("base", ())) + tuple(split.get("novel", ()))
    rasters = [s.raster is not None for s in samples]
    if any(rasters) and not all(rasters):
        raise InvalidValueError("evaluate_samples: mix of raster and box predictions")
    raster_mode = bool(rasters) and all(rasters)
    labeled = raster_mode or any(p.label is not None for s in samples for p in s.predictions)
    acc = _Accumulator(classes)
    for key in ("vehicle", "object"):
        acc.boxes[key] = {"iou": _Counts(), "distance": _Counts()}
    acc.boxes["pedestrian"] = {"pedestrian": _Counts()}
    eval_classes = tuple(dict.fromkeys(classes + DETECTION_CLASSES))
    for s in samples:
        gt_r = rasterize_gt(s.gt, classes, grid)
        valid = evaluation_mask(gt_r.visibility, min_visibility)
        pred_labels = [p.label or PROPOSAL_LABEL for p in s.predictions]
        if raster_mode:
            pred_r = _full_raster(s.raster, eval_classes, grid, s.token)
        else:
            pred_classes = tuple(dict.fromkeys(eval_classes + (PROPOSAL_LABEL,) + tuple(pred_labels)))
            pred_r = rasterize_boxes([p.box for p in s.predictions], pred_labels, pred_classes, grid)
        if labeled:
            for c, name in enumerate(classes):
                p, g = pred_r.channel(name) > 0, gt_r.channel(name) > 0
                acc.inter[c] += int((p & g & valid).sum())
                acc.union[c] += int(((p | g) & valid).sum())
        gt_vehicle = gt_r.union(VEHICLE_CLASSES)
        gt_object = gt_r.union(DETECTION_CLASSES)
        pred_any = pred_r.labels.any(axis=0)
        pred_vehicle = pred_r.union(VEHICLE_CLASSES) if labeled else pred_any
        vehicle_valid = valid if labeled else valid & ~(gt_object & ~gt_vehicle)
        acc.add_iou("vehicle", pred_vehicle, gt_vehicle, vehicle_valid)
        union = int(((pred_vehicle | gt_vehicle) & vehicle_valid).sum())
        acc.per_sample[s.token] = int((pred_vehicle & gt_vehicle & vehicle_valid).sum()) / union if union else None
        acc.add_iou("object", pred_any, gt_object, valid)
        if not raster_mode:
            _box_counts(acc, s, labeled, max_distance, min_points, iou_threshold, distance_threshold)
        for g in s.gt:
            if (g.label in DETECTION_CLASSES or g.label in classes) and _countable(g, max_distance, min_visibility):
                acc.gt_count[g.label] = acc.gt_count.get(g.label, 0) + 1
        for p, label in zip(s.predictions, pred_labels):
            if _countable(p, max_distance, min_visibility):
                acc.pred_count[label] = acc.pred_count.get(label, 0) + 1
    report = _report(acc, split, labeled, len(samples), min_visibility, max_distance, min_points,
                     iou_threshold, distance_threshold)
    if raster_mode:
        report["mode"] = "raster"
    else:
        report["ap"] = {key: {f"{t:g}m": average_precision(samples, key, t, max_distance) for t in AP_THRESHOLDS_M}
                        for key in ("vehicle", "object")}
        for row in report["ap"].values():
            values = [v for v in row.values() if v is not None]
            row["mean"] = float(np.mean(values)) if values else None
    return report


def _full_raster(raster, classes, grid: BEVGrid, token: str):
    """Return a predicted raster with a channel for every class in `classes` (zeros where it has none)."""
    from ovrecon.bev.rasterize import BEVRaster

    if raster.grid != grid:
        raise InvalidValueError(f"sample {token}: predicted raster grid {raster.grid} differs from the evaluation grid {grid}")
    names = tuple(dict.fromkeys(tuple(classes) + tuple(raster.classes)))
    labels = np.zeros((len(names), *grid.shape), np.uint8)
    for i, name in enumerate(names):
        if name in raster.classes:
            labels[i] = raster.channel(name)
    return BEVRaster(labels, raster.instance, raster.visibility, names, grid)


def _within(b: EvalBox, max_distance: float) -> bool:
    """Return whether a box's centre lies within `max_distance` (xy) of the ego origin."""
    return float(np.hypot(*b.box.center[:2])) <= max_distance


def _countable(b: EvalBox, max_distance: float, min_visibility: int) -> bool:
    """Return whether a box counts in the instance statistics: within `max_distance` and with a
    visibility token >= `min_visibility` (unknown, 0, counts): the same rule for GT and pseudo boxes."""
    return _within(b, max_distance) and (b.visibility == 0 or b.visibility >= min_visibility)


@dataclass(frozen=True)
class BoxOutcomes:
    """Each box's part in one matching of a sample (the figures of `evaluate_samples` count these).

    Attributes:
        predictions: per ``SampleEval.predictions``: "tp", "fp", "ignored" (matched to a far,
            sparse or, for proposals, non-vehicle GT) or "excluded" (not in the matching: beyond
            ``max_distance`` or outside the group).
        gt: per ``SampleEval.gt``: "tp" (matched), "missed" (counted and unmatched) or "ignored".
    """

    predictions: tuple[str, ...]
    gt: tuple[str, ...]


def box_outcomes(s: SampleEval, key: str = "object", labeled: bool | None = None, criterion: str = "iou",
                 threshold: float = 0.3, max_distance: float = 50.0, min_points: int = 10,
                 classes: Sequence[str] = ()) -> BoxOutcomes:
    """Return each box's outcome (`BoxOutcomes`) in the box-level matching of one sample.

    `key` is ``"vehicle"`` or ``"object"`` (the report's two rows, same rules), or ``"classes"``:
    predictions and GT of `classes` only. `labeled` defaults to whether any prediction has a label.
    """
    if key not in ("vehicle", "object", "classes"):
        raise InvalidValueError(f"key: expected 'vehicle', 'object' or 'classes', got {key!r}")
    if labeled is None:
        labeled = any(p.label is not None for p in s.predictions)
    gt_index = [i for i, g in enumerate(s.gt) if _within(g, max_distance)
                and (key != "classes" or g.label in classes)]
    gts = [s.gt[i] for i in gt_index]
    eligible = [g.num_points < 0 or g.num_points >= min_points for g in gts]
    is_vehicle = [g.label in VEHICLE_CLASSES for g in gts]
    near = [i for i, p in enumerate(s.predictions) if _within(p, max_distance)]
    if key == "vehicle":
        pred_index = [i for i in near if s.predictions[i].label in VEHICLE_CLASSES] if labeled else near
        counted = [e and v for e, v in zip(eligible, is_vehicle)]
    elif key == "object":
        pred_index, counted = near, [e and g.label in DETECTION_CLASSES for e, g in zip(eligible, gts)]
    else:
        pred_index, counted = [i for i in near if s.predictions[i].label in classes], eligible
    pred_out = ["excluded"] * len(s.predictions)
    gt_out = ["ignored"] * len(s.gt)
    for i, c in zip(gt_index, counted):
        if c:
            gt_out[i] = "missed"
    for i, j in zip(pred_index, match_greedy([s.predictions[i] for i in pred_index], gts, criterion, threshold)):
        if j < 0:
            pred_out[i] = "fp"
        elif counted[j]:
            pred_out[i], gt_out[gt_index[j]] = "tp", "tp"
        elif key == "vehicle" and labeled and not is_vehicle[j]:
            pred_out[i] = "fp"  # a vehicle label on a non-vehicle object is a false vehicle
        else:
            pred_out[i] = "ignored"  # matched to a far / sparse GT, or (proposals) to a non-vehicle
    return BoxOutcomes(tuple(pred_out), tuple(gt_out))


PEDESTRIAN_DISTANCE_M = 1.0  # pedestrians are matched by centre distance: a 0.7 m footprint makes IoU 0.3 a lottery
AP_THRESHOLDS_M = (0.5, 1.0, 2.0, 4.0)  # nuScenes' centre-distance thresholds


def _box_counts(acc, s: SampleEval, labeled, max_distance, min_points, iou_threshold, distance_threshold):
    rows = [(key, criterion, threshold, ()) for key in ("vehicle", "object")
            for criterion, threshold in (("iou", iou_threshold), ("distance", distance_threshold))]
    if labeled:
        rows.append(("classes", "pedestrian", PEDESTRIAN_DISTANCE_M, ("pedestrian",)))
    for key, row, threshold, classes in rows:
        criterion = "distance" if key == "classes" else row
        outcome = box_outcomes(s, key, labeled, criterion, threshold, max_distance, min_points, classes)
        counts = acc.boxes["pedestrian" if key == "classes" else key][row]
        counts.gt += sum(g in ("tp", "missed") for g in outcome.gt)
        counts.tp += outcome.predictions.count("tp")
        counts.fp += outcome.predictions.count("fp")


def average_precision(samples: Sequence[SampleEval], key: str = "object", threshold: float = 2.0,
                      max_distance: float = 50.0, min_points: int = 1, min_recall: float = 0.1,
                      min_precision: float = 0.1) -> float | None:
    """Return the class-agnostic AP of nuScenes' detection benchmark at one centre-distance threshold.

    Every prediction competes, whatever its label (class-agnostic, as UNION reports it), ranked by
    score; `key` picks the GT (``"vehicle"``: the five vehicle classes, predictions matched to
    other objects ignored; ``"object"``: the ten detection classes). GT with fewer than
    `min_points` LiDAR points (nuScenes: 1) or beyond `max_distance` is not counted. The
    precision/recall curve is sampled at 101 recall points and AP is the mean precision above
    `min_recall`, less `min_precision`, normalised (nuScenes' ``calc_ap``). None without GT.
    """
    scored, n_gt = [], 0
    for s in samples:
        outcome = box_outcomes(s, key, False, "distance", threshold, max_distance, min_points)
        n_gt += sum(g in ("tp", "missed") for g in outcome.gt)
        scored += [(p.score, o == "tp") for p, o in zip(s.predictions, outcome.predictions) if o in ("tp", "fp")]
    if not n_gt:
        return None
    if not scored:
        return 0.0
    scored.sort(key=lambda t: -t[0])
    tp = np.cumsum([t for _, t in scored])
    fp = np.cumsum([not t for _, t in scored])
    precision, recall = tp / (tp + fp), tp / n_gt
    curve = np.interp(np.linspace(0, 1, 101), recall, precision, right=0)
    curve = curve[round(100 * min_recall) + 1:] - min_precision
    curve[curve < 0] = 0
    return float(np.mean(curve)) / (1.0 - min_precision)


def _mean(values):
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def _report(acc, split, labeled, n_samples, min_visibility, max_distance, min_points, iou_thr, dist_thr) -> dict:
    per_class = {c: (float(acc.inter[i] / acc.union[i]) if acc.union[i] else None) for i, c in enumerate(acc.classes)}
    if not labeled:
        per_class = {c: None for c in acc.classes}
    ratio_keys = sorted(set(acc.gt_count) | set(acc.pred_count))
    return {
        "mode": "labeled" if labeled else "proposals",
        "samples": n_samples,
        "split": {k: list(v) for k, v in split.items()},
        "min_visibility": min_visibility,
        "threshold": 0.5,
        "iou": {
            "per_class": per_class,
            "base": _mean(per_class[c] for c in split.get("base", ())),
            "novel": _mean(per_class[c] for c in split.get("novel", ())),
            "all": _mean(per_class.values()),
        },
        "vehicle_iou": acc.extra["vehicle"][0] / acc.extra["vehicle"][1] if acc.extra["vehicle"][1] else None,
        "object_iou": acc.extra["object"][0] / acc.extra["object"][1] if acc.extra["object"][1] else None,
        "boxes": {
            "criteria": {"iou": iou_thr, "distance_m": dist_thr, "max_distance_m": max_distance, "min_points": min_points},
            **{key: {f"iou>={iou_thr}": acc.boxes[key]["iou"].to_dict(),
                     f"distance<={dist_thr}m": acc.boxes[key]["distance"].to_dict()} for key in ("vehicle", "object")},
            **({"pedestrian": {f"distance<={PEDESTRIAN_DISTANCE_M:g}m": acc.boxes["pedestrian"]["pedestrian"].to_dict()}}
               if labeled else {}),
        },
        "sample_vehicle_iou": dict(acc.per_sample),
        "statistics": {
            "gt": dict(sorted(acc.gt_count.items())),
            "pseudo": dict(sorted(acc.pred_count.items())),
            "ratio": {k: (acc.pred_count.get(k, 0) / acc.gt_count[k] if acc.gt_count.get(k) else None) for k in ratio_keys},
        },
    }


def report_markdown(report: dict, title: str = "ovrecon evaluation") -> str:
    """Return a Markdown rendering of an evaluation report."""
    fmt = lambda v: "-" if v is None else f"{100 * v:.1f}"  # noqa: E731
    lines = [f"# {title}", "", f"{report['samples']} sample(s), mode **{report['mode']}**, "
             f"min_visibility {report['min_visibility']}, threshold {report['threshold']}.", ""]
    if report["mode"] in ("labeled", "raster"):
        lines += ["## BEV IoU (%)", "", "| class | split | IoU |", "|---|---|---|"]
        for c, v in report["iou"]["per_class"].items():
            group = "base" if c in report["split"].get("base", []) else "novel"
            lines.append(f"| {c} | {group} | {fmt(v)} |")
        lines += ["", f"mean base **{fmt(report['iou']['base'])}**, novel **{fmt(report['iou']['novel'])}**, "
                      f"all **{fmt(report['iou']['all'])}**", ""]
    lines += [f"Class-agnostic vehicle IoU: **{fmt(report['vehicle_iou'])}**; object IoU: {fmt(report['object_iou'])}", "",
              "## Box-level (%)", "", "| objects | criterion | recall | precision | TP | FP | GT |", "|---|---|---|---|---|---|---|"]
    for key in ("vehicle", "object"):
        for crit, c in report["boxes"][key].items():
            lines.append(f"| {key} | {crit} | {fmt(c['recall'])} | {fmt(c['precision'])} | {c['tp']} | {c['fp']} | {c['gt']} |")
    crit = report["boxes"]["criteria"]
    lines += ["", f"Objects within {crit['max_distance_m']} m with >= {crit['min_points']} LiDAR points.", "",
              "## Instance counts", "", "| class | GT | pseudo | ratio |", "|---|---|---|---|"]
    st = report["statistics"]
    for k, r in st["ratio"].items():
        lines.append(f"| {k} | {st['gt'].get(k, 0)} | {st['pseudo'].get(k, 0)} | {'-' if r is None else f'{r:.2f}'} |")
    return "\n".join(lines) + "\n"


# Run-level ---------------------------------------------------------------------------------------
def gt_visibility(sample) -> list[int]:
    """Return the visibility token of each annotation; unknown ones (0, mmdet3d infos) are computed.

    Unknown tokens get the same LiDAR depth test across the six cameras as pseudo boxes
    (`ovrecon.bev.visibility.estimate_visibility`), so the ``min_visibility`` filter means the
    same for both; an info line per sample says so.
    """
    from ovrecon.dataset.model import VISIBILITY_UNKNOWN

    tokens = [a.visibility for a in sample.annotations]
    unknown = [i for i, t in enumerate(tokens) if t == VISIBILITY_UNKNOWN]
    if unknown and sample.cameras:
        from ovrecon.bev.visibility import estimate_visibility

        cameras = [sample.camera(c) for c in sample.cameras]
        has_lidar = sample.lidar.path.is_file()  # a camera-only keyframe: the field of view alone, no occlusion
        points = sample.load_lidar(1).xyz if has_lidar else np.zeros((0, 3))
        computed = estimate_visibility([sample.annotations[i].box for i in unknown], cameras, points)
        for i, t in zip(unknown, computed):
            tokens[i] = int(t)
        log.info("sample %s: %d GT visibility token(s) unknown, computed from %s", sample.token, len(unknown),
                 "the LiDAR depth test" if has_lidar else "the cameras' field of view (no LiDAR file: no occlusion)")
    return [t if t else 4 for t in tokens]


def _read_previous_report(path) -> dict:
    import json

    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def evaluate_run(run, scene=None, dataroot=None, split=None, min_visibility: int = 2, grid: BEVGrid | None = None,
                 figures: int = 0) -> dict:
    """Return the report of a run directory against GT, and write RUN/report.json and RUN/report.md.

    With ``figures > 0`` the show figures of that many keyframes with the lowest vehicle IoU and
    the precision/recall-against-score plot are drawn into RUN/show/ and linked from report.md
    (`ovrecon.viz.figures.write_report_figures`).

    The GT scene is `scene` when given, else ``manifest["scene"]`` opened from `dataroot`
    (default ``manifest["dataroot"]``). Labeled boxes (``boxes/``) are evaluated when present,
    else the proposals (class-agnostic), else the BEV rasters (``bev/``, a segmentation run such
    as `ovrecon predict` writes).
    """
    from ovrecon.atomic import write_json, write_text
    from ovrecon.errors import RunDirectoryError
    from ovrecon.labels import read_labeled_boxes
    from ovrecon.proposals.model import read_proposals

    manifest = run.read_manifest()
    if scene is None:
        from ovrecon.dataset import open_dataset

        name = manifest.get("scene")
        root = dataroot or manifest.get("dataroot")
        if not name or not root:
            raise RunDirectoryError(f"{run.root}: manifest names no scene/dataroot; pass --gt DATAROOT")
        scene = open_dataset(root).scene(name)
    labeled_tokens = set(run.samples_done("boxes"))
    proposal_tokens = set(run.samples_done("proposals"))
    raster_tokens = set(run.samples_done("bev"))
    mode = "boxes" if labeled_tokens else ("proposals" if proposal_tokens else "raster")
    tokens = labeled_tokens or proposal_tokens or raster_tokens
    if not tokens:
        raise RunDirectoryError(f"{run.root}: no proposals/, boxes/ or bev/ to evaluate")
    samples = []
    for sample in scene.samples:
        if sample.token not in tokens:
            continue
        if not sample.has_annotations:
            raise InvalidValueError(f"sample {sample.token}: the dataset has no GT annotations to evaluate against")
        gt = [EvalBox(a.box, a.detection_class, 1.0, v, a.num_lidar_pts)
              for a, v in zip(sample.annotations, gt_visibility(sample))]
        raster = None
        if mode == "boxes":
            _, boxes = read_labeled_boxes(run.boxes_path(sample.token))
            preds = [EvalBox(b.box, b.label, b.score, b.visibility) for b in boxes]
        elif mode == "raster":
            from ovrecon.bev.export import read_bev_npz

            preds, raster = [], read_bev_npz(run.bev_path(sample.token))
        else:
            ps = read_proposals(run.proposal_path(sample.token))
            preds = [EvalBox(p.box, None, p.score, 0, p.num_points) for p in ps.proposals]
        samples.append(SampleEval(sample.token, gt, preds, raster))
    unknown = tokens - {s.token for s in scene.samples}
    if unknown:
        log.warning("%s: %d sample file(s) not in scene %s ignored", run.root, len(unknown), scene.name)
    if not samples:
        raise RunDirectoryError(f"{run.root}: none of its samples belong to scene {scene.name}")
    report = evaluate_samples(samples, split, min_visibility, grid)
    report["scene"] = scene.name
    report["run"] = str(run.root)
    previous = _read_previous_report(run.report_json)
    if "labeling" in previous:  # the label stage's counts and timings stay in the report
        report["labeling"] = previous["labeling"]
    write_json(run.report_json, report)
    markdown = report_markdown(report, f"ovrecon evaluation: {scene.name}")
    if figures > 0:
        from ovrecon.viz.figures import write_report_figures

        lines = write_report_figures(run, scene, samples, report, figures)
        markdown += ("\n" + "\n".join(lines)) if lines else ""
    write_text(run.report_md, markdown)
    return report
