"""The validation layer (ovrecon/dataset/schema.py): each check's accepted values and its one-line messages."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from ovrecon.dataset import schema
from ovrecon.errors import CorruptFileError, MissingFileError
from ovrecon.geometry import matrix_to_quat, quat_to_matrix, yaw_to_quat

P = "table.json"


def test_pose_gives_the_matrix_of_a_wxyz_quaternion():
    q = yaw_to_quat(0.3)
    M = schema.check_pose(P, "row a", q.tolist(), [1.0, 2.0, 3.0])
    np.testing.assert_allclose(M[:3, :3], quat_to_matrix(q))
    np.testing.assert_allclose(M[:3, 3], [1, 2, 3])
    np.testing.assert_allclose(matrix_to_quat(M[:3, :3]), q)


@pytest.mark.parametrize("rotation, translation, words", [
    ([1, 0, 0, 0], [1e308, 0, 0], "row a: field 'translation': translation 1e+308 m is beyond the bound of 1e+07 m"),
    ([1, 0, 0, 0], [float("nan"), 0, 0], "row a: field 'translation': 1 non-finite value(s)"),
    ([0, 0, 0, 0], [0, 0, 0], "row a: field 'rotation': quaternion norm 0 is not ~1"),
    ([1, 0, 0], [0, 0, 0], "row a: field 'rotation': expected shape (4,), got (3,)"),
    ("wxyz", [0, 0, 0], "row a: field 'rotation': expected numbers of shape (4,), got 'wxyz'"),
    ([1, 0, 0, 0], [[1], [2], [3]], "field 'translation': expected shape (3,), got (3, 1)"),
])
def test_pose_errors(rotation, translation, words):
    with pytest.raises(CorruptFileError, match="^table.json: ") as info:
        schema.check_pose(P, "row a", rotation, translation)
    assert words in str(info.value) and "\n" not in str(info.value)


def test_mount_offsets_have_their_own_bound():
    schema.check_pose(P, "row a", [1, 0, 0, 0], [999, 0, 0], max_translation=schema.MAX_MOUNT_OFFSET_M)
    with pytest.raises(CorruptFileError, match=r"beyond the bound of 1000 m$"):
        schema.check_pose(P, "row a", [1, 0, 0, 0], [1001, 0, 0], max_translation=schema.MAX_MOUNT_OFFSET_M)


def test_transform_checks_rotation_last_row_and_translation():
    M = np.eye(4)
    M[:3, 3] = [5, 6, 7]
    np.testing.assert_array_equal(schema.check_transform(P, "data_list[0]", "ego2global", M.tolist()), M)
    bad = M.copy()
    bad[0, 0] = 2.0
    with pytest.raises(CorruptFileError, match=r"data_list\[0\]: field 'ego2global': rotation is not orthonormal"):
        schema.check_transform(P, "data_list[0]", "ego2global", bad)
    bad = M.copy()
    bad[:3, :3] = np.diag([1, 1, -1])  # a reflection
    with pytest.raises(CorruptFileError, match="det = -1"):
        schema.check_transform(P, "data_list[0]", "ego2global", bad)
    bad = M.copy()
    bad[3] = [0, 0, 1, 1]
    with pytest.raises(CorruptFileError, match=r"last row must be \[0, 0, 0, 1\]"):
        schema.check_transform(P, "data_list[0]", "ego2global", bad)
    bad = M.copy()
    bad[1, 3] = -2e7
    with pytest.raises(CorruptFileError, match="translation 2e\\+07 m"):
        schema.check_transform(P, "data_list[0]", "ego2global", bad)


def test_intrinsics():
    K = [[1266.4, 0, 816.3], [0, 1266.4, 491.5], [0, 0, 1]]
    np.testing.assert_array_equal(schema.check_intrinsics(P, "row c", "camera_intrinsic", K, 1600, 900), K)
    cases = [
        ([[0.5, 0, 800], [0, 0.5, 450], [0, 0, 1]], "focal lengths must lie in [1, 100000] px, got fx=0.5, fy=0.5"),
        ([[1e6, 0, 800], [0, 1e6, 450], [0, 0, 1]], "focal lengths must lie in"),
        ([[1266, 0, 5000], [0, 1266, 450], [0, 0, 1]], "principal point (5000, 450) lies far outside the 1600 x 900 image"),
        ([[1266, 0, 800], [0, 1266, 450], [0, 1, 1]], "last row must be [0, 0, 1]"),
        ([[1266, 0, 800], [0, 1266, 450]], "expected shape (3, 3), got (2, 3)"),
    ]
    for K, words in cases:
        with pytest.raises(CorruptFileError) as info:
            schema.check_intrinsics(P, "row c", "camera_intrinsic", K, 1600, 900)
        assert f"row c: field 'camera_intrinsic': {words}" in str(info.value)


def test_image_size():
    assert schema.check_image_size(P, "row s", 1600, 900.0) == (1600, 900)
    for width, height, words in [(40000, 900, "field 'width': image side 40000 px outside [16, 16384]"),
                                 (1600, 8, "field 'height': image side 8 px"),
                                 ("wide", 900, "field 'width': expected an integer, got 'wide'"),
                                 (True, 900, "expected an integer, got True")]:
        with pytest.raises(CorruptFileError) as info:
            schema.check_image_size(P, "row s", width, height)
        assert words in str(info.value)


def test_timestamps():
    assert schema.check_timestamp_us(P, "row s", "timestamp", 1_532_402_927_647_951) == 1_532_402_927_647_951
    assert schema.check_timestamp_us(P, "row s", "timestamp", 1.5e15) == 1_500_000_000_000_000
    for value, words in [(-5, "-5 us is not a time between 2000 and 2100"), (1.6e9, "1600000000 us"),
                         (10**30, "not a time between"), (1.6e18, "not a time"), (float("inf"), "inf is not finite"),
                         (1.5e15 + 0.5, "expected an integer"), ("noon", "expected an integer, got 'noon'")]:
        with pytest.raises(CorruptFileError) as info:
            schema.check_timestamp_us(P, "row s", "timestamp", value)
        assert words in str(info.value)


def test_keyframe_timestamps():
    t = 1_600_000_000_000_000
    schema.check_keyframe_timestamps(P, "row s", t, {"LIDAR_TOP": ("row l", t), "CAM_FRONT": ("row c", t - 45_000)})
    with pytest.raises(CorruptFileError, match=r"row s: field 'timestamp': 1600000000000000 is \+0\.500 s from its "
                                               r"CAM_BACK keyframe \(row b\); at most 0\.1 s apart"):
        schema.check_keyframe_timestamps(P, "row s", t, {"LIDAR_TOP": ("row l", t), "CAM_BACK": ("row b", t + 500_000)})


def test_unique_channels():
    schema.check_unique_channels(P, "sample s", [("row a", "CAM_FRONT"), ("row b", "CAM_BACK")])
    with pytest.raises(CorruptFileError, match=r"^table.json: sample s: two records of channel CAM_FRONT "
                                               r"\(row a and row c\); one sensor per channel expected$"):
        schema.check_unique_channels(P, "sample s", [("row a", "CAM_FRONT"), ("row b", "CAM_BACK"), ("row c", "CAM_FRONT")])
    with pytest.raises(CorruptFileError, match=r"^table.json: two records"):  # a whole table: no record part
        schema.check_unique_channels(P, "", [("row a", "CAM_FRONT"), ("row c", "CAM_FRONT")])


def test_image_file_header_against_the_declared_size(tmp_path):
    path = tmp_path / "cam.jpg"
    Image.new("RGB", (320, 180)).save(path)
    assert schema.check_image_file(path, 320, 180) == (320, 180)
    with pytest.raises(CorruptFileError, match=r"cam.jpg: camera image is 320 x 180 px but its record \(CAM_FRONT\) "
                                               r"declares 1600 x 900$"):
        schema.check_image_file(path, 1600, 900, "CAM_FRONT")
    with pytest.raises(MissingFileError, match="camera image not found"):
        schema.check_image_file(tmp_path / "none.jpg", 320, 180)
    (tmp_path / "folder.jpg").mkdir()
    with pytest.raises(CorruptFileError, match="camera image is a folder, not a regular file"):
        schema.check_image_file(tmp_path / "folder.jpg", 320, 180)


def test_only_the_header_is_read(tmp_path, monkeypatch):
    """check_image_file never decodes: Image.load is not called."""
    path = tmp_path / "cam.png"
    Image.new("RGB", (64, 32)).save(path)
    calls = []
    real = Image.Image.load
    monkeypatch.setattr(Image.Image, "load", lambda self, *a: calls.append(1) or real(self, *a))
    schema.check_image_file(path, 64, 32)
    assert not calls


def test_as_corrupt_names_the_record():
    assert str(schema.as_corrupt(RecursionError(), P, "data_list[3]")) == "table.json: data_list[3]: values nested too deeply"
    error = schema.as_corrupt(OverflowError("int too large\nto convert"), P, "row t")
    assert str(error) == "table.json: row t: malformed value (OverflowError: int too large to convert)"
    kept = CorruptFileError("other.json", "x")
    assert schema.as_corrupt(kept, P, "row t") is kept
