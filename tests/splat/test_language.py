"""Lang-BAGS latents as one more feature channel: same rasterizer call as colour (values and gradients against
the dense reference, in a camera and in BEV), the loss terms, densification, checkpoints and PLY properties."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from conftest import front_camera, random_gaussians  # noqa: E402

from ovrecon.errors import CorruptFileError  # noqa: E402
from ovrecon.splat import reconstruct as recon  # noqa: E402
from ovrecon.splat.language import LanguageTargets, _lookup, resize_ids  # noqa: E402
from ovrecon.splat.losses import LossWeights, language_loss  # noqa: E402
from ovrecon.splat.model import DensifyConfig, GaussianModel  # noqa: E402
from ovrecon.splat.ply import GaussianCloud, read_ply, write_ply  # noqa: E402
from ovrecon.splat.projection import BEVCamera  # noqa: E402
from ovrecon.splat.rasterize import RasterConfig, rasterize_dense  # noqa: E402


def _model(n=40, seed=0, k=3):
    means, quats, log_scales, logits, colours = random_gaussians(n, seed=seed, dtype=torch.float32)
    g = torch.Generator().manual_seed(seed + 1)
    lang = torch.randn(n, k, generator=g)
    sh_dc = (colours.numpy() - 0.5) / 0.28209479177387814
    return GaussianModel(means.numpy(), quats.numpy(), log_scales.numpy(), logits.numpy(), sh_dc, np.ones(n, bool),
                         lang=lang.numpy())


def _view(cameras, lang=None):
    V, (H, W) = len(cameras), (cameras[0].height, cameras[0].width)
    z = torch.zeros
    return recon._View("tok", cameras, z(V, H, W, 3), z(V, H, W, dtype=torch.bool), z(V, H, W), z(V, H, W),
                       z(200, 200, dtype=torch.bool), [], np.eye(4), lang)


def test_latents_render_with_colour_in_one_call_and_match_the_dense_reference():
    model = _model()
    cam = front_camera()
    out, bev = recon._render_step(model, _view([cam]), None, RasterConfig(), True)
    assert out.features.shape == (1, 40, 48, 3 + 1 + 3) and bev.features.shape == (200, 200, 3)
    means, quats, log_scales, logits = model.tensors()
    lang = model.params["lang"]
    dense = rasterize_dense(means, quats, log_scales, logits, lang, cam)
    dense_bev = rasterize_dense(means, quats, log_scales, logits, lang, BEVCamera())
    assert float(dense.alpha.detach().max()) > 0.5 and float(dense_bev.alpha.detach().max()) > 0.5
    np.testing.assert_allclose(out.features[0, ..., 4:].detach().numpy(), dense.features.detach().numpy(), atol=2e-5)
    np.testing.assert_allclose(bev.features.detach().numpy(), dense_bev.features.detach().numpy(), atol=2e-5)
    colour_dense = rasterize_dense(means, quats, log_scales, logits, model.colours(), cam)
    np.testing.assert_allclose(out.features[0, ..., :3].detach().numpy(), colour_dense.features.detach().numpy(), atol=2e-5)


def test_language_loss_gradients_match_the_dense_reference():
    model = _model(seed=3)
    cam = front_camera()
    g = torch.Generator().manual_seed(5)
    target = torch.nn.functional.normalize(torch.randn(40, 48, 3, generator=g), dim=-1)
    valid = torch.rand(40, 48, generator=g) > 0.3
    bev_target = torch.nn.functional.normalize(torch.randn(200, 200, 3, generator=g), dim=-1)
    bev_valid = torch.rand(200, 200, generator=g) > 0.5

    def grads(render):
        loss = render()
        names = ["lang", "means", "log_scales"]
        return torch.autograd.grad(loss, [model.params[k] for k in names])

    def fast():
        out, bev = recon._render_step(model, _view([cam]), None, RasterConfig(), True)
        return language_loss(out.features[0, ..., 4:], out.alpha[0], target, valid) + \
            language_loss(bev.features, bev.alpha, bev_target, bev_valid)

    def dense():
        means, quats, log_scales, logits = model.tensors()
        d = rasterize_dense(means, quats, log_scales, logits, model.params["lang"], cam)
        b = rasterize_dense(means, quats, log_scales, logits, model.params["lang"], BEVCamera())
        return language_loss(d.features, d.alpha, target, valid) + language_loss(b.features, b.alpha, bev_target, bev_valid)

    for a, b in zip(grads(fast), grads(dense)):
        assert float(b.abs().max()) > 0
        np.testing.assert_allclose(a.numpy(), b.numpy(), atol=1e-5, rtol=1e-4)


def test_language_loss_closed_form_and_alpha_not_differentiated():
    rendered = torch.tensor([[[0.5, 0.0]], [[0.2, 0.2]]], requires_grad=True)  # [2, 1, 2]
    alpha = torch.tensor([[0.5], [1.0]], requires_grad=True)
    target = torch.tensor([[[1.0, 0.0]], [[0.0, 1.0]]])
    valid = torch.tensor([[True], [False]])
    loss = language_loss(rendered, alpha, target, valid)
    assert float(loss.detach()) == pytest.approx(0.0)  # 0.5 = alpha x 1 exactly; the invalid pixel is ignored
    rendered2 = rendered.detach().clone().requires_grad_(True)
    language_loss(rendered2 + 0.1, alpha, target, valid).backward()
    assert alpha.grad is None and rendered2.grad is not None


def test_losses_add_image_and_bev_language_terms_with_their_weight():
    model = _model(seed=7)
    cam = front_camera()
    g = torch.Generator().manual_seed(2)
    lang = LanguageTargets(torch.randn(1, 40, 48, 3, generator=g), torch.ones(1, 40, 48, dtype=torch.bool),
                           torch.randn(200, 200, 3, generator=g), torch.rand(200, 200, generator=g) > 0.5)
    view = _view([cam], lang)
    with torch.no_grad():
        out, bev = recon._render_step(model, view, None, RasterConfig(), True)
    on = recon._losses(out, bev, view, LossWeights(), True)
    off = recon._losses(out, bev, view, LossWeights(language=0.0), True)
    expected_img = language_loss(out.features[0, ..., 4:], out.alpha[0], lang.latents[0], lang.valid[0])
    expected_bev = language_loss(bev.features, bev.alpha, lang.bev_latents, lang.bev_valid)
    assert float(on["lang"]) == pytest.approx(float(expected_img)) and float(on["bev_lang"]) == pytest.approx(float(expected_bev))
    assert float(on["total"] - off["total"]) == pytest.approx(float(expected_img + expected_bev), rel=1e-5)


def test_lookup_maps_instance_ids_to_latents():
    table = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
    has = np.array([True, False, True])
    ids = np.array([[0, 1, 2], [3, 4, 1]])
    values, valid = _lookup(ids, table, has)
    assert valid.tolist() == [[False, True, False], [True, False, True]]
    np.testing.assert_array_equal(values[0, 1], [1, 0, 0])
    np.testing.assert_array_equal(values[1, 0], [0, 0, 1])
    np.testing.assert_array_equal(values[~valid], 0.0)
    empty_values, empty_valid = _lookup(ids, np.zeros((0, 3), np.float32), np.zeros(0, bool))
    assert not empty_valid.any() and empty_values.shape == (2, 3, 3)


def test_resize_ids_is_nearest_and_keeps_ids():
    ids = np.zeros((90, 160), np.uint16)
    ids[10:50, 20:100] = 7
    ids[60:80, 120:150] = 300
    small = resize_ids(ids, 32, 18)
    assert set(np.unique(small)) == {0, 7, 300}
    assert small.shape == (18, 32)


def test_latents_follow_densification_and_checkpoints():
    n = 3
    lang = np.array([[1, 2, 3], [4, 5, 6], [7, 8, 9]], np.float32)
    model = GaussianModel(np.zeros((n, 3)), np.tile([1.0, 0, 0, 0], (n, 1)), np.log(np.full((n, 3), 0.001)),
                          np.zeros(n), np.zeros((n, 3)), [True, False, True], lang=lang)
    assert model.lang_dim == 3
    model.grad2d = torch.tensor([1.0, 0.0, 0.0])
    model.count = torch.ones(n)
    model.densify_and_prune(DensifyConfig(), step=600)
    got = model.params["lang"].detach().numpy()
    assert len(got) == 4 and got[-1].tolist() == [1, 2, 3]  # the clone carries its parent's latent
    back = GaussianModel.from_state_dict(model.state_dict())
    np.testing.assert_array_equal(back.params["lang"].detach().numpy(), got)
    assert any(g["name"] == "lang" for g in back.optimizer.param_groups)
    np.testing.assert_array_equal(model.to_cloud().lang, got)
    plain = GaussianModel(np.zeros((1, 3)), [[1.0, 0, 0, 0]], np.zeros((1, 3)), [0.0], np.zeros((1, 3)), [False])
    assert GaussianModel.from_state_dict(plain.state_dict()).lang_dim == 0 and plain.to_cloud().lang.shape == (1, 0)


def _cloud(n=6, k=3, seed=0):
    rng = np.random.default_rng(seed)
    return GaussianCloud(rng.normal(size=(n, 3)), rng.normal(size=(n, 4)), rng.normal(size=(n, 3)), rng.normal(size=n),
                         rng.normal(size=(n, 3)), lang=rng.normal(size=(n, k)) if k else None)


def _header_and_vertices(path):
    raw = path.read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    names = [line.split()[2] for line in raw[:end].decode().splitlines() if line.startswith("property")]
    return names, np.frombuffer(raw[end:], dtype=[(n, "<f4") for n in names])


def test_ply_language_properties_round_trip_after_the_standard_ones(tmp_path):
    cloud = _cloud()
    write_ply(tmp_path / "lang.ply", cloud, sh_degree=3)
    back = read_ply(tmp_path / "lang.ply")
    np.testing.assert_array_equal(back.lang, cloud.lang)
    write_ply(tmp_path / "plain.ply", GaussianCloud(cloud.means, cloud.quats, cloud.log_scales, cloud.opacity_logits,
                                                    cloud.sh_dc), sh_degree=3)
    names, vertices = _header_and_vertices(tmp_path / "lang.ply")
    plain_names, plain = _header_and_vertices(tmp_path / "plain.ply")
    assert names == plain_names + ["lang_0", "lang_1", "lang_2"]
    for name in plain_names:  # a viewer reading the standard properties by name sees the same Gaussians
        np.testing.assert_array_equal(vertices[name], plain[name])
    assert read_ply(tmp_path / "plain.ply").lang.shape == (6, 0)


def test_ply_with_gapped_language_properties_is_refused(tmp_path):
    write_ply(tmp_path / "g.ply", _cloud(k=3))
    raw = (tmp_path / "g.ply").read_bytes().replace(b"property float lang_1\n", b"property float lang_7\n")
    (tmp_path / "g.ply").write_bytes(raw)
    with pytest.raises(CorruptFileError, match=r"g\.ply: language properties \['lang_0', 'lang_2', 'lang_7'\] are not "
                                               r"lang_0\.\.lang_2"):
        read_ply(tmp_path / "g.ply")


class _IdentityDecoder:
    def decode(self, z):
        return torch.nn.functional.normalize(z, dim=-1)


def test_rendered_hit_rate_decodes_blends_divided_by_alpha():
    from ovrecon.splat.language import rendered_hit_rate

    W = np.eye(3)
    alpha = torch.tensor([[0.9, 0.6, 0.2, 1.0]])
    latents = torch.tensor([[[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [0.2, 0.1, 0.9]]]) * alpha[..., None]
    teacher = torch.tensor([[0, 0, 2, 2]])  # pixel 1 decodes to class 1 (a miss); pixel 2 is below min_alpha
    assert rendered_hit_rate(latents, alpha, teacher, _IdentityDecoder(), W) == (2, 3)
    assert rendered_hit_rate(latents, alpha, torch.full((1, 4), -1), _IdentityDecoder(), W) == (0, 0)
