"""Street furniture and car parks: the unannotated clutter of real streets, and rows of parked cars.

A real street holds much that no detection class covers, and that a LiDAR clusters like an
object: bollards at the kerb, hedges and fences along the plots, bus shelters, kiosks and the
booths and barrier arms of car-park gates; and car parks, where cars stand side by side across
the street direction, a few decimetres apart. The real keyframes show all of it (see
docs/quality.md); the bare synthetic street showed none, so nothing fitted on it learned what
such clutter looks like. `place_furniture` adds it to a generated world.

Convention:
    Street frame (see `ovrecon.synth.world`). A `Furniture` piece is an upright footprint
    rectangle: centre (s, d), ``length`` along s, ``width`` along d, ``height`` above its base
    ``z_bottom``. Furniture is static, unannotated and built from the mesh primitives of
    `ovrecon.synth.meshes`. Placement draws from its own random stream, so a world generated
    with ``clutter=0`` is the world of earlier versions, object for object.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ovrecon.synth import meshes as M

FURNITURE_KINDS = ("bollard", "hedge", "railing", "fence", "shelter", "kiosk", "booth", "gate")

# Expected pieces (or runs of pieces) per 100 m of street and side at clutter = 1.
_RATES = {"bollards": 1.0, "hedge": 1.2, "shelter": 0.3, "kiosk": 0.4}
_CAR_PARK_CHANCE = 0.5  # per scene at clutter = 1
_BAY = (2.45, 2.8)  # width of a parking bay, m
_AISLE = (5.5, 7.0)  # between the car park's two rows, m


@dataclass(frozen=True)
class Furniture:
    """One static, unannotated piece of street furniture (see the module's Convention)."""

    kind: str
    s: float
    d: float
    length: float
    width: float
    height: float
    z_bottom: float
    seed: int = 0  # its own mesh detail (a hedge's leaves), so the mesh is a function of the record

    def footprint(self) -> tuple[float, float, float, float]:
        """Return (s_lo, s_hi, d_lo, d_hi)."""
        return (self.s - self.length / 2, self.s + self.length / 2, self.d - self.width / 2, self.d + self.width / 2)

    def mesh(self) -> M.Mesh:
        """Return the piece's mesh in the street frame."""
        return _BUILDERS[self.kind](self)


@dataclass(frozen=True)
class CarPark:
    """A car park replacing the buildings of one side over [s0, s1]: the lot, its gate and its rows."""

    side: float
    s0: float
    s1: float
    depth: float  # from the building line to the lot's back wall, m
    entrance: tuple[float, float]  # s interval of the gate


def _box(f: Furniture, lo_rel, hi_rel, color, reflectivity=0.3) -> M.Mesh:
    """A box given relative to the piece's footprint: (s, d, z) in [0, 1]^2 x metres above its base."""
    s0, _, d0, _ = f.footprint()
    lo = [s0 + lo_rel[0] * f.length, d0 + lo_rel[1] * f.width, f.z_bottom + lo_rel[2]]
    hi = [s0 + hi_rel[0] * f.length, d0 + hi_rel[1] * f.width, f.z_bottom + hi_rel[2]]
    return M.box(lo, hi, color, reflectivity)


def _bollard(f: Furniture) -> M.Mesh:
    return M.cylinder([f.s, f.d, f.z_bottom + f.height / 2], "z", f.width / 2, f.height, (70, 72, 75), 0.4, 10)


def _jagged_sheet(origin, u, v, normal, nu: int, nv: int, step: float, depth, color, reflectivity) -> M.Mesh:
    """A grid of nu x nv vertices `step` apart from `origin` along u and v, each pushed along
    `normal` by its entry of `depth` [nv, nu] (m): a surface that is rough at the grid's scale."""
    iu, iv = np.meshgrid(np.arange(nu), np.arange(nv))
    vertices = (np.asarray(origin, float) + (iu * step)[..., None] * u + (iv * step)[..., None] * v
                + depth[..., None] * normal).reshape(-1, 3)
    k = (iv[:-1, :-1] * nu + iu[:-1, :-1]).ravel()
    triangles = np.concatenate([np.c_[k, k + 1, k + nu + 1], np.c_[k, k + nu + 1, k + nu]])
    return M._paint(vertices, triangles, color, reflectivity)


def _hedge(f: Furniture) -> M.Mesh:
    """A hedge: a dark core and leafy faces whose surface jumps by up to 0.3 m every 5 cm, so that
    neighbouring returns of a laser ring scatter by decimetres, as foliage scatters them
    (`ovrecon.proposals.cluster.ring_roughness`)."""
    rng = np.random.default_rng(f.seed)
    step, green = 0.05, (50, 95, 45)
    s0, s1, d0, d1 = f.footprint()
    z0, z1 = f.z_bottom, f.z_bottom + f.height
    parts = [M.box([s0 + 0.1, d0 + 0.25, z0], [s1 - 0.1, d1 - 0.25, z1 - 0.15], (40, 80, 38), 0.2)]
    nu = max(2, int(round(f.length / step)) + 1)
    ex, ey, ez = np.eye(3)
    for d, inward in ((d0, ey), (d1, -ey)):  # the two long faces, leaves up to 0.3 m deep
        nv = max(2, int(round(f.height / step)) + 1)
        depth = rng.uniform(0.0, 0.3, (nv, nu))
        parts.append(_jagged_sheet([s0, d, z0], ex * f.length / (nu - 1) / step, ez * f.height / (nv - 1) / step,
                                   inward, nu, nv, step, depth, green, 0.2))
    nv = max(2, int(round(f.width / step)) + 1)
    depth = rng.uniform(0.0, 0.15, (nv, nu))
    parts.append(_jagged_sheet([s0, d0, z1], ex * f.length / (nu - 1) / step, ey * f.width / (nv - 1) / step,
                               -ez, nu, nv, step, depth, green, 0.2))
    return M.concatenate(parts)


def _posts_and_rails(f: Furniture, rails: tuple[float, ...], panel: bool) -> M.Mesh:
    """Posts every ~2 m along s and horizontal rails (fractions of the height); `panel`: a solid panel too."""
    grey = (95, 98, 100)
    s0, s1, d0, d1 = f.footprint()
    d, z0 = (d0 + d1) / 2, f.z_bottom
    posts = np.linspace(s0, s1, max(2, int(round(f.length / 2.0)) + 1))
    parts = [M.box([s - 0.04, d - 0.04, z0], [s + 0.04, d + 0.04, z0 + f.height], grey, 0.4) for s in posts]
    parts += [M.bar([s0, d, z0 + r * f.height], [s1, d, z0 + r * f.height], 0.05, grey, 0.4) for r in rails]
    if panel:
        parts.append(M.box([s0, d - 0.02, z0 + 0.05], [s1, d + 0.02, z0 + 0.95 * f.height], (120, 110, 95), 0.3))
    return M.concatenate(parts)


def _railing(f: Furniture) -> M.Mesh:
    return _posts_and_rails(f, (0.45, 0.97), panel=False)


def _fence(f: Furniture) -> M.Mesh:
    return _posts_and_rails(f, (0.97,), panel=True)


def _shelter(f: Furniture) -> M.Mesh:
    """A bus shelter: four posts, a roof, a back wall of glass (a kick panel and a top band
    return; the glass between does not) and an advertising panel at one end."""
    metal, roof = (80, 85, 90), (60, 62, 66)
    h = f.height
    parts = [_box(f, (a, b, 0.0), (a + 0.06 / f.length, b + 0.06 / f.width, h - 0.1), metal, 0.4)
             for a in (0.0, 1 - 0.06 / f.length) for b in (0.0, 1 - 0.06 / f.width)]
    parts.append(_box(f, (-0.03, -0.05, h - 0.12), (1.03, 1.05, h), roof, 0.3))
    back = 1.0 - 0.05 / f.width if f.d > 0 else 0.0  # the wall away from the road
    parts.append(_box(f, (0.0, back, 0.0), (1.0, back + 0.05 / f.width, 0.35), metal, 0.3))
    parts.append(_box(f, (0.0, back, h - 0.5), (1.0, back + 0.05 / f.width, h - 0.35), metal, 0.3))
    parts.append(_box(f, (0.0, 0.1, 0.1), (0.08, 0.9, 1.9), (200, 190, 60), 0.5))
    return M.concatenate(parts)


def _kiosk(f: Furniture) -> M.Mesh:
    """A kiosk or guard booth: a cabin with a window band and an overhanging roof."""
    body = (175, 160, 130) if f.kind == "kiosk" else (205, 205, 200)
    h = f.height
    parts = [_box(f, (0.05, 0.05, 0.0), (0.95, 0.95, h - 0.15), body, 0.35),
             _box(f, (0.04, 0.04, 1.0), (0.96, 0.96, min(1.9, h - 0.4)), M.GLASS, 0.05),
             _box(f, (0.0, 0.0, h - 0.15), (1.0, 1.0, h), (70, 70, 72), 0.3)]
    return M.concatenate(parts)


def _gate(f: Furniture) -> M.Mesh:
    """A car-park gate: a pay / ticket post and a closed barrier arm along s at 0.95 m."""
    s0, s1, d0, d1 = f.footprint()
    d = (d0 + d1) / 2
    post = M.box([s0, d - 0.2, f.z_bottom], [s0 + 0.35, d + 0.2, f.z_bottom + 1.1], (200, 60, 40), 0.4)
    arm = M.bar([s0 + 0.35, d, f.z_bottom + 0.95], [s1, d, f.z_bottom + 0.95], 0.08, M.WHITE, 0.8)
    return M.concatenate([post, arm])


_BUILDERS = {"bollard": _bollard, "hedge": _hedge, "railing": _railing, "fence": _fence, "shelter": _shelter,
             "kiosk": _kiosk, "booth": _kiosk, "gate": _gate}


def _poisson_positions(rng, rate: float, s_lo: float, s_hi: float) -> np.ndarray:
    count = int(rng.poisson(rate * (s_hi - s_lo) / 100.0))
    return np.sort(rng.uniform(s_lo, s_hi, count))


def _setback_at(buildings, side: float, s0: float, s1: float, building_line: float) -> float:
    """Return the smallest gap (m) between the building line and the buildings of one side over [s0, s1]."""
    gap = np.inf
    for b in buildings:
        if b[0] < s1 and s0 < b[1] and np.sign(b[2] + b[3]) == side:
            near = min(abs(b[2]), abs(b[3]))
            gap = min(gap, near - building_line)
    return gap


def place_car_park(rng, buildings, s_ego: np.ndarray, building_line: float):
    """Return (CarPark, buildings without those it replaces, with its back wall) near the ego's path."""
    side = float(rng.choice([-1, 1]))
    length = float(rng.uniform(25, 45))
    s0 = float(rng.uniform(s_ego.min() - 35, s_ego.max() + 35 - length))
    s1 = s0 + length
    depth = float(rng.uniform(17, 22))
    kept = [b for b in buildings if not (b[0] < s1 + 1 and s0 - 1 < b[1] and np.sign(b[2] + b[3]) == side)]
    d_back = side * (building_line + depth)
    back = (s0, s1, min(d_back, d_back + side * 10), max(d_back, d_back + side * 10), float(rng.uniform(6, 14)),
            tuple(int(c) for c in rng.integers(90, 220, 3)))
    gate_s = float(rng.uniform(s0 + 1.0, s1 - 7.0))
    return CarPark(side, s0, s1, depth, (gate_s, gate_s + 5.0)), kept + [back]


def car_park_bays(rng, park: CarPark, building_line: float, car_length: float = 4.6) -> list[tuple[float, float, float]]:
    """Return (s, d, yaw) of the occupied bays: two rows across the street direction, nose in or out."""
    bays = []
    first = building_line + 1.6 + car_length / 2  # behind the front fence and its hedge
    aisle = float(rng.uniform(*_AISLE))
    occupancy = float(rng.uniform(0.55, 0.9))
    for row_d in (first, first + car_length + aisle):
        width = float(rng.uniform(*_BAY))
        s = park.s0 + 0.5 + width / 2
        while s + width / 2 < park.s1 - 0.5:
            # the front row leaves the gate, its booth and the way in free
            in_gate = row_d == first and park.entrance[0] - 0.5 < s + width / 2 and s - width / 2 < park.entrance[1] + 3.2
            if not in_gate and rng.random() < occupancy:
                yaw = (np.pi / 2 if rng.random() < 0.5 else -np.pi / 2) + float(rng.normal(0, 0.04))
                bays.append((s + float(rng.normal(0, 0.08)), park.side * (row_d + float(rng.normal(0, 0.1))), yaw))
            s += width
    return bays


def place_furniture(rng, layout, s_lo: float, s_hi: float, buildings, poles, trees, clutter: float,
                    park: CarPark | None) -> list[Furniture]:
    """Return the furniture of both sides over [s_lo, s_hi] at `clutter` times the base rates.

    Bollard runs stand at the kerb, shelters and kiosks on the sidewalk, hedges in front of
    buildings set back far enough (and along a car park's front), a railing or a fence along the
    car park's front with a gate (post and barrier arm) and a guard booth at its entrance.
    """
    kh, out = layout.kerb_height, []
    seed = lambda: int(rng.integers(2 ** 31))  # noqa: E731
    pole_s = {side: np.array([p[0] for p in poles if np.sign(p[1]) == side]) for side in (-1.0, 1.0)}
    tree_s = {side: np.array([t[0] for t in trees if np.sign(t[1]) == side]) for side in (-1.0, 1.0)}

    def clear(s_values, lo, hi, margin):  # no pole or tree trunk within `margin` of [lo, hi]
        return not ((s_values > lo - margin) & (s_values < hi + margin)).any()

    def off_park(side, lo, hi):  # not in front of the car park's entrance, nor on its frontage
        return park is None or park.side != side or hi < park.s0 - 1.0 or lo > park.s1 + 1.0

    taken: list[tuple[float, float, float, float]] = []

    def free(piece: Furniture) -> bool:  # shelters and kiosks keep 0.3 m from each other
        s0, s1, d0, d1 = piece.footprint()
        if any(s0 < b + 0.3 and a - 0.3 < s1 and d0 < q + 0.3 and p - 0.3 < d1 for a, b, p, q in taken):
            return False
        taken.append((s0, s1, d0, d1))
        return True

    for side in (-1.0, 1.0):
        for s in _poisson_positions(rng, _RATES["bollards"] * clutter, s_lo, s_hi):
            run = float(rng.uniform(5, 14))
            step = float(rng.uniform(1.2, 1.8))
            radius, height = float(rng.uniform(0.06, 0.11)), float(rng.uniform(0.8, 1.1))
            for k in range(int(run / step) + 1):
                if clear(pole_s[side], s + k * step, s + k * step, 0.4):
                    out.append(Furniture("bollard", s + k * step, side * (layout.kerb + 0.3), 2 * radius,
                                         2 * radius, height, kh))
        for s in _poisson_positions(rng, _RATES["hedge"] * clutter, s_lo, s_hi):
            length, width = float(rng.uniform(4, 14)), float(rng.uniform(0.6, 1.1))
            if _setback_at(buildings, side, s, s + length, layout.building_line) < width + 0.5 \
                    or not off_park(side, s, s + length):
                continue
            out.append(Furniture("hedge", s + length / 2, side * (layout.building_line + 0.2 + width / 2), length,
                                 width, float(rng.uniform(0.8, 1.7)), kh, seed()))
        for s in _poisson_positions(rng, _RATES["shelter"] * clutter, s_lo, s_hi):
            length, width = float(rng.uniform(3.0, 5.0)), float(rng.uniform(1.3, 1.7))
            if not (clear(pole_s[side], s - length / 2, s + length / 2, 0.3) and off_park(side, s - 3, s + 3)):
                continue
            piece = Furniture("shelter", s, side * (layout.kerb + 0.5 + width / 2), length, width,
                              float(rng.uniform(2.4, 2.8)), kh)
            if free(piece):
                out.append(piece)
        for s in _poisson_positions(rng, _RATES["kiosk"] * clutter, s_lo, s_hi):
            length, width = float(rng.uniform(1.5, 3.0)), float(rng.uniform(1.2, 2.2))
            if not (clear(tree_s[side], s - length / 2, s + length / 2, 0.4) and off_park(side, s - 2, s + 2)):
                continue
            piece = Furniture("kiosk", s, side * (layout.building_line - 0.2 - width / 2), length, width,
                              float(rng.uniform(2.3, 3.0)), kh)
            if free(piece):
                out.append(piece)
    if park is not None:
        line = layout.building_line + 0.3
        a, b = park.entrance
        # A see-through railing or a low wall: the LiDAR (1.84 m up) sees the rows over and through it.
        kind, height = ("railing", float(rng.uniform(1.0, 1.3))) if rng.random() < 0.7 else \
            ("fence", float(rng.uniform(0.5, 1.0)))
        for lo, hi in ((park.s0, a), (b, park.s1)):
            if hi - lo > 1.0:
                out.append(Furniture(kind, (lo + hi) / 2, park.side * line, hi - lo, 0.1, height, kh))
        if rng.random() < 0.3:  # a low hedge along the inside of the longer stretch
            lo, hi = (park.s0, a) if a - park.s0 > park.s1 - b else (b, park.s1)
            if hi - lo > 3.0:
                out.append(Furniture("hedge", (lo + hi) / 2, park.side * (line + 0.65), hi - lo - 0.4, 0.8,
                                     float(rng.uniform(0.6, 1.1)), kh, seed()))
        out.append(Furniture("gate", (a + b) / 2, park.side * (line + 0.5), b - a, 0.4, 1.1, kh))
        out.append(Furniture("booth", b + 1.5, park.side * (line + 1.6), float(rng.uniform(1.6, 2.4)),
                             float(rng.uniform(1.6, 2.2)), float(rng.uniform(2.4, 2.8)), kh))
    return out


__all__ = ["CarPark", "FURNITURE_KINDS", "Furniture", "car_park_bays", "place_car_park", "place_furniture"]
