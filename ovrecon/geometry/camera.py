"""Pinhole cameras and the projection of points and boxes into them.

Convention:
    Camera frames are OpenCV's: x right, y down, z forward (depth). Pixel (u, v) has u along
    the image width and v along its height, with (0, 0) the top-left corner of the top-left
    pixel, so pixel centres sit at half-integers and a point is in the image when
    0 <= u < width and 0 <= v < height. ``Camera.T_ego_cam`` maps camera points to the
    ego frame of the *sample* (the LiDAR keyframe), ego motion between the camera's and
    the LiDAR's timestamps included, so ego points project with it directly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ovrecon.errors import InvalidValueError
from ovrecon.geometry.box import BOX_EDGES, Box3D
from ovrecon.geometry.checks import require_finite, require_shape
from ovrecon.geometry.transform import RigidTransform

NEAR_PLANE = 0.1  # metres; points closer than this to the camera plane are not projected


MIN_FOCAL_PX = 1e-3
MAX_FOCAL_PX = 1e7


@dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole camera: intrinsics K [3, 3], image size, and pose ``T_ego_cam``."""

    name: str
    K: np.ndarray
    width: int
    height: int
    T_ego_cam: RigidTransform

    def __post_init__(self):
        K = require_finite("K", require_shape("K", self.K, (3, 3))).astype(np.float64)
        if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0, 0, 1]):
            raise InvalidValueError(f"{self.name}: K must have positive focal lengths and last row [0, 0, 1]")
        if self.width <= 0 or self.height <= 0:
            raise InvalidValueError(f"{self.name}: image size must be positive, got {self.width}x{self.height}")
        # Focal lengths far outside any real lens (1e-300, 1e300) overflow or underflow the projection.
        if not (MIN_FOCAL_PX <= K[0, 0] <= MAX_FOCAL_PX and MIN_FOCAL_PX <= K[1, 1] <= MAX_FOCAL_PX):
            raise InvalidValueError(f"{self.name}: focal lengths must lie in [{MIN_FOCAL_PX:g}, {MAX_FOCAL_PX:g}] px, "
                                    f"got fx={K[0, 0]:g}, fy={K[1, 1]:g}")
        if np.abs(K[:2, 1:]).max() > MAX_FOCAL_PX:
            raise InvalidValueError(f"{self.name}: principal point or skew beyond {MAX_FOCAL_PX:g} px")
        object.__setattr__(self, "K", K)

    @property
    def frame(self) -> str:
        return self.T_ego_cam.from_frame

    @property
    def T_cam_ego(self) -> RigidTransform:
        return self.T_ego_cam.inverse()

    @property
    def center_ego(self) -> np.ndarray:  # [3]
        return self.T_ego_cam.translation

    def scaled(self, width: int, height: int) -> "Camera":
        """Return the same camera for an image resized to width x height."""
        K = self.K.copy()
        K[0] *= width / self.width
        K[1] *= height / self.height
        return Camera(self.name, K, width, height, self.T_ego_cam)

    def project(self, points_ego: np.ndarray, near: float = NEAR_PLANE) -> "Projection":
        """Project ego points [N, 3] into the image; see `Projection`."""
        points_cam = self.T_cam_ego.apply(require_shape("points_ego", points_ego, (None, 3)))
        return project_cam_points(points_cam, self.K, self.width, self.height, near)

    def project_box(self, box_ego: Box3D, near: float = NEAR_PLANE) -> "BoxProjection":
        """Project a box in the ego frame, clipping its edges at the near plane."""
        corners_cam = self.T_cam_ego.apply(box_ego.corners())
        return project_box_corners(corners_cam, self.K, self.width, self.height, near)


@dataclass(frozen=True, eq=False)
class Projection:
    """Projected points: pixel coordinates, depth along the optical axis, and a validity mask.

    Attributes:
        uv: [N, 2] pixel coordinates (undefined where depth < near).
        depth: [N] z in the camera frame, metres.
        valid: [N] depth >= near and inside the image.
    """

    uv: np.ndarray
    depth: np.ndarray
    valid: np.ndarray


@dataclass(frozen=True, eq=False)
class BoxProjection:
    """A projected box: its convex hull in pixels, the hull's 2D box clipped to the image.

    Attributes:
        hull: [M, 2] convex polygon (counter-clockwise in pixel axes) of the part of the box
            in front of the near plane; empty when the box is entirely behind it.
        bbox: (u0, v0, u1, v1) of the hull clipped to the image, or None when it misses the image.
        min_depth: depth of the nearest clipped corner, metres (inf when behind).
    """

    hull: np.ndarray
    bbox: tuple[float, float, float, float] | None
    min_depth: float

    @property
    def visible(self) -> bool:
        return self.bbox is not None

    @property
    def bbox_area(self) -> float:
        if self.bbox is None:
            return 0.0
        u0, v0, u1, v1 = self.bbox
        return float((u1 - u0) * (v1 - v0))


def project_cam_points(points_cam: np.ndarray, K: np.ndarray, width: int, height: int, near: float = NEAR_PLANE) -> Projection:
    """Project camera-frame points [N, 3] with intrinsics K; see `Projection`."""
    depth = points_cam[:, 2]
    in_front = depth >= near
    safe = np.where(in_front, depth, 1.0)
    uvw = points_cam @ K.T
    uv = uvw[:, :2] / safe[:, None]
    valid = in_front & (uv[:, 0] >= 0) & (uv[:, 0] < width) & (uv[:, 1] >= 0) & (uv[:, 1] < height)
    return Projection(uv, depth, valid)


def clip_box_edges(corners_cam: np.ndarray, near: float = NEAR_PLANE) -> np.ndarray:
    """Return the points [M, 3] of the box's corners and edge crossings that lie at depth >= near."""
    corners_cam = require_shape("corners_cam", corners_cam, (8, 3))
    z = corners_cam[:, 2]
    kept = [corners_cam[z >= near]]
    for a, b in BOX_EDGES:
        za, zb = z[a], z[b]
        if (za - near) * (zb - near) < 0:  # the edge crosses the near plane
            t = (near - za) / (zb - za)
            kept.append((corners_cam[a] + t * (corners_cam[b] - corners_cam[a]))[None])
    return np.concatenate(kept)


def project_box_corners(corners_cam: np.ndarray, K: np.ndarray, width: int, height: int, near: float = NEAR_PLANE) -> BoxProjection:
    """Project box corners [8, 3] in the camera frame; see `BoxProjection`."""
    points = clip_box_edges(corners_cam, near)
    if len(points) == 0:
        return BoxProjection(np.zeros((0, 2)), None, float("inf"))
    uv = (points @ K.T)[:, :2] / points[:, 2:3]
    hull = convex_hull(uv)
    u0, v0 = np.clip(hull.min(0), 0, [width, height])
    u1, v1 = np.clip(hull.max(0), 0, [width, height])
    bbox = (float(u0), float(v0), float(u1), float(v1)) if (u1 > u0 and v1 > v0) else None
    return BoxProjection(hull, bbox, float(points[:, 2].min()))


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Return the convex hull [M, 2] of 2D points (Andrew's monotone chain), counter-clockwise."""
    points = require_shape("points", points, (None, 2))
    pts = np.unique(points, axis=0)
    if len(pts) <= 2:
        return pts

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])
