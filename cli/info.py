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

    Without SCENE: name, number of keyframes and duration of each scene, and for info pickles how
    many keyframes have every sensor file they name. With SCENE: token, timestamp, LiDAR point
    count, cameras, annotation count and the sensor files missing of each keyframe.
    """
    from ovrecon.dataset import open_dataset
    from ovrecon.dataset.model import missing_sensor_files

    dataset = open_dataset(dataroot)
    if scene is None:
        rows = []
        for s in dataset.scenes():
            complete = dataset.complete_keyframes(s.name)
            rows.append({"scene": s.name, "token": s.token, "keyframes": s.num_samples,
                         "duration_s": round(s.duration, 3), "description": s.description,
                         **({"complete": complete} if complete is not None else {})})
        columns = ("scene", "keyframes", "duration_s") + (("complete",) if all("complete" in r for r in rows) and rows
                                                          else ())
        _emit(rows, as_json, columns, f"{dataroot}: {len(rows)} scene(s)")
        return
    opened = dataset.scene(scene)
    rows = []
    for sample in opened.samples:
        missing = missing_sensor_files(sample)
        points = None if "LIDAR_TOP" in missing else len(sample.load_lidar(1))
        rows.append({
            "scene": opened.name, "index": sample.index, "token": sample.token, "timestamp": sample.timestamp,
            "lidar_points": points, "sweeps": len(sample.sweeps), "cameras": sorted(sample.cameras),
            "annotations": len(sample.annotations), "missing": missing,
        })
    complete = sum(not r["missing"] for r in rows)
    _emit(rows, as_json, ("index", "token", "timestamp", "lidar_points", "cameras", "annotations", "missing"),
          f"{opened.name}: {len(rows)} keyframe(s), {opened.duration:.1f} s, {complete} complete")


def _emit(rows: list[dict], as_json: bool, columns: tuple[str, ...], title: str) -> None:
    if as_json:
        for row in rows:
            click.echo(json.dumps(row))
        return
    click.echo(title)
    cells = [[_missing(row[c]) if c == "missing" else _fmt(row[c]) for c in columns] for row in rows]
    widths = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(columns)]
    click.echo("  ".join(c.ljust(w) for c, w in zip(columns, widths)))
    for r in cells:
        click.echo("  ".join(v.ljust(w) for v, w in zip(r, widths)))


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, list):
        return str(len(value)) if value else "-"
    return str(value)


def _missing(value: list[str]) -> str:
    """What a keyframe lacks, its cameras counted: ``LIDAR_TOP,6 cameras,sweeps 9/9``."""
    cams = [v for v in value if v.startswith("CAM_")]
    lidar = [v for v in value if v == "LIDAR_TOP"]
    rest = [v for v in value if not v.startswith("CAM_") and v != "LIDAR_TOP"]
    return ",".join(lidar + ([f"{len(cams)} cameras"] if len(cams) > 1 else cams) + rest) or "-"
