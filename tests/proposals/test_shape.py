"""The shape model: features of known point sets, lower-bound extents, background, completion."""

import numpy as np
import pytest

from ovrecon.errors import ConfigError
from ovrecon.proposals.shape import RAY_ANGLE_BINS, ShapeFeatures, ShapeModel, ShapePrior, ray_angle, shape_features
from ovrecon.vocab import Vocabulary


def _box_points(l, w, h, bottom=0.0, step=0.1):
    xs, ys, zs = np.arange(0, l + 1e-9, step), np.arange(0, w + 1e-9, step), np.arange(bottom, h + 1e-9, step)
    grid = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), -1).reshape(-1, 3)
    return grid


def test_features_of_a_floating_box_measure_extents_and_clearance():
    pts = _box_points(10.0, 2.5, 3.8, bottom=1.1)
    pts[:, :2] += [20.0, 5.0]
    f = shape_features(pts, pts[:, 2], np.array([25.0, 6.25]), 0.0)
    np.testing.assert_allclose(f.visible_lwh, (10.0, 2.5, 3.8), atol=0.06)
    assert f.clearance == pytest.approx(1.1, abs=1e-6)
    assert f.top_spread == pytest.approx(0.0, abs=1e-9)
    assert f.high_points == 0 and f.num_points == len(pts)
    high = np.array([[25.0, 6.0], [40.0, 6.0]])  # one above the footprint, one far away
    assert shape_features(pts, pts[:, 2], np.array([25.0, 6.25]), 0.0, high).high_points == 1
    assert ShapeFeatures.from_dict(f.to_dict()).visible_lwh == pytest.approx(f.visible_lwh, abs=1e-4)


@pytest.fixture(scope="module")
def model():
    return ShapeModel(Vocabulary.load())


def _f(l, w, h, clearance=0.35, spread=0.1, high=0):
    return ShapeFeatures((l, w, h), clearance, spread, high, 200, 15.0)


def test_visible_extents_are_lower_bounds(model):
    names = model.vocab.names
    # A car seen head-on: its 1.9 m width and 0.5 m of depth. As true sizes this is a
    # motorcycle-like sliver; as lower bounds it is a car seen from the front.
    s = model.score([_f(1.9, 0.5, 1.6)])
    assert names[int(np.argmax(s.posterior[0, :-1]))] == "car"
    assert s.swapped[0, names.index("car")]  # the visible long side is the car's width
    length, width, height = model.complete((1.9, 0.5, 1.6), names.index("car"), True)
    assert 4.0 < length < 5.2 and 1.8 < width < 2.2


def test_completion_keeps_a_fully_seen_extent_and_fills_a_short_one(model):
    car = model.vocab.names.index("car")
    length, width, _ = model.complete((4.6, 1.95, 1.7), car, False)
    assert length == pytest.approx(4.6, abs=0.15) and width == pytest.approx(1.95, abs=0.1)
    length, _, _ = model.complete((1.2, 1.95, 1.7), car, False)
    assert length > 4.0


def test_background_outcome_for_clusters_that_continue_upwards(model):
    s = model.score([_f(6.0, 0.6, 3.9, clearance=0.35, high=40), _f(4.5, 1.9, 1.6)])
    assert s.background[0] > 0.9
    assert s.background[1] < 0.2
    np.testing.assert_allclose(s.posterior.sum(1), 1.0)


def test_scene_background_share_is_fitted_by_em(model):
    clutter = [_f(6.0, 0.5, 3.9, high=30)] * 8 + [_f(4.5, 1.9, 1.6)] * 2
    share = model.fit_background_prior(clutter)
    assert 0.7 < share < 0.9
    assert model.fit_background_prior([]) == model.prior.background_prior


def test_prior_file_errors(tmp_path):
    bad = tmp_path / "p.yaml"
    bad.write_text("full_footprint: [0.5, 0.5, 0.5, 0.5]\n")
    with pytest.raises(ConfigError, match="full_footprint: expected 4 probabilities summing to 1"):
        ShapePrior.load(bad)
    bad.write_text("colour: red\n")
    with pytest.raises(ConfigError, match="unknown key\\(s\\) colour"):
        ShapePrior.load(bad)
    bad.write_text("size_mean: {wheelchair: [0.7, 1.1]}\n")
    with pytest.raises(ConfigError, match=r"^[^:]*p\.yaml: size_mean: expected 3 positive numbers \(w, l, h\) per class"):
        ShapePrior.load(bad)
    bad.write_text("full_view_ratio: {pedestrian: [0.78, 1.2]}\n")
    with pytest.raises(ConfigError, match=r"^[^:]*p\.yaml: full_view_ratio: expected 2 numbers in \(0, 1\] \(w, l\) per class$"):
        ShapePrior.load(bad)
    bad.write_text("far_share: {bicycle: [0.3, 1.0]}\n")
    with pytest.raises(ConfigError, match=r"^[^:]*p\.yaml: far_share: expected 2 numbers in \[0\.5, 1\] \(w, l\) per class$"):
        ShapePrior.load(bad)
    bad.write_text("full_by_ray_angle: {car: [[0.1, 0.6, 0.6, 0.6, 0.7, 0.7], [0.9, 0.8]]}\n")
    with pytest.raises(ConfigError, match=r"^[^:]*p\.yaml: full_by_ray_angle: expected 2 lists \(length, width\) of "
                                          r"6 probabilities per class$"):
        ShapePrior.load(bad)
    with pytest.raises(ConfigError, match="cannot read shape prior"):
        ShapePrior.load(tmp_path / "absent.yaml")


def test_edge_fit_tells_surfaces_from_volumes():
    rng = np.random.default_rng(0)
    along = np.c_[rng.uniform(0, 4.5, 200), np.zeros(200)]
    across = np.c_[np.zeros(80), rng.uniform(0, 1.9, 80)]
    l_shape = np.vstack([along, across])  # a car's side and rear, as a LiDAR sees them
    filled = rng.uniform([0, 0], [4.5, 1.9], (280, 2))  # a bush of the same outline
    z = rng.uniform(0.3, 1.6, 280)
    f_l = shape_features(np.c_[l_shape, z], z, np.array([2.25, 0.95]), 0.0)
    f_v = shape_features(np.c_[filled, z], z, np.array([2.25, 0.95]), 0.0)
    assert f_l.edge_fit < 0.05
    assert f_v.edge_fit > 0.3


def test_a_known_axis_rules_out_the_turned_footprint(model):
    names = model.vocab.names
    # A moving car seen from behind: 0.9 m along its motion, 1.9 m across. Turned, the
    # footprint could be a bicycle's side; along its motion a bicycle is never 1.9 m wide.
    f = [_f(0.9, 1.9, 1.3)]
    free = model.score(f).posterior[0]
    known = model.score(f, axis_known=np.array([True])).posterior[0]
    assert known[names.index("bicycle")] < 0.2 * free[names.index("bicycle")] + 1e-9
    assert names[int(np.argmax(known[:-1]))] == "car"


def test_the_visible_height_is_the_true_height_less_a_beam_gap(model):
    car, truck = model.vocab.names.index("car"), model.vocab.names.index("truck")
    near = model.height_terms(np.array([1.7, 1.7]), np.array([5.0, 45.0]))
    # at 45 m a beam gap is ~1 m, so a 1.7 m top is what a 2.7 m truck shows too
    assert near[0, car] - near[0, truck] > near[1, car] - near[1, truck]
    cut = model.height_terms(np.array([3.95]), np.array([10.0]))  # at the 4 m cut: censored
    assert cut[0, model.vocab.names.index("trailer")] > cut[0, car]


def test_measured_speed_separates_standing_from_riding_classes(model):
    names = model.vocab.names
    # A 12 m x 3 m x 3.4 m box: a bus or a trailer by its shape. Standing, the trailer (which
    # the fitted data never saw move) gains; at traffic speed the bus does.
    standing = model.score([_f(12.0, 3.0, 3.4).replace(speed=0.0)]).posterior[0]
    riding = model.score([_f(12.0, 3.0, 3.4).replace(speed=9.0)]).posterior[0]
    bus, trailer = names.index("bus"), names.index("trailer")
    assert riding[bus] / riding[trailer] > 10 * standing[bus] / standing[trailer]
    assert names[int(np.argmax(riding[:-1]))] == "bus"


def test_an_unmeasured_speed_adds_no_term(model):
    import dataclasses

    f = _f(4.5, 1.9, 1.6)
    assert f.speed == -1.0  # unknown by default
    without = dataclasses.replace(model.prior, histograms={k: v for k, v in model.prior.histograms.items()
                                                           if k != "speed"})
    plain = ShapeModel(model.vocab, without)
    np.testing.assert_allclose(model.score([f]).class_log_likelihood, plain.score([f]).class_log_likelihood)
    assert not np.allclose(model.score([f.replace(speed=8.0)]).class_log_likelihood,
                           plain.score([f]).class_log_likelihood)
    # Per view: only views with a measured speed count, averaged.
    views = [[f, f.replace(speed=8.0)]]
    np.testing.assert_allclose(model.score([f], views=views).class_log_likelihood,
                               model.score([f], views=[[f.replace(speed=8.0)]]).class_log_likelihood)
    assert ShapeFeatures.from_dict({**f.to_dict(), "speed": 8.0}).speed == 8.0
    legacy = {k: v for k, v in f.to_dict().items() if k != "speed"}  # proposals written before the feature
    assert ShapeFeatures.from_dict(legacy).speed == -1.0


def test_kinds_the_vocabulary_does_not_list_count_as_no_object_of_it(model):
    import dataclasses

    assert model.other_names == ["stroller", "wheelchair"]
    ped = model.vocab.names.index("pedestrian")
    # A wheelchair with its occupant, fully seen (1.1 x 0.68 x 1.3 m), rolling slowly: a
    # pedestrian is the vocabulary's nearest class, but no object of it is likelier.
    wheelchair = _f(1.1, 0.68, 1.3).replace(speed=0.8)
    s = model.score([wheelchair])
    assert s.posterior[0, -1] > 0.5 > s.posterior[0, ped]
    assert s.unlisted[0] > s.posterior[0, -1] / 2  # mostly a wheelchair, not clutter
    assert s.other_log_likelihood.shape == (1, 2) and s.class_log_likelihood.shape == (1, len(model.vocab))
    np.testing.assert_allclose(s.posterior.sum(1), 1.0)
    # Listed, it is named.
    listed = ShapeModel(Vocabulary.load(extra_classes=["wheelchair"]))
    assert listed.other_names == ["stroller"]
    named = listed.score([wheelchair]).posterior[0]
    assert listed.vocab.names[int(np.argmax(named[:-1]))] == "wheelchair" and named[-1] < 0.5
    # A prior without fitted means knows no other kinds: the same cluster is a pedestrian.
    plain = ShapeModel(model.vocab, dataclasses.replace(model.prior, size_mean={}))
    assert plain.other_names == []
    assert plain.score([wheelchair]).posterior[0, ped] > 0.5
    # A walking pedestrian stays one.
    walker = model.score([_f(0.7, 0.6, 1.75).replace(speed=1.3)]).posterior[0]
    assert walker[ped] > 0.8
    # A vocabulary of cars and pedestrians alone does not call a truck a car.
    full = Vocabulary.load()
    small = Vocabulary(tuple(c for c in full.classes if c.name in ("car", "pedestrian")), full.templates,
                       full.template_set, full.extras)
    two = ShapeModel(small, model.prior)
    assert "truck" in two.other_names and "car" not in two.other_names
    back = _f(2.3, 2.0, 2.4).replace(speed=8.0)  # a box truck seen end-on at traffic speed
    car = small.names.index("car")
    truck = two.score([back]).posterior[0]
    assert truck[-1] > 0.9 > 0.1 > truck[car]
    assert ShapeModel(small, dataclasses.replace(model.prior, size_mean={})).score([back]).posterior[0, car] > 0.9


def test_a_fully_seen_pedestrian_completes_to_its_width_over_the_full_view_ratio():
    import dataclasses

    vocab = Vocabulary.load()
    ped = vocab.names.index("pedestrian")
    base = ShapePrior.load()
    assert base.full_view_ratio["pedestrian"][0] < 0.9  # fitted: the returns span less than the annotated box
    plain = ShapeModel(vocab, dataclasses.replace(base, full_view_ratio={}))
    fitted = ShapeModel(vocab, dataclasses.replace(base, full_view_ratio={"pedestrian": (0.8, 1.0)}))
    seen = (0.7, 0.54, 1.7)  # a pedestrian's 0.54 m across, as a full view shows it
    _, width_plain, _ = plain.complete(seen, ped, False)
    _, width_fitted, _ = fitted.complete(seen, ped, False)
    assert width_plain < 0.62 and width_fitted == pytest.approx(0.54 / 0.8, abs=0.03)
    # the car's fitted ratio is near 1: a fully seen car keeps its size
    length, width, _ = ShapeModel(vocab).complete((4.6, 1.95, 1.7), vocab.names.index("car"), False)
    assert length == pytest.approx(4.6, abs=0.15) and width == pytest.approx(1.95, abs=0.1)


def test_ray_angle_of_the_visible_long_side():
    assert ray_angle(0.0, (20.0, 0.0)) == pytest.approx(0.0)  # pointing at the sensor: seen end-on
    assert ray_angle(np.pi / 2, (20.0, 0.0)) == pytest.approx(90.0)  # across the ray: seen side-on
    assert ray_angle(np.pi, (-10.0, -10.0)) == pytest.approx(45.0)
    assert ray_angle(0.0, (21.0, 1.0), sensor_xy=(1.0, 0.0)) == pytest.approx(np.degrees(np.arctan2(1.0, 20.0)))
    # a cluster whose points run across the ray (a car's rear seen from behind) at 90 degrees,
    # whichever footprint side the box fit called its yaw
    face = np.c_[np.full(20, 20.0), np.linspace(-0.8, 0.8, 20), np.full(20, 0.6)]
    for yaw in (0.0, np.pi / 2):
        f = shape_features(face, face[:, 2], np.array([20.0, 0.0]), yaw)
        assert f.ray_angles == pytest.approx((90.0,))
        assert ShapeFeatures.from_dict(f.to_dict()).ray_angles == pytest.approx((90.0,))
    with pytest.raises(ValueError, match="ray_angles: expected degrees in \\[0, 90\\]"):
        ShapeFeatures.from_dict({**f.to_dict(), "ray_angles": [120.0]})


def _prior_with(table):
    import dataclasses

    return dataclasses.replace(ShapePrior.load(), full_by_ray_angle=table)


def test_footprint_visibility_follows_the_ray_angle_of_each_view():
    length = (0.1, 0.3, 0.5, 0.6, 0.7, 0.8)
    width = (0.9, 0.8, 0.7, 0.6, 0.5, 0.2)
    model = ShapeModel(Vocabulary.load(), _prior_with({"objects": (length, width)}))
    counts = np.zeros((3, RAY_ANGLE_BINS))
    counts[0, 0] = 1  # one view end-on
    counts[1, [0, 5]] = [3, 1]  # three end-on (the same faces: they count once), one side-on
    as_is, turned = model.footprint_weights(counts, 3)
    p_len = np.array([0.1, 1 - 0.9 * 0.2, 0.0])
    p_wid = np.array([0.9, 1 - 0.1 * 0.8, 0.0])
    for n in (0, 1):  # dense reference: (both, only the length, only the width, neither) seen whole
        pl, pw = np.clip(p_len[n], 0.05, 0.95), np.clip(p_wid[n], 0.05, 0.95)
        np.testing.assert_allclose(np.exp(as_is[:, n, 0]), [pl * pw, pl * (1 - pw), (1 - pl) * pw, (1 - pl) * (1 - pw)])
    # turned, the object's length lies along the visible short side: one view end-on for the
    # visible long side is one side-on for the object's length
    pl, pw = 0.8, 0.2
    np.testing.assert_allclose(np.exp(turned[:, 0, 0]), [pl * pw, pl * (1 - pw), (1 - pl) * pw, (1 - pl) * (1 - pw)])
    # no views: the prior's constant mixture
    np.testing.assert_allclose(np.exp(as_is[:, 2, 0]), model.prior.full_footprint)


def test_a_face_turned_to_the_sensor_is_a_cars_end_not_a_motorcycles_side(model):
    """A real car seen from behind (nuScenes fdc39b23, 19 m): 1.54 m of its rear across the
    ray, 0.74 m of depth, glass above 0.9 m. Lying across the ray, the 1.54 m is likely an extent
    seen whole, a car's width; pointing at the sensor it is likelier a cut-short length."""
    names = model.vocab.names
    car, motorcycle = names.index("car"), names.index("motorcycle")
    rear = ShapeFeatures((1.54, 0.74, 0.88), 0.51, 0.31, 0, 29, 17.9, 0.40, -1.0, 0.008)
    across, along, unknown = (model.score([rear.replace(ray_angles=a)]).posterior[0] for a in ((88.0,), (3.0,), ()))
    assert across[car] > along[car] and across[car] > 2 * unknown[car]
    assert across[motorcycle] < along[motorcycle] and across[motorcycle] < unknown[motorcycle]
    # a car's end seen at 39 m (kf0): 1.69 m of rear across the ray, 0.13 m of depth
    end = ShapeFeatures((1.69, 0.13, 1.78), 0.94, 0.33, 0, 15, 36.8, 0.34, -1.0, 0.012)
    assert model.score([end.replace(ray_angles=(87.5,))]).posterior[0, car] > model.score([end]).posterior[0, car]
