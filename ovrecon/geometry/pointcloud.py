"""A point cloud tagged with the frame its coordinates are in."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ovrecon.errors import FrameMismatchError
from ovrecon.geometry.checks import require_finite, require_shape
from ovrecon.geometry.transform import RigidTransform


@dataclass(frozen=True, eq=False)
class PointCloud:
    """Points [N, 3] in `frame`, with optional per-point attributes of length N.

    Attributes:
        xyz: float64 [N, 3].
        frame: name of the frame of `xyz` (see `ovrecon.geometry.transform`).
        intensity: [N] LiDAR return intensity, or None.
        ring: [N] laser ring index, or None.
        time_lag: [N] seconds between this point's sweep and the keyframe (>= 0), or None.
    """

    xyz: np.ndarray
    frame: str
    intensity: np.ndarray | None = None
    ring: np.ndarray | None = None
    time_lag: np.ndarray | None = field(default=None)

    def __post_init__(self):
        xyz = require_finite("xyz", require_shape("xyz", self.xyz, (None, 3))).astype(np.float64)
        object.__setattr__(self, "xyz", xyz)
        for name in ("intensity", "ring", "time_lag"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, require_shape(name, value, (len(xyz),)))

    def __len__(self) -> int:
        return len(self.xyz)

    def transform(self, T: RigidTransform) -> "PointCloud":
        """Return the cloud in ``T.to_frame``; `T` must map from this cloud's frame."""
        if T.from_frame != self.frame:
            raise FrameMismatchError(
                f"transform maps from '{T.from_frame}' but the points are in '{self.frame}'"
            )
        return replace(self, xyz=T.apply(self.xyz), frame=T.to_frame)

    def select(self, mask: np.ndarray) -> "PointCloud":
        """Return the subset of points where `mask` [N] (bool or indices) selects them."""
        pick = lambda a: None if a is None else a[mask]  # noqa: E731
        return PointCloud(self.xyz[mask], self.frame, pick(self.intensity), pick(self.ring), pick(self.time_lag))

    @staticmethod
    def concatenate(clouds: "list[PointCloud]") -> "PointCloud":
        """Stack clouds of the same frame; an attribute survives only if every cloud has it."""
        if not clouds:
            raise ValueError("concatenate: no point clouds given")
        frames = {c.frame for c in clouds}
        if len(frames) != 1:
            raise FrameMismatchError(f"concatenate: clouds in different frames {sorted(frames)}")

        def cat(name):
            values = [getattr(c, name) for c in clouds]
            return None if any(v is None for v in values) else np.concatenate(values)

        return PointCloud(
            np.concatenate([c.xyz for c in clouds]), clouds[0].frame, cat("intensity"), cat("ring"), cat("time_lag")
        )
