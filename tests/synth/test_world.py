"""World generation: meshes fit their boxes, objects keep apart, tracks are consistent, bad config is refused."""

from __future__ import annotations

import numpy as np
import pytest

from ovrecon.errors import ConfigError, InvalidValueError
from ovrecon.synth import SYNTH_CLASSES, SynthConfig
from ovrecon.synth.catalog import CLASS_SPECS
from ovrecon.synth.meshes import build_object_mesh
from ovrecon.synth.world import _footprint_half, generate_world


@pytest.fixture(scope="module")
def world():
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([5, 0, 0])))
    return generate_world(rng, SYNTH_CLASSES, duration=4.5, t_first=-0.45, annotation_range=60.0)


@pytest.mark.parametrize("name", SYNTH_CLASSES)
def test_mesh_fills_its_box_less_the_margin(name):
    wlh = np.array(CLASS_SPECS[name].wlh_mean)
    mesh = build_object_mesh(name, wlh, {"rider": True}, margin=0.05)
    lo, hi = mesh.bounds()
    w, l, h = wlh
    np.testing.assert_allclose(lo, [-l / 2 + 0.05, -w / 2 + 0.05, 0.0], atol=1e-9)
    np.testing.assert_allclose(hi, [l / 2 - 0.05, w / 2 - 0.05, h - 0.05], atol=1e-9)
    assert mesh.num_triangles >= 24  # more than a bare cuboid
    assert mesh.colors.dtype == np.uint8 and mesh.reflectivity.shape == (mesh.num_triangles,)


def test_mesh_errors_name_the_problem():
    with pytest.raises(InvalidValueError, match="unknown object class 'unicorn'"):
        build_object_mesh("unicorn", np.ones(3), {}, 0.05)
    with pytest.raises(InvalidValueError, match="car: box .* is smaller than twice the margin 0.3"):
        build_object_mesh("car", np.array([0.5, 4.0, 1.5]), {}, 0.3)


def test_every_class_is_present_and_sizes_are_plausible(world):
    names = [o.name for o in world.objects]
    assert set(names) == set(SYNTH_CLASSES)
    for name in ("car", "pedestrian"):
        wlh = np.array([o.wlh for o in world.objects if o.name == name])
        mean, std = np.array(CLASS_SPECS[name].wlh_mean), np.array(CLASS_SPECS[name].wlh_std)
        assert (np.abs(wlh - mean) <= 2 * std + 1e-9).all()
    bus = next(o for o in world.objects if o.name == "bus")
    ped = next(o for o in world.objects if o.name == "pedestrian")
    assert bus.wlh[1] > 9 and bus.wlh[2] > 3 and ped.wlh[2] > 2 * ped.wlh[0]


def test_objects_never_overlap_and_tracks_are_linear(world):
    for t in np.linspace(-0.45, 4.5, 12):
        rects = []
        for o in world.objects:
            c = o.center(t)
            hs, hd = _footprint_half(o.wlh, o.yaw)
            rects.append((c[0] - hs, c[0] + hs, c[1] - hd, c[1] + hd))
        r = np.array(rects)
        overlap = (r[:, None, 0] < r[None, :, 1]) & (r[None, :, 0] < r[:, None, 1]) & \
                  (r[:, None, 2] < r[None, :, 3]) & (r[None, :, 2] < r[:, None, 3])
        np.fill_diagonal(overlap, False)
        assert not overlap.any(), t
    mover = next(o for o in world.objects if abs(o.velocity) > 1)
    np.testing.assert_allclose(mover.center(1.0) - mover.center(0.5), [mover.velocity * 0.5, 0, 0])
    assert "vehicle.moving" in mover.attributes or "pedestrian.moving" in mover.attributes or \
        "cycle.with_rider" in mover.attributes


def test_ego_trajectory_is_smooth(world):
    t = np.linspace(0, 4.5, 91)
    s, yaw = world.ego.s(t), world.ego.yaw(t)
    assert (np.diff(s) >= 0).all()
    assert np.abs(np.diff(yaw)).max() < 0.01


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"image_width": 0, "image_height": 0}, "image size must be positive, got 0x0"),
        ({"classes": ("car", "dragon")}, "unknown class(es) dragon; choose from car, truck"),
        ({"sweeps": 12}, "sweeps must be in 0..9"),
        ({"version": "mini"}, "version must look like v1.0-<split>, got 'mini'"),
    ],
)
def test_config_errors(kwargs, message):
    with pytest.raises(ConfigError) as info:
        SynthConfig(**kwargs)
    assert message in str(info.value)


def test_config_round_trip():
    config = SynthConfig(samples=3, classes=("car", "bus"), seed=4)
    assert SynthConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ConfigError, match="unknown key"):
        SynthConfig.from_dict({"samples": 3, "colour": 1})
