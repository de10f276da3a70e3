"""The written ground truth is exact: LiDAR returns on surfaces, masks inside boxes, visibility bins."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from ovrecon.dataset import open_dataset
from ovrecon.dataset.lidar import load_pcd_bin
from ovrecon.synth.generate import DEPTH_SCALE, UNANNOTATED_ID, scene_world
from ovrecon.synth.sensors import LidarSpec


@pytest.fixture(scope="module")
def scene(small_dataset):
    return open_dataset(small_dataset[0]).scene("synth-0001")


def _gt(root, sample):
    return json.loads((root / "gt" / sample.token / "instances.json").read_text())


def test_num_lidar_pts_equals_points_in_box(scene):
    checked = 0
    for sample in scene.samples:
        points = sample.load_lidar(nsweeps=1).xyz
        for ann in sample.annotations:
            assert ann.num_lidar_pts == int(ann.box.contains(points).sum()), ann.category
            checked += ann.num_lidar_pts > 0
    assert checked > 10


def test_object_returns_lie_in_their_box(scene, small_dataset):
    root, _ = small_dataset
    for sample in scene.samples:
        points = sample.load_lidar(nsweeps=1).xyz
        labels = np.load(root / "gt" / sample.token / "lidar_instances.npz")["ids"]
        assert labels.shape == (len(points),)
        id_to_ann = {e["id"]: e["annotation_token"] for e in _gt(root, sample)["instances"]}
        boxes = {a.token: a.box for a in sample.annotations}
        for iid in set(np.unique(labels).tolist()) - {0, UNANNOTATED_ID}:
            inside = boxes[id_to_ann[iid]].contains(points[labels == iid], margin=LidarSpec().noise_clip)
            assert inside.all(), iid
            # and the points in a box are mostly that object's own returns (the rest: ground under it)
        for ann in sample.annotations:
            if ann.num_lidar_pts >= 20:
                own = labels[ann.box.contains(points)]
                assert np.mean(own != 0) > 0.5, ann.category


def test_returns_lie_on_the_mesh_surfaces(scene, small_dataset):
    import open3d as o3d

    root, config = small_dataset
    world = scene_world(config, 0)
    assert world.furniture  # the street furniture is part of the surfaces
    sample = scene.samples[1]
    t = 0.5
    T_street_lidar = world.ego.T_street_ego(t) @ LidarSpec().T_ego_lidar()
    raw = load_pcd_bin(sample.lidar.path)
    points = T_street_lidar.apply(raw[:, :3].astype(float))
    rs = o3d.t.geometry.RaycastingScene()
    for mesh in [*world.static_meshes.values(), *(o.mesh_at(t, config.box_margin) for o in world.objects)]:
        rs.add_triangles(mesh.vertices.astype(np.float32), mesh.triangles.astype(np.uint32))
    distance = rs.compute_distance(points.astype(np.float32)).numpy()
    assert np.quantile(distance, 0.999) <= LidarSpec().noise_clip + 1e-3
    assert raw[:, 4].min() == 0 and raw[:, 4].max() == 31  # ring column
    assert 20_000 < len(raw) <= 32 * 1090


def test_projected_boxes_contain_their_instance_masks(scene, small_dataset):
    import cv2

    root, _ = small_dataset
    checked = 0
    for sample in scene.samples:
        id_to_ann = {e["id"]: e["annotation_token"] for e in _gt(root, sample)["instances"]}
        boxes = {a.token: a.box for a in sample.annotations}
        for channel, image in sample.cameras.items():
            mask = np.asarray(Image.open(root / "gt" / sample.token / f"{channel}.instances.png"))
            assert mask.dtype == np.uint16 and mask.shape == (image.camera.height, image.camera.width)
            for iid in set(np.unique(mask).tolist()) - {0, UNANNOTATED_ID}:
                hull = image.camera.project_box(boxes[id_to_ann[iid]]).hull
                region = np.zeros(mask.shape, np.uint8)
                cv2.fillPoly(region, [np.round(hull * 16).astype(np.int32)], 1, shift=4)
                region = cv2.dilate(region, np.ones((3, 3), np.uint8))
                assert region[mask == iid].all(), (channel, iid)
                checked += 1
    assert checked > 20


def test_depth_maps_match_boxes_and_visibility_bins(scene, small_dataset):
    root, _ = small_dataset
    sample = scene.samples[0]
    gt = _gt(root, sample)
    boxes = {a.token: a for a in sample.annotations}
    for entry in gt["instances"]:
        visible, total = sum(entry["visible_pixels"].values()), sum(entry["silhouette_pixels"].values())
        fraction = visible / total if total else 0.0
        expected = 1 + int(fraction >= 0.4) + int(fraction >= 0.6) + int(fraction >= 0.8)
        assert boxes[entry["annotation_token"]].visibility == expected
        assert visible <= total
    for channel, image in sample.cameras.items():
        mask = np.asarray(Image.open(root / "gt" / sample.token / f"{channel}.instances.png"))
        depth = np.asarray(Image.open(root / "gt" / sample.token / f"{channel}.depth.png")) / DEPTH_SCALE
        for entry in gt["instances"]:
            pixels = mask == entry["id"]
            if pixels.sum() < 5:
                continue
            corners_cam = image.camera.T_cam_ego.apply(boxes[entry["annotation_token"]].box.corners())
            lo, hi = max(corners_cam[:, 2].min(), 0.1), corners_cam[:, 2].max()
            d = depth[pixels]
            assert (d >= lo - 0.01).all() and (d <= hi + 0.01).all(), (channel, entry["category"])
