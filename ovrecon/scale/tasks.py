"""Per-scene task functions the engines run in their workers: label, reconstruct, and a no-op.

Each takes a payload dict and returns a small JSON-able dict. They call the single-scene
library functions (`ovrecon.pipeline.scene.label_scene`, `ovrecon.splat.reconstruct.reconstruct`)
unchanged, so a scene's run directory is the same as ``ovrecon label SCENE --out ROOT/SCENE``
would leave. Workers are long-lived: the opened dataset and the built models are cached per
process (keyed by what they were built from), so SAM or CLIP weights load once per worker.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

_DATASETS: dict = {}
_MODELS: dict = {}


def _dataset(dataroot: str):
    from ovrecon.dataset import open_dataset

    if dataroot not in _DATASETS:
        _DATASETS.clear()  # one dataset per worker at a time; the index connection is small
        _DATASETS[dataroot] = open_dataset(dataroot)
    return _DATASETS[dataroot]


def _models(config, vocab_path, extra_classes):
    from ovrecon.pipeline.scene import build_models

    key = json.dumps([config.to_dict(), os.fspath(vocab_path) if vocab_path else None, list(extra_classes)],
                     sort_keys=True, default=str)
    if key not in _MODELS:
        _MODELS.clear()
        _MODELS[key] = build_models(config, vocab_path, extra_classes)
    return _MODELS[key]


def label_task(payload: dict) -> dict:
    """Label one scene into ``payload["run"]``; return its counts and the evaluation's headline figures.

    Payload keys: dataroot, scene, run, config (LabelConfig), cluster_config, boxes, vocab_path,
    extra_classes, every, force, command.
    """
    from ovrecon.pipeline.scene import label_scene

    dataset = _dataset(payload["dataroot"])
    config = payload["config"]
    models = _models(config, payload.get("vocab_path"), payload.get("extra_classes", ()))
    summary = label_scene(dataset, payload["scene"], payload["run"], config, boxes=payload.get("boxes"),
                          cluster_config=payload.get("cluster_config"), vocab_path=payload.get("vocab_path"),
                          extra_classes=payload.get("extra_classes", ()), every=payload.get("every", 1),
                          force=payload.get("force", False), command=payload.get("command"), models=models)
    labeling = summary.report["labeling"]
    return {"keyframes": labeling["keyframes"], "labeled": summary.labeled, "skipped": summary.skipped,
            "boxes": summary.boxes, "seconds_per_keyframe": labeling["seconds_per_keyframe"].get("total", 0.0),
            "evaluation": headline_evaluation(summary.report)}


def headline_evaluation(report: dict) -> dict | None:
    """Return the per-scene evaluation figures of a summary (BEV IoU base, novel, all, vehicle); None without GT."""
    iou = report.get("iou") if isinstance(report, dict) else None
    if not isinstance(iou, dict):
        return None
    return {"iou_base": iou.get("base"), "iou_novel": iou.get("novel"), "iou_all": iou.get("all"),
            "vehicle_iou": report.get("vehicle_iou")}


def reconstruct_task(payload: dict) -> dict:
    """Reconstruct one scene from its label run ``payload["labels"]`` into ``payload["out"]``; return headline metrics."""
    from ovrecon.splat.reconstruct import reconstruct

    dataset = _dataset(payload["dataroot"])
    metrics = reconstruct(dataset.scene(payload["scene"]), Path(payload["labels"]), Path(payload["out"]),
                          payload["config"])
    keep = ("psnr", "bev_iou", "gaussians", "wall_s", "iters")
    return {"keyframes": len(metrics.get("keyframes", [])), **{k: metrics[k] for k in keep if k in metrics}}


def noop_task(payload: dict) -> dict:
    """Do nothing and return the scene's name: measures the engines' own cost per task."""
    return {"scene": payload["scene"]}
