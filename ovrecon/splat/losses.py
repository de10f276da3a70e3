"""BAGS losses: masked L1 + D-SSIM, L1 depth against a dense prior, smooth-L1 occupancy on image and BEV masks.

Convention:
    Images are [H, W, 3] float in [0, 1]; masks are [H, W] bool/float; depth maps [H, W] in
    metres with 0 = no prior. Every masked mean divides by the mask's sum (0 when empty).
    Lang-BAGS' language term is an L1 between rendered latents and alpha x target latents
    (LangSplat supervises its rendered language features with L1).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class LossWeights:
    """Weights of the loss terms (the paper uses 1.0 for each) and the D-SSIM share.

    Attributes:
        ssim_lambda: (1 - l) L1 + l D-SSIM (3DGS: 0.2).
        rgb, depth, occupancy_image, occupancy_bev: term weights.
        language: weight of the language-latent terms (image and BEV), used with ``--language``.
    """

    ssim_lambda: float = 0.2
    rgb: float = 1.0
    depth: float = 1.0
    occupancy_image: float = 1.0
    occupancy_bev: float = 1.0
    language: float = 1.0

    def to_dict(self) -> dict:
        return asdict(self)


def masked_mean(values, mask):
    """Return sum(values * mask) / sum(mask) (0 when the mask is empty); mask broadcasts over values."""
    import torch

    mask = mask.to(values.dtype)
    while mask.ndim < values.ndim:
        mask = mask[..., None]
    denom = mask.expand_as(values).sum()
    return torch.where(denom > 0, (values * mask).sum() / denom.clamp(min=1e-12), values.sum() * 0)


def ssim_map(x, y, window: int = 11, sigma: float = 1.5):
    """Return the SSIM map [H, W] of images x, y [H, W, C] (Gaussian window, constants of Wang et al.)."""
    import torch
    import torch.nn.functional as F

    C1, C2 = 0.01 ** 2, 0.03 ** 2
    coords = torch.arange(window, dtype=x.dtype, device=x.device) - (window - 1) / 2
    g = torch.exp(-coords ** 2 / (2 * sigma ** 2))
    g = g / g.sum()
    kernel = (g[:, None] * g[None, :])[None, None].repeat(x.shape[-1], 1, 1, 1)
    a = x.permute(2, 0, 1)[None]
    b = y.permute(2, 0, 1)[None]
    conv = lambda t: F.conv2d(t, kernel, padding=window // 2, groups=t.shape[1])  # noqa: E731
    mu_a, mu_b = conv(a), conv(b)
    var_a = conv(a * a) - mu_a ** 2
    var_b = conv(b * b) - mu_b ** 2
    cov = conv(a * b) - mu_a * mu_b
    s = ((2 * mu_a * mu_b + C1) * (2 * cov + C2)) / ((mu_a ** 2 + mu_b ** 2 + C1) * (var_a + var_b + C2))
    return s[0].mean(0)


def photometric_loss(render, target, mask, ssim_lambda: float = 0.2):
    """Return (1 - l) L1 + l (1 - SSIM) over the pixels of `mask` [H, W] (render, target [H, W, 3])."""
    l1 = masked_mean((render - target).abs(), mask)
    dssim = masked_mean(1.0 - ssim_map(render, target), mask)
    return (1.0 - ssim_lambda) * l1 + ssim_lambda * dssim


def depth_loss(depth, alpha, prior):
    """Return the L1 between the alpha-normalised rendered depth and the prior where the prior is > 0."""
    expected = depth / alpha.clamp(min=1e-6)
    valid = (prior > 0) & (alpha > 1e-3)
    return masked_mean((expected - prior).abs(), valid)


def occupancy_loss(occupancy, target, valid=None):
    """Return the smooth-L1 (beta 1) between an occupancy [H, W] and a {0, 1} target mask, over `valid`."""
    import torch
    import torch.nn.functional as F

    per = F.smooth_l1_loss(occupancy, target.to(occupancy.dtype), reduction="none", beta=1.0)
    if valid is None:
        return per.mean()
    return masked_mean(per, valid) if bool(valid.any()) else per.sum() * 0 + torch.zeros((), dtype=per.dtype)


def language_loss(rendered, alpha, target, valid):
    """Return the mean L1 between rendered latents [H, W, k] and alpha [H, W] x target latents [H, W, k] over `valid`.

    Alpha is not differentiated: the term moves the latents (and not the opacities) so that
    rendered / alpha, the blend a query decodes, approaches the target.
    """
    return masked_mean((rendered - alpha.detach()[..., None] * target).abs(), valid)


def psnr(render, target, mask=None) -> float:
    """Return the PSNR in dB of images in [0, 1] over `mask` (all pixels when None)."""
    import math

    import torch

    with torch.no_grad():
        err = (render - target) ** 2
        mse = float(err.mean()) if mask is None else float(masked_mean(err, mask))
    return float("inf") if mse <= 0 else -10.0 * math.log10(mse)
