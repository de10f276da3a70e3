"""End-to-end labeling of the real keyframe, resume and atomicity of the run directory."""

import json

import numpy as np
import pytest
from PIL import Image

from ovrecon.dataset import open_dataset
from ovrecon.errors import RunDirectoryError
from ovrecon.pipeline.config import LabelConfig
from ovrecon.pipeline.scene import label_scene, select_samples

pytestmark = pytest.mark.fixture_data


@pytest.fixture(scope="module")
def dataset(real_pkl):
    return open_dataset(real_pkl)


@pytest.fixture(scope="module")
def box_run(dataset, tmp_path_factory):
    """The real keyframe labeled with the cheap `box` segmenter."""
    run = tmp_path_factory.mktemp("real-box")
    summary = label_scene(dataset, dataset.default_scene(), run, LabelConfig(segmenter="box"))
    return run, summary


def files_of(run):
    return {p.relative_to(run).as_posix(): p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file()
            and p.name not in ("manifest.json", "report.json", "report.md")
            and not p.relative_to(run).as_posix().startswith("stats/")}


def test_run_directory_layout(box_run):
    run, summary = box_run
    token = "ca9a282c9e77460f8360f564131a8af5"
    assert summary.labeled == 1 and summary.boxes > 5
    for rel in (f"proposals/{token}.json", f"boxes/{token}.json", f"bev/{token}.npz", f"bev/{token}.png",
                f"export/cvt/n015-2018-07-24-11-22-45+0800/bev_{token}.png",
                f"export/gaussianlss/n015-2018-07-24-11-22-45+0800/gt_box_{token}.npz",
                "export/nuscenes_results.json", "manifest.json", "report.json"):
        assert (run / rel).is_file(), rel
    assert sorted(p.stem for p in (run / "masks" / token).glob("*.png")) == sorted(
        ["CAM_FRONT", "CAM_FRONT_LEFT", "CAM_FRONT_RIGHT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT"])
    assert not list(run.rglob("*.tmp"))
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["scene"] == "n015-2018-07-24-11-22-45+0800"
    assert manifest["config"]["label"]["pipeline"]["segmenter"] == "box"
    assert manifest["stages"]["label"]["status"] == "done"
    assert "numpy" in manifest["versions"]


def test_masks_and_boxes_agree(box_run):
    run, _ = box_run
    token = "ca9a282c9e77460f8360f564131a8af5"
    boxes = json.loads((run / "boxes" / f"{token}.json").read_text())["boxes"]
    ids = set()
    for png in (run / "masks" / token).glob("*.png"):
        mask = np.asarray(Image.open(png))
        assert mask.dtype == np.uint16 and mask.shape == (900, 1600)
        ids |= set(np.unique(mask).tolist()) - {0}
    # every kept box owns a 2D instance, except those fully hidden by nearer masks
    assert ids <= set(range(1, len(boxes) + 1))
    assert len(ids) >= 0.8 * len(boxes)
    with np.load(run / "bev" / f"{token}.npz") as bev:
        assert bev["labels"].shape[1:] == (200, 200)
        assert bev["instance"].max() <= len(boxes)


def test_real_truck_is_found_and_is_a_large_vehicle(dataset, box_run):
    """The large truck close on the left of CAM_FRONT (10.2 m long, 495 points) gets a box of a large vehicle."""
    from ovrecon.geometry.footprint import bev_iou
    from ovrecon.labels import LabeledBox

    run, _ = box_run
    sample = dataset.scene(dataset.default_scene()).samples[0]
    truck = max((a for a in sample.annotations if a.detection_class == "truck"), key=lambda a: a.num_lidar_pts)
    assert truck.num_lidar_pts == 495 and truck.box.wlh[1] > 10
    boxes = [LabeledBox.from_dict(b) for b in json.loads((run / "boxes" / f"{sample.token}.json").read_text())["boxes"]]
    best = max(boxes, key=lambda b: bev_iou(b.box, truck.box))
    assert bev_iou(best.box, truck.box) >= 0.3, [b.box.wlh for b in boxes]
    assert best.label in {"truck", "bus", "trailer", "construction_vehicle"}


def test_rerun_skips_and_force_redoes(dataset, box_run):
    run, _ = box_run
    before = files_of(run)
    again = label_scene(dataset, dataset.default_scene(), run, LabelConfig(segmenter="box"))
    assert (again.labeled, again.skipped) == (0, 1)
    forced = label_scene(dataset, dataset.default_scene(), run, LabelConfig(segmenter="box"), force=True)
    assert forced.labeled == 1
    assert files_of(run) == before  # deterministic: the same bytes


def test_interrupted_keyframe_resumes_to_the_same_bytes(dataset, box_run, tmp_path, monkeypatch):
    run, _ = box_run
    import ovrecon.labels

    interrupted = tmp_path / "interrupted"

    def killed(*args, **kwargs):
        raise KeyboardInterrupt  # dies after masks and rasters, before the done marker

    monkeypatch.setattr(ovrecon.labels, "write_labeled_boxes", killed)
    with pytest.raises(KeyboardInterrupt):
        label_scene(dataset, dataset.default_scene(), interrupted, LabelConfig(segmenter="box"))
    assert not (interrupted / "boxes").exists() or not list((interrupted / "boxes").iterdir())
    assert not list(interrupted.rglob("*.tmp"))
    monkeypatch.undo()
    resumed = label_scene(dataset, dataset.default_scene(), interrupted, LabelConfig(segmenter="box"))
    assert resumed.labeled == 1
    assert files_of(interrupted) == files_of(run)


def test_other_scene_or_config_is_refused(dataset, box_run):
    run, _ = box_run
    manifest = json.loads((run / "manifest.json").read_text())
    with pytest.raises(RunDirectoryError, match="labeled before with another configuration"):
        label_scene(dataset, dataset.default_scene(), run, LabelConfig(segmenter="grabcut"))
    (run / "manifest.json").write_text(json.dumps({**manifest, "scene": "scene-0001"}))
    try:
        with pytest.raises(RunDirectoryError, match="holds scene 'scene-0001'"):
            label_scene(dataset, dataset.default_scene(), run, LabelConfig(segmenter="box"))
    finally:
        (run / "manifest.json").write_text(json.dumps(manifest))


@pytest.mark.slow
def test_grabcut_labels_the_real_keyframe(dataset, tmp_path):
    summary = label_scene(dataset, dataset.default_scene(), tmp_path, LabelConfig())
    counts = summary.report["labeling"]["counts"]
    # GrabCut keeps most of the boxes that reach it (the calibrated confidence drops about half of
    # kf0's 15 proposals before segmentation: clutter, far fragments)
    segmented = counts["proposals"] - counts["low-confidence"] - counts["implausible-size"]
    assert counts["proposals"] > 10 and segmented >= 5 and counts["kept"] >= 0.75 * segmented
    from ovrecon.pipeline.label import PRUNE_REASONS

    assert counts["kept"] + sum(counts[r] for r in PRUNE_REASONS) == counts["proposals"]
    # Issue 9's real-keyframe targets (recall >= 0.85, precision >= 0.70 at BEV IoU 0.3): the three
    # vehicles are found; the false ones on a bank 1.2-1.5 m above the road fail the bottom test
    # counted from the road, and a glass front over a low hedge is not hidden by it (0 false now;
    # the last by a 0.01 m margin, so the test asks for the target, not for 0).
    vehicles = summary.report["boxes"]["vehicle"]["iou>=0.3"]
    assert (vehicles["tp"], vehicles["gt"]) == (3, 3) and vehicles["precision"] >= 0.7


def test_select_samples(dataset):
    scene = dataset.scene(dataset.default_scene())
    assert [s.index for s in select_samples(scene)] == [0]
    assert [s.index for s in select_samples(scene, samples="ca9a282c9e77460f8360f564131a8af5")] == [0]
    from ovrecon.errors import SceneNotFoundError

    with pytest.raises(SceneNotFoundError, match="has 1 keyframes; no index 3"):
        select_samples(scene, samples="0,3")
