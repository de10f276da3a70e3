"""Differentiable Gaussian rasterization into pinhole cameras and the BEV grid (CPU: compiled or torch; CUDA: gsplat).

Usage::

    out = rasterize(means, quats, log_scales, opacity_logits, colours, camera)   # one Camera
    out.features  # [H, W, D]; out.depth, out.alpha [H, W]; out.top1_index, out.top1_weight [H, W]
    bev = rasterize_bev(means, quats, log_scales, opacity_logits, colours, BEVGrid())  # [200, 200, D]

Inputs are torch tensors: means [N, 3] in the ego frame, quats [N, 4] wxyz, log_scales [N, 3],
opacity_logits [N], features [N, D] (SH-0 colours or any feature vector). The conventions of
screen space and depth are in `ovrecon.splat.projection`, the compositing rules in
`ovrecon.splat.composite`; `rasterize_dense` is the slow reference with the same outputs.
Backends: "torch" (`ovrecon.splat.composite`, the readable reference), "cpp" (the same rules
compiled, `ovrecon.splat.composite_cpp`), "gsplat" (CUDA), "auto" (the fastest available).
"""

from __future__ import annotations

from dataclasses import dataclass

from ovrecon.errors import InvalidValueError, ShapeError
from ovrecon.splat.projection import BEVCamera, Projected, project_bev, project_pinhole, require_gaussians

BACKENDS = ("torch", "cpp", "gsplat", "auto")


@dataclass(frozen=True)
class RasterConfig:
    """How to rasterize.

    Attributes:
        tile_size: tile side in pixels (16, as 3DGS and gsplat).
        max_per_tile: cap on a tile's depth-sorted list (the nearest are kept); None = exact.
        chunk_elements: bound on tiles x pixels x list length per vectorised chunk (memory).
        backend: "torch" (`ovrecon.splat.composite`), "cpp" (its compiled twin, CPU tensors;
            built on first use), "gsplat" (CUDA only), or "auto": gsplat for CUDA tensors when
            it imports (else torch), "cpp" for CPU tensors when it builds (else torch, with a
            one-line warning).
    """

    tile_size: int = 16
    max_per_tile: int | None = None
    chunk_elements: int = 1 << 21
    backend: str = "torch"

    def __post_init__(self):
        if self.backend not in BACKENDS:
            raise InvalidValueError(f"RasterConfig.backend: expected one of {BACKENDS}, got {self.backend!r}")
        if self.tile_size < 1 or self.chunk_elements < 1:
            raise InvalidValueError("RasterConfig: tile_size and chunk_elements must be >= 1")
        if self.max_per_tile is not None and self.max_per_tile < 1:
            raise InvalidValueError(f"RasterConfig.max_per_tile: must be >= 1 or None, got {self.max_per_tile}")


@dataclass(frozen=True, eq=False)
class RenderOutput:
    """Rendered views: features, expected depth, accumulated alpha and the top-1 contributor.

    Attributes:
        features: [V, H, W, D] sum_k w_k f_k (no background), or [H, W, D] for one view.
        depth: [V, H, W] sum_k w_k d_k (not normalised by alpha).
        alpha: [V, H, W] 1 - prod_k (1 - alpha_k), the occupancy.
        top1_index: [V, H, W] long, index of the Gaussian with the largest w_k, -1 where none.
        top1_weight: [V, H, W] its w_k = alpha_k T_k (0 where none).
        means2d: [V, N, 2] screen positions; after ``backward`` its ``.grad`` holds the
            view-space positional gradients used by density control (None for dense renders).
        visible: [V, N] bool, Gaussians that reached the image of each view.
    """

    features: "object"
    depth: "object"
    alpha: "object"
    top1_index: "object"
    top1_weight: "object"
    means2d: "object" = None
    visible: "object" = None

    def view(self, i: int) -> "RenderOutput":
        """Return view `i` alone (features [H, W, D], ...)."""
        pick = lambda t: None if t is None else t[i]  # noqa: E731
        return RenderOutput(*(pick(getattr(self, k)) for k in
                              ("features", "depth", "alpha", "top1_index", "top1_weight", "means2d", "visible")))


def _resolve_backend(config: RasterConfig, means) -> str:
    if config.backend == "torch":
        return "torch"
    if config.backend == "cpp":
        if means.is_cuda:
            raise InvalidValueError("RasterConfig.backend='cpp' needs CPU tensors; use 'gsplat' or 'torch' on CUDA")
        return "cpp"
    if config.backend == "gsplat":
        if not means.is_cuda:
            raise InvalidValueError("RasterConfig.backend='gsplat' needs CUDA tensors; use 'torch' on CPU")
        return "gsplat"
    if means.is_cuda:
        try:
            import gsplat  # noqa: F401
        except ImportError:
            return "torch"
        return "gsplat"
    from ovrecon.splat.composite_cpp import kernel_status

    return "cpp" if kernel_status().available else "torch"


def _composite_projected(projected: list[Projected], features, config: RasterConfig, backend: str = "torch") -> RenderOutput:
    """Return the `RenderOutput` of V projections of the same N Gaussians (same image size)."""
    import torch

    from ovrecon.splat.composite import bin_splats, composite
    from ovrecon.splat.composite_cpp import composite_cpp

    width, height = projected[0].width, projected[0].height
    V = len(projected)
    means2d_all = torch.stack([p.means2d for p in projected])  # [V, N, 2]
    if means2d_all.requires_grad:
        means2d_all.retain_grad()
    valid = torch.stack([p.valid for p in projected])  # [V, N]
    view_ids, gauss_ids = torch.nonzero(valid, as_tuple=True)
    means2d = means2d_all[view_ids, gauss_ids]
    conics = torch.stack([p.conics for p in projected])[view_ids, gauss_ids]
    depths = torch.stack([p.depths for p in projected])[view_ids, gauss_ids]
    opacities = torch.stack([p.opacities for p in projected])[view_ids, gauss_ids]
    extents = torch.stack([p.extents for p in projected])[view_ids, gauss_ids]
    bins = bin_splats(means2d, extents, depths, view_ids, V, width, height,
                      config.tile_size, config.max_per_tile, config.chunk_elements, chunked=backend == "torch")
    fn = composite_cpp if backend == "cpp" else composite
    f, d, a, top_splat, top_w = fn(means2d, conics, opacities, depths, features[gauss_ids], bins, V, width, height)
    if gauss_ids.numel():
        top_index = torch.where(top_splat >= 0, gauss_ids[top_splat.clamp(min=0)], top_splat)
    else:
        top_index = top_splat
    return RenderOutput(f, d, a, top_index, top_w, means2d_all, valid)


def _check_cameras(cameras) -> None:
    if not cameras:
        raise InvalidValueError("cameras: at least one camera is needed")
    sizes = {(c.width, c.height) for c in cameras}
    if len(sizes) != 1:
        raise ShapeError(f"cameras: all views must share one image size to batch, got {sorted(sizes)}")


def rasterize_views(means, quats, log_scales, opacity_logits, features, cameras, config: RasterConfig = RasterConfig()) -> RenderOutput:
    """Return the `RenderOutput` [V, H, W, ...] of ego-frame Gaussians seen by V pinhole cameras of one size.

    Args:
        means: [N, 3]; quats: [N, 4] wxyz; log_scales: [N, 3]; opacity_logits: [N];
        features: [N, D]; cameras: sequence of `ovrecon.geometry.Camera` sharing width x height.
    """
    require_gaussians(means, quats, log_scales, opacity_logits, features)
    cameras = list(cameras)
    _check_cameras(cameras)
    backend = _resolve_backend(config, means)
    if backend == "gsplat":
        from ovrecon.splat.gsplat_backend import rasterize_views_gsplat

        return rasterize_views_gsplat(means, quats, log_scales, opacity_logits, features, cameras)
    projected = [project_pinhole(means, quats, log_scales, opacity_logits, cam) for cam in cameras]
    return _composite_projected(projected, features, config, backend)


def rasterize(means, quats, log_scales, opacity_logits, features, camera, config: RasterConfig = RasterConfig()) -> RenderOutput:
    """Return the `RenderOutput` (features [H, W, D], depth/alpha/top-1 [H, W]) of one pinhole camera."""
    return rasterize_views(means, quats, log_scales, opacity_logits, features, [camera], config).view(0)


def _bev_camera(bev) -> BEVCamera:
    if isinstance(bev, BEVCamera):
        return bev
    if hasattr(bev, "half_extent") and hasattr(bev, "resolution"):
        return BEVCamera.from_grid(bev)
    raise InvalidValueError(f"bev: expected a BEVCamera or BEVGrid, got {type(bev).__name__}")


def rasterize_bev(means, quats, log_scales, opacity_logits, features, bev=None, config: RasterConfig = RasterConfig()) -> RenderOutput:
    """Return the top-down orthographic `RenderOutput` (z marginalised) on a `BEVGrid`/`BEVCamera` [S, S, ...].

    Pixel (i, j) is BEV cell (i, j) (row 0 = +x front, column 0 = +y left); depth is
    ``height_m - z``; alpha is the BEV occupancy 1 - prod (1 - alpha_k).
    """
    require_gaussians(means, quats, log_scales, opacity_logits, features)
    cam = _bev_camera(bev if bev is not None else BEVCamera())
    backend = _resolve_backend(config, means)
    if backend == "gsplat":
        from ovrecon.splat.gsplat_backend import rasterize_bev_gsplat

        return rasterize_bev_gsplat(means, quats, log_scales, opacity_logits, features, cam).view(0)
    projected = project_bev(means, quats, log_scales, opacity_logits, cam)
    return _composite_projected([projected], features, config, backend).view(0)


def rasterize_dense(means, quats, log_scales, opacity_logits, features, camera) -> RenderOutput:
    """Return the dense-reference `RenderOutput` of one view ([H, W, ...]); `camera` is a Camera, BEVCamera or BEVGrid."""
    from ovrecon.splat.reference import composite_dense

    require_gaussians(means, quats, log_scales, opacity_logits, features)
    if hasattr(camera, "K"):
        p = project_pinhole(means, quats, log_scales, opacity_logits, camera)
    else:
        p = project_bev(means, quats, log_scales, opacity_logits, _bev_camera(camera))
    f, d, a, idx, w = composite_dense(p.means2d, p.conics, p.opacities, p.depths, features, p.front, p.width, p.height)
    return RenderOutput(f, d, a, idx, w, p.means2d, p.front)
