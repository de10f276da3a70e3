"""Frame-tagged rigid transforms and quaternion helpers.

Convention:
    Frames are named by strings: ``global`` (nuScenes world), ``ego`` (ego vehicle at a
    timestamp: x forward, y left, z up), ``lidar`` (LIDAR_TOP: x right, y forward, z up in
    nuScenes), ``cam:<CHANNEL>`` (OpenCV: x right, y down, z forward).
    ``T_a_b`` maps points in frame b to frame a: ``p_a = T_a_b @ p_b``. Read names right to
    left: ``T_ego_lidar @ points_lidar -> points_ego``. Composing checks that frames meet:
    ``T_a_b @ T_b_c`` is ``T_a_c``; ``T_a_b @ T_c_d`` raises `FrameMismatchError`.
    Quaternions are unit ``wxyz`` (scalar first, as pyquaternion); scipy's Rotation is
    scalar-last by default, so it is only ever called through the helpers here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ovrecon.errors import FrameMismatchError, InvalidValueError
from ovrecon.geometry.checks import require_finite, require_shape

_ORTHONORMAL_TOL = 1e-5


def quat_to_matrix(wxyz: np.ndarray) -> np.ndarray:
    """Return the 3x3 rotation matrix of a unit quaternion given as wxyz (scalar first)."""
    q = require_finite("wxyz", require_shape("wxyz", wxyz, (4,))).astype(np.float64)
    norm = np.linalg.norm(q)
    if not 0.9 < norm < 1.1:
        raise InvalidValueError(f"wxyz: quaternion norm {norm:.4f} is not ~1: {q.tolist()}")
    w, x, y, z = q / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(rotation: np.ndarray) -> np.ndarray:
    """Return the unit wxyz quaternion (w >= 0) of a 3x3 rotation matrix."""
    R = require_rotation("rotation", rotation)
    trace = np.trace(R)
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def yaw_to_quat(yaw: float) -> np.ndarray:
    """Return the wxyz quaternion of a rotation by `yaw` radians about +z (counter-clockwise)."""
    return np.array([np.cos(yaw / 2.0), 0.0, 0.0, np.sin(yaw / 2.0)])


def require_rotation(name: str, rotation: np.ndarray) -> np.ndarray:
    """Return `rotation` after checking it is a proper 3x3 rotation (orthonormal, det +1)."""
    R = require_finite(name, require_shape(name, rotation, (3, 3))).astype(np.float64)
    error = np.abs(R @ R.T - np.eye(3)).max()
    if error > _ORTHONORMAL_TOL or np.linalg.det(R) < 0:
        raise InvalidValueError(
            f"{name}: not an orthonormal rotation (|R R^T - I| = {error:.2e}, "
            f"det = {np.linalg.det(R):.4f})"
        )
    return R


@dataclass(frozen=True, eq=False)
class RigidTransform:
    """A rigid transform ``T_to_from`` (4x4, float64) that maps points in `from_frame` to `to_frame`."""

    matrix: np.ndarray  # [4, 4]
    to_frame: str
    from_frame: str

    def __post_init__(self):
        M = require_finite("matrix", require_shape("matrix", self.matrix, (4, 4))).astype(np.float64)
        require_rotation("matrix rotation", M[:3, :3])
        if not np.allclose(M[3], [0, 0, 0, 1]):
            raise InvalidValueError(f"matrix: last row must be [0, 0, 0, 1], got {M[3].tolist()}")
        M.setflags(write=False)
        object.__setattr__(self, "matrix", M)

    @classmethod
    def from_rt(cls, rotation: np.ndarray, translation: np.ndarray, to_frame: str, from_frame: str):
        """Build from a 3x3 rotation and a translation [3]."""
        M = np.eye(4)
        M[:3, :3] = require_rotation("rotation", rotation)
        M[:3, 3] = require_finite("translation", require_shape("translation", translation, (3,)))
        return cls(M, to_frame, from_frame)

    @classmethod
    def from_quat(cls, wxyz: np.ndarray, translation: np.ndarray, to_frame: str, from_frame: str):
        """Build from a unit wxyz quaternion and a translation [3] (nuScenes' calibration rows)."""
        return cls.from_rt(quat_to_matrix(wxyz), translation, to_frame, from_frame)

    @classmethod
    def identity(cls, frame: str) -> "RigidTransform":
        return cls(np.eye(4), frame, frame)

    @property
    def rotation(self) -> np.ndarray:  # [3, 3]
        return self.matrix[:3, :3]

    @property
    def translation(self) -> np.ndarray:  # [3]
        return self.matrix[:3, 3]

    @property
    def wxyz(self) -> np.ndarray:  # [4]
        return matrix_to_quat(self.rotation)

    def inverse(self) -> "RigidTransform":
        """Return ``T_from_to``."""
        M = np.eye(4)
        M[:3, :3] = self.rotation.T
        M[:3, 3] = -self.rotation.T @ self.translation
        return RigidTransform(M, self.from_frame, self.to_frame)

    def __matmul__(self, other: "RigidTransform") -> "RigidTransform":
        if not isinstance(other, RigidTransform):
            return NotImplemented
        if self.from_frame != other.to_frame:
            raise FrameMismatchError(
                f"cannot compose T_{self.to_frame}_{self.from_frame} with "
                f"T_{other.to_frame}_{other.from_frame}: '{self.from_frame}' != '{other.to_frame}'"
            )
        return RigidTransform(self.matrix @ other.matrix, self.to_frame, other.from_frame)

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Map points [N, 3] from `from_frame` to `to_frame`."""
        points = require_shape("points", points, (None, 3))
        return points @ self.rotation.T + self.translation

    def __repr__(self) -> str:
        return f"RigidTransform(T_{self.to_frame}_{self.from_frame}, t={np.round(self.translation, 3).tolist()})"
