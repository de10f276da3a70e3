"""Loss terms: values on hand-made cases."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from ovrecon.splat.losses import depth_loss, occupancy_loss, photometric_loss, psnr, ssim_map  # noqa: E402


def test_photometric_loss_is_masked_l1_plus_dssim():
    target = torch.rand(16, 16, 3, generator=torch.Generator().manual_seed(0))
    render = target.clone()
    mask = torch.zeros(16, 16, dtype=torch.bool)
    mask[:3] = True  # SSIM windows (radius 5) of these rows do not reach row 8
    render[8:] += 0.5  # error only outside the mask
    assert float(photometric_loss(render, target, mask)) == pytest.approx(0.0, abs=1e-3)
    render2 = target + 0.1
    l1_only = photometric_loss(render2, target, torch.ones(16, 16, dtype=torch.bool), ssim_lambda=0.0)
    assert float(l1_only) == pytest.approx(0.1, abs=1e-6)
    assert float(ssim_map(target, target).mean()) == pytest.approx(1.0, abs=1e-5)


def test_depth_and_occupancy_terms():
    depth = torch.full((4, 4), 5.0) * 0.5
    alpha = torch.full((4, 4), 0.5)
    prior = torch.zeros(4, 4)
    prior[0] = 6.0
    assert float(depth_loss(depth, alpha, prior)) == pytest.approx(1.0)
    occ = torch.full((4, 4), 0.25)
    target = torch.ones(4, 4)
    assert float(occupancy_loss(occ, target)) == pytest.approx(0.5 * 0.75 ** 2)
    assert float(occupancy_loss(occ, target, torch.zeros(4, 4, dtype=torch.bool))) == 0.0
    assert psnr(torch.full((2, 2, 3), 0.1), torch.zeros(2, 2, 3)) == pytest.approx(20.0)
