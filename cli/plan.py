"""``ovrecon plan``: how big a dataset run is and how long it takes on N workers, before starting it."""

from __future__ import annotations

from pathlib import Path

import click

from ovrecon.cli.options import dataroot_option, json_option


def _parse_costs(ctx, param, values):
    """STAGE=SECONDS pairs -> {stage: (seconds, "given")}."""
    import math

    out = {}
    for item in values:
        stage, sep, value = item.partition("=")
        try:
            seconds = float(value)
        except ValueError:
            seconds = float("nan")
        if not sep or not stage.strip() or not math.isfinite(seconds) or seconds < 0:
            raise click.BadParameter(f"expected STAGE=SECONDS (seconds >= 0), got '{item}'", ctx=ctx, param=param)
        out[stage.strip()] = (seconds, "given (--cost)")
    return out


def _parse_stages(ctx, param, value):
    from ovrecon.scale.plan import PER_KEYFRAME

    names = tuple(s.strip() for s in value.split(",") if s.strip())
    unknown = [s for s in names if s not in PER_KEYFRAME]
    if not names or unknown:
        raise click.BadParameter(f"expected stages among {', '.join(PER_KEYFRAME)}, got '{value}'", ctx=ctx, param=param)
    return names


@click.command("plan")
@click.option("--scenes", default="all", show_default=True, metavar="all|NAME,NAME|@FILE", help="Scenes to plan for.")
@click.option("--split", default=None, metavar="NAME", help="Keep the scenes of this nuScenes split (devkit lists).")
@dataroot_option
@click.option("--every", type=click.IntRange(1), default=1, show_default=True, help="Every N-th keyframe (as label).")
@click.option("--workers", type=click.IntRange(1), default=1, show_default=True, help="Parallel workers (--jobs).")
@click.option("--stages", default="label,reconstruct", show_default=True, callback=_parse_stages,
              help="Stages to estimate (label: cost per keyframe; reconstruct: per scene).")
@click.option("--costs", "costs_from", multiple=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="Measure costs from an earlier run: a --scenes ROOT (dataset.json) or one run directory.")
@click.option("--cost", "costs", multiple=True, callback=_parse_costs, metavar="STAGE=SECONDS",
              help="Give a cost directly, e.g. label=2.5 (seconds per keyframe), reconstruct=300 (per scene).")
@json_option
def plan(scenes, split, dataroot, every, workers, stages, costs_from, costs, as_json):
    """Count the scenes and keyframes of a dataset run and estimate each stage's time on WORKERS.

    Opens only the dataset's index (no scene is read), so it answers in seconds for a full
    trainval table set. Costs come from an earlier, smaller run (--costs) or --cost.
    """
    from ovrecon.cli.many import echo_plan
    from ovrecon.dataset import open_dataset
    from ovrecon.scale.scenes import select_scenes

    dataset = open_dataset(dataroot)
    names = select_scenes(dataset.scene_names(), scenes, split, dataset.dataroot)
    echo_plan(dataset, names, every, workers, stages, costs_from=costs_from, costs=costs, as_json=as_json)
