"""``ovrecon show RUN [SAMPLE ...]``: one figure per keyframe (cameras + BEV, pseudo-labels against GT)."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("show")
@click.argument("run", type=click.Path(path_type=Path))
@click.argument("samples", nargs=-1)
@click.option("--gt", "gt", type=click.Path(exists=True, path_type=Path), default=None,
              help="Dataset holding the scene and its GT (default: the run's dataroot from its manifest).")
@click.option("--recon", type=click.Path(exists=True, file_okay=False, path_type=Path), default=None,
              help="A reconstruction of the scene whose renders to add (default: RUN/recon when it exists).")
@click.option("--out", type=click.Path(path_type=Path), default=None, help="Output folder (default: RUN/show).")
@click.option("--tile-width", type=click.IntRange(64, 4096), default=480, show_default=True,
              help="Width of each camera tile in pixels.")
@click.option("--sweeps", type=click.IntRange(1, 30), default=1, show_default=True,
              help="LiDAR sweeps aggregated in the BEV panel.")
def show(run, samples, gt, recon, out, tile_width, sweeps):
    """Draw RUN's keyframes (all, or the SAMPLE tokens / indices given): PNGs in --out, their paths on stdout.

    RUN is an `ovrecon label`, `propose` or `predict` run directory, or a reconstruction folder
    inside one (RUN/recon). Boxes are coloured by evaluate's matching: green true positive, red
    false positive, blue matched GT, orange missed GT.
    """
    from ovrecon.viz.figures import RunView, draw_keyframe, figure_name

    if out is not None and not str(out).strip():
        raise click.BadParameter("empty path", param_hint="--out")
    view = RunView(run, gt=gt, recon=recon)
    folder = out if out is not None else view.run.root / "show"
    for sample in view.select(samples):
        figure = draw_keyframe(view.keyframe(sample), tile_width, sweeps)
        click.echo(figure.write(folder / figure_name(sample)))
