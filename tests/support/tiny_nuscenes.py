"""A tiny nuScenes-layout dataset written by the tests: random but valid poses, calibration,
annotations and LiDAR files, so readers can be checked against the official devkit without
real data. It is not a scene generator (see ovrecon.synth for that)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ovrecon.geometry import quat_to_matrix, yaw_to_quat

CHANNELS = ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_FRONT_LEFT")
CATEGORIES = ("vehicle.car", "vehicle.truck", "human.pedestrian.adult", "movable_object.barrier")


def _random_quat(rng, tilt=0.05):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(-tilt, tilt)
    q = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])
    return q


def _qmul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def write_tiny_nuscenes(root: Path, num_samples: int = 3, sweeps_between: int = 2, seed: int = 0,
                        version: str = "v1.0-mini", scene_name: str = "scene-0001") -> Path:
    """Write a one-scene dataset under `root` and return `root`."""
    rng = np.random.default_rng(seed)
    root = Path(root)
    vdir = root / version
    vdir.mkdir(parents=True, exist_ok=True)
    tok = iter(f"{seed:02d}{i:030x}" for i in range(1, 10**6))
    tables = {k: [] for k in ("category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor",
                              "ego_pose", "log", "scene", "sample", "sample_data", "sample_annotation", "map")}
    cat_tokens = {}
    for name in CATEGORIES:
        t = next(tok)
        cat_tokens[name] = t
        tables["category"].append({"token": t, "name": name, "description": name})
    attr = next(tok)
    tables["attribute"].append({"token": attr, "name": "vehicle.parked", "description": ""})
    for level, token in zip(("v0-40", "v40-60", "v60-80", "v80-100"), "1234"):
        tables["visibility"].append({"token": token, "level": level, "description": ""})
    log = next(tok)
    tables["log"].append({"token": log, "logfile": "tiny", "vehicle": "n015", "date_captured": "2026-01-01", "location": "tiny"})
    tables["map"].append({"token": next(tok), "log_tokens": [log], "category": "semantic_prior", "filename": ""})

    # sensors and calibration
    calib = {}
    lidar_q = _qmul(yaw_to_quat(-np.pi / 2), _random_quat(rng, 0.02))  # LiDAR +y -> ego +x, as nuScenes
    for channel, modality in [("LIDAR_TOP", "lidar"), *[(c, "camera") for c in CHANNELS]]:
        s, c = next(tok), next(tok)
        tables["sensor"].append({"token": s, "channel": channel, "modality": modality})
        if modality == "lidar":
            row = {"translation": [0.94, 0.0, 1.84], "rotation": lidar_q.tolist(), "camera_intrinsic": []}
        else:
            yaw = {"CAM_FRONT": 0, "CAM_FRONT_RIGHT": -55, "CAM_BACK_RIGHT": -110, "CAM_BACK": 180,
                   "CAM_BACK_LEFT": 110, "CAM_FRONT_LEFT": 55}[channel]
            # cam (x right, y down, z forward) -> ego: z_cam = heading, x_cam = -left
            R = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)
            Rz = quat_to_matrix(yaw_to_quat(np.radians(yaw)))
            from ovrecon.geometry import matrix_to_quat
            q = _qmul(matrix_to_quat(Rz @ R), _random_quat(rng, 0.01))
            row = {"translation": [1.5 * np.cos(np.radians(yaw)), 0.5 * np.sin(np.radians(yaw)), 1.55],
                   "rotation": q.tolist(), "camera_intrinsic": [[1266.4, 0, 816.3], [0, 1266.4, 491.5], [0, 0, 1]]}
        row.update(token=c, sensor_token=s)
        tables["calibrated_sensor"].append(row)
        calib[channel] = c

    scene = next(tok)
    t0 = 1_600_000_000_000_000
    sample_tokens = [next(tok) for _ in range(num_samples)]
    instances = [(next(tok), CATEGORIES[i % len(CATEGORIES)]) for i in range(5)]
    for inst, cat in instances:
        tables["instance"].append({"token": inst, "category_token": cat_tokens[cat], "nbr_annotations": num_samples,
                                   "first_annotation_token": "", "last_annotation_token": ""})
    prev_lidar_sd = ""
    lidar_sds = []
    ann_prev = {inst: "" for inst, _ in instances}
    for k, st in enumerate(sample_tokens):
        ts = t0 + k * 500_000
        tables["sample"].append({"token": st, "timestamp": ts, "scene_token": scene,
                                 "prev": sample_tokens[k - 1] if k else "",
                                 "next": sample_tokens[k + 1] if k + 1 < num_samples else ""})
        # LiDAR sweeps before the keyframe (the first keyframe gets some too)
        for j in range(sweeps_between, -1, -1):
            sts = ts - j * 50_000
            is_key = j == 0
            sd = next(tok)
            pose = next(tok)
            yaw = 0.1 * sts / 1e6 % 1.0
            tables["ego_pose"].append({"token": pose, "timestamp": sts,
                                       "translation": [600 + 5 * (sts - t0) / 1e6, 1600 + 0.3 * (sts - t0) / 1e6, 0.1 * rng.normal()],
                                       "rotation": _qmul(yaw_to_quat(yaw), _random_quat(rng, 0.01)).tolist()})
            folder = "samples" if is_key else "sweeps"
            name = f"{folder}/LIDAR_TOP/tiny__LIDAR_TOP__{sts}.pcd.bin"
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            pts = np.column_stack([rng.uniform(-40, 40, (2000, 2)), rng.uniform(-2, 2, 2000),
                                   rng.uniform(0, 255, 2000), rng.integers(0, 32, 2000)]).astype("<f4")
            pts[:20, :2] = rng.uniform(-0.8, 0.8, (20, 2))  # some points inside the devkit's remove_close radius
            pts.tofile(root / name)
            tables["sample_data"].append({"token": sd, "sample_token": st, "ego_pose_token": pose,
                                          "calibrated_sensor_token": calib["LIDAR_TOP"], "timestamp": sts,
                                          "fileformat": "pcd", "is_key_frame": is_key, "height": 0, "width": 0,
                                          "filename": name, "prev": prev_lidar_sd, "next": ""})
            if prev_lidar_sd:
                next(r for r in tables["sample_data"] if r["token"] == prev_lidar_sd)["next"] = sd
            prev_lidar_sd = sd
            lidar_sds.append(sd)
        for i, channel in enumerate(CHANNELS):
            sts = ts - 20_000 + 3_000 * i
            pose, sd = next(tok), next(tok)
            tables["ego_pose"].append({"token": pose, "timestamp": sts,
                                       "translation": [600 + 5 * (sts - t0) / 1e6, 1600 + 0.3 * (sts - t0) / 1e6, 0.0],
                                       "rotation": yaw_to_quat(0.1 * sts / 1e6 % 1.0).tolist()})
            name = f"samples/{channel}/tiny__{channel}__{sts}.jpg"
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            (root / name).write_bytes(b"")  # images are not read by these tests
            tables["sample_data"].append({"token": sd, "sample_token": st, "ego_pose_token": pose,
                                          "calibrated_sensor_token": calib[channel], "timestamp": sts,
                                          "fileformat": "jpg", "is_key_frame": True, "height": 900, "width": 1600,
                                          "filename": name, "prev": "", "next": ""})
        for inst, cat in instances:
            at = next(tok)
            tables["sample_annotation"].append({
                "token": at, "sample_token": st, "instance_token": inst, "visibility_token": str(rng.integers(1, 5)),
                "attribute_tokens": [attr] if cat.startswith("vehicle") else [],
                "translation": (np.array([620, 1605, 0.8]) + rng.normal(0, 10, 3) * [1, 1, 0.05]).tolist(),
                "size": rng.uniform([0.5, 0.5, 1.0], [2.5, 6.0, 3.0]).tolist(),
                "rotation": _qmul(yaw_to_quat(rng.uniform(-np.pi, np.pi)), _random_quat(rng, 0.01)).tolist(),
                "num_lidar_pts": int(rng.integers(0, 100)), "num_radar_pts": 0, "prev": ann_prev[inst], "next": ""})
            ann_prev[inst] = at
    tables["scene"].append({"token": scene, "name": scene_name, "description": "tiny test scene", "log_token": log,
                            "nbr_samples": num_samples, "first_sample_token": sample_tokens[0],
                            "last_sample_token": sample_tokens[-1]})
    for name, rows in tables.items():
        (vdir / f"{name}.json").write_text(json.dumps(rows, indent=1))
    return root
