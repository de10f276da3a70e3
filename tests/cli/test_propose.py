import json

import pytest
from click.testing import CliRunner

from ovrecon.cli.main import cli
from support.tiny_nuscenes import write_tiny_nuscenes


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return write_tiny_nuscenes(tmp_path_factory.mktemp("propose-tiny"))


def run(*args):
    return CliRunner().invoke(cli, list(map(str, args)))


def test_propose_writes_every_keyframe_and_resumes(tiny, tmp_path):
    out = tmp_path / "run"
    result = run("propose", "scene-0001", "--dataroot", tiny, "--out", out, "--sweeps", "2", "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output.strip().splitlines()[-1])
    assert summary["written"] == 3 and summary["skipped"] == 0 and summary["source"] == "cluster"
    files = sorted((out / "proposals").glob("*.json"))
    assert len(files) == 3
    data = json.loads(files[0].read_text())
    assert set(data) >= {"sample_token", "source", "config", "proposals"} and data["config"]["nsweeps"] == 2
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["scene"] == "scene-0001" and manifest["stages"]["proposals"]["status"] == "done"
    assert manifest["config"]["proposals"]["cluster"]["nsweeps"] == 2
    again = run("propose", "scene-0001", "--dataroot", tiny, "--out", out, "--sweeps", "2", "--json")
    assert json.loads(again.output.strip().splitlines()[-1])["skipped"] == 3
    changed = run("propose", "scene-0001", "--dataroot", tiny, "--out", out, "--sweeps", "1")
    assert changed.exit_code == 1 and "proposals were made with another source/config" in changed.output


def test_propose_imports_boxes_and_rejects_foreign_tokens(tiny, tmp_path):
    results = tmp_path / "r.json"
    results.write_text(json.dumps({"meta": {}, "results": {"not-a-token": []}}))
    result = run("propose", "scene-0001", "--dataroot", tiny, "--out", tmp_path / "run", "--boxes", results)
    assert result.exit_code == 1
    assert "none of its 1 sample token(s) belong to the scene's 3 sample(s)" in result.output


def test_propose_unknown_scene_and_bad_config(tiny, tmp_path):
    result = run("propose", "scene-9999", "--dataroot", tiny, "--out", tmp_path / "run")
    assert result.exit_code == 1 and "scene-9999" in result.output
    cfg = tmp_path / "c.yaml"
    cfg.write_text("dbscan_eps: -1\n")
    result = run("propose", "scene-0001", "--dataroot", tiny, "--config", cfg, "--out", tmp_path / "run")
    assert result.exit_code == 1 and "ClusterConfig.dbscan_eps: must be > 0, got -1" in result.output


def test_propose_real_keyframe_imports_its_own_pickle(real_pkl, tmp_path):
    scene = real_pkl.stem
    result = run("propose", scene, "--dataroot", real_pkl, "--boxes", real_pkl, "--out", tmp_path / "run", "--json")
    assert result.exit_code == 0, result.output
    (path,) = (tmp_path / "run" / "proposals").glob("*.json")
    data = json.loads(path.read_text())
    assert len(data["proposals"]) == 69 and data["source"] == f"import:{real_pkl.name}"
