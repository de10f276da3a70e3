"""Free-space evidence: ray counts through box cores against a dense reference, the beta-binomial fit and ratio,
and the shape model's use of them."""

import math

import numpy as np
import pytest
from scipy.stats import betabinom

from ovrecon.errors import ConfigError
from ovrecon.proposals.freespace import (CORE_BAND, CORE_FRACTION, RayCaster, fit_beta_binomial,
                                         log_beta_binomial_ratio)
from ovrecon.proposals.shape import ShapeFeatures, ShapeModel, ShapePrior
from ovrecon.vocab import Vocabulary


def _dense_reference(points, origin, center_xy, bottom, lwh, yaw, steps=4000):
    """Count passes and reach by sampling each ray segment densely and testing the core (slow, exact to 1/steps)."""
    l, w, h = lwh
    c, s = math.cos(yaw), math.sin(yaw)
    t = np.linspace(0.0, 1.0, steps)[None, :, None]
    samples = origin[None, None] + t * (points[:, None] - origin[None, None])  # [N, S, 3]
    dx, dy = samples[..., 0] - center_xy[0], samples[..., 1] - center_xy[1]
    u, v = c * dx + s * dy, -s * dx + c * dy
    z = samples[..., 2]
    inside = ((np.abs(u) <= CORE_FRACTION * l / 2) & (np.abs(v) <= CORE_FRACTION * w / 2)
              & (z >= bottom + CORE_BAND[0] * h) & (z <= bottom + CORE_BAND[1] * h))
    reach = inside.any(axis=1)
    last_inside = np.where(inside, np.arange(steps)[None], -1).max(axis=1)
    passes = reach & (last_inside < steps - 1)
    return int(passes.sum()), int(reach.sum())


def test_counts_match_a_dense_reference_on_random_rays_and_boxes():
    rng = np.random.default_rng(3)
    origin = np.array([0.9, 0.0, 1.84])
    for trial in range(12):
        points = np.column_stack([rng.uniform(-40, 40, 400), rng.uniform(-40, 40, 400), rng.uniform(-1.0, 4.0, 400)])
        center = rng.uniform(-20, 20, 2)
        if np.hypot(*(center - origin[:2])) < 4:
            continue
        lwh, yaw, bottom = (rng.uniform(2, 12), rng.uniform(1, 3), rng.uniform(1.5, 4)), rng.uniform(-math.pi, math.pi), -0.2
        got = RayCaster(points, origin).count(center, bottom, lwh, yaw)
        ref = _dense_reference(points, origin, center, bottom, lwh, yaw)
        # the dense reference misses segments that clip a corner by less than a step
        assert got[0] == pytest.approx(ref[0], abs=1) and got[1] == pytest.approx(ref[1], abs=1), (trial, got, ref)


def test_a_wall_behind_empty_space_passes_and_a_near_face_does_not_reach():
    origin = np.zeros(3)
    ys, zs = np.meshgrid(np.linspace(-1.5, 1.5, 31), np.linspace(0.2, 3.0, 15))
    wall = np.column_stack([np.full(ys.size, 30.0), ys.ravel(), zs.ravel()])  # a wall at 30 m
    face = wall.copy()
    face[:, 0] = 14.0  # the near face of an object whose box is 15-25 m
    caster = RayCaster(np.concatenate([wall]), origin)
    passes, reach = caster.count((20.0, 0.0), 0.0, (10.0, 2.5, 3.0), 0.0)
    assert reach > 0 and passes == reach
    assert RayCaster(face, origin).count((20.0, 0.0), 0.0, (10.0, 2.5, 3.0), 0.0) == (0, 0)
    ys, zs = np.meshgrid(np.linspace(-0.5, 0.5, 11), np.linspace(1.2, 2.4, 7))
    inside = np.column_stack([np.full(ys.size, 20.0), ys.ravel(), zs.ravel()])  # returns from inside the core
    passes, reach = RayCaster(inside, origin).count((20.0, 0.0), 0.0, (10.0, 2.5, 3.0), 0.0)
    assert passes == 0 and reach > 0


def test_a_box_behind_the_sensor_across_the_azimuth_wrap_is_counted():
    origin = np.zeros(3)
    ys, zs = np.meshgrid(np.linspace(-1.0, 1.0, 21), np.linspace(0.5, 2.5, 9))
    wall = np.column_stack([np.full(ys.size, -30.0), ys.ravel(), zs.ravel()])  # azimuths near +-pi
    passes, reach = RayCaster(wall, origin).count((-20.0, 0.0), 0.0, (6.0, 2.0, 3.0), 0.0)
    assert reach == passes and reach > 50
    assert RayCaster(wall, origin).count((-0.5, 0.0), 0.0, (6.0, 2.0, 3.0), 0.0) == (0, 0)  # sensor inside


def test_beta_binomial_fit_recovers_its_parameters_and_the_ratio_is_the_pmf_ratio():
    rng = np.random.default_rng(0)
    n = rng.integers(5, 60, 4000)
    k = betabinom.rvs(n, 2.0, 5.0, random_state=rng)
    a, b = fit_beta_binomial(k, n)
    assert a == pytest.approx(2.0, rel=0.15) and b == pytest.approx(5.0, rel=0.15)
    ref = betabinom.logpmf(k[:20], n[:20], 2.0, 5.0) - betabinom.logpmf(k[:20], n[:20], 0.5, 0.3)
    np.testing.assert_allclose(log_beta_binomial_ratio(k[:20], n[:20], 2.0, 5.0, 0.5, 0.3), ref, atol=1e-9)
    with pytest.raises(ValueError, match="no counts with trials to fit"):
        fit_beta_binomial([0, 0], [0, 0])


def test_shape_model_lowers_a_kind_whose_box_the_rays_cross():
    vocab = Vocabulary.load()
    base = ShapePrior.load()
    prior = ShapePrior.from_dict({**_prior_dict(base), "free_space": {"truck": [2.0, 8.0, 8.0, 2.0]}})
    model = ShapeModel(vocab, prior)
    t = model.names.index("truck")
    f = [ShapeFeatures((6.5, 2.4, 2.9), 0.5, 0.3, 0, 300, 20.0)]
    counts = np.zeros((1, len(model.names), 2), np.int64)
    without = model.score(f, free_space=counts).posterior[0, t]
    assert without == pytest.approx(model.score(f).posterior[0, t])  # no rays: no evidence
    counts[0, t] = (40, 40)  # every ray through the truck's core ends beyond it
    crossed = model.score(f, free_space=counts).posterior[0, t]
    counts[0, t] = (2, 40)
    solid = model.score(f, free_space=counts).posterior[0, t]
    assert crossed < 0.05 * without and solid > without


def _prior_dict(prior: ShapePrior) -> dict:
    import yaml

    from ovrecon.proposals.shape import DEFAULT_SHAPE_PRIOR_PATH

    data = yaml.safe_load(DEFAULT_SHAPE_PRIOR_PATH.read_text())
    data.pop("free_space", None)
    return data


def test_free_space_parameters_are_checked():
    with pytest.raises(ConfigError, match=r"^shape prior: free_space: expected 4 positive numbers \(a, b, a_other, b_other\) per kind$"):
        ShapePrior.from_dict({**_prior_dict(ShapePrior.load()), "free_space": {"car": [1.0, 2.0, 0.0, 1.0]}})
