"""Free-space evidence: ray counts through box cores against a dense reference, and completion that grows
a box towards the sensor where the rays say the space behind the visible part is free."""

import math
from collections import Counter

import numpy as np
import pytest

from ovrecon.proposals.cluster import BoxFit2D, Detection
from ovrecon.proposals.complete import CompletionConfig, _box_from_points
from ovrecon.proposals.freespace import CORE_BAND, CORE_FRACTION, MIN_DEPTH, RayCaster
from ovrecon.proposals.shape import shape_features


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
    depth = inside.sum(axis=1) / (steps - 1) * np.linalg.norm(points - origin[None], axis=1)
    passes = reach & (depth >= MIN_DEPTH)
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
    caster = RayCaster(wall, origin)
    passes, reach = caster.count((20.0, 0.0), 0.0, (10.0, 2.5, 3.0), 0.0)
    assert reach > 200 and passes >= reach - 2  # two rays only clip a corner of the core
    assert RayCaster(face, origin).count((20.0, 0.0), 0.0, (10.0, 2.5, 3.0), 0.0) == (0, 0)
    ys, zs = np.meshgrid(np.linspace(-0.5, 0.5, 11), np.linspace(1.2, 2.4, 7))
    inside = np.column_stack([np.full(ys.size, 17.1), ys.ravel(), zs.ravel()])  # a surface 0.1 m into the core
    passes, reach = RayCaster(inside, origin).count((20.0, 0.0), 0.0, (10.0, 2.5, 3.0), 0.0)
    assert passes == 0 and reach > 0
    inside[:, 0] = 20.0  # a surface 3 m into it: the rays crossed 3 m of free core
    passes, reach = RayCaster(inside, origin).count((20.0, 0.0), 0.0, (10.0, 2.5, 3.0), 0.0)
    assert passes == reach > 0


def test_a_box_behind_the_sensor_across_the_azimuth_wrap_is_counted():
    origin = np.zeros(3)
    ys, zs = np.meshgrid(np.linspace(-1.0, 1.0, 21), np.linspace(0.5, 2.5, 9))
    wall = np.column_stack([np.full(ys.size, -30.0), ys.ravel(), zs.ravel()])  # azimuths near +-pi
    passes, reach = RayCaster(wall, origin).count((-20.0, 0.0), 0.0, (6.0, 2.0, 3.0), 0.0)
    assert reach == passes and reach > 50
    assert RayCaster(wall, origin).count((-0.5, 0.0), 0.0, (6.0, 2.0, 3.0), 0.0) == (0, 0)  # sensor inside


def _seen_part(x0, x1, top, rng):
    """Returns of the two sides of a car's part (x0..x1 m ahead, 1.9 m wide, up to `top` m) as a `Detection`."""
    pts = np.column_stack([rng.uniform(x0, x1, 400), np.repeat([-0.95, 0.95], 200), rng.uniform(0.2, top, 400)])
    pts[0, 0], pts[1, 0] = x0, x1  # its extents exactly
    fit = BoxFit2D(np.array([(x0 + x1) / 2, 0.0]), x1 - x0, 1.9, 0.0)
    return Detection(pts, pts[:, 2], fit, 0.0, top, shape_features(pts, pts[:, 2], fit.center, 0.0), np.zeros(2))


def test_completion_grows_towards_the_sensor_where_the_rays_cross_the_space_behind():
    """A car 10-12 m ahead of which the LiDAR saw 2 m of its sides up to 1.2 m (its front hidden by
    something lower in between), with the road 36-44 m ahead in view over it: the rays to the road descend through where the rest of a car growing away
    from the sensor would stand (12-14.6 m, at 1.2-1.3 m), and pass above where it stands if it
    grows towards the sensor (7.4-12 m)."""
    rng = np.random.default_rng(2)
    det = _seen_part(10.0, 12.0, 1.2, rng)
    sensor = np.zeros(2)
    xs, ys = np.meshgrid(np.linspace(36.0, 44.0, 9), np.linspace(-0.5, 0.5, 11))
    road = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)])
    origin = np.array([0.0, 0.0, 1.84])
    caster = RayCaster(np.vstack([det.points, road]), origin)
    away = _box_from_points(det, 0.0, 4.6, 1.9, 1.5, sensor)
    assert away.center[0] == pytest.approx(12.3, abs=1e-6)  # 10-14.6 m: grown away from the sensor
    passes, reach = caster.count(away.center[:2], 0.0, (4.6, 1.9, 1.5), 0.0)
    assert reach == len(road) and passes >= 0.8 * reach  # the farthest rays only graze its top
    checked = _box_from_points(det, 0.0, 4.6, 1.9, 1.5, sensor, caster=caster, completion=CompletionConfig())
    assert checked.center[0] == pytest.approx(9.7, abs=1e-6)  # 7.4-12 m
    assert checked.center[1] == pytest.approx(0.0, abs=1e-6) and checked.wlh == pytest.approx(away.wlh)
    assert caster.count(checked.center[:2], 0.0, (4.6, 1.9, 1.5), 0.0)[0] == 0
    off = _box_from_points(det, 0.0, 4.6, 1.9, 1.5, sensor, caster=caster,
                           completion=CompletionConfig(free_space_min_passes=0))
    assert off.center[0] == pytest.approx(12.3, abs=1e-6)
    # Nothing seen past it: the near-face rule stands.
    blind = RayCaster(det.points, origin)
    assert _box_from_points(det, 0.0, 4.6, 1.9, 1.5, sensor, caster=blind,
                            completion=CompletionConfig()).center[0] == pytest.approx(12.3, abs=1e-6)


def test_a_face_seen_end_on_turns_where_the_rays_run_through_its_first_orientation():
    """A car 15 m ahead shows only its rear face (1.8 m across, one ring at 0.7 m): as a cut side
    (length 4.6 m along y) its box reaches 2.3 m to either side, where the LiDAR sees the road
    12-25 m ahead past the face; turned (length along x, away from the sensor) the same rays pass
    beside it, and the road behind the face, in its shadow, returns nothing."""
    from ovrecon.proposals.complete import _standing_box

    rng = np.random.default_rng(3)
    face = np.column_stack([rng.uniform(15.0, 15.08, 60), np.linspace(-0.9, 0.9, 60), rng.uniform(0.3, 1.0, 60)])
    fit = BoxFit2D(np.array([15.04, 0.0]), 1.8, 0.08, math.pi / 2)
    det = Detection(face, face[:, 2], fit, 0.0, 1.0, shape_features(face, face[:, 2], fit.center, math.pi / 2),
                    np.zeros(2))
    xs, ys = np.meshgrid(np.linspace(18.0, 25.0, 8), np.r_[np.linspace(-3.0, -1.6, 6), np.linspace(1.6, 3.0, 6)])
    road = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)])
    caster = RayCaster(np.vstack([face, road]), np.array([0.0, 0.0, 1.84]))
    args = (np.zeros(2), (1.0, 1.0), caster, CompletionConfig(), (1.0, 1.0))
    box, turned = _standing_box(det, math.pi / 2, (4.6, 1.9, 1.5), *args, turned=(math.pi / 2, 4.6, 1.9, 1.5))
    assert turned and abs(math.cos(box.yaw)) == pytest.approx(1.0, abs=1e-6)  # its length along x now
    assert box.center[0] == pytest.approx(15.0 + 4.6 / 2, abs=0.05)  # grown away from the sensor
    # Without the turned hypothesis (a moving track, a see-through class) the first box stands.
    kept, turned = _standing_box(det, math.pi / 2, (4.6, 1.9, 1.5), *args)
    assert not turned and abs(math.sin(kept.yaw)) == pytest.approx(1.0, abs=1e-6)
    # Nothing seen past the face: no ray says which, and the first orientation stands.
    blind = (np.zeros(2), (1.0, 1.0), RayCaster(face, np.array([0.0, 0.0, 1.84])), CompletionConfig(), (1.0, 1.0))
    assert not _standing_box(det, math.pi / 2, (4.6, 1.9, 1.5), *blind, turned=(math.pi / 2, 4.6, 1.9, 1.5))[1]


def test_the_turned_orientation_is_tried_only_for_rigid_classes_it_fits():
    from ovrecon.proposals.complete import _TrackSummary, _turned_hypothesis
    from ovrecon.proposals.shape import ShapeFeatures, ShapeModel
    from ovrecon.vocab import Vocabulary

    model = ShapeModel(Vocabulary.load())

    def summary(l, w, axis_known=False):
        f = ShapeFeatures((l, w, 1.0), 0.3, 0.1, 0, 40, 15.0)
        return _TrackSummary(f, 0.0, axis_known, axis_known, np.zeros(2), (0, 0))

    car, bicycle = model.names.index("car"), model.names.index("bicycle")
    offset, length, width, height = _turned_hypothesis(model, summary(1.6, 1.1), car, swapped=False)
    assert offset == pytest.approx(math.pi / 2) and length > 4.0 and 1.6 <= width < 2.5  # the face is its width
    assert _turned_hypothesis(model, summary(4.5, 1.2), car, swapped=False) is None  # no car is 4.5 m wide
    assert _turned_hypothesis(model, summary(1.6, 1.1, axis_known=True), car, swapped=False) is None  # moving
    assert _turned_hypothesis(model, summary(1.6, 0.5), bicycle, swapped=False) is None  # rays pass through wheels


def test_a_standing_tracks_box_extends_to_keyframes_that_hold_its_returns():
    # A car parked at (12, 5) while the ego drives +x at 4 m/s (keyframes 0.5 s apart). Its track
    # holds keyframes 1-2; in keyframe 0 its returns are part of one cluster with a kiosk 0.5 m
    # behind it (so no detection of its own), in keyframe 3 another object has taken its place
    # but the rays run through it, and in keyframe 4 the place is empty.
    from types import SimpleNamespace

    from ovrecon.geometry import Box3D, RigidTransform
    from ovrecon.proposals.complete import _extend_track, _returns_inside
    from ovrecon.proposals.shape import shape_features

    rng = np.random.default_rng(3)
    ego_x = [0.0, 2.0, 4.0, 6.0, 8.0]
    samples = [SimpleNamespace(T_global_ego=RigidTransform.from_rt(np.eye(3), np.array([x, 0.0, 0.0]), "global", "ego"))
               for x in ego_x]
    # the car's near side (y = 4.05) and rear: ground truth in the global frame
    side = np.c_[rng.uniform(9.7, 14.3, 150), np.full(150, 4.05), rng.uniform(0.3, 1.5, 150)]

    def detection(points_ego):
        c = points_ego[:, :2].mean(0)
        fit = BoxFit2D(c, float(np.ptp(points_ego[:, 0])), float(max(np.ptp(points_ego[:, 1]), 0.05)), 0.0)
        return Detection(points_ego, points_ego[:, 2], fit, 0.0, float(points_ego[:, 2].max()),
                         shape_features(points_ego, points_ego[:, 2], c, 0.0), np.zeros(2))

    kiosk = np.c_[rng.uniform(11.0, 13.0, 80), rng.uniform(6.5, 8.0, 80), rng.uniform(1.9, 2.5, 80)]  # seen over the car
    detections = [[detection(np.vstack([side, kiosk]) - [ego_x[0], 0, 0])],  # merged
                  [detection(side - [ego_x[1], 0, 0])], [detection(side - [ego_x[2], 0, 0])],
                  [detection(np.c_[rng.uniform(9.7, 14.3, 30), np.full(30, 4.05), rng.uniform(0.3, 0.6, 30)]
                             - [ego_x[3], 0, 0])],  # a low wall where the car stood: rays pass above it
                  []]
    box_global = Box3D.from_yaw([12.0, 5.0, 0.85], [1.9, 4.6, 1.7], 0.0, "global")
    box0 = box_global.transform(samples[0].T_global_ego.inverse())
    assert _returns_inside(detections[0], box0) == 150  # the car's, not the kiosk's
    # keyframe 3's rays: the wall's returns, and returns 3 m past the car's place, their rays through its core
    origin = np.array([0.0, 0.0, 1.8])
    past = np.c_[rng.uniform(9.0, 13.0, 400), np.full(400, 9.0), rng.uniform(0.6, 1.1, 400)]
    clouds = [np.vstack([d.points for d in dets]) if dets else np.zeros((0, 3)) for dets in detections]
    clouds[3] = np.vstack([clouds[3], past])
    casters = [RayCaster(c, origin) for c in clouds]
    counts = Counter()
    beyond = {k: box_global for k in (0, 3, 4)}  # the keyframes before and after the track's hits
    out = _extend_track(beyond, samples, detections, casters, CompletionConfig(), 0.3, counts)
    assert [(k, n) for k, _, n, _ in out] == [(0, 150)]
    assert out[0][1].center == pytest.approx([12.0, 5.0, 0.85], abs=1e-9)  # keyframe 0's ego is the global frame
    assert counts["extended_track"] == 1
    # without the rays, keyframe 3's wall supports the box (30 returns); with a higher bar it does not
    no_rays = _extend_track(beyond, samples, detections, None, CompletionConfig(), 0.3, None)
    assert [k for k, *_ in no_rays] == [0, 3]
    strict = _extend_track(beyond, samples, detections, None, CompletionConfig(extend_min_returns=40),
                              0.3, None)
    assert [k for k, *_ in strict] == [0]
    # through `_track_boxes`: a track with detections in two keyframes is not confirmed (the
    # default `extend_min_hits` 3) and stays in them; allowed two, it extends
    from ovrecon.proposals.complete import _track_boxes, _TrackSummary
    from ovrecon.proposals.track import Track

    for s in samples:
        s.T_ego_lidar = RigidTransform.identity("ego")
    track = Track(0, hits=[(1, 0), (2, 0)])
    summary = _TrackSummary(detections[1][0].features, 0.0, False, False, np.zeros(2), (1, 0), frozenset({1, 2}))
    placed = _track_boxes(track, summary, samples, detections, 4.6, 1.9, 1.7, CompletionConfig())
    assert sorted(k for k, *_ in placed) == [1, 2]
    placed = _track_boxes(track, summary, samples, detections, 4.6, 1.9, 1.7, CompletionConfig(extend_min_hits=2))
    assert sorted(k for k, *_ in placed) == [0, 1, 2, 3]


def test_a_moving_tracks_box_extends_at_constant_velocity_to_keyframes_that_hold_its_returns():
    # A bus driving +x at 5 m/s past a standing ego, keyframes 0.5 s apart; its track holds
    # keyframes 1-3. In keyframe 0 it is one cluster with the truck it follows 0.5 m ahead; in
    # keyframe 4 it has left the place constant velocity puts it (it turned off): no returns.
    from types import SimpleNamespace

    from ovrecon.geometry import RigidTransform
    from ovrecon.proposals.complete import _track_boxes, _TrackSummary
    from ovrecon.proposals.track import Track

    rng = np.random.default_rng(4)
    ego = RigidTransform.identity("ego")
    samples = [SimpleNamespace(T_global_ego=RigidTransform.from_rt(np.eye(3), np.zeros(3), "global", "ego"),
                               T_ego_lidar=ego, timestamp=int(k * 500_000)) for k in range(5)]

    def side(x_rear, length, n):  # the near side (y = 6) of a vehicle whose rear is at x_rear
        return np.c_[rng.uniform(x_rear, x_rear + length, n), np.full(n, 6.0), rng.uniform(0.5, 3.0, n)]

    def detection(points):
        c = points[:, :2].mean(0)
        fit = BoxFit2D(c, float(np.ptp(points[:, 0])), 0.05, 0.0)
        return Detection(points, points[:, 2], fit, 0.0, float(points[:, 2].max()),
                         shape_features(points, points[:, 2], c, 0.0), np.array([5.0, 0.0]))

    bus_rear = {k: 2.5 * k for k in range(5)}
    detections = [[detection(np.vstack([side(0.0, 12.0, 300), side(12.5, 7.0, 200)]))],
                  *[[detection(side(bus_rear[k], 12.0, 300))] for k in (1, 2, 3)],
                  [detection(side(40.0, 7.0, 200))]]  # keyframe 4: only a truck far ahead
    track = Track(0, hits=[(1, 0), (2, 0), (3, 0)])
    summary = _TrackSummary(detections[2][0].features, 0.0, True, True, np.array([5.0, 0.0]), (2, 0),
                            frozenset({1, 2, 3}))
    placed = {k: box for k, box, *_ in _track_boxes(track, summary, samples, detections, 12.0, 2.5, 3.0,
                                                     CompletionConfig())}
    assert sorted(placed) == [0, 1, 2, 3]
    assert placed[0].center[0] == pytest.approx(placed[1].center[0] - 2.5, abs=1e-6)
    assert placed[0].center[0] - placed[0].wlh[1] / 2 == pytest.approx(0.0, abs=0.05)  # the bus's rear
    disabled = _track_boxes(track, summary, samples, detections, 12.0, 2.5, 3.0, CompletionConfig(extend_min_returns=0))
    assert sorted(k for k, *_ in disabled) == [1, 2, 3]
