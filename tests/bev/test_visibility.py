import numpy as np
import pytest

from ovrecon.bev.visibility import box_surface_samples, estimate_visibility, visibility_token
from ovrecon.geometry import Box3D, Camera, RigidTransform


@pytest.mark.parametrize("fraction,token", [(0.0, 1), (0.39, 1), (0.4, 2), (0.59, 2), (0.6, 3), (0.8, 4), (1.0, 4)])
def test_visibility_token_bins(fraction, token):
    assert visibility_token(fraction) == token


def _front_camera():
    # OpenCV camera looking along ego +x from 1.5 m high: cam z = ego x, cam x = -ego y, cam y = -ego z.
    R = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)
    T_ego_cam = RigidTransform.from_rt(R, np.array([0.0, 0.0, 1.5]), "ego", "cam:CAM_FRONT")
    K = np.array([[800, 0, 800], [0, 800, 450], [0, 0, 1.0]])
    return Camera("CAM_FRONT", K, 1600, 900, T_ego_cam)


def _wall_points(x, half_width=6.0, top=3.0):
    y, z = np.meshgrid(np.arange(-half_width, half_width, 0.05), np.arange(0.0, top, 0.05))
    return np.stack([np.full(y.size, x), y.ravel(), z.ravel()], 1)


def test_free_view_is_fully_visible_and_occluded_is_not():
    camera = _front_camera()
    box = Box3D.from_yaw([20.0, 0.0, 1.0], [2.0, 4.0, 2.0], 0.0, "ego")
    own_face = _wall_points(18.0, 1.0, 2.0)  # the box's own near face as LiDAR returns
    assert estimate_visibility([box], [camera], own_face) == [4]
    # A wall between the camera and the box hides it.
    assert estimate_visibility([box], [camera], np.concatenate([own_face, _wall_points(10.0)])) == [1]
    # A low wall hiding the lower half: partly visible.
    token = estimate_visibility([box], [camera], np.concatenate([own_face, _wall_points(10.0, top=1.1)]))[0]
    assert token in (2, 3)


def test_box_behind_every_camera_is_invisible():
    box = Box3D.from_yaw([-20.0, 0.0, 1.0], [2.0, 4.0, 2.0], 0.0, "ego")
    assert estimate_visibility([box], [_front_camera()], np.zeros((0, 3))) == [1]


def test_surface_samples_lie_on_the_box():
    box = Box3D.from_yaw([1.0, 2.0, 0.5], [2.0, 4.0, 1.0], 0.7, "ego")
    pts, normals = box_surface_samples(box, 4)
    assert pts.shape == (96, 3) and box.contains(pts, 1e-9).all()
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
