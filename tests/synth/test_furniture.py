"""Street furniture and car parks: placed clear of everything, car rows as real car parks pack them,
hedges rough and panels smooth to the LiDAR, and clutter 0 the bare street of before."""

from __future__ import annotations

import numpy as np
import pytest

from ovrecon.errors import ConfigError
from ovrecon.proposals.shape import ShapePrior
from ovrecon.synth import SynthConfig
from ovrecon.synth.furniture import FURNITURE_KINDS, Furniture
from ovrecon.synth.generate import scene_world
from ovrecon.synth.world import _footprint_half


def _config(seed, clutter=1.0):
    return SynthConfig(samples=10, sweeps=9, seed=seed, clutter=clutter, sensors=False)


def _with_car_park():
    for seed in range(40):
        world = scene_world(_config(seed), 0)
        if world.car_park is not None:
            return world
    raise AssertionError("no car park in 40 seeds")  # chance 0.5 per scene


@pytest.fixture(scope="module")
def park_world():
    return _with_car_park()


def _rects(world, t):
    out = []
    for o in world.objects:
        c = o.center(t)
        hs, hd = _footprint_half(o.wlh, o.yaw)
        out.append((c[0] - hs, c[0] + hs, c[1] - hd, c[1] + hd))
    return np.array(out)


def test_clutter_zero_is_the_bare_street_object_for_object():
    bare, cluttered = scene_world(_config(3, 0.0), 0), scene_world(_config(3), 0)
    assert bare.furniture == () and bare.car_park is None
    assert cluttered.furniture
    # The street itself and the ego come from the same stream either way.
    assert bare.poles == cluttered.poles and bare.trees == cluttered.trees
    assert bare.ego == cluttered.ego
    again = scene_world(_config(3), 0)
    assert again.furniture == cluttered.furniture  # deterministic


def test_objects_keep_clear_of_the_furniture(park_world):
    furniture = np.array([p.footprint() for p in park_world.furniture])
    for t in np.linspace(-0.45, 4.5, 12):
        r = _rects(park_world, t)
        overlap = (r[:, None, 0] < furniture[None, :, 1]) & (furniture[None, :, 0] < r[:, None, 1]) & \
                  (r[:, None, 2] < furniture[None, :, 3]) & (furniture[None, :, 2] < r[:, None, 3])
        assert not overlap.any(), t


def test_a_car_park_holds_tight_rows_of_cars_across_the_street(park_world):
    park = park_world.car_park
    lay = park_world.layout
    rows = [o for o in park_world.objects if abs(o.d) > lay.building_line]
    assert len(rows) >= 4 and {o.name for o in rows} == {"car"}
    for o in rows:
        assert abs(np.cos(o.yaw)) < 0.2  # across the street direction
        assert o.velocity == 0 and "vehicle.parked" in o.attributes
        assert park.s0 <= o.s0 <= park.s1 and np.sign(o.d) == park.side
    # Neighbours in a row stand a few decimetres apart: closer than DBSCAN's 0.7 m for many.
    gaps = []
    for row_d in {round(abs(o.d)) for o in rows}:
        row = sorted((o for o in rows if round(abs(o.d)) == row_d), key=lambda o: o.s0)
        for a, b in zip(row, row[1:]):
            gap = (b.s0 - b.wlh[0] / 2) - (a.s0 + a.wlh[0] / 2)
            if gap < 2.0:  # neighbours, not across an empty bay
                gaps.append(gap)
    assert gaps and min(gaps) > 0.1 and np.median(gaps) < 1.0
    kinds = {p.kind for p in park_world.furniture}
    assert {"gate", "booth"} <= kinds and kinds & {"fence", "railing"}
    # The buildings it replaces are gone: no facade between the building line and the lot's back.
    for b in park_world.buildings:
        if np.sign(b[2] + b[3]) == park.side and b[0] < park.s1 and park.s0 < b[1]:
            assert min(abs(b[2]), abs(b[3])) >= lay.building_line + park.depth - 1e-9


def _ring_roughness(piece: Furniture, distance: float = 15.0) -> float:
    """`ring_roughness` of one horizontal fan of rays (0.33 deg apart, as the LiDAR's azimuth steps)
    from `distance` m in front of the piece's long face: median |range - interpolated range|."""
    import open3d as o3d

    mesh = piece.mesh()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(mesh.vertices.astype(np.float32), mesh.triangles.astype(np.uint32))
    half = np.arctan((piece.length / 2 - 0.3) / distance)
    angles = np.arange(-half, half, np.radians(360 / 1090))
    origin = np.array([piece.s, piece.d - piece.width / 2 - distance, piece.z_bottom + 0.6 * piece.height])
    directions = np.c_[np.sin(angles), np.cos(angles), np.zeros_like(angles)]
    rays = np.c_[np.tile(origin, (len(angles), 1)), directions].astype(np.float32)
    r = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    assert np.isfinite(r).all() and len(r) > 20
    return float(np.median(np.abs(r[1:-1] - (r[:-2] + r[2:]) / 2)))


def test_a_hedge_scatters_returns_and_a_fence_does_not():
    hedge = Furniture("hedge", 0.0, 10.0, 8.0, 0.9, 1.4, 0.15, seed=1)
    fence = Furniture("fence", 0.0, 10.0, 8.0, 0.1, 1.4, 0.15)
    assert _ring_roughness(hedge) > ShapePrior().rough_surface  # foliage to the shape model
    assert _ring_roughness(fence) < 0.005


@pytest.mark.parametrize("kind", FURNITURE_KINDS)
def test_every_piece_stays_inside_its_footprint(kind):
    piece = Furniture(kind, 5.0, -12.0, 4.0, 1.5, 2.5, 0.15, seed=1)
    lo, hi = piece.mesh().bounds()
    s0, s1, d0, d1 = piece.footprint()
    tolerance = 0.2  # leaf clumps and a shelter's roof overhang the footprint by up to this
    assert lo[0] >= s0 - tolerance and hi[0] <= s1 + tolerance
    assert lo[1] >= d0 - tolerance and hi[1] <= d1 + tolerance
    assert lo[2] >= 0.15 - 1e-9 and hi[2] <= 0.15 + 2.5 + 1e-9


def test_clutter_outside_its_range_is_refused():
    with pytest.raises(ConfigError, match=r"clutter must be in \[0, 4\], got -1"):
        SynthConfig(clutter=-1)
    assert SynthConfig.from_dict({**SynthConfig().to_dict(), "clutter": 0.5}).clutter == 0.5
