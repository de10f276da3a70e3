"""Generated inputs for the readers: whatever a nuScenes table or an mmdet3d info pickle holds, opening
it gives scenes and samples or an `OvreconError`, never another exception."""

from __future__ import annotations

import json
import pickle
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ovrecon.dataset import open_dataset
from ovrecon.dataset.mmdet3d import load_info_pickle
from ovrecon.errors import OvreconError

TABLES = ("scene", "sample", "sample_data", "ego_pose", "calibrated_sensor", "sensor", "sample_annotation",
          "instance", "category", "attribute")
json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=12),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)
FUZZ = settings(max_examples=int(__import__("os").environ.get("OVRECON_FUZZ_EXAMPLES", 60)), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                       HealthCheck.too_slow])


def open_everything(root) -> int:
    """Open every scene and every sample's files the readers resolve; return the sample count."""
    dataset = open_dataset(root)
    count = 0
    for summary in dataset.scenes():
        scene = dataset.scene(summary.name)
        count += len(scene.samples)
    return count


@pytest.fixture(scope="module")
def tiny_tables(tmp_path_factory):
    from support.tiny_nuscenes import write_tiny_nuscenes

    root = write_tiny_nuscenes(tmp_path_factory.mktemp("fuzz-tiny") / "data")
    return root, {t: json.loads((root / "v1.0-mini" / f"{t}.json").read_text()) for t in TABLES}


def _with_tables(template: Path, tables: dict, write) -> int:
    with tempfile.TemporaryDirectory(prefix="ovrecon-fuzz-") as tmp:
        root = Path(tmp) / "data"
        shutil.copytree(template, root, ignore=shutil.ignore_patterns(".ovrecon-index", "samples", "sweeps"))
        for name in ("samples", "sweeps"):
            (root / name).symlink_to(template / name)
        write(root / "v1.0-mini")
        try:
            return open_everything(root)
        except OvreconError:
            return -1


@FUZZ
@given(table=st.sampled_from(TABLES), row=st.integers(0, 50), key=st.text(max_size=6) | st.sampled_from(
    ["token", "timestamp", "name", "scene_token", "sample_token", "prev", "filename", "width", "height",
     "is_key_frame", "camera_intrinsic", "rotation", "translation", "size", "visibility_token", "nbr_samples",
     "first_sample_token", "calibrated_sensor_token", "sensor_token", "ego_pose_token", "channel",
     "category_token", "attribute_tokens", "instance_token", "num_lidar_pts"]),
       value=json_values, delete=st.booleans())
def test_any_field_value_gives_scenes_or_an_ovrecon_error(tiny_tables, table, row, key, value, delete):
    template, tables = tiny_tables
    rows = json.loads(json.dumps(tables[table]))
    target = rows[row % len(rows)]
    if delete:
        target.pop(key, None)
    else:
        target[key] = value

    def write(vdir):
        (vdir / f"{table}.json").write_text(json.dumps(rows))

    _with_tables(template, tables, write)


@FUZZ
@given(table=st.sampled_from(TABLES), content=st.binary(max_size=200) | json_values.map(
    lambda v: json.dumps(v).encode()))
def test_any_table_content_gives_scenes_or_an_ovrecon_error(tiny_tables, table, content):
    template, tables = tiny_tables
    _with_tables(template, tables, lambda vdir: (vdir / f"{table}.json").write_bytes(content))


# -- mmdet3d info pickles ---------------------------------------------------------------------------
matrices = st.sampled_from([np.eye(4).tolist(), np.eye(4), np.eye(3).tolist(), [[1, 2]], "eye", None]) | json_values
info_entries = st.fixed_dictionaries(
    {"token": st.text(max_size=8) | st.integers(), "timestamp": st.floats(0, 2e15) | json_values,
     "ego2global": matrices, "lidar_points": st.fixed_dictionaries({"lidar_path": st.text(max_size=8) | json_values,
                                                                    "lidar2ego": matrices}) | json_values},
    optional={"instances": st.lists(st.fixed_dictionaries({"bbox_3d": json_values | st.lists(st.floats(), max_size=8),
                                                            "bbox_label_3d": json_values}), max_size=3),
              "images": st.dictionaries(st.sampled_from(["CAM_FRONT", "../x"]), json_values, max_size=2),
              "lidar_sweeps": json_values, "scene_token": json_values})
pickles = st.fixed_dictionaries({"data_list": st.lists(info_entries, max_size=3) | json_values},
                                optional={"metainfo": json_values | st.just({"categories": {"car": 0}})}) | json_values


@FUZZ
@given(content=pickles)
def test_any_info_pickle_gives_scenes_or_an_ovrecon_error(content):
    with tempfile.TemporaryDirectory(prefix="ovrecon-fuzz-") as tmp:
        path = Path(tmp) / "infos.pkl"
        path.write_bytes(pickle.dumps(content))
        try:
            open_everything(path)
        except OvreconError:
            pass


@FUZZ
@given(data=st.binary(max_size=300))
def test_any_pickle_bytes_load_or_raise_an_ovrecon_error(data):
    with tempfile.TemporaryDirectory(prefix="ovrecon-fuzz-") as tmp:
        path = Path(tmp) / "infos.pkl"
        path.write_bytes(b"\x80\x04" + data)
        try:
            load_info_pickle(path)
        except OvreconError:
            pass


def test_the_unchanged_tables_open(tiny_tables):
    """The fuzzed copies start from a dataset that opens (so a mutation, not the copy, makes any error)."""
    template, tables = tiny_tables
    assert _with_tables(template, tables, lambda vdir: None) == 3


def _valid_v0_pickle() -> bytes:
    """A one-keyframe v0.x info pickle with numpy arrays, as BEVDet-style converters write it (protocol 2)."""
    import numpy as np

    q = [1.0, 0.0, 0.0, 0.0]
    cam = {"data_path": "samples/CAM_FRONT/a.jpg", "type": "CAM_FRONT", "sensor2ego_translation": [1.7, 0.0, 1.5],
           "sensor2ego_rotation": [0.5, -0.5, 0.5, -0.5], "ego2global_translation": [600.0, 1600.0, 0.0],
           "ego2global_rotation": q, "timestamp": 1_533_151_612_362_404,
           "cam_intrinsic": np.array([[1266.0, 0.0, 816.0], [0.0, 1266.0, 491.0], [0.0, 0.0, 1.0]])}
    info = {"token": "t0", "timestamp": 1_533_151_612_397_179, "lidar_path": "samples/LIDAR_TOP/log__LIDAR_TOP__1.pcd.bin",
            "lidar2ego_translation": [1.0, 0.0, 1.8], "lidar2ego_rotation": q, "ego2global_translation": [600.0, 1600.0, 0.0],
            "ego2global_rotation": q, "sweeps": [], "cams": {"CAM_FRONT": cam},
            "gt_boxes": np.array([[10.0, 0.0, 0.0, 2.0, 4.0, 1.5, 0.0], [5.0, 3.0, 0.0, 0.6, 0.7, 1.8, 1.0]]),
            "gt_names": np.array(["car", "pedestrian"]), "gt_velocity": np.zeros((2, 2)),
            "num_lidar_pts": np.array([50, 12]), "valid_flag": np.array([True, True])}
    return pickle.dumps({"infos": [info], "metadata": {"version": "v1.0-mini"}}, protocol=2)


VALID_V0 = _valid_v0_pickle()


@FUZZ
@given(flips=st.lists(st.tuples(st.integers(0, len(VALID_V0) - 1), st.integers(0, 255)), min_size=1, max_size=8),
       cut=st.none() | st.integers(1, len(VALID_V0)))
def test_mutated_v0_info_pickles_load_or_raise_an_ovrecon_error(flips, cut):
    """Bytes of a valid v0.x pickle flipped or cut: a scene, or one OvreconError; never a crash or another error."""
    data = bytearray(VALID_V0)
    for position, value in flips:
        data[position] = value
    with tempfile.TemporaryDirectory(prefix="ovrecon-fuzz-") as tmp:
        path = Path(tmp) / "infos.pkl"
        path.write_bytes(bytes(data[:cut]))
        try:
            open_everything(path)
        except OvreconError:
            pass
