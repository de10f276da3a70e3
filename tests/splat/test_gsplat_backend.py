"""gsplat behind the rasterizer interface: the BEV camera mapping (CPU), and gsplat vs torch (CUDA only)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from conftest import front_camera, random_gaussians  # noqa: E402

from ovrecon.splat.gsplat_backend import bev_viewmat_and_K  # noqa: E402
from ovrecon.splat.projection import BEVCamera, project_bev  # noqa: E402
from ovrecon.splat.rasterize import RasterConfig, rasterize, rasterize_bev  # noqa: E402


def test_bev_viewmat_reproduces_the_torch_bev_projection():
    bev = BEVCamera()
    viewmat, K = bev_viewmat_and_K(bev)
    assert np.isclose(np.linalg.det(viewmat[:3, :3]), 1.0)
    means, quats, log_scales, logits, _ = random_gaussians(20, seed=11, depth=(-40, 40), spread=(80, 3))
    cam = means.numpy() @ viewmat[:3, :3].T + viewmat[:3, 3]
    uv = cam[:, :2] * np.diag(K)[:2] + K[:2, 2]  # gsplat's orthographic map
    p = project_bev(means, quats, log_scales, logits, bev)
    np.testing.assert_allclose(uv, p.means2d.numpy(), atol=1e-9)
    np.testing.assert_allclose(cam[:, 2], p.depths.numpy(), atol=1e-9)


def _need_gsplat():
    if not torch.cuda.is_available():
        pytest.skip("CUDA is not available")
    pytest.importorskip("gsplat")


@pytest.mark.parametrize("view", ["pinhole", "bev"])
def test_gsplat_matches_torch(view):
    _need_gsplat()
    params = [p.float().cuda() for p in random_gaussians(200, seed=12, depth=(2.0, 10.0) if view == "pinhole" else (-20, 20))]
    if view == "pinhole":
        cam = front_camera(width=64, height=48)
        a = rasterize(*params, cam, RasterConfig(backend="torch"))
        b = rasterize(*params, cam, RasterConfig(backend="gsplat"))
    else:
        bev = BEVCamera(half_extent=25.0)
        a = rasterize_bev(*params, bev, RasterConfig(backend="torch"))
        b = rasterize_bev(*params, bev, RasterConfig(backend="gsplat"))
    for name in ("features", "depth", "alpha"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        assert float((x - y).abs().mean()) < 2e-3 * max(1.0, float(x.abs().mean())), name
