"""The per-scene Gaussian model: initialisation from LiDAR, Adam, and adaptive density control.

Convention:
    Parameters are stored unconstrained: ``means`` [N, 3] (ego frame of the reference
    keyframe), ``quats`` [N, 4] wxyz (normalised when used), ``log_scales`` [N, 3],
    ``opacity_logits`` [N], ``sh_dc`` [N, 3] (colour = 0.5 + SH_C0 sh_dc). ``is_object`` [N]
    bool marks Gaussians seeded inside a labeled box (children inherit it): the occupancy
    losses and BEV metrics are about those splats, so the road and buildings keep their
    opacity in the images while object splats are tied to the masks. With ``lang_dim`` > 0
    (Lang-BAGS) every Gaussian also has a language latent ``lang`` [N, lang_dim], zero at
    first (as LangSplat), rendered and densified like the colour.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ovrecon.errors import InvalidValueError
from ovrecon.splat.ply import SH_C0, GaussianCloud


@dataclass(frozen=True)
class DensifyConfig:
    """Adaptive density control; defaults are gsplat's DefaultStrategy (DESIGN.md).

    Attributes:
        prune_opa: prune Gaussians whose opacity falls below this (0.005).
        grow_grad2d: clone/split where the mean view-space gradient (pixels, normalised as
            gsplat: x by width/2, y by height/2) exceeds this (2e-4).
        grow_scale3d: at most this x scene_scale in max scale -> clone, else split (0.01).
        prune_scale3d: prune when max scale exceeds this x scene_scale, after a reset (0.1).
        refine_start_iter, refine_stop_iter, refine_every: schedule of clone/split/prune (500, 15000, 100).
        reset_every: opacity reset period (3000): opacities clamp to 2 x prune_opa.
        max_gaussians: CPU budget: no growth beyond this count (not in gsplat).
    """

    prune_opa: float = 0.005
    grow_grad2d: float = 0.0002
    grow_scale3d: float = 0.01
    prune_scale3d: float = 0.1
    refine_start_iter: int = 500
    refine_stop_iter: int = 15_000
    refine_every: int = 100
    reset_every: int = 3000
    max_gaussians: int = 200_000

    def scaled_to(self, iters: int) -> "DensifyConfig":
        """Return the schedule compressed to a run of `iters` (the 30k-step 3DGS schedule scaled; refine at most every 10 steps, reset at most every 100)."""
        f = iters / 30_000
        return DensifyConfig(**{**asdict(self), "refine_start_iter": max(1, int(self.refine_start_iter * f)),
                                "refine_stop_iter": max(2, int(self.refine_stop_iter * f)),
                                "refine_every": max(10, int(self.refine_every * f)),
                                "reset_every": max(100, int(self.reset_every * f))})


@dataclass(frozen=True)
class InitConfig:
    """Initialisation from aggregated LiDAR points.

    Attributes:
        voxel: background voxel size in metres (one Gaussian per occupied voxel).
        object_voxel: voxel size inside labeled boxes (denser), metres.
        box_margin: metres added around each box when deciding "inside".
        init_opacity: initial opacity (3DGS: 0.1).
        max_scale: clamp on the initial scale (metres), from the 3-NN distance.
        max_range: drop points farther than this (xy, metres) from the ego.
    """

    voxel: float = 0.6
    object_voxel: float = 0.12
    box_margin: float = 0.2
    init_opacity: float = 0.1
    max_scale: float = 1.0
    max_range: float = 50.0


LR = {"means": 1.6e-4, "log_scales": 5e-3, "quats": 1e-3, "opacity_logits": 5e-2, "sh_dc": 2.5e-3}
PARAM_NAMES = tuple(LR)
LANG_LR = 2.5e-3  # LangSplat's language_feature_lr


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """Return the indices [M] of one point (the first) per occupied voxel of size `voxel`."""
    if len(points) == 0:
        return np.zeros(0, np.int64)
    keys = np.floor(points / voxel).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return np.sort(first)


def points_in_boxes(points: np.ndarray, boxes, margin: float = 0.0) -> np.ndarray:
    """Return a bool mask [N] of the points [N, 3] inside any of `boxes` (Box3D, same frame)."""
    inside = np.zeros(len(points), bool)
    for box in boxes:
        inside |= box.contains(points, margin)
    return inside


def sample_colours(points_ego: np.ndarray, views) -> tuple[np.ndarray, np.ndarray]:
    """Return RGB colours [N, 3] in [0, 1] of points from the first view they project into, and a seen mask [N].

    `views` is a sequence of (Camera, image [H, W, 3] float in [0, 1]).
    """
    colours = np.full((len(points_ego), 3), 0.5)
    seen = np.zeros(len(points_ego), bool)
    for camera, image in views:
        proj = camera.project(points_ego)
        pick = proj.valid & ~seen
        if not pick.any():
            continue
        h, w = image.shape[:2]
        u = np.clip((proj.uv[pick, 0] * w / camera.width).astype(int), 0, w - 1)
        v = np.clip((proj.uv[pick, 1] * h / camera.height).astype(int), 0, h - 1)
        colours[pick] = image[v, u, :3]
        seen |= pick
    return colours, seen


class GaussianModel:
    """Gaussians as torch parameters with their Adam optimiser and density-control statistics."""

    def __init__(self, means, quats, log_scales, opacity_logits, sh_dc, is_object, scene_scale: float = 1.0,
                 device="cpu", lang=None):
        import torch

        self.device = torch.device(device)
        as_param = lambda a: torch.nn.Parameter(torch.as_tensor(np.asarray(a), dtype=torch.float32, device=self.device))  # noqa: E731
        self.params = {
            "means": as_param(means), "quats": as_param(quats), "log_scales": as_param(log_scales),
            "opacity_logits": as_param(opacity_logits), "sh_dc": as_param(sh_dc),
        }
        rates = dict(LR)
        if lang is not None:
            self.params["lang"] = as_param(lang)
            rates["lang"] = LANG_LR
        self.is_object = torch.as_tensor(np.asarray(is_object, bool), device=self.device)
        self.scene_scale = float(scene_scale)
        self.optimizer = torch.optim.Adam(
            [{"params": [self.params[k]], "lr": rates[k] * (self.scene_scale if k == "means" else 1.0), "name": k, "eps": 1e-15}
             for k in rates]
        )
        self.reset_stats()

    # construction ---------------------------------------------------------------------------
    @classmethod
    def from_points(cls, points_ego: np.ndarray, colours: np.ndarray, boxes=(), config: InitConfig = InitConfig(),
                    device="cpu", lang_dim: int = 0) -> "GaussianModel":
        """Return a model seeded from LiDAR points [N, 3] and their colours [N, 3], denser inside `boxes`
        (with zero language latents [N, lang_dim] when `lang_dim` > 0)."""
        from scipy.spatial import cKDTree

        points_ego = np.asarray(points_ego, np.float64)
        near = np.hypot(points_ego[:, 0], points_ego[:, 1]) <= config.max_range
        points_ego, colours = points_ego[near], np.asarray(colours)[near]
        inside = points_in_boxes(points_ego, boxes, config.box_margin)
        obj_idx = np.nonzero(inside)[0][voxel_downsample(points_ego[inside], config.object_voxel)]
        bg_idx = np.nonzero(~inside)[0][voxel_downsample(points_ego[~inside], config.voxel)]
        idx = np.concatenate([obj_idx, bg_idx])
        if len(idx) == 0:
            raise InvalidValueError("GaussianModel.from_points: no LiDAR points to initialise from")
        pts = points_ego[idx]
        k = min(4, len(pts))
        dist, _ = cKDTree(pts).query(pts, k=k)
        d = np.sqrt(np.mean(np.square(dist[:, 1:]), axis=1)) if k > 1 else np.full(len(pts), config.voxel)
        scale = np.clip(d, 0.01, config.max_scale)
        log_scales = np.log(np.repeat(scale[:, None], 3, axis=1))
        quats = np.tile([1.0, 0.0, 0.0, 0.0], (len(pts), 1))
        logit = math.log(config.init_opacity / (1 - config.init_opacity))
        sh_dc = (np.clip(colours[idx], 0, 1) - 0.5) / SH_C0
        extent = np.linalg.norm(pts - pts.mean(0), axis=1)
        scene_scale = float(np.percentile(extent, 90)) * 1.1 if len(pts) > 1 else 1.0
        is_object = np.zeros(len(pts), bool)
        is_object[: len(obj_idx)] = True
        lang = np.zeros((len(pts), int(lang_dim)), np.float32) if lang_dim else None
        return cls(pts, quats, log_scales, np.full(len(pts), logit), sh_dc, is_object, scene_scale, device, lang)

    def __len__(self) -> int:
        return int(self.params["means"].shape[0])

    def colours(self):
        """Return the SH-0 RGB colours [N, 3] (differentiable)."""
        return 0.5 + SH_C0 * self.params["sh_dc"]

    @property
    def lang_dim(self) -> int:
        """Return the size of the language latents (0 without them)."""
        return int(self.params["lang"].shape[1]) if "lang" in self.params else 0

    def tensors(self):
        """Return (means, quats, log_scales, opacity_logits) for the rasterizer."""
        p = self.params
        return p["means"], p["quats"], p["log_scales"], p["opacity_logits"]

    def to_cloud(self) -> GaussianCloud:
        """Return the Gaussians as numpy arrays for the PLY writer."""
        p = {k: v.detach().cpu().numpy() for k, v in self.params.items()}
        quats = p["quats"] / np.linalg.norm(p["quats"], axis=1, keepdims=True)
        return GaussianCloud(p["means"], quats, p["log_scales"], p["opacity_logits"], p["sh_dc"], lang=p.get("lang"))

    def state_dict(self) -> dict:
        return {"params": {k: v.detach().cpu() for k, v in self.params.items()}, "is_object": self.is_object.cpu(),
                "scene_scale": self.scene_scale, "optimizer": self.optimizer.state_dict()}

    @classmethod
    def from_state_dict(cls, state: dict, device="cpu") -> "GaussianModel":
        p = state["params"]
        model = cls(p["means"].numpy(), p["quats"].numpy(), p["log_scales"].numpy(), p["opacity_logits"].numpy(),
                    p["sh_dc"].numpy(), state["is_object"].numpy(), state["scene_scale"], device,
                    p["lang"].numpy() if "lang" in p else None)
        model.optimizer.load_state_dict(state["optimizer"])
        return model

    # density control --------------------------------------------------------------------------
    def reset_stats(self) -> None:
        import torch

        self.grad2d = torch.zeros(len(self), device=self.device)
        self.count = torch.zeros(len(self), device=self.device)

    def accumulate_grad2d(self, means2d_grad, visible, width: int, height: int) -> None:
        """Add the view-space gradient norms [V, N, 2] of the visible [V, N] Gaussians (gsplat's normalisation)."""
        import torch

        if means2d_grad is None:
            return
        g = means2d_grad.detach().clone()
        V = g.shape[0]
        g[..., 0] *= width / 2.0 * V
        g[..., 1] *= height / 2.0 * V
        norms = torch.linalg.norm(g, dim=-1) * visible
        self.grad2d += norms.sum(0)
        self.count += visible.float().sum(0)

    def _reindex(self, src, replaced: dict | None = None) -> None:
        """Rebuild every parameter as old[src] (then overwrite `replaced[name]` rows), carrying Adam state."""
        import torch

        n_old = len(self)
        for group in self.optimizer.param_groups:
            name = group["name"]
            old = group["params"][0]
            new_value = old.detach()[src].clone()
            if replaced and name in replaced:
                rows, values = replaced[name]
                new_value[rows] = values
            new = torch.nn.Parameter(new_value)
            state = self.optimizer.state.pop(old, None)
            if state:
                for key in ("exp_avg", "exp_avg_sq"):
                    fresh = state[key][src].clone()
                    fresh[src >= n_old] = 0
                    if replaced and name in replaced:
                        fresh[replaced[name][0]] = 0
                    state[key] = fresh
                self.optimizer.state[new] = state
            group["params"][0] = new
            self.params[name] = new
        self.is_object = self.is_object[src]

    def densify_and_prune(self, config: DensifyConfig, step: int) -> dict:
        """Clone small and split large high-gradient Gaussians, prune faint/huge ones; return counts."""
        import torch

        with torch.no_grad():
            avg = self.grad2d / self.count.clamp(min=1)
            high = (avg > config.grow_grad2d) & (self.count > 0)
            max_scale = torch.exp(self.params["log_scales"]).max(dim=1).values
            small = max_scale <= config.grow_scale3d * self.scene_scale
            room = max(0, config.max_gaussians - len(self))
            clone = torch.nonzero(high & small).reshape(-1)[:room]
            split = torch.nonzero(high & ~small).reshape(-1)[: max(0, room - len(clone))]
            n = len(self)
            # split: each parent becomes two children sampled from it, scales / 1.6 (3DGS)
            from ovrecon.splat.projection import quat_scale_to_covariance

            cov = quat_scale_to_covariance(self.params["quats"][split], self.params["log_scales"][split])
            L = torch.linalg.cholesky(cov + 1e-9 * torch.eye(3))
            offsets = (L @ torch.randn(len(split), 3, 2)).transpose(1, 2)  # [S, 2, 3]
            centres = self.params["means"][split][:, None, :] + offsets
            src = torch.cat([torch.arange(n), clone, split])
            rows_parent, rows_child = split, torch.arange(n + len(clone), n + len(clone) + len(split))
            new_log = self.params["log_scales"][split] - math.log(1.6)
            replaced = {
                "means": (torch.cat([rows_parent, rows_child]), torch.cat([centres[:, 0], centres[:, 1]])),
                "log_scales": (torch.cat([rows_parent, rows_child]), torch.cat([new_log, new_log])),
            }
            self._reindex(src, replaced)
            opac = torch.sigmoid(self.params["opacity_logits"])
            prune = opac < config.prune_opa
            if step > config.reset_every:
                prune |= torch.exp(self.params["log_scales"]).max(dim=1).values > config.prune_scale3d * self.scene_scale
            if bool(prune.all()):
                prune[torch.argmax(opac)] = False  # never prune everything
            keep = torch.nonzero(~prune).reshape(-1)
            self._reindex(keep)
            self.reset_stats()
        return {"cloned": int(len(clone)), "split": int(len(split)), "pruned": int(prune.sum()), "total": len(self)}

    def reset_opacity(self, config: DensifyConfig) -> None:
        """Clamp every opacity to at most 2 x prune_opa (3DGS's periodic reset), zeroing its Adam state."""
        import torch

        with torch.no_grad():
            cap = math.log(2 * config.prune_opa / (1 - 2 * config.prune_opa))
            self.params["opacity_logits"].clamp_(max=cap)
            state = self.optimizer.state.get(self.params["opacity_logits"])
            if state:
                state["exp_avg"].zero_()
                state["exp_avg_sq"].zero_()
