"""The compiled compositor ("cpp" backend) against the dense reference and the torch tile path."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from conftest import front_camera, random_gaussians  # noqa: E402

from ovrecon.errors import ExtensionBuildError  # noqa: E402
from ovrecon.geometry import BEVGrid  # noqa: E402
from ovrecon.splat import composite_cpp  # noqa: E402
from ovrecon.splat.projection import BEVCamera  # noqa: E402
from ovrecon.splat.rasterize import (  # noqa: E402
    RasterConfig, _resolve_backend, rasterize, rasterize_bev, rasterize_dense, rasterize_views,
)

STATUS = composite_cpp.kernel_status()
needs_kernel = pytest.mark.skipif(not STATUS.available, reason=f"compiled rasterizer unavailable: {STATUS.reason}")
CPP = RasterConfig(backend="cpp")
OUTPUTS = ("features", "depth", "alpha", "top1_weight")


def _render_and_grads(render, params, weights):
    leaves = [p.clone().requires_grad_() for p in params]
    out = render(*leaves)
    loss = (out.features * weights[0]).sum() + (out.depth * weights[1]).sum() + (out.alpha * weights[2]).sum()
    return out, torch.autograd.grad(loss, leaves)


def _weights(shape, dim, dtype=torch.float64, seed=0):
    g = torch.Generator().manual_seed(seed)
    return [torch.rand(*shape, dim, generator=g, dtype=dtype), torch.rand(*shape, generator=g, dtype=dtype),
            torch.rand(*shape, generator=g, dtype=dtype)]


def _assert_matches_dense(fast, dense, g_fast, g_dense):
    for name in OUTPUTS:
        np.testing.assert_allclose(getattr(fast, name).detach().numpy(), getattr(dense, name).detach().numpy(),
                                   atol=1e-10, err_msg=name)
    np.testing.assert_array_equal(fast.top1_index.numpy(), dense.top1_index.numpy())
    for name, a, b in zip(("means", "quats", "log_scales", "opacity_logits", "features"), g_fast, g_dense):
        assert float(b.abs().max()) > 0, name
        np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=1e-8, atol=1e-9, err_msg=name)


@needs_kernel
@pytest.mark.parametrize("dim", [1, 3, 64])
def test_pinhole_values_ids_and_gradients_equal_dense(dim):
    cam = front_camera(width=37, height=29, f=30.0)  # 16-px tiles do not divide the image
    params = random_gaussians(60, seed=11, dim=dim, log_scale=(-2.5, 0.0))
    weights = _weights((29, 37), dim)
    fast, g_fast = _render_and_grads(lambda *p: rasterize(*p, cam, CPP), params, weights)
    dense, g_dense = _render_and_grads(lambda *p: rasterize_dense(*p, cam), params, weights)
    assert float(dense.alpha.detach().max()) > 0.5
    _assert_matches_dense(fast, dense, g_fast, g_dense)


@needs_kernel
@pytest.mark.parametrize("dim", [1, 3, 64])
def test_bev_values_ids_and_gradients_equal_dense(dim):
    bev = BEVCamera(half_extent=10.0, resolution=0.5)  # 40 x 40 cells
    params = random_gaussians(50, seed=12, dim=dim, depth=(-8.0, 8.0), spread=(16.0, 3.0), log_scale=(-1.5, 0.3))
    weights = _weights((40, 40), dim)
    fast, g_fast = _render_and_grads(lambda *p: rasterize_bev(*p, bev, CPP), params, weights)
    dense, g_dense = _render_and_grads(lambda *p: rasterize_dense(*p, bev), params, weights)
    assert float(dense.alpha.detach().max()) > 0.5
    _assert_matches_dense(fast, dense, g_fast, g_dense)


def _gradcheck(render, params):
    def fn(*leaves):
        out = render(*leaves)
        return out.features, out.depth, out.alpha

    leaves = tuple(p.clone().requires_grad_() for p in params)
    # fast mode: finite differences of random projections of the Jacobian, against the hand-written backward
    assert torch.autograd.gradcheck(fn, leaves, eps=1e-6, atol=1e-5, rtol=1e-4, fast_mode=True)


@needs_kernel
def test_gradcheck_pinhole_and_bev():
    cam = front_camera(width=12, height=10, f=10.0)
    pin = random_gaussians(4, seed=4, depth=(3.0, 6.0), spread=(3.0, 3.0), log_scale=(-1.5, -0.8))
    _gradcheck(lambda *p: rasterize(*p, cam, RasterConfig(tile_size=8, backend="cpp")), pin)
    bev = BEVCamera(half_extent=2.5, resolution=0.5)
    top = random_gaussians(4, seed=5, depth=(-1.5, 1.5), spread=(3.0, 2.0), log_scale=(-1.0, -0.3), dim=2)
    _gradcheck(lambda *p: rasterize_bev(*p, bev, RasterConfig(tile_size=8, backend="cpp")), top)


@needs_kernel
def test_float32_matches_dense_within_1e5_relative():
    # a denser float32 scene: every pixel sees ~100 splats, some pixels reach the 1e-4 stop
    cam = front_camera(width=96, height=64, f=60.0)
    params = random_gaussians(1500, seed=13, dtype=torch.float32, depth=(2.0, 12.0), spread=(14.0, 10.0),
                              log_scale=(-2.0, -0.5))
    weights = _weights((64, 96), 3, dtype=torch.float32)
    fast, g_fast = _render_and_grads(lambda *p: rasterize(*p, cam, CPP), params, weights)
    dense, g_dense = _render_and_grads(lambda *p: rasterize_dense(*p, cam), params, weights)
    assert float(dense.alpha.detach().mean()) > 0.9
    for name in OUTPUTS:
        a, b = getattr(fast, name).detach(), getattr(dense, name).detach()
        assert float((a - b).abs().max() / b.abs().max()) < 1e-5, name
    agree = float((fast.top1_index == dense.top1_index).float().mean())
    assert agree > 0.999  # float32 near-ties (w within an ulp) may pick the other splat
    for name, a, b in zip(("means", "quats", "log_scales", "opacity_logits", "features"), g_fast, g_dense):
        assert float((a - b).norm() / b.norm()) < 1e-5, name


@needs_kernel
def test_matches_torch_path_with_cap_views_and_means2d_grad():
    cams = [front_camera(name="CAM_FRONT"), front_camera(f=25.0, name="CAM_WIDE")]
    params = random_gaussians(80, seed=14)
    for cap in (None, 3):
        leaves_t = [p.clone().requires_grad_() for p in params]
        leaves_c = [p.clone().requires_grad_() for p in params]
        ref = rasterize_views(*leaves_t, cams, RasterConfig(max_per_tile=cap))
        got = rasterize_views(*leaves_c, cams, RasterConfig(max_per_tile=cap, backend="cpp"))
        for name in OUTPUTS:
            np.testing.assert_allclose(getattr(got, name).detach().numpy(), getattr(ref, name).detach().numpy(),
                                       atol=1e-12, err_msg=f"{name} cap={cap}")
        np.testing.assert_array_equal(got.top1_index.numpy(), ref.top1_index.numpy())
        assert torch.equal(got.visible, ref.visible)
        (ref.features.sum() + ref.alpha.sum()).backward()
        (got.features.sum() + got.alpha.sum()).backward()
        np.testing.assert_allclose(got.means2d.grad.numpy(), ref.means2d.grad.numpy(), rtol=1e-9, atol=1e-12)


@needs_kernel
def test_two_threads_give_identical_results():
    params = random_gaussians(200, seed=15, dtype=torch.float32)
    cam = front_camera(width=64, height=48)
    weights = _weights((48, 64), 3, dtype=torch.float32)
    before = torch.get_num_threads()
    results = []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            results.append(_render_and_grads(lambda *p: rasterize(*p, cam, CPP), params, weights))
    finally:
        torch.set_num_threads(before)
    (o1, g1), (o2, g2) = results
    assert torch.equal(o1.features, o2.features) and torch.equal(o1.top1_index, o2.top1_index)
    assert all(torch.equal(a, b) for a, b in zip(g1, g2))  # per-pair rows: no order-dependent sums


@needs_kernel
def test_empty_scene_and_auto_picks_cpp_on_cpu(camera):
    empty = [torch.zeros(0, 3), torch.zeros(0, 4), torch.zeros(0, 3), torch.zeros(0), torch.zeros(0, 3)]
    out = rasterize(*empty, camera, CPP)
    assert out.features.shape == (40, 48, 3) and float(out.alpha.sum()) == 0.0 and int(out.top1_index.max()) == -1
    assert _resolve_backend(RasterConfig(backend="auto"), torch.zeros(1, 3)) == "cpp"
    bev = rasterize_bev(*random_gaussians(20, seed=16, depth=(-30.0, 30.0), spread=(60.0, 2.0)), BEVGrid(), CPP)
    assert bev.alpha.shape == (200, 200)


def test_unavailable_kernel_falls_back_and_explicit_backend_says_why(monkeypatch, camera):
    monkeypatch.setattr(composite_cpp, "_STATUS", composite_cpp.KernelStatus(False, "no C++ compiler on PATH"))
    assert _resolve_backend(RasterConfig(backend="auto"), torch.zeros(1, 3)) == "torch"
    params = random_gaussians(10, seed=17)
    with pytest.raises(ExtensionBuildError, match=r"^RasterConfig.backend='cpp': no C\+\+ compiler on PATH$"):
        rasterize(*params, camera, CPP)
    auto = rasterize(*params, camera, RasterConfig(backend="auto"))
    ref = rasterize(*params, camera)
    assert torch.equal(auto.features, ref.features)


def test_missing_compiler_is_one_line(monkeypatch):
    monkeypatch.setenv("CXX", "/nonexistent/ovrecon-test-g++")
    with pytest.raises(ExtensionBuildError) as err:
        composite_cpp._build()
    message = str(err.value)
    assert message.startswith("no C++ compiler on PATH") and "\n" not in message
    monkeypatch.setattr(composite_cpp, "_STATUS", None)
    status = composite_cpp.kernel_status()  # never raises: the reason is kept, auto uses torch
    assert not status.available and status.reason == message
