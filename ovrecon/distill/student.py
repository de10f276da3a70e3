"""The camera-only student (GaussianLSS-style): six images -> per-pixel 3D Gaussians -> BEV splat -> open-vocabulary logits.

Pipeline of `Student.forward` (one sample, V cameras):

1. image backbone -> [V, F, h, w] at stride 8: "residual" (default: a small ResNet-style CNN with
   batch normalisation and a stride-16 context stage added back, random init), "tiny" (four plain
   conv blocks), or a local transformers backbone folder (its stride-8 stage);
2. heads per feature pixel: depth logits over the bins (1-61 m; initialised to a bump around
   `DEPTH_INIT_M` so the first splats are compact instead of covering the whole grid), BEV
   features [C], opacity;
3. `ovrecon.distill.lifting.lift`: one ego-frame Gaussian per pixel (rays first moved by the
   optional BEV augmentation ``bev_transform``, BEVDet's BDA) (mean = expected point on the
   ray, covariance = depth-weighted covariance + floor; opacity <= 0.01 dropped);
4. `ovrecon.splat.rasterize.rasterize_bev`: the project's orthographic rasterizer, z marginalised,
   features as channels -> [C, S, S] (S = 200 by default) plus the top-1 Gaussian per cell;
5. a multi-scale BEV decoder (S, S/2, S/4, i.e. 200, 100, 50: down, then up with skips);
6. open-vocabulary head: features projected to the text dimension, L2-normalised; logits =
   exp(logit_scale) * cosine(feature, class embedding) + bias (one learned scale, one shared
   bias: the bias lets a sigmoid go below 0.5 where no class matches).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from ovrecon.errors import ConfigError, ShapeError
from ovrecon.distill.lifting import DEPTH_BINS, DEPTH_MAX, DEPTH_MIN, LIFT_FLOOR, MIN_OPACITY

MAX_IMAGE_SIDE = 2048
BACKBONES = ("residual", "tiny")  # built in; anything else is a transformers folder
DEPTH_INIT_M = 15.0  # centre (m) and width (bins) of the depth head's initial bump
DEPTH_INIT_WIDTH_BINS = 3.0
# Bounds checked before any module is built: a checkpoint's config comes from a file, and
# depth_bins=1e7 used to allocate 2.8 GB before the weight shapes were compared.
MAX_DEPTH_BINS = 256
MAX_CHANNELS = 1024  # backbone, feature and decoder widths (a 1024-wide 3x3 decoder conv is 9.4 M weights)
MAX_EMBED_DIM = 4096  # text embeddings: 384 (MiniLM), 512 / 768 (CLIP)
MAX_DEPTH_M = 1000.0
_INT_FIELDS = ("image_width", "image_height", "backbone_channels", "feature_channels", "depth_bins",
               "decoder_channels", "embed_dim")
_FLOAT_FIELDS = ("depth_min", "depth_max", "lift_floor", "min_opacity", "bev_half_extent", "bev_resolution",
                 "logit_scale", "logit_bias")


@dataclass(frozen=True)
class StudentConfig:
    """Architecture of the student (defaults: the paper's input size with a tiny CPU-sized network).

    Attributes:
        image_width, image_height: input size of every camera image (224 x 480 in the paper).
        backbone: "residual" (small residual CNN with batch norm, stride 8 plus a stride-16
            context stage), "tiny" (four plain conv blocks, stride 8), or a local transformers
            backbone folder (e.g. a ResNet written by save_pretrained; its stride-8 stage is used).
        backbone_channels: width of the backbone's stride-8 stage.
        feature_channels: C, the features splatted into BEV.
        depth_bins, depth_min, depth_max: the depth discretisation (metres).
        lift_floor: isotropic variance (m^2) added to each pixel Gaussian.
        min_opacity: pixel Gaussians at or below this opacity are dropped.
        bev_half_extent, bev_resolution: the BEV grid (DESIGN.md: 50 m, 0.5 m -> 200 x 200).
        decoder_channels: width of the BEV decoder.
        embed_dim: text-embedding dimension of the open-vocabulary head.
        logit_scale: initial exp(scale) of the cosine logits; logit_bias: initial shared bias.
        geometry_inputs: camera-aware heads (`ray_geometry` of each feature pixel concatenated to
            the backbone features, then a 3x3 conv block); checkpoints written before it have none.
    """

    image_width: int = 480
    image_height: int = 224
    backbone: str = "residual"
    backbone_channels: int = 64
    feature_channels: int = 32
    depth_bins: int = DEPTH_BINS
    depth_min: float = DEPTH_MIN
    depth_max: float = DEPTH_MAX
    lift_floor: float = LIFT_FLOOR
    min_opacity: float = MIN_OPACITY
    bev_half_extent: float = 50.0
    bev_resolution: float = 0.5
    decoder_channels: int = 32
    embed_dim: int = 384
    logit_scale: float = 10.0
    logit_bias: float = -5.0
    geometry_inputs: bool = True

    def __post_init__(self):
        import math

        for name in _INT_FIELDS:  # types first: a checkpoint's "image_height": "224" is refused, not compared
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool):
                raise ConfigError(f"{name}: expected an integer, got {v!r:.60}")
        for name in _FLOAT_FIELDS:
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise ConfigError(f"{name}: expected a finite number, got {v!r:.60}")
        if not isinstance(self.geometry_inputs, bool):
            raise ConfigError(f"geometry_inputs: expected true or false, got {self.geometry_inputs!r:.60}")
        if not isinstance(self.backbone, str) or not self.backbone:
            raise ConfigError(f"backbone: expected 'residual', 'tiny' or a model folder, got {self.backbone!r:.60}")
        for name in ("image_width", "image_height"):
            v = getattr(self, name)
            if not 16 <= v <= MAX_IMAGE_SIDE:
                raise ConfigError(f"{name}: expected 16..{MAX_IMAGE_SIDE}, got {v}")
        for name in ("backbone_channels", "feature_channels", "decoder_channels"):
            if not 1 <= getattr(self, name) <= MAX_CHANNELS:
                raise ConfigError(f"{name}: expected 1..{MAX_CHANNELS}, got {getattr(self, name)}")
        if not 1 <= self.embed_dim <= MAX_EMBED_DIM:
            raise ConfigError(f"embed_dim: expected 1..{MAX_EMBED_DIM}, got {self.embed_dim}")
        if not 2 <= self.depth_bins <= MAX_DEPTH_BINS:
            raise ConfigError(f"depth_bins: expected 2..{MAX_DEPTH_BINS}, got {self.depth_bins}")
        if not self.depth_max <= MAX_DEPTH_M:
            raise ConfigError(f"depth_max: expected at most {MAX_DEPTH_M:g} m, got {self.depth_max}")
        if not 0 < self.logit_scale <= 1e4 or abs(self.logit_bias) > 1e4:
            raise ConfigError(f"logit_scale must lie in (0, 1e4] and |logit_bias| <= 1e4, got "
                              f"{self.logit_scale}, {self.logit_bias}")
        if self.depth_bins < 2 or not 0 < self.depth_min < self.depth_max:
            raise ConfigError(f"depth bins: need >= 2 bins and 0 < depth_min < depth_max, got "
                              f"{self.depth_bins}, {self.depth_min}, {self.depth_max}")
        size = 2 * self.bev_half_extent / self.bev_resolution if self.bev_resolution > 0 else float("nan")
        if not (self.bev_resolution > 0 and abs(size - round(size)) < 1e-6 and round(size) % 4 == 0 and size <= 1024):
            raise ConfigError(f"BEV grid: 2 * half_extent / resolution must be a multiple of 4 up to 1024, got {size:g}")
        if self.lift_floor <= 0 or not 0 <= self.min_opacity < 1:
            raise ConfigError("lift_floor must be > 0 and min_opacity in [0, 1)")

    @property
    def bev_size(self) -> int:
        return int(round(2 * self.bev_half_extent / self.bev_resolution))

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "StudentConfig":
        if not isinstance(data, dict):
            raise ConfigError(f"student config: expected a mapping, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(str(k)[:40] for k in set(data) - known)
        if unknown:
            raise ConfigError(f"student config: unknown key(s) {', '.join(unknown)}")
        return cls(**{"geometry_inputs": False, **data})  # a checkpoint from before the field has plain heads


@dataclass(frozen=True, eq=False)
class StudentOutput:
    """What one forward pass gives (torch tensors).

    Attributes:
        logits: [K, S, S] per-class logits (K = classes of the given embeddings).
        depth_logits: [V, B, h, w] the depth head's logits per feature pixel.
        bev_features: [C, S, S] the splatted features before the decoder.
        alpha: [S, S] BEV occupancy of the student's Gaussians.
        top1_index: [S, S] long, the student's top-alpha Gaussian per cell (index into `gaussians`), -1 = none.
        gaussians: the lifted `PixelGaussians`.
    """

    logits: "object"
    depth_logits: "object"
    bev_features: "object"
    alpha: "object"
    top1_index: "object"
    gaussians: "object"

    def cell_gaussians(self):
        """Return (means [S, S, 3], covariances [S, S, 3, 3], mask [S, S]) of the student's top-1 Gaussian per cell."""
        import torch

        idx = self.top1_index
        safe = idx.clamp(min=0)
        mask = idx >= 0
        if self.gaussians.means.shape[0] == 0:
            S = idx.shape[0]
            z = self.logits.new_zeros(S, S, 3)
            return z, torch.eye(3, dtype=z.dtype).expand(S, S, 3, 3), mask
        return self.gaussians.means[safe], self.gaussians.covariances[safe], mask


def _build_modules(config: StudentConfig):
    """Return the student's torch modules (a ModuleDict)."""
    import torch
    from torch import nn

    def block(cin, cout, stride):
        return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))

    c = config.backbone_channels
    if config.backbone == "tiny":
        backbone = nn.Sequential(block(3, c // 4 or 1, 2), block(c // 4 or 1, c // 2 or 1, 2), block(c // 2 or 1, c, 2),
                                 block(c, c, 1))
        backbone_out = c
    elif config.backbone == "residual":
        backbone = ResidualBackbone(c)
        backbone_out = c
    else:
        backbone = _hf_backbone(config.backbone)
        backbone_out = backbone.channels
    F, C, D = backbone_out, config.feature_channels, config.decoder_channels
    heads = nn.Conv2d(F, config.depth_bins + C + 1, 1)
    neck = None
    if config.geometry_inputs:  # camera-aware heads: backbone features + each pixel's ray geometry, 3x3 context
        neck = block(F + GEOMETRY_CHANNELS, F, 1)
    with torch.no_grad():  # start with opaque pixels (sigmoid(2) = 0.88) and a compact depth bump
        heads.bias[-1].fill_(2.0)
        heads.bias[:config.depth_bins].copy_(torch.as_tensor(initial_depth_logits(config), dtype=heads.bias.dtype))
    decoder = nn.ModuleDict({
        "stem": block(C, D, 1),              # S
        "down1": block(D, D, 2),             # S / 2
        "down2": block(D, D, 2),             # S / 4
        "mid": block(D, D, 1),
        "up1": block(2 * D, D, 1),           # S / 2 (after upsampling + skip)
        "up0": block(2 * D, D, 1),           # S
    })
    head = nn.Conv2d(D, config.embed_dim, 1)
    modules = {"backbone": backbone, "heads": heads, "decoder": decoder, "head": head}
    if neck is not None:
        modules["neck"] = neck
    return nn.ModuleDict(modules)


GEOMETRY_CHANNELS = 5


def ray_geometry(rays, h: int, w: int, depth_max: float):
    """Return the camera-aware inputs [V, 5, h, w] of feature pixels: the unit ray direction in the ego frame (3),
    the depth at which the ray meets the ground plane z = 0 over `depth_max` (clipped to 1), and whether it does.

    The ground depth is what a pixel on the road sees and what an object standing there has at its
    foot: the cue a from-scratch backbone otherwise has to learn from image position alone.
    """
    import torch

    d = rays.directions  # [V, P, 3], camera z = 1
    o = rays.origins[:, None, :]
    unit = d / d.norm(dim=-1, keepdim=True)
    down = d[..., 2] < -1e-6
    t = torch.where(down, -o[..., 2] / torch.where(down, d[..., 2], -torch.ones_like(d[..., 2])),
                    torch.full_like(d[..., 2], depth_max))
    ground = (t / depth_max).clamp(0.0, 1.0)
    hit = (down & (t <= depth_max)).to(d.dtype)
    V = d.shape[0]
    geom = torch.cat([unit, ground[..., None], hit[..., None]], dim=-1)  # [V, P, 5]
    return geom.transpose(1, 2).reshape(V, GEOMETRY_CHANNELS, h, w)


def initial_depth_logits(config: StudentConfig):
    """Return the depth head's initial bias [B]: -1/2 ((bin - centre) / width)^2 around `DEPTH_INIT_M`, floored at -8.

    A uniform softmax over 1-61 m gives every pixel Gaussian a ~17 m deviation along its ray, so
    each one covers most of the BEV grid and a first step costs seconds; the bump keeps the
    deviation near one bin width until the depth loss takes over.
    """
    import numpy as np

    from ovrecon.distill.lifting import depth_bins

    bins = depth_bins(config.depth_bins, config.depth_min, config.depth_max)
    step = (bins[-1] - bins[0]) / (len(bins) - 1)
    centre = float(np.clip(DEPTH_INIT_M, bins[0], bins[-1]))
    return np.maximum(-0.5 * ((bins - centre) / (DEPTH_INIT_WIDTH_BINS * step)) ** 2, -8.0)


def _residual_block_cls():
    from torch import nn

    class ResidualBlock(nn.Module):
        """Two 3x3 conv + batch norm with an identity (or 1x1 strided) shortcut, as in ResNet's basic block."""

        def __init__(self, cin: int, cout: int, stride: int):
            super().__init__()
            self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
            self.bn1 = nn.BatchNorm2d(cout)
            self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
            self.bn2 = nn.BatchNorm2d(cout)
            self.short = None if (cin == cout and stride == 1) else nn.Sequential(
                nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))
            nn.init.zeros_(self.bn2.weight)  # each block starts as its shortcut (Goyal et al. 2017)

        def forward(self, x):
            y = self.bn2(self.conv2(nn.functional.relu(self.bn1(self.conv1(x)), inplace=True)))
            return nn.functional.relu(y + (x if self.short is None else self.short(x)), inplace=True)

    return ResidualBlock


def ResidualBackbone(channels: int):
    """Return the "residual" backbone: stride-8 features [V, channels, H/8, W/8] with stride-16 context added.

    stem 3x3/2 (c/4) -> block/2 (c/2) -> block/2 (c) -> block (c) = stride 8; -> block/2 (c) ->
    block (c) = stride 16, upsampled bilinearly and added through a 1x1 conv (a one-level FPN).
    """
    import torch.nn.functional as F
    from torch import nn

    Block = _residual_block_cls()
    c4, c2, c = max(1, channels // 4), max(1, channels // 2), channels

    class _Residual(nn.Module):
        def __init__(self):
            super().__init__()
            self.stem = nn.Sequential(nn.Conv2d(3, c4, 3, 2, 1, bias=False), nn.BatchNorm2d(c4), nn.ReLU(inplace=True))
            self.s4 = Block(c4, c2, 2)
            self.s8 = nn.Sequential(Block(c2, c, 2), Block(c, c, 1))
            self.s16 = nn.Sequential(Block(c, c, 2), Block(c, c, 1))
            self.lateral = nn.Conv2d(c, c, 1)

        def forward(self, x):
            x8 = self.s8(self.s4(self.stem(x)))
            x16 = self.s16(x8)
            return x8 + self.lateral(F.interpolate(x16, size=x8.shape[-2:], mode="bilinear", align_corners=False))

    return _Residual()


def _hf_backbone(path: str):
    """Return a transformers backbone from a local folder (AutoBackbone) as a module giving its stride-8 map."""
    import os

    from torch import nn

    if not os.path.isdir(os.path.expanduser(path)):
        raise ConfigError(f"--backbone {path}: no such model directory")
    try:
        from transformers import AutoConfig
        from transformers.models.auto.modeling_auto import MODEL_FOR_BACKBONE_MAPPING

        folder = os.path.expanduser(path)
        cfg = AutoConfig.from_pretrained(folder, local_files_only=True)
        if type(cfg) not in MODEL_FOR_BACKBONE_MAPPING:
            raise ValueError(f"model type {cfg.model_type!r} has no transformers backbone class")
        names = list(getattr(cfg, "stage_names", []))
        # the stage whose stride is 8: stem (4) + first stage (4) + second (8) for ResNet/ConvNeXt layouts
        cfg.out_features = [names[2] if len(names) > 2 else names[-1]]
        model = MODEL_FOR_BACKBONE_MAPPING[type(cfg)].from_pretrained(folder, config=cfg, local_files_only=True)
    except (OSError, ValueError, KeyError, IndexError) as exc:
        raise ConfigError(f"--backbone {path}: cannot load a transformers backbone: {' '.join(str(exc).split())}") from None

    class _Wrapped(nn.Module):
        def __init__(self, inner):
            super().__init__()
            self.inner = inner
            self.channels = int(inner.channels[0])

        def forward(self, x):
            return self.inner(pixel_values=x).feature_maps[0]

    return _Wrapped(model)


class Student:
    """The student network; `module` holds its parameters (a torch ModuleDict), `config` its `StudentConfig`."""

    def __init__(self, config: StudentConfig = StudentConfig(), device: str = "cpu"):
        import torch

        from ovrecon.distill.lifting import depth_bins

        self.config = config
        self.device = torch.device(device)
        self.module = _build_modules(config).to(self.device)
        self.module.register_parameter("logit_scale", torch.nn.Parameter(torch.tensor(float(torch.log(torch.tensor(config.logit_scale))))))
        self.module.register_parameter("logit_bias", torch.nn.Parameter(torch.tensor(config.logit_bias)))
        self.module.to(self.device)
        self.bins = torch.as_tensor(depth_bins(config.depth_bins, config.depth_min, config.depth_max),
                                    dtype=torch.float32, device=self.device)

    def parameters(self):
        return self.module.parameters()

    def train(self, mode: bool = True):
        self.module.train(mode)
        return self

    def eval(self):
        return self.train(False)

    def _decode(self, x):
        import torch.nn.functional as F

        d = self.module["decoder"]
        s0 = d["stem"](x)
        s1 = d["down1"](s0)
        s2 = d["mid"](d["down2"](s1))
        u1 = d["up1"](torch_cat(F.interpolate(s2, size=s1.shape[-2:], mode="bilinear", align_corners=False), s1))
        u0 = d["up0"](torch_cat(F.interpolate(u1, size=s0.shape[-2:], mode="bilinear", align_corners=False), s0))
        return u0

    def forward(self, images, cameras, text_embeddings, raster_config=None, bev_transform=None) -> StudentOutput:
        """Return the `StudentOutput` of one sample.

        Args:
            images: [V, 3, H, W] float in [0, 1] at the configured size.
            cameras: V cameras of that size (ego frame of the sample): `ovrecon.geometry.Camera`
                or `ovrecon.distill.augment.ViewCamera` (an augmented view, its K possibly mirrored).
            text_embeddings: [K, E] unit class embeddings (E = config.embed_dim).
            raster_config: `RasterConfig` of the BEV splat (default: backend "auto", the compiled
                kernel on CPU where it builds).
            bev_transform: optional [3, 3] orthogonal matrix (rotation about z and/or mirror, the
                BEV augmentation) applied to the rays, so the splat lands in the augmented frame.
        """
        cfg, V = self.config, len(cameras)
        if images.ndim != 4 or tuple(images.shape[1:]) != (3, cfg.image_height, cfg.image_width) or images.shape[0] != V:
            raise ShapeError(f"images: expected shape ({V}, 3, {cfg.image_height}, {cfg.image_width}), "
                             f"got {tuple(images.shape)}")
        return self.forward_batch(images[None], [cameras], text_embeddings, raster_config,
                                  None if bev_transform is None else [bev_transform])[0]

    def forward_batch(self, images, cameras, text_embeddings, raster_config=None, bev_transforms=None) -> list:
        """Return one `StudentOutput` per sample of a batch: images [N, V, 3, H, W], cameras N lists of V.

        The backbone and the BEV decoder run on the whole batch (batch norm sees N x V images and
        N BEV maps); lifting and the splat run per sample.
        """
        import torch
        import torch.nn.functional as F

        from ovrecon.distill.lifting import pixel_rays
        from ovrecon.splat.projection import BEVCamera

        cfg = self.config
        if images.ndim != 5 or images.shape[0] != len(cameras):
            raise ShapeError(f"images: expected shape ({len(cameras)}, V, 3, {cfg.image_height}, {cfg.image_width}), "
                             f"got {tuple(images.shape)}")
        N, V = images.shape[:2]
        if tuple(images.shape[2:]) != (3, cfg.image_height, cfg.image_width) or any(len(c) != V for c in cameras):
            raise ShapeError(f"images: expected shape ({N}, {V}, 3, {cfg.image_height}, {cfg.image_width}) with "
                             f"{V} cameras per sample, got {tuple(images.shape)}")
        if text_embeddings.ndim != 2 or text_embeddings.shape[1] != cfg.embed_dim:
            raise ShapeError(f"text_embeddings: expected shape (K, {cfg.embed_dim}), got {tuple(text_embeddings.shape)}")
        for cam in (c for views in cameras for c in views):
            if (cam.width, cam.height) != (cfg.image_width, cfg.image_height):
                raise ShapeError(f"camera {cam.name}: expected {cfg.image_width}x{cfg.image_height}, "
                                 f"got {cam.width}x{cam.height}")
        mean = images.new_tensor([0.485, 0.456, 0.406])[None, :, None, None]
        std = images.new_tensor([0.229, 0.224, 0.225])[None, :, None, None]
        flat = images.reshape(N * V, *images.shape[2:])
        feats = self.module["backbone"]((flat - mean) / std)
        h, w = feats.shape[-2:]
        rays = [pixel_rays(views, h, w, dtype=torch.float32, device=feats.device) for views in cameras]
        if cfg.geometry_inputs:
            geom = torch.cat([ray_geometry(r, h, w, cfg.depth_max) for r in rays])
            feats = self.module["neck"](torch.cat([feats, geom.to(feats.dtype)], dim=1))
        out = self.module["heads"](feats).float()  # [N V, B + C + 1, h, w]; lifting and splat in float32
        B = cfg.depth_bins
        out = out.reshape(N, V, *out.shape[1:])
        bev = BEVCamera(cfg.bev_half_extent, cfg.bev_resolution)
        splats, lifted = [], []
        with torch.autocast(out.device.type, enabled=False):  # lifting and the splat stay float32 under --amp
            self._lift_and_splat(out, rays, bev_transforms, bev, raster_config, splats, lifted)
        x = torch.stack([r.features.permute(2, 0, 1) for r in splats])  # [N, C, S, S]
        y = F.normalize(self.module["head"](self._decode(x)).float(), dim=1)  # [N, E, S, S]
        t = F.normalize(text_embeddings.to(y.dtype), dim=1)
        logits = torch.einsum("ke,neij->nkij", t, y) * self.module.logit_scale.exp() + self.module.logit_bias
        return [StudentOutput(logits[n], out[n, :, :B], x[n], splats[n].alpha, splats[n].top1_index, lifted[n])
                for n in range(N)]

    def _lift_and_splat(self, out, rays_per_sample, bev_transforms, bev, raster_config, splats, lifted):
        """Lift each sample's pixels (its `PixelRays`) to Gaussians and splat them into BEV (appends to `splats`
        and `lifted`)."""
        import torch

        from ovrecon.distill.lifting import PixelRays, lift
        from ovrecon.splat.rasterize import RasterConfig, rasterize_bev

        cfg = self.config
        B, C = cfg.depth_bins, cfg.feature_channels
        for n in range(out.shape[0]):
            rays = rays_per_sample[n]
            if bev_transforms is not None and bev_transforms[n] is not None:
                R = torch.as_tensor(bev_transforms[n], dtype=out.dtype, device=out.device)
                rays = PixelRays(rays.origins @ R.T, rays.directions @ R.T)
            g = lift(out[n, :, :B], out[n, :, B:B + C], out[n, :, B + C], rays, self.bins, cfg.lift_floor,
                     cfg.min_opacity)
            splats.append(rasterize_bev(g.means, g.quats, g.log_scales, g.opacity_logits, g.features, bev,
                                        raster_config or RasterConfig(backend="auto")))
            lifted.append(g)

    __call__ = forward


def torch_cat(a, b):
    import torch

    return torch.cat([a, b], dim=1)
