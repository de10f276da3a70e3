"""``ovrecon distill --train RUN[,RUN...] --out MODEL``: BAGD, the camera-only open-vocabulary student."""

from __future__ import annotations

import json
from pathlib import Path

import click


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
              help="`ovrecon label` run(s) of the training scenes (comma-separated or repeated): GT base classes, "
                   "PBL pseudo-labels for the novel ones.")
@click.option("--teacher", "teachers", multiple=True, callback=_paths,
              help="`ovrecon reconstruct` output per --train run, in the same order (default: RUN/recon where it exists).")
@click.option("--no-bagd", is_flag=True, help="Segmentation loss only (no teacher term).")
@click.option("--base-only", is_flag=True, help="Base classes from GT only: no PBL pseudo-labels for the novel classes.")
@click.option("--iters", type=click.IntRange(1, 10_000_000), default=300, show_default=True, help="Optimisation steps.")
@click.option("--image-size", callback=parse_image_size, default="224x480", show_default=True,
              help="Camera input size HEIGHTxWIDTH.")
@click.option("--bev-resolution", type=click.Choice(["0.5", "1.0"]), default="0.5", show_default=True,
              help="Student BEV cell size in metres over +-50 m (0.5: 200x200, the paper's; 1.0: 100x100, cheaper).")
@click.option("--top-k", type=click.IntRange(1, 16), default=1, show_default=True, help="Teacher Gaussians per BEV cell.")
@click.option("--every", type=click.IntRange(1), default=1, show_default=True, help="Use every N-th labeled keyframe.")
@click.option("--seg-loss", type=click.Choice(["focal", "bce"]), default="focal", show_default=True)
@click.option("--backbone", default="tiny", show_default=True,
              help="'tiny' (random-init CNN) or a local transformers backbone folder (e.g. a ResNet).")
@click.option("--text-model", default=None, help="CLIP (or sentence-encoder) folder; default all-MiniLM-L6-v2 from its wheel.")
@click.option("--device", type=click.Choice(["cpu", "cuda"]), default="cpu", show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--checkpoint-every", type=click.IntRange(1), default=50, show_default=True)
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Model folder (checkpoint.pt, config.json, log.json, loss.png).")
def distill(train, teachers, no_bagd, base_only, iters, image_size, bev_resolution, top_k, every, seg_loss, backbone,
            text_model, device, seed, checkpoint_every, out):
    """Train the camera-only student on label runs, distilling BAGS teachers (BAGD); resumable."""
    from ovrecon.distill.student import StudentConfig
    from ovrecon.distill.train import DistillConfig, TrainingRun
    from ovrecon.distill.train import distill as run
    from ovrecon.errors import ConfigError
    from ovrecon.paths import check_output_root

    for path in train:
        if not (path / "manifest.json").is_file():
            raise click.BadParameter(f"{path}: not an `ovrecon label` run (no manifest.json)", param_hint="--train")
    if teachers and len(teachers) != len(train):
        raise click.BadParameter(f"{len(teachers)} teacher(s) for {len(train)} --train run(s); give one per run",
                                 param_hint="--teacher")
    for path in teachers:
        if not (path / "gaussians.ply").is_file():
            raise click.BadParameter(f"{path}: no gaussians.ply (not an `ovrecon reconstruct` output)", param_hint="--teacher")
    if not teachers:
        teachers = [p / "recon" if (p / "recon" / "gaussians.ply").is_file() else None for p in train]
    out = check_output_root(out)
    try:
        student = StudentConfig(image_height=image_size[0], image_width=image_size[1], backbone=backbone,
                                bev_resolution=float(bev_resolution))
        config = DistillConfig(iters=iters, seg_loss=seg_loss, use_bagd=not no_bagd, top_k=top_k, base_only=base_only,
                               every=every, text_model=text_model, device=device, seed=seed,
                               checkpoint_every=checkpoint_every, student=student)
    except ConfigError as exc:
        raise click.UsageError(str(exc)) from None
    runs = [TrainingRun(r, t) for r, t in zip(train, teachers)]
    metrics = run(runs, out, config)
    click.echo(json.dumps(metrics))
