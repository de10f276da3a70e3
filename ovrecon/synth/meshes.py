"""Triangle meshes of the synthetic objects: primitives and one builder per class.

Convention:
    An object mesh is built in the object's own frame: x along the heading (length), y to its
    left (width), z up, origin at the centre of the box's **bottom** face. `build_object_mesh`
    scales the rough shape so its bounding box is exactly ``[-L/2, L/2] x [-W/2, W/2] x [0, H]``
    with ``(W, L, H) = wlh - (2 m, 2 m, m)``, ``m`` the box margin: the annotation box (size
    `wlh`, bottom on the ground) then holds the whole surface with a margin `m` on the sides and
    the top, larger than the LiDAR's range noise, so every return of an object lies in its box.
    Each triangle carries an RGB colour (uint8) and a LiDAR reflectivity in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ovrecon.errors import InvalidValueError


@dataclass(frozen=True, eq=False)
class Mesh:
    """Triangles with per-triangle colour and reflectivity.

    Attributes:
        vertices: float64 [V, 3].
        triangles: int32 [T, 3] vertex indices.
        colors: uint8 [T, 3] RGB.
        reflectivity: float32 [T] LiDAR reflectivity in [0, 1].
    """

    vertices: np.ndarray
    triangles: np.ndarray
    colors: np.ndarray
    reflectivity: np.ndarray

    @property
    def num_triangles(self) -> int:
        return len(self.triangles)

    def transformed(self, rotation: np.ndarray, translation: np.ndarray) -> "Mesh":
        """Return the mesh with vertices mapped by ``R @ v + t`` (rotation [3, 3], translation [3])."""
        return Mesh(self.vertices @ np.asarray(rotation).T + translation, self.triangles, self.colors, self.reflectivity)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the (min [3], max [3]) corners of the vertices' bounding box."""
        return self.vertices.min(0), self.vertices.max(0)


def concatenate(meshes: list[Mesh]) -> Mesh:
    """Return one mesh holding all `meshes` (indices shifted)."""
    if not meshes:
        raise InvalidValueError("concatenate: no meshes given")
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return Mesh(
        np.concatenate([m.vertices for m in meshes]),
        np.concatenate([m.triangles + o for m, o in zip(meshes, offsets)]).astype(np.int32),
        np.concatenate([m.colors for m in meshes]),
        np.concatenate([m.reflectivity for m in meshes]),
    )


def _paint(vertices, triangles, color, reflectivity) -> Mesh:
    triangles = np.asarray(triangles, np.int32)
    colors = np.broadcast_to(np.asarray(color, np.uint8), (len(triangles), 3)).copy()
    return Mesh(np.asarray(vertices, float), triangles, colors, np.full(len(triangles), reflectivity, np.float32))


# Faces of a hexahedron whose corners are ordered as the bottom ring (0-3) then the top ring (4-7).
_HEX_TRIANGLES = np.array(
    [[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
     [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]]
)


def hexahedron(corners: np.ndarray, color, reflectivity: float = 0.3) -> Mesh:
    """Return a six-faced solid from 8 corners [8, 3]: bottom ring then top ring, same order."""
    return _paint(corners, _HEX_TRIANGLES, color, reflectivity)


def box(lo, hi, color, reflectivity: float = 0.3) -> Mesh:
    """Return an axis-aligned box between corners `lo` [3] and `hi` [3]."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    corners = [[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
               [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]]
    return hexahedron(np.array(corners, float), color, reflectivity)


def frustum_xz(x0, x1, y_half_bottom, y_half_top, z0, z1, top_x0, top_x1, color, reflectivity=0.3) -> Mesh:
    """Return a hexahedron with a bottom rectangle [x0, x1] x ±y_half_bottom at z0 and a top one at z1."""
    yb, yt = y_half_bottom, y_half_top
    corners = [[x0, -yb, z0], [x1, -yb, z0], [x1, yb, z0], [x0, yb, z0],
               [top_x0, -yt, z1], [top_x1, -yt, z1], [top_x1, yt, z1], [top_x0, yt, z1]]
    return hexahedron(np.array(corners, float), color, reflectivity)


def bar(p0, p1, thickness: float, color, reflectivity: float = 0.3) -> Mesh:
    """Return a square-section bar from point `p0` [3] to `p1` [3]."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    axis = p1 - p0
    axis /= np.linalg.norm(axis)
    helper = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    h = thickness / 2
    ring = [(-h, -h), (h, -h), (h, h), (-h, h)]
    corners = [p0 + a * u + b * v for a, b in ring] + [p1 + a * u + b * v for a, b in ring]
    return hexahedron(np.array(corners), color, reflectivity)


def _circle_frame(axis: str):
    # Two unit vectors spanning the plane perpendicular to the named axis, and the axis itself.
    e = np.eye(3)
    i = "xyz".index(axis)
    return e[(i + 1) % 3], e[(i + 2) % 3], e[i]


def cylinder(center, axis: str, radius: float, length: float, color, reflectivity=0.3, segments: int = 12,
             radius_end: float | None = None) -> Mesh:
    """Return a closed (possibly tapered) cylinder about the named axis ('x', 'y' or 'z')."""
    u, v, a = _circle_frame(axis)
    c = np.asarray(center, float)
    r1 = radius if radius_end is None else radius_end
    ang = 2 * np.pi * np.arange(segments) / segments
    ring = np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v
    bottom = c - a * length / 2 + radius * ring
    top = c + a * length / 2 + r1 * ring
    verts = np.concatenate([bottom, top, [c - a * length / 2, c + a * length / 2]])
    n, cb, ct = segments, 2 * segments, 2 * segments + 1
    tris = []
    for k in range(n):
        k1 = (k + 1) % n
        tris += [[k, k1, n + k1], [k, n + k1, n + k], [cb, k1, k], [ct, n + k, n + k1]]
    return _paint(verts, tris, color, reflectivity)


def ring(center, axis: str, radius_out: float, radius_in: float, thickness: float, color, reflectivity=0.1,
         segments: int = 16) -> Mesh:
    """Return an annulus of the given thickness about the named axis (a tyre)."""
    u, v, a = _circle_frame(axis)
    c = np.asarray(center, float)
    ang = 2 * np.pi * np.arange(segments) / segments
    circle = np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v
    h = a * thickness / 2
    verts = np.concatenate([c - h + radius_out * circle, c + h + radius_out * circle,
                            c - h + radius_in * circle, c + h + radius_in * circle])
    n = segments
    tris = []
    for k in range(n):
        k1 = (k + 1) % n
        for p, q in ((0, n), (2 * n, 3 * n), (0, 2 * n), (n, 3 * n)):  # outer, inner, two annular faces
            tris += [[p + k, p + k1, q + k1], [p + k, q + k1, q + k]]
    return _paint(verts, tris, color, reflectivity)


def sphere(center, radius: float, color, reflectivity=0.2, rings: int = 6, segments: int = 10) -> Mesh:
    """Return a UV sphere."""
    c = np.asarray(center, float)
    verts = [c + [0, 0, radius]]
    for i in range(1, rings):
        th = np.pi * i / rings
        for k in range(segments):
            ph = 2 * np.pi * k / segments
            verts.append(c + radius * np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)]))
    verts.append(c - [0, 0, radius])
    tris = []
    last = len(verts) - 1
    for k in range(segments):
        k1 = (k + 1) % segments
        tris.append([0, 1 + k, 1 + k1])
        base = 1 + (rings - 2) * segments
        tris.append([last, base + k1, base + k])
    for i in range(rings - 2):
        a, b = 1 + i * segments, 1 + (i + 1) * segments
        for k in range(segments):
            k1 = (k + 1) % segments
            tris += [[a + k, b + k, b + k1], [a + k, b + k1, a + k1]]
    return _paint(np.array(verts), tris, color, reflectivity)


# ---------------------------------------------------------------------------------------------
# Palettes

CAR_COLORS = ((200, 200, 205), (30, 30, 35), (150, 20, 25), (20, 50, 120), (110, 115, 120), (240, 240, 240),
              (60, 90, 60), (190, 160, 60))
GLASS = (35, 45, 60)
TYRE = (25, 25, 25)
METAL = (90, 90, 95)
SKIN = ((225, 185, 150), (160, 110, 80), (95, 65, 45))
CLOTHES = ((40, 60, 120), (120, 30, 30), (30, 30, 30), (200, 200, 190), (70, 110, 60), (150, 120, 80))
CONSTRUCTION_YELLOW = (230, 170, 20)
CONE_ORANGE = (245, 110, 20)
WHITE = (235, 235, 235)


def _person(x: float, height: float, shirt, trousers, skin, stride: float = 0.0, seated: bool = False) -> list[Mesh]:
    """Return the parts of a standing (or seated, on a seat at 0.45 height) person at x, y = 0."""
    h = height
    parts = []
    if seated:
        hip = 0.5 * h
        parts += [box([x - 0.05, -0.17, hip - 0.07], [x + 0.4 * h / 1.3, 0.17, hip + 0.05], trousers)]  # thighs
        parts += [box([x + 0.3 * h / 1.3, -0.17, 0.05], [x + 0.4 * h / 1.3, 0.17, hip], trousers)]  # shins
        torso0, torso1 = hip, hip + 0.36 * h
    else:
        hip = 0.5 * h
        for side in (-1, 1):
            foot = x + side * stride / 2
            parts.append(bar([foot, side * 0.09, 0.0], [x, side * 0.09, hip], 0.13, trousers))
        torso0, torso1 = hip, 0.83 * h
    parts.append(box([x - 0.11, -0.2, torso0], [x + 0.11, 0.2, torso1], shirt))
    for side in (-1, 1):
        parts.append(bar([x, side * 0.25, torso1 - 0.02], [x + (0.12 if seated else 0.03), side * 0.26, torso0 + 0.03],
                         0.08, shirt))
    head_r = 0.085 * h / 1.75 + 0.02
    parts.append(sphere([x, 0.0, torso1 + head_r + 0.02], head_r, skin))
    return parts


def _car(L, W, H, color) -> list[Mesh]:
    r = min(0.34, 0.22 * H)
    parts = [box([-L / 2, -W / 2, 0.7 * r], [L / 2, W / 2, 0.55 * H], color, 0.35)]
    parts.append(frustum_xz(-0.38 * L, 0.2 * L, 0.48 * W, 0.4 * W, 0.55 * H, 0.97 * H, -0.3 * L, 0.02 * L, GLASS, 0.1))
    parts.append(box([-0.29 * L, -0.39 * W, 0.96 * H], [0.01 * L, 0.39 * W, H], color, 0.35))  # roof
    for x in (0.32 * L, -0.3 * L):
        for side in (-1, 1):
            parts.append(cylinder([x, side * (W / 2 - 0.12), r], "y", r, 0.22, TYRE, 0.05))
    return parts


def _truck(L, W, H, color) -> list[Mesh]:
    r = 0.5
    cab = min(2.2, 0.35 * L)
    parts = [box([-L / 2, -W / 2 + 0.2, 0.55], [L / 2, W / 2 - 0.2, 1.0], METAL, 0.2)]  # chassis
    parts.append(box([L / 2 - cab, -W / 2, 0.6], [L / 2, W / 2, 0.8 * H], color, 0.35))  # cab
    parts.append(frustum_xz(L / 2 - cab, L / 2 - 0.25, 0.48 * W, 0.46 * W, 0.8 * H, 0.88 * H, L / 2 - cab, L / 2 - 0.45,
                            color, 0.35))
    parts.append(box([L / 2 - 0.08, -0.45 * W, 0.5 * H], [L / 2, 0.45 * W, 0.76 * H], GLASS, 0.1))  # windscreen
    parts.append(box([-L / 2, -W / 2, 1.0], [L / 2 - cab - 0.15, W / 2, H], (225, 225, 220), 0.5))  # cargo box
    for x in (L / 2 - 0.6 * cab, -L / 2 + 1.0, -L / 2 + 2.2):
        for side in (-1, 1):
            parts.append(cylinder([x, side * (W / 2 - 0.2), r], "y", r, 0.35, TYRE, 0.05))
    return parts


def _bus(L, W, H, color) -> list[Mesh]:
    r = 0.5
    parts = [box([-L / 2, -W / 2 + 0.03, 0.3], [L / 2 - 0.03, W / 2 - 0.03, H], color, 0.35)]
    for side in (-1, 1):  # window bands
        y0, y1 = sorted([side * (W / 2 - 0.03), side * W / 2])
        parts.append(box([-L / 2 + 0.6, y0, 0.45 * H], [L / 2 - 0.4, y1, 0.85 * H], GLASS, 0.1))
    parts.append(box([L / 2 - 0.03, -0.45 * W, 0.35 * H], [L / 2, 0.45 * W, 0.88 * H], GLASS, 0.1))
    for x in (L / 2 - 2.6, -L / 2 + 3.0):
        for side in (-1, 1):
            parts.append(cylinder([x, side * (W / 2 - 0.25), r], "y", r, 0.3, TYRE, 0.05))
    return parts


def _trailer(L, W, H, color) -> list[Mesh]:
    r = 0.5
    parts = [box([-L / 2, -W / 2, 1.15], [L / 2, W / 2, H], color, 0.5)]  # container
    parts.append(box([-L / 2, -0.5, 0.8], [L / 2 - 0.3, 0.5, 1.15], METAL, 0.2))  # chassis beam
    for x in (-L / 2 + 1.0, -L / 2 + 2.3):
        for side in (-1, 1):
            parts.append(cylinder([x, side * (W / 2 - 0.3), r], "y", r, 0.4, TYRE, 0.05))
    for side in (-1, 1):  # landing gear
        parts.append(box([L / 2 - 2.2, side * 0.8 - 0.06, 0.0], [L / 2 - 2.08, side * 0.8 + 0.06, 1.15], METAL, 0.2))
    return parts


def _construction(L, W, H, color) -> list[Mesh]:
    parts = []
    for side in (-1, 1):  # crawler tracks
        y0, y1 = sorted([side * W / 2, side * (W / 2 - 0.28 * W)])
        parts.append(box([-0.45 * L, y0, 0.0], [0.15 * L, y1, 0.8], TYRE, 0.05))
    parts.append(box([-0.5 * L, -0.45 * W, 0.85], [0.05 * L, 0.45 * W, 0.55 * H], color, 0.4))  # house
    parts.append(box([0.05 * L - 1.0, 0.05 * W, 0.55 * H], [0.05 * L, 0.45 * W, 0.92 * H], GLASS, 0.1))  # cab
    parts.append(box([-0.5 * L, -0.45 * W, 0.55 * H], [-0.3 * L, 0.0, 0.7 * H], METAL, 0.2))  # engine
    boom_top = [0.3 * L, 0.0, H - 0.15]
    parts.append(bar([0.05 * L, 0.0, 0.5 * H], boom_top, 0.35, color, 0.4))  # boom
    parts.append(bar(boom_top, [L / 2 - 0.45, 0.0, 0.9], 0.28, color, 0.4))  # stick
    parts.append(box([L / 2 - 0.8, -0.45, 0.1], [L / 2, 0.45, 0.9], METAL, 0.2))  # bucket
    return parts


def _pedestrian(L, W, H, rng_colors) -> list[Mesh]:
    shirt, trousers, skin, stride = rng_colors
    parts = _person(0.0, H, shirt, trousers, skin, stride=stride * L)
    return parts


def _bicycle(L, W, H, color, rider) -> list[Mesh]:
    r = 0.33
    parts = []
    rear, front = [-L / 2 + r, 0, r], [L / 2 - r, 0, r]
    for c in (rear, front):
        parts.append(ring(c, "y", r, r - 0.05, 0.05, TYRE))
    seat = [-0.12 * L, 0, 0.85]
    head = [0.3 * L, 0, 0.95]
    crank = [0.0, 0, 0.32]
    for a, b in ((rear, seat), (seat, crank), (crank, rear), (crank, head), (seat, head), (head, front)):
        parts.append(bar(a, b, 0.04, color))
    parts.append(box([seat[0] - 0.12, -0.07, 0.85], [seat[0] + 0.1, 0.07, 0.9], TYRE))
    parts.append(bar([head[0], -W / 2, 1.0], [head[0], W / 2, 1.0], 0.035, METAL))
    if rider:
        shirt, trousers, skin = rider
        parts.append(box([seat[0] - 0.1, -0.15, 0.9], [seat[0] + 0.08, 0.15, 1.0], trousers))  # hips
        for side in (-1, 1):
            parts.append(bar([seat[0], side * 0.1, 0.92], [crank[0] + 0.05, side * 0.12, 0.3], 0.11, trousers))
            parts.append(bar([seat[0] + 0.1, side * 0.2, 1.3], [head[0], side * 0.25, 1.0], 0.07, shirt))
        parts.append(bar([seat[0], 0, 0.95], [seat[0] + 0.18, 0, 1.45], 0.34, shirt))  # leaning torso
        parts.append(sphere([seat[0] + 0.25, 0, 1.58], 0.11, skin))
    return parts


def _motorcycle(L, W, H, color, rider) -> list[Mesh]:
    r = 0.31
    parts = []
    rear, front = [-L / 2 + r, 0, r], [L / 2 - r, 0, r]
    for c in (rear, front):
        parts.append(ring(c, "y", r, r - 0.12, 0.13, TYRE, segments=14))
    parts.append(box([-0.25 * L, -0.16, 0.3], [0.2 * L, 0.16, 0.62], METAL, 0.2))  # engine
    parts.append(frustum_xz(-0.05 * L, 0.22 * L, 0.17, 0.12, 0.62, 0.85, 0.0, 0.18 * L, color, 0.4))  # tank
    parts.append(box([-0.38 * L, -0.15, 0.62], [-0.05 * L, 0.15, 0.78], TYRE, 0.05))  # seat
    parts.append(bar(front, [0.3 * L, 0, 1.0], 0.06, METAL))  # fork
    parts.append(bar([0.3 * L, -W / 2, 1.02], [0.3 * L, W / 2, 1.02], 0.04, METAL))  # handlebar
    if rider:
        shirt, trousers, skin = rider
        for side in (-1, 1):
            parts.append(bar([-0.2 * L, side * 0.15, 0.8], [0.05 * L, side * 0.2, 0.3], 0.12, trousers))
            parts.append(bar([-0.15 * L, side * 0.22, 1.3], [0.3 * L, side * 0.3, 1.02], 0.08, shirt))
        parts.append(bar([-0.22 * L, 0, 0.8], [-0.12 * L, 0, 1.35], 0.36, shirt))
        parts.append(sphere([-0.1 * L, 0, 1.5], 0.14, (20, 20, 20), 0.4))  # helmet
    return parts


def _traffic_cone(L, W, H) -> list[Mesh]:
    rb = 0.42 * min(L, W)
    parts = [box([-L / 2, -W / 2, 0.0], [L / 2, W / 2, 0.04], (30, 30, 30), 0.1)]
    z = [0.04, 0.45 * H, 0.7 * H, H]
    radius = lambda zz: rb + (0.03 - rb) * (zz - z[0]) / (z[-1] - z[0])  # noqa: E731
    for (z0, z1), col, refl in zip(zip(z[:-1], z[1:]), (CONE_ORANGE, WHITE, CONE_ORANGE), (0.5, 0.95, 0.5)):
        parts.append(cylinder([0, 0, (z0 + z1) / 2], "z", radius(z0), z1 - z0, col, refl, 12, radius_end=radius(z1)))
    return parts


def _barrier(L, W, H, concrete: bool) -> list[Mesh]:
    if concrete:
        return [
            box([-L / 2, -W / 2, 0.0], [L / 2, W / 2, 0.2 * H], (170, 170, 165), 0.3),
            frustum_xz(-L / 2, L / 2, W / 2, W / 2, 0.2 * H, H, -0.3 * L, 0.3 * L, (170, 170, 165), 0.3),
        ]
    parts = []
    edges = np.linspace(-W / 2, W / 2, 5)
    for k, (y0, y1) in enumerate(zip(edges[:-1], edges[1:])):  # red/white plastic segments
        col = (200, 30, 30) if k % 2 == 0 else WHITE
        parts.append(box([-L / 2, y0, 0.0], [L / 2, y1, H], col, 0.6))
    return parts


def _stroller(L, W, H, color) -> list[Mesh]:
    parts = []
    for x in (-0.35 * L, 0.35 * L):
        for side in (-1, 1):
            parts.append(cylinder([x, side * (W / 2 - 0.04), 0.09], "y", 0.09, 0.05, TYRE, 0.05, 10))
    parts.append(box([-0.3 * L, -0.4 * W, 0.3], [0.35 * L, 0.4 * W, 0.6], color, 0.3))  # basket / seat
    parts.append(frustum_xz(-0.3 * L, 0.05 * L, 0.42 * W, 0.38 * W, 0.6, 0.95 * H, -0.35 * L, -0.1 * L, color, 0.3))
    for side in (-1, 1):
        parts.append(bar([-0.3 * L, side * 0.35 * W, 0.35], [-L / 2 + 0.03, side * 0.35 * W, H - 0.03], 0.03, METAL))
        parts.append(bar([-0.35 * L, side * 0.4 * W, 0.1], [0.35 * L, side * 0.4 * W, 0.3], 0.03, METAL))
    parts.append(bar([-L / 2 + 0.03, -0.4 * W, H - 0.03], [-L / 2 + 0.03, 0.4 * W, H - 0.03], 0.04, TYRE))
    return parts


def _wheelchair(L, W, H, color, occupant) -> list[Mesh]:
    parts = []
    for side in (-1, 1):
        parts.append(ring([-0.15 * L, side * (W / 2 - 0.03), 0.3], "y", 0.3, 0.26, 0.04, TYRE))
        parts.append(cylinder([0.38 * L, side * 0.35 * W, 0.07], "y", 0.07, 0.04, TYRE, 0.05, 10))
        parts.append(bar([0.38 * L, side * 0.35 * W, 0.1], [0.1 * L, side * 0.38 * W, 0.5], 0.03, METAL))
    parts.append(box([-0.25 * L, -0.38 * W, 0.45], [0.15 * L, 0.38 * W, 0.5], color, 0.3))  # seat
    parts.append(box([-0.3 * L, -0.38 * W, 0.5], [-0.25 * L, 0.38 * W, 0.95], color, 0.3))  # backrest
    parts.append(box([0.3 * L, -0.3 * W, 0.08], [0.45 * L, 0.3 * W, 0.12], METAL, 0.2))  # footrest
    shirt, trousers, skin = occupant
    parts += _person(-0.18 * L, H, shirt, trousers, skin, seated=True)
    return parts


def fit_to_box(mesh: Mesh, length: float, width: float, height: float) -> Mesh:
    """Return the mesh scaled per axis so its bounds are [-l/2, l/2] x [-w/2, w/2] x [0, h]."""
    lo, hi = mesh.bounds()
    target_lo = np.array([-length / 2, -width / 2, 0.0])
    scale = np.array([length, width, height]) / np.maximum(hi - lo, 1e-9)
    return Mesh((mesh.vertices - lo) * scale + target_lo, mesh.triangles, mesh.colors, mesh.reflectivity)


def build_object_mesh(name: str, wlh: np.ndarray, style: dict, margin: float) -> Mesh:
    """Return the mesh of a class-`name` object of box size `wlh` in its bottom-centred frame.

    Args:
        name: class name (see `ovrecon.synth.catalog.CLASS_SPECS`).
        wlh: [3] annotation box size; the mesh fills it less `margin` (see the module docstring).
        style: per-object appearance drawn by the world generator: ``color`` (RGB),
            ``person`` ((shirt, trousers, skin) colours), ``rider`` (bool), ``variant`` (int),
            ``stride`` (fraction of the length between the feet of a walking person).
        margin: metres between the mesh and the box on the sides and the top.
    """
    w, l, h = (float(v) for v in wlh)
    L, W, H = l - 2 * margin, w - 2 * margin, h - margin
    if min(L, W, H) <= 0:
        raise InvalidValueError(f"{name}: box {list(wlh)} is smaller than twice the margin {margin}")
    color = tuple(style.get("color", (128, 128, 128)))
    person = style.get("person", (CLOTHES[0], CLOTHES[2], SKIN[0]))
    rider = person if style.get("rider") else None
    builders = {
        "car": lambda: _car(L, W, H, color),
        "truck": lambda: _truck(L, W, H, color),
        "bus": lambda: _bus(L, W, H, color),
        "trailer": lambda: _trailer(L, W, H, color),
        "construction_vehicle": lambda: _construction(L, W, H, CONSTRUCTION_YELLOW),
        "pedestrian": lambda: _pedestrian(L, W, H, (*person, style.get("stride", 0.0))),
        "bicycle": lambda: _bicycle(L, W, H, color, rider),
        "motorcycle": lambda: _motorcycle(L, W, H, color, rider),
        "traffic_cone": lambda: _traffic_cone(L, W, H),
        "barrier": lambda: _barrier(L, W, H, concrete=style.get("variant", 0) == 1),
        "stroller": lambda: _stroller(L, W, H, color),
        "wheelchair": lambda: _wheelchair(L, W, H, color, person),
    }
    if name not in builders:
        raise InvalidValueError(f"unknown object class '{name}'; choose from {', '.join(builders)}")
    return fit_to_box(concatenate(builders[name]()), L, W, H)
