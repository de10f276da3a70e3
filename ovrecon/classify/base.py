"""The classification interface: object crops and 3D boxes in, class probabilities out.

Convention:
    A classifier returns scores [N, C]: one row per item, one column per class of the
    `Vocabulary` in its order, each row a probability distribution (non-negative, sums to 1).
    An item that gives a backend no evidence (no crop for `clip`) gets the uniform row, which
    leaves a log-linear combination with other backends unchanged.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any

import numpy as np

from ovrecon.errors import InvalidValueError
from ovrecon.geometry import Box3D
from ovrecon.geometry.checks import require_finite, require_shape
from ovrecon.vocab import Vocabulary


@dataclass(frozen=True, eq=False)
class CropItem:
    """One object to classify.

    Attributes:
        box: the 3D box (ego frame).
        crop: the background-masked, object-centred crop (RGB uint8 [h, w, 3]), or None.
        points: [P, 3] LiDAR points inside the box (same frame as `box`), or None.
        key: any identifier the caller wants carried along (instance id, proposal index).
        features: the proposal's LiDAR shape features (``Proposal.features``), or None.
    """

    box: Box3D
    crop: np.ndarray | None = None
    points: np.ndarray | None = None
    key: Any = None
    features: dict | None = None

    def __post_init__(self):
        if not isinstance(self.box, Box3D):
            raise InvalidValueError(f"CropItem.box: expected a Box3D, got {type(self.box).__name__}")
        if self.crop is not None:
            crop = np.asarray(self.crop)
            if crop.dtype != np.uint8:
                raise InvalidValueError(f"CropItem.crop: expected dtype uint8 (RGB 0..255), got {crop.dtype}")
            require_shape("CropItem.crop", crop, (None, None, 3))
            if crop.shape[0] == 0 or crop.shape[1] == 0:
                raise InvalidValueError(f"CropItem.crop: empty crop of shape {crop.shape}")
            object.__setattr__(self, "crop", crop)
        if self.points is not None:
            points = require_finite("CropItem.points", require_shape("CropItem.points", np.asarray(self.points, float), (None, 3)))
            object.__setattr__(self, "points", points)


class Classifier(abc.ABC):
    """A classification backend: ``classify(items, vocab) -> scores [N, C]`` (rows sum to 1)."""

    name: str = ""

    @abc.abstractmethod
    def classify(self, items: list[CropItem], vocab: Vocabulary) -> np.ndarray:
        """Return class probabilities [N, C] for `items` over the classes of `vocab`."""

    def config(self) -> dict:
        """Return the resolved options of this backend (saved in the run manifest)."""
        return {"name": self.name}


def softmax(logits: np.ndarray, axis: int = -1) -> np.ndarray:
    """Return softmax(logits) along `axis`, computed stably (rows of -inf only give uniform rows)."""
    logits = np.asarray(logits, dtype=np.float64)
    top = np.max(logits, axis=axis, keepdims=True)
    top = np.where(np.isfinite(top), top, 0.0)
    e = np.exp(logits - top)
    total = e.sum(axis=axis, keepdims=True)
    n = logits.shape[axis] if logits.ndim else 1
    return np.where(total > 0, e / np.where(total > 0, total, 1.0), 1.0 / max(n, 1))


def check_items(items: list[CropItem]) -> list[CropItem]:
    """Return `items` as a list after checking each is a `CropItem`."""
    items = list(items)
    for k, item in enumerate(items):
        if not isinstance(item, CropItem):
            raise InvalidValueError(f"items[{k}]: expected a CropItem, got {type(item).__name__}")
    return items
