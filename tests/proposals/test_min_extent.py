import numpy as np

from ovrecon.proposals.cluster import propose_from_points
from ovrecon.proposals.config import ClusterConfig


def flat_ground(rng, n=6000):
    xy = rng.uniform(-30, 30, (n, 2))
    return np.column_stack([xy, rng.normal(0.0, 0.01, n)])


def one_sided_pedestrian(rng, x=10.0, n=80):
    """Points on the sensor-facing side of a 0.7 m wide, 1.7 m tall person at (x, 0): a sliver in depth."""
    y = rng.uniform(-0.35, 0.35, n)
    z = rng.uniform(0.35, 1.7, n)
    return np.column_stack([np.full(n, x) + rng.normal(0, 0.01, n), y, z])


def test_one_sided_view_is_widened_away_from_the_sensor():
    rng = np.random.default_rng(0)
    points = np.concatenate([flat_ground(rng), one_sided_pedestrian(rng)])
    assert propose_from_points(points, ClusterConfig(min_extent=0.0)) == []  # the sliver fails min_area
    (p,) = propose_from_points(points, ClusterConfig(min_extent=0.4))
    assert p.box.wlh[:2].min() >= 0.4 - 1e-9
    assert p.box.center[0] > 10.1  # grown behind the visible face, not towards the ego
    assert p.box.contains(one_sided_pedestrian(np.random.default_rng(1))).mean() > 0.9
