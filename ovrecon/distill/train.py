"""BAGD training of the student: the library function behind ``ovrecon distill``.

Convention:
    Training data are `ovrecon label` runs (their manifest names the scene and dataroot); the
    samples are the run's labeled keyframes (``bev/<sample>.npz``), every ``every``-th of them.
    Targets follow `ovrecon.distill.data` (base classes from GT, novel only from the run's PBL
    rasters). A teacher (`ovrecon reconstruct` output; default ``RUN/recon`` when it exists)
    adds the BAGD term (`ovrecon.distill.gaussians.bagd_term`) between the student's top-1
    Gaussian and the teacher's top-K Gaussians of each cell where both exist, averaged over K.
    One sample per step (the six cameras of a keyframe), epochs shuffled with the seed; AdamW
    (lr 3e-4, weight decay 1e-7), cosine schedule to 0 over ``iters``, no augmentation.
    Outputs in OUT: checkpoint.pt (weights_only-loadable: tensors, numbers, strings), config.json,
    log.json (one record per step), loss.png, metrics.json; a re-run with the same config resumes
    from checkpoint.pt.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from ovrecon.errors import ConfigError, CorruptFileError, InvalidValueError, MissingFileError, OvreconError
from ovrecon.distill.losses import SEG_LOSSES, LossWeights
from ovrecon.distill.student import StudentConfig

log = logging.getLogger(__name__)
CHECKPOINT_FORMAT = "ovrecon-student-1"
MAX_ITERS = 10_000_000


class NonFiniteLossError(OvreconError, FloatingPointError):
    """The student's loss became NaN or inf; the last checkpoint is kept."""


@dataclass(frozen=True)
class DistillConfig:
    """Settings of one `distill` run (defaults: the paper's optimiser and loss weights).

    Attributes:
        iters: optimisation steps (one sample each).
        lr, weight_decay: AdamW (3e-4, 1e-7); the learning rate follows a cosine to 0.
        seg_loss: "focal" (default) or "bce", per class (`ovrecon.distill.losses`).
        weights: segmentation 1.0, BAGD 0.01.
        use_bagd: add the BAGD term where a teacher is given.
        top_k: teacher Gaussians per cell (1 = the rasterizer's top-1).
        base_only: train on GT base classes only (no PBL pseudo-labels for novel classes).
        every: use every N-th labeled keyframe of each run.
        min_visibility: base cells covered only by GT below this visibility are unsupervised.
        text_model: None = all-MiniLM-L6-v2 from its wheel, else a CLIP (or sentence-encoder) folder.
        device, seed, checkpoint_every: as named.
        student: the `StudentConfig` (its embed_dim is set from the text encoder).
    """

    iters: int = 300
    lr: float = 3e-4
    weight_decay: float = 1e-7
    seg_loss: str = "focal"
    weights: LossWeights = field(default_factory=LossWeights)
    use_bagd: bool = True
    top_k: int = 1
    base_only: bool = False
    every: int = 1
    min_visibility: int = 2
    text_model: str | None = None
    device: str = "cpu"
    seed: int = 0
    checkpoint_every: int = 50
    student: StudentConfig = field(default_factory=StudentConfig)

    def __post_init__(self):
        import math

        kinds = {"iters": int, "top_k": int, "every": int, "min_visibility": int, "seed": int, "checkpoint_every": int,
                 "lr": float, "weight_decay": float, "use_bagd": bool, "base_only": bool, "seg_loss": str, "device": str}
        for name, kind in kinds.items():  # types first: a checkpoint's config is data from a file
            v = getattr(self, name)
            ok = isinstance(v, bool) if kind is bool else isinstance(v, str) if kind is str else \
                isinstance(v, int) and not isinstance(v, bool) if kind is int else \
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            if not ok:
                raise ConfigError(f"{name}: expected {'a finite number' if kind is float else kind.__name__}, got {v!r:.60}")
        if self.text_model is not None and not isinstance(self.text_model, str):
            raise ConfigError(f"text_model: expected a folder name or null, got {self.text_model!r:.60}")
        if not isinstance(self.weights, LossWeights) or not all(
                isinstance(w, (int, float)) and not isinstance(w, bool) and math.isfinite(w) and w >= 0
                for w in (self.weights.seg, self.weights.bagd)):
            raise ConfigError(f"weights: expected finite non-negative seg and bagd, got {self.weights!r:.80}")
        if not isinstance(self.student, StudentConfig):
            raise ConfigError(f"student: expected a student config, got {type(self.student).__name__}")
        if not 1 <= self.iters <= MAX_ITERS:
            raise ConfigError(f"iters: expected 1..{MAX_ITERS}, got {self.iters}")
        if not (self.lr > 0 and self.weight_decay >= 0):
            raise ConfigError(f"lr must be > 0 and weight_decay >= 0, got {self.lr}, {self.weight_decay}")
        if self.seg_loss not in SEG_LOSSES:
            raise ConfigError(f"seg_loss: expected one of {tuple(SEG_LOSSES)}, got {self.seg_loss!r}")
        if not 1 <= self.top_k <= 16:
            raise ConfigError(f"top_k: expected 1..16, got {self.top_k}")
        if self.every < 1 or self.checkpoint_every < 1 or not 1 <= self.min_visibility <= 4:
            raise ConfigError("every and checkpoint_every must be >= 1, min_visibility 1..4")
        if self.device not in ("cpu", "cuda"):
            raise ConfigError(f"device: expected 'cpu' or 'cuda', got {self.device!r}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "DistillConfig":
        if not isinstance(data, dict):
            raise ConfigError(f"distill config: expected a mapping, got {type(data).__name__}")
        data = dict(data)
        known = {f.name for f in fields(cls)}
        unknown = sorted(str(k)[:40] for k in set(data) - known)
        if unknown:
            raise ConfigError(f"distill config: unknown key(s) {', '.join(unknown)}")
        weights = data.get("weights", {})
        if not isinstance(weights, dict) or set(weights) - {"seg", "bagd"}:
            raise ConfigError(f"weights: expected a mapping of seg and bagd, got {weights!r:.80}")
        data["weights"] = LossWeights(**weights)
        data["student"] = StudentConfig.from_dict(data.get("student", {}))
        return cls(**data)


@dataclass(frozen=True)
class TrainingRun:
    """One training scene: its label run, and the teacher folder (or None)."""

    run: Path
    teacher: Path | None = None


def _grid(student: StudentConfig):
    from ovrecon.geometry import BEVGrid

    return BEVGrid(student.bev_half_extent, student.bev_resolution)


def _open_run(path: Path):
    """Return (RunDirectory, scene) of a label run, from its manifest."""
    from ovrecon.dataset import open_dataset
    from ovrecon.errors import RunDirectoryError
    from ovrecon.run import RunDirectory

    run = RunDirectory(path)
    manifest = run.read_manifest()
    if not manifest:
        raise RunDirectoryError(f"{path}: no manifest.json (not an `ovrecon label` run)")
    scene, root = manifest.get("scene"), manifest.get("dataroot")
    if not scene or not root:
        raise RunDirectoryError(f"{run.manifest_path}: names no scene/dataroot")
    return run, open_dataset(root).scene(scene)


def embed_classes(encoder, names, vocab=None) -> np.ndarray:
    """Return unit class embeddings [K, D] of `names` (`ovrecon.lang.text.class_embeddings` over the default vocabulary)."""
    from ovrecon.lang.text import class_embeddings
    from ovrecon.vocab import Vocabulary

    return class_embeddings(encoder, vocab or Vocabulary.load(), names)


@dataclass
class _Item:
    token: str
    input: object  # StudentInput
    targets: object  # [K, S, S] tensor
    supervised: object  # [K, S, S] bool tensor
    teacher: object = None  # TeacherTargets or None


def _open_inputs(runs: list[TrainingRun], config: DistillConfig) -> list:
    """Return (run, sample, teacher) of every training keyframe: runs opened, teachers read and checked.

    Done before the output folder is created, so a bad run or teacher (a PLY with NaN means)
    fails with nothing written.
    """
    from ovrecon.distill.targets import load_teacher

    todo = []
    for tr in runs:
        run, scene = _open_run(tr.run)
        done = set(run.samples_done("bev"))
        samples = [s for s in scene.samples if s.token in done][::config.every]
        if not samples:
            raise InvalidValueError(f"{tr.run}: no labeled keyframes (bev/*.npz) of scene {scene.name}")
        teacher = load_teacher(tr.teacher, scene) if (tr.teacher is not None and config.use_bagd) else None
        todo += [(run, s, teacher) for s in samples]
    return todo


def _load_items(todo: list, classes, base, config: DistillConfig):
    """Return the training `_Item`s of `_open_inputs`' keyframes (images, targets, teacher targets)."""
    import torch

    from ovrecon.bev.export import read_bev_npz
    from ovrecon.distill.data import load_student_input, training_targets
    from ovrecon.distill.targets import sample_targets
    from ovrecon.progress import progress
    from ovrecon.splat.projection import BEVCamera

    grid = _grid(config.student)
    bev_cam = BEVCamera(grid.half_extent, grid.resolution)
    items = []
    for run, sample, teacher in progress(todo, desc="distill: inputs"):
        pseudo = None if config.base_only else read_bev_npz(run.bev_path(sample.token))
        tgt, sup = training_targets(sample, classes, base, grid, pseudo, config.min_visibility)
        inp = load_student_input(sample, config.student.image_width, config.student.image_height)
        tt = sample_targets(teacher, sample, bev_cam, config.top_k) if teacher is not None else None
        items.append(_Item(sample.token, inp, torch.as_tensor(tgt), torch.as_tensor(sup), tt))
    return items


def _lr_at(step: int, config: DistillConfig) -> float:
    return 0.5 * config.lr * (1.0 + math.cos(math.pi * step / config.iters))


def _order(step: int, n: int, seed: int) -> int:
    """Return the item of `step`: epochs of a seeded permutation of the n items."""
    epoch, pos = divmod(step, n)
    return int(np.random.default_rng([seed, epoch]).permutation(n)[pos])


def load_checkpoint(path: str | Path, device: str = "cpu") -> dict:
    """Return a student checkpoint's state, loaded with ``weights_only=True`` and checked."""
    import pickle

    import torch

    path = Path(path)
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.is_file():
        raise MissingFileError(path, "no student checkpoint (run `ovrecon distill --out` first)")
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except pickle.UnpicklingError as exc:
        raise CorruptFileError(path, f"refused or unreadable checkpoint (weights_only=True): "
                                     f"{' '.join(str(exc).split())[:200]}") from None
    except (RuntimeError, EOFError, ValueError, OSError, KeyError, AttributeError) as exc:
        raise CorruptFileError(path, f"unreadable checkpoint, truncated or not a torch file "
                                     f"({type(exc).__name__})") from None
    needed = ("format", "step", "config", "student", "classes", "embeddings", "text")
    if not isinstance(state, dict) or any(k not in state for k in needed) or state.get("format") != CHECKPOINT_FORMAT:
        raise CorruptFileError(path, f"not an ovrecon student checkpoint (expected format {CHECKPOINT_FORMAT})")
    checkpoint_config(path, state)  # every dimension typed and bounded before a module is built
    return state


def checkpoint_config(path: str | Path, state: dict) -> DistillConfig:
    """Return the `DistillConfig` a checkpoint state holds, or `CorruptFileError` naming the file and the field."""
    try:
        return DistillConfig.from_dict(state["config"])
    except (ConfigError, TypeError, ValueError) as exc:
        raise CorruptFileError(path, f"config: {' '.join(str(exc).split())[:200]}") from None


def build_student(state: dict, device: str = "cpu", path: str | Path = "checkpoint.pt"):
    """Return the `Student` of a checkpoint state (from `path`, named in errors), its weights loaded."""
    from ovrecon.distill.student import Student

    config = checkpoint_config(path, state)
    student = Student(config.student, device)
    try:
        student.module.load_state_dict(state["student"])
    except (RuntimeError, KeyError, TypeError, AttributeError) as exc:
        raise CorruptFileError(path, f"weights do not fit the student config: "
                                     f"{' '.join(str(exc).split())[:200]}") from None
    return student


def _save(out: Path, state: dict) -> None:
    import io

    import torch

    from ovrecon.atomic import write_bytes

    buffer = io.BytesIO()
    torch.save(state, buffer)
    write_bytes(out / "checkpoint.pt", buffer.getvalue())


def loss_curve_png(path: Path, records: list[dict]) -> None:
    """Write a loss-curve PNG (total, segmentation, weighted BAGD against the step; log scale) with OpenCV."""
    import cv2

    from ovrecon.atomic import write_png

    W, H, pad = 640, 360, 40
    img = np.full((H, W, 3), 255, np.uint8)
    cv2.rectangle(img, (pad, pad // 2), (W - pad // 2, H - pad), (0, 0, 0), 1)
    series = [("loss", (200, 40, 40)), ("seg", (40, 140, 40)), ("bagd_weighted", (40, 40, 200))]
    values = [max(r[k], 1e-8) for r in records for k, _ in series if k in r and r[k] > 0]
    if records and values:
        lo, hi = math.log10(min(values)), math.log10(max(values))
        hi = hi if hi > lo else lo + 1.0
        n = max(1, records[-1]["step"])
        for y, (key, colour) in enumerate(series):
            pts = [(pad + int((r["step"]) / n * (W - 1.5 * pad)),
                    int(H - pad - (math.log10(max(r[key], 1e-8)) - lo) / (hi - lo) * (H - 1.5 * pad)))
                   for r in records if r.get(key, 0) > 0]
            if len(pts) > 1:
                cv2.polylines(img, [np.array(pts, np.int32)], False, colour, 1, cv2.LINE_AA)
            cv2.putText(img, key, (W - 170, 20 + 16 * y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA)
        cv2.putText(img, f"log10 loss {lo:.2f}..{hi:.2f}, steps 1..{n}", (pad, H - 12), cv2.FONT_HERSHEY_SIMPLEX,
                    0.45, (0, 0, 0), 1, cv2.LINE_AA)
    write_png(path, img[:, :, ::-1].copy())


def distill(runs: list[TrainingRun], out: str | Path, config: DistillConfig = DistillConfig(),
            classes=None) -> dict:
    """Train the student on `runs`, write OUT/checkpoint.pt etc. (see the module's Convention); return the metrics.

    Args:
        runs: training scenes (label runs, with or without a teacher).
        out: output folder (created).
        config: `DistillConfig`.
        classes: training class names (default: the vocabulary's base + novel classes); the
            base ones come from GT, the others from pseudo-labels.
    """
    import dataclasses

    import torch

    from ovrecon.atomic import write_json
    from ovrecon.distill.gaussians import bagd_term
    from ovrecon.distill.student import Student
    from ovrecon.lang.text import load_text_encoder
    from ovrecon.lock import locked
    from ovrecon.progress import progress
    from ovrecon.vocab import Vocabulary

    if not runs:
        raise InvalidValueError("distill: no training runs given")
    out = Path(out)
    todo = _open_inputs(runs, config)  # bad runs and teachers fail before the output folder exists
    out.mkdir(parents=True, exist_ok=True)
    vocab = Vocabulary.load()
    classes = list(classes) if classes else vocab.base + vocab.novel
    base = [c for c in classes if c in vocab.base]
    if not base:
        raise InvalidValueError(f"distill: none of the classes {classes} is a base class of the vocabulary")
    if config.device == "cuda" and not torch.cuda.is_available():
        raise ConfigError("--device cuda: no CUDA device is available to torch")
    with locked(out):
        ckpt_path = out / "checkpoint.pt"
        train_list = [{"run": str(r.run), "teacher": None if r.teacher is None else str(r.teacher)} for r in runs]
        state = load_checkpoint(ckpt_path, config.device) if ckpt_path.is_file() else None
        if state is None:
            encoder = load_text_encoder(config.text_model)
            embeddings = embed_classes(encoder, classes, vocab)
            config = dataclasses.replace(config, student=dataclasses.replace(config.student, embed_dim=int(encoder.dim)))
            text = encoder.config()
            del encoder
        else:
            saved = DistillConfig.from_dict(state["config"])
            wanted = dataclasses.replace(config, student=dataclasses.replace(config.student,
                                                                             embed_dim=saved.student.embed_dim))
            if saved.to_dict() != wanted.to_dict() or state.get("train") != train_list or list(state["classes"]) != classes:
                raise ConfigError(f"{ckpt_path}: was trained with another config, data or classes; "
                                  "use another --out or delete the folder to start over")
            config, embeddings, text = saved, state["embeddings"].numpy(), dict(state["text"])
        write_json(out / "config.json", {"distill": config.to_dict(), "train": train_list, "classes": classes,
                                         "base": base, "text": text})
        torch.manual_seed(config.seed)
        student = Student(config.student, config.device)
        optimizer = torch.optim.AdamW(student.parameters(), lr=config.lr, weight_decay=config.weight_decay)
        records, step = [], 0
        if state is not None:
            student.module.load_state_dict(state["student"])
            optimizer.load_state_dict(state["optimizer"])
            records, step = list(state.get("log", [])), int(state["step"])
            if isinstance(state.get("rng"), torch.Tensor):
                torch.set_rng_state(state["rng"])
        finished = state is not None and step >= config.iters
        items = [] if finished else _load_items(todo, classes, base, config)
        emb = torch.as_tensor(embeddings, device=config.device)
        seg_fn = SEG_LOSSES[config.seg_loss]
        w = config.weights

        def snapshot(at: int) -> dict:
            return {"format": CHECKPOINT_FORMAT, "step": at, "config": config.to_dict(), "train": train_list,
                    "student": student.module.state_dict(), "optimizer": optimizer.state_dict(), "classes": classes,
                    "base": base, "embeddings": emb.cpu(), "text": text, "log": records, "rng": torch.get_rng_state(),
                    "samples": len(items), "bagd": any(i.teacher is not None for i in items)}

        student.train()
        bar = progress(range(step, config.iters), desc="distill", total=config.iters, initial=step)
        started = time.perf_counter()
        for step in bar:
            item = items[_order(step, len(items), config.seed)]
            for group in optimizer.param_groups:
                group["lr"] = _lr_at(step, config)
            t0 = time.perf_counter()
            images = item.input.images.to(config.device)
            result = student(images, item.input.cameras, emb)
            seg = seg_fn(result.logits, item.targets.to(config.device), item.supervised.to(config.device))
            bagd = result.logits.new_zeros(())
            if item.teacher is not None:
                s_mu, s_cov, s_mask = result.cell_gaussians()
                tt = item.teacher
                bagd = sum(bagd_term(s_mu, s_cov, tt.means[k].to(s_mu.device), tt.covariances[k].to(s_mu.device),
                                     s_mask & tt.mask[k].to(s_mu.device)) for k in range(tt.top_k)) / tt.top_k
            loss = w.seg * seg + w.bagd * bagd
            if not torch.isfinite(loss):
                raise NonFiniteLossError(f"distill: non-finite loss at step {step} (sample {item.token}); "
                                         f"the checkpoint at step {(step // config.checkpoint_every) * config.checkpoint_every} is kept")
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            records.append({"step": step + 1, "loss": float(loss.detach()), "seg": float(seg.detach()), "bagd": float(bagd.detach()),
                            "bagd_weighted": float(w.bagd * bagd.detach()), "lr": _lr_at(step, config),
                            "gaussians": int(result.gaussians.means.shape[0]), "sample": item.token,
                            "seconds": time.perf_counter() - t0})
            if hasattr(bar, "set_postfix"):
                bar.set_postfix(loss=f"{records[-1]['loss']:.4f}", seg=f"{records[-1]['seg']:.4f}", bagd=f"{records[-1]['bagd']:.2f}")
            if (step + 1) % config.checkpoint_every == 0 or step + 1 == config.iters:
                _save(out, snapshot(step + 1))
                write_json(out / "log.json", records)
                loss_curve_png(out / "loss.png", records)
        seconds = [r["seconds"] for r in records]
        if finished:
            log.info("%s: already trained for %d steps", out, config.iters)
        n_items = int(state.get("samples", 0)) if finished else len(items)
        used_bagd = bool(state.get("bagd", False)) if finished else any(i.teacher is not None for i in items)
        metrics = {"iters": config.iters, "samples": n_items, "classes": classes, "base": base,
                   "bagd": used_bagd, "final_loss": records[-1]["loss"] if records else None,
                   "seconds_per_iter_median": float(np.median(seconds)) if seconds else None,
                   "wall_seconds_this_call": time.perf_counter() - started,
                   "parameters": int(sum(p.numel() for p in student.parameters()))}
        write_json(out / "metrics.json", metrics)
    return metrics
