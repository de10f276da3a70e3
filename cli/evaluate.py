"""``ovrecon evaluate``: BEV IoU, box recall/precision and label statistics of a run against GT."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ovrecon.cli.options import json_option


def _split(ctx, param, value):
    from ovrecon.errors import InvalidValueError
    from ovrecon.evaluate import parse_split

    try:
        return parse_split(value)
    except InvalidValueError as exc:
        raise click.BadParameter(str(exc).removeprefix("--split: "), ctx=ctx, param=param) from None


def _check_complete(directory) -> None:
    """Refuse a run whose label stage wrote fewer ``boxes/`` files than it selected keyframes (deleted or unfinished)."""
    from ovrecon.errors import RunDirectoryError

    info = directory.read_manifest().get("stages", {}).get("label", {})
    total = info.get("total") if isinstance(info, dict) else None
    done = directory.samples_done("boxes")
    if isinstance(total, int) and done and len(done) < total:
        missing = sorted(set(directory.samples_done("proposals")) - set(done))
        named = f" (e.g. {missing[0]})" if missing else ""
        raise RunDirectoryError(f"{directory.root}: {total - len(done)} of {total} labeled keyframe(s) have no "
                                f"boxes/ file{named}; the score would silently leave them out. "
                                "Re-run ovrecon label on this run to finish them")


@click.command()
@click.argument("run", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--gt", "gt", type=click.Path(exists=True, path_type=Path), default=None,
              help="Dataset holding the GT (default: the run's dataroot from its manifest).")
@click.option("--split", callback=_split, default=None,
              help="Class split 'base=car,trailer;novel=truck,bus' (default: the paper's).")
@click.option("--min-visibility", type=click.IntRange(1, 4), default=2, show_default=True,
              help="Ignore cells covered only by GT boxes below this visibility token.")
@click.option("--figures", type=click.IntRange(0), default=3, show_default=True,
              help="Draw the show figures of this many worst keyframes (by vehicle IoU) and a precision/recall "
                   "plot into RUN/show/, linked from report.md (0: none).")
@json_option
def evaluate(run, gt, split, min_visibility, figures, as_json):
    """Evaluate RUN's boxes/ (labeled) or proposals/ (class-agnostic) against GT; write report.json and report.md."""
    from ovrecon.evaluate import evaluate_run
    from ovrecon.run import RunDirectory

    directory = RunDirectory(run)
    with directory.lock():
        _check_complete(directory)
        report = evaluate_run(directory, dataroot=gt, split=split, min_visibility=min_visibility, figures=figures)
    if as_json:
        click.echo(json.dumps(report))
        return
    pct = lambda v: "-" if v is None else f"{100 * v:.1f}"  # noqa: E731
    veh = report["boxes"]["vehicle"]
    click.echo(f"{report['scene']}: {report['samples']} sample(s), {report['mode']}")
    if report["mode"] in ("labeled", "raster"):
        click.echo(f"  mIoU base {pct(report['iou']['base'])}  novel {pct(report['iou']['novel'])}  all {pct(report['iou']['all'])}")
    click.echo(f"  vehicle IoU {pct(report['vehicle_iou'])}  object IoU {pct(report['object_iou'])}")
    for crit, c in veh.items():
        click.echo(f"  vehicles {crit}: recall {pct(c['recall'])}  precision {pct(c['precision'])}")
    click.echo(f"  report: {directory.report_md}")
