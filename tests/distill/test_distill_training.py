"""Training at dataset scale: multi-scene label roots, validation and best.pt, batches, and exact resumption."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")


def run(*args):
    from ovrecon.cli.main import cli

    return CliRunner().invoke(cli, ["-q", *map(str, args)])


@pytest.fixture(scope="module")
def setup(data_samples, tmp_path_factory):
    """A multi-scene label root of two GT-supervised runs (two keyframes each) and a tiny CLIP text tower."""
    from support.tiny_models import build_tiny_clip

    from ovrecon.dataset import open_dataset
    from ovrecon.splat.supervision import build_gt_supervision

    root = tmp_path_factory.mktemp("distill-scale")
    clip = build_tiny_clip(root / "clip")
    scene = open_dataset(data_samples).scene("synth-0001")
    labels = root / "labels"
    labels.mkdir()
    (labels / "dataset.json").write_text(json.dumps({"stages": {}}))
    build_gt_supervision(scene, labels / "a", data_samples, samples=scene.samples[:2])
    build_gt_supervision(scene, labels / "b", data_samples, samples=scene.samples[2:4])
    return {"root": root, "clip": clip, "labels": labels, "data": data_samples}


def small(setup, out, *extra):
    return ("distill", "--train", setup["labels"], "--image-size", "32x64", "--bev-resolution", "1.0",
            "--text-model", setup["clip"], "--out", out, *extra)


def test_a_label_root_trains_on_every_scene_run_and_validation_keeps_the_best(setup):
    out = setup["root"] / "model"
    result = run(*small(setup, out, "--iters", 4, "--val", setup["data"], "--val-every", 2, "--batch-size", 2,
                        "--accumulate", 2))
    assert result.exit_code == 0, result.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["samples"] == 4  # two runs of the root, two keyframes each
    records = json.loads((out / "log.json").read_text())
    assert [r["step"] for r in records] == [1, 2, 3, 4]
    assert all(len(r["sample"]) == 4 for r in records)  # batch 2 x accumulate 2 per step
    assert all(r["depth"] > 0 for r in records)  # LiDAR depth supervision is on by default
    assert all(0 < r["iou"] <= 1 for r in records)  # so is the soft-IoU term (every sample holds a car)
    vals = [r for r in records if "val" in r]
    assert [r["step"] for r in vals] == [2, 4]
    from ovrecon.dataset import open_dataset

    dataset = open_dataset(setup["data"])
    keyframes = sum(s.has_annotations for name in dataset.scene_names() for s in dataset.scene(name).samples)
    assert vals[0]["val"]["samples"] == keyframes  # a dataset root validates on every scene
    assert set(vals[0]["val"]["per_class"]) == set(metrics["classes"])
    best = torch.load(out / "best.pt", weights_only=True)
    assert best["step"] == metrics["best"]["step"] and metrics["best"]["vehicle_iou"] is not None
    assert (out / "cache").is_dir() and len(list((out / "cache").glob("*.npz"))) >= 4
    config = json.loads((out / "config.json").read_text())
    assert config["distill"]["augment"] is True and config["distill"]["weights"]["depth"] > 0
    assert config["distill"]["weights"]["iou"] == 1.0 and config["distill"]["ema"] == 0.999
    assert config["distill"]["tta"] is True
    # a checkpoint's config from before the soft-IoU term, the average and the mirror average was
    # trained and validated without them
    from ovrecon.distill.train import DistillConfig

    old = config["distill"] | {"weights": {"seg": 1.0, "bagd": 0.1, "depth": 1.0}}
    old.pop("ema"), old.pop("tta")
    loaded = DistillConfig.from_dict(old)
    assert loaded.weights.iou == 0.0 and loaded.ema == 0.0 and loaded.tta is False
    assert config["distill"]["student"]["backbone"] == "residual"


def test_a_resumed_training_gives_the_same_checkpoint_as_an_uninterrupted_one(setup, monkeypatch):
    import ovrecon.distill.train as train

    whole, parts = setup["root"] / "whole", setup["root"] / "parts"
    args = ("--iters", 4, "--checkpoint-every", 2, "--no-bagd")
    assert run(*small(setup, whole, *args)).exit_code == 0
    real = train._prepare

    def interrupted(item, position, *rest):
        if position >= 2:  # step 3: after the checkpoint of step 2 was written
            raise KeyboardInterrupt
        return real(item, position, *rest)

    monkeypatch.setattr(train, "_prepare", interrupted)
    result = run(*small(setup, parts, *args))
    assert result.exit_code != 0
    assert torch.load(parts / "checkpoint.pt", weights_only=True)["step"] == 2
    monkeypatch.setattr(train, "_prepare", real)
    assert run(*small(setup, parts, *args)).exit_code == 0
    a = torch.load(whole / "checkpoint.pt", weights_only=True)
    b = torch.load(parts / "checkpoint.pt", weights_only=True)
    assert a["step"] == b["step"] == 4
    for name, tensor in a["student"].items():
        assert torch.equal(tensor, b["student"][name]), name
    for name, tensor in a["ema"].items():  # the moving average is restored and continued, not restarted
        assert torch.equal(tensor, b["ema"][name]), name
    assert [r["loss"] for r in a["log"]] == [r["loss"] for r in b["log"]]
    # a call on a finished checkpoint trains nothing and keeps the training's wall time (all calls) in metrics.json
    assert run(*small(setup, parts, *args)).exit_code == 0
    metrics = json.loads((parts / "metrics.json").read_text())
    assert metrics["wall_seconds"] == b["wall_seconds"] > metrics["wall_seconds_this_call"]


def test_the_weight_average_equals_its_recurrence_computed_by_hand():
    from ovrecon.distill.train import WeightAverage

    module = torch.nn.Sequential(torch.nn.Linear(3, 2), torch.nn.BatchNorm1d(2))
    seen = [{k: v.clone() for k, v in module.state_dict().items()}]
    average = WeightAverage(module, 0.9)
    for t in range(1, 6):
        with torch.no_grad():
            for p in module.parameters():
                p.add_(torch.randn_like(p))
            module[1].running_mean.add_(1.0)
            module[1].num_batches_tracked.add_(1)
        average.update(module)
        seen.append({k: v.clone() for k, v in module.state_dict().items()})
    expected = dict(seen[0])
    for t in range(1, 6):
        d = min(0.9, (1 + t) / (10 + t))  # 0.1818, 0.25, 0.3077, 0.3571, 0.4
        expected = {k: (d * expected[k] + (1 - d) * seen[t][k]) if seen[t][k].dtype.is_floating_point else seen[t][k]
                    for k in expected}
    for key, value in expected.items():
        assert torch.allclose(average.state[key], value, atol=1e-6), key
    assert int(average.state["1.num_batches_tracked"]) == 5  # integer buffers are copied, not averaged
    # resuming from the stored state and count continues the same recurrence
    again = WeightAverage(module, 0.9, {k: v.clone() for k, v in average.state.items()}, updates=5)
    average.update(module)
    again.update(module)
    assert all(torch.equal(average.state[k], again.state[k]) for k in average.state)


def test_validation_calibrates_the_threshold_and_predict_applies_it(setup, tmp_path):
    from ovrecon.dataset import open_dataset
    from ovrecon.distill.train import GROUP_THRESHOLDS, VAL_THRESHOLDS
    from ovrecon.run import RunDirectory

    out = tmp_path / "model"
    assert run(*small(setup, out, "--iters", 2, "--val", setup["data"], "--val-every", 2, "--no-bagd")).exit_code == 0
    val = json.loads((out / "log.json").read_text())[-1]["val"]
    # the vehicles are exclusive (the default): their decision is the summed probability's, at the group threshold
    by = val["vehicle_iou_by_threshold"]
    assert set(by) == {f"{t:g}" for t in GROUP_THRESHOLDS}
    group, chosen = val["calibrated"]["group_threshold"], val["calibrated"]["threshold"]
    assert val["calibrated"]["vehicle_iou"] == max(by.values()) == by[f"{group:g}"] and chosen in VAL_THRESHOLDS
    state = torch.load(out / "checkpoint.pt", weights_only=True)
    assert state["threshold"] == chosen and state["group_threshold"] == group
    # predict cuts the stored scores at the checkpoint's thresholds, or at --threshold / --group-threshold; the
    # vehicles (the default --exclusive) are decoded together: a cell is the most probable vehicle class where
    # their probabilities sum to the group threshold
    from ovrecon.evaluate import VEHICLE_CLASSES

    scene = open_dataset(setup["data"]).default_scene()
    cases = (((), chosen, group, VEHICLE_CLASSES), (("--threshold", 0.05), 0.05, group, VEHICLE_CLASSES),
             (("--group-threshold", 1.2), chosen, 1.2, VEHICLE_CLASSES), (("--exclusive", "none"), chosen, group, ()))
    for n, (extra, expected, expected_group, exclusive) in enumerate(cases):
        pred = tmp_path / f"pred{n}"
        result = run("predict", out, scene, "--dataroot", setup["data"], "--out", pred, *extra)
        assert result.exit_code == 0, result.output
        summary = json.loads(result.output.strip().splitlines()[-1])
        assert (summary["threshold"], summary["group_threshold"]) == (expected, expected_group)
        assert summary["exclusive"] == list(exclusive)
        rd = RunDirectory(pred)
        assert rd.read_manifest()["config"]["predict"]["threshold"] == expected
        for path in sorted((pred / "bev").glob("*.npz")):
            with np.load(path) as d:
                probs, labels, classes = d["scores"] / 255.0, d["labels"] > 0, list(d["classes"])
            # labels were cut from the float probabilities: compare away from the uint8 rounding
            members = [k for k, c in enumerate(classes) if c in exclusive]
            alone = [k for k in range(len(classes)) if k not in members]
            clear = np.abs(probs[alone] - expected) > 1 / 255
            assert np.array_equal(labels[alone][clear], probs[alone][clear] >= expected)
            if members:
                sums, top2 = probs[members].sum(0), np.sort(probs[members], axis=0)[-2:]
                clear = (np.abs(sums - expected_group) > len(members) / 255) & (top2[1] - top2[0] > 2 / 255)
                want = (sums >= expected_group) & (probs[members].argmax(0) == np.arange(len(members))[:, None, None])
                assert np.array_equal(labels[members][:, clear], want[:, clear])
                assert labels[members].sum(0).max() <= 1  # one vehicle class per cell
    result = run("predict", out, scene, "--dataroot", setup["data"], "--out", tmp_path / "bad", "--threshold", 1.5)
    assert result.exit_code == 2 and "--threshold" in result.output
    # a checkpoint's stored threshold is data from a file: checked when it is loaded
    from ovrecon.distill.train import load_checkpoint
    from ovrecon.errors import CorruptFileError

    bad = tmp_path / "bad-threshold.pt"
    torch.save(state | {"threshold": 1.5}, bad)
    with pytest.raises(CorruptFileError, match=r"bad-threshold.pt: threshold: expected a probability in \(0, 1\), got 1.5"):
        load_checkpoint(bad)
    torch.save(state | {"group_threshold": -1.0}, bad)
    with pytest.raises(CorruptFileError, match=r"bad-threshold.pt: group_threshold: expected a value in \(0, 10\], got -1.0"):
        load_checkpoint(bad)


def test_bad_training_and_validation_paths_are_one_line_errors(setup, tmp_path):
    result = run("distill", "--train", tmp_path, "--out", tmp_path / "m")
    assert result.exit_code == 2
    assert "not an `ovrecon label` run or multi-scene root (no manifest.json or dataset.json)" in result.output
    result = run(*small(setup, tmp_path / "m", "--val", tmp_path / "nothing"))
    assert result.exit_code == 2
    assert "not a label run, a multi-scene label root or a dataset root" in result.output
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "dataset.json").write_text("{}")
    result = run("distill", "--train", tmp_path / "empty", "--out", tmp_path / "m")
    assert result.exit_code == 2 and "a multi-scene root (dataset.json) without any scene run" in result.output
    assert not (tmp_path / "m").exists()


def test_augmentation_and_depth_can_be_switched_off(setup):
    out = setup["root"] / "plain"
    result = run(*small(setup, out, "--iters", 1, "--no-augment", "--depth-weight", 0, "--bagd-norm", "none",
                        "--group-iou-weight", 0))
    assert result.exit_code == 0, result.output
    config = json.loads((out / "config.json").read_text())["distill"]
    assert config["augment"] is False and config["weights"]["depth"] == 0 and config["bagd_norm"] == "none"
    assert config["weights"]["group"] == 0
    record = json.loads((out / "log.json").read_text())[0]
    assert record["depth"] == 0.0 and record["group"] == 0.0 and np.isfinite(record["loss"])


def test_mixed_precision_trains_with_finite_losses(setup):
    """--amp (bfloat16 autocast on CPU): the backbone and decoder in low precision, lifting and splat in float32."""
    out = setup["root"] / "amp"
    result = run(*small(setup, out, "--iters", 2, "--amp", "--no-augment"))
    assert result.exit_code == 0, result.output
    records = json.loads((out / "log.json").read_text())
    assert all(np.isfinite(r["loss"]) and r["seg"] > 0 and r["depth"] > 0 for r in records)
    assert all(0 < r["group"] <= 1 for r in records)  # the synthetic keyframes hold vehicles
    result = run(*small(setup, setup["root"] / "gpu", "--iters", 1, "--device", "cuda"))
    if not torch.cuda.is_available():
        assert result.exit_code != 0 and "no CUDA device is available to torch" in result.output


def test_the_exclusive_classes_are_part_of_the_config_and_checked(setup, tmp_path):
    from ovrecon.distill.train import DistillConfig
    from ovrecon.errors import ConfigError
    from ovrecon.evaluate import VEHICLE_CLASSES

    assert DistillConfig().exclusive == VEHICLE_CLASSES and DistillConfig().weights.group == 1.0
    old = DistillConfig().to_dict()
    del old["exclusive"], old["weights"]["group"]
    # a checkpoint from before the option decoded every class alone and trained no group term
    loaded = DistillConfig.from_dict(old)
    assert loaded.exclusive == () and loaded.weights.group == 0.0
    assert DistillConfig.from_dict(DistillConfig().to_dict()) == DistillConfig()
    with pytest.raises(ConfigError, match=r"exclusive: expected distinct class names, got \('car', 'car'\)"):
        DistillConfig(exclusive=("car", "car"))
    with pytest.raises(ConfigError, match=r"exclusive: expected a list of class names, got 'car'"):
        DistillConfig.from_dict({**DistillConfig().to_dict(), "exclusive": "car"})
    result = run(*small(setup, tmp_path / "m", "--iters", 1, "--exclusive", "car,,truck"))
    assert result.exit_code == 2 and "empty class name in 'car,,truck'" in result.output
    out = tmp_path / "none"
    assert run(*small(setup, out, "--iters", 1, "--exclusive", "none", "--no-bagd")).exit_code == 0
    assert json.loads((out / "config.json").read_text())["distill"]["exclusive"] == []


def test_the_fast_vehicle_iou_curve_equals_evaluate_samples(data_samples):
    """validate's group-threshold sweep rasterizes the GT once; each point equals `evaluate_samples` on the decoded rasters."""
    from types import SimpleNamespace

    from ovrecon.bev.rasterize import BEVRaster, rasterize_annotations
    from ovrecon.dataset import open_dataset
    from ovrecon.distill.predict import decode_labels
    from ovrecon.distill.train import _vehicle_iou_curve
    from ovrecon.evaluate import VEHICLE_CLASSES, EvalBox, SampleEval, evaluate_samples, gt_visibility
    from ovrecon.geometry import BEVGrid

    classes = ["car", "pedestrian", "truck", "bus"]
    split = {"base": ("car", "pedestrian"), "novel": ("truck", "bus")}
    grid = BEVGrid()
    rng = np.random.default_rng(3)
    scored = []
    for s in open_dataset(data_samples).scene("synth-0001").samples[:3]:
        gt = [EvalBox(a.box, a.detection_class, 1.0, v, a.num_lidar_pts) for a, v in zip(s.annotations, gt_visibility(s))]
        truth = rasterize_annotations(s.annotations, classes, grid).labels.astype(np.float32)
        # probabilities near the GT, split between car and truck, with noise: every case of the decoding occurs
        probs = np.clip(0.45 * truth + 0.3 * truth[[2, 1, 0, 3]] + rng.uniform(0, 0.4, truth.shape), 0, 1)
        zeros = np.zeros(grid.shape, np.int32)
        scored.append((SimpleNamespace(gt=gt), BEVRaster(truth.astype(np.uint8), zeros, zeros.astype(np.uint8),
                                                         tuple(classes), grid), probs))
    # the vehicles as the group; and a group holding a pedestrian, with the bus decoded alone at 0.5
    for exclusive in (VEHICLE_CLASSES, ("car", "pedestrian", "truck")):
        curve = _vehicle_iou_curve(scored, classes, split, exclusive, (0.5, 0.8, 1.1))
        for g, value in curve.items():
            samples = [SampleEval(str(i), it.gt, [], BEVRaster(decode_labels(p, classes, 0.5, exclusive, g),
                                                                 r.instance, r.visibility, r.classes, r.grid))
                       for i, (it, r, p) in enumerate(scored)]
            assert value == evaluate_samples(samples, split)["vehicle_iou"]
        assert len(set(curve.values())) == 3 and 0 < min(curve.values())
