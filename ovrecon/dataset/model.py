"""The scene model every reader returns: `Scene` -> `Sample` -> cameras, LiDAR, annotations.

Convention:
    A `Sample` is one keyframe. Everything it exposes is in its **ego frame at the LiDAR
    keyframe's timestamp** (frame name ``ego``): annotations, the LiDAR cloud (sweeps
    aggregated into it), and each `Camera.T_ego_cam` (ego motion between the camera's and the
    LiDAR's timestamp folded in, as the devkit's ``map_pointcloud_to_image`` does).
    ``T_global_ego`` is the keyframe's ego pose. Samples are plain picklable values: they hold
    paths and transforms, and read files only when asked (`Sample.load_lidar`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ovrecon.geometry import Box3D, Camera, PointCloud, RigidTransform

CAMERA_CHANNELS = (
    "CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_FRONT_LEFT",
)

# The ten nuScenes detection classes, and how nuScenes category names map onto them.
DETECTION_CLASSES = (
    "car", "truck", "trailer", "bus", "construction_vehicle",
    "bicycle", "motorcycle", "pedestrian", "traffic_cone", "barrier",
)
_CATEGORY_TO_CLASS = {
    "vehicle.car": "car", "vehicle.truck": "truck", "vehicle.trailer": "trailer",
    "vehicle.bus.bendy": "bus", "vehicle.bus.rigid": "bus",
    "vehicle.construction": "construction_vehicle", "vehicle.bicycle": "bicycle",
    "vehicle.motorcycle": "motorcycle", "human.pedestrian.adult": "pedestrian",
    "human.pedestrian.child": "pedestrian", "human.pedestrian.construction_worker": "pedestrian",
    "human.pedestrian.police_officer": "pedestrian", "movable_object.trafficcone": "traffic_cone",
    "movable_object.barrier": "barrier",
}


def category_to_class(category: str) -> str | None:
    """Return the detection class of a nuScenes category name, or the open-vocabulary name.

    Categories outside the ten detection classes map to their last dotted component when it is
    an open-vocabulary extra (``human.pedestrian.stroller`` -> ``stroller``), else None.
    """
    if category in _CATEGORY_TO_CLASS:
        return _CATEGORY_TO_CLASS[category]
    if category in DETECTION_CLASSES:
        return category
    last = category.rsplit(".", 1)[-1]
    return last if last in {"stroller", "wheelchair"} else None


VISIBILITY_UNKNOWN = 0  # an annotation without a visibility token (mmdet3d infos): evaluation computes one


@dataclass(frozen=True, eq=False)
class Annotation:
    """A ground-truth box of a sample, in the sample's ego frame."""

    token: str
    box: Box3D
    category: str  # nuScenes category name, e.g. "vehicle.car"
    instance_token: str = ""
    attributes: tuple[str, ...] = ()
    visibility: int = 4  # nuScenes visibility token 1..4 (0-40, 40-60, 60-80, 80-100 %); 0 = unknown
    num_lidar_pts: int = -1  # -1 when unknown
    velocity: np.ndarray | None = None  # [2] ego-frame xy m/s, or None

    @property
    def detection_class(self) -> str | None:
        return category_to_class(self.category)


@dataclass(frozen=True, eq=False)
class LidarSweep:
    """One LiDAR sweep file and where it was: its ego pose and the LiDAR's calibration."""

    path: Path
    timestamp: int  # microseconds
    T_global_ego: RigidTransform  # ego pose at this sweep ("global" <- "ego@t")
    T_ego_lidar: RigidTransform  # calibration ("ego" <- "lidar")


@dataclass(frozen=True, eq=False)
class CameraImage:
    """One camera image of a sample, with its calibration in both conventions.

    `camera` projects points of the sample's ego frame; `T_global_egocam` and `T_egocam_cam`
    are the raw nuScenes pose and calibration at the image's own timestamp.
    """

    channel: str
    path: Path
    timestamp: int
    camera: Camera
    T_global_egocam: RigidTransform
    T_egocam_cam: RigidTransform
    token: str = ""


@dataclass(frozen=True, eq=False)
class Sample:
    """One keyframe: LiDAR (with earlier sweeps), six cameras, ego pose, annotations."""

    token: str
    scene_name: str
    index: int  # position within the scene
    timestamp: int
    T_global_ego: RigidTransform
    lidar: LidarSweep
    sweeps: tuple[LidarSweep, ...] = ()  # earlier sweeps, nearest first (keyframe excluded)
    cameras: dict[str, CameraImage] = field(default_factory=dict)
    annotations: tuple[Annotation, ...] = ()
    has_annotations: bool = True  # False for test splits / inputs without GT

    @property
    def T_ego_lidar(self) -> RigidTransform:
        return self.lidar.T_ego_lidar

    def camera(self, channel: str) -> Camera:
        return self.cameras[channel].camera

    def load_lidar(self, nsweeps: int = 1, remove_ego_radius: float = 0.0) -> PointCloud:
        """Return the LiDAR cloud in the sample's ego frame, `nsweeps` sweeps aggregated.

        Sweep points are moved into the keyframe's ego frame through the global frame, and get
        their time lag (keyframe timestamp - sweep timestamp, seconds) in ``time_lag``. With
        ``remove_ego_radius > 0`` points within that xy radius of each sweep's sensor are
        dropped (the devkit's ``remove_close``, applied in the LiDAR frame).
        """
        from ovrecon.dataset.lidar import load_sweeps

        return load_sweeps(self, nsweeps, remove_ego_radius)


@dataclass(frozen=True, eq=False)
class Scene:
    """A named sequence of keyframes."""

    name: str
    token: str
    samples: tuple[Sample, ...]
    description: str = ""

    @property
    def duration(self) -> float:
        """Seconds between the first and the last keyframe."""
        if len(self.samples) < 2:
            return 0.0
        return (self.samples[-1].timestamp - self.samples[0].timestamp) / 1e6

    def sample(self, key: str | int) -> Sample:
        """Return a sample by token or index."""
        from ovrecon.errors import SceneNotFoundError

        if isinstance(key, int):
            return self.samples[key]
        for s in self.samples:
            if s.token == key:
                return s
        raise SceneNotFoundError(f"scene {self.name} has no sample '{key}'")


@dataclass(frozen=True)
class SceneSummary:
    """What `Dataset.scenes()` lists without opening scenes: name, keyframe count, duration."""

    name: str
    token: str
    num_samples: int
    duration: float
    description: str = ""


def missing_sensor_files(sample: Sample) -> list[str]:
    """Return what a keyframe lacks on disk: ``LIDAR_TOP``, camera channels, ``sweeps 9/9``; empty when complete."""
    missing = [] if sample.lidar.path.exists() else ["LIDAR_TOP"]
    missing += [channel for channel, image in sample.cameras.items() if not image.path.exists()]
    absent = sum(not sweep.path.exists() for sweep in sample.sweeps)
    if absent:
        missing.append(f"sweeps {absent}/{len(sample.sweeps)}")
    return missing


def with_present_sweeps(sample: Sample) -> Sample:
    """Return `sample` without the sweeps whose files are missing, so aggregation uses those present."""
    from dataclasses import replace

    sweeps = tuple(sw for sw in sample.sweeps if sw.path.exists())
    return sample if len(sweeps) == len(sample.sweeps) else replace(sample, sweeps=sweeps)


def split_by_lidar(samples) -> tuple[list[Sample], list[tuple[Sample, str]]]:
    """Return the samples with their LiDAR keyframe file (`with_present_sweeps`), and (sample, what it lacks) for the others."""
    usable, skipped = [], []
    for sample in samples:
        if sample.lidar.path.exists():
            usable.append(with_present_sweeps(sample))
        else:
            skipped.append((sample, f"LiDAR file {sample.lidar.path}"))
    return usable, skipped


def warn_skipped(log, stage: str, scene_name: str, skipped: list[tuple[Sample, str]], total: int) -> None:
    """Log one line for the keyframes a stage skips because their files are missing."""
    if skipped:
        first = skipped[0]
        log.warning("%s %s: %d of %d keyframe(s) skipped, their files are missing (%s lacks %s%s)", stage, scene_name,
                    len(skipped), total, first[0].token, first[1], ", ..." if len(skipped) > 1 else "")
