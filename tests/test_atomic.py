import os
import stat

import numpy as np
import pytest

from ovrecon.atomic import atomic_open, write_json, write_npz


def test_written_files_get_the_umask_mode(tmp_path):
    mask = os.umask(0o022)
    os.umask(mask)
    path = tmp_path / "x.json"
    write_json(path, {"a": np.float32(1.5), "b": np.arange(2)})
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask
    assert path.read_text() == '{\n  "a": 1.5,\n  "b": [\n    0,\n    1\n  ]\n}\n'


def test_failed_write_leaves_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "x.bin"
    path.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with atomic_open(path) as f:
            f.write(b"new, half")
            raise RuntimeError("killed")
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["x.bin"]


def test_npz_bytes_are_deterministic(tmp_path):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    write_npz(a, x=np.arange(10))
    write_npz(b, x=np.arange(10))
    assert a.read_bytes() == b.read_bytes()
