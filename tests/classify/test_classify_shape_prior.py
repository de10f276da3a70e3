"""The shape-prior classifier: proposal features or points in imported boxes, calibrated rows."""

import numpy as np
import pytest

from ovrecon.classify import CropItem, get_classifier
from ovrecon.errors import ConfigError, InvalidValueError
from ovrecon.geometry import Box3D
from ovrecon.vocab import Vocabulary


def test_features_and_points_give_distributions_over_the_vocabulary():
    vocab = Vocabulary.load(None, extra_classes=["stroller"])
    clf = get_classifier()  # the default backend
    assert clf.name == "shape-prior" and clf.uses_crops is False
    car_front = {"visible_lwh": [1.9, 0.5, 1.6], "clearance": 0.3, "top_spread": 0.1, "high_points": 0,
                 "num_points": 150, "range": 12.0}
    box = Box3D.from_yaw([10, 0, 0.85], [1.95, 4.6, 1.7], 0.0, "ego")
    rng = np.random.default_rng(0)
    pedestrian_box = Box3D.from_yaw([5, 3, 0.88], [0.65, 0.7, 1.76], 0.0, "ego")
    pedestrian_points = rng.uniform([4.7, 2.7, 0.05], [5.3, 3.3, 1.76], (200, 3))
    scores = clf.classify([CropItem(box, features=car_front), CropItem(pedestrian_box, points=pedestrian_points)],
                          vocab)
    assert scores.shape == (2, len(vocab))
    np.testing.assert_allclose(scores.sum(1), 1.0)
    assert vocab.names[int(np.argmax(scores[0]))] == "car"
    assert vocab.names[int(np.argmax(scores[1]))] == "pedestrian"
    assert clf.classify([], vocab).shape == (0, len(vocab))


def test_options_and_bad_features():
    vocab = Vocabulary.load(None)
    flat = get_classifier("shape-prior", frequency_power=0.0)
    assert flat.config()["frequency_power"] == 0.0
    with pytest.raises(InvalidValueError, match="malformed proposal features"):
        flat.classify([CropItem(Box3D.from_yaw([0, 5, 1], [2, 4, 1.5], 0, "ego"), features={"visible_lwh": [1]})],
                      vocab)
    with pytest.raises(InvalidValueError, match="temperature must be > 0"):
        get_classifier("shape-prior", temperature=0)
    with pytest.raises(ConfigError, match="cannot read shape prior"):
        get_classifier("shape-prior", prior="/nonexistent/prior.yaml")
