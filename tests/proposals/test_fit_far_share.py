"""scripts/fit_shape_prior.py: the far share (where a class's views leave the unseen rest of its
footprint), the visibility by ray angle, and --update of single fields."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from ovrecon.geometry.box import Box3D

_SPEC = importlib.util.spec_from_file_location("fit_shape_prior",
                                               Path(__file__).parents[2] / "scripts" / "fit_shape_prior.py")
fit = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(fit)


def _views(kind: str, n: int = 40, seed: int = 0):
    """Spans and GT wlh of `n` bicycles (0.6 x 1.7 m) at random places and headings, seen by a
    sensor at the origin: along their wheels' plane ("plane"), as a solid body's near faces
    ("face"), or as 0.4 m pieces of the wheels' plane ("fragment")."""
    rng = np.random.default_rng(seed)
    spans, wlh = [], []
    for _ in range(n):
        center = rng.uniform(5, 30, 2) * rng.choice([-1, 1], 2)
        box = Box3D.from_yaw([*center, 0.6], [0.6, 1.7, 1.2], rng.uniform(-np.pi, np.pi), "ego")
        e1 = np.array([np.cos(box.yaw), np.sin(box.yaw)])
        e2 = np.array([-e1[1], e1[0]])
        u = rng.uniform(-0.2, 0.2, 60) if kind == "fragment" else rng.uniform(-0.8, 0.8, 60)
        if kind in ("plane", "fragment"):
            v = rng.normal(0.0, 0.01, 60)
        else:  # the near long face, 5 cm deep
            near = -np.sign(e2 @ center) * 0.3
            v = near + np.sign(-near) * rng.uniform(0, 0.05, 60)
        points = np.c_[center + np.outer(u, e1) + np.outer(v, e2), np.full(60, 0.6)]
        spans.append(fit._spans(points, box, np.zeros(2)))
        wlh.append(box.wlh)
    return spans, wlh


def test_spans_measure_along_the_box_axes_away_from_the_sensor():
    box = Box3D.from_yaw([10.0, -2.0, 0.5], [2.0, 4.0, 1.5], 0.0, "ego")  # away from the sensor: +x, -y
    points = np.array([[9.0, -2.5, 0.5], [11.5, -1.2, 0.5]])
    assert fit._spans(points, box, np.zeros(2)) == pytest.approx((-1.0, 1.5, -0.8, 0.5))


def test_the_far_share_of_views_along_the_wheels_plane_is_a_half():
    spans, wlh = _views("plane")
    share_w, share_l = fit.fit_far_share(spans, wlh, (0.87, 0.94))
    assert share_w == pytest.approx(0.5, abs=0.05)
    assert share_l == 1.0  # no view leaves 2 % of the length unseen: nothing to fit, all away


def test_the_far_share_of_near_faces_is_one_and_fragments_do_not_count():
    spans, wlh = _views("face")
    assert fit.fit_far_share(spans, wlh, (1.0, 1.0))[0] == pytest.approx(1.0, abs=0.05)
    pieces, piece_wlh = _views("fragment", n=60, seed=1)  # centred in the width: 0.5 if they counted
    assert fit.fit_far_share(spans + pieces, wlh + piece_wlh, (1.0, 1.0))[0] == pytest.approx(1.0, abs=0.05)
    assert fit.fit_far_share(pieces, piece_wlh, (1.0, 1.0)) == [1.0, 1.0]


def test_full_by_ray_angle_counts_views_that_span_each_extent_per_angle_bin():
    # 40 cars seen end-on (ray angle 5 deg): whole width, 0.5 m of length; 40 side-on (85 deg):
    # whole length, 0.3 m of width; 10 bicycles, too few for a table of their own
    end_on = ((-0.25, 0.25, -0.95, 0.95), (1.9, 4.6, 1.6), 5.0)
    side_on = ((-2.3, 2.3, -0.15, 0.15), (1.9, 4.6, 1.6), 85.0)
    bike = ((-0.85, 0.85, -0.3, 0.3), (0.6, 1.7, 1.2), 45.0)
    table = fit.fit_full_by_ray_angle({"car": [end_on] * 40 + [side_on] * 40, "bicycle": [bike] * 10},
                                      {"car": (1.0, 1.0)})
    assert set(table) == {"objects", "car"}
    length, width = (np.array(a) for a in table["car"])
    pooled_len, pooled_wid = (np.array(a) for a in table["objects"])
    s = fit.RAY_SMOOTHING
    assert length[0] == pytest.approx((0 + s * pooled_len[0]) / (40 + s), abs=1e-3)
    assert length[5] == pytest.approx((40 + s * pooled_len[5]) / (40 + s), abs=1e-3)
    assert width[0] == pytest.approx((40 + s * pooled_wid[0]) / (40 + s), abs=1e-3)
    assert width[5] < 0.1 and length[0] < 0.1
    assert pooled_len[3] == pytest.approx((10 + 0.5) / (10 + 1), abs=1e-3)  # the bicycles at 45 deg, whole
    assert pooled_len[1] == pytest.approx(0.5)  # no view: half a pseudo-view each way


def test_update_refits_the_named_fields_and_keeps_the_rest(tmp_path):
    import yaml

    prior = tmp_path / "prior.yaml"
    prior.write_text("# fitted by hand\nversion: 1\nbackground_prior: 0.4\nfar_share: {car: [1.0, 1.0]}\n")
    result = {"background_prior": 0.9, "far_share": {"car": [0.6, 0.7]}, "source": "x"}
    text = fit._updated(prior, result, ["far_share"], "synth-seed1 (--sweeps 1)")
    assert yaml.safe_load(text) == {"version": 1, "background_prior": 0.4, "far_share": {"car": [0.6, 0.7]}}
    assert text.startswith("# fitted by hand\n# far_share refitted by --update from synth-seed1 (--sweeps 1).\n")
    with pytest.raises(SystemExit, match="--fields: not fitted by this script: colour"):
        fit._updated(prior, result, ["colour"], "x")
