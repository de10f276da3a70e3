"""What one laser ring shows: hard surfaces are smooth along it and foliage is not (roughness, and the
shape model's one-sided term); consecutive returns with no beam seen past them join a cluster's gap."""

import math

import numpy as np
import pytest

from ovrecon.errors import ConfigError
from ovrecon.proposals.cluster import detect_clusters, ring_links, ring_roughness, split_at_gaps
from ovrecon.proposals.config import ClusterConfig
from ovrecon.proposals.shape import ROUGHNESS_UNKNOWN, ShapeFeatures, ShapeModel, ShapePrior
from ovrecon.vocab import Vocabulary

STEP = math.radians(360 / 1090)  # the synthetic HDL-32E's azimuth step
ELEVATIONS = np.radians(np.linspace(-30.67, 10.67, 32))


def _scan(range_of, azimuths, rings, rng, noise=0.015, dropout=0.0):
    """Return (points [N, 3], ring [N]) of rays from the origin; range_of(az, el) -> true range or nan."""
    A, R = np.meshgrid(azimuths, rings, indexing="ij")
    A, R = A.ravel(), R.ravel()
    E = ELEVATIONS[R]
    r = range_of(A, E) + rng.normal(0, noise, A.size)
    keep = np.isfinite(r) & (rng.uniform(size=A.size) >= dropout)
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], 1)
    return d[keep] * r[keep, None], R[keep]


def _wall(distance):
    return lambda a, e: distance / (np.cos(a) * np.cos(e))  # the plane x = distance


def _reference(points, ring, sensor, max_step_deg, min_triplets):
    """A plain loop over each ring's azimuth-sorted returns."""
    rel = points - sensor
    base = math.atan2(rel[:, 1].mean(), rel[:, 0].mean())
    values = []
    for k in np.unique(ring):
        sel = rel[ring == k]
        az = [(math.atan2(p[1], p[0]) - base + math.pi) % (2 * math.pi) - math.pi for p in sel]
        rr = [float(np.linalg.norm(p)) for p in sel]
        pairs = sorted(zip(az, rr))
        for (a0, r0), (a1, r1), (a2, r2) in zip(pairs, pairs[1:], pairs[2:]):
            if 0 < a1 - a0 <= math.radians(max_step_deg) and 0 < a2 - a1 <= math.radians(max_step_deg):
                t = (a1 - a0) / (a2 - a0)
                values.append(abs(r1 - ((1 - t) * r0 + t * r2)))
    return float(np.median(values)) if len(values) >= min_triplets else -1.0


def test_a_wall_measures_the_range_noise_and_foliage_decimetres():
    rng = np.random.default_rng(0)
    az = np.arange(-0.15, 0.15, STEP)
    pts, ring = _scan(_wall(10.0), az, np.arange(10, 24), rng)
    # Second difference of iid noise: std sigma * sqrt(1.5); the median of |N(0, s)| is 0.6745 s.
    expected = 0.6745 * 0.015 * math.sqrt(1.5)
    assert ring_roughness(pts, ring, np.zeros(3)) == pytest.approx(expected, rel=0.12)
    # A hedge: each beam stops somewhere within 0.6 m of leaves in front of the same plane.
    hedge = lambda a, e: _wall(10.0)(a, e) + rng.uniform(0.0, 0.6, a.shape)  # noqa: E731
    pts, ring = _scan(hedge, az, np.arange(10, 24), rng)
    assert ring_roughness(pts, ring, np.zeros(3)) > 0.1


def test_roughness_matches_a_loop_reference_with_lost_returns():
    rng = np.random.default_rng(1)
    bumpy = lambda a, e: 15.0 + 0.3 * np.sin(40 * a) + rng.uniform(0, 0.1, a.shape)  # noqa: E731
    pts, ring = _scan(bumpy, np.arange(0.4, 0.7, STEP), np.arange(5, 20), rng, dropout=0.3)
    sensor = np.array([0.3, -0.2, 0.1])
    for max_step in (0.4, 0.75, 1.2):
        assert ring_roughness(pts, ring, sensor, max_step) == pytest.approx(
            _reference(pts, ring, sensor, max_step, 5), abs=1e-12)


def test_a_cluster_behind_the_sensor_straddles_plus_minus_pi():
    rng = np.random.default_rng(2)
    az = np.arange(-0.1, 0.1, STEP)
    pts, ring = _scan(_wall(8.0), az, np.arange(12, 22), rng)
    behind = pts * np.array([-1.0, -1.0, 1.0])  # the same wall turned by 180 degrees about the sensor
    assert np.ptp(np.arctan2(behind[:, 1], behind[:, 0])) > 6.0  # its azimuths wrap
    assert ring_roughness(behind, ring, np.zeros(3)) == pytest.approx(ring_roughness(pts, ring, np.zeros(3)))


def test_too_few_runs_are_unknown():
    pts = np.array([[10.0, 0.0, 0.0], [10.0, 0.05, 0.0], [10.0, 0.1, 0.0], [10.0, 0.15, 0.0]])
    assert ring_roughness(pts, np.zeros(4, int), np.zeros(3)) == ROUGHNESS_UNKNOWN  # 2 runs of three
    assert ring_roughness(pts, np.arange(4), np.zeros(3)) == ROUGHNESS_UNKNOWN  # one return per ring
    assert ring_roughness(pts[:2], np.zeros(2, int), np.zeros(3)) == ROUGHNESS_UNKNOWN


def test_detect_clusters_measures_each_cluster_from_the_keyframe_sweep():
    rng = np.random.default_rng(3)
    sensor = np.array([0.0, 0.0, 1.8])
    ground_z = -1.8  # in the sensor's frame

    def scene(a, e):
        down = np.sin(e) < 0
        r_ground = np.where(down, ground_z / np.where(down, np.sin(e), -1.0), np.nan)
        # A car's side (the plane x = 12, |y| < 2, 0.2-1.5 m above ground) and a hedge at y = 12.
        r_car = 12.0 / (np.cos(a) * np.cos(e))
        y_car, z_car = r_car * np.cos(e) * np.sin(a), r_car * np.sin(e)
        car = (np.abs(y_car) < 2.0) & (z_car > ground_z + 0.2) & (z_car < ground_z + 1.5) & (np.cos(a) > 0)
        r_hedge = 12.0 / (np.sin(a) * np.cos(e)) + rng.uniform(0, 0.5, a.shape)
        x_hedge, z_hedge = r_hedge * np.cos(e) * np.cos(a), r_hedge * np.sin(e)
        hedge = (np.abs(x_hedge) < 2.0) & (z_hedge > ground_z + 0.3) & (z_hedge < ground_z + 1.6) & (np.sin(a) > 0)
        return np.where(car, r_car, np.where(hedge, r_hedge, r_ground))

    pts, ring = _scan(scene, np.arange(-math.pi, math.pi, STEP), np.arange(0, 20), rng, noise=0.01)
    pts = pts + sensor
    config = ClusterConfig(nsweeps=1)
    dets = {round(float(np.arctan2(d.fit.center[1], d.fit.center[0])), 1): d
            for d in detect_clusters(pts, config, None, ring, sensor) if np.hypot(*d.fit.center) < 15}
    car, hedge = dets[0.0], dets[round(math.pi / 2, 1)]
    assert car.features.roughness < 0.02
    assert hedge.features.roughness > 0.05
    # Without rings (or without the sensor's position) the roughness is unknown.
    assert {d.features.roughness for d in detect_clusters(pts, config)} == {ROUGHNESS_UNKNOWN}
    # Returns of earlier sweeps (time lag > 0) do not count: their rings interleave with the keyframe's.
    lagged = detect_clusters(pts, config, np.full(len(pts), 0.05), ring, sensor)
    assert {d.features.roughness for d in lagged} == {ROUGHNESS_UNKNOWN}


@pytest.fixture(scope="module")
def model():
    return ShapeModel(Vocabulary.load())


def test_a_rough_cluster_is_unlikely_to_be_a_rigid_object(model):
    names = model.vocab.names
    car_sized = ShapeFeatures((4.4, 1.8, 1.5), 0.3, 0.1, 0, 300, 15.0)
    smooth = model.score([car_sized.replace(roughness=0.012)])
    unknown = model.score([car_sized])
    rough = model.score([car_sized.replace(roughness=0.2)])
    np.testing.assert_allclose(smooth.class_log_likelihood, unknown.class_log_likelihood)
    np.testing.assert_allclose(smooth.background_log_likelihood, unknown.background_log_likelihood)
    assert rough.background_log_likelihood[0] > smooth.background_log_likelihood[0]  # foliage: any size
    rigid = np.array([n in model.prior.rigid_classes for n in names])
    assert rigid[names.index("car")] and not any(rigid[names.index(n)] for n in ("pedestrian", "bicycle", "construction_vehicle"))
    drop = rough.class_log_likelihood - smooth.class_log_likelihood
    np.testing.assert_allclose(drop[0, rigid], math.log(model.prior.rough_rigid_likelihood))
    between = np.array([n in model.prior.rough_class_likelihood for n in names])
    np.testing.assert_allclose(drop[0, between], math.log(0.1))  # a construction machine: in between
    np.testing.assert_allclose(drop[0, ~rigid & ~between], 0.0)
    assert names[int(np.argmax(smooth.posterior[0, :-1]))] == "car"
    assert int(np.argmax(rough.posterior[0])) == len(names)  # background: a car-sized hedge
    assert rough.posterior[0, names.index("car")] < 0.3 * smooth.posterior[0, names.index("car")]
    assert ShapeFeatures.from_dict(rough_dict := car_sized.replace(roughness=0.2).to_dict()).roughness == 0.2
    legacy = {k: v for k, v in rough_dict.items() if k != "roughness"}  # proposals written before the feature
    assert ShapeFeatures.from_dict(legacy).roughness == ROUGHNESS_UNKNOWN


def test_rough_prior_values_are_checked():
    prior = ShapePrior.load().__dict__
    base = {k: v for k, v in prior.items()}
    base["histograms"] = {k: {"edges": list(h.edges), "counts": {g: list(c) for g, c in h.counts.items()}}
                          for k, h in prior["histograms"].items()}
    for bad in ({"rough_rigid_likelihood": 0.0}, {"rough_surface": -0.01}, {"rough_class_likelihood": {"car": 2.0}}):
        with pytest.raises(ConfigError, match=r"^p: rough_rigid_likelihood and rough_class_likelihood must lie in "
                                              r"\(0, 1\] and rough_surface be > 0$"):
            ShapePrior.from_dict({**base, **bad}, "p")
    assert ShapePrior.from_dict({**base, "rigid_classes": ["car"]}, "p").rigid_classes == ("car",)


def _ring_of(ranges, step_deg=0.33, ring=5):
    """Returns of one ring at azimuths 0, step, 2 step, ... (nan: no return) -> (points, ring, indices of returns)."""
    a = np.radians(step_deg) * np.arange(len(ranges))
    ranges = np.asarray(ranges, float)
    ok = np.flatnonzero(np.isfinite(ranges))
    pts = np.stack([np.cos(a) * ranges, np.sin(a) * ranges, np.zeros_like(a)], 1)[ok]
    return pts, np.full(len(ok), ring), ok


def test_links_bridge_lost_returns_and_occluders_but_not_a_seen_through_gap():
    nan = np.nan
    cases = {  # ranges along one ring; the 20 m returns are kept (object), the rest not
        "lost return": ([20.0, 20.0, nan, 20.0], True),
        "occluder in front": ([20.0, 20.0, 8.0, 20.0], True),
        "ground seen through": ([20.0, 20.0, 23.0, 20.0], False),
        "too far apart": ([20.0, 20.0, nan, nan, nan, 20.0], False),
        "range step": ([20.0, 20.0, 21.5], False),
    }
    for name, (ranges, bridged) in cases.items():
        pts, ring, ok = _ring_of(ranges)
        kept = np.isclose(np.linalg.norm(pts, axis=1), 20.0) | np.isclose(np.linalg.norm(pts, axis=1), 21.5)
        links = {tuple(sorted(ok[list(pair)])) for pair in ring_links(pts, ring, np.zeros(3), kept, 1.0, 1.0)}
        assert (0, 1) in links, name
        last = len(ranges) - 1
        assert ((1, last) in links) == bridged, name


def test_a_link_across_a_gap_keeps_the_cluster_whole():
    xy = np.r_[np.c_[np.arange(0, 1.5, 0.05), np.zeros(30)], np.c_[np.arange(1.9, 3.5, 0.05), np.zeros(32)]]
    members = np.arange(len(xy))
    assert [len(p) for p in split_at_gaps(members, xy, 0.3, 1.0)] == [30, 32]
    assert [len(p) for p in split_at_gaps(members, xy, 0.3, 1.0, np.array([[29, 30]]))] == [62]
    # Links within one side do not bridge the gap, and are carried into the pieces' own indices.
    pieces = split_at_gaps(members, xy, 0.3, 1.0, np.array([[0, 1], [40, 41]]))
    assert [p.tolist() for p in pieces] == [list(range(30)), list(range(30, 62))]


def test_a_car_side_with_dark_returns_stays_one_cluster():
    """A 4 m car side at 20 m seen at 70 deg incidence, single sweep: its returns lie 0.34 m apart
    along the side, and those of a dark 0.4 m stretch in its middle are lost."""
    rng = np.random.default_rng(4)
    ground_z = -1.8
    n = np.array([math.cos(math.radians(70)), math.sin(math.radians(70))])  # the side's normal
    t = np.array([-n[1], n[0]])  # along the side

    def scene(a, e, hole_range):
        down = np.sin(e) < 0
        r_ground = np.where(down, ground_z / np.where(down, np.sin(e), -1.0), np.nan)
        r_side = 20.0 * n[0] / (np.cos(e) * np.cos(a - math.radians(70)))
        xy = np.stack([np.cos(a), np.sin(a)], -1) * (r_side * np.cos(e))[..., None]
        along, z = (xy - [20.0, 0.0]) @ t, r_side * np.sin(e)
        side = (np.abs(along) < 2.0) & (z > ground_z + 0.3) & (z < ground_z + 1.5)
        hole = side & (np.abs(along) < 0.2)
        return np.where(hole, hole_range, np.where(side, r_side, r_ground))

    config = ClusterConfig(nsweeps=1)
    sensor = np.array([0.0, 0.0, 1.8])
    az = np.arange(-0.2, 0.2, STEP)
    near = lambda dets: [d for d in dets if np.hypot(*(d.fit.center - [20.0, 0.0])) < 2.5]  # noqa: E731
    found = {}
    for name, hole_range in (("dark", np.nan), ("seen through", 40.0)):
        pts, ring = _scan(lambda a, e: scene(a, e, hole_range), az, np.arange(0, 24), rng, noise=0.01)
        pts = pts + sensor
        side = int(((np.abs(np.linalg.norm(pts[:, :2], axis=1) - 20.0) < 3.0) & (pts[:, 2] > 0.25)).sum())
        found[name] = (side, sorted(len(d.points) for d in near(detect_clusters(pts, config, None, ring, sensor))),
                       sorted(len(d.points) for d in near(detect_clusters(pts, config))))
        if name == "dark":
            # With an earlier sweep in the cloud (here: the same returns 0.05 s older) the keyframe's
            # links are not used: earlier sweeps fill the spacing in, and a gap they leave is real.
            lag = np.r_[np.zeros(len(pts)), np.full(len(pts), 0.05)]
            two = detect_clusters(np.r_[pts, pts], config, lag, np.r_[ring, ring], sensor)
            assert max(len(d.points) for d in near(two)) < 2 * side
    side, with_rings, without = found["dark"]
    assert with_rings == [side]  # no beam saw past the dark stretch: one car
    assert max(without) < side  # without rings its sparse returns fall apart
    side, with_rings, _ = found["seen through"]
    assert len(with_rings) == 2 and sum(with_rings) == side  # beams that reached a wall behind open a real gap
