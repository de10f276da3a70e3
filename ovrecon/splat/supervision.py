"""The supervision BAGS reads from an ``ovrecon label`` run, and a builder of such a run from ground truth.

Convention:
    A labels run (DESIGN.md) holds ``manifest.json`` (with "scene" and "dataroot"),
    ``masks/<sample>/<CAM>.png`` (uint16 instance ids, 0 = background),
    ``boxes/<sample>.json`` (labeled boxes in the ego frame) and ``bev/<sample>.npz``
    (labels (C, H, W) uint8, instance (H, W) int32, visibility, classes). The GT builder writes
    the same layout from a dataset's annotations, with masks painted from the projected box
    hulls, far to near (so nearer boxes occlude), when no GT instance masks exist.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ovrecon.atomic import write_json, write_png
from ovrecon.errors import CorruptFileError, MissingFileError, RunDirectoryError


@dataclass(frozen=True, eq=False)
class SampleSupervision:
    """What one keyframe contributes: instance masks per camera [H, W] uint16, labeled boxes, the BEV union mask [200, 200] bool."""

    token: str
    masks: dict
    boxes: list
    bev_mask: np.ndarray


def check_labels_scene(labels_dir: Path, scene_name: str) -> dict:
    """Return the labels run's manifest after checking it was made for `scene_name`."""
    from ovrecon.run import RunDirectory

    manifest_path = Path(labels_dir) / "manifest.json"
    if not manifest_path.is_file():
        raise MissingFileError(manifest_path, "labels run has no manifest.json")
    manifest = RunDirectory(labels_dir).read_manifest()
    scene = manifest.get("scene")
    if scene != scene_name:
        raise RunDirectoryError(f"{labels_dir}: labels are for scene '{scene}', not '{scene_name}'")
    return manifest


def read_mask(path: Path) -> np.ndarray:
    """Return the uint16 instance mask [H, W] of a PNG."""
    from ovrecon.images import read_image

    if not path.is_file():
        raise MissingFileError(path, "instance mask not found (was `ovrecon label` run for this sample and camera?)")
    mask = read_image(path, what="instance mask")
    if mask.ndim != 2:
        raise CorruptFileError(path, f"instance mask: expected a one-channel image, got shape {mask.shape}")
    return mask.astype(np.uint16)


def load_sample_supervision(labels_dir: Path, sample, channels) -> SampleSupervision:
    """Return the `SampleSupervision` of `sample` from a labels run (masks for `channels`)."""
    from ovrecon.bev.export import read_bev_npz
    from ovrecon.labels import read_labeled_boxes

    labels_dir = Path(labels_dir)
    masks = {ch: read_mask(labels_dir / "masks" / sample.token / f"{ch}.png") for ch in channels}
    _, boxes = read_labeled_boxes(labels_dir / "boxes" / f"{sample.token}.json")
    bev = read_bev_npz(labels_dir / "bev" / f"{sample.token}.npz").labels.any(axis=0)
    return SampleSupervision(sample.token, masks, boxes, bev)


def paint_box_masks(camera, boxes) -> np.ndarray:
    """Return a uint16 [H, W] instance mask of projected box hulls (id i + 1 for box i), nearest on top."""
    import cv2

    mask = np.zeros((camera.height, camera.width), np.uint16)
    projections = [(camera.project_box(b), i) for i, b in enumerate(boxes)]
    visible = [(p, i) for p, i in projections if p.visible]
    for p, i in sorted(visible, key=lambda item: -item[0].min_depth):
        cv2.fillPoly(mask, [np.round(p.hull).astype(np.int32)], int(i + 1))
    return mask


def build_gt_supervision(scene, out_dir: str | os.PathLike, dataroot: str | os.PathLike = "", samples=None) -> Path:
    """Write a labels-run directory for `scene` from its GT annotations; return its path.

    Boxes become labeled boxes (label = detection class, score 1, source "gt"); masks are the
    box hulls painted far to near; the BEV raster is the boxes' rasterization.
    """
    from ovrecon.bev.export import write_bev_npz
    from ovrecon.bev.rasterize import rasterize_labeled_boxes
    from ovrecon.dataset.model import DETECTION_CLASSES
    from ovrecon.labels import LabeledBox, write_labeled_boxes

    out = Path(out_dir)
    for sample in samples if samples is not None else scene.samples:
        boxes = [LabeledBox(a.box, a.detection_class or a.category.rsplit(".", 1)[-1], 1.0, {}, int(a.visibility), "gt")
                 for a in sample.annotations]
        write_labeled_boxes(out / "boxes" / f"{sample.token}.json", sample.token, boxes)
        for ch, image in sample.cameras.items():
            write_png(out / "masks" / sample.token / f"{ch}.png", paint_box_masks(image.camera, [b.box for b in boxes]))
        write_bev_npz(out / "bev" / f"{sample.token}.npz", rasterize_labeled_boxes(boxes, DETECTION_CLASSES))
    write_json(out / "manifest.json", {"command": "gt-supervision", "scene": scene.name,
                                       "dataroot": os.path.abspath(str(dataroot)), "stages": {"boxes": {"status": "done"}}})
    return out
