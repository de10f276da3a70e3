"""The dataset-level stages: label and reconstruct many scenes into ROOT/<scene>/, on any engine."""

from __future__ import annotations

import os
from pathlib import Path

from ovrecon.paths import inside
from ovrecon.run import RunDirectory
from ovrecon.scale.driver import StageRun, read_dataset_manifest, run_stage
from ovrecon.scale.engine import Engine, Task


def _label_finished(root: Path):
    def finished(scene: str) -> bool:
        try:
            manifest = RunDirectory(inside(root, scene, what="scene name")).read_manifest()
        except Exception:  # an unreadable manifest means: run the scene again (it rewrites it)
            return False
        return manifest.get("scene") == scene and manifest.get("stages", {}).get("label", {}).get("status") == "done"

    return finished


def label_dataset(dataset, scenes: list[str], root: str | Path, config, engine: Engine, boxes=None,
                  cluster_config=None, vocab_path=None, extra_classes=(), every: int = 1, force: bool = False,
                  command: str | None = None) -> StageRun:
    """Label every scene of `scenes` into ``root/<scene>/`` (the single-scene layout) on `engine`; return the run."""
    from ovrecon.proposals.config import ClusterConfig

    # Absolute paths in payloads: Ray workers run in their own working directory (on other nodes, too).
    root = Path(root).absolute()
    boxes = Path(boxes).absolute() if boxes else None
    vocab_path = Path(vocab_path).absolute() if vocab_path else None
    cluster_config = cluster_config or ClusterConfig()
    dataroot = os.fspath(Path(dataset.dataroot).resolve())
    stage_config = {"pipeline": config.to_dict(), "cluster": cluster_config.to_dict(),
                    "boxes": os.fspath(boxes) if boxes else None, "vocab": os.fspath(vocab_path) if vocab_path else None,
                    "classes": list(extra_classes), "every": every}
    tasks = [Task(name, {"dataroot": dataroot, "scene": name, "run": os.fspath(inside(root, name, what="scene name")),
                         "config": config, "cluster_config": cluster_config, "boxes": boxes, "vocab_path": vocab_path,
                         "extra_classes": tuple(extra_classes), "every": every, "force": force, "command": command})
             for name in scenes]
    from ovrecon.scale.tasks import label_task

    return run_stage("label", root, tasks, label_task, engine, stage_config, finished=_label_finished(root),
                     force=force, command=command, dataroot=dataroot)


def reconstruct_dataset(dataset, scenes: list[str], labels_root: str | Path, config, engine: Engine,
                        out_root: str | Path | None = None, force: bool = False,
                        command: str | None = None) -> StageRun:
    """Reconstruct every scene of ``labels_root/<scene>/`` into ``out_root/<scene>/`` (default: its ``recon/``)."""
    from ovrecon.scale.tasks import reconstruct_task

    labels_root = Path(labels_root).absolute()  # absolute for workers in other working directories
    root = Path(out_root).absolute() if out_root is not None else labels_root

    def out_of(scene: str) -> Path:
        return inside(labels_root, scene, "recon") if out_root is None else inside(root, scene, what="scene name")

    dataroot = os.fspath(Path(dataset.dataroot).resolve())
    tasks = [Task(name, {"dataroot": dataroot, "scene": name, "labels": os.fspath(inside(labels_root, name)),
                         "out": os.fspath(out_of(name)), "config": config}) for name in scenes]

    def finished(scene: str) -> bool:
        return (out_of(scene) / "metrics.json").is_file() and (out_of(scene) / "gaussians.ply").is_file()

    return run_stage("reconstruct", root, tasks, reconstruct_task, engine, config.to_dict(), finished=finished,
                     force=force, command=command, dataroot=dataroot)


def noop_dataset(scenes: list[str], root: str | Path, engine: Engine) -> StageRun:
    """Schedule one no-op task per scene (the engine's own cost, measured by bench_scale.py and the tests)."""
    from ovrecon.scale.tasks import noop_task

    return run_stage("noop", root, [Task(n, {"scene": n}) for n in scenes], noop_task, engine, {"noop": True})


__all__ = ["label_dataset", "reconstruct_dataset", "noop_dataset", "read_dataset_manifest"]
