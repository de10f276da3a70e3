"""The labeling pipeline against the exact ground truth of the bundled synthetic scene."""

import json
import os
import signal
import subprocess
import sys
import time
from collections import defaultdict

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from ovrecon.cli.main import cli
from ovrecon.dataset import open_dataset
from ovrecon.pipeline.config import LabelConfig, PruneConfig
from ovrecon.pipeline.label import label_sample
from ovrecon.pipeline.scene import build_models
from ovrecon.proposals.model import Proposal


@pytest.fixture(scope="module")
def scene(data_samples):
    return open_dataset(data_samples).scene("synth-0001")


def gt_instance_ids(data_samples, sample):
    meta = json.loads((data_samples / "gt" / sample.token / "instances.json").read_text())
    return {m["annotation_token"]: m["id"] for m in meta["instances"]}


def mask_ious(data_samples, scene, segmenter, keyframes=(0, 5)):
    """Mask IoU of each GT object (as its own proposal) against the exact GT instance mask."""
    config = LabelConfig(segmenter=segmenter, prune=PruneConfig(min_area_ratio=0, max_area_ratio=1e9, max_size_sigma=None))
    models = build_models(config)
    ious = []
    for k in keyframes:
        sample = scene.samples[k]
        proposals = [Proposal(a.box, 1.0, "gt", a.num_lidar_pts) for a in sample.annotations]
        result = label_sample(sample, proposals, *models, config)
        ids = gt_instance_ids(data_samples, sample)
        for j, (p, view) in enumerate(zip(result.proposal_index, result.views)):
            if view is None:  # seen by the LiDAR only (occluded_min_points): no mask to compare
                continue
            gt_png = data_samples / "gt" / sample.token / f"{view.channel}.instances.png"
            gt = np.asarray(Image.open(gt_png)) == ids[sample.annotations[p].token]
            if gt.sum() < 50:  # a few pixels: IoU is noise
                continue
            pred = result.masks[view.channel] == j + 1
            ious.append((pred & gt).sum() / (pred | gt).sum())
    return np.array(ious)


def test_grabcut_masks_beat_the_box_baseline(data_samples, scene):
    grabcut, box = mask_ious(data_samples, scene, "grabcut"), mask_ious(data_samples, scene, "box")
    assert len(grabcut) == len(box) > 30
    # measured on keyframes 0 and 5: grabcut mean 0.69, box 0.52 (see the closing note)
    assert grabcut.mean() > 0.6 and np.median(grabcut) > 0.7
    assert grabcut.mean() > box.mean() + 0.1


def test_size_prior_accuracy_per_class(scene):
    from ovrecon.classify import CropItem, get_classifier
    from ovrecon.vocab import Vocabulary

    vocab, classifier = Vocabulary.load(None), get_classifier("size-prior")
    correct = defaultdict(list)
    for sample in scene.samples[::2]:
        points = sample.load_lidar().xyz
        anns = [a for a in sample.annotations if a.detection_class in vocab.names]
        items = [CropItem(a.box, points=points[a.box.contains(points)]) for a in anns]
        for a, c in zip(anns, classifier.classify(items, vocab).argmax(1)):
            correct[a.detection_class].append(vocab.names[c] == a.detection_class)
    accuracy = {k: float(np.mean(v)) for k, v in correct.items()}
    for name in ("car", "pedestrian", "bicycle", "barrier", "traffic_cone", "truck", "bus"):
        assert accuracy[name] >= 0.9, (name, accuracy)
    assert accuracy["motorcycle"] >= 0.6, accuracy
    # Size alone cannot tell a trailer from a bus or a construction vehicle from a truck:
    # that is the vision-language model's job (clip); no bound is asserted for those two.


@pytest.mark.slow
def test_label_then_evaluate_per_class_bev_iou(data_samples, tmp_path):
    runner = CliRunner()
    run = tmp_path / "run"
    result = runner.invoke(cli, ["label", "--dataroot", str(data_samples), "--out", str(run)])
    assert result.exit_code == 0, result.output
    result = runner.invoke(cli, ["evaluate", str(run), "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    per_class = report["iou"]["per_class"]
    # measured (grabcut + shape-prior, tracked amodal proposals): car 63, class-agnostic vehicle
    # recall / precision at IoU 0.3 80 / 77 % (were 52 and 58 / 69 % with keyframe clustering + size-prior)
    assert per_class["car"] > 0.55
    assert report["vehicle_iou"] > 0.4
    assert report["boxes"]["vehicle"]["iou>=0.3"]["recall"] > 0.75
    assert report["boxes"]["vehicle"]["iou>=0.3"]["precision"] > 0.7
    assert "labeling" in json.loads((run / "report.json").read_text())  # evaluate keeps the label stage's section


@pytest.mark.slow
def test_sam_and_clip_end_to_end_with_tiny_models(data_samples, tmp_path):
    from support.tiny_models import build_tiny_clip, build_tiny_sam

    sam, clip = build_tiny_sam(tmp_path / "sam"), build_tiny_clip(tmp_path / "clip")
    run = tmp_path / "run"
    result = CliRunner().invoke(cli, [
        "label", "--dataroot", str(data_samples), "--out", str(run), "--samples", "0",
        "--segmenter", "sam", "--sam-model", str(sam), "--classifier", "clip+size-prior", "--clip-model", str(clip),
        "--classes", "stroller,wheelchair", "--batch-size", "4"])
    assert result.exit_code == 0, result.output
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["config"]["label"]["pipeline"]["segmenter_options"]["model"] == str(sam)
    (boxes_file,) = (run / "boxes").glob("*.json")
    boxes = json.loads(boxes_file.read_text())["boxes"]
    assert boxes
    for box in boxes:
        assert set(box["scores"]) >= {"car", "stroller", "wheelchair"}
        assert sum(box["scores"].values()) == pytest.approx(1.0, abs=1e-4)
        assert box["label"] == max(box["scores"], key=box["scores"].get)


@pytest.mark.slow
def test_killed_run_resumes_to_byte_identical_rasters(data_samples, tmp_path):
    def command(out):
        return [sys.executable, "-m", "ovrecon.cli.main", "-q", "label", "--dataroot", str(data_samples),
                "--out", str(out), "--segmenter", "box"]

    env = dict(os.environ, OVRECON_NO_PROGRESS="1")
    clean = tmp_path / "clean"
    subprocess.run(command(clean), check=True, env=env, capture_output=True)
    killed = tmp_path / "killed"
    proc = subprocess.Popen(command(killed), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and len(list((killed / "boxes").glob("*.json"))) < 3:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done_at_kill = len(list((killed / "boxes").glob("*.json")))
    assert 0 < done_at_kill < 10, done_at_kill
    subprocess.run(command(killed), check=True, env=env, capture_output=True)

    def rasters(run):
        return {p.relative_to(run).as_posix(): p.read_bytes()
                for sub in ("bev", "masks", "boxes", "export") for p in sorted((run / sub).rglob("*")) if p.is_file()}

    assert not list(killed.rglob("*.tmp"))
    clean_files, resumed = rasters(clean), rasters(killed)
    assert clean_files.keys() == resumed.keys()
    assert all(clean_files[k] == resumed[k] for k in clean_files)


@pytest.mark.slow
def test_jobs_give_the_same_outputs_as_one_process(data_samples, tmp_path):
    from ovrecon.pipeline.scene import label_scene

    dataset = open_dataset(data_samples)
    one, two = tmp_path / "one", tmp_path / "two"
    label_scene(dataset, "synth-0001", one, LabelConfig(segmenter="box"), samples="0-3")
    summary = label_scene(dataset, "synth-0001", two, LabelConfig(segmenter="box"), samples="0-3", jobs=2)
    assert summary.labeled == 4
    for sub in ("bev", "masks", "boxes"):
        a = {p.relative_to(one): p.read_bytes() for p in (one / sub).rglob("*") if p.is_file()}
        b = {p.relative_to(two): p.read_bytes() for p in (two / sub).rglob("*") if p.is_file()}
        assert a == b and len(a) >= 4


def test_images_stored_smaller_than_calibrated(scene, monkeypatch):
    # Images kept at 1/8 of the calibrated 800x450 (a thumbnail copy): far boxes' prompts shrink
    # below a pixel and are skipped as not visible instead of failing the segmenter's check.
    import ovrecon.pipeline.label as label_module

    full = label_module.load_image
    monkeypatch.setattr(label_module, "load_image",
                        lambda path: np.asarray(Image.fromarray(full(path)).resize((100, 56), Image.BILINEAR)))
    config = LabelConfig(segmenter="box", prune=PruneConfig(min_area_ratio=0, max_area_ratio=1e9, max_size_sigma=None))
    sample = scene.samples[0]
    proposals = [Proposal(a.box, 1.0, "gt", a.num_lidar_pts) for a in sample.annotations]
    result = label_sample(sample, proposals, *build_models(config), config)
    assert 0 < len(result.boxes) < len(proposals)
    assert result.counts["not-visible"] > 0
    assert {m.shape for m in result.masks.values()} == {(450, 800)}  # masks come back at the calibrated size


def test_boxes_no_camera_sees_are_named_from_the_lidar(scene, monkeypatch):
    # Every camera's LiDAR depth map says a wall stands 0.5 m in front of it: no box has a view.
    import ovrecon.pipeline.label as label_module

    real = label_module.lidar_depth_maps

    def walled(cameras, points, cell):
        return [replace(dm, depth=np.full_like(dm.depth, 0.5)) for dm in real(cameras, points, cell)]

    from dataclasses import replace

    monkeypatch.setattr(label_module, "lidar_depth_maps", walled)
    sample = scene.samples[0]
    proposals = [Proposal(a.box, 1.0, "gt", a.num_lidar_pts) for a in sample.annotations]
    points = sample.load_lidar(1).xyz
    own = np.array([int(a.box.contains(points).sum()) for a in sample.annotations])
    config = LabelConfig(prune=PruneConfig(max_size_sigma=None))
    result = label_sample(sample, proposals, *build_models(config), config)
    assert result.counts["occluded-kept-by-lidar"] == int((own >= 10).sum()) > 5
    assert result.counts["not-visible"] == int((own < 10).sum())
    assert result.proposal_index == sorted(np.flatnonzero(own >= 10).tolist())
    assert all(v is None for v in result.views) and all(b.visibility == 1 for b in result.boxes)
    assert all(not m.any() for m in result.masks.values())  # no mask: no camera sees them
    cars = [b for b, i in zip(result.boxes, result.proposal_index) if sample.annotations[i].detection_class == "car"]
    assert cars and np.mean([b.label == "car" for b in cars]) > 0.8  # named from their points
    # the paper's rule: a box no camera sees is dropped
    paper = replace(config, occluded_min_points=None)
    result = label_sample(sample, proposals, *build_models(paper), paper)
    assert result.boxes == [] and result.counts["not-visible"] == len(proposals)
