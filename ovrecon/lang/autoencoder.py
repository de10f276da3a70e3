"""Lang-BAGS' language autoencoder: VLM embeddings -> compact latents (default 3) -> embeddings again.

Usage::

    trained = train_autoencoder(embeddings, W, AutoencoderConfig())   # embeddings [N, D], W [C, D]
    z = trained.model.encode_numpy(embeddings)                       # [N, 3] unit latents
    x = trained.model.decode_numpy(z)                                # [N, D] unit embeddings
    save_autoencoder(path, trained.model, config); model, config = load_autoencoder(path)

Convention:
    LangSplat's shape (Qin et al., CVPR 2024, DESIGN.md): D -> 256 -> 128 -> 64 -> 32 -> latent
    and the mirror image back, ReLU between the linear layers, the latent and the output
    L2-normalised. LangSplat's encoder also has BatchNorm between its layers; it is left out
    here because one scene gives tens of instances, where batch statistics are noise and the
    per-Gaussian latents are decoded one pixel at a time. The loss is LangSplat's
    ``mean squared error + 0.001 (1 - cosine)`` plus, with weight ``disentangle_weight``
    (0 = LangSplat's autoencoder), Lang-BAGS' disentanglement term
    ``tau^2 KL[softmax(s x W^T / tau) || softmax(s x_rec W^T / tau)]`` over the subclass text
    embeddings W (`disentanglement_loss`).
"""

from __future__ import annotations

import functools
import io
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ovrecon.errors import ConfigError, CorruptFileError, MissingFileError, ShapeError

MAX_EMBEDDING_DIM = 8192  # bounds the layer sizes built from a checkpoint or an embeddings file


@dataclass(frozen=True)
class AutoencoderConfig:
    """How the language autoencoder is built and trained.

    Attributes:
        latent_dim: size of the per-Gaussian language feature (3, LangSplat's).
        hidden: encoder widths after the input (256, 128, 64, 32: LangSplat's); the decoder mirrors them.
        cos_weight: weight of (1 - cosine) beside the mean squared error (0.001, LangSplat's).
        disentangle_weight: weight of the disentanglement KL (1.0, the paper's loss weights are 1.0;
            0 gives LangSplat's autoencoder).
        tau: distillation temperature of the KL (4.0: the usual knowledge-distillation value, e.g.
            Tian et al., CRD, ICLR 2020; the tau^2 factor is Hinton et al. 2015's gradient scaling).
        scale: logit scale s on the cosine similarities (100: CLIP's learned logit scale,
            Radford et al. 2021, which the `clip` classifier applies).
        epochs, batch_size, lr: Adam schedule (ours: 300 epochs of batches of 64 at 1e-3).
        holdout: share of the embeddings held out for model selection (the epoch with the lowest
            held-out loss is kept); at least one when there are two or more embeddings.
        seed: torch seed of the initialisation, the split and the batches.
    """

    latent_dim: int = 3
    hidden: tuple = (256, 128, 64, 32)
    cos_weight: float = 0.001
    disentangle_weight: float = 1.0
    tau: float = 4.0
    scale: float = 100.0
    epochs: int = 300
    batch_size: int = 64
    lr: float = 1e-3
    holdout: float = 0.1
    seed: int = 0

    def __post_init__(self):
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))
        if not 1 <= int(self.latent_dim) <= 256:
            raise ConfigError(f"latent_dim: must be in [1, 256], got {self.latent_dim}")
        if not self.hidden or min(self.hidden) < 1 or max(self.hidden) > MAX_EMBEDDING_DIM:
            raise ConfigError(f"hidden: widths must be in [1, {MAX_EMBEDDING_DIM}], got {self.hidden}")
        for name in ("cos_weight", "disentangle_weight"):
            if not (getattr(self, name) >= 0 and math.isfinite(getattr(self, name))):
                raise ConfigError(f"{name}: must be a finite number >= 0, got {getattr(self, name)}")
        for name in ("tau", "scale", "lr"):
            if not (getattr(self, name) > 0 and math.isfinite(getattr(self, name))):
                raise ConfigError(f"{name}: must be a finite number > 0, got {getattr(self, name)}")
        if self.epochs < 1 or self.batch_size < 1:
            raise ConfigError(f"epochs and batch_size: must be >= 1, got {self.epochs}, {self.batch_size}")
        if not 0 <= self.holdout < 1:
            raise ConfigError(f"holdout: must be in [0, 1), got {self.holdout}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, data: dict) -> "AutoencoderConfig":
        known = {f for f in cls.__dataclass_fields__}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"autoencoder config: unknown key(s) {', '.join(unknown)}")
        return cls(**data)


def _mlp(widths):
    import torch

    layers = []
    for k in range(len(widths) - 1):
        if k:
            layers.append(torch.nn.ReLU())
        layers.append(torch.nn.Linear(widths[k], widths[k + 1]))
    return torch.nn.Sequential(*layers)


@functools.lru_cache(maxsize=1)
def _torch_module():
    """Return the autoencoder class (defined on first use, so importing this module does not import torch)."""
    import torch

    class LangAutoencoder(torch.nn.Module):
        """Encoder D -> hidden -> latent (unit), decoder latent -> reversed hidden -> D (unit)."""

        def __init__(self, dim: int, config: AutoencoderConfig = AutoencoderConfig()):
            super().__init__()
            if not 1 <= int(dim) <= MAX_EMBEDDING_DIM:
                raise ConfigError(f"embedding dimension: must be in [1, {MAX_EMBEDDING_DIM}], got {dim}")
            self.dim = int(dim)
            self.latent_dim = int(config.latent_dim)
            widths = [self.dim, *config.hidden, self.latent_dim]
            self.encoder = _mlp(widths)
            self.decoder = _mlp(widths[::-1])

        def encode(self, x):
            """Return unit latents [N, k] of embeddings [N, D]."""
            return torch.nn.functional.normalize(self.encoder(x), dim=-1)

        def decode(self, z):
            """Return unit embeddings [N, D] of latents [N, k] (any norm: rendered latents are blends)."""
            return torch.nn.functional.normalize(self.decoder(z), dim=-1)

        def forward(self, x):
            return self.decode(self.encode(x))

        def encode_numpy(self, x: np.ndarray) -> np.ndarray:
            with torch.no_grad():
                return self.encode(torch.as_tensor(np.asarray(x, np.float32))).numpy()

        def decode_numpy(self, z: np.ndarray) -> np.ndarray:
            with torch.no_grad():
                return self.decode(torch.as_tensor(np.asarray(z, np.float32))).numpy()

    return LangAutoencoder


def LangAutoencoder(dim: int, config: AutoencoderConfig = AutoencoderConfig()):
    """Return a fresh `torch.nn.Module` autoencoder for embeddings of dimension `dim` (see the module's convention)."""
    return _torch_module()(dim, config)


def langsplat_loss(x, x_rec, cos_weight: float = 0.001):
    """Return LangSplat's reconstruction loss: mean squared error + cos_weight (1 - mean cosine) of rows [N, D]."""
    import torch

    l2 = ((x_rec - x) ** 2).mean()
    cos = torch.nn.functional.cosine_similarity(x_rec, x, dim=-1).mean()
    return l2 + cos_weight * (1.0 - cos)


def disentanglement_loss(x_orig, x_rec, W, tau: float = 4.0, scale: float = 100.0):
    """Return tau^2 * mean_n KL[softmax(s x_orig W^T / tau) || softmax(s x_rec W^T / tau)].

    Args:
        x_orig: [N, D] teacher embeddings (no gradient is needed through them).
        x_rec: [N, D] reconstructed embeddings.
        W: [C, D] class (subclass) text embeddings.
        tau: temperature; scale: logit scale s.
    """
    import torch

    if x_orig.shape != x_rec.shape or x_orig.ndim != 2 or W.ndim != 2 or W.shape[1] != x_orig.shape[1]:
        raise ShapeError(f"disentanglement_loss: expected x_orig, x_rec [N, D] and W [C, D], got "
                         f"{tuple(x_orig.shape)}, {tuple(x_rec.shape)}, {tuple(W.shape)}")
    log_p = torch.log_softmax(scale * (x_orig @ W.T) / tau, dim=-1)
    log_q = torch.log_softmax(scale * (x_rec @ W.T) / tau, dim=-1)
    kl = (log_p.exp() * (log_p - log_q)).sum(dim=-1)
    return tau ** 2 * kl.mean()


def autoencoder_loss(x, x_rec, W, config: AutoencoderConfig):
    """Return the total training loss of a batch: LangSplat's loss + disentangle_weight x the KL term."""
    loss = langsplat_loss(x, x_rec, config.cos_weight)
    if config.disentangle_weight > 0 and W is not None and len(W):
        loss = loss + config.disentangle_weight * disentanglement_loss(x, x_rec, W, config.tau, config.scale)
    return loss


@dataclass(eq=False)
class TrainedAutoencoder:
    """What `train_autoencoder` gives: the selected model and how it was chosen.

    Attributes:
        model: the autoencoder at the selected epoch (eval mode).
        config: its config.
        best_epoch: the epoch kept (lowest held-out loss; lowest training loss without held-out data).
        heldout_loss: that epoch's held-out loss (None without held-out data).
        train_index, heldout_index: rows of the embeddings in each split.
        history: per epoch (train loss, held-out loss or None).
    """

    model: object
    config: AutoencoderConfig
    best_epoch: int
    heldout_loss: float | None
    train_index: np.ndarray
    heldout_index: np.ndarray
    history: list = field(default_factory=list)


def _check_embeddings(embeddings, W):
    x = np.asarray(embeddings, np.float32)
    if x.ndim != 2 or len(x) == 0:
        raise ShapeError(f"embeddings: expected a non-empty [N, D] array, got shape {x.shape}")
    if not 1 <= x.shape[1] <= MAX_EMBEDDING_DIM:
        raise ShapeError(f"embeddings: dimension must be in [1, {MAX_EMBEDDING_DIM}], got {x.shape[1]}")
    if not np.isfinite(x).all():
        raise ShapeError("embeddings: hold NaN or inf")
    w = None if W is None else np.asarray(W, np.float32)
    if w is not None and (w.ndim != 2 or w.shape[1] != x.shape[1]):
        raise ShapeError(f"W: expected [C, {x.shape[1]}], got shape {w.shape}")
    return x, w


def train_autoencoder(embeddings: np.ndarray, W: np.ndarray | None, config: AutoencoderConfig = AutoencoderConfig(),
                      desc: str = "autoencoder") -> TrainedAutoencoder:
    """Return the autoencoder trained on unit `embeddings` [N, D] with the subclass text embeddings `W` [C, D].

    A seeded share `config.holdout` of the rows is held out; the epoch with the lowest held-out
    loss is kept. `W` may be None (or `disentangle_weight` 0) for LangSplat's autoencoder.
    """
    import copy

    import torch

    from ovrecon.progress import progress

    x_np, w_np = _check_embeddings(embeddings, W)
    g = torch.Generator().manual_seed(config.seed)
    torch.manual_seed(config.seed)
    n = len(x_np)
    n_held = int(round(config.holdout * n)) if n >= 2 else 0
    n_held = min(max(n_held, 1 if config.holdout > 0 and n >= 2 else 0), n - 1)
    order = torch.randperm(n, generator=g).numpy()
    held, train = np.sort(order[:n_held]), np.sort(order[n_held:])
    x = torch.as_tensor(x_np)
    w = None if w_np is None else torch.as_tensor(w_np)
    model = LangAutoencoder(x.shape[1], config)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    best, best_state, best_epoch, history = math.inf, None, 0, []
    x_train, x_held = x[train], x[held]
    bar = progress(range(config.epochs), desc=desc, total=config.epochs)
    for epoch in bar:
        model.train()
        perm = torch.randperm(len(train), generator=g)
        total = 0.0
        for start in range(0, len(train), config.batch_size):
            batch = x_train[perm[start:start + config.batch_size]]
            loss = autoencoder_loss(batch, model(batch), w, config)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * len(batch)
        train_loss = total / len(train)
        held_loss = None
        model.eval()
        if len(held):
            with torch.no_grad():
                held_loss = float(autoencoder_loss(x_held, model(x_held), w, config))
        score = held_loss if held_loss is not None else train_loss
        history.append((round(train_loss, 6), None if held_loss is None else round(held_loss, 6)))
        if score < best:
            best, best_epoch, best_state = score, epoch, copy.deepcopy(model.state_dict())
        bar.set_postfix(train=round(train_loss, 5), held=None if held_loss is None else round(held_loss, 5))
    model.load_state_dict(best_state)
    model.eval()
    return TrainedAutoencoder(model, config, best_epoch, best if len(held) else None, train, held, history)


def save_autoencoder(path, model, config: AutoencoderConfig, extra: dict | None = None) -> None:
    """Atomically write the autoencoder (state dict, dimension, config, `extra` plain data) as a torch file."""
    import torch

    from ovrecon.atomic import write_bytes

    buffer = io.BytesIO()
    torch.save({"format": "ovrecon-lang-autoencoder/1", "dim": int(model.dim), "config": config.to_dict(),
                "state": {k: v.detach().cpu() for k, v in model.state_dict().items()}, "extra": dict(extra or {})},
               buffer)
    write_bytes(path, buffer.getvalue())


def load_autoencoder(path):
    """Return (model in eval mode, config, extra) of a file written by `save_autoencoder` (``weights_only=True``).

    Raises:
        MissingFileError: no such file; CorruptFileError: not an autoencoder file or inconsistent (naming it).
    """
    import pickle

    import torch

    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "language autoencoder not found (reconstruct with --language writes it)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, OSError, KeyError, AttributeError) as exc:
        raise CorruptFileError(path, f"unreadable language autoencoder ({type(exc).__name__}: "
                                     f"{' '.join(str(exc).split())[:200]})") from None
    if not isinstance(state, dict) or state.get("format") != "ovrecon-lang-autoencoder/1":
        raise CorruptFileError(path, "not an ovrecon language autoencoder (format ovrecon-lang-autoencoder/1)")
    try:
        config = AutoencoderConfig.from_dict(state["config"])
        model = LangAutoencoder(int(state["dim"]), config)
        model.load_state_dict(state["state"])
    except (ConfigError, KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise CorruptFileError(path, f"inconsistent language autoencoder ({type(exc).__name__}: "
                                     f"{' '.join(str(exc).split())[:200]})") from None
    model.eval()
    return model, config, state.get("extra") or {}
