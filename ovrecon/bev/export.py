"""Writers (and readers where a format has one) of BEV labels for other BEV trainers.

Convention:
    - **ovrecon NPZ** (``bev/<sample>.npz``): ``labels`` (C, H, W) uint8 {0, 1}, ``instance``
      (H, W) int32, ``visibility`` (H, W) uint8, ``classes`` (C,) unicode, ``grid`` a JSON string
      ``{"extent": [-50, 50], "resolution": 0.5, "axes": ...}`` (see `BEVGrid`).
    - **CVT** (cross_view_transformers, Zhou & Kraehenbuehl 2022, ``SaveDataTransform``): per
      scene folder, ``bev_<token>.png`` holds the 12 CVT channels bit-packed (bit k = channel k,
      ``decode(img, 12)`` in CVT's ``data/common.py``) in a 16-bit PNG; channel order
      ``lane, road_segment, road_divider, lane_divider, car, truck, bus, trailer, construction,
      pedestrian, motorcycle, bicycle``: the four map channels stay 0 (ovrecon draws no map);
      ``visibility_<token>.png`` is uint8, the visibility token of the vehicle box drawn last at
      a cell, 255 elsewhere (pedestrians included: CVT's ``get_dynamic_objects`` covers
      ``vehicle.*`` only); ``aux_<token>.npz`` key ``aux`` float32 [H, W, 8] (`CVT_AUX_CHANNELS`,
      CVT's loader reads ``aux[..., 1]`` as ``center``). ``<scene>.json`` beside the folder lists
      the samples (`cvt_index_record`). The rasters are ovrecon's (ego frame, the run's raster
      rule); the index's ``pose`` and ``extrinsics`` use that same ego frame, where CVT uses its
      yaw-only ("flat") frame: labels and cameras agree, up to the ego's pitch and roll in what
      "flat" means.
    - **GaussianLSS** (HCIS-Lab/GaussianLSS, ``get_gt_box``): ``gt_box_<token>.npz`` with key
      ``gt_box``, float (N, 9) rows ``[cx, cy, l, w, cz, h, yaw, cls, vis]`` in the flat ego frame
      (ego pose with its pitch and roll removed), yaw the nuScenes heading in that frame (CCW
      from +x; GaussianLSS's loader turns it into ``-yaw - pi/2`` for its own rotation matrix),
      ``cls`` the index in GaussianLSS's DYNAMIC list ``car, truck, bus, trailer, construction,
      pedestrian, motorcycle, bicycle, emergency`` (strollers and wheelchairs are pedestrians, as
      its category-token match makes them) and ``vis`` the visibility token. Note that
      GaussianLSS's docstring says ``w, l`` but its code writes ``l, w``: we follow the code.
      ``<scene>.json`` (`gaussianlss_index_record`) is in the flat frame too.
    - **nuScenes detection results** JSON of the boxes (global frame), readable by
      `ovrecon.proposals.importers.import_nuscenes_results` and the nuScenes devkit.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ovrecon.atomic import write_json, write_npz, write_png
from ovrecon.bev.rasterize import BEVRaster
from ovrecon.errors import CorruptFileError, InvalidValueError, MissingFileError
from ovrecon.geometry import BEVGrid, RigidTransform, matrix_to_quat, yaw_to_quat

CVT_CHANNELS = ("lane", "road_segment", "road_divider", "lane_divider", "car", "truck", "bus", "trailer",
                "construction", "pedestrian", "motorcycle", "bicycle")
CVT_FROM_CLASS = {"car": "car", "truck": "truck", "bus": "bus", "trailer": "trailer",
                  "construction_vehicle": "construction", "pedestrian": "pedestrian",
                  "motorcycle": "motorcycle", "bicycle": "bicycle"}
CVT_NO_OBJECT = 255
# CVT's vehicle targets (``aux``, ``visibility``) cover nuScenes' ``vehicle.*`` categories.
CVT_VEHICLE_CLASSES = ("car", "truck", "bus", "trailer", "construction_vehicle", "motorcycle", "bicycle",
                       "emergency")
# Channels of CVT's ``aux`` array [H, W, 8]: its ``get_dynamic_objects`` order.
CVT_AUX_CHANNELS = ("segmentation", "center_score", "offset_u", "offset_v", "front_u", "front_v",
                    "half_length", "half_width")
CVT_CAMERAS = ("CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT")
GAUSSIANLSS_CLASSES = ("car", "truck", "bus", "trailer", "construction", "pedestrian", "motorcycle", "bicycle",
                       "emergency")
# GaussianLSS matches a category by its dotted tokens ("pedestrian" in human.pedestrian.stroller):
# strollers and wheelchairs are pedestrians there (class 5).
GAUSSIANLSS_FROM_CLASS = {"car": 0, "truck": 1, "bus": 2, "trailer": 3, "construction_vehicle": 4,
                          "pedestrian": 5, "stroller": 5, "wheelchair": 5, "motorcycle": 6, "bicycle": 7,
                          "emergency": 8}
# Colours of the preview (RGB), by class name; other classes get a hashed colour.
PREVIEW_COLOURS = {
    "car": (0, 114, 189), "truck": (217, 83, 25), "trailer": (237, 177, 32), "bus": (126, 47, 142),
    "construction_vehicle": (119, 172, 48), "bicycle": (77, 190, 238), "motorcycle": (162, 20, 47),
    "pedestrian": (255, 0, 255), "traffic_cone": (255, 128, 0), "barrier": (128, 128, 128), "object": (0, 170, 0),
}


# ovrecon NPZ --------------------------------------------------------------------------------
def write_bev_npz(path: str | os.PathLike, raster: BEVRaster) -> None:
    """Atomically write a raster as ovrecon's ``bev/<sample>.npz``."""
    grid = raster.grid.to_dict()
    write_npz(path, labels=raster.labels, instance=raster.instance, visibility=raster.visibility,
              classes=np.array(raster.classes, dtype=str), grid=np.array(json.dumps(grid)),
              raster_rule=np.array(raster.rule))


def read_bev_npz(path: str | os.PathLike) -> BEVRaster:
    """Return the `BEVRaster` of an ovrecon ``bev/<sample>.npz``."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "BEV npz not found")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in ("labels", "instance", "visibility", "classes", "grid") if k not in data.files]
            if missing:
                raise CorruptFileError(path, f"BEV npz lacks key(s) {', '.join(missing)}")
            arrays = {k: data[k] for k in ("labels", "instance", "visibility", "classes", "grid")}
            rule = str(data["raster_rule"]) if "raster_rule" in data.files else "centre"  # older runs: centre
    except CorruptFileError:
        raise
    except (OSError, ValueError) as exc:
        raise CorruptFileError(path, f"not a readable npz: {exc}") from None
    try:
        grid = json.loads(str(arrays["grid"]))
        lo, hi = grid["extent"]
        return BEVRaster(arrays["labels"], arrays["instance"], arrays["visibility"],
                         tuple(str(c) for c in arrays["classes"]), BEVGrid((hi - lo) / 2, grid["resolution"]),
                         rule=rule)
    except KeyError as exc:
        raise CorruptFileError(path, f"grid: missing field {exc}") from None
    except (InvalidValueError, ValueError, TypeError, RecursionError) as exc:
        raise CorruptFileError(path, f"{type(exc).__name__}: {exc}") from None


# PNG preview ---------------------------------------------------------------------------------
def class_colour(name: str) -> tuple[int, int, int]:
    """Return the preview colour of a class (fixed for nuScenes classes, hashed otherwise)."""
    if name in PREVIEW_COLOURS:
        return PREVIEW_COLOURS[name]
    h = sum((i + 1) * ord(c) for i, c in enumerate(name))
    return (64 + h * 37 % 192, 64 + h * 71 % 192, 64 + h * 113 % 192)


def preview_image(raster: BEVRaster, scale: int = 2) -> np.ndarray:
    """Return an RGB preview [H*scale, W*scale + legend, 3] uint8: colour per class, legend, ego marker."""
    from PIL import Image, ImageDraw

    H, W = raster.grid.shape
    rgb = np.full((H, W, 3), 255, np.uint8)
    for c, name in enumerate(raster.classes):
        rgb[raster.labels[c] > 0] = class_colour(name)
    image = Image.fromarray(rgb).resize((W * scale, H * scale), Image.NEAREST)
    legend_w = 150
    canvas = Image.new("RGB", (W * scale + legend_w, max(H * scale, 16 * len(raster.classes) + 8)), (255, 255, 255))
    canvas.paste(image, (0, 0))
    draw = ImageDraw.Draw(canvas)
    # Ego marker: a triangle at the ego origin pointing forward (+x = up), 4.5 m x 2 m.
    r0, c0 = raster.grid.xy_to_cell(np.array([0.0, 4.5, 0.0]), np.array([1.0, 0.0, -1.0]))
    pts = [((c + 0.5) * scale, (r + 0.5) * scale) for r, c in zip(r0, c0)]
    draw.polygon(pts, fill=(0, 0, 0))
    for i, name in enumerate(raster.classes):
        y = 6 + 16 * i
        draw.rectangle([W * scale + 8, y, W * scale + 20, y + 12], fill=class_colour(name), outline=(0, 0, 0))
        draw.text((W * scale + 26, y), f"{name} ({int(raster.labels[i].sum())})", fill=(0, 0, 0))
    return np.asarray(canvas)


def write_bev_preview(path: str | os.PathLike, raster: BEVRaster, scale: int = 2) -> None:
    """Atomically write the PNG preview of a raster (see `preview_image`)."""
    write_png(path, preview_image(raster, scale))


# CVT ----------------------------------------------------------------------------------------
def cvt_channels(raster: BEVRaster) -> np.ndarray:
    """Return the raster's classes in CVT's 12-channel order [H, W, 12] uint8 {0, 1}."""
    H, W = raster.grid.shape
    out = np.zeros((H, W, len(CVT_CHANNELS)), np.uint8)
    for name in raster.classes:
        target = CVT_FROM_CLASS.get(name)
        if target is not None:
            out[..., CVT_CHANNELS.index(target)] |= raster.channel(name)
    return out


def encode_cvt(channels: np.ndarray) -> np.ndarray:
    """Return CVT's bit-packed label image [H, W] uint16 of channels [H, W, C <= 16] (bit k = channel k)."""
    channels = np.asarray(channels)
    if channels.ndim != 3 or channels.shape[2] > 16:
        raise InvalidValueError(f"encode_cvt: expected (H, W, C <= 16), got {channels.shape}")
    shift = np.arange(channels.shape[2], dtype=np.uint32)
    return ((channels > 0).astype(np.uint32) << shift).sum(axis=-1).astype(np.uint16)


def decode_cvt(image: np.ndarray, n: int = len(CVT_CHANNELS)) -> np.ndarray:
    """Return the channels [H, W, n] uint8 {0, 1} of a CVT bit-packed label image (CVT's ``decode``)."""
    image = np.asarray(image).astype(np.int64)
    return ((image[..., None] >> np.arange(n)) & 1).astype(np.uint8)


def cvt_view_matrix(grid: BEVGrid) -> np.ndarray:
    """Return CVT's view matrix [3, 3] of `grid`: ego (x, y, 1) -> pixel (u, v, 1), forward up, left at column 0."""
    H, W = grid.shape
    s = 1.0 / grid.resolution
    return np.array([[0.0, -s, W / 2.0], [-s, 0.0, H / 2.0], [0.0, 0.0, 1.0]])


def _pixel_coords(xy: np.ndarray, grid: BEVGrid, rule: str) -> np.ndarray:
    """Return (u, v) [..., 2] of ego xy [..., 2] in the raster's own index coordinates under `rule`.

    ``"polygon"`` uses CVT's view matrix (pixel k at u = k); ``"centre"`` ovrecon's cell centres
    (cell k's centre at u = k), half a cell apart.
    """
    shift = 0.0 if rule == "polygon" else 0.5
    u = (grid.half_extent - xy[..., 1]) / grid.resolution - shift
    v = (grid.half_extent - xy[..., 0]) / grid.resolution - shift
    return np.stack([u, v], axis=-1)


def cvt_vehicle_targets(boxes, grid: BEVGrid | None = None, rule: str = "centre") -> tuple[np.ndarray, np.ndarray]:
    """Return CVT's vehicle targets (aux [H, W, 8] float32, visibility [H, W] uint8) of `LabeledBox` values.

    Only boxes of `CVT_VEHICLE_CLASSES` count, drawn in order (a later box overwrites an earlier
    one, as CVT's ``get_dynamic_objects`` does), each on the cells `rule` gives it. ``aux``
    channels (`CVT_AUX_CHANNELS`), in pixel units of the raster's (u = column, v = row):
    0 segmentation 255 / 0; 1 centre score ``exp(-|offset|^2)``; 2-3 offset from the cell to the
    box centre (u, v); 4-5 unit vector from the centre to the front (u, v); 6 half length; 7 half
    width. ``visibility`` is the box's token, `CVT_NO_OBJECT` (255) where no vehicle is and where
    the box's visibility is unknown (0).
    """
    from ovrecon.bev.rasterize import box_cells, footprints, require_raster_rule

    require_raster_rule(rule)
    grid = grid or BEVGrid()
    H, W = grid.shape
    aux = np.zeros((H, W, len(CVT_AUX_CHANNELS)), np.float32)
    visibility = np.full((H, W), CVT_NO_OBJECT, np.uint8)
    vehicles = [b for b in boxes if b.label in CVT_VEHICLE_CLASSES]
    if not vehicles:
        return aux, visibility
    fp = footprints([b.box for b in vehicles])
    k, rows, cols = box_cells(fp, grid, rule)
    for i, b in enumerate(vehicles):
        pick = k == i
        if not pick.any():
            continue
        r, c = rows[pick], cols[pick]
        w, l, _ = b.box.wlh
        centre_xy = np.asarray(b.box.center[:2], float)
        heading = np.array([np.cos(b.box.yaw), np.sin(b.box.yaw)])
        centre, front = _pixel_coords(np.stack([centre_xy, centre_xy + heading * l / 2]), grid, rule)
        offset = centre[None] - np.stack([c, r], axis=-1).astype(np.float64)
        direction = (front - centre) / (np.linalg.norm(front - centre) + 1e-6)
        aux[r, c, 0] = 255.0
        aux[r, c, 1] = np.exp(-(offset ** 2).sum(-1))
        aux[r, c, 2:4] = offset
        aux[r, c, 4:6] = direction
        aux[r, c, 6] = l / 2 / grid.resolution
        aux[r, c, 7] = w / 2 / grid.resolution
        # Unknown visibility (0) is CVT's "none" (255): its min_visibility filter keeps the cell.
        visibility[r, c] = b.visibility if b.visibility > 0 else CVT_NO_OBJECT
    return aux, visibility


def write_cvt_labels(folder: str | os.PathLike, sample_token: str, raster: BEVRaster,
                     boxes=None) -> dict[str, Path]:
    """Atomically write CVT's label files of one sample into `folder`; return {"bev", "visibility", "aux"?: path}.

    ``bev_<token>.png`` (bit-packed channels), ``visibility_<token>.png`` and, when `boxes` (the
    `LabeledBox` values of the raster) are given, ``aux_<token>.npz`` (key ``aux``): both from
    `cvt_vehicle_targets` under the raster's rule. Without `boxes`, visibility is the raster's
    on vehicle cells.
    """
    folder = Path(folder)
    paths = {"bev": folder / f"bev_{sample_token}.png", "visibility": folder / f"visibility_{sample_token}.png"}
    write_png(paths["bev"], encode_cvt(cvt_channels(raster)))
    if boxes is None:
        covered = raster.union(CVT_VEHICLE_CLASSES)
        vis = np.where(covered & (raster.visibility > 0), raster.visibility, CVT_NO_OBJECT).astype(np.uint8)
    else:
        aux, vis = cvt_vehicle_targets(boxes, raster.grid, raster.rule)
        paths["aux"] = folder / f"aux_{sample_token}.npz"
        write_npz(paths["aux"], aux=aux)
    write_png(paths["visibility"], vis)
    return paths


def read_cvt_labels(folder: str | os.PathLike, sample_token: str) -> tuple[np.ndarray, np.ndarray]:
    """Return (channels [H, W, 12] uint8, visibility [H, W] uint8) of CVT label files."""
    from PIL import Image

    folder = Path(folder)
    bev_path, vis_path = folder / f"bev_{sample_token}.png", folder / f"visibility_{sample_token}.png"
    for p in (bev_path, vis_path):
        if not p.is_file():
            raise MissingFileError(p, "CVT label file not found")
    return decode_cvt(np.array(Image.open(bev_path))), np.array(Image.open(vis_path), np.uint8)


def _camera_records(sample, T_ego_frame: np.ndarray, dataroot) -> dict:
    """Return CVT's camera fields of a sample: cam_ids, cam_channels, images, intrinsics, extrinsics.

    ``extrinsics`` are ``T_cam_frame`` [4, 4] for the frame that ``T_ego_frame`` maps into the ego
    frame (identity: the ego frame itself); ``images`` paths relative to `dataroot` (the folder of
    an info ``.pkl``) when inside it, the trainers' ``dataset_dir``; absolute otherwise.
    """
    root = None
    if dataroot is not None:
        root = Path(dataroot).resolve()
        root = root.parent if root.is_file() else root
    record = {"cam_ids": [], "cam_channels": [], "images": [], "intrinsics": [], "extrinsics": []}
    for cam_id, channel in enumerate(CVT_CAMERAS):
        image = sample.cameras.get(channel)
        if image is None:
            continue
        path = Path(image.path)
        try:
            path = path.resolve().relative_to(root) if root is not None else path
        except ValueError:
            pass  # outside the dataroot: the absolute path, which pathlib's join keeps
        record["cam_ids"].append(cam_id)
        record["cam_channels"].append(channel)
        record["images"].append(path.as_posix())
        record["intrinsics"].append(np.asarray(image.camera.K, float).tolist())
        record["extrinsics"].append((image.camera.T_cam_ego.matrix @ T_ego_frame).tolist())
    return record


def cvt_index_record(sample, raster_grid: BEVGrid | None = None, dataroot=None, aux: bool = True) -> dict:
    """Return one entry of CVT's ``<scene>.json`` for a sample (the fields its ``Sample`` and loader read).

    ``scene``, ``token``, ``pose`` (``T_global_ego`` [4, 4]) and ``pose_inverse``, the camera
    fields of `_camera_records` (extrinsics ``T_cam_ego``: the frame of ovrecon's rasters), ``view``
    (`cvt_view_matrix`), and the file names ``bev``, ``visibility`` and ``aux`` (when `aux`).
    """
    from ovrecon.paths import safe_name

    token = safe_name(sample.token, "sample token")
    T = sample.T_global_ego.matrix
    record = {"scene": sample.scene_name, "token": sample.token, "pose": T.tolist(),
              "pose_inverse": np.linalg.inv(T).tolist(), **_camera_records(sample, np.eye(4), dataroot),
              "view": cvt_view_matrix(raster_grid or BEVGrid()).tolist(), "bev": f"bev_{token}.png",
              "visibility": f"visibility_{token}.png"}
    if aux:
        record["aux"] = f"aux_{token}.npz"
    return record


# GaussianLSS ---------------------------------------------------------------------------------
def flat_from_ego(T_global_ego: RigidTransform) -> RigidTransform:
    """Return ``T_flat_ego``: from the ego frame to the yaw-only ("flat") ego frame CVT and GaussianLSS use."""
    R = T_global_ego.rotation
    yaw = np.arctan2(R[1, 0], R[0, 0])
    from ovrecon.geometry import quat_to_matrix

    R_flat = quat_to_matrix(yaw_to_quat(yaw))
    M = np.eye(4)
    M[:3, :3] = R_flat.T @ R
    return RigidTransform(M, "flat", "ego")


def gaussianlss_boxes(boxes, T_global_ego: RigidTransform) -> np.ndarray:
    """Return GaussianLSS ``gt_box`` rows [N, 9] of `LabeledBox` values; classes GaussianLSS lacks are left out."""
    T_flat_ego = flat_from_ego(T_global_ego)
    rows = []
    for b in boxes:
        cls = GAUSSIANLSS_FROM_CLASS.get(b.label)
        if cls is None:
            continue
        box = b.box.transform(T_flat_ego)
        w, l, h = box.wlh
        cx, cy, cz = box.center
        rows.append([cx, cy, l, w, cz, h, box.yaw, cls, b.visibility])
    return np.array(rows, np.float64).reshape(-1, 9)


def write_gaussianlss_boxes(folder: str | os.PathLike, sample_token: str, boxes, T_global_ego: RigidTransform) -> Path:
    """Atomically write GaussianLSS's ``gt_box_<token>.npz`` (key ``gt_box``) into `folder`; return its path."""
    path = Path(folder) / f"gt_box_{sample_token}.npz"
    write_npz(path, gt_box=gaussianlss_boxes(boxes, T_global_ego))
    return path


def read_gaussianlss_boxes(path: str | os.PathLike) -> np.ndarray:
    """Return the ``gt_box`` array [N, 9] of a GaussianLSS npz."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "GaussianLSS gt_box npz not found")
    with np.load(path, allow_pickle=False) as data:
        if "gt_box" not in data:
            raise CorruptFileError(path, "npz lacks key 'gt_box'")
        return data["gt_box"]


def gaussianlss_index_record(sample, raster_grid: BEVGrid | None = None, dataroot=None, map_name: str = "") -> dict:
    """Return one entry of GaussianLSS's ``<scene>.json`` for a sample (the fields its ``Sample`` and loader read).

    Everything is in the flat ego frame of ``gt_box``: ``pose`` = ``T_global_flat`` [4, 4],
    ``pose_inverse``, ``lidar_record`` (the ego pose: ``translation``, ``rotation`` wxyz,
    ``timestamp``), camera fields with extrinsics ``T_cam_flat``, ``view``, ``map_name`` (ovrecon
    reads no map: only GaussianLSS's map layers use it) and the file name ``gt_box``.
    """
    from ovrecon.paths import safe_name

    token = safe_name(sample.token, "sample token")
    T_ego_flat = np.linalg.inv(flat_from_ego(sample.T_global_ego).matrix)
    T_global_flat = sample.T_global_ego.matrix @ T_ego_flat
    T_global_ego = sample.T_global_ego
    lidar_record = {"token": "", "timestamp": int(sample.timestamp),
                    "rotation": matrix_to_quat(T_global_ego.rotation).tolist(),
                    "translation": np.asarray(T_global_ego.matrix[:3, 3], float).tolist()}
    return {"scene": sample.scene_name, "map_name": map_name, "token": sample.token, "pose": T_global_flat.tolist(),
            "pose_inverse": np.linalg.inv(T_global_flat).tolist(), "lidar_record": lidar_record,
            **_camera_records(sample, T_ego_flat, dataroot), "view": cvt_view_matrix(raster_grid or BEVGrid()).tolist(),
            "gt_box": f"gt_box_{token}.npz"}


def export_scene_index(run, scene, dataroot=None, grid: BEVGrid | None = None) -> dict[str, Path]:
    """Write ``export/cvt/<scene>.json`` and ``export/gaussianlss/<scene>.json``; return {"cvt", "gaussianlss": path}.

    Lists the keyframes of `scene` that are done in `run` (``boxes/`` written), in scene order:
    the per-scene index that CVT's and GaussianLSS's generated-dataset loaders open
    (``labels_dir/<scene>.json`` beside the ``labels_dir/<scene>/`` folder of label files).
    """
    from ovrecon.paths import inside, safe_name

    done = [s for s in scene.samples if run.is_done(s.token, "boxes")]
    if not done:
        raise InvalidValueError(f"{run.root}: no boxes/ for scene {scene.name} to index")
    name = safe_name(scene.name, "scene name")
    paths = {"cvt": inside(run.export_dir, "cvt", f"{name}.json", what="scene name"),
             "gaussianlss": inside(run.export_dir, "gaussianlss", f"{name}.json", what="scene name")}
    write_json(paths["cvt"], [cvt_index_record(s, grid, dataroot) for s in done])
    write_json(paths["gaussianlss"], [gaussianlss_index_record(s, grid, dataroot) for s in done])
    return paths


# nuScenes detection results -------------------------------------------------------------------
# The devkit's DETECTION_NAMES, in its order: the only names its DetectionBox accepts.
NUSCENES_DETECTION_NAMES = ("car", "truck", "bus", "trailer", "construction_vehicle", "pedestrian", "motorcycle",
                            "bicycle", "traffic_cone", "barrier")
# nuScenes categories that the detection challenge folds into one of its classes (the devkit's
# category_to_detection_name), by full name and by last component. Every other category
# (stroller, wheelchair, personal_mobility, emergency vehicles, animals, debris, ...) the challenge
# ignores, so ovrecon's labels of them go to the open-vocabulary file, never to a parent class.
_DETECTION_FROM_CATEGORY = {
    "movable_object.barrier": "barrier", "vehicle.bicycle": "bicycle", "vehicle.bus.bendy": "bus",
    "vehicle.bus.rigid": "bus", "vehicle.car": "car", "vehicle.construction": "construction_vehicle",
    "vehicle.motorcycle": "motorcycle", "human.pedestrian.adult": "pedestrian", "human.pedestrian.child": "pedestrian",
    "human.pedestrian.construction_worker": "pedestrian", "human.pedestrian.police_officer": "pedestrian",
    "movable_object.trafficcone": "traffic_cone", "vehicle.trailer": "trailer", "vehicle.truck": "truck",
    "adult": "pedestrian", "child": "pedestrian", "construction_worker": "pedestrian", "police_officer": "pedestrian",
    "trafficcone": "traffic_cone", "construction": "construction_vehicle",
}
NUSCENES_VEHICLES = ("car", "truck", "bus", "trailer", "construction_vehicle")
NUSCENES_CYCLES = ("bicycle", "motorcycle")
# m/s: above it a box's attribute is the moving one. mmdetection3d's nuScenes export uses 0.2 for
# its network's velocities; 0.5 leaves a margin for the velocity noise of tracks of static objects.
MOVING_SPEED = 0.5
NUSCENES_RESULTS = "nuscenes_results.json"
OPEN_VOCABULARY_RESULTS = "open_vocabulary_results.json"
_DEFAULT_META = {"use_camera": True, "use_lidar": True, "use_radar": False, "use_map": False, "use_external": False}


def detection_name(label: str) -> str | None:
    """Return the nuScenes detection class of a label, or None when the detection challenge has none.

    The ten detection names map to themselves; nuScenes categories the challenge folds into a
    class map to it (``human.pedestrian.child`` and ``child`` -> ``pedestrian``); anything else
    (``stroller``, ``wheelchair``, ...) gives None: the challenge ignores those categories.
    """
    if label in NUSCENES_DETECTION_NAMES:
        return label
    return _DETECTION_FROM_CATEGORY.get(label)


def default_attribute(name: str, velocity_xy: Sequence[float] | None) -> str:
    """Return the nuScenes attribute the devkit expects for a detection class at a velocity (m/s, any frame).

    Vehicles ``vehicle.moving`` / ``vehicle.parked``, pedestrians ``pedestrian.moving`` /
    ``pedestrian.standing``, bicycles and motorcycles ``cycle.with_rider`` / ``cycle.without_rider``,
    moving when the speed exceeds `MOVING_SPEED`; no velocity counts as standing still.
    ``traffic_cone``, ``barrier`` and labels outside the ten classes have none (``""``).
    """
    speed = 0.0 if velocity_xy is None else float(np.hypot(*np.asarray(velocity_xy, float)[:2]))
    moving = speed > MOVING_SPEED
    if name in NUSCENES_VEHICLES:
        return "vehicle.moving" if moving else "vehicle.parked"
    if name == "pedestrian":
        return "pedestrian.moving" if moving else "pedestrian.standing"
    if name in NUSCENES_CYCLES:
        return "cycle.with_rider" if moving else "cycle.without_rider"
    return ""


def _result_records(token: str, boxes: Sequence, T_global_ego: RigidTransform, open_vocabulary: bool) -> list[dict]:
    """Return the result records of one sample: detection classes, or (`open_vocabulary`) the other labels."""
    records = []
    for b in boxes:
        name = detection_name(b.label)
        if (name is None) != open_vocabulary:
            continue
        g = b.box.transform(T_global_ego)
        velocity = _global_velocity(b, T_global_ego)
        records.append({
            "sample_token": token, "translation": g.center.tolist(), "size": g.wlh.tolist(),
            "rotation": matrix_to_quat(g.rotation).tolist(), "velocity": velocity,
            "detection_name": b.label if open_vocabulary else name, "detection_score": float(b.score),
            "attribute_name": "" if open_vocabulary else default_attribute(name, velocity),
        })
    return records


def nuscenes_results(boxes_by_sample: Mapping[str, tuple[Sequence, RigidTransform]],
                     meta: dict | None = None) -> dict:
    """Return a nuScenes detection-results dict of {token: (LabeledBoxes, T_global_ego)} (global frame).

    Only boxes whose label has a detection class (`detection_name`) are written, under that class;
    the others go to `open_vocabulary_results`. Every sample gets a list, empty when it has no box
    (the devkit checks that the results cover the evaluated samples). ``detection_score`` is the
    box's score, ``velocity`` the box's track velocity in the global frame ((0, 0) for boxes without
    measured motion) and ``attribute_name`` the class's default attribute at that velocity
    (`default_attribute`).
    """
    results = {token: _result_records(token, boxes, T, False) for token, (boxes, T) in boxes_by_sample.items()}
    return {"meta": dict(meta or _DEFAULT_META), "results": results}


def open_vocabulary_results(boxes_by_sample: Mapping[str, tuple[Sequence, RigidTransform]],
                            meta: dict | None = None) -> dict:
    """Return the results dict of the boxes `nuscenes_results` leaves out (labels without a detection class).

    The record layout is the nuScenes one; ``detection_name`` is ovrecon's label (e.g.
    ``stroller``) and ``attribute_name`` is empty. The devkit's `DetectionEval` refuses these names.
    """
    results = {token: _result_records(token, boxes, T, True) for token, (boxes, T) in boxes_by_sample.items()}
    return {"meta": dict(meta or _DEFAULT_META), "results": results}


def _global_velocity(box, T_global_ego: RigidTransform) -> list[float]:
    """Return a box's xy velocity in the global frame ([0, 0] when it has none)."""
    velocity = getattr(box, "velocity", None)
    if velocity is None:
        return [0.0, 0.0]
    return [float(v) for v in (T_global_ego.rotation[:2, :2] @ np.asarray(velocity, float))]


def write_nuscenes_results(path: str | os.PathLike, boxes_by_sample: Mapping[str, tuple[Sequence, RigidTransform]],
                           meta: dict | None = None) -> None:
    """Atomically write `nuscenes_results` (the ten detection classes) as JSON."""
    write_json(path, nuscenes_results(boxes_by_sample, meta))


def write_open_vocabulary_results(path: str | os.PathLike,
                                  boxes_by_sample: Mapping[str, tuple[Sequence, RigidTransform]],
                                  meta: dict | None = None) -> None:
    """Atomically write `open_vocabulary_results` (labels outside the detection classes) as JSON."""
    write_json(path, open_vocabulary_results(boxes_by_sample, meta))


# One sample / one run -------------------------------------------------------------------------
def export_sample(run, sample, boxes, classes: Sequence[str], grid: BEVGrid | None = None,
                  raster_rule: str = "centre") -> BEVRaster:
    """Rasterize a sample's `LabeledBox` values under `raster_rule` and write every per-sample output; return the raster.

    Writes ``bev/<token>.npz`` and ``.png``, ``export/cvt/<scene>/`` (bev, visibility, aux) and
    ``export/gaussianlss/<scene>/`` files into the `ovrecon.run.RunDirectory` `run`; the
    per-scene index files are `export_scene_index`'s.
    """
    from ovrecon.bev.rasterize import rasterize_labeled_boxes

    raster = rasterize_labeled_boxes(boxes, classes, grid, raster_rule)
    write_bev_npz(run.bev_path(sample.token), raster)
    write_bev_preview(run.bev_path(sample.token).with_suffix(".png"), raster)
    from ovrecon.paths import inside, safe_name

    token = safe_name(sample.token, "sample token")
    write_cvt_labels(inside(run.export_dir, "cvt", sample.scene_name, what="scene name"), token, raster, boxes)
    write_gaussianlss_boxes(inside(run.export_dir, "gaussianlss", sample.scene_name, what="scene name"), token, boxes,
                            sample.T_global_ego)
    return raster


def export_results(run, scene) -> Path:
    """Write ``export/nuscenes_results.json`` of the run's ``boxes/`` for the samples of `scene`; return its path.

    Boxes whose label is not a detection class go to ``export/open_vocabulary_results.json``
    beside it (same layout, see `open_vocabulary_results`), written on every call, empty or not.
    """
    from ovrecon.labels import read_labeled_boxes

    by_sample = {s.token: (read_labeled_boxes(run.boxes_path(s.token))[1], s.T_global_ego)
                 for s in scene.samples if run.is_done(s.token, "boxes")}
    if not by_sample:
        raise InvalidValueError(f"{run.root}: no boxes/ for scene {scene.name} to export")
    path = run.export_dir / NUSCENES_RESULTS
    write_open_vocabulary_results(run.export_dir / OPEN_VOCABULARY_RESULTS, by_sample)
    write_nuscenes_results(path, by_sample)
    return path
