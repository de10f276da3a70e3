import json
import pickle

import numpy as np
import pytest

from ovrecon.dataset import open_dataset
from ovrecon.dataset.lidar import load_pcd_bin
from ovrecon.dataset.mmdet3d import load_info_pickle
from ovrecon.errors import CorruptFileError, DatasetError, ForbiddenPickleError, MissingFileError, SceneNotFoundError


def test_unknown_scene_lists_existing(tiny_shared):
    with pytest.raises(SceneNotFoundError, match="no scene 'scene-0522'; scenes: scene-0001"):
        open_dataset(tiny_shared).scene("scene-0522")


def test_not_a_dataset(tmp_path):
    with pytest.raises(DatasetError, match="no v1.0-\\* table folder"):
        open_dataset(tmp_path)
    (tmp_path / "x.txt").write_text("")
    with pytest.raises(DatasetError, match="expected a nuScenes root folder or an mmdet3d info .pkl"):
        open_dataset(tmp_path / "x.txt")


def test_truncated_pcd_bin(tmp_path):
    path = tmp_path / "x.pcd.bin"
    path.write_bytes(np.zeros(5 * 10 + 3, "<f4").tobytes())
    with pytest.raises(CorruptFileError, match=r"x\.pcd\.bin: truncated \.pcd\.bin: 212 bytes is not a multiple of 20"):
        load_pcd_bin(path)


def test_nan_points(tmp_path):
    pts = np.zeros((4, 5), "<f4")
    pts[2, 1] = np.inf
    path = tmp_path / "x.pcd.bin"
    pts.tofile(path)
    with pytest.raises(CorruptFileError, match=r"x\.pcd\.bin: 1 point\(s\) with NaN or inf"):
        load_pcd_bin(path)


def test_missing_sensor_file(tiny_root):
    sample = open_dataset(tiny_root).scene("scene-0001").samples[0]
    sample.lidar.path.unlink()
    with pytest.raises(MissingFileError, match="LiDAR file not found"):
        sample.load_lidar()


def test_non_orthonormal_calibration_names_the_table(tiny_root):
    path = tiny_root / "v1.0-mini" / "calibrated_sensor.json"
    rows = json.loads(path.read_text())
    rows[0]["rotation"] = [1.0, 0.0, 0.0, 0.8]
    path.write_text(json.dumps(rows))
    with pytest.raises(CorruptFileError, match=r"calibrated_sensor\.json: row .*quaternion norm"):
        open_dataset(tiny_root).scene("scene-0001")


class Evil:
    def __reduce__(self):
        return (print, ("pwned",))


def test_forbidden_pickle_is_refused_before_running(tmp_path, capsys):
    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps({"data_list": [Evil()]}))
    with pytest.raises(ForbiddenPickleError, match=r"evil\.pkl: pickle refers to forbidden class builtins\.print"):
        load_info_pickle(path)
    assert "pwned" not in capsys.readouterr().out
    with pytest.raises(ForbiddenPickleError):
        open_dataset(path)


def test_numpy_pickle_is_allowed(tmp_path):
    path = tmp_path / "ok.pkl"
    obj = {"a": np.arange(5, dtype=np.float32), "b": np.float64(2.5), "c": [1, "x", (2, 3)]}
    path.write_bytes(pickle.dumps(obj))
    back = load_info_pickle(path)
    np.testing.assert_array_equal(back["a"], obj["a"])
    assert back["b"] == 2.5 and back["c"] == [1, "x", (2, 3)]


def test_v0_infos_are_read_and_other_layouts_refused(tmp_path):
    path = tmp_path / "v0.pkl"
    path.write_bytes(pickle.dumps({"infos": [], "metadata": {}}))
    assert open_dataset(path).scenes() == []  # an empty v0.x file: no keyframe, no scene
    path.write_bytes(pickle.dumps({"frames": []}))
    with pytest.raises(CorruptFileError, match="expected 'data_list' \\(v1.x\\) or 'infos' \\(v0.x\\)"):
        open_dataset(path)
