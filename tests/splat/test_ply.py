"""The 3DGS PLY writer/reader: exact round trip, the standard header, bad files."""

from __future__ import annotations

import numpy as np
import pytest

from ovrecon.errors import CorruptFileError, InvalidValueError, MissingFileError, ShapeError
from ovrecon.splat.ply import GaussianCloud, read_ply, sh_rest_count, write_ply


def _cloud(n=7, k=0, seed=0):
    rng = np.random.default_rng(seed)
    return GaussianCloud(rng.normal(size=(n, 3)), rng.normal(size=(n, 4)), rng.normal(size=(n, 3)),
                         rng.normal(size=n), rng.normal(size=(n, 3)), rng.normal(size=(n, k, 3)) if k else None)


@pytest.mark.parametrize("k, sh_degree", [(0, 0), (15, 3), (3, 1), (8, 2)])
def test_round_trip_is_exact(tmp_path, k, sh_degree):
    cloud = _cloud(k=k)
    write_ply(tmp_path / "g.ply", cloud, sh_degree=sh_degree)
    back = read_ply(tmp_path / "g.ply")
    for name in ("means", "quats", "log_scales", "opacity_logits", "sh_dc", "sh_rest"):
        np.testing.assert_array_equal(getattr(back, name), getattr(cloud, name), err_msg=name)


@pytest.mark.parametrize("k", [0, 3])
def test_default_is_sh_degree_3_with_zeros_where_not_fitted(tmp_path, k):
    cloud = _cloud(k=k)
    write_ply(tmp_path / "g.ply", cloud)
    back = read_ply(tmp_path / "g.ply")
    assert back.sh_rest.shape == (7, 15, 3)
    np.testing.assert_array_equal(back.sh_rest[:, :k], cloud.sh_rest)
    np.testing.assert_array_equal(back.sh_rest[:, k:], 0.0)
    np.testing.assert_array_equal(back.sh_dc, cloud.sh_dc)


def test_sh_degree_errors(tmp_path):
    with pytest.raises(InvalidValueError, match=r"^sh_degree: expected one of \(0, 1, 2, 3\), got 4$"):
        write_ply(tmp_path / "g.ply", _cloud(), sh_degree=4)
    with pytest.raises(InvalidValueError, match=r"^sh_degree: 0 holds 0 higher SH coefficients per channel, "
                                                r"the cloud has 15; write it with a higher sh_degree$"):
        write_ply(tmp_path / "g.ply", _cloud(k=15), sh_degree=0)
    assert not (tmp_path / "g.ply").exists()
    assert [sh_rest_count(d) for d in (0, 1, 2, 3)] == [0, 3, 8, 15]


def test_header_and_layout_are_the_standard_ones(tmp_path):
    cloud = _cloud(n=2, k=3)
    write_ply(tmp_path / "g.ply", cloud, sh_degree=1)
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
    write_ply(tmp_path / "t.ply", _cloud(), sh_degree=0)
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


class _NotLoadable(Exception):
    pass


def _load_like_reference_3dgs(path, max_sh_degree=3):
    """Read a PLY along the reference 3DGS loader's documented path (graphdeco-inria
    gaussian-splatting, ``GaussianModel.load_ply``): the first element's x, y, z, opacity,
    f_dc_0..2, exactly 3 (max_sh_degree + 1)^2 - 3 ``f_rest_*`` sorted by index and reshaped
    channel-major to (N, 3, K) then transposed to (N, K, 3), and scale_* / rot* sorted by index."""
    plyfile = pytest.importorskip("plyfile")
    element = plyfile.PlyData.read(str(path)).elements[0]
    names = [p.name for p in element.properties]
    column = lambda name: np.asarray(element[name], np.float64)  # noqa: E731

    def by_index(prefix):
        return sorted((n for n in names if n.startswith(prefix)), key=lambda n: int(n.split("_")[-1]))

    rest_names = by_index("f_rest_")
    if len(rest_names) != 3 * (max_sh_degree + 1) ** 2 - 3:
        raise _NotLoadable(f"{len(rest_names)} f_rest_* for max_sh_degree {max_sh_degree}")
    n = len(element.data)
    rest = np.stack([column(r) for r in rest_names], axis=1) if rest_names else np.zeros((n, 0))
    return {
        "xyz": np.stack([column(c) for c in ("x", "y", "z")], axis=1),
        "opacity": column("opacity")[:, None],
        "features_dc": np.stack([column(f"f_dc_{i}") for i in range(3)], axis=1)[:, None, :],  # (N, 1, 3)
        "features_rest": rest.reshape(n, 3, (max_sh_degree + 1) ** 2 - 1).transpose(0, 2, 1),  # (N, K, 3)
        "scales": np.stack([column(s) for s in by_index("scale_")], axis=1),
        "rots": np.stack([column(r) for r in by_index("rot")], axis=1),
    }


def test_reference_3dgs_loader_reads_the_default_file_at_degree_3(tmp_path):
    cloud = _cloud(n=5, k=3)  # degree-1 coefficients fitted, the rest of degree 3 zero
    write_ply(tmp_path / "g.ply", cloud)
    g = _load_like_reference_3dgs(tmp_path / "g.ply", max_sh_degree=3)
    np.testing.assert_array_equal(g["xyz"], cloud.means)
    np.testing.assert_array_equal(g["opacity"][:, 0], cloud.opacity_logits)
    np.testing.assert_array_equal(g["features_dc"][:, 0], cloud.sh_dc)
    assert g["features_rest"].shape == (5, 15, 3)
    np.testing.assert_array_equal(g["features_rest"][:, :3], cloud.sh_rest)
    np.testing.assert_array_equal(g["features_rest"][:, 3:], 0.0)
    np.testing.assert_array_equal(g["scales"], cloud.log_scales)
    np.testing.assert_array_equal(g["rots"], cloud.quats)  # 3DGS's rot_0 is the real part too
    # The property order is the one 3DGS's own save_ply writes (construct_list_of_attributes).
    header = (tmp_path / "g.ply").read_bytes().split(b"end_header\n")[0].decode().splitlines()
    assert [line.split()[2] for line in header[3:]] == (
        ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"] + [f"f_rest_{i}" for i in range(45)]
        + ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"])


def test_degree_0_file_loads_only_at_max_sh_degree_0(tmp_path):
    cloud = _cloud(n=4)
    write_ply(tmp_path / "g0.ply", cloud, sh_degree=0)
    with pytest.raises(_NotLoadable, match="^0 f_rest_\\* for max_sh_degree 3$"):
        _load_like_reference_3dgs(tmp_path / "g0.ply", max_sh_degree=3)
    g = _load_like_reference_3dgs(tmp_path / "g0.ply", max_sh_degree=0)
    assert g["features_rest"].shape == (4, 0, 3)
    np.testing.assert_array_equal(g["features_dc"][:, 0], cloud.sh_dc)
