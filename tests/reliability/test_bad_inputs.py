"""The bad-input catalogue: each case is an input a hostile or careless user could give, the command
run on it, the exit code and the words the one-line message must hold. `check_result` also checks
that no traceback is shown, that nothing was written outside the output folder and that nothing
half-written is left inside it (docs/reliability.md)."""

from __future__ import annotations

import errno
import json
import os
import pickle
import resource
import struct
import subprocess
import sys
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from support.catalogue import DATA_SAMPLES as DATA_SAMPLES_ROOT
from support.catalogue import SCENE, Workspace, check_result, edit_table, invoke, snapshot

TINY = "scene-0001"


@dataclass(frozen=True)
class Case:
    id: str
    setup: object  # (Workspace, monkeypatch) -> list of CLI arguments
    code: int
    words: tuple
    needs: str = "tiny"  # "tiny" | "labeled" (data_samples labeled once per session) | "none"

    def __repr__(self):
        return self.id


# -- inputs ---------------------------------------------------------------------------------------
def huge_png(path: Path, width: int = 30000, height: int = 30000) -> Path:
    """A valid PNG header announcing width x height pixels, a few dozen bytes long."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))
                     + chunk(b"IDAT", zlib.compress(b"")) + chunk(b"IEND", b""))
    return path


def info_pickle(ws: Workspace, edit=None, content=None) -> Path:
    """An mmdet3d v1.x info pickle of one keyframe (scene name 'infos'), changed by `edit(info)`."""
    info = {"token": "s0", "timestamp": 1.6e9, "ego2global": np.eye(4).tolist(),
            "lidar_points": {"lidar_path": "s0.pcd.bin", "lidar2ego": np.eye(4).tolist()}, "images": {},
            "instances": [{"bbox_3d": [5.0, 1.0, 0.0, 4.0, 2.0, 1.5, 0.0], "bbox_label_3d": 0}]}
    if edit is not None:
        edit(info)
    path = ws.tmp / "infos.pkl"
    data = content if content is not None else {"metainfo": {"categories": {"car": 0}}, "data_list": [info]}
    path.write_bytes(data if isinstance(data, bytes) else pickle.dumps(data))
    return path


def tiny_info(edit_fn=None, table=None, scene=TINY):
    """`ovrecon info SCENE` on the tiny dataset after `edit_fn` changed `table`."""
    def setup(ws, mp):
        root = ws.tiny()
        if edit_fn is not None:
            edit_table(root, table, edit_fn)
        return ["info", scene, "--dataroot", root, "--json"] if scene else ["info", "--dataroot", root, "--json"]
    return setup


def tiny_raw(table, data: bytes, scene=None):
    def setup(ws, mp):
        root = ws.tiny()
        (root / "v1.0-mini" / f"{table}.json").write_bytes(data)
        return ["info", *([scene] if scene else []), "--dataroot", root, "--json"]
    return setup


def first(key, value, where=None):
    """An edit setting rows[0][key] = value (or the first row matching `where`)."""
    def edit(rows):
        row = next(r for r in rows if where is None or where(r))
        if value is KeyError:
            del row[key]
        else:
            row[key] = value
    return edit


def pickle_info(edit=None, content=None):
    def setup(ws, mp):
        return ["info", "infos", "--dataroot", info_pickle(ws, edit, content), "--json"]
    return setup


def label_ds(*extra, samples="0", scene=SCENE):
    """`ovrecon label` of data_samples' first keyframe with the box segmenter, into ws.out."""
    def setup(ws, mp):
        return ["label", scene, "--dataroot", ws.data_samples(), "--out", ws.out, "--segmenter", "box",
                "--samples", samples, *extra]
    return setup


def lidar_calib(row):
    return row["camera_intrinsic"] == []


def camera_calib(row):
    return row["camera_intrinsic"] != []


def camera_sd(row):
    return row["fileformat"] == "jpg"


def lidar_key_sd(row):
    return row["fileformat"] == "pcd" and row["is_key_frame"]


# -- cases with their own setup -------------------------------------------------------------------
def scene_name_escapes(name, with_out):
    def setup(ws, mp):
        root = ws.tiny()
        edit_table(root, "scene", first("name", name))
        return ["label", name, "--dataroot", root, "--segmenter", "box", *(["--out", ws.out] if with_out else [])]
    return setup


def crafted_checkpoint(ws, mp):
    run = ws.labeled_run()
    marker = ws.tmp / "code-ran"

    class Payload:
        def __reduce__(self):
            return (os.mkdir, (str(marker),))

    import torch

    (run / "recon" / "checkpoints").mkdir(parents=True)
    torch.save({"step": 1, "config": {}, "model": {"x": Payload()}}, run / "recon" / "checkpoints" / "last.pt")
    mp.setattr(Workspace, "_marker", marker, raising=False)
    return ["reconstruct", SCENE, "--labels", run, "--dataroot", ws.data_samples(), "--iters", "1",
            "--render-width", "16"]


def crafted_student_checkpoint(ws, mp):
    marker = ws.tmp / "code-ran"

    class Payload:
        def __reduce__(self):
            return (os.mkdir, (str(marker),))

    import torch

    model = ws.tmp / "student"
    model.mkdir()
    torch.save({"format": "ovrecon-student-1", "student": {"x": Payload()}}, model / "checkpoint.pt")
    return ["predict", model, SCENE, "--dataroot", ws.data_samples(), "--out", ws.out]


def truncated_student_checkpoint(ws, mp):
    model = ws.tmp / "student"
    model.mkdir()
    (model / "checkpoint.pt").write_bytes(b"PK\x03\x04 truncated")
    return ["predict", model, SCENE, "--dataroot", ws.data_samples(), "--out", ws.out]


def distill_train_not_a_run(ws, mp):
    (ws.tmp / "empty").mkdir()
    return ["distill", "--train", ws.tmp / "empty", "--iters", "1", "--out", ws.out]


def truncated_checkpoint(ws, mp):
    run = ws.labeled_run()
    (run / "recon" / "checkpoints").mkdir(parents=True)
    import torch

    path = run / "recon" / "checkpoints" / "last.pt"
    torch.save({"step": 1, "config": {}, "model": {"w": torch.zeros(100)}}, path)
    path.write_bytes(path.read_bytes()[:200])
    return ["reconstruct", SCENE, "--labels", run, "--dataroot", ws.data_samples(), "--iters", "1",
            "--render-width", "16"]


def corrupt_mask(ws, mp):
    run = ws.labeled_run()
    mask = next((run / "masks").rglob("*.png"))
    mask.write_bytes(b"\x89PNG\r\n\x1a\n" + b"garbage" * 10)
    return ["reconstruct", SCENE, "--labels", run, "--dataroot", ws.data_samples(), "--iters", "1",
            "--render-width", "16"]


def symlinked_boxes(ws, mp):
    elsewhere = ws.tmp / "elsewhere"
    elsewhere.mkdir()
    ws.out.mkdir()
    (ws.out / "boxes").symlink_to(elsewhere)
    return label_ds()(ws, mp)


def out_under_a_file(ws, mp):
    (ws.tmp / "afile").write_text("x")
    return ["label", SCENE, "--dataroot", ws.data_samples(), "--out", ws.tmp / "afile" / "sub", "--segmenter", "box"]


def out_is_a_file(ws, mp):
    ws.out.write_text("x")  # the output "folder" is this file: it must stay as it is
    return label_ds()(ws, mp)


def read_only_out(ws, mp):
    # As root, chmod does not stop writes; a non-root user's read-only folder makes mkstemp fail so.
    import tempfile

    def refuse(*a, **k):
        raise PermissionError(errno.EACCES, "Permission denied")

    args = label_ds()(ws, mp)
    from ovrecon.dataset import open_dataset

    open_dataset(ws.data_samples())  # the scene index exists already; only the run directory is read-only
    mp.setattr(tempfile, "mkstemp", refuse)
    return args


def disk_full_during_label(ws, mp):
    real = os.fsync

    def fsync(fd):
        if "/masks/" in os.readlink(f"/proc/self/fd/{fd}"):  # proposals fit, the keyframe's first mask does not
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(fd)

    mp.setattr(os, "fsync", fsync)
    return label_ds()(ws, mp)


def disk_full_during_index(ws, mp):
    import sqlite3

    import ovrecon.dataset.index as index

    def full(*a, **k):
        raise sqlite3.OperationalError("database or disk is full")

    mp.setattr(index, "_insert", full)
    return ["info", "--dataroot", ws.tiny()]


def index_folders_are_files(ws, mp):
    root = ws.tiny()
    (root / ".ovrecon-index").write_text("not a folder")
    cache = ws.tmp / "cache"
    cache.write_text("not a folder either")
    mp.setenv("XDG_CACHE_HOME", str(cache))
    return ["info", "--dataroot", root]


def version_dir_unreadable(ws, mp):
    # Root reads any folder; a non-root user's unreadable version folder makes stat fail with EACCES.
    from pathlib import Path as P

    root = ws.tiny()
    real = P.is_file

    def is_file(self):
        if self.parent.name == "v1.0-mini":
            raise PermissionError(errno.EACCES, "Permission denied", str(self))
        return real(self)

    mp.setattr(P, "is_file", is_file)
    return ["info", "--dataroot", root]


def lock_held(ws, mp):
    """A second writer: another process holds the run directory's lock."""
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys, time\nfrom ovrecon.lock import locked\n"
        "with locked(sys.argv[1]):\n    print('locked', flush=True)\n    time.sleep(60)\n"), str(ws.out)],
        stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "locked"
    mp.setattr(Workspace, "_holder", holder, raising=False)
    return label_ds()(ws, mp)


def evaluate_missing_boxes(ws, mp):
    run = ws.labeled_run()
    manifest = json.loads((run / "manifest.json").read_text())
    manifest["stages"]["label"]["total"] = 3  # as after labeling 3 keyframes ...
    (run / "manifest.json").write_text(json.dumps(manifest))
    proposals = next((run / "proposals").glob("*.json"))
    for token in ("gone-1", "gone-2"):  # ... of which two boxes files were deleted
        (run / "proposals" / f"{token}.json").write_text(proposals.read_text())
    return ["evaluate", run, "--gt", ws.data_samples()]


def evaluate_corrupt_boxes(ws, mp):
    run = ws.labeled_run()
    next((run / "boxes").glob("*.json")).write_text('{"sample_token": "x", "boxes": [1, 2')
    return ["evaluate", run, "--gt", ws.data_samples()]


def evaluate_boxes_not_objects(ws, mp):
    run = ws.labeled_run()
    next((run / "boxes").glob("*.json")).write_text('{"sample_token": "x", "boxes": [1, 2]}')
    return ["evaluate", run, "--gt", ws.data_samples()]


def evaluate_corrupt_manifest(ws, mp):
    run = ws.labeled_run()
    (run / "manifest.json").write_text("[" * 100_000)
    return ["evaluate", run, "--gt", ws.data_samples()]


def yaml_code_in_option(ws, mp):
    marker = ws.tmp / "code-ran"
    return label_ds("--segmenter-option", f"k=!!python/object/apply:os.mkdir ['{marker}']")(ws, mp)


def bad_vocab(ws, mp):
    vocab = ws.tmp / "vocab.yaml"
    vocab.write_text("classes: [unclosed\n")
    return label_ds("--vocab", vocab)(ws, mp)


def cluster_config_not_numeric(ws, mp):
    config = ws.tmp / "cluster.yaml"
    config.write_text("dbscan_eps: wide\n")
    return ["propose", SCENE, "--dataroot", ws.data_samples(), "--config", config, "--out", ws.out]


def out_is_dataroot(sub):
    def setup(ws, mp):
        root = ws.data_samples()
        return ["label", SCENE, "--dataroot", root, "--out", root / sub if sub else root, "--segmenter", "box"]
    return setup


class _Reduce:
    """Pickles as the `__reduce__` tuple it is given: how a crafted pickle is written."""

    def __init__(self, *reduce):
        self.reduce = reduce

    def __reduce__(self):
        return self.reduce


def _crafted_pickles() -> dict:
    from numpy._core.multiarray import _reconstruct

    state = list(np.dtype([("a", "O")]).__reduce__()[2])
    state[-1] = 0  # flags 0 around an 'O' field: raw bytes would be read as object pointers
    flags0 = _Reduce(np.dtype, ("V8", False, True), tuple(state))
    objects = _Reduce(np.dtype, ("O8", False, True), (3, "|", None, None, None, -1, -1, 63))
    floats = _Reduce(np.dtype, ("f8", False, True), (3, "<", None, None, None, -1, -1, 0))

    def array(dtype, shape, raw):
        return _Reduce(_reconstruct, (np.ndarray, (0,), b"b"), (1, shape, dtype, False, raw))

    return {name: pickle.dumps({"data_list": [], "x": obj}, protocol=2) for name, obj in {
        "dtype-object-field-flags-0": array(flags0, (16,), b"A" * 128),
        "object-array-1e9": array(objects, (10**9,), []),
        "float-array-1.5e9": array(floats, (1_500_000_000,), b""),
    }.items()}


CRAFTED_PICKLES = _crafted_pickles()


def pickle_bytes(text: bytes):
    def setup(ws, mp):
        return ["info", "--dataroot", info_pickle(ws, content=text)]
    return setup


def pickle_huge_image(ws, mp):
    huge_png(ws.tmp / "big.png")

    def edit(info):
        info["images"] = {"CAM_FRONT": {"img_path": "big.png", "lidar2cam": np.eye(4).tolist(),
                                        "cam2ego": np.eye(4).tolist(), "cam2img": np.eye(3).tolist()}}
    return ["info", "infos", "--dataroot", info_pickle(ws, edit), "--json"]


def many_tokens(length):
    def edit(rows):
        rows[0]["token"] = "t" * length
    return edit


def long_token(ws, mp):
    root = ws.tiny()
    tables = {t: json.loads((root / "v1.0-mini" / f"{t}.json").read_text()) for t in ("sample", "sample_data", "sample_annotation")}
    old = tables["sample"][0]["token"]
    new = "a" * 300
    tables["sample"][0]["token"] = new
    for table in ("sample_data", "sample_annotation"):
        for r in tables[table]:
            if r["sample_token"] == old:
                r["sample_token"] = new
    for t, rows in tables.items():
        (root / "v1.0-mini" / f"{t}.json").write_text(json.dumps(rows))
    return ["label", TINY, "--dataroot", root, "--out", ws.out, "--segmenter", "box"]


def escaping_channel(ws, mp):
    root = ws.tiny()
    edit_table(root, "sensor", first("channel", "../../CAM", where=lambda r: r["channel"] == "CAM_FRONT"))
    return ["label", TINY, "--dataroot", root, "--out", ws.out, "--segmenter", "box"]


def huge_camera_image(ws, mp):
    """Checked from its header before the first write (Pillow's guard is off once the nuScenes devkit is imported)."""
    root = ws.data_samples()
    huge_png(root / "huge.png")
    edit_table(root, "sample_data", first("filename", "huge.png", camera_sd_of(root)))
    return label_ds()(ws, mp)


def camera_sd_of(root):
    """A matcher for the CAM_FRONT keyframe row of data_samples' first sample."""
    sample = json.loads((root / "v1.0-mini" / "sample.json").read_text())
    first_sample = min(sample, key=lambda r: r["timestamp"])["token"]
    return lambda r: r["sample_token"] == first_sample and "CAM_FRONT/" in r["filename"] and r["is_key_frame"]


def boxes_results(value):
    """--boxes: a nuScenes results file whose first sample maps to `value`."""
    def make(ws, mp):
        from ovrecon.dataset import open_dataset

        token = open_dataset(ws.data_samples()).scene(SCENE).samples[0].token
        boxes = ws.tmp / "boxes.json"
        boxes.write_text(json.dumps({"results": {token: value}}))
        return ["propose", SCENE, "--dataroot", ws.data_samples(), "--boxes", boxes, "--out", ws.out]
    return make


boxes_results_not_a_list = boxes_results(5)


def prev_to_itself(rows):
    for row in rows:
        if lidar_key_sd(row):
            row["prev"] = row["token"]


def stale_run_of_other_scene(ws, mp):
    ws.out.mkdir()
    (ws.out / "manifest.json").write_text(json.dumps({"scene": "scene-0999"}))
    return label_ds()(ws, mp)


CASES = [
    # 1. code execution from a run directory
    Case("checkpoint-crafted-pickle", crafted_checkpoint, 1, ("last.pt", "refused", "weights_only=True"), "labeled"),
    Case("checkpoint-truncated", truncated_checkpoint, 1, ("last.pt", "unreadable checkpoint"), "labeled"),
    Case("student-checkpoint-crafted-pickle", crafted_student_checkpoint, 1,
         ("checkpoint.pt", "refused", "weights_only=True"), "none"),
    Case("student-checkpoint-truncated", truncated_student_checkpoint, 1, ("checkpoint.pt", "unreadable checkpoint"), "none"),
    Case("distill-train-not-a-run", distill_train_not_a_run, 2, ("not an `ovrecon label` run",), "none"),
    Case("yaml-python-object-option", yaml_code_in_option, 2, ("--segmenter-option", "not a plain value"), "none"),
    Case("pickle-forbidden-class", pickle_bytes(b"cos\nsystem\n(S'true'\ntR."), 1, ("forbidden class os.system",), "none"),
    # 2. writes outside the output directory
    Case("scene-name-dotdot-default-out", scene_name_escapes("../../X", False), 1,
         ("scene name '../../X' is not usable as a file name",)),
    Case("scene-name-dotdot-with-out", scene_name_escapes("../../X", True), 1, ("scene name '../../X'",)),
    Case("scene-name-absolute", scene_name_escapes("/tmp/ovrecon-escape", True), 1, ("scene name '/tmp/ovrecon-escape'",)),
    Case("sample-token-too-long", long_token, 1, ("too long for a file name",)),
    Case("camera-channel-dotdot", escaping_channel, 1, ("camera channel '../../CAM'",)),
    Case("filename-leaves-dataroot", tiny_info(first("filename", "../../etc/passwd", lidar_key_sd), "sample_data"), 1,
         ("sample_data.json", "field 'filename'", "leaves the dataroot")),
    Case("symlinked-boxes-folder", symlinked_boxes, 1, ("boxes is a symbolic link",), "none"),
    Case("out-empty", lambda ws, mp: ["label", SCENE, "--dataroot", ws.data_samples(), "--out", ""], 2,
         ("--out", "empty path"), "none"),
    Case("out-is-dataroot", out_is_dataroot(""), 1, ("dataset's own folder",), "none"),
    Case("out-is-table-folder", out_is_dataroot("v1.0-mini"), 1, ("dataset's own folder",), "none"),
    Case("out-under-a-file", out_under_a_file, 1, ("is a file, not a folder",), "none"),
    Case("out-is-a-file", out_is_a_file, 1, ("exists and is not a folder",), "none"),
    # 3. memory
    Case("samples-huge-range", label_ds(samples="0-3000000000"), 1, ("has 10 keyframes; no index 3000000000",), "none"),
    Case("pickle-bytearray-1.5e9", pickle_bytes(b"cbuiltins\nbytearray\n(I1500000000\ntR."), 1,
         ("forbidden class builtins.bytearray",), "none"),
    Case("pickle-set-of-range-1e10", pickle_bytes(b"cbuiltins\nset\n(cbuiltins\nrange\n(I10000000000\ntRtR."), 1,
         ("forbidden class builtins.range",), "none"),
    Case("pickle-dtype-object-field-flags-0", pickle_bytes(CRAFTED_PICKLES["dtype-object-field-flags-0"]), 1,
         ("asks for dtype 'V8'",), "none"),
    Case("pickle-object-array-1e9", pickle_bytes(CRAFTED_PICKLES["object-array-1e9"]), 1, ("asks for dtype 'O8'",), "none"),
    Case("pickle-uninitialised-float-array-1.5e9", pickle_bytes(CRAFTED_PICKLES["float-array-1.5e9"]), 1,
         ("needs 1.2e+10 bytes",), "none"),
    Case("pickle-binbytes8-1TB", pickle_bytes(b"\x80\x04\x8e" + (10**12).to_bytes(8, "little") + b"ab."), 1,
         ("not a readable pickle",), "none"),
    Case("pickle-memo-index-2^31", pickle_bytes(b"\x80\x04Nr" + (2**31).to_bytes(4, "little") + b"."), 1,
         ("memo index",), "none"),
    Case("pickle-list-3e5-deep", pickle_bytes(b"\x80\x04" + b"]" * 300_000 + b"a" * 299_999 + b"."), 1,
         ("nests deeper than 64 levels",), "none"),
    Case("image-30000x30000", pickle_huge_image, 1, ("big.png", "camera image", "above the limit of 64,000,000 pixels"), "none"),
    # 4. malformed tables: one line naming the file and the field
    Case("timestamp-string", tiny_info(first("timestamp", "noon"), "sample"), 1, ("sample.json", "field 'timestamp'")),
    Case("width-string", tiny_info(first("width", "wide", camera_sd), "sample_data"), 1, ("sample_data.json", "field 'width'")),
    Case("visibility-out-of-range", tiny_info(first("visibility_token", "9"), "sample_annotation"), 1,
         ("sample_annotation.json", "field 'visibility_token'")),
    Case("visibility-a-list", tiny_info(first("visibility_token", [1]), "sample_annotation"), 1,
         ("field 'visibility_token'",)),
    Case("nbr-samples-string", tiny_info(first("nbr_samples", "three"), "scene", scene=None), 1,
         ("scene.json", "field 'nbr_samples'")),
    Case("nbr-samples-wrong", tiny_info(first("nbr_samples", 7), "scene"), 1, ("field 'nbr_samples'", "holds 3 samples")),
    Case("is-key-frame-string", tiny_info(first("is_key_frame", "yes"), "sample_data"), 1, ("field 'is_key_frame'",)),
    Case("missing-filename", tiny_info(first("filename", KeyError, lidar_key_sd), "sample_data"), 1,
         ("sample_data.json", "missing field 'filename'")),
    Case("missing-translation", tiny_info(first("translation", KeyError), "sample_annotation"), 1,
         ("sample_annotation.json", "missing field 'translation'")),
    Case("dangling-category", tiny_info(first("category_token", "nope"), "instance"), 1,
         ("instance.json", "field 'category_token'", "not found in category.json")),
    Case("dangling-attribute", tiny_info(first("attribute_tokens", ["nope"], lambda r: r["attribute_tokens"]),
                                         "sample_annotation"), 1, ("field 'attribute_tokens'", "not found in attribute.json")),
    Case("dangling-calibrated-sensor", tiny_info(first("calibrated_sensor_token", "nope"), "sample_data"), 1,
         ("field 'calibrated_sensor_token'", "not found in calibrated_sensor.json")),
    Case("dangling-sensor", tiny_info(first("sensor_token", "nope"), "calibrated_sensor"), 1,
         ("field 'sensor_token'", "not found in sensor.json")),
    Case("dangling-ego-pose", tiny_info(first("ego_pose_token", "nope", lidar_key_sd), "sample_data"), 1,
         ("ego_pose.json", "no row with token 'nope'")),
    Case("rotation-nan", tiny_info(first("rotation", [float("nan"), 0, 0, 0]), "ego_pose"), 1, ("ego_pose.json",)),
    Case("focal-1e-300", tiny_info(first("camera_intrinsic", [[1e-300, 0, 800], [0, 1e-300, 450], [0, 0, 1]], camera_calib),
                                   "calibrated_sensor"), 1, ("field 'camera_intrinsic'", "focal lengths must lie in")),
    Case("focal-1e300", tiny_info(first("camera_intrinsic", [[1e300, 0, 800], [0, 1e300, 450], [0, 0, 1]], camera_calib),
                                  "calibrated_sensor"), 1, ("focal lengths must lie in",)),
    Case("intrinsic-not-3x3", tiny_info(first("camera_intrinsic", [[1, 2], [3, 4]], camera_calib), "calibrated_sensor"), 1,
         ("field 'camera_intrinsic'",)),
    Case("table-utf16", tiny_raw("sensor", json.dumps([{"token": "x"}]).encode("utf-16")), 1, ("sensor.json", "not UTF-8")),
    Case("table-binary", tiny_raw("sensor", bytes(range(256)) * 4), 1, ("sensor.json",)),
    Case("table-nested-100k", tiny_raw("sensor", b"[" + b"[" * 100_000 + b"]" * 100_001), 1,
         ("sensor.json", "nested too deeply")),
    Case("table-not-an-array", tiny_raw("sensor", b'{"token": "x"}'), 1, ("sensor.json", "not a JSON array")),
    Case("table-truncated", tiny_raw("sensor", b'[{"token": "x"}, {"tok'), 1, ("sensor.json", "invalid JSON")),
    Case("table-never-closed", tiny_raw("sensor", b'[{"token": "x"}, '), 1, ("sensor.json", "truncated JSON")),
    Case("table-integer-5000-digits", tiny_raw("sensor", b'[{"token": "x", "n": ' + b"9" * 5000 + b"}]"), 1,
         ("sensor.json", "invalid JSON")),
    Case("table-row-not-object", tiny_raw("sensor", b"[1, 2]"), 1, ("sensor.json", "row 0 is not an object")),
    Case("table-duplicate-token", tiny_raw("sensor", b'[{"token": "x"}, {"token": "x"}]'), 1,
         ("sensor.json", "duplicate token")),
    Case("table-missing", lambda ws, mp: (os.unlink(ws.tiny() / "v1.0-mini" / "sensor.json"),
                                          ["info", "--dataroot", ws.tiny()])[1], 1, ("missing nuScenes table",)),
    Case("sensor-channel-missing", tiny_info(first("channel", KeyError), "sensor"), 1, ("sensor.json", "missing field 'channel'")),
    Case("index-disk-full", disk_full_during_index, 1, ("cannot build the scene index", "database or disk is full")),
    Case("index-folders-are-files", index_folders_are_files, 1, ("no writable folder for the scene index",)),
    Case("version-dir-unreadable", version_dir_unreadable, 1, ("Permission denied",)),
    # 4. malformed pickles
    Case("pickle-not-a-pickle", pickle_bytes(b"\x00\x01garbage"), 1, ("not a readable pickle",), "none"),
    Case("pickle-not-a-dict", pickle_info(content=[1, 2, 3]), 1, ("expected 'data_list' (v1.x) or 'infos' (v0.x), got list",),
         "none"),
    Case("pickle-data-list-not-list", pickle_info(content={"data_list": {"a": 1}}), 1,
         ("data_list: expected a list",), "none"),
    Case("pickle-info-not-dict", pickle_info(content={"data_list": [1]}), 1, ("data_list[0]: expected a dict",), "none"),
    Case("pickle-missing-timestamp", pickle_info(lambda i: i.pop("timestamp")), 1,
         ("data_list[0]: missing 'timestamp'",), "none"),
    Case("pickle-timestamp-string", pickle_info(lambda i: i.update(timestamp="noon")), 1,
         ("data_list[0]: timestamp: expected a number",), "none"),
    Case("pickle-label-string", pickle_info(lambda i: i["instances"][0].update(bbox_label_3d="car")), 1,
         ("infos.pkl", "data_list[0]", "malformed value"), "none"),
    Case("pickle-missing-ego2global", pickle_info(lambda i: i.pop("ego2global")), 1,
         ("data_list[0]: missing key 'ego2global'",), "none"),
    Case("pickle-box-wrong-length", pickle_info(lambda i: i["instances"][0].update(bbox_3d=[1, 2])), 1,
         ("data_list[0]",), "none"),
    Case("pickle-matrix-not-4x4", pickle_info(lambda i: i.update(ego2global=[[1, 2]])), 1,
         ("ego2global",), "none"),
    Case("pickle-categories-not-ints", pickle_info(content={"metainfo": {"categories": {"car": "zero"}}, "data_list": []}),
         1, ("metainfo.categories",), "none"),
    # 4. run directories and options
    Case("corrupt-mask-png", corrupt_mask, 1, ("unreadable instance mask",), "labeled"),
    Case("evaluate-corrupt-boxes", evaluate_corrupt_boxes, 1, ("boxes", "invalid JSON"), "labeled"),
    Case("evaluate-boxes-not-objects", evaluate_boxes_not_objects, 1, ("box 0: expected an object",), "labeled"),
    Case("evaluate-manifest-nested", evaluate_corrupt_manifest, 1, ("manifest.json", "invalid JSON"), "labeled"),
    Case("cluster-config-not-numeric", cluster_config_not_numeric, 1, ("dbscan_eps: expected float", "'wide'"), "none"),
    Case("vocab-invalid-yaml", bad_vocab, 1, ("vocab.yaml",), "none"),
    Case("segmenter-option-unknown", label_ds("--segmenter-option", "nonsense=3"), 1, ("nonsense",), "none"),
    Case("read-only-out", read_only_out, 1, ("cannot write", "Permission denied"), "none"),
    Case("disk-full-during-label", disk_full_during_label, 1, ("cannot write", "No space left on device"), "none"),
    Case("run-of-another-scene", stale_run_of_other_scene, 1, ("holds scene 'scene-0999'",), "none"),
    Case("camera-image-30000x30000-in-label", huge_camera_image, 1, ("huge.png", "above the limit of 64,000,000"), "none"),
    Case("boxes-results-not-a-list", boxes_results_not_a_list, 1, ("boxes.json", "expected a list of results, got int"), "none"),
    Case("boxes-records-not-objects", boxes_results([1, "car"]), 1, ("boxes.json", "result 0: expected an object, got int"),
         "none"),
    Case("boxes-in-another-frame", boxes_results([{"translation": [3.0, 1.0, 1.0], "size": [2, 4, 1.5],
                                                    "rotation": [1, 0, 0, 0]}] * 3), 1,
         ("boxes.json", "from the ego after conversion", "another frame"), "none"),
    # 5. silent wrong results
    Case("dangling-scene-token", tiny_info(first("scene_token", "nope"), "sample", scene=None), 1,
         ("sample.json", "field 'scene_token'", "belongs to no scene")),
    Case("prev-points-at-itself", tiny_info(prev_to_itself, "sample_data"), 1, ("field 'prev'", "loops back")),
    Case("evaluate-deleted-boxes-file", evaluate_missing_boxes, 1, ("2 of 3 labeled keyframe(s) have no boxes/ file",),
         "labeled"),
    Case("samples-reversed-range", label_ds(samples="5-2"), 1, ("range 5-2 is empty",), "none"),
    Case("samples-unknown-token", label_ds(samples="nope"), 1, ("has no sample 'nope'",), "none"),
    # 6. a second writer
    Case("run-directory-locked", lock_held, 1, ("in use by another ovrecon process (pid ",), "none"),
]


# Cases that fail after some whole files were written (a full disk), by design.
PARTIAL = {"disk-full-during-label"}


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case, tmp_path, request, monkeypatch, tiny_template):
    ws = Workspace(tmp_path, template=tiny_template)
    if case.needs == "labeled":
        ws.labeled = request.getfixturevalue("labeled_template")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    ws.allowed.append(tmp_path / "cache")
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    args = case.setup(ws, monkeypatch)
    before = snapshot(tmp_path, [ws.out, *ws.allowed])
    out_before = snapshot(ws.out, []) if ws.out.is_dir() else {}
    out_existed = ws.out.exists()
    try:
        result = invoke(args, ws.work)
    finally:
        holder = getattr(Workspace, "_holder", None)
        if holder is not None:
            holder.kill()
            holder.wait()
    monkeypatch.undo()
    check_result(result, case.code, case.words, ws, before, out_before)
    assert not (tmp_path / "code-ran").exists(), "code from the input ran"
    assert not (ws.work / "runs").exists() or not any((ws.work / "runs").rglob("*")), "a default run was written"
    grown_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss_before) / 1024
    assert grown_mb < 400, f"peak memory grew by {grown_mb:.0f} MB"
    if case.code and not out_existed and case.id not in PARTIAL:  # refused before the first write
        assert not ws.out.exists(), sorted(p.name for p in ws.out.rglob("*"))
    if case.id == "run-directory-locked":
        assert str(holder.pid) in result.output
    if case.id == "symlinked-boxes-folder":
        assert not any((tmp_path / "elsewhere").iterdir())
    if case.id == "disk-full-during-label":  # the manifest says what happened, not "running"
        stage = json.loads((ws.out / "manifest.json").read_text())["stages"]["label"]
        assert stage["status"] == "failed" and "No space left on device" in stage["error"]
    if case.id == "out-is-a-file":
        assert ws.out.read_text() == "x"


def test_verbose_shows_the_traceback_of_an_unforeseen_error(tmp_path, monkeypatch):
    """-v never hides the traceback: the last-resort handler lets the exception through."""
    import ovrecon.dataset as opening

    def broken(*a, **k):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(opening, "open_dataset", broken)
    quiet = invoke(["info"], tmp_path)
    assert quiet.exit_code == 1 and "Error: ZeroDivisionError: a bug (run with -v for the traceback)" in quiet.stderr
    loud = invoke(["-v", "info"], tmp_path)
    assert isinstance(loud.exception, ZeroDivisionError)
    monkeypatch.undo()
    ovrecon_error = invoke(["-v", "info", "--dataroot", tmp_path], tmp_path)
    assert type(ovrecon_error.exception).__name__ == "DatasetError"


def test_a_closed_stdout_ends_quietly(tmp_path):
    """`ovrecon info | head -0`: no traceback and no 'Error:' line when the reader goes away."""
    proc = subprocess.run(f"'{sys.executable}' -m ovrecon.cli.main info --dataroot '{DATA_SAMPLES_ROOT}' --json | head -c 0",
                          shell=True, capture_output=True, text=True, cwd=tmp_path)
    assert "Traceback" not in proc.stderr and "Error" not in proc.stderr
