import numpy as np
import pytest

from ovrecon.errors import InvalidValueError
from ovrecon.evaluate import EvalBox, SampleEval, bev_box_iou, evaluate_samples, match_greedy, parse_split
from ovrecon.geometry import Box3D

CAR = Box3D.from_yaw([10, 0, 0.8], [2, 4, 1.6], 0.0, "ego")
TRUCK = Box3D.from_yaw([-10, 5, 1.5], [2.5, 8, 3], 0.5, "ego")
PED = Box3D.from_yaw([5, -5, 0.9], [0.8, 0.8, 1.8], 0.0, "ego")


def _gt():
    return [EvalBox(CAR, "car", 1, 4, 100), EvalBox(TRUCK, "truck", 1, 4, 100), EvalBox(PED, "pedestrian", 1, 4, 50)]


def test_bev_box_iou_values():
    assert bev_box_iou(CAR, CAR) == pytest.approx(1.0)
    shifted = Box3D.from_yaw([11, 0, 0.8], [2, 4, 1.6], 0.0, "ego")
    assert bev_box_iou(CAR, shifted) == pytest.approx(6 / 10)
    rotated = Box3D.from_yaw([10, 0, 0.8], [2, 2, 1], np.pi / 4, "ego")
    square = Box3D.from_yaw([10, 0, 0.8], [2, 2, 1], 0.0, "ego")
    inter = 4 - 4 * (0.5 * (2 - np.sqrt(2)) ** 2)  # an octagon: the square minus four corner triangles
    assert bev_box_iou(rotated, square) == pytest.approx(inter / (8 - inter))


def test_perfect_labels_score_one():
    report = evaluate_samples([SampleEval("t", _gt(), _gt())])
    assert report["mode"] == "labeled"
    assert report["iou"]["per_class"]["car"] == 1.0 and report["iou"]["per_class"]["truck"] == 1.0
    assert report["iou"]["per_class"]["bus"] is None and report["iou"]["novel"] == 1.0
    assert report["vehicle_iou"] == 1.0
    veh = report["boxes"]["vehicle"]["iou>=0.3"]
    assert (veh["recall"], veh["precision"], veh["gt"]) == (1.0, 1.0, 2)
    assert report["statistics"]["ratio"]["car"] == 1.0


def test_wrong_class_costs_iou_and_vehicle_precision():
    preds = [EvalBox(CAR, "truck"), EvalBox(TRUCK, "truck"), EvalBox(PED, "car")]
    report = evaluate_samples([SampleEval("t", _gt(), preds)])
    assert report["iou"]["per_class"]["car"] == 0.0
    truck_cells = 2.5 * 8 / 0.25
    assert report["iou"]["per_class"]["truck"] == pytest.approx(truck_cells / (truck_cells + 32), rel=0.05)
    veh = report["boxes"]["vehicle"]["iou>=0.3"]
    assert veh["tp"] == 2 and veh["fp"] == 1  # the "car" on the pedestrian


def test_proposal_only_ignores_non_vehicle_matches_and_far_objects():
    far = EvalBox(Box3D.from_yaw([70, 0, 0.8], [2, 4, 1.6], 0.0, "ego"), "car", 1, 4, 100)
    sparse = EvalBox(Box3D.from_yaw([0, 20, 0.8], [2, 4, 1.6], 0.0, "ego"), "car", 1, 4, 3)
    gt = _gt() + [far, sparse]
    preds = [EvalBox(b.box, None, 0.9) for b in gt] + [EvalBox(Box3D.from_yaw([30, 30, 1], [1, 1, 1], 0, "ego"), None, 0.1)]
    report = evaluate_samples([SampleEval("t", gt, preds)])
    assert report["mode"] == "proposals" and report["iou"]["all"] is None
    veh = report["boxes"]["vehicle"]["distance<=2.0m"]
    assert (veh["tp"], veh["fp"], veh["gt"]) == (2, 1, 2)  # ped and sparse car ignored, far car out of range
    obj = report["boxes"]["object"]["iou>=0.3"]
    assert (obj["tp"], obj["gt"]) == (3, 3)
    # instance counts: within 50 m (the far prediction and the far car are out), visibility >= 2 on
    # both sides (the sparse car counts: few LiDAR points, but visible in the cameras)
    assert report["statistics"]["pseudo"] == {"object": 5}
    assert sum(report["statistics"]["gt"].values()) == 4
    assert 0 < report["vehicle_iou"] < 1


def test_low_visibility_cells_are_ignored():
    gt = [EvalBox(CAR, "car", 1, 1, 100)]  # visibility token 1 < 2: its cells do not count
    report = evaluate_samples([SampleEval("t", gt, [])])
    assert report["iou"]["per_class"]["car"] is None or report["iou"]["per_class"]["car"] == 0.0
    assert report["vehicle_iou"] is None
    report1 = evaluate_samples([SampleEval("t", gt, [])], min_visibility=1)
    assert report1["vehicle_iou"] == 0.0


def test_match_greedy_prefers_high_scores():
    preds = [EvalBox(CAR, None, 0.1), EvalBox(CAR, None, 0.9)]
    assert match_greedy(preds, _gt(), "iou", 0.3) == [-1, 0]
    with pytest.raises(InvalidValueError, match="criterion: expected 'iou' or 'distance'"):
        match_greedy(preds, _gt(), "giou", 0.3)


def test_parse_split():
    assert parse_split("base=car,bus;novel=truck") == {"base": ("car", "bus"), "novel": ("truck",)}
    assert parse_split(None)["novel"] == ("truck", "bus", "motorcycle")
    with pytest.raises(InvalidValueError, match="--split: unknown group 'rare'"):
        parse_split("rare=car")
    with pytest.raises(InvalidValueError, match=r"--split: class\(es\) \['car'\] in both base and novel"):
        parse_split("base=car;novel=car")
    with pytest.raises(InvalidValueError, match="min_visibility: must be 1..4, got 5"):
        evaluate_samples([], min_visibility=5)


def test_raster_predictions_are_scored_per_cell():
    from ovrecon.bev.rasterize import BEVRaster, rasterize_boxes
    from ovrecon.geometry import BEVGrid

    gt = [EvalBox(CAR, "car", 1.0, 4, 100), EvalBox(TRUCK, "truck", 1.0, 4, 100)]
    grid = BEVGrid()
    exact = rasterize_boxes([g.box for g in gt], [g.label for g in gt], ("car", "truck"), grid)
    zeros = np.zeros(grid.shape, np.int32), np.zeros(grid.shape, np.uint8)
    report = evaluate_samples([SampleEval("s", gt, [], BEVRaster(exact.labels, *zeros, ("car", "truck"), grid))])
    assert report["mode"] == "raster"
    assert report["iou"]["per_class"]["car"] == 1.0 and report["iou"]["per_class"]["truck"] == 1.0
    assert report["boxes"]["vehicle"]["iou>=0.3"]["gt"] == 0  # no box-level figures for a segmentation
    half = exact.labels.copy()
    half[0, :, :100] = 0  # drop the car cells left of the centre column (the car spans y = +-1 m)
    report = evaluate_samples([SampleEval("s", gt, [], BEVRaster(half, *zeros, ("car", "truck"), grid))])
    car = exact.labels[0].astype(bool)
    assert report["iou"]["per_class"]["car"] == pytest.approx(half[0].sum() / car.sum())
    with pytest.raises(InvalidValueError, match="mix of raster and box predictions"):
        evaluate_samples([SampleEval("a", gt, [], BEVRaster(exact.labels, *zeros, ("car", "truck"), grid)),
                          SampleEval("b", gt, gt)])


def _car(x, y, score=1.0, points=50, label="car"):
    return EvalBox(Box3D.from_yaw([x, y, 0.8], [1.9, 4.6, 1.7], 0.0, "ego"), label, score, 4, points)


def test_average_precision_matches_the_nuscenes_devkit():
    """Class-agnostic AP against the devkit's own accumulate + calc_ap on the same boxes."""
    pytest.importorskip("nuscenes")
    from nuscenes.eval.common.data_classes import EvalBoxes
    from nuscenes.eval.common.utils import center_distance
    from nuscenes.eval.detection.algo import accumulate, calc_ap
    from nuscenes.eval.detection.data_classes import DetectionBox

    from ovrecon.evaluate import average_precision

    rng = np.random.default_rng(3)
    samples = []
    for k in range(4):
        gts = [_car(*rng.uniform(-40, 40, 2)) for _ in range(6)]
        preds = [_car(g.box.center[0] + rng.normal(0, 1.2), g.box.center[1] + rng.normal(0, 1.2), rng.uniform())
                 for g in gts[:5]]
        preds += [_car(*rng.uniform(-40, 40, 2), score=rng.uniform(0, 0.6)) for _ in range(3)]
        samples.append(SampleEval(f"s{k}", gts, preds))

    def boxes(which):
        out = EvalBoxes()
        for s in samples:
            out.add_boxes(s.token, [DetectionBox(s.token, tuple(b.box.center), tuple(b.box.wlh), tuple(b.box.wxyz),
                                                 detection_name="car", detection_score=b.score if which else -1.0)
                                    for b in (s.predictions if which else s.gt)])
        return out

    for threshold in (0.5, 1.0, 2.0, 4.0):
        reference = calc_ap(accumulate(boxes(False), boxes(True), "car", center_distance, threshold), 0.1, 0.1)
        assert average_precision(samples, "vehicle", threshold) == pytest.approx(reference, abs=1e-9)


def test_average_precision_edges_and_pedestrian_row():
    from ovrecon.evaluate import average_precision

    assert average_precision([SampleEval("s", [], [_car(5, 5)])]) is None  # no GT
    assert average_precision([SampleEval("s", [_car(5, 5)], [])]) == 0.0
    assert average_precision([SampleEval("s", [_car(5, 5)], [_car(5.1, 5)])], "vehicle") == pytest.approx(1.0)
    ped = lambda x, y, label="pedestrian": EvalBox(Box3D.from_yaw([x, y, 0.9], [0.7, 0.7, 1.8], 0.0, "ego"), label, 0.9, 4, 30)  # noqa: E731
    report = evaluate_samples([SampleEval("s", [ped(10, 0), ped(20, 0)], [ped(10.5, 0), ped(21.5, 0), ped(30, 5)])])
    row = report["boxes"]["pedestrian"]["distance<=1m"]
    assert (row["tp"], row["fp"], row["gt"]) == (1, 2, 2)  # 1.5 m off is a miss at 1 m
    assert set(report["ap"]["object"]) == {"0.5m", "1m", "2m", "4m", "mean"}
