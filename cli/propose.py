"""``ovrecon propose``: class-agnostic 3D proposals for every keyframe of a scene."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ovrecon.cli.options import dataroot_option, json_option, out_option, run_directory


def _load_config(path: Path | None, sweeps: int | None):
    from ovrecon.errors import ConfigError
    from ovrecon.proposals.config import ClusterConfig

    values = {}
    if path is not None:
        import yaml

        try:
            values = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ConfigError(f"{path}: cannot read the config: {exc}") from None
        if not isinstance(values, dict):
            raise ConfigError(f"{path}: the config must be a mapping of ClusterConfig fields")
        values = values.get("cluster", values)
    _check_value_types(path, values, ClusterConfig())
    try:
        config = ClusterConfig.from_dict(values)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{path}: invalid ClusterConfig value: {exc}") from None
    return config.replace(nsweeps=sweeps) if sweeps is not None else config


def _check_value_types(path: Path, values: dict, defaults) -> None:
    """Refuse a config value whose type differs from its field's default (a string where a number belongs...)."""
    import numbers

    from ovrecon.errors import ConfigError

    for key, value in values.items():
        default = getattr(defaults, str(key), None)
        if isinstance(default, bool):
            ok = isinstance(value, bool)
        elif isinstance(default, numbers.Real):
            ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
        elif isinstance(default, tuple):
            ok = isinstance(value, (list, tuple)) and len(value) == len(default) and all(
                isinstance(v, numbers.Real) and not isinstance(v, bool) for v in value)
        elif isinstance(default, str):
            ok = isinstance(value, str)
        else:
            ok = True
        if not ok:
            raise ConfigError(f"{path}: {key}: expected {type(default).__name__} like {default!r}, got {value!r}")


@click.command()
@click.argument("scene")
@dataroot_option
@click.option("--boxes", type=click.Path(exists=True, path_type=Path), default=None,
              help="Import boxes instead of clustering: an mmdet3d info .pkl (e.g. UNION's), a nuScenes "
                   "detection-results JSON, or ovrecon proposals (a file or a proposals/ folder).")
@click.option("--sweeps", type=click.IntRange(1, 20), default=None,
              help="LiDAR sweeps aggregated per keyframe for clustering (default: the config's, 10; none older than 0.475 s).")
@click.option("--config", "config_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="YAML/JSON file of ClusterConfig fields (see docs/proposals.md).")
@out_option()
@click.option("--force", is_flag=True, help="Redo samples already proposed, and allow a changed source/config.")
@json_option
def propose(scene, dataroot, boxes, sweeps, config_path, out, force, as_json):
    """Write RUN/proposals/<sample>.json for every keyframe of SCENE.

    Without --boxes the LiDAR is clustered (ground removal, DBSCAN, closeness box fit, UNION's
    filters); with --boxes the file's boxes are moved into each keyframe's ego frame. Finished
    samples are skipped on a re-run.
    """
    from ovrecon.dataset import open_dataset
    from ovrecon.proposals.scene import propose_scene
    from ovrecon.paths import check_scene_names
    from ovrecon.run import RunDirectory

    config = _load_config(config_path, sweeps)
    opened = open_dataset(dataroot).scene(scene)
    check_scene_names(opened)
    run = RunDirectory(run_directory(out, opened.name, dataroot))
    run.check_folders()
    if boxes is None:  # clustering reads the LiDAR: non-files and files above the budget fail before the first write
        from ovrecon.dataset.lidar import check_lidar_files

        check_lidar_files([s for s in opened.samples if s.lidar.path.exists()], config.nsweeps)
    with run.lock():
        summary = propose_scene(opened, run, config, boxes=boxes, dataroot=dataroot.resolve(), force=force,
                                command=" ".join(click.get_os_args()) if hasattr(click, "get_os_args") else None)
    result = {"run": str(run.root), "scene": opened.name, "source": summary.source, "written": summary.written,
              "skipped": summary.skipped, "proposals": summary.proposals, "seconds": round(summary.seconds, 3)}
    if as_json:
        click.echo(json.dumps(result))
    else:
        click.echo(f"{opened.name}: {summary.written} sample(s) written, {summary.skipped} already done, "
                   f"{summary.proposals} proposal(s) ({summary.source}) in {summary.seconds:.1f} s -> {run.proposals_dir}")
