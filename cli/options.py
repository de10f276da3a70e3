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
