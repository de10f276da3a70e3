import numpy as np
import pytest

from ovrecon.errors import InvalidValueError
from ovrecon.geometry import Box3D, Camera, RigidTransform, convex_hull

# A camera at the ego origin looking along +x (ego) = +z (cam): x_cam = -y_ego, y_cam = -z_ego.
R_EGO_CAM = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)
K = np.array([[100.0, 0, 80], [0, 100.0, 45], [0, 0, 1]])


def front_camera():
    return Camera("CAM_FRONT", K, 160, 90, RigidTransform.from_rt(R_EGO_CAM, np.zeros(3), "ego", "cam:CAM_FRONT"))


def test_projection_follows_opencv_axes():
    proj = front_camera().project(np.array([[10.0, 0, 0], [10.0, 1.0, 0], [10.0, 0, 1.0], [-10.0, 0, 0]]))
    np.testing.assert_allclose(proj.uv[:3], [[80, 45], [70, 45], [80, 35]])  # left -> smaller u, up -> smaller v
    np.testing.assert_allclose(proj.depth, [10, 10, 10, -10])
    assert proj.valid.tolist() == [True, True, True, False]


def test_projection_matches_devkit_view_points():
    geometry = pytest.importorskip("nuscenes.utils.geometry_utils")
    rng = np.random.default_rng(0)
    pts = rng.uniform([1, -5, -2], [30, 5, 2], (50, 3))
    cam = front_camera()
    ours = cam.project(pts)
    theirs = geometry.view_points(cam.T_cam_ego.apply(pts).T, K, normalize=True)[:2].T
    np.testing.assert_allclose(ours.uv, theirs, atol=1e-9)


def test_box_in_front_projects_to_its_corner_hull():
    cam = front_camera()
    proj = cam.project_box(Box3D.from_yaw([10, 0, 0], [2, 2, 2], 0.0, "ego"))
    assert proj.visible
    u0, v0, u1, v1 = proj.bbox
    assert (u0, u1) == pytest.approx((80 - 100 / 9, 80 + 100 / 9))  # nearest face at 9 m
    assert (v0, v1) == pytest.approx((45 - 100 / 9, 45 + 100 / 9))
    assert proj.min_depth == pytest.approx(9.0)


def test_box_crossing_near_plane_is_clipped_not_mirrored():
    cam = front_camera()
    proj = cam.project_box(Box3D.from_yaw([0.5, 0, 0], [2, 4, 2], 0.0, "ego"))  # spans x in [-1.5, 2.5]
    assert proj.visible
    assert proj.min_depth == pytest.approx(0.1)
    assert proj.bbox == (0.0, 0.0, 160.0, 90.0)  # the near cap fills the view
    behind = cam.project_box(Box3D.from_yaw([-5, 0, 0], [1, 1, 1], 0.0, "ego"))
    assert not behind.visible and len(behind.hull) == 0


def test_convex_hull_square_with_inner_points():
    pts = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5], [0.2, 0.7]])
    hull = convex_hull(pts)
    assert len(hull) == 4
    assert {tuple(p) for p in hull} == {(0, 0), (1, 0), (1, 1), (0, 1)}


def test_bad_intrinsics():
    with pytest.raises(InvalidValueError, match="positive focal lengths"):
        Camera("X", np.diag([-1.0, 1, 1]), 10, 10, RigidTransform.identity("cam:X"))
    with pytest.raises(InvalidValueError, match="image size must be positive"):
        Camera("X", K, 0, 10, RigidTransform.identity("cam:X"))
