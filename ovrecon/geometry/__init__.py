"""Core geometry (numpy only): frames, transforms, points, boxes, cameras and the BEV grid."""

from ovrecon.geometry.bev import BEVGrid
from ovrecon.geometry.box import Box3D
from ovrecon.geometry.camera import BoxProjection, Camera, Projection, convex_hull
from ovrecon.geometry.checks import require_finite, require_positive, require_shape
from ovrecon.geometry.pointcloud import PointCloud
from ovrecon.geometry.transform import RigidTransform, matrix_to_quat, quat_to_matrix, yaw_to_quat

__all__ = [
    "BEVGrid", "Box3D", "BoxProjection", "Camera", "PointCloud", "Projection", "RigidTransform",
    "convex_hull", "matrix_to_quat", "quat_to_matrix", "require_finite", "require_positive",
    "require_shape", "yaw_to_quat",
]
