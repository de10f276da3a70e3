"""Class-agnostic 3D proposals and the ``proposals/<sample>.json`` file format.

Convention:
    A `Proposal` box is always in the sample's ``ego`` frame (the keyframe's ego pose at the
    LiDAR timestamp), nuScenes box convention (centre, wlh, wxyz). The file written per
    keyframe is::

        {"format": "ovrecon.proposals", "version": 1,
         "sample_token": "<token>",
         "source": "cluster" | "mmdet3d:<file>" | "nuscenes-results:<file>" | ...,
         "config": {... resolved ClusterConfig, or {} for imported boxes ...},
         "proposals": [{"center": [x, y, z], "wlh": [w, l, h], "wxyz": [w, x, y, z],
                        "score": float, "source": str, "num_points": int}, ...]}

    ``num_points`` is the number of LiDAR points (all aggregated sweeps) that produced or
    fall in the box, -1 when unknown (0: a tracked box placed into a keyframe where its object
    was not detected); ``score`` is in [0, 1] for clustering ((1 - background posterior) x a
    point-count factor) and the detector's score for imported boxes. Optional keys of scene-level
    clustering: ``velocity`` [vx, vy] (m/s, ego frame; only for moving tracks), ``track_id`` (int,
    the same object across the scene's keyframes) and ``features`` (the track's fused LiDAR shape
    features, `ovrecon.proposals.shape.ShapeFeatures.to_dict` plus ``axis_known``).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path


from ovrecon.atomic import write_json
from ovrecon.errors import CorruptFileError, InvalidValueError, MissingFileError
from ovrecon.geometry import Box3D

PROPOSALS_FORMAT = "ovrecon.proposals"
PROPOSALS_VERSION = 1


@dataclass(frozen=True, eq=False)
class Proposal:
    """A class-agnostic box in the ego frame, with a score, its origin and its LiDAR support."""

    box: Box3D
    score: float = 1.0
    source: str = "cluster"
    num_points: int = -1
    velocity: tuple[float, float] | None = None
    track_id: int | None = None
    features: dict | None = None

    def __post_init__(self):
        if not isinstance(self.box, Box3D):
            raise InvalidValueError(f"Proposal.box: expected a Box3D, got {type(self.box).__name__}")
        if self.box.frame != "ego":
            raise InvalidValueError(f"Proposal.box: must be in the 'ego' frame, got '{self.box.frame}'")
        score = float(self.score)
        if not math.isfinite(score):
            raise InvalidValueError(f"Proposal.score: must be finite, got {self.score}")
        object.__setattr__(self, "score", score)
        object.__setattr__(self, "num_points", int(self.num_points))
        if self.velocity is not None:
            velocity = tuple(float(v) for v in self.velocity)
            if len(velocity) != 2 or not all(math.isfinite(v) for v in velocity):
                raise InvalidValueError(f"Proposal.velocity: expected 2 finite numbers, got {self.velocity!r}")
            object.__setattr__(self, "velocity", velocity)
        if self.features is not None and not isinstance(self.features, dict):
            raise InvalidValueError(f"Proposal.features: expected a mapping, got {type(self.features).__name__}")

    def to_dict(self) -> dict:
        """Return the JSON record of this proposal (see the module's Convention)."""
        record = {
            **self.box.to_dict(include_frame=False),
            "score": self.score,
            "source": self.source,
            "num_points": self.num_points,
        }
        if self.velocity is not None:
            record["velocity"] = [round(v, 4) for v in self.velocity]
        if self.track_id is not None:
            record["track_id"] = int(self.track_id)
        if self.features is not None:
            record["features"] = self.features
        return record

    @classmethod
    def from_dict(cls, d: dict) -> "Proposal":
        """Return the proposal of a JSON record; raises InvalidValueError on bad values."""
        try:
            box = Box3D.from_dict(d, frame="ego")
        except KeyError as exc:
            raise InvalidValueError(f"proposal record lacks key {exc}") from None
        track_id = d.get("track_id")
        return cls(box, float(d.get("score", 1.0)), str(d.get("source", "")), int(d.get("num_points", -1)),
                   velocity=d.get("velocity"), track_id=int(track_id) if track_id is not None else None,
                   features=d.get("features"))


@dataclass(frozen=True, eq=False)
class ProposalSet:
    """The content of one ``proposals/<sample>.json``: the sample, who made the boxes, how, and the boxes."""

    sample_token: str
    source: str
    proposals: tuple[Proposal, ...]
    config: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "format": PROPOSALS_FORMAT,
            "version": PROPOSALS_VERSION,
            "sample_token": self.sample_token,
            "source": self.source,
            "config": self.config,
            "proposals": [p.to_dict() for p in self.proposals],
        }

    @classmethod
    def from_dict(cls, d: dict, origin: str = "proposals") -> "ProposalSet":
        if not isinstance(d, dict) or "sample_token" not in d or "proposals" not in d:
            raise InvalidValueError(f"{origin}: not an ovrecon proposals file (needs 'sample_token' and 'proposals')")
        if d.get("format", PROPOSALS_FORMAT) != PROPOSALS_FORMAT or d.get("version", PROPOSALS_VERSION) != PROPOSALS_VERSION:
            raise InvalidValueError(f"{origin}: unsupported format {d.get('format')!r} version {d.get('version')!r} "
                                    f"(this ovrecon reads {PROPOSALS_FORMAT!r} version {PROPOSALS_VERSION})")
        if not isinstance(d["proposals"], list):
            raise InvalidValueError(f"{origin}: 'proposals' must be a list, got {type(d['proposals']).__name__}")
        proposals = []
        for i, record in enumerate(d["proposals"]):
            if not isinstance(record, dict):
                raise InvalidValueError(f"{origin}: proposal {i}: expected an object, got {type(record).__name__}")
            try:
                proposals.append(Proposal.from_dict(record))
            except InvalidValueError as exc:
                raise InvalidValueError(f"{origin}: proposal {i}: {exc}") from None
        return cls(str(d["sample_token"]), str(d.get("source", "")), tuple(proposals), dict(d.get("config") or {}))


def write_proposals(path: str | os.PathLike, proposal_set: ProposalSet) -> None:
    """Atomically write a `ProposalSet` as ``proposals/<sample>.json``."""
    write_json(path, proposal_set.to_dict())


def read_proposals(path: str | os.PathLike) -> ProposalSet:
    """Return the `ProposalSet` of a ``proposals/<sample>.json`` file."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "proposals file not found")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CorruptFileError(path, f"invalid JSON: {exc}") from None
    try:
        return ProposalSet.from_dict(data, origin=str(path))
    except InvalidValueError as exc:
        raise CorruptFileError(path, str(exc).removeprefix(f"{path}: ")) from None
