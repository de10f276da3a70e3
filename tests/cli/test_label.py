import json

import pytest
from click.testing import CliRunner

from ovrecon.cli.main import cli


def run(*args):
    return CliRunner().invoke(cli, list(map(str, args)))


@pytest.mark.fixture_data
def test_label_real_keyframe_prints_the_run(real_pkl, tmp_path):
    out = tmp_path / "run"
    result = run("label", "--dataroot", real_pkl, "--out", out, "--segmenter", "box")
    assert result.exit_code == 0, result.output
    assert result.stdout.strip() == str(out)
    assert "1 keyframe(s) labeled" in result.stderr
    again = run("label", "--dataroot", real_pkl, "--out", out, "--segmenter", "box")
    assert "0 keyframe(s) labeled, 1 already done" in again.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["command"].startswith("ovrecon")
    assert manifest["config"]["label"]["pipeline"]["occluded_min_points"] == 10
    paper = tmp_path / "paper"
    result = run("label", "--dataroot", real_pkl, "--out", paper, "--segmenter", "box", "--drop-occluded")
    assert result.exit_code == 0, result.output
    assert json.loads((paper / "manifest.json").read_text())["config"]["label"]["pipeline"]["occluded_min_points"] is None
    result = run("label", "--dataroot", real_pkl, "--out", tmp_path / "bad", "--occluded-min-points", "0")
    assert result.exit_code == 2 and "0 is not in the range x>=1" in result.output


def test_sam_and_clip_need_local_weights(real_pkl, tmp_path):
    result = run("label", "--dataroot", real_pkl, "--out", tmp_path, "--segmenter", "sam")
    assert result.exit_code == 2 and "--segmenter sam needs --sam-model" in result.output
    result = run("label", "--dataroot", real_pkl, "--out", tmp_path, "--classifier", "clip")
    assert result.exit_code == 2 and "needs --clip-model" in result.output


def test_missing_model_directory_is_one_line(real_pkl, tmp_path):
    result = run("label", "--dataroot", real_pkl, "--out", tmp_path / "r", "--segmenter", "sam",
                 "--sam-model", tmp_path / "no-such-model")
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output and "no-such-model" in result.stderr


def test_unknown_class_and_bad_option(real_pkl, tmp_path):
    result = run("label", "--dataroot", real_pkl, "--out", tmp_path / "r", "--classes", "unicorn")
    assert result.exit_code == 1 and "unicorn" in result.stderr
    result = run("label", "--dataroot", real_pkl, "--segmenter-option", "iterations")
    assert result.exit_code == 2 and "expected KEY=VALUE" in result.output


def test_unknown_scene(real_pkl):
    result = run("label", "scene-0522", "--dataroot", real_pkl)
    assert result.exit_code == 1 and "no scene 'scene-0522'" in result.stderr
