"""The language autoencoder: the KL term against a direct computation, LangSplat's loss, round trip, selection, files."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from ovrecon.errors import ConfigError, CorruptFileError, MissingFileError, ShapeError  # noqa: E402
from ovrecon.lang.autoencoder import (  # noqa: E402
    AutoencoderConfig, LangAutoencoder, autoencoder_loss, disentanglement_loss, langsplat_loss, load_autoencoder,
    save_autoencoder, train_autoencoder,
)


class Payload:
    """An arbitrary object: loading it with weights_only=True is refused."""


def _unit(a):
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def _kl_direct(x, r, W, tau, s):
    """tau^2 mean_n sum_c p_c log(p_c / q_c), each softmax written out with math.exp."""
    total = 0.0
    for xn, rn in zip(x, r):
        a = [math.exp(s * float(xn @ w) / tau) for w in W]
        b = [math.exp(s * float(rn @ w) / tau) for w in W]
        p = [v / sum(a) for v in a]
        q = [v / sum(b) for v in b]
        total += sum(pc * math.log(pc / qc) for pc, qc in zip(p, q))
    return tau ** 2 * total / len(x)


@pytest.mark.parametrize("tau, scale", [(4.0, 100.0), (1.0, 10.0), (2.5, 30.0)])
def test_kl_term_matches_a_direct_computation(tau, scale):
    rng = np.random.default_rng(1)
    x, r, W = _unit(rng.normal(size=(9, 6))), _unit(rng.normal(size=(9, 6))), _unit(rng.normal(size=(4, 6)))
    got = disentanglement_loss(*(torch.as_tensor(a) for a in (x, r, W)), tau=tau, scale=scale)
    assert float(got) == pytest.approx(_kl_direct(x, r, W, tau, scale), rel=1e-9)
    assert float(disentanglement_loss(torch.as_tensor(x), torch.as_tensor(x), torch.as_tensor(W))) == 0.0


def test_kl_term_gradient_is_autograd_of_the_formula():
    rng = np.random.default_rng(2)
    x, W = torch.as_tensor(_unit(rng.normal(size=(5, 4)))), torch.as_tensor(_unit(rng.normal(size=(3, 4))))
    r = torch.as_tensor(_unit(rng.normal(size=(5, 4))), dtype=torch.float64).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda rr: disentanglement_loss(x, rr, W, 2.0, 5.0), (r,))


def test_kl_term_shape_error():
    with pytest.raises(ShapeError, match=r"^disentanglement_loss: expected x_orig, x_rec \[N, D\] and W \[C, D\], "
                                         r"got \(2, 3\), \(2, 3\), \(4, 5\)$"):
        disentanglement_loss(torch.zeros(2, 3), torch.zeros(2, 3), torch.zeros(4, 5))


def test_langsplat_loss_closed_form():
    x = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    r = torch.tensor([[0.0, 1.0], [0.0, 1.0]])
    # MSE over 4 elements: (1 + 1 + 0 + 0) / 4 = 0.5; mean cosine (0 + 1) / 2 = 0.5
    assert float(langsplat_loss(x, r, 0.001)) == pytest.approx(0.5 + 0.001 * 0.5)
    config = AutoencoderConfig(disentangle_weight=2.0, tau=1.0, scale=1.0)
    W = torch.eye(2)
    expected = 0.5 + 0.001 * 0.5 + 2.0 * float(disentanglement_loss(x, r, W, 1.0, 1.0))
    assert float(autoencoder_loss(x, r, W, config)) == pytest.approx(expected)


def _clustered(n_per=40, dim=12, classes=4, seed=0, spread=0.15):
    rng = np.random.default_rng(seed)
    centres = _unit(rng.normal(size=(classes, dim)))
    x = np.concatenate([_unit(c + spread * rng.normal(size=(n_per, dim))) for c in centres]).astype(np.float32)
    return x, centres.astype(np.float32)


def test_architecture_and_unit_outputs():
    model = LangAutoencoder(20, AutoencoderConfig(latent_dim=3))
    widths = [m.out_features for m in model.encoder if isinstance(m, torch.nn.Linear)]
    assert widths == [256, 128, 64, 32, 3]
    assert [m.out_features for m in model.decoder if isinstance(m, torch.nn.Linear)] == [32, 64, 128, 256, 20]
    x = torch.randn(5, 20)
    z = model.encode(x)
    np.testing.assert_allclose(z.norm(dim=1).detach().numpy(), 1.0, rtol=1e-5)
    np.testing.assert_allclose(model(x).norm(dim=1).detach().numpy(), 1.0, rtol=1e-5)


def test_round_trip_reconstructs_training_embeddings_and_selects_on_heldout():
    x, W = _clustered()
    config = AutoencoderConfig(epochs=60, batch_size=32, holdout=0.2, disentangle_weight=1.0)
    trained = train_autoencoder(x, W, config)
    assert len(trained.heldout_index) == 32 and len(trained.train_index) == 128
    assert set(trained.heldout_index).isdisjoint(trained.train_index)
    held_losses = [h for _, h in trained.history]
    assert trained.best_epoch == int(np.argmin(held_losses)) and trained.heldout_loss == pytest.approx(min(held_losses), abs=1e-6)
    rec = trained.model.decode_numpy(trained.model.encode_numpy(x))
    cos = np.sum(rec * x, axis=1)
    assert np.median(cos) > 0.9
    # round trip keeps each embedding's nearest class centre for (nearly) all rows
    assert np.mean(np.argmax(rec @ W.T, 1) == np.argmax(x @ W.T, 1)) > 0.95


def test_save_load_round_trip_and_bad_files(tmp_path):
    x, W = _clustered(n_per=5)
    trained = train_autoencoder(x, W, AutoencoderConfig(epochs=2, latent_dim=4))
    path = tmp_path / "ae.pt"
    save_autoencoder(path, trained.model, trained.config, {"classes": ["a", "b"], "text_embedding": torch.as_tensor(W)})
    model, config, extra = load_autoencoder(path)
    assert config == trained.config and extra["classes"] == ["a", "b"]
    z = trained.model.encode_numpy(x)
    np.testing.assert_array_equal(model.decode_numpy(z), trained.model.decode_numpy(z))
    with pytest.raises(MissingFileError, match="language autoencoder not found"):
        load_autoencoder(tmp_path / "none.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(CorruptFileError, match=r"junk\.pt: unreadable language autoencoder"):
        load_autoencoder(tmp_path / "junk.pt")
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(CorruptFileError, match=r"other\.pt: not an ovrecon language autoencoder"):
        load_autoencoder(tmp_path / "other.pt")
    torch.save({"format": "ovrecon-lang-autoencoder/1", "x": Payload()}, tmp_path / "evil.pt")
    with pytest.raises(CorruptFileError, match=r"evil\.pt: unreadable language autoencoder"):
        load_autoencoder(tmp_path / "evil.pt")


def test_config_and_input_errors():
    with pytest.raises(ConfigError, match=r"^latent_dim: must be in \[1, 256\], got 0$"):
        AutoencoderConfig(latent_dim=0)
    with pytest.raises(ConfigError, match=r"^tau: must be a finite number > 0, got 0.0$"):
        AutoencoderConfig(tau=0.0)
    with pytest.raises(ConfigError, match=r"^holdout: must be in \[0, 1\), got 1.0$"):
        AutoencoderConfig(holdout=1.0)
    with pytest.raises(ShapeError, match=r"^embeddings: expected a non-empty \[N, D\] array, got shape \(0, 4\)$"):
        train_autoencoder(np.zeros((0, 4)), None)
    with pytest.raises(ShapeError, match=r"^W: expected \[C, 4\], got shape \(3, 5\)$"):
        train_autoencoder(np.ones((3, 4)), np.ones((3, 5)))


def test_single_embedding_trains_without_heldout():
    x, W = _clustered(n_per=1, classes=1)
    trained = train_autoencoder(x, W, AutoencoderConfig(epochs=3))
    assert len(trained.heldout_index) == 0 and trained.heldout_loss is None
