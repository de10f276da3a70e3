"""Labeled 3D boxes (pseudo-labels or GT) and the ``boxes/<sample>.json`` file format.

Convention:
    Boxes are in the sample's ``ego`` frame, nuScenes convention (centre, wlh, wxyz). The file
    written per keyframe by the label pipeline is::

        {"format": "ovrecon.boxes", "version": 1, "sample_token": "<token>",
         "boxes": [{"center": [x, y, z], "wlh": [w, l, h], "wxyz": [w, x, y, z],
                    "label": "car", "scores": {"car": 0.8, "truck": 0.1, ...},
                    "visibility": 1..4 (nuScenes token; 0 = unknown),
                    "source": "cluster" | "mmdet3d:..." | "gt" | ...,
                    "score": float, "velocity": [vx, vy] (optional)}, ...]}

    ``velocity`` (m/s, ego frame xy) is present for boxes of moving tracks only; a box without it
    has no measured motion (parked, or unknown). ``label`` is a class name (open vocabulary: any string); ``scores`` the classifier's
    per-class scores (may be empty); ``score`` the box's confidence (proposal score times
    the class score, or whatever the writer documents).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path


from ovrecon.atomic import write_json
from ovrecon.errors import CorruptFileError, InvalidValueError, MissingFileError
from ovrecon.geometry import Box3D

BOXES_FORMAT = "ovrecon.boxes"
BOXES_VERSION = 1


@dataclass(frozen=True, eq=False)
class LabeledBox:
    """A box in the ego frame with a class label, class scores, a visibility token and a confidence."""

    box: Box3D
    label: str
    score: float = 1.0
    scores: dict = field(default_factory=dict)
    visibility: int = 0  # nuScenes token 1..4, 0 = unknown
    source: str = ""
    velocity: tuple[float, float] | None = None  # m/s, ego frame xy; None = no measured motion

    def __post_init__(self):
        if not isinstance(self.box, Box3D):
            raise InvalidValueError(f"LabeledBox.box: expected a Box3D, got {type(self.box).__name__}")
        if self.box.frame != "ego":
            raise InvalidValueError(f"LabeledBox.box: must be in the 'ego' frame, got '{self.box.frame}'")
        if not isinstance(self.label, str) or not self.label:
            raise InvalidValueError(f"LabeledBox.label: must be a non-empty string, got {self.label!r}")
        if not math.isfinite(float(self.score)):
            raise InvalidValueError(f"LabeledBox.score: must be finite, got {self.score}")
        if int(self.visibility) not in (0, 1, 2, 3, 4):
            raise InvalidValueError(f"LabeledBox.visibility: must be 0..4, got {self.visibility}")
        scores = {str(k): float(v) for k, v in dict(self.scores).items()}
        if not all(math.isfinite(v) for v in scores.values()):
            raise InvalidValueError(f"LabeledBox.scores: must be finite, got {scores}")
        object.__setattr__(self, "score", float(self.score))
        object.__setattr__(self, "scores", scores)
        object.__setattr__(self, "visibility", int(self.visibility))
        if self.velocity is not None:
            velocity = tuple(float(v) for v in self.velocity)
            if len(velocity) != 2 or not all(math.isfinite(v) for v in velocity):
                raise InvalidValueError(f"LabeledBox.velocity: expected 2 finite numbers, got {self.velocity!r}")
            object.__setattr__(self, "velocity", velocity)

    def to_dict(self) -> dict:
        """Return the JSON record of this box (see the module's Convention)."""
        record = {
            **self.box.to_dict(include_frame=False),
            "label": self.label,
            "scores": dict(self.scores),
            "visibility": self.visibility,
            "source": self.source,
            "score": self.score,
        }
        if self.velocity is not None:
            record["velocity"] = [round(v, 4) for v in self.velocity]
        return record

    @classmethod
    def from_dict(cls, d: dict) -> "LabeledBox":
        """Return the box of a JSON record; raises InvalidValueError on missing keys or bad values."""
        try:
            box = Box3D.from_dict(d, frame="ego")
            label = d["label"]
        except KeyError as exc:
            raise InvalidValueError(f"box record lacks key {exc}") from None
        return cls(
            box, label, float(d.get("score", 1.0)), dict(d.get("scores") or {}),
            int(d.get("visibility", 0)), str(d.get("source", "")), d.get("velocity"),
        )


def write_labeled_boxes(path: str | os.PathLike, sample_token: str, boxes: Sequence[LabeledBox]) -> None:
    """Atomically write ``boxes/<sample>.json``."""
    write_json(path, {
        "format": BOXES_FORMAT, "version": BOXES_VERSION, "sample_token": sample_token,
        "boxes": [b.to_dict() for b in boxes],
    })


def read_labeled_boxes(path: str | os.PathLike) -> tuple[str, list[LabeledBox]]:
    """Return (sample_token, boxes) of a ``boxes/<sample>.json`` file."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "boxes file not found")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise CorruptFileError(path, f"invalid JSON: {type(exc).__name__}: {exc}") from None
    if not isinstance(data, dict) or "sample_token" not in data or "boxes" not in data:
        raise CorruptFileError(path, "not an ovrecon boxes file (needs 'sample_token' and 'boxes')")
    if not isinstance(data["boxes"], list):
        raise CorruptFileError(path, f"boxes: expected a list, got {type(data['boxes']).__name__}")
    boxes = []
    for i, record in enumerate(data["boxes"]):
        if not isinstance(record, dict):
            raise CorruptFileError(path, f"box {i}: expected an object, got {type(record).__name__}")
        try:
            boxes.append(LabeledBox.from_dict(record))
        except KeyError as exc:
            raise CorruptFileError(path, f"box {i}: missing field {exc}") from None
        except (InvalidValueError, TypeError, ValueError, AttributeError) as exc:
            raise CorruptFileError(path, f"box {i}: {exc}") from None
    return str(data["sample_token"]), boxes
