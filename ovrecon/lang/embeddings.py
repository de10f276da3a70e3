"""Instance embeddings that labeling stores for Lang-BAGS: ``RUN/embeddings/<sample>.npz``.

Convention:
    One file per labeled keyframe, written before ``boxes/<sample>.json`` (which marks the
    keyframe done), holding ``box_index`` [M] int32 (the index of the instance in
    ``boxes/<sample>.json``; its mask id is box_index + 1 in ``masks/`` and in the BEV
    ``instance`` raster), ``embedding`` [M, D] float32 (the unit VLM image embedding of the
    instance's background-masked crop), ``text_embedding`` [C, D] float32 (the unit class
    embeddings of the vocabulary, ViLD prompt ensembles) and ``classes`` [C] str. Instances
    without a crop (classified by a weight-free backend alone) have no row.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ovrecon.errors import CorruptFileError, MissingFileError, RunDirectoryError

EMBEDDINGS_FOLDER = "embeddings"
MAX_BOX_INDEX = 100_000  # bounds the per-keyframe tables built from box_index
MAX_DIM = 8192


def clip_backend(classifier):
    """Return the classifier itself or the backend of a combination that yields image embeddings (None if none does)."""
    if hasattr(classifier, "take_embeddings") and hasattr(classifier, "text_embeddings"):
        return classifier
    for backend, _ in getattr(classifier, "backends", ()):
        found = clip_backend(backend)
        if found is not None:
            return found
    return None


@dataclass(frozen=True, eq=False)
class InstanceEmbeddings:
    """The stored embeddings of one keyframe (see the module's convention)."""

    box_index: np.ndarray  # [M] int32
    embedding: np.ndarray  # [M, D] float32
    text_embedding: np.ndarray  # [C, D] float32
    classes: tuple

    def __post_init__(self):
        m, c = len(self.box_index), len(self.classes)
        if self.embedding.ndim != 2 or self.embedding.shape[0] != m:
            raise ValueError(f"embedding: expected [{m}, D], got {self.embedding.shape}")
        if self.text_embedding.shape != (c, self.embedding.shape[1]):
            raise ValueError(f"text_embedding: expected [{c}, {self.embedding.shape[1]}], got {self.text_embedding.shape}")

    @property
    def dim(self) -> int:
        return int(self.embedding.shape[1])


def write_instance_embeddings(path, box_index, embedding, text_embedding, classes) -> None:
    """Atomically write one keyframe's instance embeddings (see the module's convention)."""
    from ovrecon.atomic import write_npz

    emb = InstanceEmbeddings(np.asarray(box_index, np.int32).reshape(-1), np.asarray(embedding, np.float32),
                             np.asarray(text_embedding, np.float32), tuple(str(c) for c in classes))
    write_npz(path, box_index=emb.box_index, embedding=emb.embedding, text_embedding=emb.text_embedding,
              classes=np.asarray(emb.classes, dtype=str))


def read_instance_embeddings(path) -> InstanceEmbeddings:
    """Return the `InstanceEmbeddings` of an ``embeddings/<sample>.npz``.

    Raises:
        MissingFileError: no such file; CorruptFileError: unreadable or inconsistent (naming the file).
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "instance embeddings not found (label with --classifier clip to store them)")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in ("box_index", "embedding", "text_embedding", "classes") if k not in data.files]
            if missing:
                raise CorruptFileError(path, f"instance embeddings: missing arrays {missing}")
            arrays = {k: data[k] for k in ("box_index", "embedding", "text_embedding", "classes")}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise CorruptFileError(path, f"unreadable instance embeddings ({type(exc).__name__}: {exc})") from None
    try:
        out = InstanceEmbeddings(arrays["box_index"].astype(np.int32).reshape(-1), arrays["embedding"].astype(np.float32),
                                 arrays["text_embedding"].astype(np.float32), tuple(str(c) for c in arrays["classes"]))
    except ValueError as exc:
        raise CorruptFileError(path, f"inconsistent instance embeddings: {exc}") from None
    if not np.isfinite(out.embedding).all() or not np.isfinite(out.text_embedding).all():
        raise CorruptFileError(path, "instance embeddings hold NaN or inf")
    if len(out.box_index) and (out.box_index.min() < 0 or out.box_index.max() >= MAX_BOX_INDEX
                               or len(np.unique(out.box_index)) != len(out.box_index)):
        raise CorruptFileError(path, f"instance embeddings: box_index must be distinct values in [0, {MAX_BOX_INDEX})")
    if not 1 <= out.dim <= MAX_DIM:
        raise CorruptFileError(path, f"instance embeddings: dimension {out.dim} outside [1, {MAX_DIM}]")
    return out


def read_run_embeddings(run_root, tokens=None) -> dict[str, InstanceEmbeddings]:
    """Return {sample token: `InstanceEmbeddings`} of a labels run (the keyframes `tokens`, default all stored).

    Raises:
        RunDirectoryError: the run holds no embeddings at all, or their dimensions or classes differ.
    """
    from ovrecon.paths import inside

    folder = Path(run_root) / EMBEDDINGS_FOLDER
    if tokens is None:
        tokens = sorted(p.name[:-4] for p in folder.glob("*.npz")) if folder.is_dir() else []
    out = {t: read_instance_embeddings(inside(run_root, EMBEDDINGS_FOLDER, f"{t}.npz", what="sample token"))
           for t in tokens}
    if not out:
        raise RunDirectoryError(f"{folder}: no instance embeddings; label the scene with --classifier clip "
                                "(--clip-model DIR) to store them")
    first = next(iter(out.values()))
    for token, emb in out.items():
        if emb.dim != first.dim or emb.classes != first.classes:
            raise RunDirectoryError(f"{folder}: {token}.npz has dimension {emb.dim} and classes {list(emb.classes)}, "
                                    f"another file {first.dim} and {list(first.classes)}")
    return out
