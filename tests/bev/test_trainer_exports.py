"""CVT and GaussianLSS exports, read the way their generated-dataset loaders read them.

The readers here are written from the formats (checked against bradyz/cross_view_transformers
4de6e64 and HCIS-Lab/GaussianLSS cd6d305): the per-scene ``<labels_dir>/<scene>.json`` list of
samples, files under ``<labels_dir>/<scene>/``, CVT's bit-packed PNG (bit k = channel k), its
``aux`` npz and GaussianLSS's ``gt_box`` npz. They use no ovrecon export code.
"""

import json

import cv2
import numpy as np
import pytest
from PIL import Image

from ovrecon.bev.export import GAUSSIANLSS_FROM_CLASS, gaussianlss_boxes, read_bev_npz
from ovrecon.dataset import open_dataset
from ovrecon.geometry import Box3D, RigidTransform
from ovrecon.labels import LabeledBox, read_labeled_boxes
from ovrecon.pipeline.config import LabelConfig
from ovrecon.pipeline.scene import label_scene

SCENE = "synth-0001"
CVT_DYNAMIC = ("car", "truck", "bus", "trailer", "construction_vehicle", "pedestrian", "motorcycle", "bicycle")
VEHICLES = {"car", "truck", "bus", "trailer", "construction_vehicle", "motorcycle", "bicycle", "emergency"}
CVT_SAMPLE_FIELDS = {"token", "scene", "intrinsics", "extrinsics", "images", "view", "bev"}  # CVT's Sample(...)
GLSS_SAMPLE_FIELDS = {"token", "scene", "map_name", "intrinsics", "extrinsics", "images", "view", "gt_box"}


@pytest.fixture(scope="module")
def dataset(data_samples):
    return open_dataset(data_samples)


@pytest.fixture(scope="module", params=["centre", "polygon"])
def run(request, dataset, tmp_path_factory):
    """Two keyframes of data_samples labeled with the box segmenter under each raster rule."""
    root = tmp_path_factory.mktemp(f"trainers-{request.param}")
    label_scene(dataset, SCENE, root, LabelConfig(segmenter="box", raster_rule=request.param), samples="0-1")
    return root, request.param


def read_cvt_scene(labels_dir, scene):
    """Return the index entries of CVT's ``<scene>.json``, each with its decoded label files."""
    entries = json.loads((labels_dir / f"{scene}.json").read_text())
    out = []
    for entry in entries:
        missing = CVT_SAMPLE_FIELDS - set(entry)
        assert not missing, f"CVT Sample() needs {missing}"
        folder = labels_dir / entry["scene"]
        packed = np.array(Image.open(folder / entry["bev"])).astype(np.int64)
        bev = (packed[..., None] >> np.arange(12)) & 1  # CVT decode(img, 12)
        visibility = np.array(Image.open(folder / entry["visibility"]), dtype=np.uint8)
        aux = np.load(folder / entry["aux"])["aux"]
        out.append({**entry, "bev_array": bev, "visibility_array": visibility, "aux_array": aux})
    return out


def bottom_corners_xy(box: Box3D) -> np.ndarray:
    """Return the 4 bottom corners [4, 2] of a box from its centre, size and yaw (no ovrecon footprint code)."""
    w, l, _ = box.wlh
    c, s = np.cos(box.yaw), np.sin(box.yaw)
    local = np.array([[l, w], [l, -w], [-l, -w], [-l, w]]) / 2
    return box.center[:2] + local @ np.array([[c, s], [-s, c]])


def cvt_fillpoly(boxes, view) -> np.ndarray:
    """Return CVT's generator mask [200, 200] of boxes: view matrix on the corners, rounded, fillPoly."""
    mask = np.zeros((200, 200), np.uint8)
    for b in boxes:
        xy1 = np.c_[bottom_corners_xy(b.box), np.ones(4)]
        uv = (view @ xy1.T)[:2]
        cv2.fillPoly(mask, [uv.round().astype(np.int32).T], 1, cv2.LINE_8)
    return mask


def test_cvt_index_and_label_files_load_and_agree_with_bev_npz(run, dataset):
    root, rule = run
    labels_dir = root / "export" / "cvt"
    entries = read_cvt_scene(labels_dir, SCENE)
    scene = dataset.scene(SCENE)
    assert [e["token"] for e in entries] == [s.token for s in scene.samples[:2]]
    for entry in entries:
        raster = read_bev_npz(root / "bev" / f"{entry['token']}.npz")
        assert raster.rule == rule
        assert entry["bev_array"].shape == (200, 200, 12) and entry["bev_array"][..., :4].sum() == 0
        for k, name in enumerate(CVT_DYNAMIC):
            expected = raster.channel(name) if name in raster.classes else np.zeros((200, 200), np.uint8)
            np.testing.assert_array_equal(entry["bev_array"][..., 4 + k], expected, err_msg=name)
        assert entry["bev_array"][..., 4:].sum() > 0
        # Cameras: CVT's loader opens dataset_dir / image, scales I and reads E as float32 [4, 4].
        assert entry["cam_channels"] == ["CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_LEFT",
                                         "CAM_BACK", "CAM_BACK_RIGHT"] and entry["cam_ids"] == list(range(6))
        sample = scene.sample(entry["token"])
        for channel, image_path, K, E in zip(entry["cam_channels"], entry["images"], entry["intrinsics"],
                                             entry["extrinsics"]):
            camera = sample.cameras[channel]
            with Image.open(dataset.dataroot / image_path) as image:
                assert image.size == (camera.camera.width, camera.camera.height)
            assert np.float32(K).shape == (3, 3) and np.float32(E).shape == (4, 4)
            # E maps the rasters' frame (ego at the LiDAR time) into the camera: from the raw poses.
            T_cam_ego = (camera.T_egocam_cam.inverse() @ camera.T_global_egocam.inverse() @ sample.T_global_ego).matrix
            np.testing.assert_allclose(E, T_cam_ego, atol=1e-9)
        np.testing.assert_allclose(np.array(entry["pose"]) @ np.array(entry["pose_inverse"]), np.eye(4), atol=1e-9)
        np.testing.assert_allclose(entry["pose"], sample.T_global_ego.matrix, atol=1e-12)


def test_cvt_view_matrix_and_polygon_rule_match_cvt_generator(run):
    root, rule = run
    entries = read_cvt_scene(root / "export" / "cvt", SCENE)
    for entry in entries:
        view = np.array(entry["view"])
        np.testing.assert_array_equal(view, [[0, -2, 100], [-2, 0, 100], [0, 0, 1]])
        _, boxes = read_labeled_boxes(root / "boxes" / f"{entry['token']}.json")
        for k, name in enumerate(CVT_DYNAMIC):
            ours = entry["bev_array"][..., 4 + k]
            cvt = cvt_fillpoly([b for b in boxes if b.label == name], view)
            if rule == "polygon":
                np.testing.assert_array_equal(ours, cvt, err_msg=name)
            else:  # the cell-centre rule marks a subset-like, smaller area
                assert ours.sum() <= cvt.sum()


def test_cvt_aux_and_visibility_are_vehicle_targets(run):
    root, rule = run
    for entry in read_cvt_scene(root / "export" / "cvt", SCENE):
        aux, vis = entry["aux_array"], entry["visibility_array"]
        assert aux.shape == (200, 200, 8) and aux.dtype == np.float32
        _, boxes = read_labeled_boxes(root / "boxes" / f"{entry['token']}.json")
        raster = read_bev_npz(root / "bev" / f"{entry['token']}.npz")
        vehicle_cells = raster.union(sorted(VEHICLES))
        assert vehicle_cells.sum() > 0
        np.testing.assert_array_equal(aux[..., 0], 255.0 * vehicle_cells)
        assert (vis[~vehicle_cells] == 255).all()  # 255 also on pedestrian-only cells
        assert set(np.unique(vis[vehicle_cells])) <= {b.visibility or 255 for b in boxes if b.label in VEHICLES}
        assert (vis[vehicle_cells] < 255).any()
        # Offsets point from each cell to the centre of a vehicle box in the raster's pixel coordinates;
        # CVT's loader feeds aux[..., 1] (exp(-|offset|^2)) to its centre loss.
        shift = 0.0 if rule == "polygon" else 0.5
        centres = np.array([[(50 - b.box.center[1]) / 0.5 - shift, (50 - b.box.center[0]) / 0.5 - shift]
                            for b in boxes if b.label in VEHICLES])
        rows, cols = np.nonzero(vehicle_cells)
        targets = np.stack([cols, rows], -1) + aux[rows, cols, 2:4]
        distance = np.linalg.norm(targets[:, None] - centres[None], axis=-1).min(axis=1)
        assert distance.max() < 1e-3
        np.testing.assert_allclose(aux[rows, cols, 1], np.exp(-(aux[rows, cols, 2:4] ** 2).sum(-1)), rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(np.linalg.norm(aux[rows, cols, 4:6], axis=-1), 1.0, atol=1e-4)
        assert (aux[rows, cols, 6] >= aux[rows, cols, 7]).all() and aux[~vehicle_cells].sum() == 0


def test_gaussianlss_index_and_boxes_load_and_agree_with_boxes(run, dataset):
    root, _ = run
    labels_dir = root / "export" / "gaussianlss"
    entries = json.loads((labels_dir / f"{SCENE}.json").read_text())
    cvt = {e["token"]: e for e in json.loads((root / "export" / "cvt" / f"{SCENE}.json").read_text())}
    scene = dataset.scene(SCENE)
    assert len(entries) == 2
    for entry in entries:
        missing = GLSS_SAMPLE_FIELDS - set(entry)
        assert not missing, f"GaussianLSS Sample() needs {missing}"
        gt_box = np.load(labels_dir / entry["scene"] / entry["gt_box"], allow_pickle=True)["gt_box"]
        _, boxes = read_labeled_boxes(root / "boxes" / f"{entry['token']}.json")
        kept = [b for b in boxes if b.label in GAUSSIANLSS_FROM_CLASS]
        assert gt_box.shape == (len(kept), 9) and len(kept) > 0
        sample = scene.sample(entry["token"])
        pose = np.array(entry["pose"])  # global <- flat
        np.testing.assert_allclose(pose[2, :3], [0, 0, 1], atol=1e-12)  # flat: yaw only
        for row, b in zip(gt_box, kept):
            cx, cy, l, w, cz, h, yaw, cls, visibility = row
            centre_global = pose @ [cx, cy, cz, 1]
            np.testing.assert_allclose(centre_global[:3], sample.T_global_ego.apply(b.box.center[None])[0], atol=1e-6)
            np.testing.assert_allclose([w, l, h], b.box.wlh, atol=1e-9)
            assert int(cls) == GAUSSIANLSS_FROM_CLASS[b.label] and int(visibility) == b.visibility
            heading_global = sample.T_global_ego.rotation @ b.box.rotation[:, 0]
            heading_flat = np.linalg.inv(pose[:3, :3]) @ heading_global
            assert abs(np.angle(np.exp(1j * (yaw - np.arctan2(heading_flat[1], heading_flat[0]))))) < 1e-6
        # Extrinsics are T_cam_flat: composed with flat <- ego they give CVT's T_cam_ego.
        T_flat_ego = np.array(entry["pose_inverse"]) @ sample.T_global_ego.matrix
        for E_flat, E_ego in zip(entry["extrinsics"], cvt[entry["token"]]["extrinsics"]):
            np.testing.assert_allclose(np.array(E_flat) @ T_flat_ego, E_ego, atol=1e-9)
        assert entry["lidar_record"]["translation"] == pytest.approx(sample.T_global_ego.matrix[:3, 3].tolist())
        assert entry["images"] == cvt[entry["token"]]["images"]


def test_raster_rule_is_in_the_manifest_and_the_npz(run):
    root, rule = run
    manifest = json.loads((root / "manifest.json").read_text())
    assert manifest["config"]["label"]["pipeline"]["raster_rule"] == rule
    for npz in (root / "bev").glob("*.npz"):
        with np.load(npz) as data:
            assert str(data["raster_rule"]) == rule


def test_cvt_vehicle_targets_of_no_vehicle_and_unknown_visibility():
    from ovrecon.bev.export import cvt_vehicle_targets

    aux, vis = cvt_vehicle_targets([])
    assert aux.shape == (200, 200, 8) and aux.sum() == 0 and (vis == 255).all()
    walker = LabeledBox(Box3D.from_yaw([4.0, 1.0, 0.9], [0.7, 0.7, 1.8], 0.0, "ego"), "pedestrian", visibility=4)
    car = LabeledBox(Box3D.from_yaw([10.0, -3.0, 0.8], [2.0, 4.5, 1.6], 0.4, "ego"), "car", visibility=0)
    aux, vis = cvt_vehicle_targets([walker, car], rule="polygon")
    assert (vis == 255).all() and aux[..., 0].sum() > 0
    rows, cols = np.nonzero(aux[..., 0])
    assert rows.mean() == pytest.approx(100 - 2 * 10.0, abs=1) and cols.mean() == pytest.approx(100 + 2 * 3.0, abs=1)
    np.testing.assert_allclose(aux[rows, cols, 6:8].mean(axis=0), [4.5, 2.0], atol=1e-5)  # half l, w in pixels


def test_scene_index_needs_labeled_keyframes(tmp_path, dataset):
    from ovrecon.bev.export import export_scene_index
    from ovrecon.errors import InvalidValueError
    from ovrecon.run import RunDirectory

    with pytest.raises(InvalidValueError, match=f"no boxes/ for scene {SCENE} to index"):
        export_scene_index(RunDirectory(tmp_path / "run"), dataset.scene(SCENE))


def test_gaussianlss_maps_strollers_and_wheelchairs_to_pedestrian():
    T = RigidTransform(np.eye(4), "global", "ego")
    box = Box3D.from_yaw([4.0, 1.0, 0.5], [0.7, 1.0, 1.1], 0.2, "ego")
    rows = gaussianlss_boxes([LabeledBox(box, "stroller", visibility=3), LabeledBox(box, "wheelchair"),
                              LabeledBox(box, "traffic_cone"), LabeledBox(box, "pedestrian")], T)
    assert rows[:, 7].tolist() == [5, 5, 5]
    assert rows[0, 8] == 3


def test_cli_raster_rule_option(tmp_path):
    from click.testing import CliRunner

    from ovrecon.cli.main import cli

    result = CliRunner().invoke(cli, ["label", SCENE, "--raster-rule", "fill", "--out", str(tmp_path / "r")])
    assert result.exit_code == 2 and "'fill' is not one of 'centre', 'polygon'" in result.output
    result = CliRunner().invoke(cli, ["label", "--help"])
    assert "--raster-rule [centre|polygon]" in result.output


def test_scene_index_keeps_keyframes_of_earlier_calls(tmp_path, dataset):
    root = tmp_path / "run"
    label_scene(dataset, SCENE, root, LabelConfig(segmenter="box"), samples="0")
    label_scene(dataset, SCENE, root, LabelConfig(segmenter="box"), samples="1")
    scene = dataset.scene(SCENE)
    for folder in ("cvt", "gaussianlss"):
        entries = json.loads((root / "export" / folder / f"{SCENE}.json").read_text())
        assert [e["token"] for e in entries] == [s.token for s in scene.samples[:2]]
