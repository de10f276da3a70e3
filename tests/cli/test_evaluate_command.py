import json

import pytest
from click.testing import CliRunner

from ovrecon.cli.main import cli
from ovrecon.dataset import open_dataset
from ovrecon.labels import LabeledBox, write_labeled_boxes
from ovrecon.run import RunDirectory
from support.tiny_nuscenes import write_tiny_nuscenes


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return write_tiny_nuscenes(tmp_path_factory.mktemp("evaluate-tiny"))


def run(*args):
    return CliRunner().invoke(cli, list(map(str, args)))


def test_evaluate_proposal_run(tiny, tmp_path):
    out = tmp_path / "run"
    assert run("propose", "scene-0001", "--dataroot", tiny, "--out", out).exit_code == 0
    result = run("evaluate", out, "--json")
    assert result.exit_code == 0, result.output
    report = json.loads(result.output.strip().splitlines()[-1])
    assert report["mode"] == "proposals" and report["samples"] == 3 and report["iou"]["base"] is None
    assert set(report["boxes"]) == {"criteria", "vehicle", "object"}
    assert (out / "report.json").is_file() and "# ovrecon evaluation" in (out / "report.md").read_text()


def test_evaluate_labeled_run_with_gt_boxes_scores_one(tiny, tmp_path):
    scene = open_dataset(tiny).scene("scene-0001")
    run_dir = RunDirectory(tmp_path / "run")
    run_dir.start(command="test", scene="scene-0001", dataroot=str(tiny))
    for s in scene.samples:
        boxes = [LabeledBox(a.box, a.detection_class, 1.0, {}, a.visibility, "gt") for a in s.annotations
                 if a.detection_class]
        write_labeled_boxes(run_dir.boxes_path(s.token), s.token, boxes)
    result = run("evaluate", run_dir.root, "--split", "base=car,pedestrian;novel=truck", "--json")
    assert result.exit_code == 0, result.output
    report = json.loads(result.output.strip().splitlines()[-1])
    assert report["mode"] == "labeled"
    for v in report["iou"]["per_class"].values():
        assert v in (None, 1.0)
    assert all(r in (None, 1.0) for r in report["statistics"]["ratio"].values())


def test_evaluate_bad_split_and_empty_run(tmp_path):
    result = run("evaluate", tmp_path, "--split", "rare=car")
    assert result.exit_code == 2 and "unknown group 'rare'" in result.output
    result = run("evaluate", tmp_path, "--gt", tmp_path)
    assert result.exit_code == 1 and "manifest names no scene/dataroot" in result.output
