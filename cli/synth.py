"""``ovrecon synth``: write synthetic nuScenes-format scenes with exact ground truth."""

from __future__ import annotations

import json
import re
from pathlib import Path

import click

from ovrecon.synth.catalog import SYNTH_CLASSES


def _parse_image_size(ctx, param, value):
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", value or "")
    if not match:
        raise click.BadParameter(f"expected WIDTHxHEIGHT such as 1600x900, got '{value}'", ctx=ctx, param=param)
    width, height = int(match.group(1)), int(match.group(2))
    if width < 16 or height < 16:
        raise click.BadParameter(f"image size must be at least 16x16 pixels, got {width}x{height}", ctx=ctx, param=param)
    return width, height


def _parse_classes(ctx, param, values):
    if not values:
        return SYNTH_CLASSES
    names = [n.strip() for v in values for n in v.split(",") if n.strip()]
    unknown = [n for n in names if n not in SYNTH_CLASSES]
    if unknown:
        raise click.BadParameter(
            f"unknown class {', '.join(repr(n) for n in unknown)}; choose from {', '.join(SYNTH_CLASSES)}",
            ctx=ctx, param=param)
    if not names:
        raise click.BadParameter("name at least one class", ctx=ctx, param=param)
    return tuple(dict.fromkeys(names))


@click.command("synth")
@click.argument("out", type=click.Path(path_type=Path, file_okay=False))
@click.option("--scenes", type=click.IntRange(min=1), default=1, show_default=True, help="Number of scenes.")
@click.option("--samples", type=click.IntRange(min=1), default=10, show_default=True, help="Keyframes (2 Hz) per scene.")
@click.option("--sweeps", type=click.IntRange(0, 9), default=9, show_default=True,
              help="LiDAR sweeps (20 Hz) written before each keyframe.")
@click.option("--image-size", default="1600x900", show_default=True, callback=_parse_image_size,
              help="Camera image size WIDTHxHEIGHT; intrinsics scale from 1600x900.")
@click.option("--seed", type=int, default=0, show_default=True, help="Same seed, identical output.")
@click.option("--classes", multiple=True, callback=_parse_classes, metavar="NAME[,NAME...]",
              help=f"Object classes to place (repeatable; default all): {', '.join(SYNTH_CLASSES)}.")
@click.option("--clutter", type=click.FloatRange(0, 4), default=1.0, show_default=True,
              help="Scales the street furniture (bollards, hedges, fences, bus shelters, kiosks) and the chance "
                   "of a car park with rows of parked cars, a gate and a booth; 0: the bare street.")
@click.option("--no-sensors", is_flag=True, help="Write only the tables (no LiDAR, images or gt/): fast, for index tests.")
@click.option("--version", "version", default="v1.0-mini", show_default=True, help="Name of the table folder.")
@click.option("--jpeg-quality", type=click.IntRange(1, 95), default=90, show_default=True)
@click.option("--threads", type=click.IntRange(min=0), default=0, show_default=True,
              help="Ray-casting threads (0: all cores).")
@click.option("--force", is_flag=True, help="Write into OUT even if it already holds a table folder.")
def synth(out, scenes, samples, sweeps, image_size, seed, classes, clutter, no_sensors, version, jpeg_quality, threads, force):
    """Write synthetic nuScenes-format scenes with exact ground truth into OUT.

    The tables open with the nuScenes devkit (NuScenes(version=..., dataroot=OUT)) and with
    ovrecon's reader; OUT/gt/ holds instance masks, depth maps and LiDAR point labels.
    Prints one JSON summary line on stdout.
    """
    from ovrecon.errors import ConfigError
    from ovrecon.synth import SynthConfig, generate_dataset

    if (out / version).exists() and not force:
        raise click.BadParameter(f"{out / version} already exists; pass --force to overwrite", param_hint="OUT")
    try:
        config = SynthConfig(scenes=scenes, samples=samples, sweeps=sweeps, image_width=image_size[0],
                             image_height=image_size[1], seed=seed, classes=classes, clutter=clutter,
                             sensors=not no_sensors,
                             version=version, jpeg_quality=jpeg_quality, threads=threads)
    except ConfigError as exc:
        raise click.UsageError(str(exc)) from None
    summary = generate_dataset(out, config)
    click.echo(json.dumps({"out": str(out), "scenes": len(summary.scene_names), "counts": summary.counts,
                           "seconds": round(summary.seconds, 2)}))
