"""GaussianLSS lifting: mean and covariance against the explicit depth-bin sums; gradients end to end through the BEV splat."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from ovrecon.distill.lifting import depth_bins, lift, pixel_rays, ray_quaternions  # noqa: E402
from ovrecon.errors import InvalidValueError, ShapeError  # noqa: E402
from ovrecon.geometry import Camera, RigidTransform  # noqa: E402
from ovrecon.splat.projection import BEVCamera, quat_scale_to_covariance  # noqa: E402
from ovrecon.splat.rasterize import rasterize_bev  # noqa: E402

R_EGO_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def camera(yaw_deg: float = 0.0, width: int = 32, height: int = 16) -> Camera:
    yaw = np.radians(yaw_deg)
    Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    K = np.array([[20.0, 0, width / 2], [0, 20.0, height / 2], [0, 0, 1]])
    return Camera("CAM", K, width, height, RigidTransform.from_rt(Rz @ R_EGO_CAM, np.array([1.0, 0.5, 1.5]), "ego", "cam:CAM"))


def test_rays_pass_through_feature_pixel_centres():
    cam = camera(30.0)
    rays = pixel_rays([cam], 2, 4, dtype=torch.float64)
    # the point at depth 7 on the ray of feature pixel (1, 2) projects to its centre in the image
    p = rays.origins[0] + 7.0 * rays.directions[0, 1 * 4 + 2]
    proj = cam.project(p.numpy()[None])
    assert np.allclose(proj.uv[0], [(2 + 0.5) * 32 / 4, (1 + 0.5) * 16 / 2])
    assert np.isclose(proj.depth[0], 7.0)


def test_mean_and_covariance_are_the_depth_weighted_moments():
    g = torch.Generator().manual_seed(0)
    bins = torch.as_tensor(depth_bins(8, 1.0, 15.0))
    cams = [camera(0.0), camera(170.0)]
    rays = pixel_rays(cams, 2, 3, dtype=torch.float64)
    logits = torch.randn(2, 8, 2, 3, generator=g, dtype=torch.float64)
    feats = torch.randn(2, 4, 2, 3, generator=g, dtype=torch.float64)
    op = torch.full((2, 2, 3), 3.0, dtype=torch.float64)
    out = lift(logits, feats, op, rays, bins, floor=0.02)
    assert out.means.shape == (12, 3) and out.features.shape == (12, 4)
    for n in range(12):
        v, pix = divmod(n, 6)
        p = torch.softmax(logits[v].reshape(8, 6)[:, pix], 0)
        pts = rays.origins[v] + bins[:, None] * rays.directions[v, pix]  # [B, 3] the bin points on the ray
        mean = (p[:, None] * pts).sum(0)
        cov = ((pts - mean)[:, :, None] * (pts - mean)[:, None, :] * p[:, None, None]).sum(0) + 0.02 * torch.eye(3, dtype=torch.float64)
        assert torch.allclose(out.means[n], mean)
        assert torch.allclose(out.covariances[n], cov)
        assert torch.allclose(out.features[n], feats[v].reshape(4, 6)[:, pix])
    # the rasterizer's parameters (quaternion + log-scales) describe exactly that covariance
    assert torch.allclose(quat_scale_to_covariance(out.quats, out.log_scales), out.covariances, atol=1e-9)


def test_ray_quaternions_cover_backward_rays():
    d = torch.tensor([[-1.0, 0.0, 0.0], [-0.3, 0.9, 0.1], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]], dtype=torch.float64)
    q = ray_quaternions(d)
    cov = quat_scale_to_covariance(q, torch.log(torch.tensor([[1.0, 1e-3, 1e-3]], dtype=torch.float64)).expand(4, 3))
    a = d / d.norm(dim=1, keepdim=True)
    assert torch.isfinite(q).all()
    assert torch.allclose(cov, a[:, :, None] * a[:, None, :], atol=1e-5)


def test_low_opacity_pixels_are_dropped():
    rays = pixel_rays([camera()], 1, 3, dtype=torch.float64)
    op = torch.tensor([[[-5.0, 0.0, -4.6]]], dtype=torch.float64)  # sigmoid: 0.0067, 0.5, 0.0099 (<= 0.01)
    out = lift(torch.zeros(1, 4, 1, 3, dtype=torch.float64), torch.zeros(1, 2, 1, 3, dtype=torch.float64), op, rays,
               torch.as_tensor(depth_bins(4)))
    assert out.pixel.tolist() == [1]


def test_gradients_flow_from_bev_features_to_depth_features_and_opacity():
    """Finite differences (torch.autograd.gradcheck) through the lifting and the project's BEV splat."""
    g = torch.Generator().manual_seed(4)
    rays = pixel_rays([camera(0.0, 16, 8)], 1, 2, dtype=torch.float64)
    bins = torch.as_tensor(depth_bins(4, 2.0, 6.0))
    bev = BEVCamera(half_extent=8.0, resolution=2.0)  # 8 x 8 cells: 192 outputs to check
    logits = torch.randn(1, 4, 1, 2, generator=g, dtype=torch.float64, requires_grad=True)
    feats = torch.rand(1, 2, 1, 2, generator=g, dtype=torch.float64, requires_grad=True)
    op = torch.tensor([[[0.3, -0.2]]], dtype=torch.float64, requires_grad=True)

    def splat(lg, ft, o):
        out = lift(lg, ft, o, rays, bins, floor=0.05)
        r = rasterize_bev(out.means, out.quats, out.log_scales, out.opacity_logits, out.features, bev)
        return r.features, r.alpha

    with torch.no_grad():
        assert float(splat(logits, feats, op)[1].max()) > 0.1  # the pixel Gaussians land on the grid
    assert torch.autograd.gradcheck(splat, (logits, feats, op), eps=1e-6, atol=1e-5, rtol=1e-3)


def test_bad_input_is_refused():
    rays = pixel_rays([camera()], 1, 3)
    with pytest.raises(ShapeError, match=r"opacity_logits: expected shape \(1, 1, 3\), got \(1, 3\)"):
        lift(torch.zeros(1, 4, 1, 3), torch.zeros(1, 2, 1, 3), torch.zeros(1, 3), rays, depth_bins(4))
    with pytest.raises(InvalidValueError, match="depth bins: need count >= 2"):
        depth_bins(1)
