"""BAGS per-scene reconstruction: the library function behind ``ovrecon reconstruct``.

Convention:
    The model lives in the ego frame of the first selected keyframe ("reference"); other
    keyframes' cameras, LiDAR and boxes are moved into it through the global frame (a static
    scene is assumed: moving objects blur). Each step renders the six cameras of one keyframe
    (cycling) at ``render_width`` and, unless ``use_bev`` is off, the BEV occupancy of the
    object Gaussians in that keyframe's own ego frame, against its BEV mask.
    Outputs in ``out``: gaussians.ply, renders/*.png, metrics.json, config.json,
    checkpoints/last.pt (resumed from when the config matches). With ``language`` (Lang-BAGS)
    every Gaussian also carries a language latent, rendered into the cameras and the BEV
    through the same rasterizer call as the colour (`ovrecon.splat.language`); the PLY gets
    ``lang_*`` properties and ``lang/`` holds the autoencoder and what queries need.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ovrecon.atomic import write_bytes, write_json, write_png
from ovrecon.errors import ConfigError, CorruptFileError, InvalidValueError, OvreconError
from ovrecon.geometry import RigidTransform
from ovrecon.lock import holding_lock
from ovrecon.paths import check_scene_names, safe_name
from ovrecon.splat.depth_prior import DEPTH_PRIORS
from ovrecon.lang.autoencoder import AutoencoderConfig
from ovrecon.splat.losses import LossWeights
from ovrecon.splat.model import DensifyConfig, InitConfig

log = logging.getLogger(__name__)
CPU_MAX_GAUSSIANS = 40_000  # growth cap of the default schedule (2-core CPU budget)


class NonFiniteLossError(OvreconError, FloatingPointError):
    """The optimisation produced NaN or inf; the last good checkpoint is kept."""


@dataclass(frozen=True)
class ReconstructConfig:
    """Settings of one BAGS run (defaults sized for a 2-core CPU; see docs/bags.md).

    Attributes:
        iters: optimisation steps.
        ratio: share of the scene's keyframes used (at least one), evenly spaced.
        use_bev: add the BEV occupancy term (False = vanilla 3DGS + depth + image occupancy).
        depth_prior: "lidar" (IP-Basic completion) or "mono" (needs `mono_model`).
        mono_model: local directory or cached id of a transformers depth model.
        device: "cpu" or "cuda" (gsplat is used on CUDA when it imports).
        render_width: images are rendered and compared at this width (height keeps the aspect).
        nsweeps: LiDAR sweeps aggregated per keyframe.
        checkpoint_every: steps between checkpoints.
        seed: torch/numpy seed.
        sh_degree: SH degree of the layout of ``gaussians.ply`` (0..3; 3 = the reference 3DGS
            loader's default, its ``f_rest_*`` zero: BAGS fits colours only).
        language: Lang-BAGS: learn a language latent per Gaussian from the labels run's instance
            embeddings (``embeddings/``, written by ``ovrecon label --classifier clip``).
        autoencoder: the language autoencoder's config (its latent_dim is the latent size).
    """

    iters: int = 200
    ratio: float = 0.1
    use_bev: bool = True
    depth_prior: str = "lidar"
    mono_model: str | None = None
    device: str = "cpu"
    render_width: int = 160
    nsweeps: int = 3
    checkpoint_every: int = 100
    seed: int = 0
    sh_degree: int = 3
    weights: LossWeights = field(default_factory=LossWeights)
    densify: DensifyConfig | None = None  # None = DensifyConfig().scaled_to(iters)
    init: InitConfig = field(default_factory=InitConfig)
    language: bool = False
    autoencoder: AutoencoderConfig = field(default_factory=AutoencoderConfig)

    def __post_init__(self):
        if self.iters < 1:
            raise ConfigError(f"iters: must be >= 1, got {self.iters}")
        if not 0 < self.ratio <= 1:
            raise ConfigError(f"ratio: must be in (0, 1], got {self.ratio}")
        if self.depth_prior not in DEPTH_PRIORS:
            raise ConfigError(f"depth_prior: expected one of {DEPTH_PRIORS}, got {self.depth_prior!r}")
        if self.depth_prior == "mono" and not self.mono_model:
            raise ConfigError("depth_prior 'mono' needs mono_model (a local directory or cached model id)")
        if self.device not in ("cpu", "cuda"):
            raise ConfigError(f"device: expected 'cpu' or 'cuda', got {self.device!r}")
        if self.render_width < 16:
            raise ConfigError(f"render_width: must be >= 16, got {self.render_width}")
        if self.checkpoint_every < 1:
            raise ConfigError(f"checkpoint_every: must be >= 1, got {self.checkpoint_every}")
        if self.sh_degree not in (0, 1, 2, 3) or isinstance(self.sh_degree, bool):
            raise ConfigError(f"sh_degree: expected 0, 1, 2 or 3, got {self.sh_degree!r}")

    @property
    def density(self) -> DensifyConfig:
        if self.densify is not None:
            return self.densify
        return DensifyConfig(max_gaussians=CPU_MAX_GAUSSIANS).scaled_to(self.iters)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["densify"] = asdict(self.density)
        return d


def select_keyframes(num: int, ratio: float) -> list[int]:
    """Return `max(1, round(ratio * num))` keyframe indices evenly spaced over [0, num)."""
    if num < 1:
        raise InvalidValueError("select_keyframes: the scene has no keyframes")
    count = min(num, max(1, int(round(ratio * num))))
    return sorted({int(i) for i in np.round(np.linspace(0, num - 1, count))})


@dataclass
class _View:
    """One keyframe's data at render resolution, in the reference ego frame."""

    token: str
    cameras: list  # Camera, T_ego_cam in the reference ego frame
    images: "object"  # [V, H, W, 3] float tensor
    masks: "object"  # [V, H, W] bool tensor
    priors: "object"  # [V, H, W] float tensor
    lidar_depth: "object"  # [V, H, W] float tensor (sparse, 0 = none)
    bev_mask: "object"  # [S, S] bool tensor
    boxes_ref: list  # Box3D in the reference frame
    T_k_ref: np.ndarray  # 4x4 reference ego -> this keyframe's ego
    lang: "object" = None  # LanguageTargets with config.language


def _load_image(camera_image, width: int, height: int) -> np.ndarray:
    from PIL import Image

    from ovrecon.images import read_camera_image

    image = Image.fromarray(read_camera_image(camera_image, "RGB"))
    return np.asarray(image.resize((width, height), Image.BILINEAR), np.float32) / 255.0


def _resize_mask(mask: np.ndarray, width: int, height: int) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.fromarray(mask.astype(np.int32)).resize((width, height), Image.NEAREST)) > 0


def _prepare(scene, labels_dir: Path, config: ReconstructConfig, mono):
    """Return the reference transform, the `_View`s, and the aggregated LiDAR (reference frame) with colours."""
    import torch

    from ovrecon.splat.depth_prior import depth_prior, sparse_lidar_depth
    from ovrecon.splat.model import sample_colours
    from ovrecon.splat.supervision import load_sample_supervision

    picked = [scene.samples[i] for i in select_keyframes(len(scene.samples), config.ratio)]
    T_ref_global = picked[0].T_global_ego.inverse().matrix
    views, points, colours = [], [], []
    for sample in picked:
        channels = list(sample.cameras)
        sup = load_sample_supervision(labels_dir, sample, channels)
        M_ref_k = T_ref_global @ sample.T_global_ego.matrix
        T_ref_k = RigidTransform(M_ref_k, "ego", "ego")
        cloud = sample.load_lidar(nsweeps=config.nsweeps)
        imgs, masks, priors, sparse, cams = [], [], [], [], []
        full_views = []
        for ch in channels:
            cam_k = sample.cameras[ch].camera
            height = max(8, int(round(cam_k.height * config.render_width / cam_k.width)))
            cam_small = cam_k.scaled(config.render_width, height)
            image = _load_image(sample.cameras[ch], config.render_width, height)
            prior = depth_prior(config.depth_prior, cloud.xyz, cam_small, image=image, mono=mono)
            imgs.append(image)
            masks.append(_resize_mask(sup.masks[ch], config.render_width, height))
            priors.append(prior)
            sparse.append(sparse_lidar_depth(cloud.xyz, cam_small))
            T = RigidTransform(M_ref_k @ cam_small.T_ego_cam.matrix, "ego", cam_small.frame)
            cams.append(type(cam_small)(cam_small.name, cam_small.K, cam_small.width, cam_small.height, T))
            full_views.append((cam_k, image))
        pts_ref = T_ref_k.apply(cloud.xyz)
        col, _ = sample_colours(cloud.xyz, full_views)
        points.append(pts_ref)
        colours.append(col)
        as_t = lambda a, dt=torch.float32: torch.as_tensor(np.stack(a), dtype=dt, device=config.device)  # noqa: E731
        views.append(_View(sample.token, cams, as_t(imgs), as_t(masks, torch.bool), as_t(priors), as_t(sparse),
                           torch.as_tensor(sup.bev_mask, device=config.device),
                           [b.box.transform(T_ref_k) for b in sup.boxes], np.linalg.inv(M_ref_k)))
    return views, np.concatenate(points), np.concatenate(colours)


def _quat_multiply(a, b):
    """Return the Hamilton product a * b of wxyz quaternions (a [4], b [N, 4])."""
    import torch

    aw, ax, ay, az = a
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                        aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], -1)


def _to_frame(means, quats, T: np.ndarray):
    """Return Gaussians moved by the rigid 4x4 `T` (means rotated + translated, quats pre-multiplied)."""
    import torch

    from ovrecon.geometry import matrix_to_quat

    R = torch.as_tensor(T[:3, :3], dtype=means.dtype, device=means.device)
    t = torch.as_tensor(T[:3, 3], dtype=means.dtype, device=means.device)
    q = torch.as_tensor(matrix_to_quat(T[:3, :3]), dtype=quats.dtype, device=quats.device)
    return means @ R.T + t, _quat_multiply(q, quats)


def _render_step(model, view: _View, config: ReconstructConfig, raster_config, with_bev: bool):
    import torch

    from ovrecon.splat.projection import BEVCamera
    from ovrecon.splat.rasterize import rasterize_bev, rasterize_views

    means, quats, log_scales, logits = model.tensors()
    channels = [model.colours(), model.is_object[:, None].float()]
    if model.lang_dim:
        channels.append(model.params["lang"])  # features [..., 4:]: the language latents
    feats = torch.cat(channels, dim=1)
    out = rasterize_views(means, quats, log_scales, logits, feats, view.cameras, raster_config)
    bev = None
    if with_bev and bool(model.is_object.any()):
        obj = model.is_object
        m_k, q_k = _to_frame(means[obj], quats[obj], view.T_k_ref)
        bev_feats = model.params["lang"][obj] if model.lang_dim else torch.ones(int(obj.sum()), 1, device=means.device)
        bev = rasterize_bev(m_k, q_k, log_scales[obj], logits[obj], bev_feats, BEVCamera(), raster_config)
    return out, bev


def _losses(out, bev, view: _View, weights: LossWeights, use_bev: bool) -> dict:
    from ovrecon.splat.losses import depth_loss, language_loss, occupancy_loss, photometric_loss

    terms = {"rgb": 0.0, "depth": 0.0, "occ": 0.0}
    for i in range(len(view.cameras)):
        colour = out.features[i, ..., :3]
        region = view.masks[i] if bool(view.masks[i].any()) else view.masks[i] | True
        terms["rgb"] = terms["rgb"] + photometric_loss(colour, view.images[i], region, weights.ssim_lambda)
        terms["depth"] = terms["depth"] + depth_loss(out.depth[i], out.alpha[i], view.priors[i])
        terms["occ"] = terms["occ"] + occupancy_loss(out.features[i, ..., 3], view.masks[i])
    V = len(view.cameras)
    lang = view.lang if out.features.shape[-1] > 4 else None
    if lang is not None:
        terms["lang"] = sum(language_loss(out.features[i, ..., 4:], out.alpha[i], lang.latents[i], lang.valid[i])
                            for i in range(len(view.cameras)))
    terms = {k: v / V for k, v in terms.items()}
    if use_bev and bev is not None:
        terms["bev"] = occupancy_loss(bev.alpha, view.bev_mask)
        if lang is not None:
            terms["bev_lang"] = language_loss(bev.features, bev.alpha, lang.bev_latents, lang.bev_valid)
    total = weights.rgb * terms["rgb"] + weights.depth * terms["depth"] + weights.occupancy_image * terms["occ"]
    if "bev" in terms:
        total = total + weights.occupancy_bev * terms["bev"]
    for key in ("lang", "bev_lang"):
        if key in terms:
            total = total + weights.language * terms[key]
    terms["total"] = total
    return terms


def _save_checkpoint(path: Path, model, step: int, config: ReconstructConfig, losses: dict) -> None:
    """Write the resumable state: tensors, numbers and strings only, so `_load_checkpoint` needs no pickle code."""
    import io

    import torch

    buffer = io.BytesIO()
    torch.save({"step": step, "model": model.state_dict(), "config": config.to_dict(), "losses": dict(losses),
                "grad2d": model.grad2d.detach().cpu(), "count": model.count.detach().cpu(),
                "rng": torch.get_rng_state()}, buffer)
    write_bytes(path, buffer.getvalue())


def _load_checkpoint(path: Path, device: str) -> dict:
    """Return a checkpoint's state, loaded with ``weights_only=True``; anything but plain data is refused.

    A checkpoint comes from a run directory, which may come from someone else: unpickling
    arbitrary objects would run their code.
    """
    import pickle

    import torch

    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except pickle.UnpicklingError as exc:
        if "weights only" in str(exc).lower() or "weights_only" in str(exc).lower():
            raise CorruptFileError(path, "refused: the checkpoint holds objects other than tensors, numbers and "
                                         "strings (loaded with weights_only=True); delete it to start over") from None
        raise CorruptFileError(path, f"unreadable checkpoint ({' '.join(str(exc).split())[:200]}); "
                                     "delete it to start over") from None
    except (RuntimeError, EOFError, ValueError, OSError, KeyError, AttributeError) as exc:
        raise CorruptFileError(path, f"unreadable checkpoint, truncated or not a torch file "
                                     f"({type(exc).__name__}: {' '.join(str(exc).split())[:200]}); "
                                     "delete it to start over") from None
    if not isinstance(state, dict) or not isinstance(state.get("step"), int) or not isinstance(state.get("config"), dict) \
            or not isinstance(state.get("model"), dict):
        raise CorruptFileError(path, "not an ovrecon reconstruct checkpoint (expected step, config and model)")
    return state


def _resume(state: dict, path: Path, config: ReconstructConfig):
    """Return (model, step, last losses) of a checkpoint whose config matched, refusing inconsistent contents."""
    import torch

    from ovrecon.splat.model import GaussianModel

    step = state["step"]
    if not 0 <= step <= config.iters:
        raise CorruptFileError(path, f"step {step} outside [0, {config.iters}]")
    try:
        model = GaussianModel.from_state_dict(state["model"], config.device)
        if isinstance(state.get("grad2d"), torch.Tensor) and state["grad2d"].shape == model.grad2d.shape:
            model.grad2d = state["grad2d"].to(config.device)
            model.count = state["count"].to(config.device)
        if isinstance(state.get("rng"), torch.Tensor):
            torch.set_rng_state(state["rng"])
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError, IndexError) as exc:
        raise CorruptFileError(path, f"inconsistent checkpoint ({type(exc).__name__}: {exc}); delete it to start over") from None
    losses = state.get("losses") if isinstance(state.get("losses"), dict) else {}
    return model, step, losses


def _colourise(values: np.ndarray, vmax: float) -> np.ndarray:
    import matplotlib

    cmap = matplotlib.colormaps["turbo"]
    return (cmap(np.clip(values / max(vmax, 1e-6), 0, 1))[..., :3] * 255).astype(np.uint8)


def evaluate(model, views, raster_config, out_dir: Path | None = None, language=None) -> dict:
    """Return the metrics of a model on the views (and write renders to ``out_dir/renders`` when given).

    `language` = (autoencoder, class text embeddings W) adds the rendered hit rates of Lang-BAGS.
    """
    import torch

    from ovrecon.splat.losses import psnr

    ps, ps_masked, mae, ious, shares, lang_l1 = [], [], [], [], [], []
    hits = {"image": [0, 0], "bev": [0, 0]}
    with torch.no_grad():
        for view in views:
            out, bev = _render_step(model, view, None, raster_config, True)
            if view.lang is not None and model.lang_dim:
                from ovrecon.splat.losses import language_loss

                lang_l1 += [float(language_loss(out.features[i, ..., 4:], out.alpha[i], view.lang.latents[i],
                                                view.lang.valid[i])) for i in range(len(view.cameras))
                            if bool(view.lang.valid[i].any())]
                if language is not None:
                    from ovrecon.splat.language import rendered_hit_rate

                    h, n = rendered_hit_rate(out.features[..., 4:], out.alpha, view.lang.teacher_class, *language)
                    hits["image"] = [hits["image"][0] + h, hits["image"][1] + n]
                    if bev is not None:
                        h, n = rendered_hit_rate(bev.features, bev.alpha, view.lang.bev_teacher_class, *language)
                        hits["bev"] = [hits["bev"][0] + h, hits["bev"][1] + n]
            for i, cam in enumerate(view.cameras):
                colour = out.features[i, ..., :3].clamp(0, 1)
                ps.append(psnr(colour, view.images[i]))
                if bool(view.masks[i].any()):
                    ps_masked.append(psnr(colour, view.images[i], view.masks[i]))
                lidar = view.lidar_depth[i]
                valid = (lidar > 0) & (out.alpha[i] > 0.5)
                if bool(valid.any()):
                    mae.append(float((out.depth[i] / out.alpha[i].clamp(min=1e-6) - lidar).abs()[valid].mean()))
                if out_dir is not None:
                    stem = safe_name(f"{view.token}_{cam.name}", "render name")
                    d = (out.depth[i] / out.alpha[i].clamp(min=1e-6)).cpu().numpy()
                    write_png(out_dir / "renders" / f"{stem}_colour.png", (colour.cpu().numpy() * 255).astype(np.uint8))
                    write_png(out_dir / "renders" / f"{stem}_depth.png", _colourise(d * (out.alpha[i].cpu().numpy() > 0.5), 60.0))
                    write_png(out_dir / "renders" / f"{stem}_occupancy.png", (out.alpha[i].cpu().numpy() * 255).astype(np.uint8))
            if bev is not None:
                occ = bev.alpha
                target = view.bev_mask
                pred = occ > 0.5
                union = float((pred | target).sum())
                ious.append(float((pred & target).sum()) / union if union else 1.0)
                mass = float(occ.sum())
                shares.append(float((occ * target).sum()) / mass if mass > 0 else 0.0)
                if out_dir is not None:
                    img = np.stack([(occ.cpu().numpy() * 255).astype(np.uint8)] * 3, -1)
                    img[..., 1] = np.maximum(img[..., 1], target.cpu().numpy().astype(np.uint8) * 90)
                    write_png(out_dir / "renders" / f"{safe_name(view.token, 'sample token')}_bev_occupancy.png", img)
    mean = lambda xs: float(np.mean(xs)) if xs else None  # noqa: E731
    return {"psnr": mean(ps), "psnr_masked": mean(ps_masked), "depth_mae_m": mean(mae), "bev_iou": mean(ious),
            "bev_mass_in_boxes": mean(shares), "gaussians": len(model),
            "object_gaussians": int(model.is_object.sum()), **({"language_l1": mean(lang_l1)} if model.lang_dim else {}),
            **({f"language_hit_rate_{k}": (h / n if n else None) for k, (h, n) in hits.items()} if language else {})}


def _same_config(saved: dict, config: ReconstructConfig) -> bool:
    """Return whether a checkpoint's config is `config` (the checkpoint interval and the PLY's SH degree may
    differ: they change no optimisation result)."""
    current = config.to_dict()
    ignore = {"checkpoint_every", "sh_degree"}
    return {k: v for k, v in saved.items() if k not in ignore} == {k: v for k, v in current.items() if k not in ignore}


@holding_lock("out_dir")
def reconstruct(scene, labels_dir: str | Path, out_dir: str | Path, config: ReconstructConfig = ReconstructConfig()) -> dict:
    """Optimise the BAGS Gaussians of `scene` against the labels run; write outputs to `out_dir`; return metrics."""
    import torch

    from ovrecon.progress import progress
    from ovrecon.splat.depth_prior import MonoDepth
    from ovrecon.splat.model import GaussianModel
    from ovrecon.splat.ply import write_ply
    from ovrecon.splat.rasterize import RasterConfig
    from ovrecon.splat.supervision import check_labels_scene

    labels_dir, out_dir = Path(labels_dir), Path(out_dir)
    check_labels_scene(labels_dir, scene.name)
    check_scene_names(scene)
    if config.device == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device 'cuda' requested but CUDA is not available")
    torch.manual_seed(config.seed)
    np.random.seed(config.seed)
    t0 = time.perf_counter()
    embeddings = None
    if config.language:  # read first: fail before the slow preparation when the run has no instance embeddings
        from ovrecon.lang.embeddings import read_run_embeddings

        embeddings = read_run_embeddings(labels_dir)
    mono = MonoDepth(config.mono_model, config.device) if config.depth_prior == "mono" else None
    views, points, colours = _prepare(scene, labels_dir, config, mono)
    lang_dim, language = 0, None
    if config.language:
        from ovrecon.splat.language import attach_language

        language = attach_language(views, labels_dir, embeddings, out_dir, config.autoencoder)
        lang_dim = config.autoencoder.latent_dim
    raster_config = RasterConfig(backend="auto")
    ckpt = out_dir / "checkpoints" / "last.pt"
    start = 0
    boxes = [b for v in views for b in v.boxes_ref]
    last_terms = {}
    if ckpt.is_file():
        state = _load_checkpoint(ckpt, config.device)
        if _same_config(state["config"], config):
            model, start, last_terms = _resume(state, ckpt, config)
            log.info("resuming from %s at step %d", ckpt, start)
        else:
            log.warning("%s was made with another config; starting over", ckpt)
            model = GaussianModel.from_points(points, colours, boxes, config.init, config.device, lang_dim)
    else:
        model = GaussianModel.from_points(points, colours, boxes, config.init, config.device, lang_dim)
    write_json(out_dir / "config.json", config.to_dict())
    dens = config.density
    bar = progress(range(start, config.iters), desc="reconstruct", total=config.iters - start)
    for step in bar:
        view = views[step % len(views)]
        out, bev = _render_step(model, view, config, raster_config, config.use_bev)
        terms = _losses(out, bev, view, config.weights, config.use_bev)
        if not torch.isfinite(terms["total"]):
            raise NonFiniteLossError(
                f"step {step}: loss is {float(terms['total'].detach())} "
                f"(terms {[(k, float(torch.as_tensor(v).detach())) for k, v in terms.items()]}); "
                f"last good checkpoint kept at {ckpt if ckpt.is_file() else 'none yet'}"
            )
        model.optimizer.zero_grad(set_to_none=True)
        terms["total"].backward()
        bad = [k for k, p in model.params.items() if p.grad is not None and not torch.isfinite(p.grad).all()]
        if bad:
            raise NonFiniteLossError(f"step {step}: non-finite gradients in {bad}; last good checkpoint kept at {ckpt}")
        model.optimizer.step()
        width, height = view.cameras[0].width, view.cameras[0].height
        if step < dens.refine_stop_iter:
            model.accumulate_grad2d(out.means2d.grad, out.visible, width, height)
            if step >= dens.refine_start_iter and (step + 1) % dens.refine_every == 0:
                model.densify_and_prune(dens, step)
            if step > 0 and step % dens.reset_every == 0:
                model.reset_opacity(dens)
        last_terms = {k: round(float(v.detach() if hasattr(v, 'detach') else v), 4) for k, v in terms.items()}
        bar.set_postfix(**last_terms, n=len(model))
        if (step + 1) % config.checkpoint_every == 0 or step + 1 == config.iters:
            _save_checkpoint(ckpt, model, step + 1, config, last_terms)
    metrics = evaluate(model, views, raster_config, out_dir, language)
    metrics.update({"iters": config.iters, "keyframes": [v.token for v in views], "use_bev": config.use_bev,
                    "final_losses": last_terms, "wall_s": round(time.perf_counter() - t0, 1)})
    write_ply(out_dir / "gaussians.ply", model.to_cloud(), config.sh_degree)
    if config.language:
        from ovrecon.splat.language import write_scene_files

        write_scene_files(out_dir, views, model.is_object.cpu().numpy())
    write_json(out_dir / "metrics.json", metrics)
    return metrics
