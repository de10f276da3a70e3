import json
import pickle
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

from ovrecon.cli.main import cli
from support.tiny_nuscenes import write_tiny_nuscenes


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return write_tiny_nuscenes(tmp_path_factory.mktemp("cli-tiny"))


@pytest.fixture
def tiny_copy(tiny, tmp_path):
    root = tmp_path / "tiny"
    shutil.copytree(tiny, root, ignore=shutil.ignore_patterns(".ovrecon-index"))
    return root


def run(*args):
    return CliRunner().invoke(cli, list(map(str, args)))


def test_help_and_version():
    result = run("--help")
    assert result.exit_code == 0 and "info" in result.output
    result = run("--version")
    assert result.exit_code == 0 and "ovrecon, version" in result.output


def test_info_lists_scenes_as_json(tiny):
    result = run("info", "--dataroot", tiny, "--json")
    assert result.exit_code == 0, result.output
    rows = [json.loads(line) for line in result.stdout.splitlines()]
    assert rows == [{"scene": "scene-0001", "token": rows[0]["token"], "keyframes": 3, "duration_s": 1.0,
                     "description": "tiny test scene"}]


def test_info_scene_lists_keyframes(tiny):
    result = run("info", "scene-0001", "--dataroot", tiny, "--json")
    assert result.exit_code == 0, result.output
    rows = [json.loads(line) for line in result.stdout.splitlines()]
    assert [r["index"] for r in rows] == [0, 1, 2]
    assert all(r["lidar_points"] == 2000 and r["annotations"] == 5 and len(r["cameras"]) == 6 for r in rows)


def test_info_table_output(tiny):
    result = run("info", "--dataroot", tiny)
    assert result.exit_code == 0
    assert "scene-0001" in result.output and "keyframes" in result.output


def test_dataroot_from_environment(tiny, monkeypatch):
    monkeypatch.setenv("OVRECON_DATAROOT", str(tiny))
    result = run("info", "--json")
    assert result.exit_code == 0 and "scene-0001" in result.stdout


def test_info_real_pickle(real_pkl):
    result = run("info", "--dataroot", real_pkl, "--json")
    assert result.exit_code == 0, result.output
    (row,) = [json.loads(line) for line in result.stdout.splitlines()]
    assert row["keyframes"] == 1
    result = run("info", row["scene"], "--dataroot", real_pkl, "--json")
    (kf,) = [json.loads(line) for line in result.stdout.splitlines()]
    assert kf["lidar_points"] == 34688 and kf["annotations"] == 69 and len(kf["cameras"]) == 6


def one_line_error(result, code=1):
    assert result.exit_code == code, result.output
    assert "Traceback" not in result.output
    lines = [line for line in result.stderr.splitlines() if line.startswith("Error:")]
    assert len(lines) == 1, result.stderr
    assert all(line.startswith(("Error:", "INFO ")) for line in result.stderr.splitlines()), result.stderr
    return lines[0]


def test_unknown_scene(tiny):
    line = one_line_error(run("info", "scene-0522", "--dataroot", tiny))
    assert "no scene 'scene-0522'; scenes: scene-0001" in line


def test_missing_table(tiny_copy):
    (tiny_copy / "v1.0-mini" / "sample_annotation.json").unlink()
    line = one_line_error(run("info", "--dataroot", tiny_copy))
    assert "sample_annotation.json: missing nuScenes table" in line
    assert not (tiny_copy / ".ovrecon-index").exists() or not list((tiny_copy / ".ovrecon-index").iterdir())


def test_missing_and_truncated_sensor_files(tiny_copy):
    lidar = sorted((tiny_copy / "samples" / "LIDAR_TOP").glob("*.pcd.bin"))
    lidar[0].write_bytes(lidar[0].read_bytes()[:-7])
    line = one_line_error(run("info", "scene-0001", "--dataroot", tiny_copy))
    assert lidar[0].name in line and "truncated .pcd.bin" in line
    lidar[0].unlink()  # a missing file is listed as missing, not an error: v0.x infos name many absent files
    result = run("info", "scene-0001", "--dataroot", tiny_copy, "--json")
    assert result.exit_code == 0, result.output
    rows = [json.loads(line) for line in result.output.splitlines()]
    lacking = [r for r in rows if "LIDAR_TOP" in r["missing"]]
    assert len(lacking) == 1 and lacking[0]["missing"] == ["LIDAR_TOP"] and lacking[0]["lidar_points"] is None
    later = [r for r in rows if r["index"] > lacking[0]["index"]]  # the file is a sweep of the keyframes after it
    assert later and all(r["missing"] and r["missing"][0].startswith("sweeps 1/") for r in later)


def test_nan_points(tiny_copy):
    lidar = sorted((tiny_copy / "samples" / "LIDAR_TOP").glob("*.pcd.bin"))[1]
    pts = np.fromfile(lidar, "<f4").reshape(-1, 5)
    pts[3, 0] = np.nan
    pts.tofile(lidar)
    line = one_line_error(run("info", "scene-0001", "--dataroot", tiny_copy))
    assert lidar.name in line and "NaN or inf" in line


def test_non_orthonormal_rotation(tiny_copy):
    path = tiny_copy / "v1.0-mini" / "ego_pose.json"
    rows = json.loads(path.read_text())
    for row in rows:
        row["rotation"] = [0.5, 0.5, 0.0, 0.0]
    path.write_text(json.dumps(rows))
    line = one_line_error(run("info", "scene-0001", "--dataroot", tiny_copy))
    assert "ego_pose.json: row" in line and "quaternion norm" in line


def test_forbidden_pickle(tmp_path):
    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps({"data_list": [], "x": shutil.rmtree}))
    line = one_line_error(run("info", "--dataroot", path))
    assert "evil.pkl: pickle refers to forbidden class shutil.rmtree" in line


def test_verbose_shows_traceback(tiny):
    result = run("-v", "info", "scene-0522", "--dataroot", tiny)
    assert result.exit_code != 0
    assert result.exception is not None and "scene-0522" in str(result.exception)


def test_usage_errors_exit_2(tmp_path):
    result = run("info", "--dataroot", tmp_path / "absent")
    assert result.exit_code == 2 and "no such file or folder" in result.output
    assert run("nonsense").exit_code == 2
