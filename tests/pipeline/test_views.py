import numpy as np
import pytest

from ovrecon.bev.visibility import lidar_depth_maps
from ovrecon.geometry import Box3D, Camera, RigidTransform
from ovrecon.pipeline.views import ViewConfig, best_views, box_views, polygon_area

R_EGO_CAM = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)
K = np.array([[400.0, 0, 400], [0, 400.0, 225], [0, 0, 1]])


def camera(name="CAM_FRONT", yaw=0.0):
    Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    return Camera(name, K, 800, 450, RigidTransform.from_rt(Rz @ R_EGO_CAM, np.zeros(3), "ego", f"cam:{name}"))


def wall(x, half_width=3.0, step=0.05):
    ys, zs = np.meshgrid(np.arange(-half_width, half_width, step), np.arange(-1.5, 1.5, step))
    return np.column_stack([np.full(ys.size, x), ys.ravel(), zs.ravel()])


def test_polygon_area():
    assert polygon_area(np.array([[0, 0], [2, 0], [2, 3], [0, 3]], float)) == 6.0
    assert polygon_area(np.zeros((2, 2))) == 0.0


def test_unoccluded_box_is_fully_visible():
    box = Box3D.from_yaw([10, 0, 0], [2, 4, 1.5], 0.3, "ego")
    points = box_surface_like(box)
    (view,) = box_views([box], lidar_depth_maps([camera()], points)[0])
    # Cells on the box's silhouette edges mix the near face with the receding side face, so a
    # few samples there fail the 0.5 m margin: the fraction stays high but not exactly 1.
    assert view.visible_fraction >= 0.8
    assert view.hull_area > 0.8 * camera().project_box(box).bbox_area * 0.5
    assert view.min_depth == pytest.approx(8.0, abs=0.6)


def box_surface_like(box):
    from ovrecon.bev.visibility import box_surface_samples

    return box_surface_samples(box, 20)[0]


def test_box_behind_a_wall_is_dropped():
    box = Box3D.from_yaw([12, 0, 0], [2, 2, 1.5], 0.0, "ego")
    points = np.concatenate([wall(6.0), box_surface_like(box)])
    assert box_views([box], lidar_depth_maps([camera()], points)[0]) == []


def test_half_hidden_box_keeps_its_visible_part():
    box = Box3D.from_yaw([12, 0, 0], [4, 2, 1.5], 0.0, "ego")  # spans y in [-2, 2]
    occluder = wall(6.0, half_width=3.0)
    occluder = occluder[occluder[:, 1] < 0]  # hides the right half (y < 0)
    points = np.concatenate([occluder, box_surface_like(box)])
    (view,) = box_views([box], lidar_depth_maps([camera()], points)[0])
    assert 0.3 < view.visible_fraction < 0.7
    assert view.bbox[2] < 400 + 0.4 * 400 / 11  # the visible hull stays on the left of the centre


def test_best_view_is_the_largest():
    box = Box3D.from_yaw([6, 6, 0], [2, 4, 1.5], 0.0, "ego")
    points = box_surface_like(box)
    front, left = camera("CAM_FRONT", 0.0), camera("CAM_FRONT_LEFT", np.pi / 3)
    views = [v for dm in lidar_depth_maps([front, left], points) for v in box_views([box], dm)]
    assert {v.channel for v in views} == {"CAM_FRONT", "CAM_FRONT_LEFT"}
    best = best_views(views)[0]
    assert best.hull_area == max(v.hull_area for v in views)


def test_box_behind_camera_and_empty_inputs():
    box = Box3D.from_yaw([-10, 0, 0], [2, 4, 1.5], 0.0, "ego")
    dm = lidar_depth_maps([camera()], np.zeros((0, 3)))[0]
    assert box_views([box], dm) == []
    assert box_views([], dm) == []
    assert best_views([]) == {}
    assert ViewConfig().cell_px == 8


def test_view_between_two_pixel_rows_is_dropped():
    # A far, flat box's top face seen edge-on: its visible hull (a 200 px wide sliver, 24 px^2,
    # above min_hull_px) lies between the pixel rows 229.5 and 230.5, so no pixel is left to
    # segment (seen on a synthetic scene: a 0.87 m box at 48 m whose front hid behind a car).
    box = Box3D.from_yaw([40, 0, -0.5], [20, 1, 0.002], 0.0, "ego")
    dm = lidar_depth_maps([camera()], np.zeros((0, 3)))[0]
    config = ViewConfig().scaled(800)
    assert box_views([box], dm, config) == []
    taller = Box3D.from_yaw([40, 0, -0.5], [20, 1, 0.2], 0.0, "ego")
    (view,) = box_views([taller], dm, config)
    assert view.bbox[3] - view.bbox[1] > 1.0
