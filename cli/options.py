"""Options shared by several commands, as decorators with validating callbacks."""

from __future__ import annotations

import os
from pathlib import Path

import click


def default_dataroot() -> Path:
    """Return the bundled ``data_samples/`` folder (the working directory's, else the checkout's)."""
    here = Path("data_samples")
    if here.is_dir():
        return here
    import ovrecon

    return Path(ovrecon.__file__).resolve().parents[1] / "data_samples"


def _resolve_dataroot(ctx, param, value):
    path = Path(value) if value else default_dataroot()
    if not path.exists():
        raise click.BadParameter(f"{path}: no such file or folder", ctx=ctx, param=param)
    return path


dataroot_option = click.option(
    "--dataroot",
    type=click.Path(path_type=Path),
    envvar="OVRECON_DATAROOT",
    callback=_resolve_dataroot,
    help="A nuScenes root (holding v1.0-*/) or an mmdet3d info .pkl. "
    "Default: $OVRECON_DATAROOT, else the bundled data_samples/.",
)


def _class_names(ctx, param, value, none_keyword: bool):
    if value is None:
        return None
    if none_keyword and value.strip().lower() == "none":
        return ()
    names = tuple(v.strip() for v in value.split(","))
    if not all(names):
        raise click.BadParameter(f"empty class name in {value!r}", ctx=ctx, param=param)
    if len(set(names)) != len(names):
        raise click.BadParameter(f"duplicate class names in {value!r}", ctx=ctx, param=param)
    return names


def class_names(ctx, param, value):
    """'car,stroller,...' -> a tuple of distinct class names, in order (None stays None)."""
    return _class_names(ctx, param, value, none_keyword=False)


def class_names_or_none(ctx, param, value):
    """As `class_names`, and the keyword 'none' gives the empty tuple (to empty a list-valued default)."""
    return _class_names(ctx, param, value, none_keyword=True)


json_option = click.option("--json", "as_json", is_flag=True, help="One JSON object per line on stdout.")


def _out_path(ctx, param, value):
    """--out as a Path; an empty string is refused here, since Path("") would silently mean the working directory."""
    if value is None:
        return None
    if not value.strip():
        raise click.BadParameter("empty path (name a run directory)", ctx=ctx, param=param)
    return Path(value)


def out_option(default_name: str = "runs/{scene}", help_text: str | None = None):
    return click.option(
        "--out",
        type=click.Path(),
        default=None,
        callback=_out_path,
        help=help_text or f"Run directory (default: {default_name}).",
    )


def env_flag(name: str) -> bool:
    return os.environ.get(name, "").lower() in ("1", "true", "yes")


def run_directory(out: Path | None, scene: str, dataroot: Path | None = None) -> Path:
    """Return the run directory: `out` (checked: not empty, not a file, not the dataset's folders) or ``runs/<scene>``.

    The scene name may come from the dataset's tables, so it must be a plain folder name.
    """
    from ovrecon.paths import check_output_root, inside

    if out is None:
        return inside("runs", scene, what="scene name")
    return check_output_root(out, dataroot)


# Multi-scene runs (`ovrecon label --scenes ...`, `ovrecon reconstruct --scenes ...`) ----------------

SCALE_KEYS = ("scenes", "split", "engine", "address", "max_retries", "gpus_per_worker")


def scale_options(function):
    """Add --scenes/--split/--engine/--address/--max-retries/--gpus-per-worker and pass them as one `scale` dict.

    The wrapped command receives ``scale={"scenes": None | str, ...}``; ``scale["scenes"]`` is
    None for a single-scene call, so the command's single-scene path stays as it was.
    """
    import functools

    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        scale = {key: kwargs.pop(key) for key in SCALE_KEYS}
        return function(*args, scale=scale, **kwargs)

    options = [
        click.option("--scenes", default=None, metavar="all|NAME,NAME|@FILE",
                     help="Run over many scenes: all, a comma list, or @file.txt (one name a line); "
                          "writes ROOT/<scene>/, ROOT/dataset.json and ROOT/summary.md."),
        click.option("--split", default=None, metavar="NAME",
                     help="With --scenes: keep the scenes of this nuScenes split (train, val, mini_train...; "
                          "the devkit's lists)."),
        click.option("--engine", type=click.Choice(["local", "ray"]), default="local", show_default=True,
                     help="With --scenes: a process pool on this machine (--jobs workers), or Ray."),
        click.option("--address", default=None,
                     help="With --engine ray: the cluster (auto, HOST:6379, ray://HOST:10001); default a local one."),
        click.option("--max-retries", type=click.IntRange(0), default=2, show_default=True,
                     help="With --scenes: retries of a scene whose worker died (killed, out of memory)."),
        click.option("--gpus-per-worker", type=click.FloatRange(0), default=0.0, show_default=True,
                     help="With --engine ray: GPUs each worker holds (models load once per worker)."),
    ]
    for option in reversed(options):
        wrapper = option(wrapper)
    return wrapper


def check_scale_usage(scale: dict, scene: str | None, out, extra: dict | None = None) -> None:
    """Refuse option mixes that make no sense for a multi-scene (or single-scene) call, as click usage errors."""
    if scale["scenes"] is None:
        given = [f"--{k.replace('_', '-')}" for k in ("split", "address") if scale[k] is not None]
        if scale["engine"] != "local":
            given.append("--engine")
        if given:
            raise click.UsageError(f"{', '.join(given)} need(s) --scenes (a multi-scene run)")
        return
    if scene:
        raise click.UsageError("give SCENE or --scenes, not both")
    if out is None:
        raise click.UsageError("--scenes needs --out ROOT (one run directory per scene is written inside)")
    for name, value in (extra or {}).items():
        if value:
            raise click.UsageError(f"{name} applies to a single scene; it cannot be combined with --scenes")
    if scale["engine"] != "ray" and (scale["address"] or scale["gpus_per_worker"]):
        raise click.UsageError("--address and --gpus-per-worker apply to --engine ray")
