"""`open_dataset`: one entry point for nuScenes roots and mmdet3d info pickles."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from ovrecon.dataset.model import Scene, SceneSummary
from ovrecon.errors import DatasetError, SceneNotFoundError


@dataclass
class Dataset:
    """Scenes of a dataset on disk, each opened on demand."""

    dataroot: Path
    sources: list = field(default_factory=list)  # NuScenesTables, MMDet3DInfos or MMDet3DInfosV0

    def scenes(self) -> list[SceneSummary]:
        """Return a summary of every scene, without opening any."""
        return [s for source in self.sources for s in source.scenes()]

    def complete_keyframes(self, name: str) -> int | None:
        """Return how many keyframes of scene `name` have all their sensor files (info pickles; None elsewhere)."""
        for source in self.sources:
            if source.has_scene(name):
                count = getattr(source, "complete_keyframes", None)
                return count(name) if count is not None else None
        return None

    def scene_names(self) -> list[str]:
        return [s.name for s in self.scenes()]

    def scene(self, name: str) -> Scene:
        """Return the scene called `name`; the error lists the scenes that exist."""
        for source in self.sources:
            if source.has_scene(name):
                return source.scene(name)
        names = self.scene_names()
        shown = ", ".join(names[:10]) + (f", ... ({len(names)} in all)" if len(names) > 10 else "")
        raise SceneNotFoundError(f"{self.dataroot}: no scene '{name}'; scenes: {shown or 'none'}")

    def default_scene(self) -> str:
        """Return the name of the only scene, or raise naming those that exist."""
        names = self.scene_names()
        if len(names) == 1:
            return names[0]
        raise SceneNotFoundError(f"{self.dataroot}: holds {len(names)} scenes, name one: {', '.join(names[:10])}")


def open_dataset(dataroot: str | os.PathLike | None = None, version: str | None = None, max_sweeps: int = 10) -> Dataset:
    """Open a nuScenes root (a folder holding ``v1.0-*/``) or an mmdet3d info ``.pkl`` (v1.x or v0.x).

    Args:
        dataroot: the root or pickle; default ``$OVRECON_DATAROOT``, else the bundled ``data_samples/``.
        version: one version folder (``v1.0-mini``...) of a root holding several; default: all.
        max_sweeps: how many LiDAR sweeps (keyframe included) each sample keeps references to.
    """
    from ovrecon.dataset.mmdet3d_v0 import open_info_pickle
    from ovrecon.dataset.nuscenes import NuScenesTables

    if dataroot is None:
        dataroot = os.environ.get("OVRECON_DATAROOT") or _bundled_data_samples()
    root = Path(dataroot)
    if not root.exists():
        raise DatasetError(root, "no such file or folder")
    if root.is_file():
        if root.suffix != ".pkl":
            raise DatasetError(root, "not a dataset: expected a nuScenes root folder or an mmdet3d info .pkl")
        return Dataset(root, [open_info_pickle(root, max_sweeps=max_sweeps)])
    versions = sorted(p.name for p in root.glob("v1.0-*") if p.is_dir())
    if version is not None:
        if version not in versions:
            raise DatasetError(root / version, f"no such version folder (found: {', '.join(versions) or 'none'})")
        versions = [version]
    if not versions:
        raise DatasetError(root, "not a nuScenes root: no v1.0-* table folder inside")
    return Dataset(root, [NuScenesTables(root, v, max_sweeps=max_sweeps) for v in versions])


def _bundled_data_samples() -> Path:
    here = Path("data_samples")
    if here.is_dir():
        return here
    return Path(__file__).resolve().parents[2] / "data_samples"
