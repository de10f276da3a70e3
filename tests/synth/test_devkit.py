"""The nuScenes devkit opens a generated dataset, and agrees with ovrecon's reader."""

from __future__ import annotations

import numpy as np
import pytest

from ovrecon.dataset import open_dataset
from ovrecon.geometry import Box3D, RigidTransform

pytest.importorskip("nuscenes")


@pytest.fixture(scope="module")
def nusc(small_dataset):
    from nuscenes.nuscenes import NuScenes

    root, config = small_dataset
    return NuScenes(version=config.version, dataroot=str(root), verbose=False)


@pytest.fixture(scope="module")
def scene(small_dataset):
    root, _ = small_dataset
    ds = open_dataset(root)
    assert ds.scene_names() == ["synth-0001"]
    return ds.scene("synth-0001")


def _T(row, to_frame, from_frame):
    return RigidTransform.from_quat(np.asarray(row["rotation"]), np.asarray(row["translation"]), to_frame, from_frame)


def test_devkit_loads_every_table(nusc, small_dataset):
    _, config = small_dataset
    assert len(nusc.scene) == 1 and nusc.scene[0]["name"] == "synth-0001"
    assert len(nusc.sample) == config.samples
    sample = nusc.sample[0]
    assert set(sample["data"]) == {"LIDAR_TOP", "CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT", "CAM_BACK",
                                   "CAM_BACK_LEFT", "CAM_FRONT_LEFT"}
    assert len(sample["anns"]) > 10
    lidar = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
    # keyframe 1's LiDAR chain: 2 sweeps, then keyframe 0 with its 2 sweeps.
    chain, sd = [], nusc.get("sample_data", nusc.sample[1]["data"]["LIDAR_TOP"])
    while sd["prev"]:
        sd = nusc.get("sample_data", sd["prev"])
        chain.append(sd["is_key_frame"])
    assert chain == [False, False, True, False, False]
    assert lidar["filename"].startswith("samples/LIDAR_TOP/")
    names = {nusc.get("sample_annotation", a)["category_name"] for s in nusc.sample for a in s["anns"]}
    assert {"human.pedestrian.stroller", "human.pedestrian.wheelchair", "vehicle.bus.rigid"} <= names


def test_boxes_in_ego_frame_agree(nusc, scene):
    for sample in scene.samples:
        rec = nusc.get("sample", sample.token)
        sd = nusc.get("sample_data", rec["data"]["LIDAR_TOP"])
        cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        T_ego_lidar = _T(cs, "ego", "lidar")
        _, boxes, _ = nusc.get_sample_data(sd["token"])  # devkit boxes in the LiDAR frame
        devkit = {b.token: Box3D(b.center, b.wlh, b.orientation.elements, "lidar").transform(T_ego_lidar) for b in boxes}
        ours = {a.token: a.box for a in sample.annotations}
        assert set(devkit) == set(ours)
        for token, box in ours.items():
            np.testing.assert_allclose(box.corners(), devkit[token].corners(), atol=1e-6)


def test_points_and_calibration_agree(nusc, scene, small_dataset):
    from nuscenes.utils.data_classes import LidarPointCloud

    root, config = small_dataset
    sample = scene.samples[1]
    rec = nusc.get("sample", sample.token)
    sd = nusc.get("sample_data", rec["data"]["LIDAR_TOP"])
    pc = LidarPointCloud.from_file(str(root / sd["filename"]))
    cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
    ours = sample.load_lidar(nsweeps=1)
    np.testing.assert_allclose(ours.xyz, _T(cs, "ego", "lidar").apply(pc.points[:3].T.astype(float)), atol=1e-6)
    assert len(sample.sweeps) == 2 + 3  # max_sweeps 10 reaches into keyframe 0 and its sweeps
    for channel, image in sample.cameras.items():
        csd = nusc.get("sample_data", rec["data"][channel])
        ccs = nusc.get("calibrated_sensor", csd["calibrated_sensor_token"])
        np.testing.assert_allclose(image.camera.K, np.asarray(ccs["camera_intrinsic"]))
        assert (image.camera.width, image.camera.height) == (config.image_width, config.image_height)
        # cameras fire with the LiDAR keyframe: the camera pose in the ego frame is its calibration
        np.testing.assert_allclose(image.camera.T_ego_cam.matrix, _T(ccs, "ego", "cam").matrix, atol=1e-9)
        assert image.path.is_file()


def test_front_camera_is_nuscenes_like(scene):
    cam = scene.samples[0].camera("CAM_FRONT")
    assert cam.K[0, 0] == pytest.approx(1266.4 * 160 / 1600)
    # the optical axis looks along ego +x, image down is ego -z
    np.testing.assert_allclose(cam.T_ego_cam.rotation @ [0, 0, 1], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(cam.T_ego_cam.rotation @ [0, 1, 0], [0, 0, -1], atol=1e-12)
