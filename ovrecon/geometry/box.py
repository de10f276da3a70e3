"""Oriented 3D boxes in the nuScenes convention.

Convention:
    A `Box3D` is centred at `center` (the geometric centre, not the bottom), with size `wlh`
    (width along the box's y axis, length along its x axis = the heading, height along z),
    and orientation `wxyz`, a unit quaternion (scalar first). Its yaw is the heading angle
    about +z measured from the frame's +x, counter-clockwise. Corners follow the devkit's
    order (``nuscenes.utils.data_classes.Box.corners``): the first four on the front face (+x
    of the box), the last four on the back; signs (x, y, z) = (+,+,+), (+,-,+), (+,-,-), (+,+,-),
    then the same with x negated.
    mmdet3d boxes ``[x, y, z, l, w, h, yaw]`` convert with `Box3D.from_mmdet3d` (z is the centre
    in mmdet3d v1.x nuScenes infos, verified on the real fixture).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ovrecon.errors import FrameMismatchError
from ovrecon.geometry.checks import require_finite, require_positive, require_shape
from ovrecon.geometry.transform import RigidTransform, matrix_to_quat, quat_to_matrix, yaw_to_quat

# Unit-cube corner signs in the devkit's order (x: length, y: width, z: height).
_CORNER_SIGNS = np.array(
    [[1, 1, 1], [1, -1, 1], [1, -1, -1], [1, 1, -1], [-1, 1, 1], [-1, -1, 1], [-1, -1, -1], [-1, 1, -1]],
    dtype=np.float64,
)
# Corner indices of the 12 edges.
BOX_EDGES = (
    (0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7),
)


@dataclass(frozen=True, eq=False)
class Box3D:
    """An oriented box: centre [3], size wlh [3], orientation wxyz [4], and its frame."""

    center: np.ndarray
    wlh: np.ndarray
    wxyz: np.ndarray
    frame: str

    def __post_init__(self):
        center = require_finite("center", require_shape("center", self.center, (3,))).astype(np.float64)
        wlh = require_positive("wlh", require_shape("wlh", self.wlh, (3,))).astype(np.float64)
        R = quat_to_matrix(self.wxyz)  # validates the quaternion
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "wlh", wlh)
        object.__setattr__(self, "wxyz", matrix_to_quat(R))

    @classmethod
    def from_yaw(cls, center, wlh, yaw: float, frame: str) -> "Box3D":
        """Build a box whose only rotation is `yaw` about +z."""
        return cls(np.asarray(center, float), np.asarray(wlh, float), yaw_to_quat(float(yaw)), frame)

    @classmethod
    def from_mmdet3d(cls, box: np.ndarray, frame: str) -> "Box3D":
        """Build from mmdet3d's ``[x, y, z, l, w, h, yaw]`` (z the centre, yaw about +z from +x)."""
        box = require_finite("bbox_3d", require_shape("bbox_3d", np.asarray(box, float)[:7], (7,)))
        x, y, z, l, w, h, yaw = box
        return cls.from_yaw([x, y, z], [w, l, h], yaw, frame)

    @property
    def rotation(self) -> np.ndarray:  # [3, 3]
        return quat_to_matrix(self.wxyz)

    @property
    def yaw(self) -> float:
        """Heading about +z from +x, counter-clockwise, in (-pi, pi]."""
        heading = self.rotation[:, 0]
        return float(np.arctan2(heading[1], heading[0]))

    @property
    def volume(self) -> float:
        return float(np.prod(self.wlh))

    def corners(self) -> np.ndarray:
        """Return the 8 corners [8, 3] in the devkit's order."""
        w, l, h = self.wlh
        local = _CORNER_SIGNS * np.array([l, w, h]) / 2.0
        return local @ self.rotation.T + self.center

    def footprint(self) -> np.ndarray:
        """Return the bottom face's 4 corners in xy [4, 2], counter-clockwise seen from above."""
        return self.corners()[[2, 3, 7, 6], :2]

    def transform(self, T: RigidTransform) -> "Box3D":
        """Return the box in ``T.to_frame``; `T` must map from the box's frame."""
        if T.from_frame != self.frame:
            raise FrameMismatchError(f"transform maps from '{T.from_frame}' but the box is in '{self.frame}'")
        return Box3D(T.apply(self.center[None])[0], self.wlh, matrix_to_quat(T.rotation @ self.rotation), T.to_frame)

    def contains(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Return a bool mask [N] of the points [N, 3] (same frame) inside the box (+ margin)."""
        points = require_shape("points", points, (None, 3))
        local = (points - self.center) @ self.rotation
        half = self.wlh[[1, 0, 2]] / 2.0 + margin
        return np.all(np.abs(local) <= half, axis=1)

    def to_dict(self, include_frame: bool = True) -> dict:
        """Return the JSON record {center, wlh, wxyz[, frame]}; records whose frame is implied leave it out."""
        record = {"center": self.center.tolist(), "wlh": self.wlh.tolist(), "wxyz": self.wxyz.tolist()}
        if include_frame:
            record["frame"] = self.frame
        return record

    @classmethod
    def from_dict(cls, d: dict, frame: str | None = None) -> "Box3D":
        """Return the box of a record; `frame` is used when the record names none (KeyError if neither)."""
        return cls(np.asarray(d["center"], float), np.asarray(d["wlh"], float), np.asarray(d["wxyz"], float),
                   d["frame"] if frame is None else d.get("frame", frame))

    def __repr__(self) -> str:
        return (
            f"Box3D(center={np.round(self.center, 2).tolist()}, wlh={np.round(self.wlh, 2).tolist()}, "
            f"yaw={self.yaw:.3f}, frame='{self.frame}')"
        )
