"""The tile rasterizer against the dense reference: values, gradients, cut-offs, conventions, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from conftest import front_camera, random_gaussians  # noqa: E402

from ovrecon.errors import InvalidValueError, ShapeError  # noqa: E402
from ovrecon.geometry import BEVGrid  # noqa: E402
from ovrecon.splat.projection import BEVCamera, quat_scale_to_covariance  # noqa: E402
from ovrecon.splat.rasterize import (  # noqa: E402
    RasterConfig, rasterize, rasterize_bev, rasterize_dense, rasterize_views,
)

OUTPUTS = ("features", "depth", "alpha", "top1_weight")


def assert_same_render(fast, dense, atol=1e-10):
    for name in OUTPUTS:
        np.testing.assert_allclose(getattr(fast, name).detach().numpy(), getattr(dense, name).detach().numpy(),
                                   atol=atol, err_msg=name)
    np.testing.assert_array_equal(fast.top1_index.numpy(), dense.top1_index.numpy())


@pytest.mark.parametrize("chunk_elements", [1 << 21, 3000])
def test_fast_matches_dense_values(camera, chunk_elements):
    params = random_gaussians(80, seed=1)
    fast = rasterize(*params, camera, RasterConfig(chunk_elements=chunk_elements))
    dense = rasterize_dense(*params, camera)
    assert fast.features.shape == (40, 48, 3) and fast.depth.shape == (40, 48)
    assert float(dense.alpha.max()) > 0.5  # the scene actually covers pixels
    assert_same_render(fast, dense)


def test_fast_matches_dense_with_partial_tiles_and_large_splats():
    cam = front_camera(width=37, height=21, f=30.0)  # 16-px tiles do not divide the image
    params = random_gaussians(40, seed=2, log_scale=(-2.0, 0.5), dim=5)
    assert_same_render(rasterize(*params, cam), rasterize_dense(*params, cam))


def test_fast_matches_dense_gradients(camera):
    params = random_gaussians(50, seed=3)
    weights = [torch.rand(40, 48, 3, dtype=torch.float64), torch.rand(40, 48, dtype=torch.float64),
               torch.rand(40, 48, dtype=torch.float64)]

    def grads(fn):
        leaves = [p.clone().requires_grad_() for p in params]
        out = fn(*leaves, camera)
        loss = (out.features * weights[0]).sum() + (out.depth * weights[1]).sum() + (out.alpha * weights[2]).sum()
        return torch.autograd.grad(loss, leaves)

    for name, g_fast, g_dense in zip(("means", "quats", "log_scales", "opacity_logits", "features"),
                                     grads(rasterize), grads(rasterize_dense)):
        assert float(g_dense.abs().max()) > 0, name
        np.testing.assert_allclose(g_fast.numpy(), g_dense.numpy(), rtol=1e-8, atol=1e-9, err_msg=name)


def _gradcheck(render, params):
    def fn(*leaves):
        out = render(*leaves)
        return out.features, out.depth, out.alpha

    leaves = tuple(p.clone().requires_grad_() for p in params)
    # full Jacobians (every output pixel), float64, finite differences against the hand-written backward
    assert torch.autograd.gradcheck(fn, leaves, eps=1e-6, atol=1e-5, rtol=1e-4)


def test_gradcheck_pinhole_all_parameters():
    cam = front_camera(width=12, height=10, f=10.0)
    params = random_gaussians(4, seed=4, depth=(3.0, 6.0), spread=(3.0, 3.0), log_scale=(-1.5, -0.8))
    _gradcheck(lambda *p: rasterize(*p, cam, RasterConfig(tile_size=8)), params)


def test_gradcheck_bev_all_parameters():
    bev = BEVCamera(half_extent=2.5, resolution=0.5)
    params = list(random_gaussians(4, seed=5, depth=(-1.5, 1.5), spread=(3.0, 2.0), log_scale=(-1.0, -0.3)))
    _gradcheck(lambda *p: rasterize_bev(*p, bev, RasterConfig(tile_size=8)), params)


def test_bev_matches_dense_and_axes():
    params = list(random_gaussians(60, seed=6, depth=(-40.0, 40.0), spread=(80.0, 3.0), log_scale=(-1.0, 0.5)))
    assert_same_render(rasterize_bev(*params, BEVGrid()), rasterize_dense(*params, BEVGrid()))
    # One small Gaussian at x = 10.25 (front), y = 5.25 (left): cell (row 79, col 89).
    one = [torch.tensor([[10.25, 5.25, 1.0]], dtype=torch.float64), torch.tensor([[1.0, 0, 0, 0]], dtype=torch.float64),
           torch.full((1, 3), math.log(0.2), dtype=torch.float64), torch.tensor([3.0], dtype=torch.float64),
           torch.ones(1, 1, dtype=torch.float64)]
    out = rasterize_bev(*one, BEVGrid())
    assert out.alpha.shape == (200, 200)
    assert np.unravel_index(int(out.alpha.argmax()), (200, 200)) == (79, 89)
    assert float(out.depth[79, 89] / out.alpha[79, 89]) == pytest.approx(10.0 - 1.0)


def test_bev_marginalises_z_with_xy_block():
    # A Gaussian elongated along ego x covers more rows than columns; its z extent is irrelevant.
    quat = torch.tensor([[1.0, 0, 0, 0]], dtype=torch.float64)
    mean = torch.tensor([[0.25, 0.25, 0.0]], dtype=torch.float64)
    base = [mean, quat, None, torch.tensor([5.0], dtype=torch.float64), torch.ones(1, 1, dtype=torch.float64)]
    long_x = rasterize_bev(*[torch.log(torch.tensor([[2.0, 0.5, 0.5]], dtype=torch.float64)) if p is None else p for p in base])
    tall_z = rasterize_bev(*[torch.log(torch.tensor([[2.0, 0.5, 30.0]], dtype=torch.float64)) if p is None else p for p in base])
    occupied = long_x.alpha > 0.5
    rows, cols = np.nonzero(occupied.numpy())
    assert np.ptp(rows) > 2 * np.ptp(cols)
    np.testing.assert_allclose(long_x.alpha.numpy(), tall_z.alpha.numpy(), atol=1e-12)


def test_pinhole_centre_projects_to_principal_point(camera):
    g = [torch.tensor([[5.0, 0.0, 0.0]], dtype=torch.float64), torch.tensor([[1.0, 0, 0, 0]], dtype=torch.float64),
         torch.full((1, 3), math.log(0.05), dtype=torch.float64), torch.tensor([4.0], dtype=torch.float64),
         torch.ones(1, 1, dtype=torch.float64)]
    out = rasterize(*g, camera)
    # principal point (24, 20) is the corner of pixels (19..20, 23..24): four equal maxima around it
    a = out.alpha.numpy()
    assert a[19, 23] == pytest.approx(a[20, 24]) and a[19, 23] == pytest.approx(a.max())
    assert float(out.depth[19, 23] / out.alpha[19, 23]) == pytest.approx(5.0)


def test_cutoffs_alpha_clamp_transmittance_stop_and_skip(camera):
    n = 6  # coincident opaque Gaussians, one behind the other
    means = torch.tensor([[4.0 + 0.5 * k, 0.0, 0.0] for k in range(n)], dtype=torch.float64)
    quats = torch.tensor([[1.0, 0, 0, 0]] * n, dtype=torch.float64)
    log_scales = torch.full((n, 3), math.log(0.5), dtype=torch.float64)
    logits = torch.full((n,), math.log(0.95 / 0.05), dtype=torch.float64)  # opacity 0.95
    feats = torch.eye(n, dtype=torch.float64)
    out = rasterize(means, quats, log_scales, logits, feats, camera)
    # near the centre G ~ 1: alpha 0.95 each; T after 3 = 1.25e-4 >= 1e-4, after 4 < 1e-4 -> 3 used
    f = out.features[19, 23].numpy()
    assert f[3:].tolist() == [0.0, 0.0, 0.0]
    assert (f[:3] > 0).all()  # one-hot features: f[k] is w_k
    assert float(out.alpha[19, 23]) == pytest.approx(float(f.sum()))
    assert int(out.top1_index[19, 23]) == 0
    # opacity above 0.99 is clamped: one Gaussian gives alpha 0.99 at its peak at most
    clamp = rasterize(means[:1], quats[:1], log_scales[:1], torch.tensor([20.0], dtype=torch.float64), feats[:1, :1], camera)
    assert float(clamp.alpha.max()) == pytest.approx(0.99)
    # opacity below 1/255 never contributes
    faint = rasterize(means[:1], quats[:1], log_scales[:1], torch.tensor([math.log(0.003 / 0.997)], dtype=torch.float64),
                      feats[:1, :1], camera)
    assert float(faint.alpha.abs().max()) == 0.0 and not bool(faint.visible.any())


def test_transmittance_stop_value(camera):
    # One huge flat Gaussian per depth so G = 1 at the centre pixel: alpha = opacity exactly.
    n = 5
    means = torch.tensor([[4.0 + k, 0.0, 0.0] for k in range(n)], dtype=torch.float64)
    quats = torch.tensor([[1.0, 0, 0, 0]] * n, dtype=torch.float64)
    log_scales = torch.full((n, 3), math.log(50.0), dtype=torch.float64)
    logits = torch.full((n,), math.log(0.95 / 0.05), dtype=torch.float64)
    out = rasterize(means, quats, log_scales, logits, torch.ones(n, 1, dtype=torch.float64), camera)
    a = float(out.alpha[19, 23])
    assert 1 - a == pytest.approx(0.05 ** 3, rel=1e-3)  # the fourth would leave T < 1e-4
    assert float(out.top1_weight[19, 23]) == pytest.approx(0.95, rel=1e-3)


def test_views_batch_equals_single_views():
    cams = [front_camera(name="CAM_FRONT"), front_camera(f=25.0, name="CAM_WIDE")]
    params = random_gaussians(40, seed=7)
    batched = rasterize_views(*params, cams)
    for i, cam in enumerate(cams):
        single = rasterize(*params, cam)
        assert_same_render(batched.view(i), single, atol=1e-12)


def test_means2d_gradient_is_retained(camera):
    leaves = [p.clone().requires_grad_() for p in random_gaussians(30, seed=8, dtype=torch.float32)]
    out = rasterize_views(*leaves, [camera])
    out.alpha.sum().backward()
    assert out.means2d.grad is not None and out.means2d.grad.shape == (1, 30, 2)
    assert float(out.means2d.grad[0][out.visible[0]].abs().sum()) > 0


def test_max_per_tile_keeps_the_nearest(camera):
    params = random_gaussians(80, seed=9)
    capped = rasterize(*params, camera, RasterConfig(max_per_tile=2))
    exact = rasterize(*params, camera)
    assert float(capped.alpha.sum()) < float(exact.alpha.sum())


def test_empty_and_all_behind(camera):
    empty = [torch.zeros(0, 3), torch.zeros(0, 4), torch.zeros(0, 3), torch.zeros(0), torch.zeros(0, 3)]
    out = rasterize(*empty, camera)
    assert out.features.shape == (40, 48, 3) and float(out.alpha.sum()) == 0.0
    assert int(out.top1_index.max()) == -1
    behind = list(random_gaussians(10, seed=10, depth=(-8.0, -2.0), dtype=torch.float32))
    assert float(rasterize(*behind, camera).alpha.sum()) == 0.0


def test_covariance_matches_rotation_and_scales():
    from ovrecon.geometry import quat_to_matrix

    q = np.array([0.8, 0.2, -0.4, 0.4])
    q /= np.linalg.norm(q)
    s = np.array([0.5, 1.5, 2.0])
    R = quat_to_matrix(q)
    cov = quat_scale_to_covariance(torch.tensor(q[None]), torch.tensor(np.log(s)[None]))[0].numpy()
    np.testing.assert_allclose(cov, R @ np.diag(s ** 2) @ R.T, atol=1e-12)


def test_bad_inputs(camera):
    m, q, s, o, f = random_gaussians(5, dtype=torch.float32)
    with pytest.raises(ShapeError, match=r"^means: expected shape \(N, 3\), got \(5, 2\)$"):
        rasterize(m[:, :2], q, s, o, f, camera)
    with pytest.raises(ShapeError, match=r"^opacity_logits: expected shape \(N,\), got \(5, 1\)$"):
        rasterize(m, q, s, o[:, None], f, camera)
    with pytest.raises(ShapeError, match=r"^features: expected shape \(N, D\), got \(4, 3\)$"):
        rasterize(m, q, s, o, f[:4], camera)
    with pytest.raises(InvalidValueError, match=r"^means: expected a torch.Tensor, got ndarray$"):
        rasterize(m.numpy(), q, s, o, f, camera)
    with pytest.raises(InvalidValueError, match=r"^RasterConfig.backend: expected one of"):
        RasterConfig(backend="opengl")
    with pytest.raises(InvalidValueError, match=r"needs CUDA tensors"):
        rasterize(m, q, s, o, f, camera, RasterConfig(backend="gsplat"))
    with pytest.raises(ShapeError, match=r"^cameras: all views must share one image size"):
        rasterize_views(m, q, s, o, f, [camera, front_camera(width=30)])
