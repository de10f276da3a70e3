"""ovrecon's nuScenes reader against the official devkit, to 1e-6."""

import numpy as np
import pytest

from ovrecon.dataset import open_dataset

nuscenes = pytest.importorskip("nuscenes.nuscenes")
data_classes = pytest.importorskip("nuscenes.utils.data_classes")


@pytest.fixture(scope="module")
def both(tiny_shared):
    nusc = nuscenes.NuScenes("v1.0-mini", str(tiny_shared), verbose=False)
    scene = open_dataset(tiny_shared).scene("scene-0001")
    return nusc, scene


def test_samples_in_order(both):
    nusc, scene = both
    rec = nusc.get("scene", nusc.scene[0]["token"])
    tokens, token = [], rec["first_sample_token"]
    while token:
        tokens.append(token)
        token = nusc.get("sample", token)["next"]
    assert [s.token for s in scene.samples] == tokens


def test_boxes_in_global_ego_and_sensor_frames(both):
    nusc, scene = both
    for sample in scene.samples:
        rec = nusc.get("sample", sample.token)
        ours = {a.token: a for a in sample.annotations}
        assert set(ours) == set(rec["anns"])
        for token in rec["anns"]:
            theirs = nusc.get_box(token)
            box_global = ours[token].box.transform(sample.T_global_ego)
            np.testing.assert_allclose(box_global.corners(), theirs.corners().T, atol=1e-6)
        for channel, sd_token in rec["data"].items():
            _, boxes, K = nusc.get_sample_data(sd_token)
            if channel == "LIDAR_TOP":
                T_sensor_ego = sample.T_ego_lidar.inverse()
            else:
                T_sensor_ego = sample.camera(channel).T_cam_ego
                np.testing.assert_allclose(sample.camera(channel).K, K, atol=1e-9)
            for box in boxes:
                ours_sensor = ours[box.token].box.transform(T_sensor_ego)
                np.testing.assert_allclose(ours_sensor.corners(), box.corners().T, atol=1e-6)


def test_annotation_fields(both):
    nusc, scene = both
    ann = scene.samples[0].annotations[0]
    rec = nusc.get("sample_annotation", ann.token)
    assert ann.category == rec["category_name"]
    assert ann.visibility == int(rec["visibility_token"])
    assert ann.num_lidar_pts == rec["num_lidar_pts"]
    assert ann.instance_token == rec["instance_token"]
    assert list(ann.attributes) == [nusc.get("attribute", t)["name"] for t in rec["attribute_tokens"]]


@pytest.mark.parametrize("nsweeps", [1, 3, 5])
def test_multisweep_points_match_devkit(both, nsweeps):
    nusc, scene = both
    sample = scene.samples[-1]
    rec = nusc.get("sample", sample.token)
    theirs, times = data_classes.LidarPointCloud.from_file_multisweep(nusc, rec, "LIDAR_TOP", "LIDAR_TOP", nsweeps=nsweeps)
    ours = sample.load_lidar(nsweeps, remove_ego_radius=1.0)
    ours_lidar = ours.transform(sample.T_ego_lidar.inverse())
    assert len(ours) == theirs.points.shape[1]
    np.testing.assert_allclose(ours_lidar.xyz, theirs.points[:3].T, atol=1e-4)  # float32 storage in the devkit
    np.testing.assert_allclose(ours.time_lag, times[0], atol=1e-6)
    np.testing.assert_allclose(ours.intensity, theirs.points[3], atol=1e-6)


def test_camera_calibration_and_projection_match_devkit(both):
    nusc, scene = both
    geometry = pytest.importorskip("nuscenes.utils.geometry_utils")
    from pyquaternion import Quaternion

    sample = scene.samples[1]
    rec = nusc.get("sample", sample.token)
    points_ego = sample.load_lidar(1).xyz
    for channel in ("CAM_FRONT", "CAM_BACK_LEFT"):
        cam_sd = nusc.get("sample_data", rec["data"][channel])
        cs = nusc.get("calibrated_sensor", cam_sd["calibrated_sensor_token"])
        pose = nusc.get("ego_pose", cam_sd["ego_pose_token"])
        lidar_sd = nusc.get("sample_data", rec["data"]["LIDAR_TOP"])
        lpose = nusc.get("ego_pose", lidar_sd["ego_pose_token"])
        # the devkit's map_pointcloud_to_image chain, starting from the keyframe ego frame
        p = points_ego.T.copy()
        p = Quaternion(lpose["rotation"]).rotation_matrix @ p + np.array(lpose["translation"])[:, None]
        p = Quaternion(pose["rotation"]).rotation_matrix.T @ (p - np.array(pose["translation"])[:, None])
        p = Quaternion(cs["rotation"]).rotation_matrix.T @ (p - np.array(cs["translation"])[:, None])
        front = p[2] > 0.1
        uv = geometry.view_points(p, np.array(cs["camera_intrinsic"]), normalize=True)[:2].T
        ours = sample.camera(channel).project(points_ego)
        np.testing.assert_allclose(ours.depth, p[2], atol=1e-6)
        np.testing.assert_allclose(ours.uv[front], uv[front], atol=1e-6)
