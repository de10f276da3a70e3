"""The BAGD term's closed-form KL against Monte Carlo, its symmetry and its edge cases."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from ovrecon.distill.gaussians import bagd_term, gaussian_kl, symmetric_kl  # noqa: E402
from ovrecon.errors import ShapeError  # noqa: E402


def _random_spd(g, n, k=3):
    A = torch.randn(n, k, k, generator=g, dtype=torch.float64)
    return A @ A.transpose(1, 2) + 0.3 * torch.eye(k, dtype=torch.float64)


def test_kl_matches_monte_carlo():
    g = torch.Generator().manual_seed(0)
    mu0, mu1 = torch.randn(3, generator=g, dtype=torch.float64), torch.randn(3, generator=g, dtype=torch.float64)
    S0, S1 = _random_spd(g, 1)[0], _random_spd(g, 1)[0]
    p0 = torch.distributions.MultivariateNormal(mu0, S0)
    p1 = torch.distributions.MultivariateNormal(mu1, S1)
    torch.manual_seed(1)
    x = p0.sample((400_000,))
    mc = (p0.log_prob(x) - p1.log_prob(x)).mean()
    se = (p0.log_prob(x) - p1.log_prob(x)).std() / np.sqrt(x.shape[0])
    kl = gaussian_kl(mu0, S0, mu1, S1)
    assert abs(float(kl - mc)) < 4 * float(se) + 1e-3
    assert float(kl) > 0


def test_kl_is_zero_for_identical_and_symmetric_kl_is_symmetric():
    g = torch.Generator().manual_seed(2)
    mu = torch.randn(5, 3, generator=g, dtype=torch.float64)
    S = _random_spd(g, 5)
    assert torch.allclose(gaussian_kl(mu, S, mu, S), torch.zeros(5, dtype=torch.float64), atol=1e-10)
    mu2, S2 = mu + 0.5, _random_spd(g, 5)
    assert torch.allclose(symmetric_kl(mu, S, mu2, S2), symmetric_kl(mu2, S2, mu, S))
    assert torch.allclose(symmetric_kl(mu, S, mu2, S2), 0.5 * (gaussian_kl(mu, S, mu2, S2) + gaussian_kl(mu2, S2, mu, S)))


def test_bagd_term_averages_over_the_mask_with_the_floor():
    g = torch.Generator().manual_seed(3)
    mu_s, mu_t = torch.randn(4, 4, 3, generator=g, dtype=torch.float64), torch.randn(4, 4, 3, generator=g, dtype=torch.float64)
    S_s, S_t = _random_spd(g, 16).reshape(4, 4, 3, 3), _random_spd(g, 16).reshape(4, 4, 3, 3)
    mask = torch.zeros(4, 4, dtype=torch.bool)
    mask[0, 1] = mask[2, 3] = True
    eye = 0.01 * torch.eye(3, dtype=torch.float64)
    want = torch.stack([symmetric_kl(mu_s[i, j], S_s[i, j] + eye, mu_t[i, j], S_t[i, j] + eye) for i, j in ((0, 1), (2, 3))]).mean()
    assert torch.allclose(bagd_term(mu_s, S_s, mu_t, S_t, mask), want)
    empty = bagd_term(mu_s.requires_grad_(), S_s, mu_t, S_t, torch.zeros(4, 4, dtype=torch.bool))
    assert float(empty.detach()) == 0.0
    empty.backward()  # no cell: still differentiable (zero gradient)
    assert float(mu_s.grad.abs().sum()) == 0.0


def test_bad_shapes_are_refused():
    mu = torch.zeros(2, 3)
    with pytest.raises(ShapeError, match=r"S1: expected shape \(2, 3, 3\), got \(2, 2, 2\)"):
        gaussian_kl(mu, torch.eye(3).expand(2, 3, 3), mu, torch.eye(2).expand(2, 2, 2))
    with pytest.raises(ShapeError, match=r"mask: expected shape \(2,\), got \(3,\)"):
        bagd_term(mu, torch.eye(3).expand(2, 3, 3), mu, torch.eye(3).expand(2, 3, 3), torch.ones(3, dtype=torch.bool))
