"""nuScenes detection results: the ten detection classes, the open-vocabulary file, default attributes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ovrecon.bev.export import (
    NUSCENES_DETECTION_NAMES, OPEN_VOCABULARY_RESULTS, default_attribute, detection_name, nuscenes_results,
    open_vocabulary_results,
)
from ovrecon.geometry import Box3D, RigidTransform, quat_to_matrix, yaw_to_quat
from ovrecon.labels import LabeledBox

BOX = Box3D.from_yaw([5, 2, 0.8], [2, 4.5, 1.6], 0.3, "ego")
T_GLOBAL_EGO = RigidTransform.from_rt(quat_to_matrix(yaw_to_quat(1.0)), np.array([10.0, 20.0, 0.0]), "global", "ego")


def test_detection_names_are_the_devkits_and_ovrecons():
    from ovrecon.dataset import DETECTION_CLASSES

    assert set(NUSCENES_DETECTION_NAMES) == set(DETECTION_CLASSES)
    constants = pytest.importorskip("nuscenes.eval.detection.constants")
    assert list(NUSCENES_DETECTION_NAMES) == constants.DETECTION_NAMES


@pytest.mark.parametrize("label, expected", [
    *[(name, name) for name in NUSCENES_DETECTION_NAMES],
    ("human.pedestrian.child", "pedestrian"), ("child", "pedestrian"), ("police_officer", "pedestrian"),
    ("vehicle.bus.bendy", "bus"), ("vehicle.construction", "construction_vehicle"),
    ("movable_object.trafficcone", "traffic_cone"),
    # The detection challenge ignores these categories: no parent class.
    ("stroller", None), ("wheelchair", None), ("human.pedestrian.stroller", None),
    ("human.pedestrian.personal_mobility", None), ("vehicle.emergency.police", None), ("object", None),
])
def test_detection_name(label, expected):
    assert detection_name(label) == expected


def test_detection_name_agrees_with_the_devkits_category_mapping():
    utils = pytest.importorskip("nuscenes.eval.detection.utils")
    from ovrecon.synth.catalog import NUSCENES_CATEGORIES

    for category, _ in NUSCENES_CATEGORIES:
        assert detection_name(category) == utils.category_to_detection_name(category), category
        short = category.rsplit(".", 1)[-1]  # ovrecon's labels are the last components
        if short not in ("rigid", "bendy"):  # bus subtypes: "bus" itself is the label
            assert detection_name(short) == utils.category_to_detection_name(category), short


@pytest.mark.parametrize("name, velocity, expected", [
    ("car", (3.0, 4.0), "vehicle.moving"), ("car", None, "vehicle.parked"), ("truck", (0.3, 0.4), "vehicle.parked"),
    ("trailer", (0.0, 0.51), "vehicle.moving"), ("construction_vehicle", (0, 0), "vehicle.parked"),
    ("bus", (-2.0, 0.0), "vehicle.moving"),
    ("pedestrian", (1.2, 0.0), "pedestrian.moving"), ("pedestrian", None, "pedestrian.standing"),
    ("bicycle", (0.0, -4.0), "cycle.with_rider"), ("motorcycle", (0.1, 0.0), "cycle.without_rider"),
    ("traffic_cone", (5.0, 0.0), ""), ("barrier", None, ""), ("stroller", (1.0, 0.0), ""),
])
def test_default_attribute(name, velocity, expected):
    assert default_attribute(name, velocity) == expected


def test_default_attributes_are_the_ones_the_devkit_expects_per_class():
    utils = pytest.importorskip("nuscenes.eval.detection.utils")
    for name in NUSCENES_DETECTION_NAMES:
        relevant = utils.detection_name_to_rel_attributes(name)
        for velocity in (None, (0.0, 0.0), (2.0, 0.0)):
            attribute = default_attribute(name, velocity)
            assert attribute in relevant if relevant else attribute == "", (name, velocity, attribute)


def _boxes():
    return [LabeledBox(BOX, "car", 0.9, velocity=(5.0, 0.0)), LabeledBox(BOX, "stroller", 0.7, velocity=(1.0, 0.0)),
            LabeledBox(BOX, "child", 0.6), LabeledBox(BOX, "wheelchair", 0.5), LabeledBox(BOX, "barrier", 0.4)]


def test_results_split_detection_classes_from_open_vocabulary_labels():
    by_sample = {"a": (_boxes(), T_GLOBAL_EGO), "empty": ([], T_GLOBAL_EGO)}
    detection = nuscenes_results(by_sample)["results"]
    extra = open_vocabulary_results(by_sample)["results"]
    assert set(detection) == set(extra) == {"a", "empty"}
    assert detection["empty"] == [] and extra["empty"] == []
    assert [(r["detection_name"], r["attribute_name"], r["detection_score"]) for r in detection["a"]] == [
        ("car", "vehicle.moving", 0.9), ("pedestrian", "pedestrian.standing", 0.6), ("barrier", "", 0.4)]
    assert [(r["detection_name"], r["attribute_name"]) for r in extra["a"]] == [("stroller", ""), ("wheelchair", "")]
    np.testing.assert_allclose(extra["a"][0]["velocity"], [np.cos(1.0), np.sin(1.0)], atol=1e-12)
    np.testing.assert_allclose(detection["a"][0]["translation"], T_GLOBAL_EGO.apply(BOX.center[None])[0], atol=1e-12)
    keys = {"sample_token", "translation", "size", "rotation", "velocity", "detection_name", "detection_score",
            "attribute_name"}
    assert all(set(r) == keys for r in detection["a"] + extra["a"])


def test_devkit_reads_every_detection_record_and_refuses_the_open_vocabulary_ones():
    data_classes = pytest.importorskip("nuscenes.eval.detection.data_classes")
    by_sample = {"a": (_boxes(), T_GLOBAL_EGO)}
    for record in nuscenes_results(by_sample)["results"]["a"]:
        box = data_classes.DetectionBox.deserialize(record)
        assert box.detection_name == record["detection_name"] and box.attribute_name == record["attribute_name"]
    with pytest.raises(AssertionError, match="Unknown detection_name stroller"):
        data_classes.DetectionBox.deserialize(open_vocabulary_results(by_sample)["results"]["a"][0])


def test_meta_is_passed_through_and_defaults_to_camera_and_lidar():
    assert nuscenes_results({})["meta"] == {"use_camera": True, "use_lidar": True, "use_radar": False,
                                            "use_map": False, "use_external": False}
    meta = {"use_camera": False, "use_lidar": True, "use_radar": False, "use_map": False, "use_external": False}
    assert open_vocabulary_results({}, meta)["meta"] == meta


def test_export_results_writes_both_files(tmp_path):
    from proposals.synthetic_lidar import CARS, make_scene

    from ovrecon.bev.export import export_results
    from ovrecon.labels import write_labeled_boxes
    from ovrecon.proposals.importers import import_nuscenes_results
    from ovrecon.run import RunDirectory

    scene = make_scene(tmp_path, CARS, n_samples=1)
    sample = scene.samples[0]
    run = RunDirectory(tmp_path / "run")
    write_labeled_boxes(run.boxes_path(sample.token), sample.token,
                        [LabeledBox(CARS[0], "car"), LabeledBox(CARS[1], "stroller"), LabeledBox(CARS[2], "truck")])
    path = export_results(run, scene)
    assert path == run.export_dir / "nuscenes_results.json"
    detection = json.loads(path.read_text())["results"][sample.token]
    extra = json.loads((run.export_dir / OPEN_VOCABULARY_RESULTS).read_text())["results"][sample.token]
    assert [r["detection_name"] for r in detection] == ["car", "truck"]
    assert [r["detection_name"] for r in extra] == ["stroller"]
    # The open-vocabulary file has the same layout: the results importer reads it as proposals.
    imported = import_nuscenes_results(run.export_dir / OPEN_VOCABULARY_RESULTS, scene.samples)[sample.token]
    np.testing.assert_allclose(imported[0].box.center, CARS[1].center, atol=1e-9)
