"""The bad-input catalogue, continued (issue 32): silent wrong results, sizes trusted before allocation, hangs.

Every case runs through the same checks as `test_bad_inputs.py` (`check_result`: the exit code, the
one-line message naming the file and the problem, no traceback, nothing written outside --out, no
--out at all when refused before the first write, peak memory grown < 400 MB); some add words the
message must not hold (`absent`) and a generous bound on the wall time (`within`, seconds).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from support.catalogue import SCENE, edit_table
from test_bad_inputs import Case, camera_calib, camera_sd, camera_sd_of, first, label_ds, lidar_key_sd, tiny_info
from test_bad_inputs import test_bad_input as run_case

TINY = "scene-0001"
MB = 1 << 20


@dataclass(frozen=True)
class Hard(Case):
    absent: tuple = ()  # words the output must not hold (lines of a file that is no scene list)
    within: float | None = None  # seconds the case may take at most (generous: the bounds)

    def __repr__(self):
        return self.id


# -- tables ---------------------------------------------------------------------------------------
def swap_first_two_timestamps(rows):
    rows[0]["timestamp"], rows[1]["timestamp"] = rows[1]["timestamp"], rows[0]["timestamp"]


def channel_of_sensor(old, new):
    return first("channel", new, lambda r: r["channel"] == old)


def duplicate_camera_keyframe(rows):
    row = next(r for r in rows if r["fileformat"] == "jpg" and "/CAM_FRONT/" in r["filename"] and r["is_key_frame"])
    rows.append(dict(row, token="second-cam-front"))


def sweep_after_keyframe(rows):
    """The sweep just before the last keyframe (its prev) gets a timestamp after that keyframe."""
    by_token = {r["token"]: r for r in rows}
    key = [r for r in rows if lidar_key_sd(r)][-1]
    by_token[key["prev"]]["timestamp"] = key["timestamp"] + 10_000


def declare_camera_size(width, height):
    def edit(rows):
        for row in rows:
            if camera_sd(row):
                row["width"], row["height"] = width, height
    return edit


def tiny_table_text(table: str, key: str, value_text: str):
    """`info` after the first `key` of `table` was replaced by raw JSON text (a value json.dumps cannot write)."""
    def setup(ws, mp):
        root = ws.tiny()
        path = root / "v1.0-mini" / f"{table}.json"
        text = path.read_text()
        start = text.index(f'"{key}": ') + len(key) + 4
        _, end = json.JSONDecoder().raw_decode(text, start)
        path.write_text(text[:start] + value_text + text[end:])
        return ["info", TINY, "--dataroot", root, "--json"]
    return setup


# -- data_samples: label refuses before its first write -----------------------------------------
def first_keyframe(root: Path, table: str = "sample_data"):
    """A matcher for data_samples' first sample's LiDAR keyframe row."""
    sample = json.loads((root / "v1.0-mini" / "sample.json").read_text())
    token = min(sample, key=lambda r: r["timestamp"])["token"]
    return lambda r: r["sample_token"] == token and r["fileformat"] == "pcd" and r["is_key_frame"]


def label_after(table, make_edit, *extra):
    """`label` of data_samples' first keyframe after `make_edit(root)` changed `table`."""
    def setup(ws, mp):
        root = ws.data_samples()
        edit_table(root, table, make_edit(root))
        return label_ds(*extra)(ws, mp)
    return setup


def ego_pose_of_first_keyframe(value):
    def make(root):
        sd = json.loads((root / "v1.0-mini" / "sample_data.json").read_text())
        pose = next(r for r in sd if first_keyframe(root)(r))["ego_pose_token"]
        return first("translation", value, lambda r: r["token"] == pose)
    return make


def first_sample_timestamp(delta_us):
    def make(root):
        def edit(rows):
            row = min(rows, key=lambda r: r["timestamp"])
            row["timestamp"] += delta_us
        return edit
    return make


def camera_image_of_size(width, height, declared=None):
    """CAM_FRONT of the first keyframe points at a `width` x `height` JPEG; its record declares `declared` (default 800 x 450)."""
    def setup(ws, mp):
        from PIL import Image

        root = ws.data_samples()
        Image.new("RGB", (width, height), (90, 90, 90)).save(root / "small.jpg")

        def edit(rows):
            row = next(r for r in rows if camera_sd_of(root)(r))
            row["filename"] = "small.jpg"
            if declared:
                row["width"], row["height"] = declared
        edit_table(root, "sample_data", edit)
        return label_ds()(ws, mp)
    return setup


# -- LiDAR files that are not files -----------------------------------------------------------------
def tiny_lidar(make):
    """`info` on the tiny dataset after `make(path)` replaced the first keyframe's LiDAR file."""
    def setup(ws, mp):
        root = ws.tiny()
        sd = json.loads((root / "v1.0-mini" / "sample_data.json").read_text())
        path = root / next(r for r in sd if lidar_key_sd(r))["filename"]
        path.unlink()
        make(path)
        return ["info", TINY, "--dataroot", root, "--json"]
    return setup


def sparse(size):
    def make(path):
        with open(path, "wb") as f:
            f.truncate(size)
    return make


def label_with_lidar(make, command="label"):
    """`label` (or `propose`) of data_samples' first keyframe whose LiDAR file is `make(path)` (in the workspace's copy)."""
    def setup(ws, mp):
        root = ws.data_samples()
        make(root / "lidar.pcd.bin")
        edit_table(root, "sample_data", lambda rows: first("filename", "lidar.pcd.bin", first_keyframe(root))(rows))
        if command == "propose":
            return ["propose", SCENE, "--dataroot", root, "--out", ws.out]
        return label_ds()(ws, mp)
    return setup


# -- PLY teachers ---------------------------------------------------------------------------------
def teacher_ply(change):
    """`distill` of the labeled run with a teacher PLY made by `change(cloud arrays) -> bytes`."""
    def setup(ws, mp):
        from ovrecon.splat.ply import GaussianCloud, write_ply

        run = ws.labeled_run(ws.tmp / "run")
        token = next((run / "boxes").glob("*.json")).stem
        teacher = ws.tmp / "teacher"
        teacher.mkdir()
        (teacher / "metrics.json").write_text(json.dumps({"keyframes": [token]}))
        rng = np.random.default_rng(0)
        n = 6
        arrays = {"means": rng.normal(size=(n, 3)), "quats": rng.normal(size=(n, 4)),
                  "log_scales": rng.normal(size=(n, 3)) - 2, "opacity_logits": rng.normal(size=n),
                  "sh_dc": rng.normal(size=(n, 3))}
        raw = change(arrays)
        if raw is None:
            write_ply(teacher / "gaussians.ply", GaussianCloud(**arrays), sh_degree=0)
        else:
            write_ply(teacher / "gaussians.ply", GaussianCloud(**arrays), sh_degree=0)
            (teacher / "gaussians.ply").write_bytes(raw((teacher / "gaussians.ply").read_bytes()))
        return ["distill", "--train", run, "--teacher", teacher, "--iters", "1", "--out", ws.out]
    return setup


def set_value(name, index, value):
    def change(arrays):
        arrays[name][index] = value
    return change


def edit_header(old: bytes, new: bytes):
    def change(arrays):
        return lambda raw: raw.replace(old, new, 1)
    return change


# -- student checkpoints and model folders -------------------------------------------------------------
def student_config(edit):
    """`predict` with a well-formed student checkpoint whose config `edit` changed."""
    def setup(ws, mp):
        import torch

        from ovrecon.distill.train import CHECKPOINT_FORMAT, DistillConfig

        config = DistillConfig().to_dict()
        edit(config)
        model = ws.tmp / "student"
        model.mkdir()
        torch.save({"format": CHECKPOINT_FORMAT, "step": 1, "config": config, "student": {}, "classes": ["car"],
                    "embeddings": torch.zeros(1, 384), "text": {}}, model / "checkpoint.pt")
        return ["predict", model, SCENE, "--dataroot", ws.data_samples(), "--out", ws.out]
    return setup


def student_field(key, value):
    return lambda config: config["student"].update({key: value})


def model_folder_of_type(model_type, *options):
    """`label` with a model folder whose config.json names `model_type`, given as `options` (+ the folder)."""
    def setup(ws, mp):
        folder = ws.tmp / f"{model_type}-model"
        folder.mkdir()
        (folder / "config.json").write_text(json.dumps({"model_type": model_type, "architectures": ["X"]}))
        return label_ds(*options, folder)(ws, mp)
    return setup


# -- endless or corrupt tables ------------------------------------------------------------------------
def huge_table(table, head: bytes, fill: bytes, total: int = 300 * MB):
    """`info` with `table` replaced by `head` + `fill` repeated to `total` bytes, written in 8 MB pieces."""
    def setup(ws, mp):
        root = ws.tiny()
        piece = fill * (8 * MB // len(fill))
        with open(root / "v1.0-mini" / f"{table}.json", "wb") as f:
            f.write(head)
            for _ in range(total // len(piece)):
                f.write(piece)
        return ["info", "--dataroot", root]
    return setup


# -- options --------------------------------------------------------------------------------------------
def ray_address(address):
    def setup(ws, mp):
        return ["label", "--scenes", "all", "--engine", "ray", "--address", address, "--dataroot", ws.data_samples(),
                "--out", ws.out, "--segmenter", "box"]
    return setup


def out_inside_dataroot(sub):
    def setup(ws, mp):
        root = ws.data_samples()
        return ["label", SCENE, "--dataroot", root, "--out", root / sub, "--segmenter", "box"]
    return setup


def scene_list(path_of):
    def setup(ws, mp):
        return ["label", "--scenes", f"@{path_of(ws)}", "--dataroot", ws.data_samples(), "--out", ws.out,
                "--segmenter", "box"]
    return setup


def secret_list(ws):
    path = ws.tmp / "secrets.txt"
    path.write_text("".join(f"token-{i}-SECRETVALUE-{'x' * 60}\n" for i in range(500)))
    return path


CASES = [
    # 1. camera images that differ from their records
    Hard("camera-image-320x180-declared-800x450", camera_image_of_size(320, 180), 1,
         ("small.jpg", "is 320 x 180 px but its record", "declares 800 x 450"), "none"),
    Hard("camera-image-10x10-declared-320x180", camera_image_of_size(10, 10, (320, 180)), 1,
         ("small.jpg", "is 10 x 10 px", "declares 320 x 180"), "none"),
    Hard("camera-declared-40000x40000", tiny_info(declare_camera_size(40000, 40000), "sample_data"), 1,
         ("sample_data.json", "field 'width'", "image side 40000 px outside [16, 16384]")),
    Hard("camera-declared-8x8", tiny_info(first("height", 8, camera_sd), "sample_data"), 1,
         ("sample_data.json", "field 'height'", "image side 8 px")),
    # 2. absurd or non-finite poses and intrinsics
    Hard("ego-pose-translation-1e308", tiny_info(first("translation", [1e308, 0.0, 0.0]), "ego_pose"), 1,
         ("ego_pose.json", "field 'translation'", "beyond the bound of 1e+07 m")),
    Hard("ego-pose-translation-nan", tiny_table_text("ego_pose", "translation", "[NaN, 0, 0]"), 1,
         ("ego_pose.json", "field 'translation'", "non-finite")),
    Hard("ego-pose-zero-quaternion", tiny_info(first("rotation", [0, 0, 0, 0]), "ego_pose"), 1,
         ("ego_pose.json", "field 'rotation'", "quaternion norm 0")),
    Hard("sensor-mount-1e5-m", tiny_info(first("translation", [1e5, 0, 0]), "calibrated_sensor"), 1,
         ("calibrated_sensor.json", "field 'translation'", "beyond the bound of 1000 m")),
    Hard("label-ego-pose-1e308", label_after("ego_pose", ego_pose_of_first_keyframe([1e308, 0.0, 0.0])), 1,
         ("ego_pose.json", "field 'translation'"), "none"),
    Hard("intrinsic-principal-point-far", tiny_info(first("camera_intrinsic", [[1266, 0, 9e4], [0, 1266, 450], [0, 0, 1]],
                                                          camera_calib), "calibrated_sensor"), 1,
         ("calibrated_sensor.json", "field 'camera_intrinsic'", "principal point")),
    Hard("intrinsic-focal-1e6", tiny_info(first("camera_intrinsic", [[1e6, 0, 800], [0, 1e6, 450], [0, 0, 1]], camera_calib),
                                          "calibrated_sensor"), 1, ("focal lengths must lie in [1, 100000] px",)),
    Hard("annotation-centre-1e308", tiny_info(first("translation", [1e308, 0, 0]), "sample_annotation"), 1,
         ("sample_annotation.json", "field 'translation'", "beyond the bound")),
    Hard("annotation-side-1e5", tiny_info(first("size", [2, 4, 1e5]), "sample_annotation"), 1,
         ("sample_annotation.json", "field 'size'", "must lie in (0, 1000]")),
    # 3. timestamps
    Hard("sample-timestamp-negative", tiny_info(first("timestamp", -5), "sample"), 1,
         ("sample.json", "field 'timestamp'", "not a time between 2000 and 2100")),
    Hard("sample-timestamp-1.5e15", tiny_info(first("timestamp", 1.5e15), "sample"), 1,
         ("sample.json", "field 'timestamp'", "from its LIDAR_TOP keyframe", "at most 0.1 s apart")),
    Hard("sample-timestamps-swapped", tiny_info(swap_first_two_timestamps, "sample"), 1,
         ("sample.json", "field 'timestamp'", "0.500 s from its")),
    Hard("sample-timestamp-10^30-sqlite-overflow", tiny_info(first("timestamp", 10**30), "sample"), 1,
         ("sample.json", "field 'timestamp'", "not a time between 2000 and 2100")),
    Hard("sample-data-timestamp-1e30", tiny_info(first("timestamp", 1e30, lidar_key_sd), "sample_data"), 1,
         ("sample_data.json", "field 'timestamp'")),
    Hard("sweep-after-its-keyframe", tiny_info(sweep_after_keyframe, "sample_data"), 1,
         ("sample_data.json", "field 'timestamp'", "is not before")),
    Hard("label-sample-timestamp-off-by-0.25s", label_after("sample", first_sample_timestamp(250_000)), 1,
         ("sample.json", "at most 0.1 s apart"), "none"),
    # 4. one sensor per channel
    Hard("two-sensors-cam-front", tiny_info(channel_of_sensor("CAM_FRONT_LEFT", "CAM_FRONT"), "sensor"), 1,
         ("sensor.json", "two records of channel CAM_FRONT")),
    Hard("two-cam-front-keyframes", tiny_info(duplicate_camera_keyframe, "sample_data"), 1,
         ("sample_data.json", "two records of channel CAM_FRONT", "second-cam-front")),
    Hard("label-two-sensors-cam-front", label_after("sensor", lambda root: channel_of_sensor("CAM_BACK", "CAM_FRONT")), 1,
         ("sensor.json", "two records of channel CAM_FRONT"), "none"),
    # 5. LiDAR files: sizes before reading, and files that are not files
    Hard("lidar-sparse-2GB", tiny_lidar(sparse(2_000_000_000)), 1, ("LIDAR_TOP", "above the budget of 700,000")),
    Hard("lidar-sparse-20MB", tiny_lidar(sparse(20_000_000)), 1, ("1,000,000 points", "above the budget")),
    Hard("lidar-fifo", tiny_lidar(os.mkfifo), 1, ("LiDAR file is a FIFO (named pipe)",)),
    Hard("lidar-dev-zero", tiny_lidar(lambda p: p.symlink_to("/dev/zero")), 1, ("LiDAR file is a character device",)),
    Hard("lidar-directory", tiny_lidar(lambda p: p.mkdir()), 1, ("LiDAR file is a folder",)),
    Hard("label-lidar-fifo", label_with_lidar(os.mkfifo), 1, ("lidar.pcd.bin", "FIFO"), "none"),
    Hard("label-lidar-sparse-2GB", label_with_lidar(sparse(2_000_000_000)), 1, ("lidar.pcd.bin", "above the budget"), "none"),
    Hard("propose-lidar-dev-zero", label_with_lidar(lambda p: p.symlink_to("/dev/zero"), "propose"), 1,
         ("lidar.pcd.bin", "character device"), "none"),
    # 6. PLY teachers: counts against the file size, values checked, naming the vertex
    Hard("teacher-nan-mean", teacher_ply(set_value("means", 3, np.nan)), 1,
         ("gaussians.ply", "vertex 3", "property 'x' is nan"), "labeled"),
    Hard("teacher-inf-scale", teacher_ply(set_value("log_scales", 2, np.inf)), 1,
         ("gaussians.ply", "vertex 2", "property 'scale_0' is inf"), "labeled"),
    Hard("teacher-zero-quaternion", teacher_ply(set_value("quats", 4, 0.0)), 1,
         ("gaussians.ply", "vertex 4", "quaternion rot_0..rot_3 is zero"), "labeled"),
    Hard("teacher-count-abc", teacher_ply(edit_header(b"vertex 6", b"vertex abc")), 1,
         ("gaussians.ply", "element count must be a non-negative integer"), "labeled"),
    Hard("teacher-count-negative", teacher_ply(edit_header(b"vertex 6", b"vertex -6")), 1,
         ("gaussians.ply", "element count must be a non-negative integer"), "labeled"),
    Hard("teacher-count-1e12", teacher_ply(edit_header(b"vertex 6", b"vertex 1000000000000")), 1,
         ("gaussians.ply", "truncated: 1000000000000 vertices need"), "labeled"),
    Hard("teacher-zero-vertices", teacher_ply(edit_header(b"vertex 6", b"vertex 0")), 1,
         ("gaussians.ply", "0 vertices"), "labeled"),
    Hard("teacher-duplicate-property", teacher_ply(edit_header(b"property float ny", b"property float x")), 1,
         ("gaussians.ply", "duplicate vertex property 'x'"), "labeled"),
    # 7. checkpoint configs bounded and typed before a module is built
    Hard("student-depth-bins-1e7", student_config(student_field("depth_bins", 10_000_000)), 1,
         ("checkpoint.pt", "config: depth_bins: expected 2..256"), "none"),
    Hard("student-image-height-string", student_config(student_field("image_height", "224")), 1,
         ("checkpoint.pt", "image_height: expected an integer"), "none"),
    Hard("student-decoder-channels-1e6", student_config(student_field("decoder_channels", 10**6)), 1,
         ("checkpoint.pt", "decoder_channels: expected 1..1024"), "none"),
    Hard("student-iters-string", student_config(lambda c: c.update(iters="300")), 1,
         ("checkpoint.pt", "iters: expected int"), "none"),
    # 8. model folders of another kind
    Hard("clip-folder-as-sam-model", model_folder_of_type("clip", "--segmenter", "sam", "--sam-model"), 1,
         ("--sam-model", "a 'clip' model folder, not a 'sam' one"), "none"),
    Hard("sam-folder-as-clip-model", model_folder_of_type("sam", "--classifier", "clip", "--clip-model"), 1,
         ("--clip-model", "a 'sam' model folder, not a 'clip' one"), "none"),
    # 9. endless or corrupt tables: bounded time and memory
    Hard("table-300MB-of-NUL", huge_table("sample", b"[", b"\0"), 1, ("sample.json", "begins no JSON value"), within=10),
    Hard("table-300MB-unterminated-string", huge_table("sample", b'[{"token": "', b"abcdefgh"), 1,
         ("sample.json", "no complete JSON value within 16,777,216 characters"), within=10),
    Hard("table-300MB-of-spaces", huge_table("sensor", b"[", b" "), 1, ("sensor.json", "never closed"), within=10),
    Hard("table-row-nested-975", tiny_table_text("ego_pose", "translation", "[" * 975 + "]" * 975), 1,
         ("ego_pose.json", "nested too deeply")),
    Hard("table-row-nested-960", tiny_table_text("sample", "timestamp", "[" * 960 + "]" * 960), 1,
         ("sample.json",)),
    # 10. options
    Hard("ray-address-port-1", ray_address("127.0.0.1:1"), 1, ("--address 127.0.0.1:1", "cannot connect"), "none",
         within=30),
    Hard("ray-address-port-99999", ray_address("localhost:99999"), 1, ("--address localhost:99999", "1..65535"), "none",
         within=30),
    Hard("ray-address-no-port", ray_address("somewhere"), 1, ("--address", "HOST:PORT"), "none", within=30),
    Hard("out-in-dataroot-maps", out_inside_dataroot("maps"), 1, ("dataset's own folder or inside it",), "none"),
    Hard("out-in-dataroot-gt", out_inside_dataroot("gt"), 1, ("inside it",), "none"),
    Hard("out-in-dataroot-samples-cam-front", out_inside_dataroot("samples/CAM_FRONT"), 1, ("inside it",), "none"),
    Hard("out-in-dataroot-index", out_inside_dataroot(".ovrecon-index"), 1, ("inside it",), "none"),
    Hard("out-in-dataroot-new-sub", out_inside_dataroot("runs/new"), 1, ("inside it",), "none"),
    Hard("scenes-at-etc-passwd", scene_list(lambda ws: "/etc/passwd"), 1, ("/etc/passwd", "are no scene"), "none",
         absent=("/bin/bash", "/usr/sbin/nologin", "root:x:0:0:root")),
    Hard("scenes-at-secret-file", scene_list(secret_list), 1, ("secrets.txt", "500 of the 500 name(s)"), "none",
         absent=("SECRETVALUE", "xxxxxxxx")),
]


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_hardened_input(case, tmp_path, request, monkeypatch, tiny_template):
    import test_bad_inputs

    outputs = []
    real_check = test_bad_inputs.check_result

    def check_and_keep(result, *args, **kwargs):
        outputs.append(result.output)
        return real_check(result, *args, **kwargs)

    test_bad_inputs.check_result = check_and_keep  # not monkeypatch: the case runner undoes it before checking
    start = time.perf_counter()
    try:
        run_case(case, tmp_path, request, monkeypatch, tiny_template)
    finally:
        test_bad_inputs.check_result = real_check
        for path in tmp_path.rglob("*.json"):  # pytest keeps the last runs' folders: drop the 300 MB tables
            if not path.is_symlink() and path.is_file() and path.stat().st_size > 100 * MB:
                path.unlink()
    elapsed = time.perf_counter() - start
    for word in case.absent:
        assert word not in outputs[0], f"{word!r} echoed in the message:\n{outputs[0]}"
    if case.within is not None:
        assert elapsed < case.within, f"took {elapsed:.1f} s (bound {case.within} s)"
