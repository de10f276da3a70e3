"""Open-vocabulary queries of a Lang-BAGS reconstruction: decoded latents -> LERF relevancy -> heat maps, BEV mask.

Usage::

    result = query_reconstruction("runs/scene-0061/recon", "a stroller", out_dir="q/")
    result.bev_mask   # [200, 200] bool, BEV cells whose relevancy exceeds the threshold

Convention:
    Relevancy is LERF's (Kerr et al., ICCV 2023): for a unit embedding phi, the query's unit
    text embedding q and canonical negatives n_i ("object", "things", "stuff", "texture"),
    ``min_i exp(t phi.q) / (exp(t phi.q) + exp(t phi.n_i))`` = ``min_i sigmoid(t (phi.q - phi.n_i))``
    with t = 10, the factor LERF's implementation multiplies the similarities by before the
    pairwise softmax. 0.5 means the query is as likely as the strongest negative, so the BEV
    mask keeps cells above 0.5 (with enough rendered opacity). A rendered latent is the blend
    sum w_k l_k; it is divided by the alpha before decoding. The camera view is one of the
    reference keyframe's cameras (the model's frame), the BEV the reference ego frame, rendered
    from the object Gaussians as BAGS' BEV term does.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ovrecon.errors import ConfigError, CorruptFileError, InvalidValueError, ShapeError

CANONICAL_NEGATIVES = ("object", "things", "stuff", "texture")  # LERF's
LERF_TEMPERATURE = 10.0


def relevancy(embeddings: np.ndarray, query: np.ndarray, negatives: np.ndarray,
              temperature: float = LERF_TEMPERATURE) -> np.ndarray:
    """Return LERF relevancy [N] of unit embeddings [N, D] for a unit query [D] against unit negatives [M, D].

    Raises:
        ShapeError: mismatched dimensions or no negative.
    """
    e = np.asarray(embeddings, np.float64)
    q = np.asarray(query, np.float64).reshape(-1)
    n = np.asarray(negatives, np.float64)
    if e.ndim != 2 or n.ndim != 2 or not len(n) or e.shape[1] != q.shape[0] or n.shape[1] != q.shape[0]:
        raise ShapeError(f"relevancy: expected embeddings [N, D], query [D], negatives [M >= 1, D]; got "
                         f"{e.shape}, {q.shape}, {n.shape}")
    diff = (e @ q)[:, None] - e @ n.T  # [N, M]
    return (1.0 / (1.0 + np.exp(-temperature * diff))).min(axis=1)


@dataclass(frozen=True, eq=False)
class QueryResult:
    """What a query gives.

    Attributes:
        query: the text; negatives: the negative texts.
        camera: the camera name; camera_relevancy: [H, W] (0 where alpha < min_alpha).
        bev_relevancy: [S, S] (0 where no object Gaussian renders); bev_mask: [S, S] bool.
        threshold: the relevancy threshold of the mask; files: paths written.
    """

    query: str
    negatives: tuple
    camera: str
    camera_relevancy: np.ndarray
    bev_relevancy: np.ndarray
    bev_mask: np.ndarray
    threshold: float
    files: tuple = ()

    def summary(self) -> dict:
        return {"query": self.query, "negatives": list(self.negatives), "camera": self.camera,
                "threshold": self.threshold, "bev_cells": int(self.bev_mask.sum()),
                "camera_max_relevancy": float(self.camera_relevancy.max(initial=0.0)),
                "bev_max_relevancy": float(self.bev_relevancy.max(initial=0.0)), "files": [str(f) for f in self.files]}


def _decoded_relevancy(features, alpha, decoder, q, negs, min_alpha: float, temperature: float) -> np.ndarray:
    """Return relevancy [H, W] of rendered latents [H, W, k] with alpha [H, W]; 0 where alpha < min_alpha."""
    import torch

    h, w = alpha.shape
    keep = (alpha >= min_alpha).reshape(-1)
    out = np.zeros(h * w)
    if bool(keep.any()):
        latents = (features.reshape(-1, features.shape[-1])[keep] / alpha.reshape(-1, 1)[keep])
        with torch.no_grad():
            decoded = decoder.decode(latents.float()).numpy()
        out[keep.numpy()] = relevancy(decoded, q, negs, temperature)
    return out.reshape(h, w)


def heat_map(values: np.ndarray, base: np.ndarray | None = None) -> np.ndarray:
    """Return an RGB uint8 heat map [H, W, 3] of values in [0, 1] (turbo), blended half over `base` [H, W, 3] when given."""
    import matplotlib

    heat = matplotlib.colormaps["turbo"](np.clip(values, 0, 1))[..., :3]
    if base is not None:
        heat = 0.5 * heat + 0.5 * np.clip(base, 0, 1)
    return (heat * 255).astype(np.uint8)


def query_reconstruction(recon_dir, text: str, negatives=CANONICAL_NEGATIVES, out_dir=None, camera: str | None = None,
                         text_model: str | None = None, threshold: float = 0.5, min_alpha: float = 0.5,
                         temperature: float = LERF_TEMPERATURE, width: int | None = None) -> QueryResult:
    """Return the relevancy of `text` in a camera view and in BEV of a Lang-BAGS reconstruction (writing PNGs and
    ``bev_mask.npz`` to `out_dir` when given).

    Args:
        recon_dir: the output folder of ``ovrecon reconstruct --language`` (gaussians.ply, lang/).
        text: the query; negatives: the negative texts (LERF's canonical ones by default).
        camera: a camera of the reference keyframe (default the first, CAM_FRONT in nuScenes).
        text_model: the text encoder folder (default: the CLIP model the labels run classified with).
        threshold: relevancy above which a BEV cell is in the mask; min_alpha: opacity below which a
            pixel or cell is not decoded; width: render the camera at this width (default the training width).

    Raises:
        ConfigError: no text model known, or its embedding size is not the autoencoder's.
        CorruptFileError: the PLY has no language latents or they disagree with the autoencoder.
    """
    import torch

    from ovrecon.atomic import write_json, write_npz, write_png
    from ovrecon.geometry import BEVGrid
    from ovrecon.lang.autoencoder import load_autoencoder
    from ovrecon.lang.text import load_text_encoder
    from ovrecon.paths import safe_name
    from ovrecon.splat.language import LANG_FOLDER, read_scene_files
    from ovrecon.splat.ply import read_ply
    from ovrecon.splat.projection import BEVCamera
    from ovrecon.splat.rasterize import RasterConfig, rasterize, rasterize_bev

    recon_dir = Path(recon_dir)
    text = str(text).strip()
    negatives = tuple(str(n).strip() for n in negatives if str(n).strip())
    if not text:
        raise InvalidValueError("query: the text is empty")
    if not negatives:
        raise InvalidValueError("query: at least one negative text is needed")
    if not 0 < threshold < 1 or not 0 < min_alpha <= 1:
        raise InvalidValueError(f"query: threshold must be in (0, 1) and min_alpha in (0, 1], got {threshold}, {min_alpha}")
    ae_path = recon_dir / LANG_FOLDER / "autoencoder.pt"
    decoder, _, extra = load_autoencoder(ae_path)
    cameras, _, is_object = read_scene_files(recon_dir)
    ply_path = recon_dir / "gaussians.ply"
    cloud = read_ply(ply_path)
    if cloud.lang.shape[1] != decoder.latent_dim:
        raise CorruptFileError(ply_path, f"holds {cloud.lang.shape[1]} language properties (lang_*), the autoencoder "
                                         f"{ae_path} decodes {decoder.latent_dim}")
    if len(is_object) != len(cloud):
        raise CorruptFileError(recon_dir / LANG_FOLDER / "objects.npy",
                               f"marks {len(is_object)} Gaussians, {ply_path} has {len(cloud)}")
    source = text_model or extra.get("text_model")
    if not source:
        raise ConfigError(f"{ae_path}: no text model recorded; pass --text-model DIR (the CLIP model of the labels)")
    encoder = load_text_encoder(source)
    if encoder.dim != decoder.dim:
        raise ConfigError(f"--text-model {source}: embeds into {encoder.dim} dimensions, the autoencoder "
                          f"{ae_path} into {decoder.dim}; use the model the scene was labeled with")
    embedded = encoder.encode([text, *negatives])
    q, negs = embedded[0], embedded[1:]

    names = [c.name for c in cameras]
    cam = cameras[0] if camera is None else next((c for c in cameras if c.name == camera), None)
    if cam is None:
        raise InvalidValueError(f"--camera {camera}: not a camera of the reconstruction ({', '.join(names)})")
    if width is not None:
        if not 16 <= int(width) <= 4096:
            raise InvalidValueError(f"--width: must be in [16, 4096], got {width}")
        cam = cam.scaled(int(width), max(8, int(round(cam.height * int(width) / cam.width))))
    t = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
    means, quats, scales, logits = t(cloud.means), t(cloud.quats), t(cloud.log_scales), t(cloud.opacity_logits)
    lang = t(cloud.lang)
    config = RasterConfig()
    with torch.no_grad():
        colour = t(cloud.colours)
        view = rasterize(means, quats, scales, logits, torch.cat([colour, lang], 1), cam, config)
        cam_rel = _decoded_relevancy(view.features[..., 3:], view.alpha, decoder, q, negs, min_alpha, temperature)
        obj = torch.as_tensor(is_object)
        grid = BEVGrid()
        if bool(obj.any()):
            bev = rasterize_bev(means[obj], quats[obj], scales[obj], logits[obj], lang[obj], BEVCamera.from_grid(grid),
                                config)
            bev_rel = _decoded_relevancy(bev.features, bev.alpha, decoder, q, negs, min_alpha, temperature)
        else:
            bev_rel = np.zeros((grid.size, grid.size))
    mask = bev_rel > threshold
    files = []
    if out_dir is not None:
        out = Path(out_dir)
        stem = safe_name(cam.name, "camera name")
        base = view.features[..., :3].numpy()
        files = [out / f"{stem}_relevancy.png", out / "bev_relevancy.png", out / "bev_mask.npz", out / "query.json"]
        write_png(files[0], heat_map(cam_rel, base))
        write_png(files[1], heat_map(bev_rel))
        write_npz(files[2], mask=mask.astype(np.uint8), relevancy=bev_rel.astype(np.float32),
                  threshold=np.float32(threshold), query=np.asarray(text), negatives=np.asarray(negatives, dtype=str),
                  grid=np.asarray([grid.half_extent, grid.resolution], np.float32))
    result = QueryResult(text, negatives, cam.name, cam_rel, bev_rel, mask, float(threshold), tuple(files))
    if out_dir is not None:
        write_json(files[3], result.summary())
    return result
