"""The hit rate of a compressed language feature: do the teacher embedding and its reconstruction pick the same class?

Convention:
    A row's class is the argmax of its cosine similarities to the class text embeddings W
    (the zero-shot decision; a positive logit scale does not change it). The hit rate is the
    share of rows whose reconstruction gets the teacher's class; per class it is grouped by
    the teacher's class (the class the stored feature should keep answering).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ovrecon.errors import ShapeError


@dataclass(frozen=True, eq=False)
class HitRate:
    """Hit rates overall and per teacher class.

    Attributes:
        classes: class names (W's rows).
        hits: [C] rows of each teacher class whose reconstruction picks the same class.
        counts: [C] rows of each teacher class.
        teacher: [N] teacher classes; student: [N] classes of the reconstructions.
    """

    classes: tuple
    hits: np.ndarray
    counts: np.ndarray
    teacher: np.ndarray
    student: np.ndarray

    @property
    def overall(self) -> float:
        return float(self.hits.sum() / max(self.counts.sum(), 1))

    def per_class(self) -> dict:
        """Return {class: hit rate or None (no teacher row of that class)}."""
        return {c: (float(h / n) if n else None) for c, h, n in zip(self.classes, self.hits, self.counts)}

    def to_dict(self) -> dict:
        return {"overall": self.overall, "per_class": self.per_class(),
                "counts": {c: int(n) for c, n in zip(self.classes, self.counts)}}


def zero_shot_classes(x: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Return the argmax class [N] of embeddings [N, D] against class embeddings [C, D] (cosine)."""
    x = np.asarray(x, np.float64)
    W = np.asarray(W, np.float64)
    xn = x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-12)
    Wn = W / np.maximum(np.linalg.norm(W, axis=1, keepdims=True), 1e-12)
    return np.argmax(xn @ Wn.T, axis=1)


def hit_rate(x_orig: np.ndarray, x_rec: np.ndarray, W: np.ndarray, classes=None) -> HitRate:
    """Return the `HitRate` of reconstructions `x_rec` [N, D] of teacher embeddings `x_orig` [N, D] against W [C, D]."""
    x_orig, x_rec, W = (np.asarray(a) for a in (x_orig, x_rec, W))
    if x_orig.ndim != 2 or x_orig.shape != x_rec.shape or W.ndim != 2 or W.shape[1] != x_orig.shape[1] or not len(W):
        raise ShapeError(f"hit_rate: expected x_orig, x_rec [N, D] and W [C, D] (C >= 1), got "
                         f"{x_orig.shape}, {x_rec.shape}, {W.shape}")
    classes = tuple(classes) if classes is not None else tuple(str(c) for c in range(len(W)))
    if len(classes) != len(W):
        raise ShapeError(f"hit_rate: {len(classes)} class names for {len(W)} rows of W")
    teacher = zero_shot_classes(x_orig, W)
    student = zero_shot_classes(x_rec, W)
    counts = np.bincount(teacher, minlength=len(W))
    hits = np.bincount(teacher[teacher == student], minlength=len(W))
    return HitRate(classes, hits, counts, teacher, student)
