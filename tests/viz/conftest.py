"""Run directories made from GT in a second, so the figures and the viewer are tested without labeling.

`gt_run` holds two keyframes of data_samples whose boxes are the GT boxes (true positives)
except one GT car left out (missed) and one invented box in empty space (a false positive);
``RUN/recon`` holds a small random Gaussian cloud, metrics.json and one rendered view.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from ovrecon.geometry import Box3D


@dataclass
class GTRun:
    root: Path
    dataroot: Path
    scene: object
    missed: dict  # token -> (GT annotation index left out of the boxes, a camera that sees all of it)
    false_positive: dict  # token -> the invented Box3D


def _pick_missed(sample) -> tuple[int, str]:
    """Return (GT index, camera) of the nearest vehicle 5-30 m away whose corners all lie in one camera's image."""
    from ovrecon.evaluate import VEHICLE_CLASSES

    best, best_d = None, None
    for i, a in enumerate(sample.annotations):
        if a.detection_class not in VEHICLE_CLASSES or 0 <= a.num_lidar_pts < 10:
            continue
        d = float(np.hypot(*a.box.center[:2]))
        if not 5 <= d <= 30 or (best_d is not None and d >= best_d):
            continue
        for channel in sample.cameras:
            if sample.camera(channel).project(a.box.corners()).valid.all():
                best, best_d = (i, channel), d
                break
    if best is None:
        pytest.skip(f"keyframe {sample.token}: no vehicle 5-30 m away wholly inside one camera")
    return best


def _free_spot(sample) -> Box3D:
    """Return a car-sized box at least 6 m from every GT box, within 30 m."""
    centres = np.array([a.box.center[:2] for a in sample.annotations]) if sample.annotations else np.zeros((0, 2))
    for r in np.arange(8.0, 30.0, 1.0):
        for angle in np.linspace(-np.pi, np.pi, 36, endpoint=False):
            xy = np.array([r * np.cos(angle), r * np.sin(angle)])
            if not len(centres) or np.min(np.hypot(*(centres - xy).T)) >= 6.0:
                return Box3D.from_yaw(np.array([xy[0], xy[1], 0.8]), np.array([1.9, 4.5, 1.6]), 0.3, "ego")
    pytest.skip("data_samples: no free spot for a false positive")


def make_gt_run(dataroot: Path, scene_name: str | None, root: Path, keyframes: int = 2, tokens=None) -> GTRun:
    from ovrecon.bev.export import write_bev_npz
    from ovrecon.bev.rasterize import rasterize_labeled_boxes
    from ovrecon.dataset import open_dataset
    from ovrecon.evaluate import DETECTION_CLASSES
    from ovrecon.labels import LabeledBox, write_labeled_boxes
    from ovrecon.run import RunDirectory

    dataset = open_dataset(dataroot)
    scene = dataset.scene(scene_name or dataset.default_scene())
    run = RunDirectory(root)
    run.start(command="test", scene=scene.name, dataroot=str(dataroot))
    missed, fps = {}, {}
    picked = [s for s in scene.samples if s.token in tokens] if tokens else scene.samples[:keyframes]
    for sample in picked:
        miss = _pick_missed(sample)
        fp = _free_spot(sample)
        boxes = [LabeledBox(a.box, a.detection_class, 0.9 - 0.01 * (i % 20), {}, a.visibility, "gt")
                 for i, a in enumerate(sample.annotations) if a.detection_class and i != miss[0]]
        boxes.append(LabeledBox(fp, "car", 0.95, {}, 4, "invented"))
        write_labeled_boxes(run.boxes_path(sample.token), sample.token, boxes)
        write_bev_npz(run.bev_path(sample.token), rasterize_labeled_boxes(boxes, DETECTION_CLASSES))
        missed[sample.token], fps[sample.token] = miss, fp
    return GTRun(root, dataroot, scene, missed, fps)


def add_reconstruction(run: GTRun, n: int = 2000, seed: int = 0) -> Path:
    """Write RUN/recon: a random Gaussian cloud around the first keyframe, metrics.json and one rendered view."""
    from ovrecon.atomic import write_json, write_png
    from ovrecon.splat.ply import GaussianCloud, write_ply

    rng = np.random.default_rng(seed)
    recon = run.root / "recon"
    q = rng.normal(size=(n, 4))
    cloud = GaussianCloud(means=rng.uniform([-20, -20, 0], [20, 20, 3], (n, 3)), quats=q / np.linalg.norm(q, axis=1)[:, None],
                          log_scales=np.log(rng.uniform(0.1, 0.5, (n, 3))), opacity_logits=rng.normal(1.0, 0.5, n),
                          sh_dc=rng.normal(0, 1, (n, 3)))
    write_ply(recon / "gaussians.ply", cloud, 0)
    first = run.scene.samples[0]
    write_json(recon / "metrics.json", {"keyframes": [first.token], "gaussians": n})
    write_png(recon / "renders" / f"{first.token}_CAM_FRONT_colour.png", np.full((90, 160, 3), 128, np.uint8))
    write_png(recon / "renders" / f"{first.token}_bev_occupancy.png", np.zeros((200, 200, 3), np.uint8))
    return recon


@pytest.fixture(scope="session")
def gt_run(tmp_path_factory, data_samples) -> GTRun:
    run = make_gt_run(data_samples, None, tmp_path_factory.mktemp("viz") / "run")
    add_reconstruction(run)
    return run


@pytest.fixture(scope="session")
def gt_run_no_recon(tmp_path_factory, data_samples) -> GTRun:
    return make_gt_run(data_samples, None, tmp_path_factory.mktemp("viz-plain") / "run")
