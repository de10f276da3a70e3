"""The calibrated proposal confidence: features, fit, file format, matching, and what label drops with it."""

from __future__ import annotations

import numpy as np
import pytest

from ovrecon.dataset.model import Annotation
from ovrecon.errors import ConfigError
from ovrecon.geometry import Box3D
from ovrecon.proposals.confidence import (FEATURES, ConfidenceModel, confidence_features, fit_confidence,
                                          load_confidence, load_rows, match_targets)
from ovrecon.proposals.model import Proposal


def _proposal(x, y, wlh=(1.9, 4.6, 1.7), points=120, raw=0.8):
    box = Box3D.from_yaw([x, y, 0.8], list(wlh), 0.0, "ego")
    features = {"visible_lwh": [wlh[1] * 0.7, wlh[0], wlh[2] * 0.9], "clearance": 0.3, "top_spread": 0.4,
                "num_points": points, "edge_fit": 0.1, "object_posterior": 0.9, "raw_score": raw,
                "class_posterior": {"car": 0.95, "pedestrian": 0.05}}
    return Proposal(box, raw, "cluster", points, features=features)


def _gt(x, y, category="car", wlh=(1.9, 4.6, 1.7)):
    return Annotation(f"a{x}{y}", Box3D.from_yaw([x, y, 0.8], list(wlh), 0.0, "ego"), category)


def test_features_follow_their_definitions():
    f = dict(zip(FEATURES, confidence_features(_proposal(30.0, 40.0, points=99))))
    assert f["log_points"] == pytest.approx(np.log(100))
    assert f["range_50"] == pytest.approx(1.0)
    assert f["visible_length_share"] == pytest.approx(0.7) and f["visible_width_share"] == pytest.approx(1.0)
    assert f["log_footprint"] == pytest.approx(np.log(4.6 * 1.9))
    assert f["top_class_posterior"] == pytest.approx(0.95)


def test_predict_is_the_fitted_logistic_regression():
    from sklearn.linear_model import LogisticRegression

    rng = np.random.default_rng(0)
    X = rng.normal(size=(300, len(FEATURES)))
    y = (X[:, 0] + 0.5 * X[:, 3] + rng.normal(scale=0.5, size=300) > 0).astype(int)
    model = fit_confidence(X, y, c=1.0)
    mean, scale = X.mean(0), X.std(0)
    reference = LogisticRegression(C=1.0, max_iter=2000).fit((X - mean) / scale, y)
    np.testing.assert_allclose(model.predict(X), reference.predict_proba((X - mean) / scale)[:, 1], atol=1e-6)
    back = ConfidenceModel.from_dict(model.to_dict())
    np.testing.assert_allclose(back.predict(X), model.predict(X), atol=1e-5)


def test_too_few_rows_or_one_class_is_an_error():
    with pytest.raises(ConfigError, match="too few to fit"):
        fit_confidence(np.zeros((5, len(FEATURES))), np.ones(5, int))


@pytest.mark.parametrize("edit, words", [
    (lambda d: d.update(format="other"), "not an ovrecon.proposal_confidence v1 file"),
    (lambda d: d.update(coef=d["coef"][:-1]), "coef must hold 13 finite numbers"),
    (lambda d: d.update(scale=[0.0] * len(FEATURES)), "scales must be positive"),
    (lambda d: d.update(threshold=1.5), "threshold must lie in [0, 1]"),
    (lambda d: d.update(features=["a"] * len(FEATURES)), "refit it"),
])
def test_bad_model_files_are_refused(tmp_path, edit, words):
    import yaml

    data = load_confidence().to_dict()
    edit(data)
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as info:
        load_confidence(path)
    assert words in str(info.value)


def test_matching_counts_objects_clutter_and_duplicates():
    props = [_proposal(10, 0, raw=0.9), _proposal(11.2, 0, raw=0.5), _proposal(30, 5), _proposal(-20, 3, raw=0.7),
             _proposal(5, -5, wlh=(0.7, 0.7, 1.8), raw=0.6)]
    gts = [_gt(10.5, 0), _gt(-20.5, 3, "static_object.bicycle_rack"), _gt(5.0, -6.5, "pedestrian", (0.7, 0.7, 1.8))]
    # a car (matched), its second box (clutter), nothing near (clutter), a rack (left out), 1.5 m from a pedestrian
    assert match_targets(props, gts).tolist() == [1, 0, 0, -1, 0]


def test_the_shipped_model_records_what_it_was_fitted_on():
    model = load_confidence()
    assert "real:kf0" in model.fitted_on and "real:fdc39b23" in model.fitted_on
    assert any(n.startswith("synth:") for n in model.fitted_on)
    rows = load_rows()
    assert set(model.fitted_on) == set(rows)
    assert all(X.shape == (len(y), len(FEATURES)) for X, y in rows.values())


def test_label_drops_what_scores_below_min_score(tmp_path):
    """min_score 1.0 keeps no clustered box, 0.0 keeps those the default threshold drops."""
    from ovrecon.dataset import open_dataset
    from ovrecon.labels import read_labeled_boxes
    from ovrecon.pipeline.config import LabelConfig
    from ovrecon.pipeline.scene import label_scene
    from ovrecon.run import RunDirectory

    dataset = open_dataset("data_samples")
    counts = {}
    for name, min_score in (("default", None), ("all", 0.0), ("none", 1.0)):
        root = tmp_path / name
        label_scene(dataset, "synth-0001", root, LabelConfig(segmenter="box", min_score=min_score), samples="0")
        run = RunDirectory(root)
        token = dataset.scene("synth-0001").samples[0].token
        counts[name] = len(read_labeled_boxes(run.boxes_path(token))[1])
        scores = [p.score for p in __import__("ovrecon.proposals.model", fromlist=["x"]).read_proposals(
            run.proposal_path(token)).proposals]
    assert counts["none"] == 0 and counts["all"] > counts["default"] > 0
    threshold = load_confidence().threshold
    assert sum(s >= threshold for s in scores) >= counts["default"]
