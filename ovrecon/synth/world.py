"""A procedural street: layout, static geometry, objects with tracks, and the ego trajectory.

Convention:
    Everything here lives in the **street frame** (frame name ``street``): s (x) along the
    street, d (y) across it to the left, z up, the road surface at z = 0. Traffic keeps to
    the right: lanes with d < 0 drive towards +s, lanes with d > 0 towards -s; the ego drives
    in the lane at d = -1.75 towards +s. ``World.T_global_street`` places the street in the
    nuScenes ``global`` frame (a rotation about z and an offset of a few hundred metres), so
    global coordinates look like nuScenes' without being trivially aligned with the axes.
    Time t is in seconds from the scene's first keyframe (sweeps before it have t < 0).
    Objects move at constant velocity along s (or stand still), so their tracks are exact.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ovrecon.geometry import RigidTransform
from ovrecon.synth import meshes as M
from ovrecon.synth.catalog import CLASS_SPECS, attributes_for
from ovrecon.synth.furniture import CarPark, Furniture, car_park_bays, place_car_park, place_furniture


@dataclass(frozen=True)
class StreetLayout:
    """Lateral layout of the street (metres from the centre line, per side)."""

    lane_width: float = 3.5
    lanes_per_direction: int = 2
    bike_lane_width: float = 1.5
    parking_width: float = 2.2
    sidewalk_width: float = 4.0
    kerb_height: float = 0.15

    @property
    def road_edge(self) -> float:
        return self.lane_width * self.lanes_per_direction

    @property
    def bike_edge(self) -> float:
        return self.road_edge + self.bike_lane_width

    @property
    def kerb(self) -> float:
        return self.bike_edge + self.parking_width

    @property
    def building_line(self) -> float:
        return self.kerb + self.sidewalk_width

    def lane_centers(self) -> list[tuple[float, int]]:
        """Return (d, direction) of every traffic lane; direction +1 drives towards +s."""
        out = []
        for k in range(self.lanes_per_direction):
            c = self.lane_width * (k + 0.5)
            out += [(-c, +1), (c, -1)]
        return out


EGO_LANE = -1.75
EGO_EXTENT = (-1.0, 3.1, 0.95)  # rear, front (from the rear axle, metres) and half width of the ego car


@dataclass(frozen=True)
class EgoTrajectory:
    """The ego's smooth drive along its lane: a mean speed with a slow sinusoidal speed change and sway."""

    s_start: float
    speed: float  # mean speed, m/s
    accel_amplitude: float  # amplitude of the speed oscillation, m/s
    period: float  # of the speed oscillation, s
    sway: float  # lateral amplitude, m
    sway_period: float
    sway_phase: float

    def s(self, t):
        w = 2 * np.pi / self.period
        return self.s_start + self.speed * t + self.accel_amplitude / w * (1 - np.cos(w * t))

    def ds(self, t):
        w = 2 * np.pi / self.period
        return self.speed + self.accel_amplitude * np.sin(w * t)

    def d(self, t):
        return EGO_LANE + self.sway * np.sin(2 * np.pi * t / self.sway_period + self.sway_phase)

    def dd(self, t):
        w = 2 * np.pi / self.sway_period
        return self.sway * w * np.cos(w * t + self.sway_phase)

    def yaw(self, t):
        """Return the heading (street frame) at time t: along the velocity."""
        return np.arctan2(self.dd(t), self.ds(t)) if self.speed > 0 else 0.0 * np.asarray(t, float)

    def T_street_ego(self, t: float) -> RigidTransform:
        """Return the ego pose at time t (rear axle on the ground, x along the direction of travel)."""
        yaw = float(self.yaw(t))
        c, s = np.cos(yaw), np.sin(yaw)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return RigidTransform.from_rt(R, np.array([self.s(t), self.d(t), 0.0]), "street", "ego")


@dataclass(frozen=True, eq=False)
class SceneObject:
    """One object of the scene with its track: constant velocity along s, or standing still.

    Attributes:
        index: 0-based position in `World.objects`.
        name: class name (`ovrecon.synth.catalog.CLASS_SPECS`).
        wlh: [3] box size, metres.
        s0: box centre's s at t = 0; d: its (constant) d; z_bottom: height of the ground under it.
        velocity: signed speed along s, m/s (0 for standing objects).
        yaw: heading in the street frame, radians (constant).
        attributes: nuScenes attribute names.
        style: appearance for `ovrecon.synth.meshes.build_object_mesh`.
    """

    index: int
    name: str
    wlh: np.ndarray
    s0: float
    d: float
    z_bottom: float
    velocity: float
    yaw: float
    attributes: tuple[str, ...]
    style: dict = field(default_factory=dict)

    @property
    def category(self) -> str:
        return CLASS_SPECS[self.name].category

    def center(self, t: float) -> np.ndarray:
        """Return the box centre [3] in the street frame at time t."""
        return np.array([self.s0 + self.velocity * t, self.d, self.z_bottom + self.wlh[2] / 2])

    def rotation(self) -> np.ndarray:  # [3, 3]
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def mesh_local(self, margin: float) -> M.Mesh:
        """Return the object's mesh in its bottom-centred frame (built once per margin)."""
        cache = self.style.setdefault("_mesh_cache", {})
        if margin not in cache:
            cache[margin] = M.build_object_mesh(self.name, self.wlh, self.style, margin)
        return cache[margin]

    def mesh_at(self, t: float, margin: float) -> M.Mesh:
        """Return the object's mesh in the street frame at time t."""
        bottom = self.center(t) - [0.0, 0.0, self.wlh[2] / 2]
        return self.mesh_local(margin).transformed(self.rotation(), bottom)


@dataclass(frozen=True, eq=False)
class World:
    """A generated street scene: layout, buildings, poles, trees, objects, ego trajectory, and the
    street furniture and car park of `ovrecon.synth.furniture` (none where generated with clutter 0)."""

    layout: StreetLayout
    s_range: tuple[float, float]  # street extent modelled, metres
    buildings: tuple[tuple[float, float, float, float, float, tuple[int, int, int]], ...]  # s0, s1, d0, d1, h, rgb
    poles: tuple[tuple[float, float], ...]  # (s, d) of street lights
    trees: tuple[tuple[float, float, float], ...]  # (s, d, crown radius)
    objects: tuple[SceneObject, ...]
    ego: EgoTrajectory
    T_global_street: RigidTransform
    furniture: tuple[Furniture, ...] = ()
    car_park: CarPark | None = None

    @cached_property
    def static_meshes(self) -> dict[str, M.Mesh]:
        """Return the static geometry by material kind: ``ground`` (procedurally painted), ``facade``, ``plain``."""
        return build_static_meshes(self)


# ---------------------------------------------------------------------------------------------
# Static geometry


def build_static_meshes(world: World) -> dict[str, M.Mesh]:
    """Return ground (road, kerbs, sidewalks), facades and street furniture as meshes."""
    lay = world.layout
    s0, s1 = world.s_range
    s0, s1 = s0 - 150.0, s1 + 150.0
    k, kh, far = lay.kerb, lay.kerb_height, 80.0
    grey = (128, 128, 128)
    ground = [M.box([s0, -k, -0.5], [s1, k, 0.0], grey, 0.1)]  # road, bike lanes and parking: top at z = 0
    for side in (-1, 1):
        d0, d1 = sorted([side * k, side * far])
        ground.append(M.box([s0, d0, -0.5], [s1, d1, kh], grey, 0.25))  # sidewalk and beyond, kerb face included
    facades = [M.box([b[0], b[2], kh], [b[1], b[3], b[4]], b[5], 0.3) for b in world.buildings]
    plain = []
    for s, d in world.poles:
        side = np.sign(d)
        plain.append(M.cylinder([s, d, kh + 3.6], "z", 0.09, 7.2, (80, 85, 90), 0.3, 8))
        plain.append(M.bar([s, d, kh + 7.1], [s, d - side * 2.0, kh + 7.3], 0.1, (80, 85, 90), 0.3))
        plain.append(M.box([s - 0.3, d - side * 2.0 - 0.15, kh + 7.05], [s + 0.3, d - side * 2.0 + 0.15, kh + 7.25],
                           (230, 230, 200), 0.5))
    for s, d, r in world.trees:
        plain.append(M.cylinder([s, d, kh + 1.6], "z", 0.15, 3.2, (90, 65, 40), 0.2, 8))
        plain.append(M.sphere([s, d, kh + 3.0 + r], r, (60, 110, 50), 0.2, 6, 10))
    plain += [piece.mesh() for piece in world.furniture]
    return {"ground": M.concatenate(ground), "facade": M.concatenate(facades), "plain": M.concatenate(plain)}


def ground_appearance(points: np.ndarray, layout: StreetLayout) -> tuple[np.ndarray, np.ndarray]:
    """Return the RGB [N, 3] (float, 0-255) and reflectivity [N] of ground points [N, 3] (street frame).

    Lane markings are paint: a double yellow centre line, dashed white lane lines (3 m on, 6 m
    off), solid white road edges and dashed bike-lane edges, all brighter in the LiDAR too.
    """
    s, d, z = points[:, 0], points[:, 1], points[:, 2]
    ad = np.abs(d)
    rgb = np.empty((len(points), 3))
    refl = np.full(len(points), 0.08)
    rgb[:] = (72, 72, 75)
    sidewalk = (ad > layout.kerb - 1e-3) & (z > 0.01)
    slab = (np.mod(s, 2.0) < 0.05) | (np.mod(ad - layout.kerb, 2.0) < 0.05)
    rgb[sidewalk] = (172, 170, 162)
    rgb[sidewalk & slab] = (140, 138, 132)
    refl[sidewalk] = 0.25
    kerb_face = (ad > layout.kerb - 0.02) & (z <= layout.kerb_height - 1e-3) & (z > 1e-3)
    rgb[kerb_face] = (195, 195, 190)
    road = ~sidewalk & ~kerb_face
    yellow = road & (np.abs(ad - 0.18) < 0.07)
    lanes = np.zeros(len(points), bool)
    for k in range(1, layout.lanes_per_direction):
        lanes |= np.abs(ad - layout.lane_width * k) < 0.075
    dashed = road & lanes & (np.mod(s, 9.0) < 3.0)
    edge = road & (np.abs(ad - layout.road_edge) < 0.1)
    bike = road & (np.abs(ad - layout.bike_edge) < 0.06) & (np.mod(s, 2.0) < 1.0)
    white = dashed | edge | bike
    rgb[yellow] = (215, 175, 40)
    rgb[white] = (225, 225, 220)
    refl[yellow | white] = 0.7
    return rgb, refl


def facade_appearance(points: np.ndarray, normals: np.ndarray, base: np.ndarray) -> np.ndarray:
    """Return facade RGB [N, 3]: the building colour `base` [N, 3] with rows of windows and a shop floor."""
    along = np.where(np.abs(normals[:, 0]) < np.abs(normals[:, 1]), points[:, 0], points[:, 1])
    z = points[:, 2]
    floor_z = np.mod(z, 3.2)
    window = (floor_z > 0.9) & (floor_z < 2.4) & (np.mod(along, 3.0) > 0.7) & (np.mod(along, 3.0) < 2.3)
    window &= (np.abs(normals[:, 2]) < 0.5) & (z > 3.2)
    shop = (z < 3.0) & (np.abs(normals[:, 2]) < 0.5) & (np.mod(along, 6.0) > 1.0)
    out = base.astype(float).copy()
    out[window] = (55, 70, 90)
    out[shop] = out[shop] * 0.45 + np.array([40, 50, 60]) * 0.55
    return out


# ---------------------------------------------------------------------------------------------
# Generation


class _Occupancy:
    """Footprints over time (s interval per sampled time, d band), to keep objects and the ego apart."""

    def __init__(self, times: np.ndarray):
        self.times = times  # [n]
        self.count = 0
        self.s = np.empty((256, 2, len(times)))  # rows: [s_lo(t), s_hi(t)]
        self.d = np.empty((256, 2))

    def add(self, s_lo, s_hi, d_lo, d_hi):
        if self.count == len(self.d):
            self.s = np.concatenate([self.s, np.empty_like(self.s)])
            self.d = np.concatenate([self.d, np.empty_like(self.d)])
        self.s[self.count, 0], self.s[self.count, 1] = s_lo, s_hi
        self.d[self.count] = d_lo, d_hi
        self.count += 1

    def free(self, s_lo, s_hi, d_lo, d_hi, gap) -> bool:
        d = self.d[: self.count]
        band = np.flatnonzero((d_lo < d[:, 1] + gap) & (d[:, 0] < d_hi + gap))
        if len(band) == 0:
            return True
        s = self.s[band]
        return not ((s_lo < s[:, 1] + gap) & (s[:, 0] < s_hi + gap)).any()


def _footprint_half(wlh, yaw) -> tuple[float, float]:
    w, l = wlh[0], wlh[1]
    c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
    return c * l / 2 + s * w / 2, s * l / 2 + c * w / 2


def _draw_size(rng, name: str, rider: bool) -> np.ndarray:
    spec = CLASS_SPECS[name]
    mean, std = np.array(spec.wlh_mean), np.array(spec.wlh_std)
    if name == "bicycle":  # a rider makes the box taller; the class mean mixes both
        mean[2], std[2] = (1.70, 0.07) if rider else (1.08, 0.05)
    if name == "motorcycle":
        mean[2], std[2] = (1.62, 0.07) if rider else (1.25, 0.06)
    return mean + std * np.clip(rng.standard_normal(3), -2, 2)


def _style(rng, name: str, rider: bool) -> dict:
    person = tuple(M.CLOTHES[i] for i in rng.choice(len(M.CLOTHES), 2, replace=False)) + (
        M.SKIN[rng.integers(len(M.SKIN))],)
    return {
        "color": M.CAR_COLORS[rng.integers(len(M.CAR_COLORS))],
        "person": person,
        "rider": rider,
        "variant": int(rng.integers(2)),
        "stride": float(rng.uniform(0.0, 0.5)),
    }


def generate_world(rng: np.random.Generator, classes: tuple[str, ...], duration: float, t_first: float,
                   annotation_range: float, density: float = 1.0, clutter: float = 0.0,
                   clutter_rng: np.random.Generator | None = None) -> World:
    """Return a random street scene whose objects stay near the ego for a drive of `duration` seconds.

    Args:
        rng: the scene's random generator (the only source of randomness).
        classes: class names to populate; each gets at least one object near the ego's path.
        duration: seconds from the first to the last keyframe.
        t_first: time of the earliest sensor reading (<= 0: sweeps before the first keyframe).
        annotation_range: objects are placed within this distance (m) of the ego's path.
        density: multiplies every class's rate of objects per 100 m.
        clutter: multiplies the rates of street furniture and the chance of a car park
            (`ovrecon.synth.furniture`); 0 gives the bare street.
        clutter_rng: the furniture's own random stream (required where clutter > 0), so that the
            rest of the world is drawn as with clutter 0; objects then keep clear of the furniture.
    """
    lay = StreetLayout()
    stopped = rng.random() < 0.15
    speed = 0.0 if stopped else float(rng.uniform(3.0, 10.0))
    ego = EgoTrajectory(
        s_start=0.0, speed=speed, accel_amplitude=0.2 * speed, period=float(rng.uniform(12, 24)),
        sway=0.2 * min(1.0, speed / 5.0), sway_period=float(rng.uniform(8, 16)),
        sway_phase=float(rng.uniform(0, 2 * np.pi)),
    )
    times = np.linspace(t_first, duration, max(8, int(np.ceil((duration - t_first) / 0.1)) + 1))
    s_ego = ego.s(times)
    s_lo, s_hi = float(s_ego.min() - annotation_range), float(s_ego.max() + annotation_range)
    occ = _Occupancy(times)
    occ.add(s_ego + EGO_EXTENT[0] - 1.0, s_ego + EGO_EXTENT[1] + 1.0, EGO_LANE - 1.2, EGO_LANE + 1.2)

    # Buildings, poles and trees along both sides.
    buildings, poles, trees = [], [], []
    for side in (-1, 1):
        s = s_lo - 150.0
        while s < s_hi + 150.0:
            width = float(rng.uniform(10, 30))
            setback = float(rng.uniform(0.0, 3.0))
            depth = float(rng.uniform(10, 20))
            d0 = side * (lay.building_line + setback)
            d1 = side * (lay.building_line + setback + depth)
            color = tuple(int(c) for c in rng.integers(90, 220, 3))
            buildings.append((s, s + width, min(d0, d1), max(d0, d1), float(rng.uniform(6, 28)), color))
            s += width + float(rng.choice([0.0, 0.0, rng.uniform(2, 6)]))
        for s in np.arange(s_lo - 100.0 + rng.uniform(0, 30), s_hi + 100.0, 30.0):
            poles.append((float(s), side * (lay.kerb + 0.35)))
            occ.add(s - 0.2, s + 0.2, side * (lay.kerb + 0.35) - 0.2, side * (lay.kerb + 0.35) + 0.2)
        for s in np.arange(s_lo - 100.0 + rng.uniform(0, 15), s_hi + 100.0, 15.0):
            d = side * (lay.building_line - 0.6)
            trees.append((float(s), d, float(rng.uniform(1.2, 2.0))))
            occ.add(s - 0.3, s + 0.3, d - 0.3, d + 0.3)

    # Street furniture and a car park, from their own stream; objects keep clear of them.
    furniture, park = [], None
    if clutter > 0:
        if clutter_rng is None:
            raise ValueError("generate_world: clutter > 0 needs clutter_rng")
        if clutter_rng.random() < min(1.0, 0.5 * clutter):
            park, buildings = place_car_park(clutter_rng, buildings, s_ego, lay.building_line)
        furniture = place_furniture(clutter_rng, lay, s_lo, s_hi, buildings, poles, trees, clutter, park)
        for piece in furniture:
            occ.add(*piece.footprint())

    # Lane speeds: the ego's lane flows with the ego, the others at their own pace.
    lane_speed = {}
    for d, direction in lay.lane_centers():
        if abs(d - EGO_LANE) < 1e-6:
            lane_speed[d] = speed
        elif direction > 0:
            lane_speed[d] = 0.0 if stopped else float(rng.uniform(0.7, 1.3) * max(speed, 5.0))
        else:
            lane_speed[d] = float(rng.choice([0.0, rng.uniform(5.0, 12.0)], p=[0.1, 0.9]))

    # Road works: a stretch of parking lane fenced by barriers and cones, with construction vehicles.
    works_zones = []
    for _ in range(1 + int(rng.random() < 0.5)):
        side = float(rng.choice([-1, 1]))
        a = float(rng.uniform(s_ego.min() - 40, s_ego.max() + 20))
        works_zones.append((side, a, a + float(rng.uniform(22, 35))))

    objects: list[SceneObject] = []
    length = s_hi - s_lo
    for name in classes:
        spec = CLASS_SPECS[name]
        count = max(1, int(rng.poisson(spec.rate * density * length / 100.0)))
        for k in range(count):
            tries = 200 if k == 0 else 25
            for _ in range(tries):
                obj = _propose(rng, name, len(objects), lay, ego, lane_speed, works_zones, duration,
                               annotation_range if k else 0.6 * annotation_range)
                if obj is None:
                    continue
                hs, hd = _footprint_half(obj.wlh, obj.yaw)
                sc = obj.s0 + obj.velocity * times
                gap = 0.12 if name in ("barrier", "traffic_cone") else 0.4
                if occ.free(sc - hs, sc + hs, obj.d - hd, obj.d + hd, gap):
                    occ.add(sc - hs, sc + hs, obj.d - hd, obj.d + hd)
                    objects.append(obj)
                    break

    if park is not None and "car" in classes:
        objects += _parked_in_rows(clutter_rng, park, lay, len(objects), occ)

    angle = float(rng.uniform(-np.pi, np.pi))
    c, s = np.cos(angle), np.sin(angle)
    offset = np.array([rng.uniform(300, 1800), rng.uniform(300, 1800), 0.0])
    T_global_street = RigidTransform.from_rt(
        np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), offset, "global", "street")
    return World(lay, (s_lo, s_hi), tuple(buildings), tuple(poles), tuple(trees), tuple(objects), ego, T_global_street,
                 tuple(furniture), park)


def _parked_in_rows(rng, park: CarPark, lay: StreetLayout, first_index: int, occ: _Occupancy) -> list[SceneObject]:
    """Return the cars standing in a car park's rows (across the street direction), clear of all placed."""
    spec = CLASS_SPECS["car"]
    cars = []
    for s, d, yaw in car_park_bays(rng, park, lay.building_line):
        wlh = _draw_size(rng, "car", False)
        hs, hd = _footprint_half(wlh, yaw)
        if not occ.free(s - hs, s + hs, d - hd, d + hd, 0.15):
            continue
        occ.add(s - hs, s + hs, d - hd, d + hd)
        cars.append(SceneObject(first_index + len(cars), "car", wlh, s, d, lay.kerb_height, 0.0, yaw,
                                attributes_for(spec.kind, moving=False, parked=True, rider=False),
                                _style(rng, "car", False)))
    return cars


def _propose(rng, name, index, lay: StreetLayout, ego: EgoTrajectory, lane_speed, works_zones, duration, reach):
    """Return a candidate object of class `name` (not yet checked for collisions), or None."""
    spec = CLASS_SPECS[name]
    placements, weights = zip(*spec.placements)
    placement = placements[rng.choice(len(placements), p=np.array(weights) / sum(weights))]
    rider = placement in ("lane", "bike_lane") and spec.kind == "cycle"
    wlh = _draw_size(rng, name, rider)
    style = _style(rng, name, rider)
    tau = float(rng.uniform(0, max(duration, 1e-3)))
    s_tau = float(ego.s(tau) + rng.uniform(-reach, reach))
    velocity, z_bottom, parked = 0.0, 0.0, False
    if placement == "lane":
        d, direction = lay.lane_centers()[rng.integers(2 * lay.lanes_per_direction)]
        if name in ("bus", "truck") and abs(d) < lay.lane_width:  # big vehicles keep to the outer lanes
            d = direction * -1 * lay.lane_width * 1.5
        velocity = direction * lane_speed[d]
        yaw = 0.0 if direction > 0 else np.pi
    elif placement == "bike_lane":
        direction = int(rng.choice([-1, 1]))
        d = -direction * (lay.road_edge + lay.bike_lane_width / 2)
        velocity = direction * float(rng.uniform(3.0, 6.0))
        yaw = 0.0 if direction > 0 else np.pi
    elif placement == "parked":
        side = float(rng.choice([-1, 1]))
        d = side * (lay.kerb - 0.25 - wlh[0] / 2)
        yaw = (0.0 if side < 0 else np.pi) + float(rng.normal(0, 0.03))
        parked = name != "bus"  # a bus at the kerb is at a stop, about to move on
    elif placement == "sidewalk_parked":
        side = float(rng.choice([-1, 1]))
        d = side * (lay.kerb + 0.9)
        yaw = float(rng.choice([0.0, np.pi])) + float(rng.normal(0, 0.05))
        z_bottom, parked = lay.kerb_height, True
    elif placement == "sidewalk":
        side = float(rng.choice([-1, 1]))
        d = side * float(rng.uniform(lay.kerb + 0.9, lay.building_line - 1.2))
        z_bottom = lay.kerb_height
        walking = rng.random() < 0.7
        direction = int(rng.choice([-1, 1]))
        if walking:
            velocity = direction * float(rng.uniform(0.6, 1.2) if name != "pedestrian" else rng.uniform(0.9, 1.6))
            yaw = 0.0 if direction > 0 else np.pi
        else:
            yaw = float(rng.uniform(-np.pi, np.pi))
    elif placement == "works":
        side, a, b = works_zones[rng.integers(len(works_zones))]
        s_tau = float(rng.uniform(a, b))
        tau = 0.0
        if name == "construction_vehicle":
            d = side * (lay.kerb - 0.3 - wlh[0] / 2)
            yaw = float(rng.choice([0.0, np.pi])) + float(rng.normal(0, 0.1))
            parked = False  # a working machine: vehicle.stopped
        elif name == "barrier":
            d = side * (lay.bike_edge + 0.15 + wlh[1] / 2)
            yaw = np.pi / 2 + float(rng.normal(0, 0.04))
        else:
            d = side * float(rng.uniform(lay.bike_edge + 0.3, lay.kerb - 0.3))
            yaw = float(rng.uniform(-np.pi, np.pi))
    else:  # pragma: no cover - catalog and placements are fixed together
        raise ValueError(f"unknown placement {placement}")
    moving = abs(velocity) > 0.2
    attributes = attributes_for(spec.kind, moving=moving, parked=parked, rider=rider)
    return SceneObject(index, name, wlh, s_tau - velocity * tau, float(d), z_bottom, velocity, float(yaw),
                       attributes, style)
