"""Scene-level proposals against data_samples' exact GT, amodal footprints, gap splitting, motion."""

import numpy as np
import pytest

from ovrecon.proposals.cluster import estimate_cluster_velocity, split_at_gaps
from ovrecon.proposals.complete import amodal_footprint
from ovrecon.proposals.config import ClusterConfig


def test_amodal_footprint_grows_away_from_the_sensor():
    # The near (sensor-facing) face of a car 10 m ahead, seen as a 1.9 m x 0.3 m strip.
    xy = np.stack(np.meshgrid(np.linspace(10.0, 10.3, 4), np.linspace(-0.95, 0.95, 20)), -1).reshape(-1, 2)
    center, length, width = amodal_footprint(xy, 0.0, 4.6, 1.9, np.zeros(2))
    assert (length, width) == pytest.approx((4.6, 1.9), abs=1e-9)
    assert center[0] == pytest.approx(10.0 + 2.3, abs=1e-9)  # the near face stays where the LiDAR saw it
    assert center[1] == pytest.approx(0.0, abs=1e-9)
    center, _, _ = amodal_footprint(-xy, 0.0, 4.6, 1.9, np.zeros(2))
    assert center[0] == pytest.approx(-12.3, abs=1e-9)


def test_amodal_footprint_grows_a_full_views_shortfall_about_its_centre():
    # A pedestrian 10 m ahead seen 0.4 m deep and 0.52 m across; its class's full views span
    # 0.8 of its width: 0.65 m about the centre, the rest of the 0.7 m away from the sensor.
    xy = np.stack(np.meshgrid(np.linspace(10.0, 10.4, 5), np.linspace(-0.26, 0.26, 14)), -1).reshape(-1, 2)
    sensor = np.array([0.0, -1.0])
    center, length, width = amodal_footprint(xy, 0.0, 0.7, 0.7, sensor, full_view_ratio=(1.0, 0.8))
    assert (length, width) == pytest.approx((0.7, 0.7), abs=1e-9)
    assert center[0] == pytest.approx(10.2 + 0.15, abs=1e-9)  # depth: all of it grows away from the sensor
    assert center[1] == pytest.approx((0.7 - 0.65) / 2, abs=1e-9)  # across: 0.65 centred, 0.05 away
    center, _, width = amodal_footprint(xy, 0.0, 0.7, 0.55, sensor, full_view_ratio=(1.0, 0.8))
    assert width == pytest.approx(0.55, abs=1e-9) and center[1] == pytest.approx(0.0, abs=1e-9)
    center, _, width = amodal_footprint(xy, 0.0, 0.7, 0.7, sensor)  # without the ratio: all away
    assert center[1] == pytest.approx(0.09, abs=1e-9)


def test_amodal_footprint_splits_the_unseen_rest_by_the_far_share():
    # A bicycle 15 m ahead seen from its side: its returns lie along its wheels' plane (y = 0),
    # 1.7 m long and 0.04 m across. A far share of 0.5 grows the 0.6 m width about that plane,
    # 0.75 puts three quarters of the 0.56 m left on the far side, 1 (the default) all of it.
    xy = np.stack(np.meshgrid(np.linspace(-0.85, 0.85, 18), np.linspace(14.98, 15.02, 3)), -1).reshape(-1, 2)
    sensor = np.zeros(2)
    for share, offset in ((0.5, 0.0), (0.75, 0.56 / 4), (1.0, 0.56 / 2)):
        center, length, width = amodal_footprint(xy, 0.0, 1.7, 0.6, sensor, far_share=(1.0, share))
        assert (length, width) == pytest.approx((1.7, 0.6), abs=1e-9)
        assert center == pytest.approx([0.0, 15.0 + offset], abs=1e-9)
    # the length axis has its own share; seen end-on from behind, 0.3 m of its 1.7 m
    end_on = np.c_[np.linspace(5.0, 5.3, 7), np.zeros(7)]
    center, _, _ = amodal_footprint(end_on, 0.0, 1.7, 0.6, sensor, far_share=(0.5, 0.5))
    assert center == pytest.approx([5.15, 0.0], abs=1e-9)


def test_split_at_gaps_separates_a_row_of_parked_cars():
    rng = np.random.default_rng(0)
    a = rng.uniform([0, 0], [4.5, 1.9], (300, 2))
    b = rng.uniform([5.0, 0], [9.5, 1.9], (300, 2))  # 0.5 m behind the first
    xy = np.vstack([a, b])
    parts = split_at_gaps(np.arange(len(xy)), xy, gap=0.3, min_length=1.0)
    assert sorted(len(p) for p in parts) == [300, 300]
    assert split_at_gaps(np.arange(300), a, gap=0.3, min_length=1.0)[0].tolist() == list(range(300))
    assert len(split_at_gaps(np.arange(len(xy)), xy, gap=0.0, min_length=1.0)) == 1


def test_split_at_gaps_separates_a_cyclist_riding_past_a_parked_car():
    rng = np.random.default_rng(1)
    # An L-shaped car (long side and rear face, as the LiDAR sees it) and, 0.5 m beside its far
    # side, a cyclist smeared along the street: one DBSCAN cluster, longest along x.
    side = np.c_[rng.uniform(0, 4.5, 300), rng.normal(0.0, 0.02, 300)]
    rear = np.c_[rng.normal(0.0, 0.02, 100), rng.uniform(0, 1.9, 100)]
    cyclist = np.c_[rng.uniform(0.5, 3.5, 150), rng.uniform(2.4, 2.9, 150)]
    xy = np.vstack([side, rear, cyclist])
    parts = split_at_gaps(np.arange(len(xy)), xy, gap=0.3, min_length=1.0)
    assert sorted(len(p) for p in parts) == [150, 400]
    # The car alone stays whole: its faces join up across its width.
    car = np.vstack([side, rear])
    assert len(split_at_gaps(np.arange(len(car)), car, gap=0.3, min_length=1.0)) == 1


def test_cluster_velocity_from_sweep_time_lags():
    config = ClusterConfig()
    rng = np.random.default_rng(1)
    lags = np.repeat(np.arange(10) * 0.05, 40)
    body = np.tile(rng.uniform([0, 0, 0.3], [4.5, 1.9, 1.6], (40, 3)), (10, 1))  # the same surface each sweep
    moving = body.copy()
    moving[:, 0] -= 8.0 * lags  # at lag t the car was 8 t metres further back
    np.testing.assert_allclose(estimate_cluster_velocity(moving, lags, config), [8.0, 0.0], atol=0.3)
    np.testing.assert_array_equal(estimate_cluster_velocity(body, lags, config), [0.0, 0.0])
    np.testing.assert_array_equal(estimate_cluster_velocity(body, np.zeros(len(body)), config), [0.0, 0.0])


@pytest.mark.slow
def test_scene_proposals_on_data_samples_recall_vehicles_amodally(data_samples):
    from ovrecon.dataset import open_dataset
    from ovrecon.evaluate import EvalBox, SampleEval, evaluate_samples
    from ovrecon.proposals.complete import propose_scene_boxes

    scene = open_dataset(data_samples).scene("synth-0001")
    result = propose_scene_boxes(scene.samples)
    assert result.tracks > 0 and result.counts["background"] > 0
    samples = [SampleEval(s.token, [EvalBox(a.box, a.detection_class, 1.0, a.visibility, a.num_lidar_pts)
                                    for a in s.annotations],
                          [EvalBox(p.box, None, p.score) for p in result.proposals[s.token]]) for s in scene.samples]
    report = evaluate_samples(samples)
    # measured: 86 % class-agnostic vehicle recall at BEV IoU 0.3 (keyframe clustering: 60 %)
    assert report["boxes"]["vehicle"]["iou>=0.3"]["recall"] > 0.8
    moving = [p for ps in result.proposals.values() for p in ps if p.velocity is not None]
    assert moving and all(p.track_id is not None and p.features for p in moving)


def test_split_at_steps_separates_a_car_in_a_trailers_shadow():
    from ovrecon.proposals.cluster import split_at_steps

    rng = np.random.default_rng(2)
    trailer = rng.uniform([0, 0], [12.0, 2.9], (1200, 2))
    car = rng.uniform([12.1, 0.4], [16.6, 2.3], (400, 2))  # bumper to bumper: no gap
    xy = np.vstack([trailer, car])
    height = np.r_[rng.uniform(1.2, 3.9, 1200), rng.uniform(0.3, 1.6, 400)]
    parts = split_at_steps(np.arange(len(xy)), xy, height, min_step=1.5, min_length=1.5)
    assert sorted(len(p) for p in parts) == [400, 1200]
    # a truck's 0.5 m cab-to-box step stays one object
    truck_h = np.where(xy[:, 0] > 12.0, 2.3, 2.8) + rng.uniform(-0.05, 0.05, len(xy))
    assert len(split_at_steps(np.arange(len(xy)), xy, truck_h, 1.5, 1.5)) == 1


def test_occluded_below_sees_a_pedestrian_behind_a_parked_car():
    from ovrecon.proposals.cluster import occluded_below

    rng = np.random.default_rng(3)
    car = np.c_[rng.uniform(9.0, 9.3, 200), rng.uniform(-1, 1, 200), np.zeros(200)]  # at 9 m, straight ahead
    car_h = rng.uniform(0.3, 1.4, 200)
    assert occluded_below(car, car_h, np.array([12.0, 0.0]), lowest=1.2, half_angle_deg=2.0)
    assert not occluded_below(car, car_h, np.array([0.0, 12.0]), lowest=1.2, half_angle_deg=2.0)  # other azimuth
    assert not occluded_below(car, car_h, np.array([12.0, 0.0]), lowest=0.2, half_angle_deg=2.0)  # nothing lower
    # With the sensor's height: the line over the car's top (1.4 m at 9 m, the LiDAR 1.84 m up)
    # falls to 1.25 m at 12 m, so it hides a pedestrian's legs below 1.2 m...
    assert occluded_below(car, car_h, np.array([12.0, 0.0]), lowest=1.2, half_angle_deg=2.0, sensor_height=1.84)
    # ...and up to two beam steps (0.56 m at 12 m) and 0.1 m above that line (the car's top return
    # may lie a step under its top, the pedestrian's lowest a step over the line)...
    assert occluded_below(car, car_h, np.array([12.0, 0.0]), lowest=1.85, half_angle_deg=2.0, sensor_height=1.84)
    # ...but not what floats from 2.3 m up (a crown over it): the beams over the car crossed
    # 1.25-2.3 m there and found it empty.
    assert not occluded_below(car, car_h, np.array([12.0, 0.0]), lowest=2.3, half_angle_deg=2.0, sensor_height=1.84)
    assert occluded_below(car, car_h, np.array([12.0, 0.0]), lowest=2.3, half_angle_deg=2.0)  # without the sensor's height


def test_suppress_overlaps_keeps_the_better_of_two_completed_halves():
    from ovrecon.geometry import Box3D
    from ovrecon.proposals.complete import suppress_overlaps
    from ovrecon.proposals.model import Proposal

    front = Proposal(Box3D.from_yaw([10, 0, 0.8], [1.9, 4.6, 1.6], 0.0, "ego"), 0.9, num_points=300)
    rear = Proposal(Box3D.from_yaw([11.5, 0, 0.8], [1.9, 4.6, 1.6], 0.0, "ego"), 0.5, num_points=80)
    ped = Proposal(Box3D.from_yaw([10, 0, 0.9], [0.7, 0.7, 1.8], 0.0, "ego"), 0.4, num_points=30)  # inside the car
    other = Proposal(Box3D.from_yaw([10, 5, 0.8], [1.9, 4.6, 1.6], 0.0, "ego"), 0.3, num_points=50)
    kept = suppress_overlaps([rear, ped, other, front], max_iou=0.3, max_cover=0.6)
    assert kept == [front, other]
    assert suppress_overlaps([], 0.3, 0.6) == []


def test_suppress_overlaps_keeps_a_completed_trailer_over_a_fragment_inside_it():
    from ovrecon.geometry import Box3D
    from ovrecon.proposals.complete import suppress_overlaps
    from ovrecon.proposals.model import Proposal

    # The landing gear under a trailer's front, seen apart: few points fill few, so it scores higher.
    gear = Proposal(Box3D.from_yaw([5.0, 0, 0.4], [2.5, 0.5, 0.7], 0.0, "ego"), 0.999, num_points=60)
    trailer = Proposal(Box3D.from_yaw([0.0, 0, 2.0], [2.9, 12.3, 3.9], 0.0, "ego"), 0.95, num_points=20000)
    beside = Proposal(Box3D.from_yaw([0.0, 3.5, 0.8], [1.9, 4.6, 1.6], 0.0, "ego"), 0.99, num_points=900)
    assert suppress_overlaps([gear, trailer, beside], max_iou=0.3, max_cover=0.6) == [beside, trailer]
    # A large box below the label threshold (a pole completed into a doubtful excavator) does not
    # take the place of the pedestrian it covers: it goes, the pedestrian stays.
    ped = Proposal(Box3D.from_yaw([10.0, -8.9, 0.9], [0.6, 0.7, 1.8], 0.0, "ego"), 0.91, num_points=28)
    doubtful = Proposal(Box3D.from_yaw([8.0, -8.6, 1.6], [2.7, 6.4, 3.2], 0.0, "ego"), 0.08, num_points=20)
    assert suppress_overlaps([ped, doubtful], 0.3, 0.6, min_evict_score=0.35) == [ped]
    assert suppress_overlaps([ped, doubtful], 0.3, 0.6) == [doubtful]
    assert suppress_overlaps([gear, trailer, beside], 0.3, 0.6, min_evict_score=0.35) == [beside, trailer]


def test_cluster_speed_is_a_feature_only_where_the_sweeps_span_enough_time():
    from ovrecon.geometry import Box3D
    from ovrecon.proposals.cluster import detect_clusters
    from ovrecon.proposals.shape import SPEED_UNKNOWN
    from tests.proposals.synthetic_lidar import box_surface_points, ground_points

    rng = np.random.default_rng(3)
    car = Box3D.from_yaw([15.0, 4.0, 0.85], [1.9, 4.5, 1.7], 0.0, "ego")
    body = box_surface_points(car, rng)
    lags = np.arange(10) * 0.05
    # Ten sweeps 0.05 s apart of a car driving +x at 8 m/s: at lag t it was 8 t metres back.
    sweeps = [body - [8.0 * t, 0.0, 0.0] for t in lags]
    ground = ground_points(rng)
    cloud = np.concatenate([ground] + sweeps)
    time_lag = np.concatenate([np.zeros(len(ground))] + [np.full(len(body), t) for t in lags])
    config = ClusterConfig()
    (det,) = [d for d in detect_clusters(cloud, config, time_lag) if abs(d.fit.center[0] - 15.0) < 2.0]
    assert det.features.speed == pytest.approx(8.0, abs=0.5)
    # One sweep (the keyframe's): no motion can be found, and standing is not claimed.
    (det,) = [d for d in detect_clusters(np.concatenate([ground, body]), config) if abs(d.fit.center[0] - 15.0) < 2.0]
    assert det.features.speed == SPEED_UNKNOWN


def test_a_cyclist_below_the_vehicle_shift_threshold_is_found_moving():
    config = ClusterConfig()
    rng = np.random.default_rng(2)
    lags = np.repeat(np.arange(10) * 0.05, 30)
    # 3 m/s over 0.45 s: 1.35 m of shift, under the 1.5 m a vehicle needs; smeared, the cyclist
    # is 3 m long, too long for the small-object threshold.
    cyclist = np.tile(rng.uniform([0, 0, 0.2], [1.7, 0.5, 1.8], (30, 3)), (10, 1))
    cyclist[:, 0] -= 3.0 * lags
    np.testing.assert_allclose(estimate_cluster_velocity(cyclist, lags, config), [3.0, 0.0], atol=0.3)
    # The same drift of a 2.8 m tall side face (a truck's, or the viewpoint creeping along a parked
    # one) stays under the vehicle threshold: no motion.
    side = cyclist.copy()
    side[:, 2] *= 2.8 / 1.8
    np.testing.assert_array_equal(estimate_cluster_velocity(side, lags, config), [0.0, 0.0])


def test_a_moving_tracks_box_moves_its_sweeps_with_the_tracks_velocity():
    """A pedestrian walking +x at 1.2 m/s: 0.54 m over ten sweeps, under what one keyframe's sweeps
    call motion. The track (keyframes 0.5 s apart) knows its velocity; its box must not lag."""
    from ovrecon.proposals.cluster import BoxFit2D, Detection
    from ovrecon.proposals.complete import _box_from_points
    from ovrecon.proposals.shape import shape_features

    rng = np.random.default_rng(5)
    lags = np.repeat(np.arange(10) * 0.05, 40)
    body = rng.uniform([11.7, -0.3, 0.1], [12.3, 0.3, 1.7], (len(lags), 3))

    def detection(own_velocity):
        pts = body.copy()
        pts[:, 0] += (own_velocity - 1.2) * lags  # where each sweep saw it, moved by what its sweeps found
        fit = BoxFit2D(np.array([12.0, 0.0]), 0.6, 0.6, 0.0)
        return Detection(pts, pts[:, 2], fit, 0.0, float(pts[:, 2].max()),
                         shape_features(pts, pts[:, 2], fit.center, 0.0), np.array([own_velocity, 0.0]),
                         time_lag=lags)

    sensor = np.zeros(2)
    for own in (0.0, 0.9):  # not found moving in its sweeps, or found too slow
        det = detection(own)
        box = _box_from_points(det, 0.0, 0.7, 0.7, 1.7, sensor, np.array([1.2, 0.0]))
        # Its points back at the keyframe's time span 11.7-12.3 m; the box grows 0.1 m away from the sensor.
        assert box.center[0] == pytest.approx(12.05, abs=0.02) and box.wlh[1] == pytest.approx(0.7, abs=0.02)
    lagging = _box_from_points(detection(0.0), 0.0, 0.7, 0.7, 1.7, sensor)
    assert lagging.center[0] < 11.8 and lagging.wlh[1] > 1.0  # smeared over 0.54 m behind it
    # A standing object that a track took for moving (associated with a passer-by): the track's
    # velocity would smear its aligned sweeps, so they stay as they are.
    standing = detection(1.2)  # its sweeps, moved by 1.2 m/s, are where a standing object's would be
    standing = Detection(body, body[:, 2], standing.fit, 0.0, standing.top, standing.features, np.zeros(2),
                         time_lag=lags)
    box = _box_from_points(standing, 0.0, 0.7, 0.7, 1.7, sensor, np.array([3.5, 0.0]))
    assert box.center[0] == pytest.approx(12.05, abs=0.02) and box.wlh[1] == pytest.approx(0.7, abs=0.02)


def test_a_standing_tracks_detection_drops_a_velocity_its_sweeps_gave_it_falsely():
    # A parked 13.6 m trailer passed at close range: its ends' returns, shadowed by what stands
    # between, drift as the ego drives by, so its sweeps gave it 4 m/s along its length and were
    # moved by it (smeared 1.8 m). Its track stands still (velocity 0): the sweeps go back where
    # they were, which spans less along that motion; a detection that did move keeps its motion.
    from ovrecon.proposals.cluster import BoxFit2D, Detection
    from ovrecon.proposals.complete import _keyframe_xy
    from ovrecon.proposals.shape import shape_features

    rng = np.random.default_rng(6)
    lags = np.repeat(np.arange(10) * 0.05, 200)
    flank = rng.uniform([-6.8, 7.0, 0.3], [6.8, 7.05, 3.8], (len(lags), 3))

    def detection(points, own_velocity):
        fit = BoxFit2D(np.array([0.0, 7.0]), 13.6, 0.05, 0.0)
        return Detection(points, points[:, 2], fit, 0.3, 3.8, shape_features(points, points[:, 2], fit.center, 0.0),
                         np.array([own_velocity, 0.0]), time_lag=lags)

    smeared = flank.copy()
    smeared[:, 0] += 4.0 * lags  # moved to the keyframe's time by the false 4 m/s
    xy = _keyframe_xy(detection(smeared, 4.0), np.zeros(2))
    assert np.ptp(xy[:, 0]) == pytest.approx(13.6, abs=0.05)
    assert np.ptp(_keyframe_xy(detection(smeared, 4.0), None)[:, 0]) > 13.6 + 1.5  # left as it was: smeared
    # a passer-by that a standing track took: its own velocity aligns its sweeps, so they stay
    aligned = detection(flank, 4.0)
    assert np.ptp(_keyframe_xy(aligned, np.zeros(2))[:, 0]) == pytest.approx(13.6, abs=0.05)


def _tree_over(person_xy, rng, person_top=1.8):
    """Points (xyz with z = height) and heights of a pedestrian under a tree's crown, the trunk 1.2 m away."""
    person = np.c_[rng.uniform(-0.25, 0.25, (150, 2)) + person_xy, rng.uniform(0.3, person_top, 150)]
    trunk = np.c_[rng.normal(0.0, 0.05, (150, 2)) + [1.2, 0.0], rng.uniform(0.3, 3.2, 150)]
    r, a = 1.6 * np.sqrt(rng.uniform(0, 1, 600)), rng.uniform(0, 2 * np.pi, 600)
    crown = np.c_[1.2 + r * np.cos(a), r * np.sin(a), rng.uniform(3.2, 4.0, 600)]
    xyz = np.vstack([person, trunk, crown])
    return xyz, xyz[:, 2].copy()


def test_split_overhangs_parts_a_pedestrian_from_the_crown_above():
    from ovrecon.proposals.cluster import split_overhangs

    rng = np.random.default_rng(4)
    xyz, height = _tree_over(np.array([0.0, 0.0]), rng)
    parts, under = split_overhangs(np.arange(len(xyz)), xyz, height, ClusterConfig())
    assert [len(p) for p in parts] == [750, 150] and under == [False, True]
    assert parts[1].tolist() == list(range(150))  # the pedestrian, whole
    # without the split, or when the gap to the crown is under 0.8 m, one cluster as DBSCAN in (x, y) gave it
    assert len(split_overhangs(np.arange(len(xyz)), xyz, height, ClusterConfig(overhang_gap=0.0))[0]) == 1
    xyz, height = _tree_over(np.array([0.0, 0.0]), rng, person_top=2.5)
    assert len(split_overhangs(np.arange(len(xyz)), xyz, height, ClusterConfig(overhang_max_top=2.6))[0]) == 1


def _sign_over(person_xy, rng, n_person=12):
    """A sparsely seen pedestrian beside a sign post at the origin whose arm reaches over them at 3.3 m
    (scene-0103's fdc39b23 holds one: 10 returns, a post 0.8 m away, 19 returns in all)."""
    person = np.c_[rng.uniform(-0.15, 0.15, (n_person, 2)) + person_xy, rng.uniform(0.6, 1.6, n_person)]
    post = np.c_[np.zeros((4, 2)), [1.0, 1.5, 1.9, 2.4]]
    t = np.linspace(0.0, 1.0, 6)[:, None]
    arm = np.c_[t * (np.asarray(person_xy) + [0.1, 0.0]), np.full(6, 3.3)]
    xyz = np.vstack([person, post, arm])
    return xyz, xyz[:, 2].copy()


def test_split_overhangs_parts_a_sparse_pedestrian_from_a_sign_arm_beside_its_post():
    from ovrecon.proposals.cluster import split_overhangs

    rng = np.random.default_rng(6)
    xyz, height = _sign_over(np.array([-0.75, 0.7]), rng)  # 22 returns: fewer than two clusters' minimum
    parts, under = split_overhangs(np.arange(len(xyz)), xyz, height, ClusterConfig())
    assert under == [False, True] and parts[1].tolist() == list(range(12))
    # what stands over the person is judged within eps (0.7 m) of its returns: the post 0.81 m
    # away is beside it, not over it; one 0.5 m away is part of what the person stands at
    xyz, height = _sign_over(np.array([-0.35, 0.35]), rng)
    assert len(split_overhangs(np.arange(len(xyz)), xyz, height, ClusterConfig())[0]) == 1
    # a cluster of no more than min_points returns is left whole
    xyz, height = _sign_over(np.array([-0.75, 0.7]), rng, n_person=0)
    assert len(split_overhangs(np.arange(len(xyz)), xyz, height, ClusterConfig())[0]) == 1


def test_split_overhangs_keeps_a_trailer_over_its_wheels_whole():
    from ovrecon.proposals.cluster import split_overhangs

    rng = np.random.default_rng(5)
    body = rng.uniform([0, 0, 1.2], [12.0, 2.5, 3.9], (1500, 3))
    wheels = rng.uniform([9.0, 0.1, 0.3], [11.0, 2.4, 1.05], (200, 3))  # under the body, 0.15 m below it
    xyz = np.vstack([body, wheels])
    parts, under = split_overhangs(np.arange(len(xyz)), xyz, xyz[:, 2].copy(), ClusterConfig())
    assert len(parts) == 1 and under == [False]


def test_detect_clusters_finds_a_pedestrian_under_a_tree_without_the_crowns_high_points():
    from ovrecon.proposals.cluster import detect_clusters

    rng = np.random.default_rng(6)
    xyz, _ = _tree_over(np.array([0.0, 0.0]), rng)
    xyz[:, :2] += [8.0, 5.0]
    ground = np.c_[rng.uniform(-20, 20, (4000, 2)), rng.normal(0.0, 0.01, 4000)]
    high = np.c_[rng.normal([9.2, 5.0], 0.6, (50, 2)), rng.uniform(4.7, 6.0, 50)]  # the crown's top, over both
    dets = detect_clusters(np.vstack([ground, xyz, high]), ClusterConfig(nsweeps=1))
    person = [d for d in dets if d.features.visible_lwh[2] < 2.0]
    assert len(person) == 1 and len(person[0].points) == 150 and person[0].features.high_points == 0
    tree = [d for d in dets if d.features.visible_lwh[2] > 3.0]
    assert len(tree) == 1 and tree[0].features.high_points > 0


def test_a_cars_bumper_joins_the_windshield_past_the_hood_the_rings_skip():
    from ovrecon.proposals.cluster import detect_clusters

    rng = np.random.default_rng(7)
    ground = np.c_[rng.uniform(-30, 30, (6000, 2)), rng.normal(0.0, 0.01, 6000)]
    # A car 20 m ahead facing the ego: its bumper (0.4-0.7 m), then 1.3 m of hood with no return,
    # then the windshield and roof (1.0-1.5 m) up to its far end.
    bumper = np.c_[rng.uniform(20.0, 20.2, 120), rng.uniform(-0.9, 0.9, 120), rng.uniform(0.4, 0.7, 120)]
    body = np.c_[rng.uniform(21.5, 24.6, 300), rng.uniform(-0.9, 0.9, 300), rng.uniform(1.0, 1.5, 300)]
    sensor = np.array([0.0, 0.0, 1.8])
    car = np.vstack([ground, bumper, body])
    dets = detect_clusters(car, ClusterConfig(nsweeps=1), sensor_xyz=sensor)
    assert [len(d.points) for d in dets] == [420]
    assert dets[0].fit.length == pytest.approx(4.6, abs=0.1)
    assert len(detect_clusters(car, ClusterConfig(nsweeps=1, hood_gap=0.0), sensor_xyz=sensor)) == 2
    # A car queued 1 m behind another, seen from behind: the first's rear face reaches its roof
    # (no bumper), the second shows its roof above the first's shadow: two cars.
    rear = np.c_[rng.uniform(20.0, 20.3, 200), rng.uniform(-0.9, 0.9, 200), rng.uniform(0.4, 1.5, 200)]
    roof = np.c_[rng.uniform(25.9, 26.5, 150), rng.uniform(-0.8, 0.8, 150), rng.uniform(1.3, 1.5, 150)]
    queue = np.vstack([ground, rear, roof])
    assert len(detect_clusters(queue, ClusterConfig(nsweeps=1), sensor_xyz=sensor)) == 2
    # A pedestrian 1 m in front of a bus is taller than a bumper: two objects.
    person = np.c_[rng.uniform(20.0, 20.3, 100), rng.uniform(-0.2, 0.2, 100), rng.uniform(0.3, 1.8, 100)]
    bus = np.c_[rng.uniform(21.3, 21.5, 500), rng.uniform(-1.2, 1.2, 500), rng.uniform(0.3, 3.2, 500)]
    assert len(detect_clusters(np.vstack([ground, person, bus]), ClusterConfig(nsweeps=1), sensor_xyz=sensor)) == 2


def test_a_passing_cars_velocity_comes_from_its_ends_where_its_centroid_wanders():
    config = ClusterConfig()
    rng = np.random.default_rng(4)
    lags = np.arange(10) * 0.05
    side = rng.uniform([0, 0, 0.3], [4.5, 0.05, 1.5], (200, 3))
    sweeps = []
    for k, t in enumerate(lags):
        # Each sweep sees the side and, densely, the front face, then the rear one, then the front
        # again (other objects hiding them in turn): the centroid swings, the ends move 10 m/s.
        face = rng.uniform([4.4, 0, 0.3], [4.5, 1.9, 1.5], (300, 3)) if k not in (3, 4, 5, 6) else \
            rng.uniform([0.0, 0, 0.3], [0.1, 1.9, 1.5], (300, 3))
        sweeps.append(np.vstack([side, face]) - [10.0 * t, 0.0, 0.0])
    points = np.vstack(sweeps)
    time_lag = np.repeat(lags, [len(s) for s in sweeps])
    np.testing.assert_allclose(estimate_cluster_velocity(points, time_lag, config), [10.0, 0.0], atol=0.3)
    assert not estimate_cluster_velocity(points, time_lag, config.replace(motion_edge_agreement=0.0)).any()
    # A wall's far end comes into view as the ego drives along it while its near end stands: its
    # ends disagree (its centroid's drift is what the centroid fit weighs).
    wall = np.vstack([rng.uniform([0, 0, 0], [12.0 + 8.0 * (0.45 - t), 0.1, 2.0], (300, 3)) for t in lags])
    wall_lag = np.repeat(lags, 300)
    assert not estimate_cluster_velocity(wall, wall_lag, config, centroids_too=False).any()
    np.testing.assert_allclose(estimate_cluster_velocity(points, time_lag, config, centroids_too=False), [10.0, 0.0],
                               atol=0.3)


def test_a_car_passing_a_parked_truck_is_moved_to_the_keyframe_apart_from_it():
    from ovrecon.geometry import Box3D
    from ovrecon.proposals.cluster import detect_clusters
    from tests.proposals.synthetic_lidar import box_surface_points, ground_points

    rng = np.random.default_rng(5)
    car = Box3D.from_yaw([14.0, 6.0, 0.85], [1.9, 4.5, 1.7], 0.0, "ego")
    truck = Box3D.from_yaw([14.0, 8.8, 1.5], [2.5, 9.0, 3.0], 0.0, "ego")  # 0.6 m beyond the car's far side
    body = box_surface_points(car, rng, visible_from=np.array([8.0, 0.0]))
    parked = box_surface_points(truck, rng, spacing=0.05, visible_from=np.array([8.0, 0.0]))
    lags = np.arange(10) * 0.05
    ground = ground_points(rng)
    # The car drives +x at 10 m/s; DBSCAN joins its 4.5 m smear to the truck, whose points
    # outnumber it so far that the whole cluster's centroid barely moves.
    sweeps = [np.vstack([body - [10.0 * t, 0.0, 0.0], parked]) for t in lags]
    cloud = np.concatenate([ground] + sweeps)
    time_lag = np.concatenate([np.zeros(len(ground))] + [np.full(len(s), t) for s, t in zip(sweeps, lags)])
    dets = detect_clusters(cloud, config := ClusterConfig(), time_lag)
    (moving,) = [d for d in dets if abs(d.fit.center[1] - 6.0) < 1.0]
    assert moving.features.speed == pytest.approx(10.0, abs=0.5)
    assert moving.features.visible_lwh[0] == pytest.approx(4.5, abs=0.3)  # not smeared to 9 m
    (standing,) = [d for d in dets if abs(d.fit.center[1] - 8.8) < 1.5]
    assert standing.features.speed == 0.0
    config = config.replace(motion_edge_agreement=0.0)
    (smeared,) = [d for d in detect_clusters(cloud, config, time_lag) if abs(d.fit.center[1] - 6.0) < 1.0]
    assert smeared.features.visible_lwh[0] > 8.0


def test_grouped_percentiles_match_numpy_per_group():
    from ovrecon.proposals.cluster import grouped_percentiles

    rng = np.random.default_rng(6)
    values, group = rng.normal(size=500), rng.integers(0, 9, 500)
    group[0] = 9  # a group of one value
    groups = np.unique(group)
    want = np.array([np.percentile(values[group == k], [2, 50, 98]) for k in groups])
    np.testing.assert_allclose(grouped_percentiles(values, group, groups, [2, 50, 98]), want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("field, value, message", [
    ("overhang_gap", -1.0, r"^ClusterConfig: overhang_gap must be >= 0 and overhang_max_top, "
                           r"overhang_max_extent > 0, got -1.0, 2.3 and 2.5$"),
    ("hood_gap", -1.0, r"^ClusterConfig: hood_gap, hood_max_top, hood_max_depth, hood_min_width, "
                       r"hood_rise, hood_max_body_top, hood_max_length must be >= 0, got -1.0, 1.2, 1.0, 1.0, 0.2, "
                       r"2.2, 6.0$"),
    ("motion_edge_agreement", -0.1, r"^ClusterConfig: motion_edge_agreement must be >= 0 and motion_edge_residual, "
                                    r"motion_edge_max_length > 0, got -0.1, 0.2 and 20.0$"),
])
def test_cluster_config_rejects_bad_split_and_motion_parameters(field, value, message):
    from ovrecon.errors import ConfigError

    with pytest.raises(ConfigError, match=message):
        ClusterConfig(**{field: value})


def test_a_small_tracks_hits_of_another_height_do_not_size_it():
    """A standing pedestrian seen in five keyframes; in two of them DBSCAN joined a pole beside it
    (footprint hardly larger, 3.6 m tall). The pole's height must not become the track's."""
    from types import SimpleNamespace

    from ovrecon.geometry import RigidTransform
    from ovrecon.proposals.cluster import BoxFit2D, Detection
    from ovrecon.proposals.complete import _summarise_track
    from ovrecon.proposals.shape import shape_features
    from ovrecon.proposals.track import Track, TrackConfig

    rng = np.random.default_rng(3)

    def detection(top, n=80):
        pts = rng.uniform([11.75, -0.22, 0.1], [12.3, 0.22, top], (n, 3))
        pts[:, 2] = np.maximum(pts[:, 2], 0.1)
        pts[0, 2] = top
        fit = BoxFit2D(np.array([12.0, 0.0]), 0.55, 0.45, 0.0)
        return Detection(pts, pts[:, 2], fit, 0.0, top, shape_features(pts, pts[:, 2], fit.center, 0.0), np.zeros(2))

    heights = [1.8, 3.6, 1.75, 3.6, 1.8]
    detections = [[detection(h)] for h in heights]
    samples = [SimpleNamespace(T_global_ego=RigidTransform.from_rt(np.eye(3), np.zeros(3), "global", "ego"),
                               T_ego_lidar=RigidTransform.from_rt(np.eye(3), np.zeros(3), "ego", "lidar"))] * 5
    times = [0.5 * k for k in range(5)]
    track = Track(0, hits=[(k, 0) for k in range(5)], centers=[np.array([12.0, 0.0])] * 5, times=times)
    summary = _summarise_track(track, samples, detections, TrackConfig())
    assert summary.features.visible_lwh[2] < 2.0  # the pedestrian's own (3.5 with the pole)
    assert summary.placeable == frozenset({0, 2, 4})
    # A large track (a trailer seen whole, then over a parked car) keeps its views of every height.
    big = [[Detection(d.points * [1, 12, 1], d.height, BoxFit2D(np.array([12.0, 0.0]), 0.55, 5.4, 0.0), 0.0, d.top,
                      d.features, np.zeros(2))] for (d,) in detections]
    assert _summarise_track(track, samples, big, TrackConfig()).placeable == frozenset(range(5))


def test_length_axis_is_known_only_for_a_side_no_vehicle_is_that_wide():
    import math
    from types import SimpleNamespace

    from ovrecon.proposals.cluster import BoxFit2D
    from ovrecon.proposals.complete import _length_axis
    from ovrecon.proposals.track import TrackConfig

    def det(length, width, yaw=0.3):
        return SimpleNamespace(fit=BoxFit2D(np.zeros(2), length, width, yaw))

    config = TrackConfig()
    # A car's side smeared over its sweeps (5.9 x 2.0 m): its length, turned into the global frame.
    assert _length_axis(det(5.9, 1.99), 0.5, config) == pytest.approx(0.8)
    assert math.isnan(_length_axis(det(1.9, 1.8), 0.5, config))  # a car seen end-on: its width
    assert math.isnan(_length_axis(det(3.3, 2.5), 0.5, config))  # an L of two partial sides
    assert _length_axis(det(3.3, 2.1), 0.0, config) == pytest.approx(0.3)


def test_a_tracks_views_merged_with_a_neighbour_side_by_side_do_not_size_it():
    """A car standing nose-in in a car-park row (4.4 m along y, 2.0 m across), seen in eight
    keyframes; in three of them DBSCAN joined the next car of the row, 0.5 m beside it. Those
    views hold the most points and are 4.5 m across the row: under twice the typical width plus a
    metre, so the size rule alone keeps them, and the car became a 4.5 x 4.4 m square."""
    from types import SimpleNamespace

    from ovrecon.geometry import RigidTransform
    from ovrecon.proposals.cluster import BoxFit2D, Detection
    from ovrecon.proposals.complete import _summarise_track
    from ovrecon.proposals.shape import shape_features
    from ovrecon.proposals.track import Track, TrackConfig

    rng = np.random.default_rng(9)

    def detection(x1, n, yaw):
        pts = rng.uniform([7.5, -19.0, 0.3], [x1, -14.6, 1.6], (n, 3))
        c = pts[:, :2].mean(0)
        fit = BoxFit2D(c, 4.4, x1 - 7.5, yaw) if yaw else BoxFit2D(c, x1 - 7.5, 4.4, 0.0)
        return Detection(pts, pts[:, 2], fit, 0.0, 1.6, shape_features(pts, pts[:, 2], c, yaw), np.zeros(2))

    merged = {2, 3, 4}
    detections = [[detection(12.0, 900, 0.0) if k in merged else detection(9.5, 500, np.pi / 2)] for k in range(8)]
    samples = [SimpleNamespace(T_global_ego=RigidTransform.from_rt(np.eye(3), np.zeros(3), "global", "ego"),
                               T_ego_lidar=RigidTransform.from_rt(np.eye(3), [0.9, 0.0, 1.8], "ego", "lidar"))] * 8
    track = Track(0, hits=[(k, 0) for k in range(8)], centers=[np.array([8.5, -16.8])] * 8,
                  times=[0.5 * k for k in range(8)])
    summary = _summarise_track(track, samples, detections, TrackConfig())
    length, width, _ = summary.features.visible_lwh
    assert (length, width) == pytest.approx((4.4, 2.0), abs=0.1)
    assert summary.placeable == frozenset({0, 1, 5, 6, 7})
    # the kept views' ray angles, from the LiDAR 0.9 m ahead of the ego origin, of the track's
    # visible long side (along y): the rays to the car run 25 degrees off its length
    assert len(summary.features.ray_angles) == 5
    expected = np.degrees(np.arctan2(8.5 - 0.9, 16.8))
    assert summary.features.ray_angles == pytest.approx((expected,) * 5, abs=2.0)
    # an object passed from its end to its side grows along its length: every view stays
    growing = [[detection(7.5 + 2.5 + 1.6 * k, 500, 0.0)] for k in range(8)]
    assert _summarise_track(track, samples, growing, TrackConfig()).placeable == frozenset(range(8))
