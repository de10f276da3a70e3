"""The student network: shapes, cosine logits, its top-1 cell Gaussians, a transformers backbone, bad input, checkpoints."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from ovrecon.distill.student import Student, StudentConfig  # noqa: E402
from ovrecon.errors import ConfigError, CorruptFileError, ShapeError  # noqa: E402
from ovrecon.geometry import Camera, RigidTransform  # noqa: E402

R_EGO_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def rig(width=32, height=16):
    cams = []
    for i, yaw in enumerate(np.radians([0, -60, 60])):
        Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        K = np.array([[16.0, 0, width / 2], [0, 16.0, height / 2], [0, 0, 1]])
        cams.append(Camera(f"C{i}", K, width, height, RigidTransform.from_rt(Rz @ R_EGO_CAM, np.array([0, 0, 1.5]), "ego", f"cam:C{i}")))
    return cams


CONFIG = StudentConfig(image_width=32, image_height=16, backbone_channels=8, feature_channels=4, depth_bins=8,
                       bev_half_extent=8.0, bev_resolution=0.5, decoder_channels=4, embed_dim=6)


def test_forward_gives_cosine_logits_on_the_bev_grid():
    torch.manual_seed(0)
    st = Student(CONFIG).eval()
    emb = torch.nn.functional.normalize(torch.randn(3, 6), dim=1)
    with torch.no_grad():
        out = st(torch.rand(3, 3, 16, 32), rig(), emb)
    assert out.logits.shape == (3, 32, 32) and out.bev_features.shape == (4, 32, 32)
    scale, bias = float(st.module.logit_scale.detach().exp()), float(st.module.logit_bias.detach())
    cos = (out.logits - bias) / scale
    assert float(cos.abs().max()) <= 1.0 + 1e-5  # scale * cosine + bias
    # the same embedding twice gives the same logits: the head is a cosine against each row
    with torch.no_grad():
        twice = st(torch.rand(3, 3, 16, 32), rig(), torch.cat([emb[:1], emb[:1]]))
    assert torch.allclose(twice.logits[0], twice.logits[1])


def test_cell_gaussians_are_the_top1_pixel_gaussians():
    torch.manual_seed(1)
    st = Student(CONFIG).eval()
    with torch.no_grad():
        out = st(torch.rand(3, 3, 16, 32), rig(), torch.nn.functional.normalize(torch.randn(2, 6), dim=1))
    means, covs, mask = out.cell_gaussians()
    assert mask.any()
    i, j = torch.nonzero(mask)[0]
    k = out.top1_index[i, j]
    assert torch.equal(means[i, j], out.gaussians.means[k]) and torch.equal(covs[i, j], out.gaussians.covariances[k])


def test_gradients_reach_the_backbone_through_the_splat():
    torch.manual_seed(2)
    st = Student(CONFIG).train()
    out = st(torch.rand(3, 3, 16, 32), rig(), torch.nn.functional.normalize(torch.randn(2, 6), dim=1))
    out.logits.sum().backward()
    first = next(st.module["backbone"].parameters())
    depth_head = st.module["heads"].weight
    assert first.grad is not None and float(first.grad.abs().sum()) > 0
    assert float(depth_head.grad[:CONFIG.depth_bins].abs().sum()) > 0  # the depth bins get gradient via the splat


def test_transformers_backbone_from_a_folder(tmp_path):
    transformers = pytest.importorskip("transformers")
    config = transformers.ResNetConfig(num_channels=3, embedding_size=8, hidden_sizes=[8, 12, 16, 16], depths=[1, 1, 1, 1],
                                       layer_type="basic", out_features=["stage2"])
    transformers.ResNetBackbone(config).save_pretrained(tmp_path / "resnet")
    cfg = StudentConfig(**{**CONFIG.to_dict(), "backbone": str(tmp_path / "resnet")})
    st = Student(cfg).eval()
    with torch.no_grad():
        out = st(torch.rand(3, 3, 16, 32), rig(), torch.nn.functional.normalize(torch.randn(2, 6), dim=1))
    assert out.logits.shape == (2, 32, 32)
    assert out.gaussians.pixel.max() < 3 * 2 * 4  # a stride-8 map: 2 x 4 pixels per 16 x 32 image
    with pytest.raises(ConfigError, match="--backbone .*nope: no such model directory"):
        Student(StudentConfig(**{**CONFIG.to_dict(), "backbone": str(tmp_path / "nope")}))


def test_bad_input_is_refused():
    st = Student(CONFIG)
    emb = torch.zeros(2, 6)
    with pytest.raises(ShapeError, match=r"images: expected shape \(3, 3, 16, 32\), got \(3, 3, 16, 30\)"):
        st(torch.rand(3, 3, 16, 30), rig(), emb)
    with pytest.raises(ShapeError, match=r"text_embeddings: expected shape \(K, 6\), got \(2, 5\)"):
        st(torch.rand(3, 3, 16, 32), rig(), torch.zeros(2, 5))
    with pytest.raises(ConfigError, match="image_width: expected 16..2048, got 8"):
        StudentConfig(image_width=8)
    with pytest.raises(ConfigError, match="BEV grid: 2 \\* half_extent / resolution must be a multiple of 4"):
        StudentConfig(bev_half_extent=50.0, bev_resolution=0.3)


def test_checkpoints_load_weights_only(tmp_path):
    from ovrecon.distill.train import load_checkpoint

    class Evil:
        def __reduce__(self):
            return (print, ("this would run",))

    torch.save({"format": "ovrecon-student-1", "x": Evil()}, tmp_path / "checkpoint.pt")
    with pytest.raises(CorruptFileError, match="refused or unreadable checkpoint \\(weights_only=True\\)"):
        load_checkpoint(tmp_path)
    torch.save({"format": "other"}, tmp_path / "checkpoint.pt")
    with pytest.raises(CorruptFileError, match="not an ovrecon student checkpoint"):
        load_checkpoint(tmp_path / "checkpoint.pt")


def test_tta_averages_the_four_bev_mirrors_mapped_back_onto_the_grid():
    from ovrecon.distill.predict import predict_raster, tta_logits
    from ovrecon.geometry import BEVGrid

    torch.manual_seed(5)
    st = Student(CONFIG).eval()
    images, emb = torch.rand(3, 3, 16, 32), torch.nn.functional.normalize(torch.randn(2, 6), dim=1)
    with torch.no_grad():
        got = tta_logits(st, images, rig(), emb)
        # reference: one pass per mirror; rows run along ego x and columns along ego y, so a
        # mirror of x is a flip of the rows and a mirror of y one of the columns
        views = []
        for mx, my in ((1, 1), (-1, 1), (1, -1), (-1, -1)):
            logits = st(images, rig(), emb, bev_transform=np.diag([mx, my, 1.0])).logits
            dims = [d for d, m in ((-2, mx), (-1, my)) if m < 0]
            views.append(torch.flip(logits, dims) if dims else logits)
        plain = st(images, rig(), emb).logits
    assert torch.allclose(got, torch.stack(views).mean(0), atol=1e-5)
    assert not torch.allclose(got, plain, atol=1e-3)  # the mirrors do see another layout
    raster, probs = predict_raster(st, images, rig(), emb, ["a", "b"], BEVGrid(8.0, 0.5), 0.5, tta=True)
    assert np.allclose(probs, torch.sigmoid(got).numpy(), atol=1e-6)
    assert np.array_equal(raster.labels, (probs >= 0.5).astype(np.uint8))
