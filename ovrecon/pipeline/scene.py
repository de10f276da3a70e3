"""Label a whole scene into a run directory: resumable, atomic, optionally in worker processes.

Per keyframe the files are written in a fixed order, each atomically: ``masks/<sample>/*.png``,
``bev/<sample>.npz`` and ``.png``, ``export/cvt/<scene>/``, ``export/gaussianlss/<scene>/``, ``stats/<sample>.json``,
``embeddings/<sample>.npz`` (clip classifiers only) and last ``boxes/<sample>.json``, which marks the keyframe done. The per-scene index files
``export/cvt/<scene>.json`` and ``export/gaussianlss/<scene>.json`` are written after the keyframes. A run killed at any moment
leaves whole files only; the re-run redoes the keyframes without ``boxes/`` and, since every
step is deterministic, gives the same bytes as an uninterrupted run.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ovrecon.atomic import write_json, write_png
from ovrecon.errors import InvalidValueError, MissingFileError, RunDirectoryError, SceneNotFoundError
from ovrecon.pipeline.config import LabelConfig
from ovrecon.dataset.lidar import check_lidar_files
from ovrecon.images import check_camera_images
from ovrecon.lock import holding_lock
from ovrecon.paths import check_scene_names, safe_name
from ovrecon.run import RunDirectory

log = logging.getLogger(__name__)
STAGE = "label"


@dataclass(frozen=True)
class LabelSummary:
    """What `label_scene` did."""

    run: Path
    labeled: int
    skipped: int
    boxes: int
    seconds: float
    report: dict


def select_samples(scene, every: int = 1, samples: str | None = None):
    """Return the keyframes of `scene` to label: those named in `samples` (default all), every `every`-th.

    `samples` is a comma-separated list of tokens, indices and index ranges (``0,3-5,abc...``).
    Indices are checked against the scene's keyframe count before any range is expanded, so a
    typo such as ``0-3000000000`` is refused at once; a selection of no keyframe is an error.
    """
    chosen = list(scene.samples)
    n = len(scene.samples)
    if samples:
        picked = set()
        for part in (p.strip() for p in samples.split(",") if p.strip()):
            if part.isdigit():
                a = b = int(part)
            elif "-" in part and all(x.isdigit() for x in part.split("-", 1)):
                a, b = (int(x) for x in part.split("-", 1))
                if a > b:
                    raise InvalidValueError(f"--samples: range {part} is empty (start after end)")
            else:
                picked.add(scene.sample(part).index)
                continue
            if b >= n:
                raise SceneNotFoundError(f"scene {scene.name} has {n} keyframes; no index {a if a >= n else b}")
            picked.update(range(a, b + 1))
        chosen = [scene.samples[i] for i in sorted(picked)]
    chosen = chosen[:: max(1, int(every))]
    if not chosen:
        raise InvalidValueError(f"scene {scene.name}: no keyframe selected (it has {n})")
    return chosen


def build_models(config: LabelConfig, vocab_path=None, extra_classes=()):
    """Return (segmenter, classifier, vocabulary) for `config`."""
    from ovrecon.classify import get_classifier
    from ovrecon.segment import get_segmenter
    from ovrecon.vocab import Vocabulary

    vocab = Vocabulary.load(vocab_path, extra_classes=tuple(extra_classes))
    return (get_segmenter(config.segmenter, **config.segmenter_options),
            get_classifier(config.classifier, **config.classifier_options), vocab)


# Worker state: models are built once per process.
_WORKER: dict = {}


def _init_worker(config_dict, vocab_path, extra_classes, run_root, parent_pid=None):
    from ovrecon.workers import exit_with_parent

    if parent_pid is not None:
        exit_with_parent(parent_pid)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    config = LabelConfig.from_dict(config_dict)
    _WORKER.update(config=config, models=build_models(config, vocab_path, extra_classes), run=RunDirectory(run_root))


def _label_one(sample):
    return label_and_write(sample, _WORKER["run"], _WORKER["models"], _WORKER["config"])


def label_and_write(sample, run: RunDirectory, models, config: LabelConfig) -> dict:
    """Label one keyframe from its proposals in `run` and write all its outputs; return its stats."""
    from ovrecon.bev.export import export_sample
    from ovrecon.labels import write_labeled_boxes
    from ovrecon.pipeline.label import label_sample
    from ovrecon.proposals.model import read_proposals

    segmenter, classifier, vocab = models
    proposals = list(read_proposals(run.proposal_path(sample.token)).proposals)
    result = label_sample(sample, proposals, segmenter, classifier, vocab, config)
    for channel, mask in result.masks.items():
        write_png(run.sample_folder("masks", sample.token, f"{safe_name(channel, 'camera channel')}.png"), mask)
    export_sample(run, sample, result.boxes, vocab.names, raster_rule=config.raster_rule)
    stats = result.report()
    write_json(run.sample_folder("stats", f"{safe_name(sample.token, 'sample token')}.json"), stats)
    _write_embeddings(run, sample.token, result, classifier, vocab)
    write_labeled_boxes(run.boxes_path(sample.token), sample.token, result.boxes)  # last: marks the keyframe done
    return stats


def _write_embeddings(run: RunDirectory, token: str, result, classifier, vocab) -> None:
    """Write ``embeddings/<sample>.npz`` (Lang-BAGS' instance features) when the classifier gave image embeddings."""
    from ovrecon.lang.embeddings import EMBEDDINGS_FOLDER, clip_backend, write_instance_embeddings

    backend = clip_backend(classifier)
    if backend is None:
        return
    index = sorted(result.embeddings)
    dim = backend.model.config.projection_dim
    embedding = np.stack([result.embeddings[k] for k in index]) if index else np.zeros((0, dim), np.float32)
    write_instance_embeddings(run.sample_folder(EMBEDDINGS_FOLDER, f"{safe_name(token, 'sample token')}.npz"), index,
                              embedding, backend.text_embeddings(vocab), vocab.names)


def _records_failure(function):
    """Decorate `label_scene` so that an error leaves ``stages.label.status = "failed"`` (and the message), not "running"."""
    import functools
    import inspect

    signature = inspect.signature(function)

    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        try:
            return function(*args, **kwargs)
        except Exception as exc:
            run = RunDirectory(signature.bind(*args, **kwargs).arguments["run_root"])
            try:
                if run.read_manifest().get("stages", {}).get(STAGE, {}).get("status") == "running":
                    run.update_manifest(stage=STAGE, stage_info={"status": "failed",
                                                                 "error": " ".join(str(exc).split())[:300]})
            except Exception:  # the error being reported matters more than the manifest
                log.debug("could not record the failure in %s", run.manifest_path, exc_info=True)
            raise

    return wrapper


def _cluster_sweeps(cluster_config) -> int:
    """Return how many sweeps LiDAR clustering reads with `cluster_config` (its default when None)."""
    if cluster_config is None:
        from ovrecon.proposals.config import ClusterConfig

        cluster_config = ClusterConfig()
    return cluster_config.nsweeps


def _with_sensor_files(scene_name: str, chosen: list, lidar_needed: bool) -> list:
    """The keyframes `label` can process: with a LiDAR file, or camera images and imported boxes.

    A keyframe without images is named from its LiDAR alone (`label_sample`); one without LiDAR
    needs imported boxes. The others are skipped with one warning line (v0.x infos name many files
    a copy lacks); a keyframe with some of its images is kept, and the missing image is then an
    error, as before.
    """
    from ovrecon.dataset.model import warn_skipped, with_present_sweeps

    usable, skipped = [], []
    for sample in chosen:
        has_images = any(image.path.exists() for image in sample.cameras.values())
        if not has_images and not sample.lidar.path.exists():
            skipped.append((sample, "its LiDAR file and every camera image"))
        elif lidar_needed and not sample.lidar.path.exists():
            skipped.append((sample, f"LiDAR file {sample.lidar.path} (give --boxes to label from images alone)"))
        else:
            usable.append(with_present_sweeps(sample) if sample.lidar.path.exists() else sample)
    warn_skipped(log, "label", scene_name, skipped, len(chosen))
    if chosen and not usable:
        raise MissingFileError(chosen[0].lidar.path.parent, f"no keyframe of scene {scene_name} has the sensor files "
                                                            "label needs (LiDAR, or camera images with --boxes)")
    return usable


@holding_lock("run_root")
@_records_failure
def label_scene(dataset, scene_name: str, run_root, config: LabelConfig = LabelConfig(), boxes=None,
                cluster_config=None, vocab_path=None, extra_classes=(), every: int = 1, samples: str | None = None,
                jobs: int = 1, force: bool = False, command: str | None = None, models=None) -> LabelSummary:
    """Label the keyframes of a scene into the run directory `run_root`; return a summary.

    Proposals come from `boxes` (imported) or LiDAR clustering with `cluster_config`; they are
    written to ``proposals/`` first (reused on re-runs). Keyframes already labeled are skipped
    unless `force`. A run directory of another scene is refused. `models` is the
    (segmenter, classifier, vocabulary) triple of `build_models` when the caller already built
    it for this config and vocabulary (a multi-scene worker's cache); default: built here.
    """
    from ovrecon.bev.export import export_results, export_scene_index
    from ovrecon.labels import read_labeled_boxes
    from ovrecon.progress import progress
    from ovrecon.proposals.scene import propose_scene

    scene = dataset.scene(scene_name)
    run = RunDirectory(run_root)
    manifest = run.read_manifest()
    if manifest.get("scene") not in (None, scene.name):
        raise RunDirectoryError(f"{run.root}: run directory holds scene '{manifest['scene']}', not '{scene.name}'")
    previous = run.stage_config(STAGE)
    stage_config = {"pipeline": config.to_dict(), "vocab": os.fspath(vocab_path) if vocab_path else None,
                    "classes": list(extra_classes)}
    changed = previous is not None and {k: previous.get(k) for k in stage_config} != stage_config
    if changed and run.samples_done("boxes") and not force:
        raise RunDirectoryError(f"{run.root}: labeled before with another configuration; use --force or another --out")
    chosen = select_samples(scene, every, samples)
    chosen = _with_sensor_files(scene.name, chosen, lidar_needed=boxes is None)
    check_scene_names(scene, chosen)
    check_camera_images([s for s in chosen if any(im.path.exists() for im in s.cameras.values())])
    check_lidar_files([s for s in chosen if s.lidar.path.exists()], max(config.nsweeps, 1 if boxes is not None else _cluster_sweeps(cluster_config)))
    run.check_folders()
    subset = replace(scene, samples=tuple(chosen))
    if models is None:
        models = build_models(config, vocab_path, extra_classes)  # bad options fail before the first write
    propose_scene(subset, run, cluster_config, boxes=boxes, dataroot=dataset.dataroot, force=force, command=command,
                  vocab=models[2])

    run.update_manifest(stage=STAGE, config={**stage_config, "vocabulary": models[2].to_dict(),
                                             "segmenter_resolved": models[0].config(),
                                             "classifier_resolved": models[1].config()},
                        stage_info={"status": "running", "total": len(chosen)})
    todo = [s for s in chosen if force or not run.is_done(s.token, "boxes")]
    start = time.perf_counter()
    bar = progress(total=len(todo), desc=f"label {scene.name}", unit="keyframe")
    if jobs > 1 and len(todo) > 1:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        with ctx.Pool(min(jobs, len(todo)), initializer=_init_worker,
                      initargs=(config.to_dict(), vocab_path, tuple(extra_classes), os.fspath(run.root),
                                os.getpid())) as pool:
            for _ in pool.imap_unordered(_label_one, todo):
                bar.update()
    else:
        for sample in todo:
            label_and_write(sample, run, models, config)
            bar.update()
    bar.close()
    seconds = time.perf_counter() - start

    export_results(run, subset)
    export_scene_index(run, scene, dataroot=dataset.dataroot)  # every keyframe labeled so far, not only this call's
    evaluation = None
    if all(s.has_annotations for s in chosen):
        from ovrecon.evaluate import evaluate_run

        evaluation = evaluate_run(run, scene=subset)
    report = scene_report(run, chosen, seconds, len(todo), evaluation)
    run.update_manifest(stage=STAGE, stage_info={"status": "done", "total": len(chosen), "labeled": len(todo),
                                                 "skipped": len(chosen) - len(todo), "seconds": round(seconds, 3)})
    n_boxes = sum(len(read_labeled_boxes(run.boxes_path(s.token))[1]) for s in chosen)
    return LabelSummary(run.root, len(todo), len(chosen) - len(todo), n_boxes, seconds, report)


def scene_report(run: RunDirectory, samples, seconds: float, labeled: int, evaluation: dict | None = None) -> dict:
    """Write ``report.json`` and ``report.md``: labeling counts, pruning, timings, evaluation; return the report."""
    from ovrecon.atomic import write_text
    from ovrecon.evaluate import report_markdown

    counts, labels, timing = Counter(), Counter(), Counter()
    for s in samples:
        stats = json.loads((run.root / "stats" / f"{s.token}.json").read_text())
        counts.update(stats["counts"])
        labels.update(stats["labels"])
        timing.update(stats["seconds"])
    n = max(1, len(samples))
    labeling = {
        "keyframes": len(samples), "labeled_this_run": labeled, "wall_seconds": round(seconds, 3),
        "counts": dict(counts), "labels": dict(sorted(labels.items())),
        "seconds_per_keyframe": {k: round(v / n, 4) for k, v in timing.items()},
    }
    report = {**(evaluation or {}), "labeling": labeling}
    write_json(run.report_json, report)
    lines = ["# Labeling report", "", f"Keyframes: {len(samples)} (labeled in this run: {labeled})", "",
             "| proposals and pruning | count |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in counts.items()]
    lines += ["", "| label | boxes |", "|---|---|"] + [f"| {k} | {v} |" for k, v in sorted(labels.items())]
    lines += ["", "| step | seconds per keyframe |", "|---|---|"]
    lines += [f"| {k} | {v / n:.3f} |" for k, v in timing.items()]
    if evaluation:
        lines += ["", report_markdown(evaluation, "Evaluation against ground truth")]
    write_text(run.report_md, "\n".join(lines) + "\n")
    return report
