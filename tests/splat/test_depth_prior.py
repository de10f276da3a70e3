"""Depth priors: IP-Basic completion, least-squares alignment, the mono model through a tiny saved model."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import front_camera

from ovrecon.errors import InvalidValueError
from ovrecon.splat.depth_prior import (
    MonoDepth, align_scale_shift, complete_depth, depth_prior, sparse_lidar_depth,
)


def _wall_points(depth=8.0, n=4000, seed=0):
    rng = np.random.default_rng(seed)
    # a wall at x = depth, scanned by 16 "rings" (rows of points at fixed elevations)
    rings = np.linspace(-2.0, 2.0, 16)
    y = rng.uniform(-6, 6, n)
    z = rings[rng.integers(0, 16, n)]
    return np.stack([np.full(n, depth), y, z], 1)


def test_sparse_depth_keeps_the_nearest_return():
    cam = front_camera()
    pts = np.array([[5.0, 0.0, 0.0], [9.0, 0.0, 0.0]])
    d = sparse_lidar_depth(pts, cam)
    assert d[20, 24] == pytest.approx(5.0) and (d > 0).sum() == 1


def test_completion_fills_ring_gaps_with_the_wall_depth():
    cam = front_camera(width=96, height=80, f=60.0)
    sparse = sparse_lidar_depth(_wall_points(), cam)
    assert (sparse > 0).mean() < 0.3
    dense = complete_depth(sparse)
    rows = slice(30, 50)  # inside the scanned band
    filled = dense[rows, 10:86]
    assert (filled > 0).mean() > 0.95
    np.testing.assert_allclose(filled[filled > 0], 8.0, atol=0.05)


def test_align_scale_shift_recovers_the_affine_map():
    rng = np.random.default_rng(1)
    pred = rng.uniform(0, 1, (20, 30)).astype(np.float32)
    target = np.where(rng.uniform(size=pred.shape) < 0.2, 3.0 * pred + 2.0, 0.0)
    aligned, s, t = align_scale_shift(pred, target)
    assert (s, t) == (pytest.approx(3.0, rel=1e-5), pytest.approx(2.0, abs=1e-5))
    with pytest.raises(InvalidValueError, match="fewer than 2 pixels"):
        align_scale_shift(pred, np.zeros_like(pred))


def test_camera_with_no_valid_depth_is_an_error():
    with pytest.raises(InvalidValueError, match=r"^CAM_FRONT: no LiDAR point projects into the camera, no valid depth$"):
        depth_prior("lidar", np.array([[-5.0, 0.0, 0.0]]), front_camera())
    with pytest.raises(InvalidValueError, match=r"depth prior: expected one of"):
        depth_prior("stereo", _wall_points(), front_camera())


def test_mono_prior_through_a_tiny_saved_model(tmp_path, monkeypatch):
    transformers = pytest.importorskip("transformers")
    torch = pytest.importorskip("torch")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    torch.manual_seed(0)
    config = transformers.DPTConfig(
        hidden_size=16, num_hidden_layers=4, num_attention_heads=2, intermediate_size=32, image_size=32,
        patch_size=8, backbone_out_indices=[0, 1, 2, 3], neck_hidden_sizes=[8, 8, 8, 8], fusion_hidden_size=8,
        head_in_index=-1, reassemble_factors=[4, 2, 1, 0.5],
    )
    transformers.DPTForDepthEstimation(config).save_pretrained(tmp_path / "tiny-depth")
    mono = MonoDepth(tmp_path / "tiny-depth")
    cam = front_camera()
    image = np.random.default_rng(2).uniform(size=(40, 48, 3)).astype(np.float32)
    prior = depth_prior("mono", _wall_points(), cam, image=image, mono=mono)
    assert prior.shape == (40, 48) and np.isfinite(prior).all()
    # aligned to the LiDAR: the mean over LiDAR pixels matches the wall depth
    sparse = sparse_lidar_depth(_wall_points(), cam)
    assert float(prior[sparse > 0].mean()) == pytest.approx(8.0, abs=0.05)


def test_mono_model_missing_locally(tmp_path):
    pytest.importorskip("transformers")
    from ovrecon.errors import OvreconError

    with pytest.raises(OvreconError, match=r"not found locally \(no download is attempted\)"):
        MonoDepth(tmp_path / "nope")
