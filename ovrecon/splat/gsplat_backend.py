"""gsplat (CUDA) behind the interface of `ovrecon.splat.rasterize`; imported only when asked for.

gsplat has no CPU path: these functions take CUDA tensors. They return the same `RenderOutput`
as the torch path: features sum_k w_k f_k (no background), depth sum_k w_k z_k (gsplat's "D",
not the alpha-normalised "ED"), alpha, and the top-1 contributor, which gsplat does not
produce, filled in by the torch compositor without gradients (it runs on CUDA tensors too).
Differences to expect against the torch path: gsplat culls at min(3 sigma, the 1/255 ellipse)
and runs in float32, so far tails differ by up to ~1/255 per splat.
"""

from __future__ import annotations

import numpy as np

from ovrecon.errors import OvreconError


def _gsplat():
    try:
        import gsplat
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise OvreconError("gsplat is not installed: pip install 'ovrecon[gpu]' on a CUDA machine") from exc
    return gsplat


def _top1(means, quats, log_scales, opacity_logits, features, projected_fn):
    import torch

    from ovrecon.splat.rasterize import RasterConfig, _composite_projected

    with torch.no_grad():
        out = _composite_projected(projected_fn(), features[:, :1], RasterConfig())
    return out.top1_index, out.top1_weight


def _render(means, quats, log_scales, opacity_logits, features, viewmats, Ks, width, height, camera_model, projected_fn):
    import torch

    from ovrecon.splat.rasterize import RenderOutput

    gsplat = _gsplat()
    colors, alphas, meta = gsplat.rasterization(
        means, quats, torch.exp(log_scales), torch.sigmoid(opacity_logits), features, viewmats, Ks, width, height,
        near_plane=0.01, eps2d=0.3, sh_degree=None, packed=False, tile_size=16, render_mode="RGB+D",
        rasterize_mode="classic", camera_model=camera_model,
    )
    means2d = meta.get("means2d")
    if means2d is not None and means2d.requires_grad:
        means2d.retain_grad()
    radii = meta.get("radii")
    visible = None if radii is None else (radii > 0).reshape(radii.shape[0], radii.shape[1], -1).all(-1)
    top_index, top_weight = _top1(means, quats, log_scales, opacity_logits, features, projected_fn)
    return RenderOutput(colors[..., :-1], colors[..., -1], alphas[..., 0], top_index, top_weight, means2d, visible)


def rasterize_views_gsplat(means, quats, log_scales, opacity_logits, features, cameras):
    """Return the `RenderOutput` [V, H, W, ...] of pinhole `cameras` rendered by gsplat (CUDA tensors)."""
    import torch

    from ovrecon.splat.projection import project_pinhole

    dev, dt = means.device, means.dtype
    viewmats = torch.tensor(np.stack([np.array(c.T_cam_ego.matrix) for c in cameras]), dtype=dt, device=dev)
    Ks = torch.tensor(np.stack([c.K for c in cameras]), dtype=dt, device=dev)
    width, height = cameras[0].width, cameras[0].height
    projected = lambda: [project_pinhole(means, quats, log_scales, opacity_logits, c) for c in cameras]  # noqa: E731
    return _render(means, quats, log_scales, opacity_logits, features, viewmats, Ks, width, height, "pinhole", projected)


def bev_viewmat_and_K(bev) -> tuple[np.ndarray, np.ndarray]:
    """Return gsplat's (viewmat [4, 4], K [3, 3]) of an orthographic `BEVCamera`.

    The camera frame has x_cam = -y_ego, y_cam = -x_ego, z_cam = height_m - z_ego (a proper
    rotation, looking down), so gsplat's ortho map u = fx x_cam + cx gives
    u = (half_extent - y) / resolution and v = (half_extent - x) / resolution, as the torch path.
    """
    viewmat = np.array([[0.0, -1.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, bev.height_m], [0, 0, 0, 1.0]])
    f = 1.0 / bev.resolution
    c = bev.half_extent / bev.resolution
    return viewmat, np.array([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]])


def rasterize_bev_gsplat(means, quats, log_scales, opacity_logits, features, bev):
    """Return the `RenderOutput` [1, S, S, ...] of the BEV camera rendered by gsplat's ortho model."""
    import torch

    from ovrecon.splat.projection import project_bev

    viewmat, K = bev_viewmat_and_K(bev)
    dev, dt = means.device, means.dtype
    projected = lambda: [project_bev(means, quats, log_scales, opacity_logits, bev)]  # noqa: E731
    return _render(means, quats, log_scales, opacity_logits, features,
                   torch.tensor(viewmat[None], dtype=dt, device=dev), torch.tensor(K[None], dtype=dt, device=dev),
                   bev.size, bev.size, "ortho", projected)
