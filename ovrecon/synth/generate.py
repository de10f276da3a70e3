"""`generate_dataset`: a nuScenes-layout dataset of synthetic scenes with exact ground truth.

Layout written under OUT (nuScenes' own, plus ``gt/`` and ``synth.json``)::

    OUT/v1.0-mini/*.json                      the 13 tables the devkit loads
    OUT/samples/<CHANNEL>/<log>__<CHANNEL>__<us>.{pcd.bin,jpg}   keyframes
    OUT/sweeps/LIDAR_TOP/<log>__LIDAR_TOP__<us>.pcd.bin           LiDAR sweeps between keyframes
    OUT/maps/<map token>.png                  an empty placeholder map mask (the devkit opens it)
    OUT/gt/<sample token>/instances.json      id <-> instance / annotation of the masks below
    OUT/gt/<sample token>/<CAM>.instances.png uint16 instance ids per pixel
    OUT/gt/<sample token>/<CAM>.depth.png     uint16 camera-frame z, 1/256 m (KITTI's encoding)
    OUT/gt/<sample token>/lidar_instances.npz ``ids`` uint16 [N], one per row of the keyframe .pcd.bin
    OUT/synth.json                            the resolved SynthConfig and counts

Convention:
    Instance ids in ``gt/`` are 1-based positions in the scene's list of instances (objects
    annotated at least once, in the order of the instance table), the same id in every keyframe
    of the scene. 0 is background (road, buildings, sky...), 65535 an object of the world that
    has no annotation in that sample (beyond `SynthConfig.annotation_range`).
    ``num_lidar_pts`` counts the keyframe's points inside the box (boundary included), in the
    ego frame, as the devkit's ``points_in_box``; the visibility token bins the fraction of an
    object's pixels that are not occluded, summed over the six cameras (pixels of its silhouette
    inside each image), at 40/60/80 %. With ``sensors=False`` they are unknown: -1 and "".
"""

from __future__ import annotations

import io
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ovrecon import __version__
from ovrecon.atomic import write_bytes, write_json, write_npz, write_png
from ovrecon.geometry import Box3D, RigidTransform, matrix_to_quat
from ovrecon.progress import progress
from ovrecon.synth.catalog import NUSCENES_CATEGORIES
from ovrecon.synth.config import KEYFRAME_INTERVAL_US, SWEEP_INTERVAL_US, SynthConfig
from ovrecon.synth.sensors import CAMERA_RIG, LidarSpec, SnapshotScene, render_camera, simulate_lidar
from ovrecon.synth.tables import LIDAR_CHANNEL, TableWriter, fixed_tables, make_token
from ovrecon.synth.world import World, generate_world

SCENE_START_US = 1_533_000_000_000_000  # 2018-07-31, like nuScenes' collection period
SCENE_SPACING_US = 3_600_000_000  # scenes one hour apart
UNANNOTATED_ID = 65535
DEPTH_SCALE = 256.0  # depth PNG value = metres * 256


@dataclass(frozen=True)
class SynthSummary:
    """What `generate_dataset` wrote: table row counts, scene names, and the seconds it took."""

    out: Path
    counts: dict
    scene_names: tuple[str, ...]
    seconds: float


def scene_name(index: int) -> str:
    """Return the name of the scene at 0-based `index` (``synth-0001`` for 0)."""
    return f"synth-{index + 1:04d}"


def _quat_list(R: np.ndarray) -> list[float]:
    return [float(v) for v in matrix_to_quat(R)]


def _visibility_token(fraction: float) -> str:
    return "1" if fraction < 0.4 else "2" if fraction < 0.6 else "3" if fraction < 0.8 else "4"


def generate_dataset(out: str | Path, config: SynthConfig, show_progress: bool = True) -> SynthSummary:
    """Write `config.scenes` synthetic scenes under `out` and return what was written."""
    out = Path(out)
    start = time.perf_counter()
    seed = config.seed
    tables = fixed_tables(seed)
    map_token = make_token(seed, "map", "synth-street")
    log_tokens = []
    names = []
    with TableWriter(out / config.version) as writer:
        for table, rows in tables.items():
            writer.write(table, rows)
        indices = progress(range(config.scenes), desc="synth scenes") if show_progress else range(config.scenes)
        for i in indices:
            log_tokens.append(_write_scene(out, writer, config, i))
            names.append(scene_name(i))
        writer.write("map", [{"category": "semantic_prior", "token": map_token, "filename": f"maps/{map_token}.png",
                              "log_tokens": log_tokens}])
        counts = writer.counts
    # An empty mask: the devkit insists the file exists; maps are not modelled.
    write_png(out / "maps" / f"{map_token}.png", np.zeros((8, 8), np.uint8))
    seconds = time.perf_counter() - start
    write_json(out / "synth.json", {"generator": f"ovrecon {__version__}", "config": config.to_dict(),
                                    "counts": counts, "scenes": names, "seconds": round(seconds, 3)})
    return SynthSummary(out, counts, tuple(names), seconds)


def scene_world(config: SynthConfig, index: int) -> World:
    """Return the world of scene `index` (0-based) of a dataset generated with `config`.

    Objects and street come from the stream (seed, index, 0), the street furniture from
    (seed, index, 1), so a dataset with ``clutter=0`` holds the same objects as before the furniture.
    """
    duration = (config.samples - 1) * KEYFRAME_INTERVAL_US / 1e6
    t_first = -config.sweeps * SWEEP_INTERVAL_US / 1e6
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([config.seed, index, 0])))
    clutter_rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([config.seed, index, 1])))
    return generate_world(rng, config.classes, duration, t_first, config.annotation_range, config.density,
                          config.clutter, clutter_rng)


def _write_scene(out: Path, writer: TableWriter, config: SynthConfig, index: int) -> str:
    """Generate scene `index`, write its files and rows; return its log token."""
    seed = config.seed
    name = scene_name(index)
    tok = lambda kind, *key: make_token(seed, kind, name, *key)  # noqa: E731
    K, S = config.samples, config.sweeps
    world = scene_world(config, index)
    lidar_spec = LidarSpec()
    T_ego_lidar = lidar_spec.T_ego_lidar()
    width, height = config.image_width, config.image_height
    t0_us = SCENE_START_US + index * SCENE_SPACING_US
    logfile = f"synth-s{seed}-{index + 1:04d}"
    log_token = tok("log")
    date = time.strftime("%Y-%m-%d", time.gmtime(t0_us / 1e6))
    writer.write("log", [{"token": log_token, "logfile": logfile, "vehicle": "synth-ego", "date_captured": date,
                          "location": "synth-street"}])

    # Calibration: one row per sensor for this scene's log.
    sensor_token = {r["channel"]: r["token"] for r in fixed_tables(seed)["sensor"]}
    calib_token = {ch: tok("calibrated_sensor", ch) for ch in sensor_token}
    calib_rows = [{"token": calib_token[LIDAR_CHANNEL], "sensor_token": sensor_token[LIDAR_CHANNEL],
                   "translation": T_ego_lidar.translation.tolist(), "rotation": _quat_list(T_ego_lidar.rotation),
                   "camera_intrinsic": []}]
    for cam in CAMERA_RIG:
        T = cam.T_ego_cam()
        calib_rows.append({"token": calib_token[cam.channel], "sensor_token": sensor_token[cam.channel],
                           "translation": T.translation.tolist(), "rotation": _quat_list(T.rotation),
                           "camera_intrinsic": cam.K(width, height).tolist()})
    writer.write("calibrated_sensor", calib_rows)

    sample_tokens = [tok("sample", k) for k in range(K)]
    sample_ts = [t0_us + k * KEYFRAME_INTERVAL_US for k in range(K)]
    writer.write("sample", [{"token": sample_tokens[k], "timestamp": sample_ts[k],
                             "prev": sample_tokens[k - 1] if k else "",
                             "next": sample_tokens[k + 1] if k + 1 < K else "", "scene_token": tok("scene")}
                            for k in range(K)])

    # LiDAR readings in time order: S sweeps, then the keyframe, for each keyframe.
    lidar_readings = [(k, j) for k in range(K) for j in range(S, -1, -1)]  # j sweeps before keyframe k
    lidar_sd = [tok("sample_data", LIDAR_CHANNEL, k, j) for k, j in lidar_readings]
    ego_rows, sd_rows = [], []
    annotations: dict[int, list[dict]] = {}  # object index -> its annotation rows in keyframe order
    keyframe_truth = {}
    cam_sd = {cam.channel: [tok("sample_data", cam.channel, k) for k in range(K)] for cam in CAMERA_RIG}
    theta = _street_angle(world)
    for n, (k, j) in enumerate(lidar_readings):
        ts = sample_ts[k] - j * SWEEP_INTERVAL_US
        t = (ts - t0_us) / 1e6
        ego_translation, ego_rotation = _ego_global(world, theta, t)
        is_key = j == 0
        folder = "samples" if is_key else "sweeps"
        filename = f"{folder}/{LIDAR_CHANNEL}/{logfile}__{LIDAR_CHANNEL}__{ts}.pcd.bin"
        ego_rows.append({"token": lidar_sd[n], "timestamp": ts, "rotation": ego_rotation,
                         "translation": ego_translation})
        sd_rows.append({"token": lidar_sd[n], "sample_token": sample_tokens[k], "ego_pose_token": lidar_sd[n],
                        "calibrated_sensor_token": calib_token[LIDAR_CHANNEL], "timestamp": ts, "fileformat": "pcd",
                        "is_key_frame": is_key, "height": 0, "width": 0, "filename": filename,
                        "prev": lidar_sd[n - 1] if n else "", "next": lidar_sd[n + 1] if n + 1 < len(lidar_sd) else ""})
        snapshot = None
        if config.sensors:
            T_street_ego = world.ego.T_street_ego(t)
            snapshot = SnapshotScene(world, t, config.box_margin, config.threads)
            sweep_rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, index, 1, n])))
            sweep = simulate_lidar(snapshot, T_street_ego @ T_ego_lidar, lidar_spec, sweep_rng)
            write_bytes(out / filename, sweep.points.astype("<f4").tobytes())
        if not is_key:
            continue
        renders = {}
        for cam in CAMERA_RIG:
            sd_token = cam_sd[cam.channel][k]
            cam_file = f"samples/{cam.channel}/{logfile}__{cam.channel}__{ts}.jpg"
            ego_rows.append({"token": sd_token, "timestamp": ts, "rotation": ego_rotation,
                             "translation": ego_translation})
            sd_rows.append({"token": sd_token, "sample_token": sample_tokens[k], "ego_pose_token": sd_token,
                            "calibrated_sensor_token": calib_token[cam.channel], "timestamp": ts, "fileformat": "jpg",
                            "is_key_frame": True, "height": height, "width": width, "filename": cam_file,
                            "prev": cam_sd[cam.channel][k - 1] if k else "",
                            "next": cam_sd[cam.channel][k + 1] if k + 1 < K else ""})
            if snapshot is not None:
                render = render_camera(snapshot, T_street_ego @ cam.T_ego_cam(), cam.K(width, height), width, height)
                write_bytes(out / cam_file, _jpeg(render.rgb, config.jpeg_quality))
                renders[cam.channel] = render
        keyframe_truth[k] = (sweep if snapshot is not None else None, renders)
        _annotate(world, config, k, t, theta, (ego_translation, ego_rotation), T_ego_lidar, sample_tokens[k],
                  keyframe_truth[k], annotations, tok)
    writer.write("ego_pose", ego_rows)
    writer.write("sample_data", sd_rows)

    # Instances, annotation chains, and gt/ files.
    category_token = {name: make_token(seed, "category", name) for name, _ in NUSCENES_CATEGORIES}
    instance_ids = {obj_index: n + 1 for n, obj_index in enumerate(sorted(annotations))}
    inst_rows, ann_rows = [], []
    for obj_index in sorted(annotations):
        rows = annotations[obj_index]
        for a, row in enumerate(rows):
            row["prev"] = rows[a - 1]["token"] if a else ""
            row["next"] = rows[a + 1]["token"] if a + 1 < len(rows) else ""
        inst_rows.append({"token": rows[0]["instance_token"],
                          "category_token": category_token[world.objects[obj_index].category],
                          "nbr_annotations": len(rows), "first_annotation_token": rows[0]["token"],
                          "last_annotation_token": rows[-1]["token"]})
        ann_rows += rows
    ann_rows.sort(key=lambda r: (r["_k"], r["_obj"]))
    if config.sensors:
        for k in range(K):
            _write_gt(out, world, sample_tokens[k], name, keyframe_truth[k],
                      [r for r in ann_rows if r["_k"] == k], instance_ids)
    for row in ann_rows:
        del row["_k"], row["_obj"]
    writer.write("instance", inst_rows)
    writer.write("sample_annotation", ann_rows)
    description = (f"synthetic street, ego {world.ego.speed:.1f} m/s, {len(world.objects)} objects, "
                   f"{len(inst_rows)} annotated; seed {seed}")
    writer.write("scene", [{"token": tok("scene"), "log_token": log_token, "nbr_samples": K,
                            "first_sample_token": sample_tokens[0], "last_sample_token": sample_tokens[-1],
                            "name": name, "description": description}])
    return log_token


def _street_angle(world: World) -> float:
    R = world.T_global_street.rotation
    return float(np.arctan2(R[1, 0], R[0, 0]))


def _yaw_quats(yaw: np.ndarray) -> np.ndarray:
    """Return wxyz quaternions [N, 4] of rotations about +z, scalar part >= 0 (as `matrix_to_quat`)."""
    yaw = np.mod(np.asarray(yaw, float) + np.pi, 2 * np.pi) - np.pi  # (-pi, pi]: cos(yaw / 2) >= 0
    q = np.zeros(yaw.shape + (4,))
    q[..., 0], q[..., 3] = np.cos(yaw / 2), np.sin(yaw / 2)
    return q


def _ego_global(world: World, theta: float, t: float) -> tuple[list[float], list[float]]:
    """Return the ego pose at t as the ego_pose table holds it: translation [3] and wxyz rotation [4]."""
    xy = np.array([world.ego.s(t), world.ego.d(t), 0.0])
    translation = world.T_global_street.apply(xy[None])[0]
    return translation.tolist(), _yaw_quats(theta + world.ego.yaw(t)).tolist()


def _annotate(world, config, k, t, theta, ego_pose, T_ego_lidar, sample_token, truth, annotations, tok):
    """Append the annotation rows of keyframe k (objects within range) to `annotations`."""
    sweep, renders = truth
    objects = world.objects
    if not objects:
        return
    s0 = np.array([o.s0 for o in objects])
    vel = np.array([o.velocity for o in objects])
    centers = np.column_stack([s0 + vel * t, [o.d for o in objects],
                               [o.z_bottom + o.wlh[2] / 2 for o in objects]])
    ego_xy = np.array([world.ego.s(t), world.ego.d(t)])
    near = np.flatnonzero(np.hypot(*(centers[:, :2] - ego_xy).T) <= config.annotation_range)
    translations = world.T_global_street.apply(centers[near]).tolist()
    rotations = _yaw_quats(theta + np.array([objects[i].yaw for i in near])).tolist()
    if sweep is not None:
        # Boxes and points in the ego frame exactly as a reader rebuilds them from the tables.
        T_ego_global = RigidTransform.from_quat(np.asarray(ego_pose[1]), np.asarray(ego_pose[0]),
                                                "global", "ego").inverse()
        points_ego = T_ego_lidar.apply(sweep.points[:, :3].astype(np.float64))
        visible = sum(r.visible_pixels for r in renders.values())
        silhouette = sum(r.silhouette_pixels for r in renders.values())
    for i, translation, rotation in zip(near, translations, rotations):
        obj = objects[i]
        row = {"token": tok("sample_annotation", obj.index, k), "sample_token": sample_token,
               "instance_token": tok("instance", obj.index), "visibility_token": "",
               "attribute_tokens": [make_token(config.seed, "attribute", a) for a in obj.attributes],
               "translation": translation, "size": [float(v) for v in obj.wlh], "rotation": rotation,
               "prev": "", "next": "", "num_lidar_pts": -1, "num_radar_pts": 0, "_k": k, "_obj": obj.index}
        if sweep is not None:
            box_ego = Box3D(np.asarray(translation), np.asarray(row["size"]), np.asarray(rotation),
                            "global").transform(T_ego_global)
            row["num_lidar_pts"] = int(box_ego.contains(points_ego).sum())
            total = int(silhouette[obj.index])
            row["visibility_token"] = _visibility_token(visible[obj.index] / total if total else 0.0)
        annotations.setdefault(obj.index, []).append(row)


def _write_gt(out, world, sample_token, name, truth, rows, instance_ids) -> None:
    """Write the gt/ folder of one keyframe: instance map, masks, depth maps, LiDAR point labels."""
    sweep, renders = truth
    folder = out / "gt" / sample_token
    id_of_object = np.full(len(world.objects) + 1, UNANNOTATED_ID, np.int64)
    id_of_object[-1] = 0  # index -1 (background) -> 0
    entries = []
    for row in rows:
        obj = row["_obj"]
        id_of_object[obj] = instance_ids[obj]
        entries.append({"id": instance_ids[obj], "instance_token": row["instance_token"],
                        "annotation_token": row["token"], "category": world.objects[obj].category,
                        "visibility_token": row["visibility_token"], "num_lidar_pts": row["num_lidar_pts"],
                        "visible_pixels": {ch: int(r.visible_pixels[obj]) for ch, r in renders.items()},
                        "silhouette_pixels": {ch: int(r.silhouette_pixels[obj]) for ch, r in renders.items()}})
    for channel, render in renders.items():
        write_png(folder / f"{channel}.instances.png", id_of_object[render.object_index].astype(np.uint16))
        depth = np.clip(np.round(render.depth * DEPTH_SCALE), 0, 65535).astype(np.uint16)
        write_png(folder / f"{channel}.depth.png", depth)
    write_npz(folder / "lidar_instances.npz", ids=id_of_object[sweep.object_index].astype(np.uint16))
    write_json(folder / "instances.json", {
        "sample_token": sample_token, "scene": name, "background_id": 0, "unannotated_id": UNANNOTATED_ID,
        "depth_encoding": "uint16 PNG, camera-frame z in metres = value / 256, 0 = no surface",
        "instances": entries,
    })


def _jpeg(rgb: np.ndarray, quality: int) -> bytes:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(rgb).save(buffer, format="JPEG", quality=quality)
    return buffer.getvalue()
