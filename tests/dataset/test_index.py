import json
import os
import time

import pytest

from ovrecon.dataset import open_dataset
from ovrecon.dataset.index import table_key
from ovrecon.dataset.jsonstream import iter_json_array
from ovrecon.errors import CorruptFileError, DatasetError


def test_index_built_once_and_reused(tiny_root):
    open_dataset(tiny_root).scene("scene-0001")
    files = list((tiny_root / ".ovrecon-index").glob("*.sqlite"))
    assert len(files) == 1
    mtime = files[0].stat().st_mtime_ns
    open_dataset(tiny_root).scene("scene-0001")
    assert files[0].stat().st_mtime_ns == mtime
    assert not list((tiny_root / ".ovrecon-index").glob("*.tmp"))


def test_index_rebuilt_when_a_table_changes(tiny_root):
    ds = open_dataset(tiny_root)
    assert ds.scene("scene-0001").description == "tiny test scene"
    path = tiny_root / "v1.0-mini" / "scene.json"
    rows = json.loads(path.read_text())
    rows[0]["description"] = "edited"
    path.write_text(json.dumps(rows))
    os.utime(path, ns=(time.time_ns(), time.time_ns() + 10**9))
    assert open_dataset(tiny_root).scene("scene-0001").description == "edited"
    assert len(list((tiny_root / ".ovrecon-index").glob("*.sqlite"))) == 1  # the stale index is gone


def test_key_changes_with_content(tiny_root):
    vdir = tiny_root / "v1.0-mini"
    before = table_key(vdir)
    (vdir / "log.json").write_text("[]")
    assert table_key(vdir) != before


def test_streaming_matches_json_load(tiny_shared):
    path = tiny_shared / "v1.0-mini" / "sample_data.json"
    assert list(iter_json_array(path, chunk_size=97)) == json.loads(path.read_text())


def test_missing_table_names_the_file(tiny_root):
    (tiny_root / "v1.0-mini" / "ego_pose.json").unlink()
    with pytest.raises(DatasetError, match=r"ego_pose\.json: missing nuScenes table"):
        open_dataset(tiny_root)


def test_truncated_table_names_the_file(tiny_root):
    path = tiny_root / "v1.0-mini" / "sample.json"
    path.write_text(path.read_text()[:-40])
    with pytest.raises(CorruptFileError, match=r"sample\.json: "):
        open_dataset(tiny_root)
    assert not list((tiny_root / ".ovrecon-index").glob("*"))  # nothing half-written left


def test_index_falls_back_to_cache_when_root_is_read_only(tiny_root, tmp_path, monkeypatch):
    import ovrecon.dataset.index as index

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    real_access = os.access
    # Permission bits do not stop root, so the dataset folder is made to look read-only.
    monkeypatch.setattr(index.os, "access", lambda p, mode: False if str(p).startswith(str(tiny_root)) else real_access(p, mode))
    open_dataset(tiny_root).scene("scene-0001")
    assert list((tmp_path / "cache" / "ovrecon" / "index").glob("*.sqlite"))
    assert not list((tiny_root / ".ovrecon-index").glob("*.sqlite"))
