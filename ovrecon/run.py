"""The run directory: where every stage reads its inputs and leaves its outputs.

Convention:
    Layout (DESIGN.md)::

        RUN/manifest.json            {"command", "config", "versions", "dataroot", "scene", "stages"}
        RUN/proposals/<sample>.json  RUN/boxes/<sample>.json   RUN/bev/<sample>.npz|.png
        RUN/masks/<sample>/<CAM>.png RUN/export/               RUN/report.json, RUN/report.md

    ``manifest["stages"][<stage>]`` is a dict with at least ``"status"`` (``"running"`` or
    ``"done"``); ``manifest["config"][<stage>]`` the resolved config that stage ran with.
    Every write is atomic (temporary file + rename), so an interrupted stage leaves either a
    whole per-sample file or none, and `RunDirectory.is_done` can skip finished samples.
"""

from __future__ import annotations

import json
import os
import platform
import sys
from pathlib import Path

from ovrecon.atomic import write_json
from ovrecon.errors import CorruptFileError, RunDirectoryError
from ovrecon.paths import check_no_symlink, inside, safe_name

# Per-sample output file of each stage, relative to the run root.
STAGE_FILES = {
    "proposals": "proposals/{sample}.json",
    "boxes": "boxes/{sample}.json",
    "bev": "bev/{sample}.npz",
    "masks": "masks/{sample}",
}


def package_versions(names=("ovrecon", "numpy", "scipy", "open3d", "scikit-learn", "torch")) -> dict:
    """Return {package: version} of the installed packages among `names` (missing ones left out)."""
    from importlib.metadata import PackageNotFoundError, version

    found = {"python": platform.python_version()}
    for name in names:
        for dist in (name, f"{name}-cpu"):
            try:
                found[name] = version(dist)
                break
            except PackageNotFoundError:
                continue
    return found


class RunDirectory:
    """A run directory's paths and its manifest (read and updated atomically)."""

    def __init__(self, root: str | os.PathLike):
        if not os.fspath(root).strip():
            raise RunDirectoryError("run directory: empty path (name a folder)")
        self.root = Path(root)
        if self.root.exists() and not self.root.is_dir():
            raise RunDirectoryError(f"{self.root}: run directory path exists and is not a folder")

    # Paths -------------------------------------------------------------------------------
    @property
    def manifest_path(self) -> Path:
        return self.root / "manifest.json"

    @property
    def proposals_dir(self) -> Path:
        return check_no_symlink(self.root, "proposals")

    @property
    def boxes_dir(self) -> Path:
        return check_no_symlink(self.root, "boxes")

    @property
    def bev_dir(self) -> Path:
        return check_no_symlink(self.root, "bev")

    @property
    def masks_dir(self) -> Path:
        return check_no_symlink(self.root, "masks")

    @property
    def export_dir(self) -> Path:
        return check_no_symlink(self.root, "export")

    @property
    def report_json(self) -> Path:
        return self.root / "report.json"

    @property
    def report_md(self) -> Path:
        return self.root / "report.md"

    def stage_path(self, stage: str, sample_token: str) -> Path:
        """Return the per-sample output path of `stage` (one of STAGE_FILES)."""
        if stage not in STAGE_FILES:
            raise RunDirectoryError(f"unknown stage '{stage}' (known: {', '.join(STAGE_FILES)})")
        folder, name = STAGE_FILES[stage].split("/")
        return inside(self.root, folder, name.format(sample=safe_name(sample_token, "sample token")))

    def sample_folder(self, folder: str, *parts: str) -> Path:
        """Return ``RUN/folder/parts...``, each part checked to be a plain file name (`ovrecon.paths.inside`)."""
        return inside(self.root, folder, *parts)

    def proposal_path(self, sample_token: str) -> Path:
        return self.stage_path("proposals", sample_token)

    def boxes_path(self, sample_token: str) -> Path:
        return self.stage_path("boxes", sample_token)

    def bev_path(self, sample_token: str) -> Path:
        return self.stage_path("bev", sample_token)

    def is_done(self, sample_token: str, stage: str = "proposals") -> bool:
        """Return whether `stage` already left its output for `sample_token` (a whole file: writes are atomic)."""
        return self.stage_path(stage, sample_token).exists()

    def samples_done(self, stage: str) -> list[str]:
        """Return the sample tokens with a finished output of `stage`, sorted."""
        pattern = Path(STAGE_FILES[stage])
        folder = self.root / pattern.parent
        if not folder.is_dir():
            return []
        suffix = pattern.suffix
        return sorted(p.name[: len(p.name) - len(suffix)] if suffix else p.name
                      for p in folder.iterdir() if not p.name.startswith(".") and (not suffix or p.name.endswith(suffix)))

    # Manifest ----------------------------------------------------------------------------
    def read_manifest(self) -> dict:
        """Return the manifest, or {} when the run has none yet."""
        if not self.manifest_path.is_file():
            return {}
        try:
            data = json.loads(self.manifest_path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
            raise CorruptFileError(self.manifest_path, f"invalid JSON: {exc}") from None
        except OSError as exc:
            raise CorruptFileError(self.manifest_path, f"cannot read: {exc.strerror or exc}") from None
        if not isinstance(data, dict):
            raise CorruptFileError(self.manifest_path, "manifest is not a JSON object")
        return data

    def update_manifest(self, *, stage: str | None = None, stage_info: dict | None = None,
                        config: dict | None = None, **fields) -> dict:
        """Merge `fields` (top level), `config` (under config[stage]) and `stage_info` (under stages[stage]); return the manifest.

        Top-level fields replace; ``stages[stage]`` and ``config[stage]`` are merged key by
        key so that stages written by other commands survive. The write is atomic.
        """
        manifest = self.read_manifest()
        manifest.update({k: v for k, v in fields.items() if v is not None})
        if stage is not None:
            if config is not None:
                manifest.setdefault("config", {})[stage] = config
            if stage_info is not None:
                manifest.setdefault("stages", {}).setdefault(stage, {}).update(stage_info)
        manifest.setdefault("versions", package_versions())
        self.root.mkdir(parents=True, exist_ok=True)
        write_json(self.manifest_path, manifest)
        return manifest

    def start(self, command: str | None = None, **fields) -> dict:
        """Record the command line (default: sys.argv) and top-level fields; return the manifest.

        A ``dataroot`` is recorded as an absolute path, so `distill`, `evaluate` and `reconstruct`
        find the dataset from any working directory.
        """
        if fields.get("dataroot") is not None:
            fields["dataroot"] = os.path.abspath(os.fspath(fields["dataroot"]))
        return self.update_manifest(command=command or " ".join(sys.argv), versions=package_versions(), **fields)

    def check_folders(self) -> None:
        """Refuse a run directory whose stage folders are symbolic links (writes would land where they point)."""
        for folder in (*{f.split("/")[0] for f in STAGE_FILES.values()}, "export", "stats", "recon"):
            check_no_symlink(self.root, folder)

    def lock(self):
        """Return a context manager holding this run directory's exclusive lock (`ovrecon.lock.locked`)."""
        from ovrecon.lock import locked

        return locked(self.root)

    def stage_config(self, stage: str) -> dict | None:
        """Return the config a stage ran with, or None."""
        return self.read_manifest().get("config", {}).get(stage)

    def __repr__(self) -> str:
        return f"RunDirectory('{self.root}')"
