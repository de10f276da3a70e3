"""``ovrecon distill --train RUN[,RUN...] --out MODEL``: BAGD, the camera-only open-vocabulary student."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ovrecon.cli.options import class_names_or_none
from ovrecon.distill.losses import LossWeights
from ovrecon.distill.train import DistillConfig as DistillConfigDefaults

# CPU-sized defaults: 8 scenes x 10 keyframes train within 30 min on 2 cores (docs/distill.md)
DEFAULT_ITERS = DistillConfigDefaults.iters
DEFAULT_IMAGE_SIZE = "128x352"
DEFAULT_BEV_RESOLUTION = "1.0"


def _paths(ctx, param, value):
    """Comma-separated and/or repeated paths -> list of Paths (empty items refused)."""
    items = [v.strip() for chunk in (value or ()) for v in chunk.split(",")]
    if any(not v for v in items):
        raise click.BadParameter("empty path in the list", ctx=ctx, param=param)
    return [Path(v) for v in items]


def parse_image_size(ctx, param, value):
    """'HxW' (height x width, as the paper's 224x480) -> (height, width)."""
    try:
        h, w = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"expected HEIGHTxWIDTH such as 224x480, got {value!r}", ctx=ctx, param=param) from None
    if not (16 <= h <= 2048 and 16 <= w <= 2048):
        raise click.BadParameter(f"sides must lie in 16..2048, got {value}", ctx=ctx, param=param)
    return h, w


@click.command("distill")
@click.option("--train", "train", multiple=True, required=True, callback=_paths,
              help="`ovrecon label` run(s) or multi-scene label root(s) (`label --scenes ... --out ROOT`) of the "
                   "training scenes (comma-separated or repeated): GT base classes, PBL pseudo-labels for the novel ones.")
@click.option("--val", "val", multiple=True, callback=_paths,
              help="Validation scenes (label runs, label roots or dataset roots; their GT is used): scored every --val-every "
                   "steps with the `ovrecon evaluate` rules; the best checkpoint is kept as MODEL/best.pt.")
@click.option("--teacher", "teachers", multiple=True, callback=_paths,
              help="`ovrecon reconstruct` output per training scene, in the order of the expanded --train runs "
                   "(default: RUN/recon where it exists).")
@click.option("--no-bagd", is_flag=True, help="No teacher term.")
@click.option("--base-only", is_flag=True, help="Base classes from GT only: no PBL pseudo-labels for the novel classes.")
@click.option("--iters", type=click.IntRange(1, 10_000_000), default=DEFAULT_ITERS, show_default=True,
              help="Optimiser steps.")
@click.option("--batch-size", type=click.IntRange(1, 64), default=1, show_default=True, help="Samples per forward pass.")
@click.option("--accumulate", type=click.IntRange(1, 1024), default=1, show_default=True,
              help="Forward passes (gradient accumulation) per optimiser step.")
@click.option("--image-size", callback=parse_image_size, default=DEFAULT_IMAGE_SIZE, show_default=True,
              help="Camera input size HEIGHTxWIDTH (the paper's is 224x480).")
@click.option("--bev-resolution", type=click.Choice(["0.5", "1.0"]), default=DEFAULT_BEV_RESOLUTION, show_default=True,
              help="Student BEV cell size in metres over +-50 m (0.5: 200x200, the paper's; 1.0: 100x100, CPU-sized; "
                   "predictions are resampled to 200x200 either way).")
@click.option("--depth-weight", type=click.FloatRange(0), default=None,
              help=f"Weight of the LiDAR depth loss (0 = off)  [default: {LossWeights().depth:g}]")
@click.option("--iou-weight", type=click.FloatRange(0), default=None,
              help=f"Weight of the soft-IoU (Jaccard) term beside the focal loss (0 = off)  [default: {LossWeights().iou:g}]")
@click.option("--group-iou-weight", type=click.FloatRange(0), default=None,
              help="Weight of the soft-IoU term of the --exclusive classes' summed probability (0 = off)  "
                   f"[default: {LossWeights().group:g}]")
@click.option("--exclusive", callback=class_names_or_none, default=",".join(DistillConfigDefaults.exclusive), show_default=True,
              help="Classes that exclude each other in a BEV cell, comma-separated, or 'none': validation and predict "
                   "label a cell with the most probable of them where their probabilities sum to the threshold.")
@click.option("--bagd-weight", type=click.FloatRange(0), default=None,
              help=f"Weight of the BAGD term  [default: {LossWeights().bagd:g}]")
@click.option("--bagd-norm", type=click.Choice(["log1p", "none"]), default=DistillConfigDefaults.bagd_norm, show_default=True,
              help="BAGD per Gaussian pair: log(1 + KL) (default) or the raw KL (the paper's).")
@click.option("--no-augment", is_flag=True, help="No image (resize/crop/flip) or BEV (rotation/flip) augmentation.")
@click.option("--val-every", type=click.IntRange(1), default=DistillConfigDefaults.val_every, show_default=True)
@click.option("--ema", type=click.FloatRange(0, 1, max_open=True), default=DistillConfigDefaults.ema, show_default=True,
              help="Decay of the moving average of the weights that validation, best.pt and predict use (0 = off).")
@click.option("--tta/--no-tta", default=DistillConfigDefaults.tta, show_default=True,
              help="Validate (and by default predict) with the student averaged over the four BEV mirrors.")
@click.option("--top-k", type=click.IntRange(1, 16), default=1, show_default=True, help="Teacher Gaussians per BEV cell.")
@click.option("--every", type=click.IntRange(1), default=1, show_default=True, help="Use every N-th labeled keyframe.")
@click.option("--seg-loss", type=click.Choice(["focal", "bce"]), default="focal", show_default=True)
@click.option("--focal-alpha", type=click.FloatRange(0, 1, min_open=True, max_open=True), default=DistillConfigDefaults.focal_alpha,
              show_default=True, help="Weight of positive cells in the focal loss.")
@click.option("--lr", type=click.FloatRange(0, min_open=True), default=DistillConfigDefaults.lr, show_default=True,
              help="AdamW peak learning rate (linear warm-up, then cosine to 0).")
@click.option("--weight-decay", type=click.FloatRange(0), default=DistillConfigDefaults.weight_decay, show_default=True,
              help="AdamW weight decay.")
@click.option("--backbone", default="residual", show_default=True,
              help="'residual' (small ResNet-style CNN), 'tiny' (plain CNN), or a local transformers backbone folder.")
@click.option("--text-model", default=None, help="CLIP (or sentence-encoder) folder; default all-MiniLM-L6-v2 from its wheel.")
@click.option("--device", type=click.Choice(["cpu", "cuda"]), default="cpu", show_default=True)
@click.option("--amp", is_flag=True, help="Mixed precision (float16 with loss scaling on CUDA, bfloat16 on CPU).")
@click.option("--cache", type=click.Path(path_type=Path), default=None,
              help="Input cache folder (decoded, resized images and projected LiDAR)  [default: MODEL/cache]")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--checkpoint-every", type=click.IntRange(1), default=50, show_default=True)
@click.option("--out", type=click.Path(path_type=Path), required=True,
              help="Model folder (checkpoint.pt, best.pt, config.json, log.json, loss.png, metrics.json).")
def distill(train, val, teachers, no_bagd, base_only, iters, batch_size, accumulate, image_size, bev_resolution,
            depth_weight, iou_weight, group_iou_weight, exclusive, bagd_weight, bagd_norm, no_augment, val_every, ema, tta, top_k, every, seg_loss, focal_alpha, lr, weight_decay, backbone, text_model,
            device, amp, cache, seed, checkpoint_every, out):
    """Train the camera-only student on label runs, distilling BAGS teachers (BAGD); resumable."""
    from ovrecon.distill.student import StudentConfig
    from ovrecon.distill.train import DistillConfig, TrainingRun, expand_runs, validation_scenes
    from ovrecon.distill.train import distill as run
    from ovrecon.errors import ConfigError, OvreconError
    from ovrecon.paths import check_output_root

    try:
        train = [r for path in train for r in expand_runs(path)]
        for path in val:
            validation_scenes(path)
    except OvreconError as exc:
        raise click.BadParameter(str(exc), param_hint="--train/--val") from None
    if teachers and len(teachers) != len(train):
        raise click.BadParameter(f"{len(teachers)} teacher(s) for {len(train)} training run(s); give one per run",
                                 param_hint="--teacher")
    for path in teachers:
        if not (path / "gaussians.ply").is_file():
            raise click.BadParameter(f"{path}: no gaussians.ply (not an `ovrecon reconstruct` output)", param_hint="--teacher")
    if not teachers:
        teachers = [p / "recon" if (p / "recon" / "gaussians.ply").is_file() else None for p in train]
    out = check_output_root(out)
    defaults = LossWeights()
    weights = LossWeights(seg=defaults.seg, bagd=defaults.bagd if bagd_weight is None else bagd_weight,
                          depth=defaults.depth if depth_weight is None else depth_weight,
                          iou=defaults.iou if iou_weight is None else iou_weight,
                          group=defaults.group if group_iou_weight is None else group_iou_weight)
    try:
        student = StudentConfig(image_height=image_size[0], image_width=image_size[1], backbone=backbone,
                                bev_resolution=float(bev_resolution))
        config = DistillConfig(iters=iters, lr=lr, weight_decay=weight_decay, focal_alpha=focal_alpha, batch_size=batch_size, accumulate=accumulate, seg_loss=seg_loss,
                               weights=weights, use_bagd=not no_bagd, bagd_norm=bagd_norm, augment=not no_augment,
                               val_every=val_every, ema=ema, tta=tta, exclusive=exclusive, amp=amp, top_k=top_k, base_only=base_only, every=every,
                               text_model=text_model, device=device, seed=seed, checkpoint_every=checkpoint_every,
                               student=student)
    except ConfigError as exc:
        raise click.UsageError(str(exc)) from None
    runs = [TrainingRun(r, t) for r, t in zip(train, teachers)]
    metrics = run(runs, out, config, val=list(val) or None, cache="default" if cache is None else cache)
    click.echo(json.dumps(metrics))
