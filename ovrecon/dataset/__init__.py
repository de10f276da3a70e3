"""Datasets on disk (nuScenes tables, mmdet3d info pickles) as `Scene` / `Sample` values."""

from ovrecon.dataset.model import (
    CAMERA_CHANNELS, DETECTION_CLASSES, Annotation, CameraImage, LidarSweep, Sample, Scene,
    SceneSummary, category_to_class,
)

__all__ = [
    "CAMERA_CHANNELS", "DETECTION_CLASSES", "Annotation", "CameraImage", "LidarSweep", "Sample",
    "Scene", "SceneSummary", "category_to_class", "open_dataset",
]


def open_dataset(dataroot=None, **kwargs):
    """Open a nuScenes root or an mmdet3d info pickle; see `ovrecon.dataset.open.open_dataset`."""
    from ovrecon.dataset.open import open_dataset as _open

    return _open(dataroot, **kwargs)
