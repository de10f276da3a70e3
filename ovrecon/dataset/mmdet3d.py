"""Reader of mmdet3d v1.x info pickles (``info_version`` 1.x), through a restricted unpickler.

Pickles from elsewhere can run arbitrary code when loaded with `pickle.load`. `load_info_pickle`
reads them through `ovrecon.dataset.unpickle`, which lets only plain data through (numbers,
strings, containers, numeric and fixed-width string arrays) and refuses anything else with one line
naming the file.

Convention:
    mmdet3d boxes ``bbox_3d = [x, y, z, l, w, h, yaw]`` are in the LiDAR frame, z at the box
    centre (verified on the real nuScenes fixture: points-in-box counts reproduce
    ``num_lidar_pts``), ``l`` along the heading, yaw about LiDAR +z from LiDAR +x,
    counter-clockwise. They become `Box3D` in the sample's ego frame. Camera poses come from
    ``lidar2cam``, which already folds in the ego motion between the LiDAR's and the camera's
    timestamps: ``T_ego_cam = lidar2ego @ inv(lidar2cam)``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ovrecon.dataset.model import VISIBILITY_UNKNOWN, Annotation, CameraImage, LidarSweep, Sample, Scene, SceneSummary
from ovrecon.dataset.unpickle import load_data_pickle
from ovrecon.errors import CorruptFileError, InvalidValueError, SceneNotFoundError
from ovrecon.geometry import Box3D, Camera, RigidTransform

SCENE_GAP_S = 2.0  # keyframes are 0.5 s apart; a larger gap starts a new scene when no scene token is given


def load_info_pickle(path: str | Path) -> dict:
    """Return the content of an mmdet3d info pickle, refusing anything but plain data (`load_data_pickle`)."""
    return load_data_pickle(path)


class MMDet3DInfos:
    """Scenes of an mmdet3d v1.x info pickle; data files are looked up beside the pickle."""

    def __init__(self, path: str | Path, max_sweeps: int = 10):
        self.path = Path(path)
        self.max_sweeps = max_sweeps
        content = load_info_pickle(self.path)
        if not isinstance(content, dict) or "data_list" not in content:
            raise CorruptFileError(self.path, "not an mmdet3d v1.x info file (no 'data_list'; v0.x infos are not supported)")
        self.metainfo = content.get("metainfo", {})
        if not isinstance(self.metainfo, dict):
            raise CorruptFileError(self.path, f"metainfo: expected a dict, got {type(self.metainfo).__name__}")
        categories = self.metainfo.get("categories", {})
        try:
            self.class_names = {int(v): str(k) for k, v in dict(categories).items()}
        except (TypeError, ValueError) as exc:
            raise CorruptFileError(self.path, f"metainfo.categories: expected {{name: integer label}} ({exc})") from None
        self.data_list = content["data_list"]
        if not isinstance(self.data_list, list):
            raise CorruptFileError(self.path, f"data_list: expected a list, got {type(self.data_list).__name__}")
        for i, info in enumerate(self.data_list):
            if not isinstance(info, dict):
                raise CorruptFileError(self.path, f"data_list[{i}]: expected a dict, got {type(info).__name__}")
            if "timestamp" not in info:
                raise CorruptFileError(self.path, f"data_list[{i}]: missing 'timestamp'")
            try:
                _seconds(info["timestamp"])
            except (TypeError, ValueError, OverflowError):
                raise CorruptFileError(self.path, f"data_list[{i}]: timestamp: expected a number, "
                                                  f"got {info['timestamp']!r:.40}") from None
        self._groups = self._group_scenes()

    def _group_scenes(self) -> dict[str, list[int]]:
        order = sorted(range(len(self.data_list)), key=lambda i: float(self.data_list[i].get("timestamp", 0)))
        groups: dict[str, list[int]] = {}
        if all("scene_token" in self.data_list[i] for i in order):
            for i in order:
                groups.setdefault(str(self.data_list[i]["scene_token"]), []).append(i)
            keys = list(groups)
        else:
            keys, last = [], None
            for i in order:
                t = _seconds(self.data_list[i].get("timestamp", 0))
                if last is None or t - last > SCENE_GAP_S:
                    keys.append(str(len(keys)))
                    groups[keys[-1]] = []
                groups[keys[-1]].append(i)
                last = t
        stem = self.path.stem
        if len(keys) == 1:
            return {stem: groups[keys[0]]}
        return {f"{stem}-{k:04d}": groups[key] for k, key in enumerate(keys)}

    def scenes(self) -> list[SceneSummary]:
        out = []
        for name, idx in self._groups.items():
            times = [_seconds(self.data_list[i].get("timestamp", 0)) for i in idx]
            out.append(SceneSummary(name, name, len(idx), max(times) - min(times)))
        return out

    def has_scene(self, name: str) -> bool:
        return name in self._groups

    def scene(self, name: str) -> Scene:
        if name not in self._groups:
            raise SceneNotFoundError(f"{self.path}: no scene named '{name}'")
        return Scene(name, name, tuple(self._checked_sample(i, name, k) for k, i in enumerate(self._groups[name])))

    def _checked_sample(self, i: int, scene_name: str, index: int) -> Sample:
        """`_sample`, with any malformed value (missing key, wrong type) turned into an error naming the entry."""
        try:
            return self._sample(self.data_list[i], scene_name, index)
        except KeyError as exc:
            raise CorruptFileError(self.path, f"data_list[{i}]: missing key {exc}") from None
        except (TypeError, ValueError, AttributeError, IndexError, OverflowError) as exc:
            if isinstance(exc, InvalidValueError):
                raise CorruptFileError(self.path, f"data_list[{i}]: {exc}") from None
            raise CorruptFileError(self.path, f"data_list[{i}]: malformed value ({type(exc).__name__}: "
                                              f"{' '.join(str(exc).split())[:200]})") from None

    # -- one info -> Sample ---------------------------------------------------------------------
    def _matrix(self, info_token: str, key: str, value, to_frame: str, from_frame: str) -> RigidTransform:
        try:
            return RigidTransform(np.asarray(value, float), to_frame, from_frame)
        except (InvalidValueError, ValueError) as exc:
            raise CorruptFileError(self.path, f"sample {info_token}: {key}: {exc}") from None

    def _data_file(self, name: str, channel: str, keyframe: bool = True) -> Path:
        name = Path(name)
        for candidate in (
            self.path.parent / name,
            self.path.parent / name.name,
            self.path.parent / ("samples" if keyframe else "sweeps") / channel / name.name,
        ):
            if candidate.exists():
                return candidate
        return self.path.parent / name.name  # reading it raises MissingFileError naming this path

    def _sample(self, info: dict, scene_name: str, index: int) -> Sample:
        token = str(info.get("token", index))
        timestamp = _micros(info["timestamp"])
        T_global_ego = self._matrix(token, "ego2global", info["ego2global"], "global", "ego")
        lp = info["lidar_points"]
        T_ego_lidar = self._matrix(token, "lidar2ego", lp["lidar2ego"], "ego", "lidar")
        lidar = LidarSweep(self._data_file(lp["lidar_path"], "LIDAR_TOP"), timestamp, T_global_ego, T_ego_lidar)

        sweeps = []
        for sw in (info.get("lidar_sweeps") or [])[: self.max_sweeps - 1]:
            swp = sw["lidar_points"]
            sweeps.append(LidarSweep(
                self._data_file(swp["lidar_path"], "LIDAR_TOP", keyframe=False), _micros(sw["timestamp"]),
                self._matrix(token, "sweep ego2global", sw["ego2global"], "global", "ego"),
                self._matrix(token, "sweep lidar2ego", swp.get("lidar2ego", lp["lidar2ego"]), "ego", "lidar"),
            ))

        cameras = {}
        for channel, img in (info.get("images") or {}).items():
            if "img_path" not in img or img.get("img_path") is None:
                continue
            cam = f"cam:{channel}"
            T_cam_lidar = self._matrix(token, f"{channel} lidar2cam", img["lidar2cam"], cam, "lidar")
            T_ego_cam = T_ego_lidar @ T_cam_lidar.inverse()
            T_egocam_cam = self._matrix(token, f"{channel} cam2ego", img["cam2ego"], "ego_cam", cam)
            T_global_egocam = T_global_ego @ T_ego_cam @ T_egocam_cam.inverse()
            path = self._data_file(img["img_path"], channel)
            width, height = _image_size(path, img)
            camera = Camera(channel, np.asarray(img["cam2img"], float)[:3, :3], width, height, T_ego_cam)
            cameras[channel] = CameraImage(channel, path, _micros(img.get("timestamp", info["timestamp"])), camera,
                                           T_global_egocam, T_egocam_cam, str(img.get("sample_data_token", "")))

        annotations = []
        for j, inst in enumerate(info.get("instances") or []):
            try:
                box_lidar = Box3D.from_mmdet3d(np.asarray(inst["bbox_3d"], float), "lidar")
            except InvalidValueError as exc:
                raise CorruptFileError(self.path, f"sample {token}: instance {j}: {exc}") from None
            label = int(inst.get("bbox_label_3d", inst.get("bbox_label", -1)))
            velocity = inst.get("velocity")
            if velocity is not None and np.all(np.isfinite(np.asarray(velocity, float))):
                v = np.zeros(3)
                v[:2] = np.asarray(velocity, float)[:2]
                velocity = (T_ego_lidar.rotation @ v)[:2]
            else:
                velocity = None
            annotations.append(Annotation(
                token=f"{token}-{j}", box=box_lidar.transform(T_ego_lidar),
                category=self.class_names.get(label, "other"),
                num_lidar_pts=int(inst.get("num_lidar_pts", -1)), velocity=velocity,
                visibility=VISIBILITY_UNKNOWN,  # mmdet3d infos carry none; evaluate computes it from the LiDAR
            ))
        return Sample(token=token, scene_name=scene_name, index=index, timestamp=timestamp, T_global_ego=T_global_ego,
                      lidar=lidar, sweeps=tuple(sweeps), cameras=cameras, annotations=tuple(annotations),
                      has_annotations="instances" in info)


def _seconds(timestamp) -> float:
    """mmdet3d stores seconds (float); nuScenes stores microseconds (int)."""
    t = float(timestamp)
    return t / 1e6 if t > 1e11 else t


def _micros(timestamp) -> int:
    return int(round(_seconds(timestamp) * 1e6))


def _image_size(path: Path, img: dict) -> tuple[int, int]:
    if "width" in img and "height" in img:
        return int(img["width"]), int(img["height"])
    if path.is_file():
        from ovrecon.images import image_size

        return image_size(path, "camera image")
    return 1600, 900  # nuScenes' camera size, used only to describe a sample whose image is missing
