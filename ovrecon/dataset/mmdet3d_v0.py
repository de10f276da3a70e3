"""Reader of mmdet3d v0.x info pickles (``infos`` + ``metadata``), the layout BEVDet, BEVFormer and Fast-BEV use.

It shares the restricted unpickler, the path containment and the checks of `ovrecon.dataset.mmdet3d`;
`open_info_pickle` tells the two layouts apart by their content, never by the file name.

Convention:
    Poses are translation + wxyz quaternion pairs: ``lidar2ego_*`` and ``ego2global_*`` per
    keyframe, ``sensor2ego_*`` and ``ego2global_*`` (at the camera's or sweep's own timestamp)
    per camera and sweep; ``T_ego_cam = inv(T_global_ego) @ T_global_egocam @ T_egocam_cam``,
    which reproduces the info's own ``sensor2lidar_*`` (pinned by a test).
    ``gt_boxes`` are in the LiDAR frame with z at the centre. mmdet3d before 1.0 wrote them as
    ``[x, y, z, w, l, h, -yaw - pi/2]``; its 1.0 refactor (and converters built on it) as
    ``[x, y, z, l, w, h, yaw]``. The file says which: vehicles are longer than wide, so where
    the 4th value of the vehicle boxes is the smaller one, the file is of the old kind (checked
    on the scene-0103 fixture: it reproduces ``num_lidar_pts`` exactly for 91 % of boxes against
    76 % read the other way, and the heading then agrees with ``gt_velocity``: median cosine 1.00
    over 87 cars faster than 3 m/s, against -0.06).
    v0.x infos carry no scene records: keyframes are grouped by their log (the file-name prefix
    of their LiDAR file, ``n008-2018-08-01-15-16-36-0400``) and split where two lie more than
    2 s apart; scenes are named ``<log>-<k>``, k counting the scenes of that log from 0.
"""

from __future__ import annotations

import logging
from pathlib import Path, PurePosixPath

import numpy as np

from ovrecon.dataset import schema
from ovrecon.dataset.mmdet3d import InfoScenes, MMDet3DInfos, _ego_velocity, _image_size, _micros, load_info_pickle
from ovrecon.dataset.model import VISIBILITY_UNKNOWN, Annotation, CameraImage, LidarSweep, Sample
from ovrecon.errors import CorruptFileError, InvalidValueError
from ovrecon.geometry import Box3D, Camera

log = logging.getLogger(__name__)

_VEHICLES = ("car", "truck", "bus", "trailer", "construction_vehicle")


class MMDet3DInfosV0(InfoScenes):
    """Scenes of an mmdet3d v0.x info pickle; data files are looked up beside it (``samples/``, ``sweeps/``)."""

    layout = "mmdet3d v0.x"
    entries_key = "infos"

    def __init__(self, path: str | Path, max_sweeps: int = 10, content: dict | None = None):
        super().__init__(path, max_sweeps)
        content, metadata = self._content(content, "metadata")
        self.version = str(metadata.get("version", ""))
        self.entries = self._check_entries(content["infos"])
        self.legacy_boxes = self._legacy_boxes()
        self._groups = self._group_scenes()

    def _legacy_boxes(self) -> bool:
        """True where ``gt_boxes`` are ``[x, y, z, w, l, h, -yaw - pi/2]`` (mmdet3d < 1.0), told by vehicle shapes."""
        first, second = [], []
        for i, info in enumerate(self.entries):
            boxes, names = info.get("gt_boxes"), info.get("gt_names")
            if boxes is None or names is None or len(boxes) == 0:
                continue
            try:
                boxes = np.asarray(boxes, float).reshape(len(boxes), -1)
                vehicle = np.isin(np.asarray(names).astype(str), _VEHICLES)
            except (TypeError, ValueError):
                raise CorruptFileError(self.path, f"infos[{i}]: gt_boxes / gt_names: expected N x 7 numbers and N names")
            if boxes.shape[1] >= 7 and len(vehicle) == len(boxes):
                first += boxes[vehicle, 3].tolist()
                second += boxes[vehicle, 4].tolist()
        if not first:
            return True  # no vehicle to tell by: v0.x's own converter wrote the old order
        return float(np.median(first)) < float(np.median(second))

    def _scene_key(self, info: dict) -> str | None:
        name = PurePosixPath(str(info.get("lidar_path", "")).replace("\\", "/")).name
        return name.split("__", 1)[0] if "__" in name else None

    def _scene_names(self, keys: list[tuple]) -> list[str]:
        stem = self.path.stem
        return [f"{key}-{k}" if key else f"{stem}-{k:04d}" for key, k in keys]

    def _sample(self, info: dict, scene_name: str, index: int, record: str) -> Sample:
        token = str(info.get("token", index))
        timestamp = _micros(self.path, record, "timestamp", info["timestamp"])
        T_global_ego = self._pose(record, info, "ego2global", "global", "ego")
        T_ego_lidar = self._pose(record, info, "lidar2ego", "ego", "lidar", schema.MAX_MOUNT_OFFSET_M)
        lidar = LidarSweep(self._data_file(record, "lidar_path", info["lidar_path"], "LIDAR_TOP"),
                           timestamp, T_global_ego, T_ego_lidar)

        sweeps = []
        for k, sw in enumerate((info.get("sweeps") or [])[: self.max_sweeps - 1]):
            where = f"{record}.sweeps[{k}]"
            sweeps.append(LidarSweep(
                self._data_file(where, "data_path", sw["data_path"], "LIDAR_TOP", keyframe=False),
                _micros(self.path, where, "timestamp", sw["timestamp"]),
                self._pose(where, sw, "ego2global", "global", "ego"),
                self._pose(where, sw, "sensor2ego", "ego", "lidar", schema.MAX_MOUNT_OFFSET_M),
            ))

        cameras, keyframe_times = {}, {}
        for channel, cam_info in (info.get("cams") or {}).items():
            where = f"{record}.cams.{self._channel(record, channel)}"
            if cam_info.get("type", channel) != channel:
                raise schema.bad_record(self.path, where, "type", f"{cam_info.get('type')!r:.40} differs from its key")
            cam = f"cam:{channel}"
            T_egocam_cam = self._pose(where, cam_info, "sensor2ego", "ego_cam", cam, schema.MAX_MOUNT_OFFSET_M)
            T_global_egocam = self._pose(where, cam_info, "ego2global", "global", "ego_cam")
            T_ego_cam = T_global_ego.inverse() @ T_global_egocam @ T_egocam_cam
            path = self._data_file(where, "data_path", cam_info["data_path"], channel)
            width, height = _image_size(self.path, where, path, cam_info)
            K = schema.check_intrinsics(self.path, where, "cam_intrinsic", cam_info["cam_intrinsic"], width, height)
            stamp = _micros(self.path, where, "timestamp", cam_info.get("timestamp", info["timestamp"]))
            keyframe_times[channel] = (where, stamp)
            cameras[channel] = CameraImage(channel, path, stamp, Camera(channel, K, width, height, T_ego_cam),
                                           T_global_egocam, T_egocam_cam, str(cam_info.get("sample_data_token", "")))
        schema.check_keyframe_timestamps(self.path, record, timestamp, keyframe_times)
        return Sample(token=token, scene_name=scene_name, index=index, timestamp=timestamp, T_global_ego=T_global_ego,
                      lidar=lidar, sweeps=tuple(sweeps), cameras=cameras,
                      annotations=self._annotations(info, record, token, T_ego_lidar),
                      has_annotations="gt_boxes" in info)

    def _annotations(self, info: dict, record: str, token: str, T_ego_lidar) -> tuple[Annotation, ...]:
        if "gt_boxes" not in info:
            return ()
        boxes = np.asarray(info["gt_boxes"], float)
        n = len(boxes)
        boxes = boxes.reshape(n, -1) if n else np.zeros((0, 7))
        names = np.asarray(info.get("gt_names", []))
        if boxes.shape[1] < 7 or len(names) != n:
            raise schema.bad_record(self.path, record, "gt_boxes", f"expected N x 7 boxes and N gt_names, got "
                                                                   f"{boxes.shape} and {len(names)} names")
        points = np.asarray(info.get("num_lidar_pts", np.full(n, -1)))
        velocity = np.asarray(info.get("gt_velocity", np.full((n, 2), np.nan)), float).reshape(n, -1)
        if len(points) != n or velocity.shape[1] < 2:
            raise schema.bad_record(self.path, record, "num_lidar_pts", f"expected {n} counts and {n} x 2 velocities")
        out = []
        for j, (box, name) in enumerate(zip(boxes, names)):
            schema.check_box(self.path, f"{record}.gt_boxes[{j}]", box[:3], box[3:6], center_field="xyz",
                             size_field="size")
            x, y, z, a, b, h, yaw = box[:7]
            lwh_yaw = [x, y, z, b, a, h, -yaw - np.pi / 2] if self.legacy_boxes else [x, y, z, a, b, h, yaw]
            try:
                box_lidar = Box3D.from_mmdet3d(np.asarray(lwh_yaw, float), "lidar")
            except InvalidValueError as exc:
                raise CorruptFileError(self.path, f"{record}.gt_boxes[{j}]: {exc}") from None
            out.append(Annotation(
                token=f"{token}-{j}", box=box_lidar.transform(T_ego_lidar), category=str(name),
                num_lidar_pts=int(points[j]), velocity=_ego_velocity(velocity[j], T_ego_lidar),
                visibility=VISIBILITY_UNKNOWN,  # v0.x infos carry none; evaluate computes it from the LiDAR
            ))
        return tuple(out)


def open_info_pickle(path: str | Path, max_sweeps: int = 10) -> InfoScenes:
    """Return the reader of an mmdet3d info pickle, v1.x (``data_list``) or v0.x (``infos``), told by its content."""
    path = Path(path)
    content = load_info_pickle(path)
    if isinstance(content, dict) and "data_list" in content:
        return MMDet3DInfos(path, max_sweeps, content)
    if isinstance(content, dict) and "infos" in content:
        return MMDet3DInfosV0(path, max_sweeps, content)
    kind = f"a dict with keys {sorted(map(str, content))[:6]}" if isinstance(content, dict) else type(content).__name__
    raise CorruptFileError(path, f"not an mmdet3d info file: expected 'data_list' (v1.x) or 'infos' (v0.x), got {kind}")
