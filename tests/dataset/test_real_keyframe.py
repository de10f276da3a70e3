"""The real nuScenes keyframe of ../shared/fixtures, read through its mmdet3d info pickle."""

import numpy as np
import pytest

from ovrecon.dataset import CAMERA_CHANNELS, open_dataset

pytestmark = pytest.mark.fixture_data


@pytest.fixture(scope="module")
def sample(real_pkl):
    ds = open_dataset(real_pkl)
    return ds.scene(ds.default_scene()).samples[0]


def test_counts(sample):
    assert sample.token == "ca9a282c9e77460f8360f564131a8af5"
    assert len(sample.load_lidar()) == 34688
    assert sorted(sample.cameras) == sorted(CAMERA_CHANNELS)
    assert len(sample.annotations) == 69


def test_lidar_projects_inside_every_camera(sample):
    points = sample.load_lidar().xyz
    for channel in CAMERA_CHANNELS:
        camera = sample.camera(channel)
        assert (camera.width, camera.height) == (1600, 900)
        assert 2500 < camera.project(points).valid.sum() < 5500, channel


def test_points_in_boxes_reproduce_num_lidar_pts(sample):
    points = sample.load_lidar().xyz
    ratios = [a.box.contains(points).sum() / a.num_lidar_pts for a in sample.annotations if a.num_lidar_pts > 0]
    assert np.median(ratios) == 1.0
    assert np.mean(np.isclose(ratios, 1.0)) > 0.8


def test_lidar_y_is_ego_forward(sample):
    np.testing.assert_allclose(sample.T_ego_lidar.rotation @ [0, 1, 0], [1, 0, 0], atol=0.03)


def test_classes_of_the_keyframe(sample):
    classes = [a.detection_class for a in sample.annotations]
    assert classes.count("car") == 8 and classes.count("truck") == 2 and classes.count("bus") == 1
    assert classes.count("pedestrian") == 30 and classes.count(None) == 1


def test_camera_poses_fold_in_ego_motion(sample):
    """T_ego_cam from lidar2cam equals the chain through the camera's own ego pose."""
    for image in sample.cameras.values():
        chain = sample.T_global_ego.inverse() @ image.T_global_egocam @ image.T_egocam_cam
        np.testing.assert_allclose(chain.matrix, image.camera.T_ego_cam.matrix, atol=1e-6)
