"""BAGD training of the student: the library function behind ``ovrecon distill``.

Convention:
    Training data are `ovrecon label` runs (their manifest names the scene and dataroot) or
    multi-scene label roots (``ovrecon label --scenes ... --out ROOT``: every ``ROOT/<scene>/``
    run); the samples are the runs' labeled keyframes (``bev/<sample>.npz``), every ``every``-th.
    Targets follow `ovrecon.distill.data` (base classes from GT, novel only from the run's PBL
    rasters). Each keyframe's images are decoded and resized once into the input cache
    (`ovrecon.distill.cache`, default ``OUT/cache``) with its LiDAR projected into them.
    The loss of a sample is ``seg * focal + iou * soft IoU + group * soft IoU of the exclusive
    classes' summed probability + depth * CE(depth bins of the LiDAR returns) + bagd * BAGD``:
    the depth term is BEVDepth's (camera-only at prediction time), the BAGD term
    (`ovrecon.distill.gaussians.bagd_term`, normalised per Gaussian pair by log1p) compares the
    student's top-1 Gaussian with the teacher's top-K of each cell where both exist (teacher:
    `ovrecon reconstruct` output, default ``RUN/recon``). A step is ``accumulate`` micro-batches
    of ``batch_size`` samples (the items of the step: epochs of a seeded permutation), each
    augmented (`ovrecon.distill.augment`: image resize / crop / flip, BEV rotation / flip)
    from a generator seeded by (seed, item position), so a resumed run repeats an uninterrupted
    one. AdamW (lr 1e-3, weight decay 1e-2), linear warm-up over the first ``warmup`` steps, then
    a cosine to 0 at ``iters``. Validation scenes (``val``) are scored every ``val_every`` steps
    with `ovrecon.evaluate.evaluate_samples` (min_visibility 2, the DESIGN.md grid) at 0.5 and at
    the thresholds `VAL_THRESHOLDS` (and, for the exclusive classes' summed probability,
    `GROUP_THRESHOLDS`); the calibrated ones (`validate`) are stored as the checkpoint's
    ``threshold`` and ``group_threshold``, which `predict` applies (0.5 without validation). With ``ema`` > 0
    the checkpoint also holds the moving average of the weights (``ema``), which validation,
    best.pt and `predict` use. Outputs in OUT: checkpoint.pt (the last; weights_only-loadable:
    tensors, numbers, strings), best.pt (highest calibrated validation vehicle IoU), config.json,
    log.json (one record per step, plus the validation records), loss.png, metrics.json
    (``wall_seconds``: the training loop's wall time over every call that trained the checkpoint);
    a re-run with the same config resumes from checkpoint.pt.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from ovrecon.errors import ConfigError, CorruptFileError, InvalidValueError, MissingFileError, OvreconError
from ovrecon.distill.losses import SEG_LOSSES, LossWeights, group_iou_loss, soft_iou_loss
from ovrecon.distill.student import StudentConfig
from ovrecon.evaluate import VEHICLE_CLASSES

log = logging.getLogger(__name__)
CHECKPOINT_FORMAT = "ovrecon-student-1"
MAX_ITERS = 10_000_000
MAX_GROUP_THRESHOLD = 10.0  # a sum of at most ten exclusive classes' probabilities


class NonFiniteLossError(OvreconError, FloatingPointError):
    """The student's loss became NaN or inf; the last checkpoint is kept."""


@dataclass(frozen=True)
class DistillConfig:
    """Settings of one `distill` run (defaults: the paper's optimiser and loss weights).

    Attributes:
        iters: optimisation steps (each of accumulate x batch_size samples).
        lr, weight_decay: AdamW (1e-3, 1e-2); the learning rate warms up linearly over
            `warmup` steps, then follows a cosine to 0.
        batch_size: samples per forward pass; accumulate: passes per optimiser step.
        seg_loss: "focal" (default) or "bce", per class (`ovrecon.distill.losses`).
        focal_alpha: the focal loss's weight of positives (0.75: evaluate thresholds at 0.5, and
            RetinaNet's 0.25 left every validation cell below it; see docs/distill.md).
        weights: segmentation 1.0, soft IoU 1.0, group soft IoU 1.0, BAGD 0.1 (log1p-normalised), depth 1.0
            (see `LossWeights`).
        exclusive: classes that exclude each other in a cell (the five nuScenes vehicle classes):
            validation and `predict` decode them together (`ovrecon.distill.predict.decode_labels`)
            and the group soft-IoU term trains their summed probability; () = every class on its own.
        use_bagd: add the BAGD term where a teacher is given.
        bagd_norm: "log1p" (default, per Gaussian pair) or "none" (the paper's raw mean KL).
        augment: image and BEV augmentation during training (`ovrecon.distill.augment`).
        center_text: subtract the training classes' mean text embedding (`center_embeddings`).
        val_every: steps between validation passes (when validation scenes are given).
        ema: decay of the exponential moving average of the weights that validation, best.pt and
            `predict` use (0 = the raw weights; 0.999 by default, warmed up as (1 + t) / (10 + t)).
        tta: validation scores the student averaged over the four BEV mirrors
            (`ovrecon.distill.predict.tta_logits`), so the calibrated threshold fits it, and
            `predict` does the same by default.
        top_k: teacher Gaussians per cell (1 = the rasterizer's top-1).
        base_only: train on GT base classes only (no PBL pseudo-labels for novel classes).
        every: use every N-th labeled keyframe of each run.
        min_visibility: base cells covered only by GT below this visibility are unsupervised.
        text_model: None = all-MiniLM-L6-v2 from its wheel, else a CLIP (or sentence-encoder) folder.
        device, seed, checkpoint_every: as named.
        student: the `StudentConfig` (its embed_dim is set from the text encoder).
    """

    iters: int = 5000
    lr: float = 1e-3
    weight_decay: float = 1e-2
    warmup: int = 50
    batch_size: int = 1
    accumulate: int = 1
    seg_loss: str = "focal"
    focal_alpha: float = 0.75
    weights: LossWeights = field(default_factory=LossWeights)
    use_bagd: bool = True
    bagd_norm: str = "log1p"
    augment: bool = True
    center_text: bool = True
    val_every: int = 250
    ema: float = 0.999
    tta: bool = True
    exclusive: tuple = VEHICLE_CLASSES
    amp: bool = False
    top_k: int = 1
    base_only: bool = False
    every: int = 1
    min_visibility: int = 2
    text_model: str | None = None
    device: str = "cpu"
    seed: int = 0
    checkpoint_every: int = 50
    student: StudentConfig = field(default_factory=StudentConfig)

    def __post_init__(self):
        import math

        kinds = {"iters": int, "top_k": int, "every": int, "min_visibility": int, "seed": int, "checkpoint_every": int,
                 "warmup": int, "batch_size": int, "accumulate": int, "val_every": int,
                 "lr": float, "weight_decay": float, "focal_alpha": float, "ema": float, "tta": bool, "use_bagd": bool, "base_only": bool, "augment": bool, "amp": bool,
                 "center_text": bool,
                 "seg_loss": str, "bagd_norm": str, "device": str}
        for name, kind in kinds.items():  # types first: a checkpoint's config is data from a file
            v = getattr(self, name)
            ok = isinstance(v, bool) if kind is bool else isinstance(v, str) if kind is str else \
                isinstance(v, int) and not isinstance(v, bool) if kind is int else \
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            if not ok:
                raise ConfigError(f"{name}: expected {'a finite number' if kind is float else kind.__name__}, got {v!r:.60}")
        if self.text_model is not None and not isinstance(self.text_model, str):
            raise ConfigError(f"text_model: expected a folder name or null, got {self.text_model!r:.60}")
        if not isinstance(self.weights, LossWeights) or not all(
                isinstance(w, (int, float)) and not isinstance(w, bool) and math.isfinite(w) and w >= 0
                for w in (self.weights.seg, self.weights.bagd, self.weights.depth, self.weights.iou, self.weights.group)):
            raise ConfigError(f"weights: expected finite non-negative seg, bagd, depth, iou and group, got {self.weights!r:.80}")
        if not (isinstance(self.exclusive, tuple) and all(isinstance(c, str) and c for c in self.exclusive)
                and len(set(self.exclusive)) == len(self.exclusive)):
            raise ConfigError(f"exclusive: expected distinct class names, got {self.exclusive!r:.80}")
        if not isinstance(self.student, StudentConfig):
            raise ConfigError(f"student: expected a student config, got {type(self.student).__name__}")
        if not 1 <= self.iters <= MAX_ITERS:
            raise ConfigError(f"iters: expected 1..{MAX_ITERS}, got {self.iters}")
        if not (self.lr > 0 and self.weight_decay >= 0):
            raise ConfigError(f"lr must be > 0 and weight_decay >= 0, got {self.lr}, {self.weight_decay}")
        if not 0 <= self.ema < 1:
            raise ConfigError(f"ema: expected a decay in [0, 1), got {self.ema}")
        if not 0 < self.focal_alpha < 1:
            raise ConfigError(f"focal_alpha: expected a value in (0, 1), got {self.focal_alpha}")
        if self.seg_loss not in SEG_LOSSES:
            raise ConfigError(f"seg_loss: expected one of {tuple(SEG_LOSSES)}, got {self.seg_loss!r}")
        if not 1 <= self.top_k <= 16:
            raise ConfigError(f"top_k: expected 1..16, got {self.top_k}")
        if self.every < 1 or self.checkpoint_every < 1 or not 1 <= self.min_visibility <= 4:
            raise ConfigError("every and checkpoint_every must be >= 1, min_visibility 1..4")
        if self.device not in ("cpu", "cuda"):
            raise ConfigError(f"device: expected 'cpu' or 'cuda', got {self.device!r}")
        if not (1 <= self.batch_size <= 64 and 1 <= self.accumulate <= 1024 and self.val_every >= 1
                and 0 <= self.warmup <= MAX_ITERS):
            raise ConfigError(f"batch_size 1..64, accumulate 1..1024, val_every >= 1 and warmup >= 0 expected, got "
                              f"{self.batch_size}, {self.accumulate}, {self.val_every}, {self.warmup}")
        from ovrecon.distill.gaussians import BAGD_NORMS

        if self.bagd_norm not in BAGD_NORMS:
            raise ConfigError(f"bagd_norm: expected one of {BAGD_NORMS}, got {self.bagd_norm!r}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "DistillConfig":
        if not isinstance(data, dict):
            raise ConfigError(f"distill config: expected a mapping, got {type(data).__name__}")
        data = dict(data)
        known = {f.name for f in fields(cls)}
        unknown = sorted(str(k)[:40] for k in set(data) - known)
        if unknown:
            raise ConfigError(f"distill config: unknown key(s) {', '.join(unknown)}")
        weights = data.get("weights", {})
        if not isinstance(weights, dict) or set(weights) - {"seg", "bagd", "depth", "iou", "group"}:
            raise ConfigError(f"weights: expected a mapping of seg, bagd, depth, iou and group, got {weights!r:.80}")
        data["weights"] = LossWeights(**{"iou": 0.0, "group": 0.0, **weights})  # checkpoints from before the terms had none
        exclusive = data.get("exclusive", ())  # ... and those from before the exclusive decoding decoded every class alone
        if not isinstance(exclusive, (list, tuple)):
            raise ConfigError(f"exclusive: expected a list of class names, got {exclusive!r:.60}")
        data["exclusive"] = tuple(exclusive)
        data.setdefault("ema", 0.0)  # checkpoints from before the average was kept were trained without one
        data.setdefault("tta", False)  # ... and those from before the mirror average were validated without it
        data["student"] = StudentConfig.from_dict(data.get("student", {}))
        return cls(**data)


@dataclass(frozen=True)
class TrainingRun:
    """One training scene: its label run, and the teacher folder (or None)."""

    run: Path
    teacher: Path | None = None


def _grid(student: StudentConfig):
    from ovrecon.geometry import BEVGrid

    return BEVGrid(student.bev_half_extent, student.bev_resolution)


def expand_runs(path: str | Path) -> list[Path]:
    """Return the label runs of `path`: itself when it holds a manifest.json, else the scene runs of a multi-scene root."""
    from ovrecon.errors import RunDirectoryError
    from ovrecon.scale.driver import MANIFEST_NAME

    path = Path(path)
    if (path / "manifest.json").is_file():
        return [path]
    if (path / MANIFEST_NAME).is_file():
        runs = sorted(p for p in path.iterdir() if p.is_dir() and (p / "manifest.json").is_file())
        if not runs:
            raise RunDirectoryError(f"{path}: a multi-scene root ({MANIFEST_NAME}) without any scene run")
        return runs
    raise RunDirectoryError(f"{path}: not an `ovrecon label` run or multi-scene root (no manifest.json or {MANIFEST_NAME})")


def _open_run(path: Path):
    """Return (RunDirectory, scene) of a label run, from its manifest."""
    from ovrecon.dataset import open_dataset
    from ovrecon.errors import RunDirectoryError
    from ovrecon.run import RunDirectory

    run = RunDirectory(path)
    manifest = run.read_manifest()
    if not manifest:
        raise RunDirectoryError(f"{path}: no manifest.json (not an `ovrecon label` run)")
    scene, root = manifest.get("scene"), manifest.get("dataroot")
    if not scene or not root:
        raise RunDirectoryError(f"{run.manifest_path}: names no scene/dataroot")
    return run, open_dataset(root).scene(scene)


def center_embeddings(rows: np.ndarray, mean: np.ndarray | None) -> np.ndarray:
    """Return unit rows of ``rows - mean`` (mean None: the rows unchanged).

    Sentence-encoder class embeddings are anisotropic: the eight nuScenes class names have pairwise
    cosines of 0.50-0.79 under all-MiniLM-L6-v2, so a cosine head with a logit scale of ~10 cannot
    tell car from truck by more than ~2 logits. Subtracting the training classes' mean embedding
    (stored in the checkpoint and applied to any class named later) removes the shared direction.
    """
    if mean is None:
        return np.asarray(rows, np.float32)
    out = np.asarray(rows, np.float64) - np.asarray(mean, np.float64)[None]
    return (out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)).astype(np.float32)


def embed_classes(encoder, names, vocab=None) -> np.ndarray:
    """Return unit class embeddings [K, D] of `names` (`ovrecon.lang.text.class_embeddings` over the default vocabulary)."""
    from ovrecon.lang.text import class_embeddings
    from ovrecon.vocab import Vocabulary

    return class_embeddings(encoder, vocab or Vocabulary.load(), names)


@dataclass
class _Item:
    token: str
    cached: object  # CachedSample
    targets: object  # [K, S, S] tensor
    supervised: object  # [K, S, S] bool tensor
    teacher: object = None  # TeacherTargets or None


@dataclass
class _ValItem:
    token: str
    cached: object  # CachedSample
    gt: list  # EvalBox


def _open_inputs(runs: list[TrainingRun], config: DistillConfig) -> list:
    """Return (run, sample, teacher) of every training keyframe: runs opened, teachers read and checked.

    Done before the output folder is created, so a bad run or teacher (a PLY with NaN means)
    fails with nothing written.
    """
    from ovrecon.distill.targets import load_teacher

    todo = []
    for tr in runs:
        run, scene = _open_run(tr.run)
        done = set(run.samples_done("bev"))
        samples = [s for s in scene.samples if s.token in done][::config.every]
        if not samples:
            raise InvalidValueError(f"{tr.run}: no labeled keyframes (bev/*.npz) of scene {scene.name}")
        teacher = load_teacher(tr.teacher, scene) if (tr.teacher is not None and config.use_bagd) else None
        todo += [(run, s, teacher) for s in samples]
    return todo


def validation_scenes(path: str | Path) -> list:
    """Return the scenes of a validation path: a label run, a multi-scene label root, or a dataset root (all its scenes)."""
    from ovrecon.dataset import open_dataset
    from ovrecon.errors import RunDirectoryError

    path = Path(path)
    try:
        runs = expand_runs(path)
    except RunDirectoryError:
        try:
            dataset = open_dataset(path)
        except OvreconError:
            raise RunDirectoryError(f"{path}: not a label run, a multi-scene label root or a dataset root") from None
        return [dataset.scene(name) for name in dataset.scene_names()]
    return [_open_run(r)[1] for r in runs]


def _open_val(paths: list[Path]) -> list:
    """Return the validation keyframes: every keyframe with GT of each validation scene."""
    samples = []
    for path in paths:
        for scene in validation_scenes(path):
            got = [s for s in scene.samples if s.has_annotations]
            if not got:
                raise InvalidValueError(f"{path}: scene {scene.name} has no keyframe with GT annotations to validate on")
            samples += got
    return samples


def _load_items(todo: list, classes, base, config: DistillConfig, cache):
    """Return the training `_Item`s of `_open_inputs`' keyframes (cached images, targets, teacher targets)."""
    import torch

    from ovrecon.bev.export import read_bev_npz
    from ovrecon.distill.cache import cached_sample
    from ovrecon.distill.data import training_targets
    from ovrecon.distill.targets import sample_targets
    from ovrecon.progress import progress
    from ovrecon.splat.projection import BEVCamera

    grid = _grid(config.student)
    bev_cam = BEVCamera(grid.half_extent, grid.resolution)
    W, H = config.student.image_width, config.student.image_height
    items = []
    for run, sample, teacher in progress(todo, desc="distill: inputs"):
        pseudo = None if config.base_only else read_bev_npz(run.bev_path(sample.token))
        tgt, sup = training_targets(sample, classes, base, grid, pseudo, config.min_visibility)
        tt = sample_targets(teacher, sample, bev_cam, config.top_k) if teacher is not None else None
        items.append(_Item(sample.token, cached_sample(sample, W, H, cache), torch.as_tensor(tgt),
                           torch.as_tensor(sup), tt))
    return items


def _load_val(samples: list, config: DistillConfig, cache) -> list:
    from ovrecon.distill.cache import cached_sample
    from ovrecon.evaluate import EvalBox, gt_visibility
    from ovrecon.progress import progress

    W, H = config.student.image_width, config.student.image_height
    return [_ValItem(s.token, cached_sample(s, W, H, cache),
                     [EvalBox(a.box, a.detection_class, 1.0, v, a.num_lidar_pts)
                      for a, v in zip(s.annotations, gt_visibility(s))])
            for s in progress(samples, desc="distill: validation inputs")]


VAL_THRESHOLDS = tuple(round(0.3 + 0.05 * i, 2) for i in range(11))  # 0.30 .. 0.80
# The exclusive classes' summed probability: a sum of sigmoids trained with positives weighted
# (focal alpha 0.75) over-counts early in training (16-scene students at 1 500 steps were best at
# 0.9-1.1), so its grid reaches past 1.
GROUP_THRESHOLDS = tuple(round(0.3 + 0.05 * i, 2) for i in range(25))  # 0.30 .. 1.50


def _vehicle_iou_curve(scored, classes, split, exclusive, group_thresholds) -> dict:
    """Return {group threshold: vehicle IoU} of (item, raster, probabilities) triples, `evaluate_samples`' rule
    (its GT raster and visibility mask, intersections and unions summed) with the GT rasterized and the
    probabilities summed once per item; needs two or more `exclusive` classes among `classes`."""
    from ovrecon.distill.predict import decode_labels
    from ovrecon.evaluate import evaluation_mask, rasterize_gt

    vehicles = [k for k, c in enumerate(classes) if c in VEHICLE_CLASSES]
    members = np.array([k for k, c in enumerate(classes) if c in set(exclusive)])
    sums = {g: [0, 0] for g in group_thresholds}
    for it, raster, probs in scored:
        gt = rasterize_gt(it.gt, tuple(split["base"]) + tuple(split["novel"]), raster.grid)
        truth, valid = gt.union(VEHICLE_CLASSES) > 0, evaluation_mask(gt.visibility, 2)
        # decode_labels at group threshold g: vehicles outside the group at 0.5 (an infinite group
        # threshold labels no member), and the group's cells, where its argmax is a vehicle, from g on
        outside = decode_labels(probs, classes, 0.5, exclusive, np.inf)[vehicles].any(axis=0)
        group = probs[members]
        total, is_vehicle = group.sum(axis=0), np.isin(members[group.argmax(axis=0)], vehicles)
        for g in group_thresholds:
            pred = outside | ((total >= g) & is_vehicle)
            sums[g][0] += int((pred & truth & valid).sum())
            sums[g][1] += int(((pred | truth) & valid).sum())
    return {g: (i / u if u else None) for g, (i, u) in sums.items()}


def validate(student, items: list, embeddings, classes, base, tta: bool = False, exclusive=()) -> dict:
    """Return the validation record of `items`: `evaluate_samples` of the student's rasters (eval mode, no
    augmentation; averaged over the four BEV mirrors with `tta` and the `exclusive` classes decoded
    together, as `predict` does).

    The record holds the figures at the evaluate threshold 0.5 and, under ``calibrated``, the
    thresholds that `predict` applies, with their figures. With two or more `exclusive` classes
    among `classes`, ``group_threshold`` is the one of `GROUP_THRESHOLDS` on their summed
    probability with the highest vehicle IoU, and ``threshold`` the one of `VAL_THRESHOLDS` with
    the highest mean IoU of the other classes; without, ``threshold`` is the one with the highest
    vehicle IoU (and ``group_threshold`` the same). Ties go to the value nearest 0.5. A
    focal-loss student is miscalibrated, so 0.5 is rarely the best.
    """
    from ovrecon.bev.rasterize import BEVRaster
    from ovrecon.distill.predict import decode_labels, predict_raster
    from ovrecon.evaluate import SampleEval, evaluate_samples

    was_training = student.module.training
    student.eval()
    scored = []
    for it in items:
        raster, probs = predict_raster(student, it.cached.float_images().to(student.device), it.cached.cameras,
                                       embeddings, classes, tta=tta)
        scored.append((it, raster, probs))
    student.train(was_training)
    split = {"base": tuple(c for c in classes if c in base), "novel": tuple(c for c in classes if c not in base)}

    def figures(threshold: float, group_threshold: float) -> dict:
        samples = [SampleEval(it.token, it.gt, [], BEVRaster(decode_labels(probs, classes, threshold, exclusive,
                                                                             group_threshold),
                                                               r.instance, r.visibility, r.classes, r.grid))
                   for it, r, probs in scored]
        report = evaluate_samples(samples, split)
        return {"vehicle_iou": report["vehicle_iou"], "object_iou": report["object_iou"], "base": report["iou"]["base"],
                "novel": report["iou"]["novel"], "per_class": report["iou"]["per_class"]}

    def best_of(values, score):
        return sorted(values, key=lambda t: (-(score(t) or 0.0), abs(t - 0.5)))[0]

    grouped = sum(c in set(exclusive) for c in classes) >= 2
    if grouped:  # the vehicles' decision depends on the group threshold only, the other classes' on the threshold
        by_group = _vehicle_iou_curve(scored, classes, split, exclusive, GROUP_THRESHOLDS)
        group = best_of(GROUP_THRESHOLDS, lambda g: by_group[g])
        others = [c for c in classes if c not in set(exclusive)]
        at = {t: figures(t, group) for t in VAL_THRESHOLDS}
        threshold = best_of(VAL_THRESHOLDS, lambda t: float(np.mean(
            [at[t]["per_class"].get(c) or 0.0 for c in others])) if others else 0.0)
        curve = {f"{g:g}": by_group[g] for g in GROUP_THRESHOLDS}
    else:
        at = {t: figures(t, t) for t in VAL_THRESHOLDS}
        threshold = group = best_of(VAL_THRESHOLDS, lambda t: at[t]["vehicle_iou"])
        curve = {f"{t:g}": at[t]["vehicle_iou"] for t in VAL_THRESHOLDS}
    at_half = figures(0.5, 0.5)
    return {**at_half, "samples": len(scored),
            "calibrated": {"threshold": threshold, "group_threshold": group, **at[threshold]},
            "vehicle_iou_by_threshold": curve}


class WeightAverage:
    """The exponential moving average of a module's state (floating parameters and buffers; others copied).

    The decay of update t (1-based) is min(decay, (1 + t) / (10 + t)), so the first steps' random
    weights fade fast; the average after `updates` steps depends only on the weights seen, so a
    resumed run restores it from the checkpoint and continues bit for bit.
    """

    def __init__(self, module, decay: float, state: dict | None = None, updates: int = 0):
        self.decay = float(decay)
        self.updates = int(updates)
        self.state = {k: v.detach().clone() for k, v in (state or module.state_dict()).items()}

    def update(self, module) -> None:
        import torch

        self.updates += 1
        d = min(self.decay, (1 + self.updates) / (10 + self.updates))
        with torch.no_grad():
            for key, value in module.state_dict().items():
                mine = self.state[key]
                if mine.dtype.is_floating_point:
                    mine.mul_(d).add_(value.detach().to(mine.dtype), alpha=1 - d)
                else:
                    mine.copy_(value)


def _lr_at(step: int, config: DistillConfig) -> float:
    if step < config.warmup:
        return config.lr * (step + 1) / config.warmup
    span = max(1, config.iters - config.warmup)
    return 0.5 * config.lr * (1.0 + math.cos(math.pi * (step - config.warmup) / span))


def _order(position: int, n: int, seed: int) -> int:
    """Return the item at a global sample position: epochs of a seeded permutation of the n items."""
    epoch, pos = divmod(position, n)
    return int(np.random.default_rng([seed, epoch]).permutation(n)[pos])


def _prepare(item: _Item, position: int, config: DistillConfig, grid, device):
    """Return (images, cameras, targets, supervised, teacher, affines, R) of an item, augmented when configured.

    The generator is seeded by (seed, position): the same step draws the same augmentation
    whether or not the run was resumed in between.
    """
    from ovrecon.distill.augment import (augmented_cameras, bev_matrix, image_affine, transform_targets,
                                         transform_teacher, warp_images)

    images, cameras = item.cached.float_images(), item.cached.cameras
    targets, supervised, teacher, affines, R = item.targets, item.supervised, item.teacher, None, None
    if config.augment:
        rng = np.random.default_rng([config.seed, 1, position])
        W, H = config.student.image_width, config.student.image_height
        affines = np.stack([image_affine(rng, W, H) for _ in cameras])
        images, cameras = warp_images(images, affines), augmented_cameras(cameras, affines)
        R = bev_matrix(rng)
        targets, supervised = transform_targets(targets, supervised, grid, R)
        teacher = transform_teacher(teacher, grid, R) if teacher is not None else None
    return images.to(device), cameras, targets.to(device), supervised.to(device), teacher, affines, R


def load_checkpoint(path: str | Path, device: str = "cpu") -> dict:
    """Return a student checkpoint's state, loaded with ``weights_only=True`` and checked."""
    import pickle

    import torch

    path = Path(path)
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.is_file():
        raise MissingFileError(path, "no student checkpoint (run `ovrecon distill --out` first)")
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except pickle.UnpicklingError as exc:
        raise CorruptFileError(path, f"refused or unreadable checkpoint (weights_only=True): "
                                     f"{' '.join(str(exc).split())[:200]}") from None
    except (RuntimeError, EOFError, ValueError, OSError, KeyError, AttributeError) as exc:
        raise CorruptFileError(path, f"unreadable checkpoint, truncated or not a torch file "
                                     f"({type(exc).__name__})") from None
    needed = ("format", "step", "config", "student", "classes", "embeddings", "text")
    if not isinstance(state, dict) or any(k not in state for k in needed) or state.get("format") != CHECKPOINT_FORMAT:
        raise CorruptFileError(path, f"not an ovrecon student checkpoint (expected format {CHECKPOINT_FORMAT})")
    checkpoint_config(path, state)  # every dimension typed and bounded before a module is built
    threshold = state.get("threshold", 0.5)
    if isinstance(threshold, bool) or not isinstance(threshold, (int, float)) or not 0 < threshold < 1:
        raise CorruptFileError(path, f"threshold: expected a probability in (0, 1), got {threshold!r:.40}")
    group = state.get("group_threshold", threshold)
    if isinstance(group, bool) or not isinstance(group, (int, float)) or not 0 < group <= MAX_GROUP_THRESHOLD:
        raise CorruptFileError(path, f"group_threshold: expected a value in (0, {MAX_GROUP_THRESHOLD:g}], "
                                     f"got {group!r:.40}")
    return state


def checkpoint_config(path: str | Path, state: dict) -> DistillConfig:
    """Return the `DistillConfig` a checkpoint state holds, or `CorruptFileError` naming the file and the field."""
    try:
        return DistillConfig.from_dict(state["config"])
    except (ConfigError, TypeError, ValueError) as exc:
        raise CorruptFileError(path, f"config: {' '.join(str(exc).split())[:200]}") from None


def build_student(state: dict, device: str = "cpu", path: str | Path = "checkpoint.pt"):
    """Return the `Student` of a checkpoint state (from `path`, named in errors), its weights loaded.

    The weights are the moving average (``ema``) where the run kept one, else the raw ones.
    """
    from ovrecon.distill.student import Student

    config = checkpoint_config(path, state)
    student = Student(config.student, device)
    try:
        student.module.load_state_dict(state["ema"] if isinstance(state.get("ema"), dict) else state["student"])
    except (RuntimeError, KeyError, TypeError, AttributeError) as exc:
        raise CorruptFileError(path, f"weights do not fit the student config: "
                                     f"{' '.join(str(exc).split())[:200]}") from None
    return student


def _save(out: Path, state: dict, name: str = "checkpoint.pt") -> None:
    import io

    import torch

    from ovrecon.atomic import write_bytes

    buffer = io.BytesIO()
    torch.save(state, buffer)
    write_bytes(out / name, buffer.getvalue())


def loss_curve_png(path: Path, records: list[dict]) -> None:
    """Write a loss-curve PNG with OpenCV: total, segmentation, weighted depth and BAGD against the step (log
    scale), and the validation vehicle IoU (linear, 0..1, dots) where validation records exist."""
    import cv2

    from ovrecon.atomic import write_png

    W, H, pad = 640, 360, 40
    img = np.full((H, W, 3), 255, np.uint8)
    cv2.rectangle(img, (pad, pad // 2), (W - pad // 2, H - pad), (0, 0, 0), 1)
    series = [("loss", (200, 40, 40)), ("seg", (40, 140, 40)), ("depth_weighted", (160, 100, 0)),
              ("bagd_weighted", (40, 40, 200))]
    values = [max(r[k], 1e-8) for r in records for k, _ in series if k in r and r[k] > 0]
    n = max(1, records[-1]["step"]) if records else 1
    x_of = lambda step: pad + int(step / n * (W - 1.5 * pad))  # noqa: E731
    if records and values:
        lo, hi = math.log10(min(values)), math.log10(max(values))
        hi = hi if hi > lo else lo + 1.0
        for y, (key, colour) in enumerate(series):
            pts = [(x_of(r["step"]), int(H - pad - (math.log10(max(r[key], 1e-8)) - lo) / (hi - lo) * (H - 1.5 * pad)))
                   for r in records if r.get(key, 0) > 0]
            if len(pts) > 1:
                cv2.polylines(img, [np.array(pts, np.int32)], False, colour, 1, cv2.LINE_AA)
            cv2.putText(img, key, (W - 170, 20 + 16 * y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA)
        cv2.putText(img, f"log10 loss {lo:.2f}..{hi:.2f}, steps 1..{n}", (pad, H - 12), cv2.FONT_HERSHEY_SIMPLEX,
                    0.45, (0, 0, 0), 1, cv2.LINE_AA)
    val = [(r["step"], r["val"]["vehicle_iou"]) for r in records if r.get("val") and r["val"].get("vehicle_iou") is not None]
    if val:
        pts = [(x_of(st), int(H - pad - v * (H - 1.5 * pad))) for st, v in val]
        for p in pts:
            cv2.circle(img, p, 3, (150, 0, 150), -1, cv2.LINE_AA)
        if len(pts) > 1:
            cv2.polylines(img, [np.array(pts, np.int32)], False, (150, 0, 150), 1, cv2.LINE_AA)
        cv2.putText(img, f"val vehicle IoU (0..1), last {val[-1][1]:.3f}", (W - 290, 20 + 16 * len(series)),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45, (150, 0, 150), 1, cv2.LINE_AA)
    write_png(path, img[:, :, ::-1].copy())


def distill(runs: list[TrainingRun], out: str | Path, config: DistillConfig = DistillConfig(),
            classes=None, val=None, cache: str | Path | None = "default") -> dict:
    """Train the student on `runs`, write OUT/checkpoint.pt etc. (see the module's Convention); return the metrics.

    Args:
        runs: training scenes (label runs, with or without a teacher).
        out: output folder (created).
        config: `DistillConfig`.
        classes: training class names (default: the vocabulary's base + novel classes); the
            base ones come from GT, the others from pseudo-labels.
        val: validation label runs (paths; a multi-scene root is expanded), scored every
            ``config.val_every`` steps; None = no validation.
        cache: input-cache folder ("default" = OUT/cache; None = decode in memory, nothing stored).
    """
    import dataclasses

    import torch

    from ovrecon.atomic import write_json
    from ovrecon.distill.data import depth_targets
    from ovrecon.distill.gaussians import bagd_term
    from ovrecon.distill.losses import depth_loss
    from ovrecon.distill.student import Student
    from ovrecon.lang.text import load_text_encoder
    from ovrecon.lock import locked
    from ovrecon.progress import progress
    from ovrecon.vocab import Vocabulary

    if not runs:
        raise InvalidValueError("distill: no training runs given")
    out = Path(out)
    todo = _open_inputs(runs, config)  # bad runs and teachers fail before the output folder exists
    val_paths = [Path(v) for v in (val or ())]
    val_samples = _open_val(val_paths)
    if config.device == "cuda" and not torch.cuda.is_available():
        raise ConfigError("--device cuda: no CUDA device is available to torch")
    out.mkdir(parents=True, exist_ok=True)
    cache = out / "cache" if cache == "default" else cache
    vocab = Vocabulary.load()
    classes = list(classes) if classes else vocab.base + vocab.novel
    base = [c for c in classes if c in vocab.base]
    if not base:
        raise InvalidValueError(f"distill: none of the classes {classes} is a base class of the vocabulary")
    with locked(out):
        ckpt_path = out / "checkpoint.pt"
        train_list = [{"run": str(r.run), "teacher": None if r.teacher is None else str(r.teacher)} for r in runs]
        state = load_checkpoint(ckpt_path, config.device) if ckpt_path.is_file() else None
        if state is None:
            encoder = load_text_encoder(config.text_model)
            embeddings = embed_classes(encoder, classes, vocab)
            text_mean = embeddings.mean(axis=0) if config.center_text and len(classes) >= 3 else None
            embeddings = center_embeddings(embeddings, text_mean)
            config = dataclasses.replace(config, student=dataclasses.replace(config.student, embed_dim=int(encoder.dim)))
            text = encoder.config()
            del encoder
        else:
            saved = DistillConfig.from_dict(state["config"])
            wanted = dataclasses.replace(config, student=dataclasses.replace(config.student,
                                                                             embed_dim=saved.student.embed_dim))
            if saved.to_dict() != wanted.to_dict() or state.get("train") != train_list or list(state["classes"]) != classes:
                raise ConfigError(f"{ckpt_path}: was trained with another config, data or classes; "
                                  "use another --out or delete the folder to start over")
            config, embeddings, text = saved, state["embeddings"].numpy(), dict(state["text"])
            text_mean = state["text_mean"].numpy() if isinstance(state.get("text_mean"), torch.Tensor) else None
        write_json(out / "config.json", {"distill": config.to_dict(), "train": train_list, "classes": classes,
                                         "base": base, "text": text, "val": [str(p) for p in val_paths],
                                         "cache": None if cache is None else str(cache)})
        torch.manual_seed(config.seed)
        student = Student(config.student, config.device)
        optimizer = torch.optim.AdamW(student.parameters(), lr=config.lr, weight_decay=config.weight_decay)
        scaler = torch.amp.GradScaler("cuda", enabled=config.amp and config.device == "cuda")
        records, step, best = [], 0, {"step": None, "vehicle_iou": None}
        threshold = group_threshold = 0.5  # predict's thresholds: the latest validation's calibrated ones
        earlier_seconds = 0.0  # wall time of the earlier calls that trained this checkpoint
        if state is not None:
            earlier_seconds = float(state.get("wall_seconds", 0.0))
            student.module.load_state_dict(state["student"])
            optimizer.load_state_dict(state["optimizer"])
            records, step = list(state.get("log", [])), int(state["step"])
            best = dict(state.get("best") or best)
            threshold = float(state.get("threshold", threshold))
            group_threshold = float(state.get("group_threshold", threshold))
            if isinstance(state.get("rng"), torch.Tensor):
                torch.set_rng_state(state["rng"])
        average = None
        if config.ema > 0:
            average = WeightAverage(student.module, config.ema, state.get("ema") if state is not None else None,
                                    step if state is not None and isinstance(state.get("ema"), dict) else 0)
            with torch.random.fork_rng(devices=[]):  # the training's random stream stays as without it
                shadow = Student(config.student, config.device)  # holds the averaged weights for validation
        finished = state is not None and step >= config.iters
        items = [] if finished else _load_items(todo, classes, base, config, cache)
        val_items = [] if finished else _load_val(val_samples, config, cache)
        emb = torch.as_tensor(embeddings, device=config.device)
        seg_fn = SEG_LOSSES[config.seg_loss]
        if config.seg_loss == "focal":
            seg_fn = functools.partial(seg_fn, alpha=config.focal_alpha)
        w = config.weights
        grid = _grid(config.student)
        per_step = config.batch_size * config.accumulate
        amp_dtype = torch.float16 if config.device == "cuda" else torch.bfloat16

        def snapshot(at: int) -> dict:
            return {"format": CHECKPOINT_FORMAT, "step": at, "config": config.to_dict(), "train": train_list,
                    "student": student.module.state_dict(), "optimizer": optimizer.state_dict(), "classes": classes,
                    "base": base, "embeddings": emb.cpu(), "text": text, "log": records, "rng": torch.get_rng_state(),
                    **({} if text_mean is None else {"text_mean": torch.as_tensor(text_mean, dtype=torch.float32)}),
                    "samples": len(items), "bagd": any(i.teacher is not None for i in items), "best": dict(best),
                    "threshold": threshold, "group_threshold": group_threshold,
                    "wall_seconds": earlier_seconds + time.perf_counter() - started,
                    **({} if average is None else {"ema": average.state})}

        bins = student.bins.cpu().numpy()

        members = [k for k, name in enumerate(classes) if name in set(config.exclusive)]

        def sample_loss(item, result, targets, supervised, teacher, affines):
            seg = seg_fn(result.logits, targets, supervised)
            V, _, h, wd = result.depth_logits.shape
            zero = result.logits.new_zeros(())
            iou = soft_iou_loss(result.logits, targets, supervised) if w.iou > 0 else zero
            group = group_iou_loss(result.logits, targets, supervised, members) if w.group > 0 and members else zero
            depth = zero
            if w.depth > 0:
                target = depth_targets(item.cached.lidar, V, config.student.image_width, config.student.image_height,
                                       h, wd, bins, affines)
                depth = depth_loss(result.depth_logits, torch.as_tensor(target, device=result.logits.device))
            bagd = zero
            if teacher is not None:
                s_mu, s_cov, s_mask = result.cell_gaussians()
                dev = s_mu.device
                bagd = sum(bagd_term(s_mu, s_cov, teacher.means[k].to(dev), teacher.covariances[k].to(dev),
                                     s_mask & teacher.mask[k].to(dev), normalise=config.bagd_norm)
                           for k in range(teacher.top_k)) / teacher.top_k
            return seg, depth, bagd, iou, group

        student.train()
        bar = progress(range(step, config.iters), desc="distill", total=config.iters, initial=step)
        started = time.perf_counter()
        for step in bar:
            for group in optimizer.param_groups:
                group["lr"] = _lr_at(step, config)
            t0 = time.perf_counter()
            optimizer.zero_grad(set_to_none=True)
            sums = {"loss": 0.0, "seg": 0.0, "depth": 0.0, "bagd": 0.0, "iou": 0.0, "group": 0.0}
            tokens, gaussians = [], 0
            for micro in range(config.accumulate):
                positions = [(step * config.accumulate + micro) * config.batch_size + b for b in range(config.batch_size)]
                batch = [(items[_order(p, len(items), config.seed)], p) for p in positions]
                prepared = [_prepare(it, p, config, grid, config.device) for it, p in batch]
                with torch.autocast(config.device, dtype=amp_dtype, enabled=config.amp):
                    results = student.forward_batch(torch.stack([p[0] for p in prepared]), [p[1] for p in prepared], emb,
                                                    bev_transforms=[p[6] for p in prepared])
                total = 0.0
                for (it, _), prep, result in zip(batch, prepared, results):
                    seg, depth, bagd, iou, group = sample_loss(it, result, prep[2], prep[3], prep[4], prep[5])
                    loss = w.seg * seg + w.depth * depth + w.bagd * bagd + w.iou * iou + w.group * group
                    if not torch.isfinite(loss):
                        kept = (step // config.checkpoint_every) * config.checkpoint_every
                        raise NonFiniteLossError(f"distill: non-finite loss at step {step} (sample {it.token}); "
                                                 f"the checkpoint at step {kept} is kept")
                    total = total + loss
                    for key, v in (("loss", loss), ("seg", seg), ("depth", depth), ("bagd", bagd), ("iou", iou),
                                   ("group", group)):
                        sums[key] += float(v.detach()) / per_step
                    tokens.append(it.token)
                    gaussians += int(result.gaussians.means.shape[0])
                scaler.scale(total / per_step).backward()
            scaler.step(optimizer)
            scaler.update()
            if average is not None:
                average.update(student.module)
            record = {"step": step + 1, **sums, "depth_weighted": w.depth * sums["depth"],
                      "bagd_weighted": w.bagd * sums["bagd"], "lr": _lr_at(step, config),
                      "gaussians": gaussians // per_step, "sample": tokens[0] if per_step == 1 else tokens,
                      "seconds": time.perf_counter() - t0}
            if val_items and ((step + 1) % config.val_every == 0 or step + 1 == config.iters):
                scored = student
                if average is not None:
                    shadow.module.load_state_dict(average.state)
                    scored = shadow
                record["val"] = validate(scored, val_items, emb, classes, base, config.tta, config.exclusive)
                calibrated = record["val"]["calibrated"]
                v = calibrated["vehicle_iou"]
                threshold = float(calibrated["threshold"])
                group_threshold = float(calibrated["group_threshold"])
                if v is not None and (best["vehicle_iou"] is None or v > best["vehicle_iou"]):
                    best = {"step": step + 1, "vehicle_iou": v, "threshold": threshold, "group_threshold": group_threshold}
                    _save(out, snapshot(step + 1), "best.pt")
                log.info("distill step %d: validation vehicle IoU %s at thresholds %.2f / %.2f (%s at 0.5; best %s at "
                         "step %s)", step + 1, "-" if v is None else f"{v:.3f}", threshold, group_threshold,
                         "-" if record["val"]["vehicle_iou"] is None else f"{record['val']['vehicle_iou']:.3f}",
                         best["vehicle_iou"], best["step"])
            records.append(record)
            if hasattr(bar, "set_postfix"):
                bar.set_postfix(loss=f"{record['loss']:.4f}", seg=f"{record['seg']:.4f}", depth=f"{record['depth']:.3f}",
                                bagd=f"{record['bagd']:.2f}")
            if (step + 1) % config.checkpoint_every == 0 or step + 1 == config.iters:
                _save(out, snapshot(step + 1))
                write_json(out / "log.json", records)
                loss_curve_png(out / "loss.png", records)
        seconds = [r["seconds"] for r in records]
        if finished:
            log.info("%s: already trained for %d steps", out, config.iters)
        n_items = int(state.get("samples", 0)) if finished else len(items)
        used_bagd = bool(state.get("bagd", False)) if finished else any(i.teacher is not None for i in items)
        vals = [r for r in records if r.get("val")]
        this_call = time.perf_counter() - started
        metrics = {"iters": config.iters, "samples": n_items, "classes": classes, "base": base,
                   "bagd": used_bagd, "final_loss": records[-1]["loss"] if records else None,
                   "seconds_per_iter_median": float(np.median(seconds)) if seconds else None,
                   "wall_seconds_this_call": this_call,
                   # every call that trained the checkpoint (None: a finished checkpoint from before the key)
                   "wall_seconds": state.get("wall_seconds") if finished else earlier_seconds + this_call,
                   "parameters": int(sum(p.numel() for p in student.parameters())),
                   "val_last": vals[-1]["val"] if vals else None, "best": best,
                   "threshold": threshold, "group_threshold": group_threshold}
        write_json(out / "metrics.json", metrics)
    return metrics
