"""Track LiDAR clusters across a scene's keyframes (AB3DMOT-style, in the global frame).

Each track is a constant-velocity Kalman filter on the BEV centre, state (x, y, vx, vy) in the
`global` frame. Keyframe by keyframe the tracks are predicted, then matched one-to-one to the
keyframe's detections by the Hungarian method on centre distance (plus a size-change term),
within a gate. A detection whose sweeps gave it a velocity also measures the velocity, and one
whose sweeps span enough time to show motion but found none measures it as about zero (so a
static object's track neither drifts nor leaps to a passer-by's detection). Without either (a
dataset that keeps 2 sweeps per keyframe: 0.1 s), a track seen once may step along the long axis
of its detection, as far as a fast car goes between keyframes, and not across it. Unmatched
detections start tracks; a track that misses more than ``max_misses`` keyframes in a row ends.
Offline, every track is kept, even one seen once: tracking here fuses evidence over time, it
does not gate detections.

Convention:
    Keyframe times are seconds from the scene's first keyframe. A `Track` lists its hits as
    (keyframe index, detection index) pairs in time order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ovrecon.errors import ConfigError


@dataclass(frozen=True)
class TrackConfig:
    """Tracker parameters (metres, seconds).

    Attributes:
        gate: largest centre distance (m) between a track's prediction and a detection it takes.
        new_track_gate: the gate of a track seen once and without velocity (its prediction is its
            last position, so a moving object may have gone further): AB3DMOT's 2 m at 10 Hz
            scales to keyframes at 2 Hz.
        size_weight: metres of cost per metre of change in sqrt(visible footprint area).
        max_misses: a track ends after this many keyframes in a row without a detection.
        position_std: measurement std of a detection's centre (partial views move it).
        velocity_std: measurement std of a sweep-derived velocity (m/s).
        height_gate, height_gate_area, height_gate_track_area: a track whose median footprint is
            at most `height_gate_track_area` (m^2: a pedestrian, a tree, a pole, a car) takes no
            detection as small as `height_gate_area` (a pedestrian, a cyclist) whose visible
            height differs from the median of its hits' by more than `height_gate` (m): a 4 m pole
            does not continue a pedestrian's track, nor a pedestrian standing by a tree the tree's
            once the tree is out of sight. Larger objects show parts of their height (a trailer's
            side behind a parked car, a distant bus's corner), so they are not gated, neither as
            tracks nor as detections.
        static_velocity_share: a detection whose sweeps found no motion (`TrackInput.max_speed`)
            measures a zero velocity with this share of its speed bound as std.
        accel_std: process noise (m/s^2) of the constant-velocity model.
        moving_speed: a track whose mean speed over its hits exceeds this (m/s) and that moved
            more than ``moving_distance`` is moving: its heading is its direction of motion.
        moving_distance: see `moving_speed` (m).
        small_extent, small_moving_speed, small_moving_distance: a track whose median visible
            length is at most `small_extent` (m) moves above these lower bounds: the visible
            centre of a pedestrian drifts with the viewpoint by a few decimetres at most, so a
            pedestrian walking 0.9 m/s across the scene is moving, not one box frozen in place.
        axis_check_distance, axis_tolerance, along_gate: for a track seen once and without a
            velocity (its sweeps span too little time to measure one: datasets that keep 2 sweeps
            per keyframe), a detection more than `axis_check_distance` (m) from it is taken only
            where the step lies within `axis_tolerance` (deg) of the long axis of the track's
            last detection and of the detection, where known (`TrackInput.axis`): vehicles move
            along their length, so a step across it joins two objects (a car passing the ego
            and a parked one beside its path). Where both axes are known and agree with the
            step, the gate is `along_gate` instead of `new_track_gate`: a car at 14 m/s moves
            7 m between keyframes 0.5 s apart. `along_gate` 0 disables both.
        axis_min_length, axis_min_aspect: a detection's visible long side is its length (its
            `TrackInput.axis` is known) when it is at least `axis_min_length` m long, longer than
            any vehicle of the vocabulary is wide, and `axis_min_aspect` times its visible width.
    """

    gate: float = 2.5
    new_track_gate: float = 4.0
    size_weight: float = 1.0
    max_misses: int = 2
    position_std: float = 0.4
    velocity_std: float = 1.0
    static_velocity_share: float = 0.5
    height_gate: float = 1.5
    height_gate_area: float = 1.5
    height_gate_track_area: float = 6.0
    accel_std: float = 2.0
    moving_speed: float = 1.0
    moving_distance: float = 1.5
    small_extent: float = 1.5
    small_moving_speed: float = 0.4
    small_moving_distance: float = 0.8
    axis_check_distance: float = 2.0
    axis_tolerance: float = 30.0
    along_gate: float = 8.0
    axis_min_length: float = 3.2
    axis_min_aspect: float = 1.5

    def __post_init__(self):
        for name in ("gate", "new_track_gate", "position_std", "velocity_std", "static_velocity_share", "height_gate",
                     "height_gate_area", "accel_std"):
            if not float(getattr(self, name)) > 0:
                raise ConfigError(f"TrackConfig.{name}: must be > 0, got {getattr(self, name)}")
        if int(self.max_misses) < 0:
            raise ConfigError(f"TrackConfig.max_misses: must be >= 0, got {self.max_misses}")

    def to_dict(self) -> dict:
        import dataclasses

        return dataclasses.asdict(self)


@dataclass(frozen=True)
class TrackInput:
    """One detection as the tracker sees it: global xy centre, global xy velocity (zeros: none), footprint area.

    ``max_speed`` (m/s) is finite for a detection whose sweeps span enough time to show motion
    and found none: it moves slower than that, so its velocity is measured as zero
    (std `TrackConfig.static_velocity_share` x max_speed), not unknown.
    """

    center: np.ndarray  # [2]
    velocity: np.ndarray  # [2]
    area: float
    max_speed: float = math.inf
    height: float = math.nan  # visible height (m) above the ground; NaN: unknown
    axis: float = math.nan  # global yaw (rad, modulo pi) of a visible side long enough to be the length; NaN: unknown


@dataclass(eq=False)
class Track:
    """A tracked object: its hits, its filter state and, once finished, its motion summary."""

    id: int
    hits: list[tuple[int, int]] = field(default_factory=list)
    state: np.ndarray = field(default_factory=lambda: np.zeros(4))
    cov: np.ndarray = field(default_factory=lambda: np.eye(4))
    misses: int = 0
    has_velocity: bool = False
    centers: list[np.ndarray] = field(default_factory=list)  # filtered global centre after each hit
    times: list[float] = field(default_factory=list)
    heights: list[float] = field(default_factory=list)  # visible heights of the hits (known ones)
    areas: list[float] = field(default_factory=list)  # footprint areas of the hits
    axis: float = math.nan  # `TrackInput.axis` of the last hit

    @property
    def area(self) -> float:
        """The largest visible footprint area of the track's hits (m^2)."""
        return max(self.areas, default=0.0)

    @property
    def velocity(self) -> np.ndarray:
        return self.state[2:]

    def mean_velocity(self) -> np.ndarray:
        """Return the average velocity over the track's life (first to last hit), zeros for one hit."""
        if len(self.times) < 2 or self.times[-1] <= self.times[0]:
            return self.state[2:].copy() if self.has_velocity else np.zeros(2)
        return (self.centers[-1] - self.centers[0]) / (self.times[-1] - self.times[0])

    def is_moving(self, config: TrackConfig) -> bool:
        if len(self.times) >= 2:
            travelled = float(np.hypot(*(self.centers[-1] - self.centers[0])))
            speed = float(np.hypot(*self.mean_velocity()))
            return travelled >= config.moving_distance and speed >= config.moving_speed
        return self.has_velocity and float(np.hypot(*self.velocity)) >= config.moving_speed


def _predict(track: Track, dt: float, config: TrackConfig) -> None:
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt
    q = config.accel_std ** 2
    G = np.array([[dt * dt / 2, 0], [0, dt * dt / 2], [dt, 0], [0, dt]])
    track.state = F @ track.state
    track.cov = F @ track.cov @ F.T + q * G @ G.T


def _velocity_measurement(det: TrackInput, config: TrackConfig) -> float | None:
    """Return the std (m/s) of the velocity a detection measures, None where it measures none."""
    if np.any(det.velocity):
        return config.velocity_std
    return config.static_velocity_share * det.max_speed if math.isfinite(det.max_speed) else None


def _height_change(tracks: list[Track], dets: list[TrackInput], max_area: float, max_track_area: float) -> np.ndarray:
    """Return [T, D] |detection height - median height of the track's hits| (m) for tracks whose median
    footprint is at most `max_track_area` and detections whose footprint is at most `max_area` (m^2),
    NaN elsewhere and where a height is unknown."""
    track_h = np.array([np.median(tr.heights) if tr.heights and np.median(tr.areas) <= max_track_area else math.nan
                        for tr in tracks], float)
    det_h = np.array([d.height if d.area <= max_area else math.nan for d in dets], float)
    return np.abs(track_h[:, None] - det_h[None])


def _add_hit(track: Track, k: int, c: int, det: TrackInput, center: np.ndarray, t: float) -> None:
    """Record detection `c` of keyframe `k` (time `t`) as a hit of `track`, filtered centre `center`."""
    track.hits.append((k, c))
    track.areas.append(float(det.area))
    if math.isfinite(det.height):
        track.heights.append(float(det.height))
    track.centers.append(np.array(center, float))
    track.times.append(float(t))
    track.axis = float(det.axis)


def _axis_gates(tracks: list[Track], dets: list[TrackInput], offsets: np.ndarray, dist: np.ndarray,
                config: TrackConfig) -> tuple[np.ndarray, np.ndarray]:
    """Return [T, D] (allowed, widened) for tracks seen once without a velocity (see `TrackConfig.along_gate`).

    `offsets` [T, D, 2] are the detections' centres less the tracks' predictions (for these tracks,
    their last position), `dist` their norms. Other tracks are allowed everything and widened nothing.
    """
    T, D = dist.shape
    allowed, widened = np.ones((T, D), bool), np.zeros((T, D), bool)
    if config.along_gate <= 0 or T == 0 or D == 0:
        return allowed, widened
    free = np.array([not tr.has_velocity and len(tr.hits) == 1 for tr in tracks])
    step = np.arctan2(offsets[..., 1], offsets[..., 0])
    tolerance = math.radians(config.axis_tolerance)

    def agrees(axis: np.ndarray) -> np.ndarray:  # NaN axes agree with any step
        off = np.abs((step - axis + math.pi / 2) % math.pi - math.pi / 2)
        return np.isnan(axis) | (off <= tolerance)

    track_axis = np.array([tr.axis for tr in tracks], float)[:, None]
    det_axis = np.array([d.axis for d in dets], float)[None, :]
    both_agree = agrees(track_axis) & agrees(det_axis)  # [T, D]: the axes broadcast against the steps
    far = dist > config.axis_check_distance
    allowed = ~(free[:, None] & far & ~both_agree)
    widened = free[:, None] & both_agree & ~np.isnan(track_axis) & ~np.isnan(det_axis)
    return allowed, widened


def _update(track: Track, det: TrackInput, config: TrackConfig) -> None:
    velocity_std = _velocity_measurement(det, config)
    measured_velocity = velocity_std is not None
    if measured_velocity:
        H = np.eye(4)
        z = np.r_[det.center, det.velocity]
        R = np.diag([config.position_std ** 2] * 2 + [velocity_std ** 2] * 2)
    else:
        H = np.eye(4)[:2]
        z = det.center
        R = np.eye(2) * config.position_std ** 2
    S = H @ track.cov @ H.T + R
    K = track.cov @ H.T @ np.linalg.inv(S)
    track.state = track.state + K @ (z - H @ track.state)
    track.cov = (np.eye(4) - K @ H) @ track.cov
    track.has_velocity = track.has_velocity or measured_velocity


def track_detections(frames: list[list[TrackInput]], times: list[float],
                     config: TrackConfig | None = None) -> list[Track]:
    """Return the tracks over keyframes of detections (`frames[k]`: keyframe k's detections, global frame).

    Args:
        frames: per keyframe, its detections as `TrackInput` values.
        times: [K] keyframe times in seconds (increasing).
        config: tracker parameters.
    """
    from scipy.optimize import linear_sum_assignment

    config = config or TrackConfig()
    if len(frames) != len(times):
        raise ConfigError(f"track_detections: {len(frames)} frames but {len(times)} times")
    active: list[Track] = []
    finished: list[Track] = []
    next_id = 0
    previous_time = None
    for k, (dets, t) in enumerate(zip(frames, times)):
        dt = 0.0 if previous_time is None else float(t - previous_time)
        if dt < 0:
            raise ConfigError(f"track_detections: keyframe times must increase (keyframe {k})")
        previous_time = t
        for track in active:
            _predict(track, dt, config)
        matches: list[tuple[int, int]] = []
        if active and dets:
            pred = np.array([tr.state[:2] for tr in active])
            centers = np.array([d.center for d in dets])
            offsets = centers[None] - pred[:, None, :]
            dist = np.hypot(offsets[..., 0], offsets[..., 1])
            size = np.abs(np.sqrt([tr.area for tr in active])[:, None] - np.sqrt([d.area for d in dets])[None])
            gates = np.array([config.gate if (len(tr.hits) > 1 or tr.has_velocity) else config.new_track_gate
                              for tr in active])
            allowed, widened = _axis_gates(active, dets, offsets, dist, config)
            gates = np.where(widened, np.maximum(gates[:, None], config.along_gate), gates[:, None])
            cost = dist + config.size_weight * size
            big = 1e6
            height_change = _height_change(active, dets, config.height_gate_area, config.height_gate_track_area)
            ok = (dist <= gates) & allowed & ~(height_change > config.height_gate)
            cost = np.where(ok, cost, big)
            rows, cols = linear_sum_assignment(cost)
            matches = [(int(r), int(c)) for r, c in zip(rows, cols) if cost[r, c] < big]
        taken_tracks = {r for r, _ in matches}
        taken_dets = {c for _, c in matches}
        for r, c in matches:
            track, det = active[r], dets[c]
            _update(track, det, config)
            track.misses = 0
            _add_hit(track, k, c, det, track.state[:2], t)
        still = []
        for r, track in enumerate(active):
            if r not in taken_tracks:
                track.misses += 1
            (finished if track.misses > config.max_misses else still).append(track)
        active = still
        for c, det in enumerate(dets):
            if c in taken_dets:
                continue
            track = Track(next_id)
            next_id += 1
            track.state = np.r_[det.center, det.velocity]
            velocity_std = _velocity_measurement(det, config)
            v_var = (velocity_std if velocity_std is not None else 10.0) ** 2
            track.cov = np.diag([config.position_std ** 2] * 2 + [v_var] * 2)
            track.has_velocity = velocity_std is not None
            _add_hit(track, k, c, det, det.center, t)
            active.append(track)
    tracks = finished + active
    tracks.sort(key=lambda tr: tr.id)
    return tracks


def heading_of(velocity: np.ndarray) -> float:
    """Return the yaw (rad, about +z from +x) of an xy velocity."""
    return float(math.atan2(velocity[1], velocity[0]))


__all__ = ["Track", "TrackConfig", "TrackInput", "heading_of", "track_detections"]
