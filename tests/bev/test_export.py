import numpy as np
import pytest
from PIL import Image

from ovrecon.bev import rasterize_boxes
from ovrecon.bev.export import (
    CVT_CHANNELS, decode_cvt, encode_cvt, gaussianlss_boxes, preview_image, read_bev_npz, read_cvt_labels,
    read_gaussianlss_boxes, write_bev_npz, write_bev_preview, write_cvt_labels, write_gaussianlss_boxes,
)
from ovrecon.errors import CorruptFileError, InvalidValueError
from ovrecon.geometry import Box3D, RigidTransform, quat_to_matrix, yaw_to_quat
from ovrecon.labels import LabeledBox, read_labeled_boxes, write_labeled_boxes

BOXES = [Box3D.from_yaw([5, 2, 0.8], [2, 4.5, 1.6], 0.3, "ego"), Box3D.from_yaw([-8, -3, 1.5], [2.5, 10, 3], -0.5, "ego"),
         Box3D.from_yaw([3, -6, 0.9], [0.7, 0.7, 1.8], 0.0, "ego")]
LABELS = ["car", "truck", "pedestrian"]
CLASSES = ("car", "truck", "pedestrian", "bus")


def _raster():
    return rasterize_boxes(BOXES, LABELS, CLASSES, visibility=[4, 2, 1])


def test_npz_round_trip(tmp_path):
    r = _raster()
    write_bev_npz(tmp_path / "s.npz", r)
    back = read_bev_npz(tmp_path / "s.npz")
    for name in ("labels", "instance", "visibility"):
        np.testing.assert_array_equal(getattr(back, name), getattr(r, name))
    assert back.classes == CLASSES and back.grid == r.grid
    with np.load(tmp_path / "s.npz") as data:
        assert set(data.files) == {"labels", "instance", "visibility", "classes", "grid", "raster_rule"}
        assert str(data["raster_rule"]) == "centre"


def test_npz_missing_key(tmp_path):
    np.savez(tmp_path / "x.npz", labels=np.zeros((1, 2, 2), np.uint8))
    with pytest.raises(CorruptFileError, match=r"BEV npz lacks key\(s\) instance, visibility, classes, grid"):
        read_bev_npz(tmp_path / "x.npz")


def test_preview_has_class_colours_legend_and_ego(tmp_path):
    img = preview_image(_raster(), scale=2)
    assert img.shape[0] == 400 and img.shape[1] > 400
    assert tuple(img[200, 200]) == (0, 0, 0) or (img[190:210, 190:210] == 0).all(axis=-1).any()  # ego marker
    write_bev_preview(tmp_path / "p.png", _raster())
    assert Image.open(tmp_path / "p.png").mode == "RGB"


def test_cvt_bits_round_trip(tmp_path):
    r = _raster()
    paths = write_cvt_labels(tmp_path, "tok", r)
    bev_path, vis_path = paths["bev"], paths["visibility"]
    assert bev_path.name == "bev_tok.png" and vis_path.name == "visibility_tok.png"
    channels, vis = read_cvt_labels(tmp_path, "tok")
    assert channels.shape == (200, 200, 12)
    np.testing.assert_array_equal(channels[..., CVT_CHANNELS.index("car")], r.channel("car"))
    np.testing.assert_array_equal(channels[..., CVT_CHANNELS.index("pedestrian")], r.channel("pedestrian"))
    assert channels[..., :4].sum() == 0
    assert vis[r.channel("car") > 0].tolist() == [4] * int(r.channel("car").sum())
    assert (vis[r.labels.sum(0) == 0] == 255).all()
    x = (np.random.default_rng(0).random((8, 8, 12)) > 0.5).astype(np.uint8)
    np.testing.assert_array_equal(decode_cvt(encode_cvt(x)), x)


def test_gaussianlss_rows_use_the_flat_frame_and_nuscenes_yaw(tmp_path):
    yaw_ego = 0.4
    # Ego pose with a pitch: the flat frame removes it; yaw of the ego pose itself is 1.0.
    R = quat_to_matrix(yaw_to_quat(1.0)) @ np.array([[np.cos(0.05), 0, np.sin(0.05)], [0, 1, 0], [-np.sin(0.05), 0, np.cos(0.05)]])
    T_global_ego = RigidTransform.from_rt(R, np.array([10.0, 20.0, 0.0]), "global", "ego")
    boxes = [LabeledBox(Box3D.from_yaw([5, 2, 0.8], [2, 4.5, 1.6], yaw_ego, "ego"), "truck", 0.9, {}, 3),
             LabeledBox(BOXES[2], "traffic_cone", 0.9)]
    rows = gaussianlss_boxes(boxes, T_global_ego)
    assert rows.shape == (1, 9)
    cx, cy, l, w, cz, h, yaw, cls, vis = rows[0]
    assert (l, w, h, cls, vis) == pytest.approx((4.5, 2.0, 1.6, 1, 3))
    # Independent check: global box -> GaussianLSS's flat frame (translate by -t, rotate by -ego yaw).
    g = boxes[0].box.transform(T_global_ego)
    flat = quat_to_matrix(yaw_to_quat(-1.0)) @ (g.center - [10.0, 20.0, 0.0])
    np.testing.assert_allclose([cx, cy, cz], flat, atol=1e-9)
    assert yaw == pytest.approx(g.yaw - 1.0, abs=1e-3)
    path = write_gaussianlss_boxes(tmp_path, "tok", boxes, T_global_ego)
    assert path.name == "gt_box_tok.npz"
    np.testing.assert_array_equal(read_gaussianlss_boxes(path), rows)


def test_labeled_boxes_round_trip(tmp_path):
    boxes = [LabeledBox(b, l, 0.5, {l: 0.5, "bus": 0.1}, 2, "cluster") for b, l in zip(BOXES, LABELS)]
    write_labeled_boxes(tmp_path / "t.json", "t", boxes)
    token, back = read_labeled_boxes(tmp_path / "t.json")
    assert token == "t"
    for a, b in zip(boxes, back):
        da, db = a.to_dict(), b.to_dict()
        np.testing.assert_allclose(db.pop("wxyz"), da.pop("wxyz"), atol=1e-12)  # re-normalised on read
        assert da == db
    assert set(back[0].to_dict()) == {"center", "wlh", "wxyz", "label", "scores", "visibility", "source", "score"}


def test_export_sample_and_results_round_trip(tmp_path):
    from proposals.synthetic_lidar import CARS, make_scene

    from ovrecon.bev.export import export_results, export_sample
    from ovrecon.proposals.importers import load_imported_proposals
    from ovrecon.run import RunDirectory

    scene = make_scene(tmp_path, CARS, n_samples=1)
    sample = scene.samples[0]
    run = RunDirectory(tmp_path / "run")
    boxes = [LabeledBox(b, "car", 0.8, {}, 4, "test") for b in CARS]
    write_labeled_boxes(run.boxes_path(sample.token), sample.token, boxes)
    raster = export_sample(run, sample, boxes, CLASSES)
    np.testing.assert_array_equal(read_bev_npz(run.bev_path(sample.token)).labels, raster.labels)
    assert (run.export_dir / "cvt" / scene.name / f"bev_{sample.token}.png").is_file()
    assert read_gaussianlss_boxes(run.export_dir / "gaussianlss" / scene.name / f"gt_box_{sample.token}.npz").shape == (3, 9)
    imported = load_imported_proposals(export_results(run, scene), scene.samples)[sample.token]
    for a, p in zip(CARS, imported):
        np.testing.assert_allclose(p.box.center, a.center, atol=1e-9)


def test_nuscenes_results_carry_track_velocities_in_the_global_frame(tmp_path):
    from ovrecon.bev.export import nuscenes_results

    yaw = 0.5
    T_global_ego = RigidTransform.from_rt(quat_to_matrix(yaw_to_quat(yaw)), np.array([100.0, 50.0, 0.0]), "global", "ego")
    moving = LabeledBox(BOXES[0], "car", velocity=(10.0, 0.0))
    parked = LabeledBox(BOXES[1], "truck")
    results = nuscenes_results({"t": ([moving, parked], T_global_ego)})["results"]["t"]
    np.testing.assert_allclose(results[0]["velocity"], [10 * np.cos(yaw), 10 * np.sin(yaw)], atol=1e-9)
    assert results[1]["velocity"] == [0.0, 0.0]
    write_labeled_boxes(tmp_path / "t.json", "t", [moving, parked])
    _, back = read_labeled_boxes(tmp_path / "t.json")
    assert back[0].velocity == (10.0, 0.0) and back[1].velocity is None
    with pytest.raises(InvalidValueError, match="LabeledBox.velocity: expected 2 finite numbers"):
        LabeledBox(BOXES[0], "car", velocity=(1.0, float("nan")))
