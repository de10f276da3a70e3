"""The nuScenes results export scored by the devkit's own `DetectionEval` on data_samples.

The oracle writes data_samples' GT boxes through `write_nuscenes_results`: the devkit must find
them where its GT is (translation, scale and orientation errors 0), with the velocity the devkit
computes for the GT (rotated into the ego frame, so the writer's rotation back into the global
frame is what the velocity error checks) and the attribute that `default_attribute` derives.

data_samples' scene (``synth-0001``) is in no official split, so the test uses the devkit's own
custom-split mechanism: a ``splits.json`` beside the tables, in a temporary copy of the root made of
symlinks (data_samples itself is not written to).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from ovrecon.bev.export import (
    NUSCENES_DETECTION_NAMES, OPEN_VOCABULARY_RESULTS, write_nuscenes_results, write_open_vocabulary_results,
)
from ovrecon.labels import LabeledBox

nuscenes = pytest.importorskip("nuscenes.nuscenes")
evaluate = pytest.importorskip("nuscenes.eval.detection.evaluate")
pytest.importorskip("matplotlib")

SCENE = "synth-0001"


@pytest.fixture(scope="module")
def split_root(data_samples, tmp_path_factory):
    """A dataroot of symlinks to data_samples with ``v1.0-mini/splits.json`` naming a ``synth`` split."""
    root = tmp_path_factory.mktemp("nusc-split")
    for entry in data_samples.iterdir():
        if entry.name != "v1.0-mini":
            (root / entry.name).symlink_to(entry)
    tables = root / "v1.0-mini"
    tables.mkdir()
    for table in (data_samples / "v1.0-mini").glob("*.json"):
        (tables / table.name).symlink_to(table)
    (tables / "splits.json").write_text(json.dumps({"synth": [SCENE]}))
    return root


@pytest.fixture(scope="module")
def nusc(split_root):
    return nuscenes.NuScenes(version="v1.0-mini", dataroot=str(split_root), verbose=False)


def _oracle(data_samples, nusc, with_velocity: bool) -> dict:
    """Return {token: (LabeledBoxes, T_global_ego)} of the GT boxes the devkit evaluates (points > 0)."""
    from ovrecon.dataset import open_dataset

    by_sample = {}
    for sample in open_dataset(data_samples).scene(SCENE).samples:
        R_ego_global = sample.T_global_ego.rotation[:2, :2].T
        boxes = []
        for ann in sample.annotations:
            label = ann.detection_class
            # The devkit drops GT boxes without LiDAR points but keeps every prediction: an oracle
            # box there would be a false positive.
            if label is None or ann.num_lidar_pts == 0:
                continue
            velocity = None
            if with_velocity:
                v_global = nusc.box_velocity(ann.token)[:2]
                velocity = tuple(R_ego_global @ v_global) if np.all(np.isfinite(v_global)) else None
            boxes.append(LabeledBox(ann.box, label, 1.0, velocity=velocity))
        by_sample[sample.token] = (boxes, sample.T_global_ego)
    return by_sample


def _score(nusc, path, out_dir):
    from nuscenes.eval.common.config import config_factory

    ev = evaluate.DetectionEval(nusc, config_factory("detection_cvpr_2019"), str(path), eval_set="synth",
                                output_dir=str(out_dir), verbose=False)
    metrics, _ = ev.evaluate()
    return metrics.serialize()


def test_devkit_scores_the_gt_oracle_with_and_without_velocities(data_samples, nusc, tmp_path):
    oracle = _oracle(data_samples, nusc, with_velocity=True)
    write_nuscenes_results(tmp_path / "with.json", oracle)
    write_open_vocabulary_results(tmp_path / OPEN_VOCABULARY_RESULTS, oracle)
    write_nuscenes_results(tmp_path / "without.json", _oracle(data_samples, nusc, with_velocity=False))
    with_v = _score(nusc, tmp_path / "with.json", tmp_path / "eval-with")
    without_v = _score(nusc, tmp_path / "without.json", tmp_path / "eval-without")
    for what, m in (("with", with_v), ("without", without_v)):
        print(f"{what} velocities: mAP {m['mean_ap']:.4f} NDS {m['nd_score']:.4f} {m['tp_errors']}")

    # The oracle's stroller and wheelchair are not in the detection file (the devkit would refuse
    # them) but in the open-vocabulary one.
    def names(path):
        return {r["detection_name"] for rs in json.loads(path.read_text())["results"].values() for r in rs}

    assert names(tmp_path / "with.json") <= set(NUSCENES_DETECTION_NAMES)
    assert names(tmp_path / OPEN_VOCABULARY_RESULTS) == {"stroller", "wheelchair"}

    assert with_v["mean_ap"] == pytest.approx(1.0, abs=1e-9)
    for err in ("trans_err", "scale_err", "orient_err", "vel_err"):
        assert with_v["tp_errors"][err] == pytest.approx(0.0, abs=1e-6), err
    # The default attribute is the GT's everywhere except data_samples' construction vehicle, which
    # stands still as ``vehicle.stopped`` (driver in, about to move): speed alone cannot tell it from
    # ``vehicle.parked``, the common case. One class of the eight with attributes: 1/8.
    attr = {name: errs["attr_err"] for name, errs in with_v["label_tp_errors"].items()}
    assert attr["construction_vehicle"] == 1.0
    assert all(attr[name] == 0.0 for name in ("car", "truck", "bus", "trailer", "pedestrian", "motorcycle",
                                                "bicycle")), attr
    assert with_v["tp_errors"]["attr_err"] == pytest.approx(1 / 8)
    assert with_v["nd_score"] == pytest.approx((5 + 4 + 7 / 8) / 10, abs=1e-6)

    # Without velocities the boxes are found as well, but the velocity error is the GT speed and
    # moving objects get the standing-still attribute.
    assert without_v["mean_ap"] == pytest.approx(1.0, abs=1e-9)
    assert without_v["tp_errors"]["vel_err"] > 0.5
    assert without_v["tp_errors"]["attr_err"] > 0.0
    # NDS clips each error at 1: the velocity term gives nothing.
    attr_without = without_v["tp_errors"]["attr_err"]
    assert without_v["nd_score"] == pytest.approx((5 + 3 + 0 + (1 - attr_without)) / 10, abs=1e-6)
    assert without_v["nd_score"] < with_v["nd_score"] - 0.1
