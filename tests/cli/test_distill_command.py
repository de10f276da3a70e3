"""``ovrecon distill`` + ``ovrecon predict`` + ``ovrecon evaluate`` end to end at a tiny size (data_samples, real images)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from ovrecon.cli.main import cli

pytest.importorskip("torch")


def run(*args):
    return CliRunner().invoke(cli, ["-q", *map(str, args)])


@pytest.fixture(scope="module")
def trained(data_samples, tmp_path_factory):
    """A 2-step student trained on two keyframes of data_samples, with a small PLY teacher and a tiny CLIP text tower."""
    pytest.importorskip("transformers")
    from support.tiny_models import build_tiny_clip

    from ovrecon.dataset import open_dataset
    from ovrecon.splat.ply import SH_C0, GaussianCloud, write_ply
    from ovrecon.splat.supervision import build_gt_supervision

    root = tmp_path_factory.mktemp("distill")
    clip = build_tiny_clip(root / "clip")
    scene = open_dataset(data_samples).scene("synth-0001")
    labels = build_gt_supervision(scene, root / "run", data_samples, samples=scene.samples[:2])
    rng = np.random.default_rng(0)
    n = 300
    means = np.stack([rng.uniform(-30, 30, n), rng.uniform(-30, 30, n), rng.uniform(0, 2, n)], 1).astype(np.float32)
    quats = np.tile(np.float32([1, 0, 0, 0]), (n, 1))
    cloud = GaussianCloud(means, quats, np.full((n, 3), np.log(0.8), np.float32), np.full(n, 2.0, np.float32),
                          np.full((n, 3), 0.5 / SH_C0, np.float32))
    teacher = root / "teacher"
    teacher.mkdir()
    write_ply(teacher / "gaussians.ply", cloud, 0)
    (teacher / "metrics.json").write_text(json.dumps({"keyframes": [scene.samples[0].token]}))
    model = root / "model"
    args = ("distill", "--train", labels, "--teacher", teacher, "--iters", 2, "--image-size", "32x64",
            "--bev-resolution", "1.0", "--checkpoint-every", 1, "--text-model", clip, "--out", model)
    result = run(*args)
    assert result.exit_code == 0, result.output
    return {"root": root, "model": model, "labels": labels, "teacher": teacher, "args": args, "scene": scene}


def test_distill_writes_checkpoint_log_and_curve(trained):
    model = trained["model"]
    for name in ("checkpoint.pt", "config.json", "log.json", "loss.png", "metrics.json"):
        assert (model / name).is_file(), name
    records = json.loads((model / "log.json").read_text())
    assert [r["step"] for r in records] == [1, 2]
    assert all(r["bagd"] > 0 and np.isfinite(r["loss"]) for r in records)  # the teacher term is active
    metrics = json.loads((model / "metrics.json").read_text())
    assert metrics["bagd"] is True and metrics["samples"] == 2
    config = json.loads((model / "config.json").read_text())
    assert config["distill"]["lr"] == 1e-3 and config["distill"]["weight_decay"] == 1e-2
    assert config["distill"]["focal_alpha"] == 0.75 and config["distill"]["bagd_norm"] == "log1p"
    assert config["distill"]["weights"] == {"seg": 1.0, "bagd": 0.1, "depth": 1.0, "iou": 1.0, "group": 1.0}
    assert config["distill"]["exclusive"] == ["car", "truck", "bus", "trailer", "construction_vehicle"]
    assert config["distill"]["ema"] == 0.999 and config["distill"]["tta"] is True
    assert config["base"] == ["car", "trailer", "construction_vehicle", "bicycle", "pedestrian"]
    assert config["text"]["name"] == "clip" and config["text"]["dim"] == 16  # the tiny CLIP's projection


def test_rerun_resumes_and_a_changed_config_is_refused(trained):
    result = run(*trained["args"])  # same config: the checkpoint is at its last step, nothing to do
    assert result.exit_code == 0, result.output
    assert len(json.loads((trained["model"] / "log.json").read_text())) == 2
    changed = list(trained["args"])
    changed[changed.index("--iters") + 1] = 3
    result = run(*changed)
    assert result.exit_code != 0
    assert "was trained with another config, data or classes" in result.output


def test_predict_and_evaluate_score_the_student(trained, data_samples, tmp_path):
    out = tmp_path / "pred"
    result = run("predict", trained["model"], "synth-0001", "--dataroot", data_samples, "--out", out,
                 "--classes", "car,truck,stroller")
    assert result.exit_code == 0, result.output
    from ovrecon.bev.export import read_bev_npz
    from ovrecon.geometry import BEVGrid

    raster = read_bev_npz(out / "bev" / f"{trained['scene'].samples[0].token}.npz")
    assert raster.classes == ("car", "truck", "stroller") and raster.grid == BEVGrid() and raster.labels.shape == (3, 200, 200)
    assert len(list((out / "bev").glob("*.npz"))) == len(trained["scene"].samples)
    result = run("evaluate", out, "--gt", data_samples, "--json")
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert report["mode"] == "raster" and report["samples"] == len(trained["scene"].samples)
    assert set(report["iou"]["per_class"]) == {"car", "trailer", "construction_vehicle", "pedestrian", "bicycle",
                                               "truck", "bus", "motorcycle"}


def test_predict_follows_the_checkpoints_mirror_average_unless_told(trained, data_samples, tmp_path):
    import numpy as np

    token = trained["scene"].samples[0].token
    scores = {}
    for flag in ((), ("--no-tta",), ("--tta",)):
        out = tmp_path / ("pred" + "".join(flag))
        result = run("predict", trained["model"], "synth-0001", "--dataroot", data_samples, "--out", out, *flag)
        assert result.exit_code == 0, result.output
        assert json.loads(result.output.strip().splitlines()[-1])["tta"] is (flag != ("--no-tta",))
        with np.load(out / "bev" / f"{token}.npz") as d:
            scores[flag] = d["scores"]
    assert np.array_equal(scores[()], scores[("--tta",)])
    assert not np.array_equal(scores[()], scores[("--no-tta",)])


def test_predict_on_the_real_keyframe(trained, real_pkl, tmp_path):
    out = tmp_path / "real"
    result = run("predict", trained["model"], "--dataroot", real_pkl, "--out", out)
    assert result.exit_code == 0, result.output
    files = list((out / "bev").glob("*.npz"))
    assert len(files) == 1


def test_predict_skips_keyframes_without_their_images_with_one_warning(trained, v0_infos, tmp_path):
    """scene-0103's infos name 40 keyframes, of which only 3950bd41 has its six images in the fixture;
    scene-0916's have none, which is a one-line error."""
    result = CliRunner().invoke(cli, ["predict", str(trained["model"]), "n008-2018-08-01-15-16-36-0400-0",
                                      "--dataroot", str(v0_infos), "--out", str(tmp_path / "p")])
    assert result.exit_code == 0, result.output
    warnings = [line for line in result.stderr.splitlines() if "skipped" in line]
    assert len(warnings) == 1 and "39 of 40 keyframe(s) skipped" in warnings[0] and "lacks every camera image" in warnings[0]
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert (summary["predicted"], summary["missing_images"], summary["skipped"]) == (1, 39, 0)
    assert [p.stem for p in (tmp_path / "p" / "bev").glob("*.npz")] == ["3950bd41f74548429c0f7700ff3d8269"]
    result = run("predict", trained["model"], "n015-2018-10-08-15-36-50+0800-0", "--dataroot", v0_infos,
                 "--out", tmp_path / "q")
    assert result.exit_code == 1
    assert result.output.strip().splitlines() == [
        f"Error: {v0_infos.parent / 'samples'}: no keyframe of scene n015-2018-10-08-15-36-50+0800-0 has the camera "
        "images predict needs"]


def test_bad_input_gives_one_line_errors(trained, tmp_path):
    result = run("distill", "--train", tmp_path, "--out", tmp_path / "m")
    assert result.exit_code != 0 and "not an `ovrecon label` run or multi-scene root (no manifest.json or dataset.json)" in result.output
    result = run("distill", "--train", trained["labels"], "--teacher", f"{trained['teacher']},{trained['teacher']}",
                 "--out", tmp_path / "m")
    assert result.exit_code != 0 and "2 teacher(s) for 1 training run(s); give one per run" in result.output
    result = run("distill", "--train", trained["labels"], "--image-size", "32by64", "--out", tmp_path / "m")
    assert result.exit_code != 0 and "expected HEIGHTxWIDTH such as 224x480" in result.output
    bad = tmp_path / "checkpoint.pt"
    bad.write_bytes(b"not a torch file")
    result = run("predict", bad, "--out", tmp_path / "p")
    assert result.exit_code == 1
    assert result.output.strip().startswith("Error:") and "unreadable checkpoint" in result.output
    assert len(result.output.strip().splitlines()) == 1


def test_class_embeddings_are_centred_and_new_classes_centred_alike(trained):
    """The checkpoint's embeddings are the training classes' minus their mean (renormalised); a class named
    only at predict time is encoded with the same text tower and moved by the same stored mean."""
    import torch

    from ovrecon.distill.predict import class_embeddings_for
    from ovrecon.distill.train import center_embeddings, embed_classes, load_checkpoint
    from ovrecon.lang.text import load_text_encoder

    state = load_checkpoint(trained["model"])
    encoder = load_text_encoder(str(trained["root"] / "clip"))
    raw = embed_classes(encoder, list(state["classes"]))
    mean = raw.mean(axis=0)
    np.testing.assert_allclose(state["text_mean"].numpy(), mean, atol=1e-6)
    np.testing.assert_allclose(state["embeddings"].numpy(), center_embeddings(raw, mean), atol=1e-6)
    got = class_embeddings_for(state, ["car", "stroller"])
    np.testing.assert_allclose(got[0], state["embeddings"][0].numpy(), atol=1e-6)
    np.testing.assert_allclose(got[1], center_embeddings(embed_classes(encoder, ["stroller"]), mean)[0], atol=1e-5)
    centred = torch.as_tensor(center_embeddings(raw, mean))
    off = (centred @ centred.T).numpy()[~np.eye(len(raw), dtype=bool)]
    assert off.max() < (raw @ raw.T)[~np.eye(len(raw), dtype=bool)].max()  # the shared direction is gone
