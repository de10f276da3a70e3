"""``ovrecon info``: the scenes of a dataset, or the keyframes of one scene."""

from __future__ import annotations

import json

import click

from ovrecon.cli.options import dataroot_option, json_option


@click.command()
@click.argument("scene", required=False)
@dataroot_option
@json_option
def info(scene, dataroot, as_json):
    """List the scenes of a dataset, or the keyframes of SCENE.

    Without SCENE: name, number of keyframes and duration of each scene. With SCENE: token,
    timestamp, LiDAR point count, cameras and annotation count of each keyframe.
    """
    from ovrecon.dataset import open_dataset

    dataset = open_dataset(dataroot)
    if scene is None:
        rows = [
            {"scene": s.name, "token": s.token, "keyframes": s.num_samples, "duration_s": round(s.duration, 3),
             "description": s.description}
            for s in dataset.scenes()
        ]
        _emit(rows, as_json, ("scene", "keyframes", "duration_s"), f"{dataroot}: {len(rows)} scene(s)")
        return
    opened = dataset.scene(scene)
    rows = []
    for sample in opened.samples:
        points = sample.load_lidar(1)
        rows.append({
            "scene": opened.name, "index": sample.index, "token": sample.token, "timestamp": sample.timestamp,
            "lidar_points": len(points), "sweeps": len(sample.sweeps), "cameras": sorted(sample.cameras),
            "annotations": len(sample.annotations),
        })
    _emit(rows, as_json, ("index", "token", "timestamp", "lidar_points", "cameras", "annotations"),
          f"{opened.name}: {len(rows)} keyframe(s), {opened.duration:.1f} s")


def _emit(rows: list[dict], as_json: bool, columns: tuple[str, ...], title: str) -> None:
    if as_json:
        for row in rows:
            click.echo(json.dumps(row))
        return
    click.echo(title)
    cells = [[_fmt(row[c]) for c in columns] for row in rows]
    widths = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(columns)]
    click.echo("  ".join(c.ljust(w) for c, w in zip(columns, widths)))
    for r in cells:
        click.echo("  ".join(v.ljust(w) for v, w in zip(r, widths)))


def _fmt(value) -> str:
    if isinstance(value, list):
        return str(len(value))
    return str(value)
