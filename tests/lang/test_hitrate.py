"""The hit rate (teacher and reconstruction pick the same class) and the generated vehicle descriptions."""

from __future__ import annotations

import numpy as np
import pytest

from ovrecon.errors import InvalidValueError, ShapeError
from ovrecon.lang.descriptions import CONTEXTS, TEMPLATES, VEHICLE_CLASSES, vehicle_descriptions
from ovrecon.lang.hitrate import hit_rate, zero_shot_classes


def test_hit_rate_counts_per_teacher_class():
    W = np.eye(3)
    x = np.array([[1, 0, 0], [1, 0.1, 0], [0, 1, 0], [0, 0, 1], [0, 0, 2.0]])
    r = np.array([[1, 0, 0], [0, 1, 0], [0, 1, 0], [0, 0.9, 1], [1, 0, 0.5]])
    h = hit_rate(x, r, W, ["a", "b", "c"])
    assert h.counts.tolist() == [2, 1, 2] and h.hits.tolist() == [1, 1, 1]
    assert h.per_class() == {"a": 0.5, "b": 1.0, "c": 0.5} and h.overall == pytest.approx(3 / 5)
    assert zero_shot_classes(x * 7.0, W * 0.1).tolist() == [0, 0, 1, 2, 2]  # scale-free


def test_hit_rate_class_without_rows_is_none_and_errors():
    h = hit_rate(np.eye(2), np.eye(2), np.eye(3, 2), ["a", "b", "c"])  # class c (row 0, 0) is never the argmax
    assert h.per_class()["c"] is None and h.overall == 1.0
    with pytest.raises(ShapeError, match=r"^hit_rate: expected x_orig, x_rec \[N, D\] and W \[C, D\] \(C >= 1\), "
                                         r"got \(2, 2\), \(2, 3\), \(3, 2\)$"):
        hit_rate(np.eye(2), np.ones((2, 3)), np.eye(3, 2))
    with pytest.raises(ShapeError, match=r"^hit_rate: 2 class names for 3 rows of W$"):
        hit_rate(np.eye(2), np.eye(2), np.eye(3, 2), ["a", "b"])


def test_descriptions_are_deterministic_distinct_and_labelled():
    d = vehicle_descriptions("train", per_class=50, seed=3)
    again = vehicle_descriptions("train", per_class=50, seed=3)
    assert d.texts == again.texts and d.classes == VEHICLE_CLASSES
    assert len(set(d.texts)) == len(d.texts) == 50 * len(VEHICLE_CLASSES)
    assert np.bincount(d.labels).tolist() == [50] * len(VEHICLE_CLASSES)
    assert d.texts != vehicle_descriptions("train", per_class=50, seed=4).texts


def test_heldout_split_shares_no_template_or_context_with_training():
    assert not set(TEMPLATES["train"]) & set(TEMPLATES["heldout"])
    assert not set(CONTEXTS["train"]) & set(CONTEXTS["heldout"])
    train = vehicle_descriptions("train", per_class=200)
    held = vehicle_descriptions("heldout", per_class=100)
    assert not set(train.texts) & set(held.texts)
    for text in held.texts:
        assert not any(c in text for c in CONTEXTS["train"]), text
    fixed = [t.split("{")[0] for t in TEMPLATES["heldout"]]
    assert all(any(text.startswith(f) for f in fixed) for text in held.texts)


def test_description_errors():
    with pytest.raises(InvalidValueError, match=r"^split: expected one of \('train', 'heldout'\), got 'test'$"):
        vehicle_descriptions("test")
    with pytest.raises(InvalidValueError, match=r"^classes: no attribute lists for \['stroller'\]"):
        vehicle_descriptions(classes=("car", "stroller"))
    with pytest.raises(InvalidValueError, match=r"^per_class: 100000 is too many for split 'heldout' of car"):
        vehicle_descriptions("heldout", per_class=100000)
