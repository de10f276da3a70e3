"""BAGD teacher targets: the teacher's top-alpha Gaussian per BEV cell, as a grid aligned with the student's.

Convention:
    The teacher is a `reconstruct` output (gaussians.ply + metrics.json): its Gaussians live in
    the ego frame of the run's first keyframe ("reference", ``metrics["keyframes"][0]``). For a
    sample, they are moved into that sample's ego frame through the global frame (a static scene
    is assumed, as BAGS does) and rendered with the orthographic BEV camera
    (`ovrecon.splat.rasterize.rasterize_bev`, the rasterizer's own top-1 ids). Cell (i, j) of the
    grid is BEV cell (i, j) of DESIGN.md's axes. For ``top_k = 1`` the target is the rasterizer's
    top-1 contributor (largest w = alpha T); for ``top_k > 1`` the K largest w under the same
    compositing rules (`top_k_contributors`, exact, row chunks). Cells without a Gaussian
    (w = 0) are masked out.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ovrecon.errors import CorruptFileError, InvalidValueError, MissingFileError

MAX_TOP_K = 16
MAX_CHUNK_PAIRS = 1 << 23  # cells x candidate Gaussians per dense chunk of `top_k_contributors`


@dataclass(frozen=True, eq=False)
class TeacherTargets:
    """K teacher Gaussians per BEV cell (torch tensors, no gradient).

    Attributes:
        means: [K, S, S, 3] ego frame of the sample; covariances: [K, S, S, 3, 3];
        opacities: [K, S, S]; weights: [K, S, S] their w = alpha T at the cell (0 = none);
        index: [K, S, S] long Gaussian index, -1 where none; mask: [K, S, S] bool (w > 0).
    """

    means: "object"
    covariances: "object"
    opacities: "object"
    weights: "object"
    index: "object"

    @property
    def mask(self):
        return self.index >= 0

    @property
    def top_k(self) -> int:
        return int(self.index.shape[0])


@dataclass(frozen=True, eq=False)
class Teacher:
    """A teacher's Gaussians in its reference ego frame (torch tensors) and that frame's pose."""

    means: "object"  # [N, 3]
    quats: "object"  # [N, 4] wxyz
    log_scales: "object"  # [N, 3]
    opacity_logits: "object"  # [N]
    T_global_ref: np.ndarray  # [4, 4]
    source: str

    def in_frame(self, T_sample_ref: np.ndarray):
        """Return (means, quats) moved by the rigid 4x4 `T_sample_ref` (reference ego -> sample ego)."""
        import torch

        from ovrecon.geometry import matrix_to_quat

        R = torch.as_tensor(T_sample_ref[:3, :3], dtype=self.means.dtype)
        t = torch.as_tensor(T_sample_ref[:3, 3], dtype=self.means.dtype)
        qw, qx, qy, qz = (float(v) for v in matrix_to_quat(T_sample_ref[:3, :3]))
        bw, bx, by, bz = self.quats.unbind(-1)
        quats = torch.stack([qw * bw - qx * bx - qy * by - qz * bz, qw * bx + qx * bw + qy * bz - qz * by,
                             qw * by - qx * bz + qy * bw + qz * bx, qw * bz + qx * by - qy * bx + qz * bw], -1)
        return self.means @ R.T + t, quats


def load_teacher(recon_dir: str | Path, scene) -> Teacher:
    """Return the `Teacher` of a `reconstruct` output folder of `scene` (gaussians.ply + metrics.json)."""
    import torch

    from ovrecon.splat.ply import read_ply

    recon_dir = Path(recon_dir)
    metrics_path = recon_dir / "metrics.json"
    if not metrics_path.is_file():
        raise MissingFileError(metrics_path, "no metrics.json: not a finished `ovrecon reconstruct` output")
    try:
        metrics = json.loads(metrics_path.read_text(encoding="utf-8"))
        ref_token = metrics["keyframes"][0]
    except (ValueError, KeyError, IndexError, TypeError) as exc:
        raise CorruptFileError(metrics_path, f"no keyframes list ({type(exc).__name__}: {exc})") from None
    tokens = {s.token: s for s in scene.samples}
    if ref_token not in tokens:
        raise InvalidValueError(f"{metrics_path}: reference keyframe {ref_token} is not in scene {scene.name}")
    cloud = read_ply(recon_dir / "gaussians.ply")
    as_t = lambda a: torch.as_tensor(np.asarray(a, np.float32))  # noqa: E731
    return Teacher(as_t(cloud.means), as_t(cloud.quats), as_t(cloud.log_scales), as_t(cloud.opacity_logits),
                   np.asarray(tokens[ref_token].T_global_ego.matrix), str(recon_dir))


def top_k_contributors(means, quats, log_scales, opacity_logits, bev, top_k: int):
    """Return (index [K, S, S] long, -1 = none; weight [K, S, S]) of the K largest w = alpha T per BEV cell.

    The compositing rules are those of `ovrecon.splat.composite` (alpha clamp 0.99, skip below
    1/255, stop where T falls below 1e-4), evaluated densely per chunk of rows against the
    Gaussians whose 1/255 ellipse box meets those rows. Weights are ranked descending; ties keep
    the nearer (higher) Gaussian first.
    """
    import torch

    from ovrecon.splat.composite import ALPHA_MAX, ALPHA_MIN, T_MIN
    from ovrecon.splat.projection import BEVCamera, project_bev

    if not 1 <= top_k <= MAX_TOP_K:
        raise InvalidValueError(f"top_k: expected 1..{MAX_TOP_K}, got {top_k}")
    cam = bev if isinstance(bev, BEVCamera) else BEVCamera.from_grid(bev)
    with torch.no_grad():
        p = project_bev(means, quats, log_scales, opacity_logits, cam)
        S = p.width
        index = torch.full((top_k, S * S), -1, dtype=torch.long)
        weight = torch.zeros(top_k, S * S, dtype=means.dtype)
        ids = torch.nonzero(p.valid).reshape(-1)
        ids = ids[torch.argsort(p.depths[ids], stable=True)]
        m2, ext = p.means2d[ids], p.extents[ids]
        row = 0
        while row < S:
            # rows per chunk so that cells x candidates stays bounded (at least one row)
            rows = 1
            cand = ids[(m2[:, 1] + ext[:, 1] > row) & (m2[:, 1] - ext[:, 1] < row + 1)]
            while row + rows < S and S * rows * 2 * max(1, cand.numel()) <= MAX_CHUNK_PAIRS:
                rows *= 2
                sel = (m2[:, 1] + ext[:, 1] > row) & (m2[:, 1] - ext[:, 1] < min(S, row + rows))
                cand = ids[sel]
            rows = min(rows, S - row)
            if cand.numel():
                ii, jj = torch.meshgrid(torch.arange(row, row + rows), torch.arange(S), indexing="ij")
                u = (jj.reshape(-1).to(means.dtype) + 0.5)[:, None]
                v = (ii.reshape(-1).to(means.dtype) + 0.5)[:, None]
                dx = u - p.means2d[cand, 0][None, :]
                dy = v - p.means2d[cand, 1][None, :]
                A, B, C = p.conics[cand, 0], p.conics[cand, 1], p.conics[cand, 2]
                power = -0.5 * (A * dx * dx + C * dy * dy) - B * dx * dy
                raw = p.opacities[cand] * torch.exp(power)
                use = (power <= 0) & (raw >= ALPHA_MIN)
                alpha = torch.where(use, raw.clamp(max=ALPHA_MAX), torch.zeros_like(raw))
                T_after = torch.cumprod(1.0 - alpha, dim=1)
                T = torch.cat([torch.ones_like(T_after[:, :1]), T_after[:, :-1]], dim=1)
                w = torch.where(T_after >= T_MIN, alpha * T, torch.zeros_like(alpha))
                k = min(top_k, cand.numel())
                # stable descending order: sort by -w with the depth rank as tie-break (stable sort)
                order = torch.argsort(-w, dim=1, stable=True)[:, :k]
                best_w = torch.gather(w, 1, order)
                best = torch.where(best_w > 0, cand[order], torch.full_like(order, -1))
                cells = slice(row * S, (row + rows) * S)
                index[:k, cells] = best.T
                weight[:k, cells] = torch.where(best_w > 0, best_w, torch.zeros_like(best_w)).T
            row += rows
    return index.reshape(top_k, S, S), weight.reshape(top_k, S, S)


def teacher_targets(means, quats, log_scales, opacity_logits, bev=None, top_k: int = 1, config=None) -> TeacherTargets:
    """Return the `TeacherTargets` of Gaussians (already in the sample's ego frame) on a BEV grid/camera.

    Args:
        means: [N, 3]; quats: [N, 4] wxyz; log_scales: [N, 3]; opacity_logits: [N] (torch).
        bev: `BEVGrid` or `BEVCamera` (default: the 200 x 200 grid).
        top_k: targets per cell; 1 uses the rasterizer's top-1 ids.
        config: `RasterConfig` of the top-1 render.
    """
    import torch

    from ovrecon.splat.projection import BEVCamera, quat_scale_to_covariance
    from ovrecon.splat.rasterize import RasterConfig, rasterize_bev

    bev = bev if bev is not None else BEVCamera()
    with torch.no_grad():
        if top_k == 1:
            features = torch.zeros(means.shape[0], 1, dtype=means.dtype)
            out = rasterize_bev(means, quats, log_scales, opacity_logits, features, bev, config or RasterConfig(backend="auto"))
            index, weight = out.top1_index[None], out.top1_weight[None]
        else:
            index, weight = top_k_contributors(means, quats, log_scales, opacity_logits, bev, top_k)
        safe = index.clamp(min=0)
        covs = quat_scale_to_covariance(quats, log_scales)
        none = (index < 0)
        mu = means[safe]
        cov = covs[safe]
        mu[none] = 0.0
        cov[none] = torch.eye(3, dtype=means.dtype)
        opac = torch.where(none, torch.zeros_like(weight), torch.sigmoid(opacity_logits)[safe])
    return TeacherTargets(mu, cov, opac, weight, index)


def sample_targets(teacher: Teacher, sample, bev=None, top_k: int = 1, config=None) -> TeacherTargets:
    """Return the `TeacherTargets` of `teacher` on the BEV grid of `sample` (its own ego frame)."""
    T_sample_ref = np.linalg.inv(np.asarray(sample.T_global_ego.matrix)) @ teacher.T_global_ref
    means, quats = teacher.in_frame(T_sample_ref)
    return teacher_targets(means, quats, teacher.log_scales, teacher.opacity_logits, bev, top_k, config)
