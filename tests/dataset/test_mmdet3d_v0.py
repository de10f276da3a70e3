"""The mmdet3d v0.x info reader: against the real scene-0103 fixture, and crafted v0.x pickles."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ovrecon.cli.main import cli
from ovrecon.dataset import open_dataset
from ovrecon.dataset.mmdet3d_v0 import MMDet3DInfosV0, open_info_pickle
from ovrecon.dataset.model import missing_sensor_files
from ovrecon.errors import CorruptFileError

FIXTURE = Path(__file__).resolve().parents[2].parent / "shared" / "fixtures" / "nuscenes-scene-0103"
INFOS = FIXTURE / "nuscenes_infos_val.pkl"
SCENE = "n008-2018-08-01-15-16-36-0400-0"
LIDAR_TOKEN, CAMERA_TOKEN = "fdc39b23ab4242eda6ec5e1e6574fe33", "3950bd41f74548429c0f7700ff3d8269"
needs_fixture = pytest.mark.skipif(not INFOS.is_file(), reason="../shared/fixtures is absent (a fresh clone has no ../shared)")


def _raw_info(token: str) -> dict:
    with open(INFOS, "rb") as f:
        return next(i for i in pickle.load(f)["infos"] if i["token"] == token)  # the trusted fixture: the oracle


@pytest.fixture(scope="module")
def scene():
    return open_dataset(INFOS).scene(SCENE)


@needs_fixture
@pytest.mark.fixture_data
def test_scenes_are_grouped_by_log_and_named_for_info():
    dataset = open_dataset(INFOS)
    summaries = {s.name: s for s in dataset.scenes()}
    assert sorted(summaries) == [SCENE, "n015-2018-10-08-15-36-50+0800-0"]
    assert [summaries[n].num_samples for n in sorted(summaries)] == [40, 41]
    assert all(dataset.complete_keyframes(n) == 0 for n in summaries)  # no keyframe of the fixture has all its files
    assert isinstance(dataset.sources[0], MMDet3DInfosV0) and dataset.sources[0].legacy_boxes


@needs_fixture
@pytest.mark.fixture_data
def test_missing_files_are_listed_per_keyframe(scene):
    assert missing_sensor_files(scene.sample(LIDAR_TOKEN)) == [
        "CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT", "sweeps 9/9"]
    assert missing_sensor_files(scene.sample(CAMERA_TOKEN)) == ["LIDAR_TOP", "sweeps 9/9"]
    result = CliRunner().invoke(cli, ["info", SCENE, "--dataroot", str(INFOS), "--json"])
    assert result.exit_code == 0, result.output
    rows = {r["token"]: r for r in map(json.loads, result.output.splitlines())}
    assert rows[LIDAR_TOKEN]["lidar_points"] == 34784 and rows[CAMERA_TOKEN]["lidar_points"] is None
    assert len(rows) == 40


@needs_fixture
@pytest.mark.fixture_data
def test_camera_poses_reproduce_the_infos_sensor2lidar(scene):
    sample, raw = scene.sample(LIDAR_TOKEN), _raw_info(LIDAR_TOKEN)
    for channel, cam in raw["cams"].items():
        T_lidar_cam = np.eye(4)
        T_lidar_cam[:3, :3], T_lidar_cam[:3, 3] = cam["sensor2lidar_rotation"], cam["sensor2lidar_translation"]
        expected = sample.T_ego_lidar.matrix @ T_lidar_cam
        np.testing.assert_allclose(sample.camera(channel).T_ego_cam.matrix, expected, atol=1e-6)
        np.testing.assert_allclose(sample.camera(channel).K, cam["cam_intrinsic"])
    assert sample.cameras["CAM_FRONT"].camera.width == 1600  # image absent: nuScenes' size


@needs_fixture
@pytest.mark.fixture_data
def test_boxes_reproduce_num_lidar_pts_and_head_along_their_velocity(scene):
    sample = scene.sample(LIDAR_TOKEN)
    points = sample.load_lidar(1).xyz
    counts = np.array([a.box.contains(points).sum() for a in sample.annotations])
    expected = np.array([a.num_lidar_pts for a in sample.annotations])
    assert len(expected) == 55 and (counts == expected).mean() >= 0.9  # 0.76 when read as [l, w, yaw]
    cosines = []
    for s in scene.samples:
        for a in s.annotations:
            if a.velocity is not None and np.hypot(*a.velocity) > 3 and a.category == "car":
                heading = a.box.rotation[:2, 0]
                cosines.append(heading @ a.velocity / np.hypot(*a.velocity))
    assert len(cosines) > 20 and np.median(cosines) > 0.99


def _write_v0(tmp_path: Path, edit=None, boxes=None) -> Path:
    """A one-keyframe v0.x pickle with a 3-point LiDAR file beside it."""
    (tmp_path / "samples" / "LIDAR_TOP").mkdir(parents=True)
    np.zeros((3, 5), np.float32).tofile(tmp_path / "samples" / "LIDAR_TOP" / "log-a__LIDAR_TOP__1.pcd.bin")
    q = [1.0, 0.0, 0.0, 0.0]
    info = {
        "token": "t0", "timestamp": 1_533_151_612_397_179, "lidar_path": "./data/nuscenes/samples/LIDAR_TOP/log-a__LIDAR_TOP__1.pcd.bin",
        "lidar2ego_translation": [1.0, 0.0, 1.8], "lidar2ego_rotation": q,
        "ego2global_translation": [600.0, 1600.0, 0.0], "ego2global_rotation": q, "sweeps": [], "cams": {},
        "gt_boxes": np.array([[10.0, 0.0, 0.0, 2.0, 4.0, 1.5, 0.0]]) if boxes is None else boxes,
        "gt_names": np.array(["car"]), "gt_velocity": np.zeros((1, 2)), "num_lidar_pts": np.array([5]),
    }
    if edit:
        edit(info)
    path = tmp_path / "infos.pkl"
    path.write_bytes(pickle.dumps({"infos": [info], "metadata": {"version": "v1.0-mini"}}, protocol=2))
    return path


def test_crafted_v0_pickle_reads_legacy_boxes(tmp_path):
    reader = open_info_pickle(_write_v0(tmp_path))
    assert isinstance(reader, MMDet3DInfosV0) and reader.legacy_boxes
    sample = reader.scene("log-a-0").samples[0]
    box = sample.annotations[0].box  # [w=2, l=4, yaw_v0=0] -> l=4 along heading -pi/2 in the LiDAR frame
    np.testing.assert_allclose(box.wlh, [2.0, 4.0, 1.5])
    lidar_heading = sample.T_ego_lidar.inverse().rotation @ box.rotation[:, 0]
    np.testing.assert_allclose(lidar_heading, [0.0, -1.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(sample.annotations[0].box.center, [11.0, 0.0, 1.8])
    assert missing_sensor_files(sample) == []


def test_v1_style_boxes_in_an_infos_file_are_told_by_their_shape(tmp_path):
    reader = open_info_pickle(_write_v0(tmp_path, boxes=np.array([[10.0, 0.0, 0.0, 4.0, 2.0, 1.5, 0.3]])))
    assert not reader.legacy_boxes
    assert reader.scene("log-a-0").samples[0].annotations[0].box.yaw == pytest.approx(0.3)


@pytest.mark.parametrize("lidar_path", ["../../outside/log-a__LIDAR_TOP__1.pcd.bin", "/etc/log-a__LIDAR_TOP__1.pcd.bin"])
def test_data_paths_never_leave_the_pickles_folder(tmp_path, lidar_path):
    outside = tmp_path.parent / "outside"
    outside.mkdir(exist_ok=True)
    reader = open_info_pickle(_write_v0(tmp_path / "root", lambda i: i.update(lidar_path=lidar_path)))
    path = reader.scene("log-a-0").samples[0].lidar.path
    assert path == tmp_path / "root" / "samples" / "LIDAR_TOP" / "log-a__LIDAR_TOP__1.pcd.bin"


@pytest.mark.parametrize("edit, words", [
    (lambda i: i.update(ego2global_translation=[1e308, 0.0, 0.0]), "infos[0]: field 'ego2global_translation'"),
    (lambda i: i.update(lidar2ego_rotation=[0.0, 0.0, 0.0, 0.0]), "field 'lidar2ego_rotation': quaternion norm"),
    (lambda i: i.update(timestamp=-5), "infos[0]: field 'timestamp'"),
    (lambda i: i.pop("lidar2ego_translation"), "infos[0]: missing key 'lidar2ego_translation'"),
    (lambda i: i.update(lidar_path=".."), "field 'lidar_path': '..' names no file"),
    (lambda i: i.update(gt_names=np.array(["car", "car"])), "expected N x 7 boxes and N gt_names"),
    (lambda i: i["cams"].update(CAM_FRONT={"type": "CAM_BACK"}), "infos[0].cams.CAM_FRONT: field 'type'"),
    (lambda i: i["cams"].update({"../CAM": {}}), "field 'channel'"),
], ids=["absurd-pose", "zero-quaternion", "negative-time", "missing-key", "dotdot-path", "names-count", "cam-type",
        "channel-path"])
def test_bad_v0_records_are_refused_naming_the_record(tmp_path, edit, words):
    path = _write_v0(tmp_path, edit)
    with pytest.raises(CorruptFileError) as info:
        dataset = open_dataset(path)
        dataset.scene(dataset.default_scene())
    message = str(info.value)
    assert message.startswith(str(path)) and words in message and "\n" not in message


def test_neither_layout_is_refused(tmp_path):
    path = tmp_path / "other.pkl"
    path.write_bytes(pickle.dumps({"frames": []}))
    with pytest.raises(CorruptFileError, match=r"other\.pkl: not an mmdet3d info file: expected 'data_list' \(v1\.x\) "
                                               r"or 'infos' \(v0\.x\), got a dict with keys \['frames'\]"):
        open_dataset(path)


@needs_fixture
@pytest.mark.fixture_data
@pytest.mark.slow
def test_propose_and_evaluate_score_the_lidar_keyframe_and_label_runs_on_the_camera_one(tmp_path):
    runner = CliRunner()
    result = runner.invoke(cli, ["propose", SCENE, "--dataroot", str(INFOS), "--sweeps", "1", "--out", str(tmp_path / "p")])
    assert result.exit_code == 0, result.output
    assert "39 of 40 keyframe(s) skipped" in result.stderr
    assert [p.stem for p in (tmp_path / "p" / "proposals").glob("*.json")] == [LIDAR_TOKEN]
    result = runner.invoke(cli, ["evaluate", str(tmp_path / "p"), "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output.strip().splitlines()[-1])
    assert report["samples"] == 1 and report["boxes"]["vehicle"]["iou>=0.3"]["gt"] == 8  # countable: >= 10 points, <= 50 m
    result = runner.invoke(cli, ["label", SCENE, "--dataroot", str(INFOS), "--boxes", str(INFOS), "--segmenter", "box",
                                 "--out", str(tmp_path / "l")])
    assert result.exit_code == 0, result.output
    # the camera keyframe from its images, the LiDAR one from its points alone (no masks)
    assert sorted(p.stem for p in (tmp_path / "l" / "boxes").glob("*.json")) == [CAMERA_TOKEN, LIDAR_TOKEN]
    assert len(list((tmp_path / "l" / "masks" / CAMERA_TOKEN).glob("CAM_*.png"))) == 6
    assert not (tmp_path / "l" / "masks" / LIDAR_TOKEN).exists()


def test_absurd_gt_boxes_are_refused_naming_the_box(tmp_path):
    path = _write_v0(tmp_path, boxes=np.array([[1e9, 0.0, 0.0, 2.0, 4.0, 1.5, 0.0]]))
    with pytest.raises(CorruptFileError, match=r"infos\[0\]\.gt_boxes\[0\]: field 'xyz'"):
        open_dataset(path).scene("log-a-0")
