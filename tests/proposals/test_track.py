"""The scene tracker: constant-velocity Kalman filter, Hungarian association, birth and death."""

import numpy as np
import pytest

from ovrecon.errors import ConfigError
from ovrecon.proposals.track import TrackConfig, TrackInput, track_detections


def _det(x, y, vx=0.0, vy=0.0, area=8.0):
    return TrackInput(np.array([x, y], float), np.array([vx, vy], float), area)


def test_two_objects_crossing_keep_their_ids_and_velocities():
    times = [0.5 * k for k in range(8)]
    # A moves +x at 6 m/s (3 m per keyframe: within a new track's gate), B is parked 3 m beside its path.
    frames = [[_det(-12 + 6 * t, 0.0), _det(0.0, 3.0)] for t in times]
    tracks = track_detections(frames, times)
    assert len(tracks) == 2
    moving = [tr for tr in tracks if tr.is_moving(TrackConfig())]
    assert len(moving) == 1
    np.testing.assert_allclose(moving[0].mean_velocity(), [6.0, 0.0], atol=0.3)
    assert [k for k, i in moving[0].hits] == list(range(8))
    assert all(i == 0 for _, i in moving[0].hits)


def test_sweep_velocity_lets_a_fast_object_be_followed_from_its_second_keyframe():
    times = [0.0, 0.5, 1.0]
    frames = [[_det(0.0, 0.0, 12.0, 0.0)], [_det(6.0, 0.0, 12.0, 0.0)], [_det(12.0, 0.0, 12.0, 0.0)]]
    tracks = track_detections(frames, times)
    assert len(tracks) == 1 and len(tracks[0].hits) == 3
    # Without the sweep velocity a new track's gate (4 m) cannot reach 6 m away.
    frames_no_v = [[_det(0.0, 0.0)], [_det(6.0, 0.0)], [_det(12.0, 0.0)]]
    assert len(track_detections(frames_no_v, times)) == 3


def test_a_track_survives_max_misses_gaps_and_then_ends():
    times = [0.5 * k for k in range(7)]
    frames = [[_det(0, 0)], [], [], [_det(0, 0)], [], [], []]
    tracks = track_detections(frames, times, TrackConfig(max_misses=2))
    assert len(tracks) == 1 and [k for k, _ in tracks[0].hits] == [0, 3]
    frames = [[_det(0, 0)], [], [], [], [_det(0, 0)]]
    assert len(track_detections(frames, times[:5], TrackConfig(max_misses=2))) == 2


def test_size_term_keeps_a_pedestrian_off_a_car_track():
    times = [0.0, 0.5]
    frames = [[_det(0, 0, area=9.0)], [_det(0.3, 0, area=0.4), _det(1.0, 0, area=9.0)]]
    tracks = track_detections(frames, times)
    car = [tr for tr in tracks if tr.hits[0][0] == 0][0]
    assert car.hits == [(0, 0), (1, 1)]


def test_empty_scene_and_bad_input():
    assert track_detections([], []) == []
    assert track_detections([[], []], [0.0, 0.5]) == []
    with pytest.raises(ConfigError, match="2 frames but 1 times"):
        track_detections([[], []], [0.0])
    with pytest.raises(ConfigError, match="keyframe times must increase"):
        track_detections([[], []], [1.0, 0.5])
    with pytest.raises(ConfigError, match="TrackConfig.gate: must be > 0"):
        TrackConfig(gate=0)


def test_a_slow_pedestrian_moves_where_a_car_of_the_same_drift_stands():
    from types import SimpleNamespace

    from ovrecon.geometry import RigidTransform
    from ovrecon.proposals.complete import _is_moving
    from ovrecon.proposals.shape import ShapeFeatures
    from ovrecon.proposals.track import Track

    def det(length):
        pts = np.array([[0.0, 0.0], [length, 0.0], [length, 0.3], [0.0, 0.3]])
        return SimpleNamespace(points=pts, velocity=np.zeros(2),
                               features=ShapeFeatures((length, 0.3, 1.7), 0.3, 0.0, 0, 40, 10.0))

    samples = [SimpleNamespace(T_global_ego=RigidTransform.from_rt(np.eye(3), np.zeros(3), "global", "ego"))] * 8
    times = [0.5 * k for k in range(8)]
    # 0.9 m/s over 3.5 s: 3.15 m, below the 1 m/s a vehicle needs to be called moving.
    centers = [np.array([0.9 * t, 0.0]) for t in times]
    config = TrackConfig()
    for length, moving in ((0.6, True), (4.5, False)):
        track = Track(0, hits=[(k, 0) for k in range(8)], centers=centers, times=times)
        hits = [(k, det(length)) for k in range(8)]
        assert _is_moving(track, hits, samples, config) is moving


def _static(x, y, area=0.5, max_speed=0.9):
    return TrackInput(np.array([x, y], float), np.zeros(2), area, max_speed)


def test_a_static_detection_keeps_its_track_from_leaping_to_a_passer_by():
    times = [0.0, 0.5, 1.0]
    # A standing pedestrian is seen at keyframe 0 only; a second one, 3.5 m away, stands there
    # from keyframe 1. Unknown velocities: the first track's new-track gate (4 m) takes the second
    # (a leap of 7 m/s).
    unknown = [[_det(0.0, 0.0, area=0.5)], [_det(3.5, 0.0, area=0.5)], [_det(3.5, 0.0, area=0.5)]]
    tracks = track_detections(unknown, times)
    assert tracks[0].hits == [(0, 0), (1, 0)]
    # Sweeps that found no motion (a pedestrian: below 0.4 m over 0.45 s) measure a velocity of
    # about zero: gate 2.5 m, two tracks.
    static = [[_static(0.0, 0.0)], [_static(3.5, 0.0)], [_static(3.5, 0.0)]]
    tracks = track_detections(static, times)
    assert [[k for k, _ in tr.hits] for tr in tracks] == [[0], [1, 2]]
    assert not any(tr.is_moving(TrackConfig()) for tr in tracks)


def test_static_velocity_share_must_be_positive():
    with pytest.raises(ConfigError, match=r"TrackConfig.static_velocity_share: must be > 0, got 0"):
        TrackConfig(static_velocity_share=0)


def test_a_detection_of_another_height_does_not_continue_a_track():
    times = [0.0, 0.5, 1.0]
    # A pedestrian (1.8 m) missed at keyframe 1, where a 4 m pole stands 1 m away.
    ped = lambda x: TrackInput(np.array([x, 0.0]), np.zeros(2), 0.4, height=1.8)  # noqa: E731
    pole = TrackInput(np.array([1.0, 0.0]), np.zeros(2), 0.3, height=4.0)
    tracks = track_detections([[ped(0.0)], [pole], [ped(0.2)]], times)
    assert [tr.hits for tr in tracks] == [[(0, 0), (2, 0)], [(1, 0)]]
    assert tracks[0].heights == [1.8, 1.8]
    # Unknown heights (NaN) are no reason to part.
    unknown = TrackInput(np.array([1.0, 0.0]), np.zeros(2), 0.3)
    assert len(track_detections([[ped(0.0)], [unknown]], times[:2])) == 1
    # A large object's track is not gated: a trailer's side seen over a parked car is 1.6 m tall.
    trailer = lambda h: TrackInput(np.array([0.0, 0.0]), np.zeros(2), 30.0, height=h)  # noqa: E731
    assert len(track_detections([[trailer(3.9)], [trailer(1.6)]], times[:2])) == 1
    # Nor is a large detection: a distant bus's corner (small) and then its side (large).
    corner = TrackInput(np.array([0.0, 0.0]), np.zeros(2), 0.5, height=1.4)
    side = TrackInput(np.array([0.5, 0.0]), np.zeros(2), 12.0, height=3.4)
    assert len(track_detections([[corner], [side]], times[:2])) == 1
    with pytest.raises(ConfigError, match=r"TrackConfig.height_gate: must be > 0, got -1"):
        TrackConfig(height_gate=-1)


def _car(x, y, axis):
    return TrackInput(np.array([x, y], float), np.zeros(2), 9.0, axis=axis)


def test_without_sweep_velocity_a_car_is_followed_along_its_length_and_not_across_it():
    times = [0.0, 0.5, 1.0, 1.5]
    # 12 m/s along +x: 6 m per keyframe, beyond a new track's 4 m gate. Its visible long side
    # (the length) lies along x: the 8 m gate along the axis follows it.
    along = [[_car(6.0 * k, 0.0, 0.0)] for k in range(4)]
    (track,) = track_detections(along, times)
    assert [k for k, _ in track.hits] == [0, 1, 2, 3]
    np.testing.assert_allclose(track.mean_velocity(), [12.0, 0.0], atol=0.5)
    assert np.isclose(track.axis, 0.0)
    # The axis is known modulo pi: the same car driving -x.
    assert len(track_detections([[_car(-6.0 * k, 0.0, np.pi)] for k in range(4)], times)) == 1
    # Unknown axes keep the plain gates.
    unknown = [[_car(6.0 * k, 0.0, np.nan)] for k in range(4)]
    assert len(track_detections(unknown, times)) == 4
    assert len(track_detections(along, times, TrackConfig(along_gate=0))) == 4
    # A car parked 3 m beside the first one's place is a step across its length: two tracks,
    # though 3 m is within the new-track gate; with either axis unknown it is the same track.
    beside = [[_car(0.0, 0.0, 0.0)], [_car(0.0, 3.0, 0.0)]]
    assert [tr.hits for tr in track_detections(beside, times[:2])] == [[(0, 0)], [(1, 0)]]
    assert len(track_detections([[_car(0.0, 0.0, 0.0)], [_car(0.0, 3.0, np.nan)]], times[:2])) == 2
    assert len(track_detections([[_car(0.0, 0.0, np.nan)], [_car(0.0, 3.0, np.nan)]], times[:2])) == 1
    # Within `axis_check_distance` (a parked car's visible centre moving with the viewpoint) the
    # step's direction does not matter.
    assert len(track_detections([[_car(0.0, 0.0, 0.0)], [_car(0.0, 1.5, 0.0)]], times[:2])) == 1


def test_a_pedestrian_by_a_tree_does_not_continue_the_trees_track():
    times = [0.5 * k for k in range(6)]
    # A tree's trunk and lower crown (4 m^2, 3.9 m up to the cut) seen in keyframes 0-2; from
    # keyframe 3 only a pedestrian standing 1 m from it (0.3 m^2, 1.2 m of it seen) is found.
    tree = TrackInput(np.array([0.0, 0.0]), np.zeros(2), 4.0, height=3.9)
    ped = TrackInput(np.array([1.0, 0.0]), np.zeros(2), 0.3, height=1.2)
    tracks = track_detections([[tree]] * 3 + [[ped]] * 3, times)
    assert [[k for k, _ in tr.hits] for tr in tracks] == [[0, 1, 2], [3, 4, 5]]
    # A trailer's track (30 m^2) is not gated: a small, low part of it seen past a parked car.
    trailer = TrackInput(np.array([0.0, 0.0]), np.zeros(2), 30.0, height=3.9)
    part = TrackInput(np.array([1.0, 0.0]), np.zeros(2), 0.5, height=1.4)
    assert len(track_detections([[trailer]] * 3 + [[part]], times[:4])) == 1
    assert len(track_detections([[tree]] * 3 + [[ped]] * 3, times, TrackConfig(height_gate_track_area=1.5))) == 1
