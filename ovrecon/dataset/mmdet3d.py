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

import re
from pathlib import Path, PurePosixPath

import numpy as np

from ovrecon.dataset.model import VISIBILITY_UNKNOWN, Annotation, CameraImage, LidarSweep, Sample, Scene, SceneSummary
from ovrecon.dataset import schema
from ovrecon.dataset.unpickle import load_data_pickle
from ovrecon.errors import CorruptFileError, InvalidValueError, SceneNotFoundError
from ovrecon.geometry import Box3D, Camera, RigidTransform

SCENE_GAP_S = 2.0  # keyframes are 0.5 s apart; a larger gap starts a new scene when no scene token is given


def load_info_pickle(path: str | Path) -> dict:
    """Return the content of an mmdet3d info pickle, refusing anything but plain data (`load_data_pickle`)."""
    return load_data_pickle(path)


_CHANNEL = re.compile(r"^[A-Z][A-Z0-9_]{0,31}$")


class InfoScenes:
    """What both info layouts share: scenes grouped from keyframes, contained data paths, checked matrices.

    Subclasses set ``self.entries`` (one dict per keyframe) and implement `_sample` and `_scene_key`.
    """

    layout = ""
    entries_key = ""

    def __init__(self, path: str | Path, max_sweeps: int = 10):
        self.path = Path(path)
        self.max_sweeps = max_sweeps
        self.entries: list[dict] = []

    def _content(self, content: dict | None, header: str) -> tuple[dict, dict]:
        """Return the pickle's top-level dict (read here unless given) and its `header` dict (metainfo, metadata)."""
        content = load_info_pickle(self.path) if content is None else content
        if not isinstance(content, dict) or self.entries_key not in content:
            raise CorruptFileError(self.path, f"not an {self.layout} info file (no '{self.entries_key}')")
        meta = content.get(header, {})
        if not isinstance(meta, dict):
            raise CorruptFileError(self.path, f"{header}: expected a dict, got {type(meta).__name__}")
        return content, meta

    def _check_entries(self, entries) -> list[dict]:
        key = self.entries_key
        if not isinstance(entries, list):
            raise CorruptFileError(self.path, f"{key}: expected a list, got {type(entries).__name__}")
        for i, info in enumerate(entries):
            if not isinstance(info, dict):
                raise CorruptFileError(self.path, f"{key}[{i}]: expected a dict, got {type(info).__name__}")
            if "timestamp" not in info:
                raise CorruptFileError(self.path, f"{key}[{i}]: missing 'timestamp'")
            try:
                _seconds(info["timestamp"])
            except (TypeError, ValueError, OverflowError):
                raise CorruptFileError(self.path, f"{key}[{i}]: timestamp: expected a number, "
                                                  f"got {info['timestamp']!r:.40}") from None
        return entries

    def _scene_key(self, info: dict) -> str | None:
        """A key that keyframes of one scene share (a scene token, a log), or None to split by time alone."""
        return None

    def _scene_names(self, keys: list[str]) -> list[str]:
        stem = self.path.stem
        return [stem] if len(keys) == 1 else [f"{stem}-{k:04d}" for k in range(len(keys))]

    def _group_scenes(self) -> dict[str, list[int]]:
        """Keyframes of one key, split where they lie more than `SCENE_GAP_S` apart (keyframes are 0.5 s apart)."""
        entries = self.entries
        order = sorted(range(len(entries)), key=lambda i: _seconds(entries[i]["timestamp"]))
        groups: dict[tuple, list[int]] = {}
        open_group: dict = {}  # key -> (key, k): its scene being filled
        last: dict = {}
        for i in order:
            key, t = self._scene_key(entries[i]), _seconds(entries[i]["timestamp"])
            if key not in open_group or t - last[key] > SCENE_GAP_S:
                open_group[key] = (key, open_group[key][1] + 1 if key in open_group else 0)
                groups[open_group[key]] = []
            groups[open_group[key]].append(i)
            last[key] = t
        keys = sorted(groups, key=lambda g: _seconds(entries[groups[g][0]]["timestamp"]))
        return dict(zip(self._scene_names(keys), (groups[k] for k in keys)))

    def scenes(self) -> list[SceneSummary]:
        out = []
        for name, idx in self._groups.items():
            times = [_seconds(self.entries[i]["timestamp"]) for i in idx]
            out.append(SceneSummary(name, name, len(idx), max(times) - min(times)))
        return out

    def complete_keyframes(self, name: str) -> int | None:
        """How many keyframes of scene `name` have every sensor file they name (LiDAR, sweeps, cameras).

        Opens the scene (and stats its files), so only `ovrecon info` asks; None where a record of
        the scene is malformed (opening the scene says which).
        """
        from ovrecon.dataset.model import missing_sensor_files

        try:
            return sum(not missing_sensor_files(s) for s in self.scene(name).samples)
        except CorruptFileError:
            return None

    def has_scene(self, name: str) -> bool:
        return name in self._groups

    def scene(self, name: str) -> Scene:
        if name not in self._groups:
            raise SceneNotFoundError(f"{self.path}: no scene named '{name}'")
        return Scene(name, name, tuple(self._checked_sample(i, name, k) for k, i in enumerate(self._groups[name])))

    def _checked_sample(self, i: int, scene_name: str, index: int) -> Sample:
        """`_sample`, with any malformed value (missing key, wrong type) turned into an error naming the entry."""
        record = f"{self.entries_key}[{i}]"
        try:
            return self._sample(self.entries[i], scene_name, index, record)
        except CorruptFileError:
            raise
        except KeyError as exc:
            raise CorruptFileError(self.path, f"{record}: missing key {exc}") from None
        except (TypeError, ValueError, AttributeError, IndexError, OverflowError, RecursionError) as exc:
            if isinstance(exc, InvalidValueError):
                raise CorruptFileError(self.path, f"{record}: {exc}") from None
            raise CorruptFileError(self.path, f"{record}: malformed value ({type(exc).__name__}: "
                                              f"{' '.join(str(exc).split())[:200]})") from None

    def _sample(self, info: dict, scene_name: str, index: int, record: str) -> Sample:
        raise NotImplementedError

    def _matrix(self, record: str, key: str, value, to_frame: str, from_frame: str,
                max_translation: float = schema.MAX_TRANSLATION_M) -> RigidTransform:
        return RigidTransform(schema.check_transform(self.path, record, key, value, max_translation), to_frame, from_frame)

    def _pose(self, record: str, info: dict, prefix: str, to_frame: str, from_frame: str,
              max_translation: float = schema.MAX_TRANSLATION_M) -> RigidTransform:
        """The transform of ``<prefix>_rotation`` (wxyz) and ``<prefix>_translation``, checked."""
        matrix = schema.check_pose(self.path, record, info[f"{prefix}_rotation"], info[f"{prefix}_translation"],
                                   rotation_field=f"{prefix}_rotation", translation_field=f"{prefix}_translation",
                                   max_translation=max_translation)
        return RigidTransform(matrix, to_frame, from_frame)

    def _channel(self, record: str, channel) -> str:
        if not isinstance(channel, str) or not _CHANNEL.match(channel):
            raise schema.bad_record(self.path, record, "channel", f"{channel!r:.40} is not a sensor channel name")
        return channel

    def _data_file(self, record: str, field: str, name, channel: str, keyframe: bool = True) -> Path:
        """Return where a data file an info names lies, never outside the pickle's folder.

        A relative path is tried as written (``samples/LIDAR_TOP/x.pcd.bin``); every path, relative,
        absolute or with ``..``, is then looked up by its file name in ``samples|sweeps/<channel>/``
        and beside the pickle. An absolute path or one with ``..`` is never opened as written.
        """
        if not isinstance(name, str) or not name or "\0" in name or len(name) > 4096:
            raise schema.bad_record(self.path, record, field, f"expected a file path, got {name!r:.60}")
        rel = PurePosixPath(name.replace("\\", "/"))
        base = rel.name
        if base in ("", ".", ".."):
            raise schema.bad_record(self.path, record, field, f"{name!r:.60} names no file")
        root = self.path.parent
        candidates = []
        if not rel.is_absolute() and ".." not in rel.parts:
            candidates.append(root / rel)
        candidates += [root / ("samples" if keyframe else "sweeps") / channel / base, root / base]
        for candidate in candidates:
            if candidate.exists():
                return candidate
        return candidates[-2]  # reading it raises MissingFileError naming this path


class MMDet3DInfos(InfoScenes):
    """Scenes of an mmdet3d v1.x info pickle (``metainfo`` + ``data_list``); data files are looked up beside it."""

    layout = "mmdet3d v1.x"
    entries_key = "data_list"

    def __init__(self, path: str | Path, max_sweeps: int = 10, content: dict | None = None):
        super().__init__(path, max_sweeps)
        content, self.metainfo = self._content(content, "metainfo")
        categories = self.metainfo.get("categories", {})
        try:
            self.class_names = {int(v): str(k) for k, v in dict(categories).items()}
        except (TypeError, ValueError) as exc:
            raise CorruptFileError(self.path, f"metainfo.categories: expected {{name: integer label}} ({exc})") from None
        self.entries = self.data_list = self._check_entries(content["data_list"])
        self._scene_tokens = all("scene_token" in info for info in self.entries)
        self._groups = self._group_scenes()

    def _scene_key(self, info: dict) -> str | None:
        return str(info["scene_token"]) if self._scene_tokens else None

    def _sample(self, info: dict, scene_name: str, index: int, record: str) -> Sample:
        token = str(info.get("token", index))
        timestamp = _micros(self.path, record, "timestamp", info["timestamp"])
        T_global_ego = self._matrix(record, "ego2global", info["ego2global"], "global", "ego")
        lp = info["lidar_points"]
        T_ego_lidar = self._matrix(record, "lidar_points.lidar2ego", lp["lidar2ego"], "ego", "lidar",
                                   schema.MAX_MOUNT_OFFSET_M)
        lidar = LidarSweep(self._data_file(record, "lidar_points.lidar_path", lp["lidar_path"], "LIDAR_TOP"),
                           timestamp, T_global_ego, T_ego_lidar)

        sweeps = []
        for k, sw in enumerate((info.get("lidar_sweeps") or [])[: self.max_sweeps - 1]):
            where = f"{record}.lidar_sweeps[{k}]"
            swp = sw["lidar_points"]
            sweeps.append(LidarSweep(
                self._data_file(where, "lidar_path", swp["lidar_path"], "LIDAR_TOP", keyframe=False),
                _micros(self.path, where, "timestamp", sw["timestamp"]),
                self._matrix(where, "ego2global", sw["ego2global"], "global", "ego"),
                self._matrix(where, "lidar2ego", swp.get("lidar2ego", lp["lidar2ego"]), "ego", "lidar",
                             schema.MAX_MOUNT_OFFSET_M),
            ))

        cameras = {}
        keyframe_times = {}
        for channel, img in (info.get("images") or {}).items():
            where = f"{record}.images.{self._channel(record, channel)}"
            if "img_path" not in img or img.get("img_path") is None:
                continue
            cam = f"cam:{channel}"
            T_cam_lidar = self._matrix(where, "lidar2cam", img["lidar2cam"], cam, "lidar")
            T_ego_cam = T_ego_lidar @ T_cam_lidar.inverse()
            T_egocam_cam = self._matrix(where, "cam2ego", img["cam2ego"], "ego_cam", cam, schema.MAX_MOUNT_OFFSET_M)
            T_global_egocam = T_global_ego @ T_ego_cam @ T_egocam_cam.inverse()
            path = self._data_file(where, "img_path", img["img_path"], channel)
            width, height = _image_size(self.path, where, path, img)
            K = schema.check_intrinsics(self.path, where, "cam2img", np.asarray(img["cam2img"], float)[:3, :3],
                                        width, height)
            stamp = _micros(self.path, where, "timestamp", img.get("timestamp", info["timestamp"]))
            keyframe_times[channel] = (where, stamp)
            cameras[channel] = CameraImage(channel, path, stamp, Camera(channel, K, width, height, T_ego_cam),
                                           T_global_egocam, T_egocam_cam, str(img.get("sample_data_token", "")))
        schema.check_keyframe_timestamps(self.path, record, timestamp, keyframe_times)

        annotations = []
        for j, inst in enumerate(info.get("instances") or []):
            box = np.asarray(inst["bbox_3d"], float)
            if box.shape in ((7,), (9,)):
                schema.check_box(self.path, f"{record}.instances[{j}]", box[:3], box[3:6], center_field="bbox_3d",
                                 size_field="bbox_3d")
            try:
                box_lidar = Box3D.from_mmdet3d(box, "lidar")
            except InvalidValueError as exc:
                raise CorruptFileError(self.path, f"{record}.instances[{j}]: {exc}") from None
            label = int(inst.get("bbox_label_3d", inst.get("bbox_label", -1)))
            annotations.append(Annotation(
                token=f"{token}-{j}", box=box_lidar.transform(T_ego_lidar),
                category=self.class_names.get(label, "other"),
                num_lidar_pts=int(inst.get("num_lidar_pts", -1)),
                velocity=_ego_velocity(inst.get("velocity"), T_ego_lidar),
                visibility=VISIBILITY_UNKNOWN,  # mmdet3d infos carry none; evaluate computes it from the LiDAR
            ))
        return Sample(token=token, scene_name=scene_name, index=index, timestamp=timestamp, T_global_ego=T_global_ego,
                      lidar=lidar, sweeps=tuple(sweeps), cameras=cameras, annotations=tuple(annotations),
                      has_annotations="instances" in info)


def _ego_velocity(velocity, T_ego_lidar: RigidTransform) -> np.ndarray | None:
    """A LiDAR-frame xy velocity in the ego frame, or None where absent or NaN (boxes without a track)."""
    if velocity is None:
        return None
    v = np.zeros(3)
    v[:2] = np.asarray(velocity, float)[:2]
    if not np.all(np.isfinite(v)):
        return None
    return (T_ego_lidar.rotation @ v)[:2]


def _seconds(timestamp) -> float:
    """mmdet3d v1.x stores seconds (float); nuScenes and v0.x infos store microseconds (int)."""
    t = float(timestamp)
    return t / 1e6 if t > 1e11 else t


def _micros(path: Path, record: str, field: str, timestamp) -> int:
    """A timestamp in seconds or microseconds as checked int microseconds (`schema.check_timestamp_us`)."""
    try:
        micros = int(round(_seconds(timestamp) * 1e6))
    except (TypeError, ValueError, OverflowError):
        raise schema.bad_record(path, record, field, f"expected a number, got {timestamp!r:.40}") from None
    return schema.check_timestamp_us(path, record, field, micros)


def _image_size(pickle_path: Path, record: str, path: Path, img: dict) -> tuple[int, int]:
    """The declared size (checked against the file's header where the file exists), else the header's size."""
    if "width" in img and "height" in img:
        width, height = schema.check_image_size(pickle_path, record, img["width"], img["height"])
        if path.is_file():
            schema.check_image_file(path, width, height, record)
        return width, height
    if path.is_file():
        from ovrecon.images import image_size

        return image_size(path, "camera image")
    return 1600, 900  # nuScenes' camera size, used only to describe a sample whose image is missing
