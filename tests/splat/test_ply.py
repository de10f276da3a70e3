"""The 3DGS PLY writer/reader: exact round trip, the standard header, bad files."""

from __future__ import annotations

import numpy as np
import pytest

from ovrecon.errors import CorruptFileError, MissingFileError, ShapeError
from ovrecon.splat.ply import GaussianCloud, read_ply, write_ply


def _cloud(n=7, k=0, seed=0):
    rng = np.random.default_rng(seed)
    return GaussianCloud(rng.normal(size=(n, 3)), rng.normal(size=(n, 4)), rng.normal(size=(n, 3)),
                         rng.normal(size=n), rng.normal(size=(n, 3)), rng.normal(size=(n, k, 3)) if k else None)


@pytest.mark.parametrize("k", [0, 15])
def test_round_trip_is_exact(tmp_path, k):
    cloud = _cloud(k=k)
    write_ply(tmp_path / "g.ply", cloud)
    back = read_ply(tmp_path / "g.ply")
    for name in ("means", "quats", "log_scales", "opacity_logits", "sh_dc", "sh_rest"):
        np.testing.assert_array_equal(getattr(back, name), getattr(cloud, name), err_msg=name)


def test_header_and_layout_are_the_standard_ones(tmp_path):
    cloud = _cloud(n=2, k=3)
    write_ply(tmp_path / "g.ply", cloud)
    raw = (tmp_path / "g.ply").read_bytes()
    header, body = raw.split(b"end_header\n")
    lines = header.decode().splitlines()
    assert lines[:3] == ["ply", "format binary_little_endian 1.0", "element vertex 2"]
    props = [line.split()[2] for line in lines[3:]]
    assert props == (["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
                     + [f"f_rest_{i}" for i in range(9)]
                     + ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"])
    row = np.frombuffer(body, "<f4").reshape(2, -1)[0]
    np.testing.assert_array_equal(row[3:6], 0.0)
    # channel-major f_rest: red's 3 coefficients first
    np.testing.assert_array_equal(row[9:12], cloud.sh_rest[0, :, 0])
    np.testing.assert_array_equal(row[18], cloud.opacity_logits[0])
    np.testing.assert_array_equal(row[22:26], cloud.quats[0])


def test_reads_double_properties_in_another_order(tmp_path):
    names = ["rot_0", "rot_1", "rot_2", "rot_3", "x", "y", "z", "scale_0", "scale_1", "scale_2",
             "opacity", "f_dc_0", "f_dc_1", "f_dc_2"]
    values = np.arange(len(names), dtype="<f8")[None]
    header = "ply\nformat binary_little_endian 1.0\nelement vertex 1\n" + "".join(
        f"property double {n}\n" for n in names) + "end_header\n"
    (tmp_path / "d.ply").write_bytes(header.encode() + values.tobytes())
    c = read_ply(tmp_path / "d.ply")
    assert c.quats.tolist() == [[0, 1, 2, 3]] and c.means.tolist() == [[4, 5, 6]] and c.opacity_logits.tolist() == [10]


def test_bad_files(tmp_path):
    with pytest.raises(MissingFileError, match="PLY file not found"):
        read_ply(tmp_path / "none.ply")
    (tmp_path / "a.ply").write_bytes(b"hello")
    with pytest.raises(CorruptFileError, match=r"a.ply: not a PLY file"):
        read_ply(tmp_path / "a.ply")
    write_ply(tmp_path / "t.ply", _cloud())
    raw = (tmp_path / "t.ply").read_bytes()
    (tmp_path / "t.ply").write_bytes(raw[:-10])
    with pytest.raises(CorruptFileError, match=r"truncated: 7 vertices need 476 bytes, got 466"):
        read_ply(tmp_path / "t.ply")
    with pytest.raises(ShapeError, match=r"^quats: expected shape \(2, 4\), got \(2, 3\)$"):
        GaussianCloud(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(2), np.zeros((2, 3)))


def test_gsplat_style_reader_loads_it(tmp_path):
    """Where plyfile is installed (gsplat's examples read PLY with it), it parses our file."""
    plyfile = pytest.importorskip("plyfile")
    write_ply(tmp_path / "g.ply", _cloud())
    v = plyfile.PlyData.read(str(tmp_path / "g.ply"))["vertex"]
    assert len(v["x"]) == 7 and "rot_3" in v.data.dtype.names
