"""Reader of nuScenes-format tables (v1.0-mini, v1.0-trainval, v1.0-test) through the sqlite index."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from ovrecon.dataset import schema
from ovrecon.dataset.index import TableIndex
from ovrecon.dataset.model import (
    Annotation, CameraImage, LidarSweep, Sample, Scene, SceneSummary,
)
from ovrecon.errors import CorruptFileError, InvalidValueError, SceneNotFoundError
from ovrecon.geometry import Box3D, Camera, RigidTransform

LIDAR_CHANNEL = "LIDAR_TOP"
_REQUIRED = object()


def _short(value, limit: int = 60) -> str:
    try:
        text = repr(value)
    except RecursionError:
        return f"<{type(value).__name__} nested too deeply to show>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _record(row) -> str:
    token = row.get("token") if isinstance(row, dict) else None
    return f"row {_short(token, 80) if not isinstance(token, str) else token}" if token is not None else ""


def _bad(version_dir: Path, table: str, row, message: str) -> CorruptFileError:
    token = row.get("token") if isinstance(row, dict) else None
    return CorruptFileError(version_dir / f"{table}.json", f"row {token}: {message}" if token else message)


class NuScenesTables:
    """One version folder of a nuScenes root, e.g. ``ROOT/v1.0-mini``."""

    def __init__(self, dataroot: Path, version: str, max_sweeps: int = 10):
        self.dataroot = Path(dataroot)
        self.version = version
        self.version_dir = self.dataroot / version
        self.max_sweeps = max_sweeps
        self.index = TableIndex(self.version_dir)
        self._scenes_checked = False

    # -- typed field access: every malformed value names its table, row and field ---------------
    def _field(self, table: str, row, key: str, kind, default=_REQUIRED):
        """Return ``row[key]`` checked to be of `kind` (int, float, str, bool, list, dict); `default` when absent."""
        if not isinstance(row, dict):
            raise _bad(self.version_dir, table, row, f"expected a JSON object, got {type(row).__name__}")
        if key not in row or (row[key] is None and default is not _REQUIRED):
            if default is _REQUIRED:
                raise _bad(self.version_dir, table, row, f"missing field '{key}'")
            return default
        value = row[key]
        if kind is int and isinstance(value, float) and value.is_integer() and abs(value) < 2**63:
            value = int(value)
        if kind is int:
            ok = isinstance(value, int) and not isinstance(value, bool) and abs(value) < 2**63
        else:
            kinds = kind if isinstance(kind, tuple) else (kind,)
            ok = isinstance(value, kinds) and not (isinstance(value, bool) and bool not in kinds)
        if not ok:
            names = "/".join(k.__name__ for k in kind) if isinstance(kind, tuple) else kind.__name__
            raise _bad(self.version_dir, table, row, f"field '{key}': expected {names}, got {_short(value)}")
        return value

    def _lookup(self, mapping: dict, token, table: str, row, key: str):
        """Return ``mapping[token]``, or an error naming the row whose `key` holds the dangling token."""
        try:
            return mapping[token]
        except (KeyError, TypeError):
            target = key.removesuffix("_token").removesuffix("_tokens")
            raise _bad(self.version_dir, table, row, f"field '{key}': token {_short(token)} not found in {target}.json") from None

    def _timestamp(self, table: str, row) -> int:
        """Return ``row['timestamp']`` as int microseconds between 2000 and 2100 (`schema.check_timestamp_us`)."""
        if not isinstance(row, dict) or "timestamp" not in row:
            self._field(table, row, "timestamp", int)  # raises: not an object, or the field is missing
        return schema.check_timestamp_us(self.version_dir / f"{table}.json", _record(row), "timestamp", row["timestamp"])

    # -- small tables, loaded whole -------------------------------------------------------------
    def _small_table(self, table: str, value_key: str | None) -> dict:
        out = {}
        for r in self.index.all(table):
            token = self._field(table, r, "token", str)
            out[token] = r if value_key is None else self._field(table, r, value_key, str)
        return out

    @functools.cached_property
    def _sensor_channel(self) -> dict[str, str]:
        channels = self._small_table("sensor", "channel")
        schema.check_unique_channels(self.version_dir / "sensor.json", "",
                                     ((f"row {token}", channel) for token, channel in channels.items()))
        return channels

    @functools.cached_property
    def _category_name(self) -> dict[str, str]:
        return self._small_table("category", "name")

    @functools.cached_property
    def _attribute_name(self) -> dict[str, str]:
        return self._small_table("attribute", "name")

    @functools.cached_property
    def _calibration(self) -> dict[str, dict]:
        return self._small_table("calibrated_sensor", None)

    @functools.cached_property
    def has_annotations(self) -> bool:
        return not self.version.endswith("test") and self.index.count("sample_annotation") > 0

    # -- scenes ---------------------------------------------------------------------------------
    def scenes(self) -> list[SceneSummary]:
        out = []
        for row in self.index.all("scene"):
            first = self.index.get("sample", self._field("scene", row, "first_sample_token", str))
            last = self.index.get("sample", self._field("scene", row, "last_sample_token", str))
            duration = (self._timestamp("sample", last) - self._timestamp("sample", first)) / 1e6
            out.append(SceneSummary(self._field("scene", row, "name", str), self._field("scene", row, "token", str),
                                    self._field("scene", row, "nbr_samples", int), duration,
                                    self._field("scene", row, "description", str, "")))
        self._check_sample_scenes()
        return sorted(out, key=lambda s: s.name)

    def _check_sample_scenes(self) -> None:
        """Refuse samples whose scene_token names no scene: they would silently vanish from every scene."""
        if self._scenes_checked:
            return
        orphan = self.index.con.execute(
            "SELECT token, scene_token FROM sample WHERE scene_token IS NULL OR scene_token NOT IN "
            "(SELECT token FROM scene) LIMIT 1").fetchone()
        if orphan is not None:
            raise CorruptFileError(self.version_dir / "sample.json", f"row {orphan[0]}: field 'scene_token': token "
                                   f"{_short(orphan[1])} not found in scene.json (the sample belongs to no scene)")
        self._scenes_checked = True

    def has_scene(self, name: str) -> bool:
        return bool(self.index.where("scene", "name", name))

    def scene(self, name: str) -> Scene:
        rows = self.index.where("scene", "name", name)
        if not rows:
            raise SceneNotFoundError(f"{self.version_dir}: no scene named '{name}'")
        if len(rows) > 1:
            raise _bad(self.version_dir, "scene", rows[1], f"field 'name': {name!r} names {len(rows)} scenes")
        row = rows[0]
        token = self._field("scene", row, "token", str)
        self._check_sample_scenes()
        samples = self.index.where("sample", "scene_token", token)
        samples = sorted(samples, key=lambda r: self._timestamp("sample", r))
        self._check_sample_order(samples)
        if len(samples) != self._field("scene", row, "nbr_samples", int, len(samples)):
            raise _bad(self.version_dir, "scene", row, f"field 'nbr_samples': {row['nbr_samples']} but "
                                                       f"sample.json holds {len(samples)} samples of this scene")
        return Scene(
            name, token,
            tuple(self._sample(s, name, i) for i, s in enumerate(samples)),
            self._field("scene", row, "description", str, ""),
        )

    def _check_sample_order(self, samples: list[dict]) -> None:
        """Refuse two keyframes of one scene at one timestamp (their order, and each one's sweeps, would be arbitrary)."""
        path = self.version_dir / "sample.json"
        for before, row in zip(samples, samples[1:]):
            if row["timestamp"] == before["timestamp"]:
                raise schema.bad_record(path, _record(row), "timestamp", f"{row['timestamp']} is also the timestamp of "
                                                                         f"sample {_short(before.get('token'))}")

    # -- rows -> model --------------------------------------------------------------------------
    def _pose(self, ego_pose_token: str, to_frame: str = "global", from_frame: str = "ego") -> RigidTransform:
        row = self.index.get("ego_pose", ego_pose_token)
        return self._transform("ego_pose", row, to_frame, from_frame)

    def _transform(self, table: str, row: dict, to_frame: str, from_frame: str) -> RigidTransform:
        """Return the pose of an ego_pose or calibrated_sensor row, checked by `schema.check_pose`."""
        for key in ("rotation", "translation"):
            self._field(table, row, key, list)
        limit = schema.MAX_MOUNT_OFFSET_M if table == "calibrated_sensor" else schema.MAX_TRANSLATION_M
        M = schema.check_pose(self.version_dir / f"{table}.json", _record(row), row["rotation"], row["translation"],
                              max_translation=limit)
        try:
            return RigidTransform(M, to_frame, from_frame)
        except (InvalidValueError, ValueError) as exc:
            raise CorruptFileError(self.version_dir / f"{table}.json", f"{_record(row)}: {exc}") from None

    def _sensor_file(self, row: dict) -> Path:
        """Return the data file of a sample_data row; its filename must stay inside the dataroot."""
        name = self._field("sample_data", row, "filename", str)
        parts = Path(name).parts
        if not name or Path(name).is_absolute() or ".." in parts:
            raise _bad(self.version_dir, "sample_data", row, f"field 'filename': {_short(name)} leaves the dataroot")
        return self.dataroot / name

    def _calib_of(self, sd: dict) -> dict:
        token = self._field("sample_data", sd, "calibrated_sensor_token", str)
        return self._lookup(self._calibration, token, "sample_data", sd, "calibrated_sensor_token")

    def _channel(self, sd: dict) -> str:
        calib = self._calib_of(sd)
        sensor = self._field("calibrated_sensor", calib, "sensor_token", str)
        return self._lookup(self._sensor_channel, sensor, "calibrated_sensor", calib, "sensor_token")

    def _sweep(self, sd: dict) -> LidarSweep:
        calib = self._calib_of(sd)
        return LidarSweep(
            self._sensor_file(sd), self._timestamp("sample_data", sd),
            self._pose(self._field("sample_data", sd, "ego_pose_token", str)),
            self._transform("calibrated_sensor", calib, "ego", "lidar"),
        )

    def _sample(self, row: dict, scene_name: str, index: int) -> Sample:
        token = self._field("sample", row, "token", str)
        sample_json, sd_json = self.version_dir / "sample.json", self.version_dir / "sample_data.json"
        timestamp = self._timestamp("sample", row)
        found = []
        for sd in self.index.where("sample_data", "sample_token", token):
            if self._field("sample_data", sd, "is_key_frame", bool):
                found.append((self._channel(sd), sd))
        schema.check_unique_channels(sd_json, f"sample {token}", ((_record(sd), channel) for channel, sd in found))
        keyframes = dict(found)
        if LIDAR_CHANNEL not in keyframes:
            raise CorruptFileError(sd_json, f"sample {token} has no {LIDAR_CHANNEL} keyframe")
        # The sensors ovrecon reads (LiDAR, cameras) must belong to this keyframe; radars are not read.
        schema.check_keyframe_timestamps(sample_json, _record(row), timestamp, {
            channel: (f"sample_data.json {_record(sd)}", self._timestamp("sample_data", sd)) for channel, sd in found
            if channel == LIDAR_CHANNEL or not channel.startswith("RADAR")})
        lidar_sd = keyframes[LIDAR_CHANNEL]
        lidar = self._sweep(lidar_sd)
        T_global_ego = lidar.T_global_ego
        T_ego_global = T_global_ego.inverse()

        sweeps, prev, seen = [], self._field("sample_data", lidar_sd, "prev", str, ""), {lidar_sd["token"]}
        while prev and len(sweeps) < self.max_sweeps - 1:
            if prev in seen:
                raise CorruptFileError(self.version_dir / "sample_data.json",
                                       f"row {prev}: field 'prev': the sweep chain of sample {token} loops back to it")
            seen.add(prev)
            sd = self.index.get("sample_data", prev)
            sweep = self._sweep(sd)
            later = sweeps[-1].timestamp if sweeps else lidar.timestamp
            if sweep.timestamp >= later:
                raise schema.bad_record(sd_json, _record(sd), "timestamp", f"{sweep.timestamp} is not before the "
                                                                           f"{later} of the sweep after it in the prev "
                                                                           f"chain of sample {token}")
            sweeps.append(sweep)
            prev = self._field("sample_data", sd, "prev", str, "")

        cameras = {}
        for channel, sd in keyframes.items():
            calib = self._calib_of(sd)
            intrinsic = self._field("calibrated_sensor", calib, "camera_intrinsic", list, [])
            if not intrinsic:
                continue
            T_global_egocam = self._pose(self._field("sample_data", sd, "ego_pose_token", str), "global", "ego_cam")
            T_egocam_cam = self._transform("calibrated_sensor", calib, "ego_cam", f"cam:{channel}")
            T_ego_cam = T_ego_global @ T_global_egocam @ T_egocam_cam
            width, height = schema.check_image_size(sd_json, _record(sd), self._field("sample_data", sd, "width", int),
                                                    self._field("sample_data", sd, "height", int))
            K = schema.check_intrinsics(self.version_dir / "calibrated_sensor.json", _record(calib), "camera_intrinsic",
                                        intrinsic, width, height)
            try:
                camera = Camera(channel, K, width, height, T_ego_cam)
            except (InvalidValueError, TypeError, ValueError) as exc:
                raise _bad(self.version_dir, "calibrated_sensor", calib, f"field 'camera_intrinsic': {exc}") from None
            cameras[channel] = CameraImage(channel, self._sensor_file(sd), self._timestamp("sample_data", sd),
                                           camera, T_global_egocam, T_egocam_cam, sd["token"])

        annotations = []
        for ann in self.index.where("sample_annotation", "sample_token", token):
            try:
                center, wlh = schema.check_box(self.version_dir / "sample_annotation.json", _record(ann),
                                               ann["translation"], ann["size"])
                box_global = Box3D(center, wlh, np.asarray(ann["rotation"], float), "global")
            except KeyError as exc:
                raise _bad(self.version_dir, "sample_annotation", ann, f"missing field {exc}") from None
            except (InvalidValueError, TypeError, ValueError) as exc:
                raise _bad(self.version_dir, "sample_annotation", ann, f"box: {exc}") from None
            instance = self.index.get("instance", self._field("sample_annotation", ann, "instance_token", str))
            category_token = self._field("instance", instance, "category_token", str)
            visibility = self._field("sample_annotation", ann, "visibility_token", (str, int), "4") or "4"
            if str(visibility) not in {"1", "2", "3", "4"}:
                raise _bad(self.version_dir, "sample_annotation", ann,
                           f"field 'visibility_token': expected 1..4, got {_short(visibility)}")
            attributes = self._field("sample_annotation", ann, "attribute_tokens", list, [])
            annotations.append(Annotation(
                token=ann["token"],
                box=box_global.transform(T_ego_global),
                category=self._lookup(self._category_name, category_token, "instance", instance, "category_token"),
                instance_token=ann["instance_token"],
                attributes=tuple(self._lookup(self._attribute_name, a, "sample_annotation", ann, "attribute_tokens")
                                 for a in attributes),
                visibility=int(visibility),
                num_lidar_pts=self._field("sample_annotation", ann, "num_lidar_pts", int, -1),
            ))
        return Sample(
            token=token, scene_name=scene_name, index=index, timestamp=timestamp,
            T_global_ego=T_global_ego, lidar=lidar, sweeps=tuple(sweeps), cameras=cameras,
            annotations=tuple(annotations), has_annotations=self.has_annotations,
        )
