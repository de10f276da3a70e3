import numpy as np
import pytest

from ovrecon.errors import FrameMismatchError, InvalidValueError, ShapeError
from ovrecon.geometry import Box3D, RigidTransform, yaw_to_quat


def test_corners_match_devkit():
    data_classes = pytest.importorskip("nuscenes.utils.data_classes")
    pyquaternion = pytest.importorskip("pyquaternion")
    rng = np.random.default_rng(0)
    for _ in range(10):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        center, wlh = rng.normal(size=3) * 10, rng.uniform(0.5, 5, 3)
        ours = Box3D(center, wlh, q, "ego")
        theirs = data_classes.Box(center, wlh, pyquaternion.Quaternion(q))
        np.testing.assert_allclose(ours.corners(), theirs.corners().T, atol=1e-9)


def test_yaw_convention_length_along_heading():
    box = Box3D.from_yaw([0, 0, 0], [2.0, 4.0, 1.5], np.pi / 2, "ego")  # w=2, l=4, heading +y
    assert box.yaw == pytest.approx(np.pi / 2)
    assert box.contains(np.array([[0, 1.9, 0], [1.9, 0, 0]])).tolist() == [True, False]


def test_from_mmdet3d_swaps_lw_to_wlh():
    box = Box3D.from_mmdet3d(np.array([1, 2, 3, 4.0, 2.0, 1.5, 0.3]), "lidar")
    np.testing.assert_allclose(box.wlh, [2.0, 4.0, 1.5])
    assert box.yaw == pytest.approx(0.3)
    np.testing.assert_allclose(box.center, [1, 2, 3])


def test_footprint_is_bottom_face_counter_clockwise():
    box = Box3D.from_yaw([10, 5, 1], [2.0, 4.0, 2.0], 0.0, "ego")
    fp = box.footprint()
    np.testing.assert_allclose(fp, [[12, 4], [12, 6], [8, 6], [8, 4]])
    area = 0.5 * np.sum(fp[:, 0] * np.roll(fp[:, 1], -1) - np.roll(fp[:, 0], -1) * fp[:, 1])
    assert area == pytest.approx(8.0)  # positive: counter-clockwise


def test_transform_moves_box_and_checks_frame():
    T = RigidTransform.from_quat(yaw_to_quat(np.pi / 2), np.array([1.0, 0, 0]), "global", "ego")
    box = Box3D.from_yaw([1, 0, 0], [1, 2, 1], 0.0, "ego").transform(T)
    np.testing.assert_allclose(box.center, [1, 1, 0], atol=1e-12)
    assert box.yaw == pytest.approx(np.pi / 2)
    assert box.frame == "global"
    with pytest.raises(FrameMismatchError):
        box.transform(T)


def test_bad_boxes():
    with pytest.raises(InvalidValueError, match="wlh: values must be > 0"):
        Box3D.from_yaw([0, 0, 0], [1, 0, 1], 0, "ego")
    with pytest.raises(InvalidValueError, match="center: 1 non-finite"):
        Box3D.from_yaw([0, np.nan, 0], [1, 1, 1], 0, "ego")
    with pytest.raises(ShapeError, match=r"center: expected shape \(3\), got \(2,\)"):
        Box3D(np.zeros(2), np.ones(3), np.array([1.0, 0, 0, 0]), "ego")


def test_dict_round_trip():
    box = Box3D.from_yaw([1, 2, 3], [1, 2, 3], 0.7, "ego")
    back = Box3D.from_dict(box.to_dict())
    np.testing.assert_allclose(back.corners(), box.corners())
