"""The slow, obviously-correct dense rasterizer: every Gaussian against every pixel, plain autograd.

It applies the same 3DGS rules as `ovrecon.splat.composite` (see its Convention block) with no
tiles, no culling beyond the near plane, no hand-written gradients: a [pixels, Gaussians]
broadcast per view, a global depth sort and ``torch.cumprod``. Tests compare the fast path to
it (values and gradients); benchmarks use it as the per-pair baseline.
"""

from __future__ import annotations

from ovrecon.splat.composite import ALPHA_MAX, ALPHA_MIN, T_MIN


def composite_dense(means2d, conics, opacities, depths, features, front, width: int, height: int):
    """Return (features [H,W,D], depth [H,W], alpha [H,W], top-1 index [H,W], top-1 weight [H,W]) of one view.

    Args:
        means2d: [N, 2]; conics: [N, 3]; opacities: [N]; depths: [N]; features: [N, D].
        front: [N] bool, the Gaussians to composite (in front of the near plane); indices
            returned in the top-1 map refer to the full N.
    """
    import torch

    keep = torch.nonzero(front).reshape(-1)
    order = keep[torch.argsort(depths[keep].detach(), stable=True)]
    jj, ii = torch.meshgrid(torch.arange(width), torch.arange(height), indexing="xy")
    u = (jj.reshape(-1).to(means2d.dtype) + 0.5)[:, None]  # [P, 1]
    v = (ii.reshape(-1).to(means2d.dtype) + 0.5)[:, None]
    dx = u - means2d[order, 0][None, :]  # [P, N]
    dy = v - means2d[order, 1][None, :]
    A, B, C = conics[order, 0], conics[order, 1], conics[order, 2]
    power = -0.5 * (A * dx * dx + C * dy * dy) - B * dx * dy
    raw = opacities[order] * torch.exp(power)
    use = (power <= 0) & (raw >= ALPHA_MIN)
    alpha = torch.where(use, torch.clamp(raw, max=ALPHA_MAX), torch.zeros_like(raw))
    T_after = torch.cumprod(1.0 - alpha, dim=1)
    T = torch.cat([torch.ones_like(T_after[:, :1]), T_after[:, :-1]], dim=1)
    w = torch.where(T_after >= T_MIN, alpha * T, torch.zeros_like(alpha))
    feat = w @ features[order]
    depth = w @ depths[order]
    acc = w.sum(1)
    if order.numel():
        best_w, best_k = w.detach().max(dim=1)
        best = torch.where(best_w > 0, order[best_k], torch.full_like(best_k, -1))
    else:
        best_w = torch.zeros(height * width, dtype=means2d.dtype)
        best = torch.full((height * width,), -1, dtype=torch.long)
    return (feat.reshape(height, width, -1), depth.reshape(height, width), acc.reshape(height, width),
            best.reshape(height, width), best_w.reshape(height, width))
