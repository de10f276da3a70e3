"""Scene model: LiDAR initialisation (denser in boxes), density control, opacity reset."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from ovrecon.geometry import Box3D  # noqa: E402
from ovrecon.splat.model import DensifyConfig, GaussianModel, InitConfig, voxel_downsample  # noqa: E402


def _points():
    rng = np.random.default_rng(0)
    ground = np.c_[rng.uniform(-20, 20, (4000, 2)), np.zeros(4000)]
    car = rng.uniform([4, -1, 0.2], [8, 1, 1.6], (2000, 3))
    return np.r_[ground, car], Box3D.from_yaw([6, 0, 0.9], [2.0, 4.0, 1.4], 0.0, "ego")


def test_init_is_denser_inside_boxes():
    pts, box = _points()
    model = GaussianModel.from_points(pts, np.full((len(pts), 3), 0.5), [box], InitConfig(voxel=1.0, object_voxel=0.25))
    obj = model.is_object.numpy()
    means = model.params["means"].detach().numpy()
    assert box.contains(means[obj], 0.2).all()
    density_obj = obj.sum() / box.volume
    density_bg = (~obj).sum() / (40 * 40 * 1.0)
    assert density_obj > 10 * density_bg
    assert float(torch.sigmoid(model.params["opacity_logits"].detach()).mean()) == pytest.approx(0.1, rel=1e-5)
    assert len(voxel_downsample(np.array([[0.1, 0.1, 0.1], [0.2, 0.2, 0.2], [1.5, 0, 0]]), 1.0)) == 2


def test_densify_clone_split_prune_and_reset():
    n = 4
    means = np.zeros((n, 3))
    log_scales = np.log(np.array([[0.001] * 3, [0.5] * 3, [0.001] * 3, [0.001] * 3]))
    logits = np.array([0.0, 0.0, 0.0, math.log(0.001 / 0.999)])  # the last one is faint
    model = GaussianModel(means, np.tile([1.0, 0, 0, 0], (n, 1)), log_scales, logits, np.zeros((n, 3)),
                          [True, False, False, False], scene_scale=1.0)
    model.grad2d = torch.tensor([1.0, 1.0, 0.0, 0.0])
    model.count = torch.ones(n)
    counts = model.densify_and_prune(DensifyConfig(), step=600)
    assert counts == {"cloned": 1, "split": 1, "pruned": 1, "total": 5}
    assert int(model.is_object.sum()) == 2  # the clone inherits "object"
    scales = torch.exp(model.params["log_scales"]).max(1).values.detach().numpy()
    np.testing.assert_allclose(sorted(scales)[-2:], [0.5 / 1.6] * 2, rtol=1e-5)
    model.reset_opacity(DensifyConfig())
    assert float(torch.sigmoid(model.params["opacity_logits"].detach()).max()) == pytest.approx(0.01, rel=1e-4)


def test_scaled_schedule():
    d = DensifyConfig().scaled_to(300)
    assert (d.refine_start_iter, d.refine_stop_iter, d.refine_every, d.reset_every) == (5, 150, 10, 100)
