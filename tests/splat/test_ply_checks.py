"""read_ply's bounds and value checks: counts against the file size, bad headers, non-finite teachers."""

from __future__ import annotations

import numpy as np
import pytest

from ovrecon.errors import CorruptFileError
from ovrecon.splat.ply import GaussianCloud, read_ply, write_ply


def _write(tmp_path, **change):
    rng = np.random.default_rng(1)
    n = 5
    arrays = {"means": rng.normal(size=(n, 3)), "quats": rng.normal(size=(n, 4)), "log_scales": rng.normal(size=(n, 3)),
              "opacity_logits": rng.normal(size=n), "sh_dc": rng.normal(size=(n, 3))}
    for name, (index, value) in change.items():
        arrays[name][index] = value
    path = tmp_path / "g.ply"
    write_ply(path, GaussianCloud(**arrays), sh_degree=0)
    return path


def _header(tmp_path, old: bytes, new: bytes):
    path = _write(tmp_path)
    path.write_bytes(path.read_bytes().replace(old, new, 1))
    return path


@pytest.mark.parametrize("old, new, words", [
    (b"vertex 5", b"vertex abc", "header line 3: 'element vertex abc': the element count must be a non-negative integer"),
    (b"vertex 5", b"vertex -5", "the element count must be a non-negative integer"),
    (b"vertex 5", b"vertex 0", "the PLY holds 0 vertices"),
    (b"vertex 5", b"vertex 1000000000000", "truncated: 1000000000000 vertices need 68000000000000 bytes, got 340"),
    (b"property float ny", b"property float x", "duplicate vertex property 'x'"),
    (b"property float ny", b"property list uchar int ny", "element 'vertex' has a list property"),
])
def test_bad_headers(tmp_path, old, new, words):
    with pytest.raises(CorruptFileError) as info:
        read_ply(_header(tmp_path, old, new))
    assert str(info.value).startswith(str(tmp_path / "g.ply")) and words in str(info.value)


@pytest.mark.parametrize("change, words", [
    ({"means": (3, np.nan)}, "vertex 3: property 'x' is nan (NaN or inf) (1 vertex(es) in all)"),
    ({"log_scales": (2, np.inf)}, "vertex 2: property 'scale_0' is inf"),
    ({"quats": (4, 0.0)}, "vertex 4: quaternion rot_0..rot_3 is zero"),
    ({"opacity_logits": (1, -np.inf)}, "vertex 1: property 'opacity' is -inf"),
    ({"means": (0, 1e9)}, "vertex 0: mean 'x' = 1e+09 m is beyond 1e+07 m"),
    ({"log_scales": (0, 50.0)}, "vertex 0: log-scale 'scale_0' = 50 is beyond +-40"),
])
def test_bad_values_name_the_vertex(tmp_path, change, words):
    with pytest.raises(CorruptFileError) as info:
        read_ply(_write(tmp_path, **change))
    assert words in str(info.value)


def test_an_element_before_the_vertices_is_skipped(tmp_path):
    path = _write(tmp_path)
    raw = path.read_bytes()
    header, body = raw.split(b"end_header\n")
    header = header.replace(b"element vertex", b"element camera 2\nproperty float f\nelement vertex")
    path.write_bytes(header + b"end_header\n" + b"\0" * 8 + body)
    np.testing.assert_array_equal(read_ply(path).means, read_ply(_write(tmp_path)).means)
