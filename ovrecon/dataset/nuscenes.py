"""Reader of nuScenes-format tables (v1.0-mini, v1.0-trainval, v1.0-test) through the sqlite index."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from ovrecon.dataset.index import TableIndex
from ovrecon.dataset.model import (
    Annotation, CameraImage, LidarSweep, Sample, Scene, SceneSummary,
)
from ovrecon.errors import CorruptFileError, InvalidValueError, SceneNotFoundError
from ovrecon.geometry import Box3D, Camera, RigidTransform

LIDAR_CHANNEL = "LIDAR_TOP"


class NuScenesTables:
    """One version folder of a nuScenes root, e.g. ``ROOT/v1.0-mini``."""

    def __init__(self, dataroot: Path, version: str, max_sweeps: int = 10):
        self.dataroot = Path(dataroot)
        self.version = version
        self.version_dir = self.dataroot / version
        self.max_sweeps = max_sweeps
        self.index = TableIndex(self.version_dir)

    # -- small tables, loaded whole -------------------------------------------------------------
    @functools.cached_property
    def _sensor_channel(self) -> dict[str, str]:
        return {r["token"]: r["channel"] for r in self.index.all("sensor")}

    @functools.cached_property
    def _category_name(self) -> dict[str, str]:
        return {r["token"]: r["name"] for r in self.index.all("category")}

    @functools.cached_property
    def _attribute_name(self) -> dict[str, str]:
        return {r["token"]: r["name"] for r in self.index.all("attribute")}

    @functools.cached_property
    def _calibration(self) -> dict[str, dict]:
        return {r["token"]: r for r in self.index.all("calibrated_sensor")}

    @functools.cached_property
    def has_annotations(self) -> bool:
        return not self.version.endswith("test") and self.index.count("sample_annotation") > 0

    # -- scenes ---------------------------------------------------------------------------------
    def scenes(self) -> list[SceneSummary]:
        out = []
        for row in self.index.all("scene"):
            first = self.index.get("sample", row["first_sample_token"])
            last = self.index.get("sample", row["last_sample_token"])
            out.append(
                SceneSummary(row["name"], row["token"], int(row["nbr_samples"]),
                             (last["timestamp"] - first["timestamp"]) / 1e6, row.get("description", ""))
            )
        return sorted(out, key=lambda s: s.name)

    def has_scene(self, name: str) -> bool:
        return bool(self.index.where("scene", "name", name))

    def scene(self, name: str) -> Scene:
        rows = self.index.where("scene", "name", name)
        if not rows:
            raise SceneNotFoundError(f"{self.version_dir}: no scene named '{name}'")
        row = rows[0]
        samples = sorted(self.index.where("sample", "scene_token", row["token"]), key=lambda r: r["timestamp"])
        return Scene(
            row["name"], row["token"],
            tuple(self._sample(s, row["name"], i) for i, s in enumerate(samples)),
            row.get("description", ""),
        )

    # -- rows -> model --------------------------------------------------------------------------
    def _pose(self, ego_pose_token: str, to_frame: str = "global", from_frame: str = "ego") -> RigidTransform:
        row = self.index.get("ego_pose", ego_pose_token)
        return self._transform("ego_pose", row, to_frame, from_frame)

    def _transform(self, table: str, row: dict, to_frame: str, from_frame: str) -> RigidTransform:
        try:
            return RigidTransform.from_quat(np.asarray(row["rotation"], float), np.asarray(row["translation"], float),
                                            to_frame, from_frame)
        except (InvalidValueError, KeyError, TypeError, ValueError) as exc:
            raise CorruptFileError(self.version_dir / f"{table}.json", f"row {row.get('token')}: {exc}") from None

    def _sensor_file(self, row: dict) -> Path:
        return self.dataroot / row["filename"]

    def _channel(self, sd: dict) -> str:
        return self._sensor_channel[self._calibration[sd["calibrated_sensor_token"]]["sensor_token"]]

    def _sweep(self, sd: dict) -> LidarSweep:
        calib = self._calibration[sd["calibrated_sensor_token"]]
        return LidarSweep(
            self._sensor_file(sd), int(sd["timestamp"]), self._pose(sd["ego_pose_token"]),
            self._transform("calibrated_sensor", calib, "ego", "lidar"),
        )

    def _sample(self, row: dict, scene_name: str, index: int) -> Sample:
        keyframes = {}
        for sd in self.index.where("sample_data", "sample_token", row["token"]):
            if sd["is_key_frame"]:
                keyframes[self._channel(sd)] = sd
        if LIDAR_CHANNEL not in keyframes:
            raise CorruptFileError(self.version_dir / "sample_data.json", f"sample {row['token']} has no {LIDAR_CHANNEL} keyframe")
        lidar_sd = keyframes[LIDAR_CHANNEL]
        lidar = self._sweep(lidar_sd)
        T_global_ego = lidar.T_global_ego
        T_ego_global = T_global_ego.inverse()

        sweeps, prev = [], lidar_sd["prev"]
        while prev and len(sweeps) < self.max_sweeps - 1:
            sd = self.index.get("sample_data", prev)
            sweeps.append(self._sweep(sd))
            prev = sd["prev"]

        cameras = {}
        for channel, sd in keyframes.items():
            calib = self._calibration[sd["calibrated_sensor_token"]]
            if not calib.get("camera_intrinsic"):
                continue
            T_global_egocam = self._pose(sd["ego_pose_token"], "global", "ego_cam")
            T_egocam_cam = self._transform("calibrated_sensor", calib, "ego_cam", f"cam:{channel}")
            T_ego_cam = T_ego_global @ T_global_egocam @ T_egocam_cam
            camera = Camera(channel, np.asarray(calib["camera_intrinsic"], float), int(sd["width"]), int(sd["height"]), T_ego_cam)
            cameras[channel] = CameraImage(channel, self._sensor_file(sd), int(sd["timestamp"]), camera,
                                           T_global_egocam, T_egocam_cam, sd["token"])

        annotations = []
        for ann in self.index.where("sample_annotation", "sample_token", row["token"]):
            try:
                box_global = Box3D(np.asarray(ann["translation"], float), np.asarray(ann["size"], float),
                                   np.asarray(ann["rotation"], float), "global")
            except (InvalidValueError, KeyError) as exc:
                raise CorruptFileError(self.version_dir / "sample_annotation.json", f"row {ann.get('token')}: {exc}") from None
            instance = self.index.get("instance", ann["instance_token"])
            annotations.append(Annotation(
                token=ann["token"],
                box=box_global.transform(T_ego_global),
                category=self._category_name[instance["category_token"]],
                instance_token=ann["instance_token"],
                attributes=tuple(self._attribute_name[a] for a in ann.get("attribute_tokens", [])),
                visibility=int(ann["visibility_token"]) if ann.get("visibility_token") else 4,
                num_lidar_pts=int(ann.get("num_lidar_pts", -1)),
            ))
        return Sample(
            token=row["token"], scene_name=scene_name, index=index, timestamp=int(row["timestamp"]),
            T_global_ego=T_global_ego, lidar=lidar, sweeps=tuple(sweeps), cameras=cameras,
            annotations=tuple(annotations), has_annotations=self.has_annotations,
        )
