"""Student inference: the library function behind ``ovrecon predict``.

Convention:
    Each keyframe of the scene gets ``RUN/bev/<sample>.npz`` (and a PNG preview) in the
    run-directory format on the DESIGN.md grid (logits bilinearly resampled to it when the
    student's grid differs): labels [K, 200, 200] = sigmoid(logits) >= the checkpoint's threshold
    (chosen on the validation scenes by `ovrecon.distill.train.validate`, 0.5 without them;
    `threshold` overrides), except for the checkpoint's exclusive classes (the vehicles by
    default), which share one decision per cell at the checkpoint's group threshold
    (`decode_labels`); instance and visibility zero (a segmentation has neither); and
    ``scores`` [K, 200, 200] uint8 = round(255 * sigmoid) for threshold-free measures
    (`ovrecon.bev.export.read_bev_npz` ignores it). The class embeddings cached in the checkpoint
    are used for its own classes; other class names are embedded with the checkpoint's text
    encoder (or `text_model`). Keyframes already predicted are skipped unless `force`, and those
    that lack a camera image are skipped with one warning line (`_with_camera_images`).
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np

from ovrecon.errors import ConfigError

log = logging.getLogger(__name__)


def class_embeddings_for(state: dict, classes, text_model=None) -> np.ndarray:
    """Return unit embeddings [K, D] of `classes`: cached in the checkpoint where possible, else encoded."""
    from ovrecon.distill.train import center_embeddings, embed_classes

    cached = {name: state["embeddings"][i].numpy() for i, name in enumerate(state["classes"])}
    missing = [c for c in classes if c not in cached]
    if missing:
        from ovrecon.lang.text import load_text_encoder

        text = dict(state["text"])
        source = text_model
        if source is None:  # the training encoder: its folder, or the wheel's MiniLM when that folder moved
            stored = text.get("source")
            source = stored if stored and Path(stored).is_dir() else None
            if source is None and text.get("name") != "minilm":
                raise ConfigError(f"the student's text encoder folder {stored} is gone; pass --text-model DIR "
                                  f"(a {text.get('name')} encoder of dimension {text.get('dim')})")
        encoder = load_text_encoder(source)
        if int(encoder.dim) != int(text.get("dim", encoder.dim)):
            raise ConfigError(f"text encoder {encoder.source}: dimension {encoder.dim}, the student was trained "
                              f"with {text.get('dim')} ({text.get('name')}, {text.get('source')})")
        mean = state.get("text_mean")
        rows = center_embeddings(embed_classes(encoder, missing), None if mean is None else mean.numpy())
        for name, row in zip(missing, rows):
            cached[name] = row
    return np.stack([cached[c] for c in classes]).astype(np.float32)


TTA_MIRRORS = (None, (-1.0, 1.0), (1.0, -1.0), (-1.0, -1.0))  # BEV mirrors of the flip test-time augmentation


def tta_logits(student, images, cameras, embeddings):
    """Return the student's logits [K, S, S] averaged over the four BEV mirrors (identity, x, y, both).

    Each mirror R = diag(+-1, +-1, 1) is applied to the rays (the training BDA), and its output is
    mapped back cell by cell (a mirror of the centred grid permutes its cells exactly), so the four
    views are aligned before averaging. Costs four forward passes, run as one batch.
    """
    import torch

    from ovrecon.distill.data import nearest_source_cells
    from ovrecon.distill.train import _grid

    grid = _grid(student.config)
    mirrors = [None if m is None else np.diag([m[0], m[1], 1.0]) for m in TTA_MIRRORS]
    outs = student.forward_batch(images[None].expand(len(mirrors), *images.shape), [cameras] * len(mirrors),
                                 embeddings, bev_transforms=mirrors)
    total = torch.zeros_like(outs[0].logits, dtype=torch.float32)
    for R, out in zip(mirrors, outs):
        logits = out.logits.float()
        if R is not None:  # augmented cell c' shows source cell src[c']: put it back there
            src = torch.as_tensor(nearest_source_cells(grid, grid, R).reshape(-1), device=logits.device)
            back = torch.empty_like(logits).reshape(logits.shape[0], -1)
            back[:, src] = logits.reshape(logits.shape[0], -1)
            logits = back.reshape(logits.shape)
        total += logits
    return total / len(mirrors)


def decode_labels(probs: np.ndarray, classes, threshold: float, exclusive=(), group_threshold: float | None = None
                  ) -> np.ndarray:
    """Return labels [K, S, S] uint8 of class probabilities [K, S, S]: p >= `threshold` per class, except the
    classes of `exclusive` among `classes`, which share one decision.

    The exclusive classes exclude each other (a BEV cell holds one vehicle, a car or a truck, not
    both), so the probability that a cell holds one of them is the sum of theirs: the cell is
    labeled where that sum reaches `group_threshold` (default `threshold`), with the most
    probable of them (ties: the first). A miscalibrated student's sum may exceed 1, so its
    calibrated threshold may too (`ovrecon.distill.train.validate`).

    A cell whose evidence is split between car and truck at 0.3 each is a vehicle at 0.5, where
    independent thresholds label it nothing. With fewer than two exclusive classes present this
    is the independent rule. Vocabularies whose names overlap (car and vehicle) should not list
    both as exclusive.
    """
    probs = np.asarray(probs)
    labels = (probs >= threshold).astype(np.uint8)
    members = [k for k, name in enumerate(classes) if name in set(exclusive)]
    if len(members) >= 2:
        group = probs[members]
        held = group.sum(axis=0) >= (threshold if group_threshold is None else group_threshold)
        best = group.argmax(axis=0)
        for i, k in enumerate(members):
            labels[k] = (held & (best == i)).astype(np.uint8)
    return labels


def predict_raster(student, images, cameras, embeddings, classes, grid=None, threshold: float = 0.5,
                   tta: bool = False, exclusive=(), group_threshold: float | None = None):
    """Return (`BEVRaster` of the labels on `grid`, probabilities [K, S, S]) of one sample (no gradient).

    The labels are `decode_labels` of the probabilities at `threshold` with the `exclusive`
    classes (their sum at `group_threshold`, default `threshold`). `grid` defaults to DESIGN.md's
    200 x 200; a student on another grid has its logits resampled bilinearly to it first. `tta`
    averages the logits over the four BEV mirrors (`tta_logits`). Instance and visibility are zero
    (a segmentation has neither).
    """
    import torch
    import torch.nn.functional as F

    from ovrecon.bev.rasterize import BEVRaster
    from ovrecon.geometry import BEVGrid

    grid = grid or BEVGrid()
    with torch.no_grad():
        logits = tta_logits(student, images, cameras, embeddings) if tta else student(images, cameras, embeddings).logits.float()
        if logits.shape[-1] != grid.size:
            logits = F.interpolate(logits[None], size=grid.shape, mode="bilinear", align_corners=False)[0]
        probs = torch.sigmoid(logits).cpu().numpy()
    labels = decode_labels(probs, classes, threshold, exclusive, group_threshold)
    raster = BEVRaster(labels, np.zeros(grid.shape, np.int32), np.zeros(grid.shape, np.uint8), tuple(classes), grid)
    return raster, probs


def _with_camera_images(scene_name: str, samples: list) -> tuple[list, int]:
    """Return the keyframes whose every camera image is on disk, and how many others were skipped.

    The student sees all of a keyframe's cameras at once, so a keyframe that lacks one (v0.x
    infos name files a copy often lacks; a LiDAR-only keyframe lacks them all) is skipped with
    one warning line; a scene where none is left is a one-line error.
    """
    from ovrecon.dataset.model import warn_skipped
    from ovrecon.errors import MissingFileError

    usable, skipped = [], []
    for sample in samples:
        absent = [channel for channel, image in sample.cameras.items() if not image.path.exists()]
        if not sample.cameras:
            skipped.append((sample, "camera records"))
        elif len(absent) == len(sample.cameras):
            skipped.append((sample, "every camera image"))
        elif absent:
            skipped.append((sample, f"camera image(s) {','.join(absent)}"))
        else:
            usable.append(sample)
    if samples and not usable:
        first = next(iter(samples[0].cameras.values()), None)
        raise MissingFileError(first.path.parent.parent if first is not None else scene_name,
                               f"no keyframe of scene {scene_name} has the camera images predict needs")
    warn_skipped(log, "predict", scene_name, skipped, len(samples))
    return usable, len(skipped)


def predict_scene(model: str | Path, scene, out, classes=None, text_model=None, device: str = "cpu",
                  samples=None, force: bool = False, command: str | None = None, dataroot=None,
                  threshold: float | None = None, tta: bool | None = None, exclusive=None,
                  group_threshold: float | None = None) -> dict:
    """Write the student's BEV rasters of `scene` into the run directory `out`; return a summary.

    Args:
        model: a `distill` output folder or its checkpoint.pt.
        scene: the dataset `Scene`.
        out: run directory (created).
        classes: class names to predict (default: the checkpoint's training classes).
        samples: keyframe tokens to predict (default: all).
        threshold: probability threshold of the labels (default: the checkpoint's calibrated one).
        group_threshold: threshold of the exclusive classes' summed probability (default: the
            checkpoint's calibrated one; its `threshold` for checkpoints from before it).
        tta: average over the four BEV mirrors (`tta_logits`; default: as the checkpoint's validation
            did, so its calibrated threshold fits; off for checkpoints from before the option).
        exclusive: class names decoded as mutually exclusive (`decode_labels`; default: the
            checkpoint's, with which its threshold was calibrated; none for checkpoints from
            before the option).
    """
    import torch

    from ovrecon.atomic import write_npz
    from ovrecon.bev.export import write_bev_preview
    from ovrecon.distill.data import load_student_input
    from ovrecon.distill.train import MAX_GROUP_THRESHOLD, build_student, checkpoint_config, load_checkpoint
    from ovrecon.geometry import BEVGrid
    from ovrecon.progress import progress
    from ovrecon.run import RunDirectory

    if device == "cuda" and not torch.cuda.is_available():
        raise ConfigError("--device cuda: no CUDA device is available to torch")
    state = load_checkpoint(model, device)
    ckpt = Path(model) / "checkpoint.pt" if Path(model).is_dir() else Path(model)
    student = build_student(state, device, ckpt).eval()
    classes = list(classes) if classes else list(state["classes"])
    threshold = float(state.get("threshold", 0.5) if threshold is None else threshold)  # stored: checked on load
    saved = checkpoint_config(ckpt, state)
    tta = saved.tta if tta is None else bool(tta)
    exclusive = tuple(saved.exclusive if exclusive is None else exclusive)
    if not 0.0 < threshold < 1.0:
        raise ConfigError(f"threshold: expected a probability in (0, 1), got {threshold}")
    group_threshold = float(state.get("group_threshold", threshold) if group_threshold is None else group_threshold)
    if not 0.0 < group_threshold <= MAX_GROUP_THRESHOLD:
        raise ConfigError(f"group_threshold: expected a value in (0, {MAX_GROUP_THRESHOLD:g}], got {group_threshold}")
    if len(set(classes)) != len(classes):
        raise ConfigError(f"--classes: duplicate names in {','.join(classes)}")
    emb = torch.as_tensor(class_embeddings_for(state, classes, text_model), device=device)
    run = RunDirectory(out)
    run.check_folders()
    cfg = student.config
    grid = BEVGrid()
    wanted = set(samples) if samples else None
    todo = [s for s in scene.samples if (wanted is None or s.token in wanted) and (force or not run.is_done(s.token, "bev"))]
    todo, lacking = _with_camera_images(scene.name, todo)
    run.start(command=command, scene=scene.name, dataroot=None if dataroot is None else str(dataroot))
    run.update_manifest(stage="predict", config={"model": str(model), "classes": classes,
                                                 "student": cfg.to_dict(), "threshold": threshold,
                                                 "group_threshold": group_threshold, "tta": tta,
                                                 "exclusive": list(exclusive)},
                        stage_info={"status": "running", "total": len(scene.samples)})
    seconds = []
    with torch.no_grad():
        for sample in progress(todo, desc=f"predict {scene.name}"):
            inp = load_student_input(sample, cfg.image_width, cfg.image_height)
            t0 = time.perf_counter()
            raster, probs = predict_raster(student, inp.images.to(device), inp.cameras, emb, classes, grid, threshold, tta,
                                           exclusive, group_threshold)
            seconds.append(time.perf_counter() - t0)
            write_npz(run.bev_path(sample.token), labels=raster.labels, instance=raster.instance,
                      visibility=raster.visibility, classes=np.array(raster.classes, dtype=str),
                      grid=np.array(json.dumps(grid.to_dict())), raster_rule=np.array(raster.rule),
                      scores=np.round(probs * 255).astype(np.uint8))
            write_bev_preview(run.bev_path(sample.token).with_suffix(".png"), raster)
    run.update_manifest(stage="predict", stage_info={"status": "done", "predicted": len(todo),
                                                     "seconds_per_keyframe": float(np.median(seconds)) if seconds else None})
    return {"run": str(run.root), "predicted": len(todo), "skipped": len(scene.samples) - len(todo) - lacking,
            "missing_images": lacking, "classes": classes,
            "threshold": threshold, "group_threshold": group_threshold, "tta": tta, "exclusive": list(exclusive)}
