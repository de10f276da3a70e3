"""The size-prior classifier: reference log-likelihoods, orientation invariance, accuracy on sampled boxes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import logsumexp
from scipy.stats import norm

from ovrecon.classify import CropItem, get_classifier
from ovrecon.classify.size_prior import SizePriorClassifier
from ovrecon.errors import InvalidValueError
from ovrecon.geometry import Box3D
from ovrecon.vocab import Vocabulary


@pytest.fixture(scope="module")
def vocab():
    return Vocabulary.load()


def item(wlh, yaw=0.0, z=0.0, points=None):
    return CropItem(Box3D.from_yaw([5.0, 1.0, z], wlh, yaw, "ego"), points=points)


def test_log_likelihood_matches_scipy(vocab):
    mean, std = vocab.size_priors()
    wlh = np.array([[1.9, 4.5, 1.6], [0.7, 0.7, 1.8]])
    got = SizePriorClassifier.size_log_likelihood(wlh, mean, std)
    as_is = norm.logpdf(wlh[:, None], mean[None], std[None]).sum(-1)
    turned = norm.logpdf(wlh[:, None][..., [1, 0, 2]], mean[None], std[None]).sum(-1)
    np.testing.assert_allclose(got, logsumexp([as_is, turned], axis=0, b=0.5), rtol=1e-10)


def test_scores_are_probabilities_and_orientation_agnostic(vocab):
    clf = get_classifier("size-prior")
    scores = clf.classify([item([1.9, 4.5, 1.6]), item([4.5, 1.9, 1.6], yaw=1.2)], vocab)
    assert scores.shape == (2, len(vocab))
    np.testing.assert_allclose(scores.sum(1), 1.0)
    np.testing.assert_allclose(scores[0], scores[1])
    assert vocab.names[int(scores[0].argmax())] == "car"
    assert clf.classify([], vocab).shape == (0, len(vocab))


def test_height_profile_term_moves_scores(vocab):
    clf = SizePriorClassifier()
    rng = np.random.default_rng(0)
    # A box the size of a bicycle/motorcycle footprint with an ambiguous height; LiDAR tops decide.
    wlh = [0.7, 1.9, 1.4]
    bottom = 0.3 - 0.7
    low = np.column_stack([rng.uniform(4.5, 5.5, 40), rng.uniform(0.5, 1.5, 40), rng.uniform(bottom, bottom + 1.0, 40)])
    high = low.copy()
    high[:, 2] = rng.uniform(bottom, bottom + 1.7, 40)
    s_low, s_high, s_none = clf.classify([item(wlh, z=0.3, points=low), item(wlh, z=0.3, points=high),
                                          item(wlh, z=0.3, points=low[:3])], vocab)
    b, m = vocab.index("bicycle"), vocab.index("motorcycle")
    assert s_low[b] / s_low[m] > s_none[b] / s_none[m]  # low top: more bicycle-like (h 1.27)
    assert s_high[b] / s_high[m] < s_low[b] / s_low[m]
    # Below min_points the term is off: equals the size-only scores.
    np.testing.assert_allclose(s_none, SizePriorClassifier(height_weight=0).classify([item(wlh, z=0.3)], vocab)[0])


def test_accuracy_on_boxes_sampled_from_priors(vocab):
    """Per-class accuracy on boxes drawn from the priors themselves (the Bayes rate of these priors)."""
    clf = get_classifier("size-prior")
    mean, std = vocab.size_priors()
    rng = np.random.default_rng(0)
    accuracy = {}
    for c, name in enumerate(vocab.names):
        wlh = np.maximum(rng.normal(mean[c], std[c], (400, 3)), 0.05)
        yaws = rng.uniform(-np.pi, np.pi, 400)
        scores = clf.classify([item(w, yaw=y) for w, y in zip(wlh, yaws)], vocab)
        accuracy[name] = float(np.mean(scores.argmax(1) == c))
    print("size-prior per-class accuracy:", {k: round(v, 3) for k, v in accuracy.items()})
    for name in ("car", "pedestrian", "traffic_cone"):
        assert accuracy[name] > 0.9, (name, accuracy[name])
    assert min(accuracy.values()) > 0.4
    assert np.mean(list(accuracy.values())) > 0.75


@pytest.mark.fixture_data
def test_real_keyframe_gt_boxes(real_pkl, vocab):
    """On the real keyframe's GT boxes the distinct-size classes are recognised."""
    from ovrecon.dataset import open_dataset

    ds = open_dataset(real_pkl)
    sample = ds.scene(ds.scenes()[0].name).samples[0]
    anns = [a for a in sample.annotations if a.detection_class in vocab.names]
    scores = get_classifier("size-prior").classify([CropItem(a.box) for a in anns], vocab)
    predicted = [vocab.names[i] for i in scores.argmax(1)]
    truth = [a.detection_class for a in anns]
    per_class = {}
    for name in sorted(set(truth)):
        hits = [p == t for p, t in zip(predicted, truth) if t == name]
        per_class[name] = (sum(hits), len(hits))
    print("real keyframe size-prior (correct, total):", per_class)
    assert per_class["pedestrian"][0] / per_class["pedestrian"][1] > 0.8
    assert per_class["car"][0] / per_class["car"][1] > 0.7


def test_bad_options():
    with pytest.raises(InvalidValueError, match=r"size-prior: needs height_weight >= 0"):
        SizePriorClassifier(height_weight=-1)
