"""Lang-BAGS supervision: per-pixel and per-BEV-cell language latents from a labels run's instance embeddings.

Convention:
    The autoencoder (`ovrecon.lang.autoencoder`) is trained on every instance embedding the
    labels run stores (``embeddings/*.npz``), with a held-out share for model selection, and
    saved in ``OUT/lang/autoencoder.pt`` together with the class names, the class text
    embeddings and the text model that embeds queries in the same space. A pixel's target is
    the latent of its instance (mask id k + 1 = box k of ``boxes/<sample>.json``); a BEV cell's
    target is the latent of the box of the ``instance`` raster. Pixels and cells without an
    instance, or whose instance has no embedding, are not supervised. The rendered latent is
    sum_k w_k l_k; it is compared with alpha x target (alpha not differentiated), so that
    rendered / alpha is the blend a query decodes.
    ``OUT/lang/scene.json`` holds the reference keyframe's cameras at render size (the model's
    frame) and ``OUT/lang/objects.npy`` which Gaussians are object Gaussians (the BEV queries
    render those, as the BEV term does).
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ovrecon.errors import CorruptFileError, MissingFileError, RunDirectoryError

log = logging.getLogger(__name__)
LANG_FOLDER = "lang"


@dataclass(eq=False)
class LanguageTargets:
    """One keyframe's language supervision at render size (torch tensors).

    Attributes:
        latents: [V, H, W, k] the latent of each pixel's instance (0 where none).
        valid: [V, H, W] bool, pixels with a target.
        bev_latents: [S, S, k]; bev_valid: [S, S] bool (BEV cells of boxes with an embedding).
        teacher_class: [V, H, W] long and bev_teacher_class [S, S] long: the zero-shot class of the
            instance's own embedding against the class text embeddings (-1 where no target), for
            the rendered hit rate (None when not computed).
    """

    latents: object
    valid: object
    bev_latents: object
    bev_valid: object
    teacher_class: object = None
    bev_teacher_class: object = None


def resize_ids(ids: np.ndarray, width: int, height: int) -> np.ndarray:
    """Return an instance-id image [H, W] resized to width x height by nearest neighbour (ids kept exact)."""
    from PIL import Image

    return np.asarray(Image.fromarray(ids.astype(np.int32)).resize((width, height), Image.NEAREST)).astype(np.int64)


def _lookup(ids: np.ndarray, table: np.ndarray, has: np.ndarray):
    """Return (table[ids - 1], valid) for ids [...] (0 = none), table [M, k], has [M] bool."""
    if not len(table):
        return np.zeros((*ids.shape, table.shape[1]), np.float32), np.zeros(ids.shape, bool)
    idx = ids - 1
    inside = (idx >= 0) & (idx < len(table))
    safe = np.where(inside, idx, 0)
    valid = inside & has[safe]
    return np.where(valid[..., None], table[safe], 0.0).astype(np.float32), valid


def _digest(embeddings: dict) -> str:
    h = hashlib.sha256()
    for token in sorted(embeddings):
        e = embeddings[token]
        h.update(token.encode())
        h.update(np.ascontiguousarray(e.box_index).tobytes())
        h.update(np.ascontiguousarray(e.embedding).tobytes())
        h.update(np.ascontiguousarray(e.text_embedding).tobytes())
    return h.hexdigest()


def text_model_of_run(labels_dir: Path) -> str | None:
    """Return the CLIP model a labels run classified with (its manifest's resolved classifier), or None."""
    from ovrecon.run import RunDirectory

    resolved = RunDirectory(labels_dir).read_manifest().get("config", {}).get("label", {}).get("classifier_resolved", {})
    stack = [resolved]
    while stack:
        item = stack.pop()
        if isinstance(item, dict):
            if item.get("name") == "clip" and item.get("model"):
                return str(item["model"])
            stack.extend(item.get("backends", []))
    return None


def fit_autoencoder(labels_dir: Path, embeddings: dict, out_dir: Path, config):
    """Return the run's language autoencoder: reused from ``OUT/lang/autoencoder.pt`` when made from the same
    `embeddings` ({sample token: `InstanceEmbeddings`}, `read_run_embeddings`) and config, else trained
    on every one of them and saved there.
    """
    from ovrecon.lang.autoencoder import load_autoencoder, save_autoencoder, train_autoencoder

    digest = _digest(embeddings)
    path = Path(out_dir) / LANG_FOLDER / "autoencoder.pt"
    if path.is_file():
        try:
            model, saved_config, extra = load_autoencoder(path)
            if extra.get("embeddings_sha256") == digest and saved_config == config:
                log.info("reusing the language autoencoder %s", path)
                return model
        except CorruptFileError as exc:
            log.warning("%s; training the autoencoder again", exc)
    stacked = np.concatenate([e.embedding for e in embeddings.values()])
    if len(stacked) == 0:
        raise RunDirectoryError(f"{Path(labels_dir) / 'embeddings'}: the stored keyframes hold no instance embedding")
    first = next(iter(embeddings.values()))
    trained = train_autoencoder(stacked, first.text_embedding, config, desc="language autoencoder")
    import torch

    save_autoencoder(path, trained.model, config, {
        "embeddings_sha256": digest, "classes": list(first.classes),
        "text_embedding": torch.as_tensor(first.text_embedding), "text_model": text_model_of_run(labels_dir),
        "instances": int(len(stacked)), "heldout": int(len(trained.heldout_index)), "best_epoch": int(trained.best_epoch),
        "heldout_loss": trained.heldout_loss})
    return trained.model


def language_targets(labels_dir: Path, token: str, channels, width: int, height: int, model, embedding,
                     device: str = "cpu") -> LanguageTargets:
    """Return the `LanguageTargets` of keyframe `token` for cameras `channels` at width x height.

    Args:
        model: the language autoencoder; embedding: the keyframe's `InstanceEmbeddings` (or None).
    """
    import torch

    from ovrecon.bev.export import read_bev_npz
    from ovrecon.paths import inside
    from ovrecon.splat.supervision import read_mask

    from ovrecon.lang.hitrate import zero_shot_classes

    k = model.latent_dim
    if embedding is not None and len(embedding.box_index):
        size = int(embedding.box_index.max()) + 1
        table = np.zeros((size, k + 1), np.float32)  # latent, then the teacher's class
        has = np.zeros(size, bool)
        table[embedding.box_index, :k] = model.encode_numpy(embedding.embedding)
        table[embedding.box_index, k] = zero_shot_classes(embedding.embedding, embedding.text_embedding)
        has[embedding.box_index] = True
    else:
        table, has = np.zeros((0, k + 1), np.float32), np.zeros(0, bool)
    latents, valid, teacher = [], [], []
    for ch in channels:
        ids = resize_ids(read_mask(inside(labels_dir, "masks", token, f"{ch}.png", what="camera channel")), width, height)
        values, ok = _lookup(ids, table, has)
        latents.append(values[..., :k])
        teacher.append(np.where(ok, values[..., k], -1))
        valid.append(ok)
    bev_path = inside(labels_dir, "bev", f"{token}.npz", what="sample token")
    if not bev_path.is_file():
        raise MissingFileError(bev_path, "BEV raster not found")
    bev_values, bev_ok = _lookup(read_bev_npz(bev_path).instance.astype(np.int64), table, has)
    as_t = lambda a, dt=torch.float32: torch.as_tensor(np.asarray(a), dtype=dt, device=device)  # noqa: E731
    return LanguageTargets(as_t(np.stack(latents)), as_t(np.stack(valid), torch.bool), as_t(bev_values[..., :k]),
                           as_t(bev_ok, torch.bool), as_t(np.stack(teacher), torch.long),
                           as_t(np.where(bev_ok, bev_values[..., k], -1), torch.long))


def rendered_hit_rate(features, alpha, teacher_class, decoder, W, min_alpha: float = 0.5) -> tuple[int, int]:
    """Return (hits, pixels): supervised pixels (alpha >= min_alpha) whose decoded rendered latent picks its instance's
    teacher class against the class embeddings W [C, D].

    Args:
        features: [..., k] rendered latents; alpha: [...]; teacher_class: [...] long (-1 = not supervised).
    """
    import torch

    from ovrecon.lang.hitrate import zero_shot_classes

    sel = (teacher_class >= 0) & (alpha >= min_alpha)
    if not bool(sel.any()):
        return 0, 0
    with torch.no_grad():
        decoded = decoder.decode((features[sel] / alpha[sel][:, None]).float().cpu()).numpy()
    picked = zero_shot_classes(decoded, W)
    return int((picked == teacher_class[sel].cpu().numpy()).sum()), int(sel.sum())


def attach_language(views, labels_dir: Path, embeddings: dict, out_dir: Path, config):
    """Train (or reuse) the autoencoder and set ``view.lang`` (`LanguageTargets`) on every reconstruction view.

    `embeddings` are the run's instance embeddings ({sample token: `InstanceEmbeddings`}).

    Returns:
        (autoencoder, class text embeddings W [C, D]).
    """
    model = fit_autoencoder(Path(labels_dir), embeddings, Path(out_dir), config)
    for view in views:
        cam = view.cameras[0]
        view.lang = language_targets(Path(labels_dir), view.token, [c.name for c in view.cameras], cam.width, cam.height,
                                     model, embeddings.get(view.token), str(view.images.device))
    return model, next(iter(embeddings.values())).text_embedding


def write_scene_files(out_dir: Path, views, is_object) -> None:
    """Write ``lang/scene.json`` (the reference keyframe's cameras, the model frame) and ``lang/objects.npy``."""
    import io

    from ovrecon.atomic import write_bytes, write_json

    ref = views[0]
    cameras = [{"name": c.name, "K": np.asarray(c.K).tolist(), "width": int(c.width), "height": int(c.height),
                "frame": c.frame, "T_ego_cam": np.asarray(c.T_ego_cam.matrix).tolist()} for c in ref.cameras]
    write_json(Path(out_dir) / LANG_FOLDER / "scene.json", {"reference_sample": ref.token, "cameras": cameras})
    buffer = io.BytesIO()
    np.save(buffer, np.asarray(is_object, bool), allow_pickle=False)
    write_bytes(Path(out_dir) / LANG_FOLDER / "objects.npy", buffer.getvalue())


def read_scene_files(recon_dir: Path):
    """Return (cameras [Camera], reference sample token, is_object [N] bool) written by `write_scene_files`."""
    import json

    from ovrecon.geometry import Camera, RigidTransform

    folder = Path(recon_dir) / LANG_FOLDER
    path = folder / "scene.json"
    if not path.is_file():
        raise MissingFileError(path, "not a Lang-BAGS reconstruction (run `ovrecon reconstruct --language`)")
    try:
        data = json.loads(path.read_text())
        cameras = [Camera(c["name"], np.asarray(c["K"], float), int(c["width"]), int(c["height"]),
                          RigidTransform(np.asarray(c["T_ego_cam"], float), "ego", str(c["frame"])))
                   for c in data["cameras"]]
        token = str(data["reference_sample"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CorruptFileError(path, f"unreadable Lang-BAGS scene file ({type(exc).__name__}: {exc})") from None
    objects_path = folder / "objects.npy"
    if not objects_path.is_file():
        raise MissingFileError(objects_path, "object mask of the Gaussians not found")
    try:
        is_object = np.load(objects_path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise CorruptFileError(objects_path, f"unreadable object mask ({exc})") from None
    if is_object.ndim != 1 or is_object.dtype != bool:
        raise CorruptFileError(objects_path, f"expected a bool [N] array, got {is_object.dtype} {is_object.shape}")
    return cameras, token, is_object
