"""Teacher targets: top-1 ids against the dense reference renderer, top-K against dense per-Gaussian weights, frames."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from ovrecon.distill.targets import Teacher, load_teacher, teacher_targets, top_k_contributors  # noqa: E402
from ovrecon.errors import InvalidValueError, MissingFileError  # noqa: E402
from ovrecon.splat.projection import BEVCamera, quat_scale_to_covariance  # noqa: E402
from ovrecon.splat.rasterize import rasterize_dense  # noqa: E402

BEV = BEVCamera(half_extent=8.0, resolution=0.5)  # 32 x 32 cells


def bev_gaussians(n: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.rand(*s, generator=g, dtype=torch.float64)  # noqa: E731
    means = torch.stack([(r(n) - 0.5) * 14, (r(n) - 0.5) * 14, r(n) * 3], -1)
    quats = torch.randn(n, 4, generator=g, dtype=torch.float64)
    log_scales = -1.2 + r(n, 3) * 1.2
    opacity_logits = torch.randn(n, generator=g, dtype=torch.float64) + 0.5
    return means, quats, log_scales, opacity_logits


def test_top1_targets_match_the_dense_reference():
    means, quats, log_scales, op = bev_gaussians(60)
    tt = teacher_targets(means, quats, log_scales, op, BEV)
    ref = rasterize_dense(means, quats, log_scales, op, torch.zeros(60, 1, dtype=torch.float64), BEV)
    assert torch.equal(tt.index[0], ref.top1_index)
    assert torch.allclose(tt.weights[0], ref.top1_weight)
    hit = ref.top1_index >= 0
    assert hit.any() and (~hit).any()  # some cells covered, some empty (masked out)
    assert torch.equal(tt.mask[0], hit)
    covs = quat_scale_to_covariance(quats, log_scales)
    assert torch.allclose(tt.means[0][hit], means[ref.top1_index[hit]])
    assert torch.allclose(tt.covariances[0][hit], covs[ref.top1_index[hit]])
    assert torch.allclose(tt.opacities[0][hit], torch.sigmoid(op)[ref.top1_index[hit]])
    assert float(tt.opacities[0][~hit].abs().sum()) == 0.0


def test_top_k_are_the_k_largest_dense_weights():
    means, quats, log_scales, op = bev_gaussians(40, seed=1)
    # one-hot features make the dense renderer return every Gaussian's weight w_k at every cell
    dense = rasterize_dense(means, quats, log_scales, op, torch.eye(40, dtype=torch.float64), BEV).features  # [S, S, N]
    index, weight = top_k_contributors(means, quats, log_scales, op, BEV, 3)
    want_w, want_i = torch.sort(dense, dim=-1, descending=True, stable=True)
    for k in range(3):
        assert torch.allclose(weight[k], want_w[..., k], atol=1e-12)
        has = want_w[..., k] > 0
        assert torch.equal(index[k][has], want_i[..., k][has])
        assert bool((index[k][~has] == -1).all())
    # K = 1 of the dense path is the rasterizer's top-1
    i1, _ = top_k_contributors(means, quats, log_scales, op, BEV, 1)
    assert torch.equal(i1, teacher_targets(means, quats, log_scales, op, BEV).index)
    with pytest.raises(InvalidValueError, match="top_k: expected 1..16, got 0"):
        top_k_contributors(means, quats, log_scales, op, BEV, 0)


def test_teacher_moves_into_the_sample_frame():
    means, quats, log_scales, op = bev_gaussians(5, seed=2)
    teacher = Teacher(means, quats, log_scales, op, np.eye(4), "test")
    yaw = 0.4
    T = np.eye(4)
    T[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]
    T[:3, 3] = [1.0, -2.0, 0.5]
    m, q = teacher.in_frame(T)
    R = torch.as_tensor(T[:3, :3])
    assert torch.allclose(m, means @ R.T + torch.as_tensor(T[:3, 3]))
    cov_in = quat_scale_to_covariance(q, log_scales)
    assert torch.allclose(cov_in, R @ quat_scale_to_covariance(quats, log_scales) @ R.T, atol=1e-10)


def test_load_teacher_reads_ply_and_reference_keyframe(data_samples, tmp_path):
    from ovrecon.dataset import open_dataset
    from ovrecon.splat.model import SH_C0
    from ovrecon.splat.ply import GaussianCloud, write_ply

    scene = open_dataset(data_samples).scene("synth-0001")
    with pytest.raises(MissingFileError, match="metrics.json: no metrics.json"):
        load_teacher(tmp_path, scene)
    means, quats, log_scales, op = (t.numpy().astype(np.float32) for t in bev_gaussians(7, seed=3))
    quats = quats / np.linalg.norm(quats, axis=1, keepdims=True)
    write_ply(tmp_path / "gaussians.ply", GaussianCloud(means, quats, log_scales, op, np.full((7, 3), 0.5 / SH_C0)), 0)
    (tmp_path / "metrics.json").write_text(json.dumps({"keyframes": [scene.samples[3].token]}))
    teacher = load_teacher(tmp_path, scene)
    assert np.allclose(teacher.means.numpy(), means) and np.allclose(teacher.T_global_ref, scene.samples[3].T_global_ego.matrix)
    (tmp_path / "metrics.json").write_text(json.dumps({"keyframes": ["nope"]}))
    with pytest.raises(InvalidValueError, match="reference keyframe nope is not in scene synth-0001"):
        load_teacher(tmp_path, scene)
