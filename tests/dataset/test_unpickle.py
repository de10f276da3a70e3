"""The data-only unpickler: fixtures read as `pickle.load` reads them; crafted pickles refused in one line."""

from __future__ import annotations

import pickle
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ovrecon.dataset.unpickle import MAX_DEPTH, load_data_pickle
from ovrecon.errors import CorruptFileError, ForbiddenPickleError

FIXTURES = Path(__file__).resolve().parents[2].parent / "shared" / "fixtures"
PICKLES = sorted(FIXTURES.glob("*/*.pkl"))


class _Reduce:
    """Pickles as whatever `__reduce__` tuple it is given: how an attacker writes a pickle."""

    def __init__(self, *reduce):
        self.reduce = reduce

    def __reduce__(self):
        return self.reduce


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=a.dtype.kind in "fc")
    if isinstance(a, float) and np.isnan(a):
        return isinstance(b, float) and np.isnan(b)
    return type(a) is type(b) and a == b


def _write(tmp_path: Path, obj, protocol: int = 2, name: str = "infos.pkl") -> Path:
    path = tmp_path / name
    path.write_bytes(obj if isinstance(obj, bytes) else pickle.dumps(obj, protocol=protocol))
    return path


def _object_dtype_with_flags_zero():
    """A V8 dtype whose state declares an 'O' field but flags 0: numpy would read raw bytes as pointers."""
    state = list(np.dtype([("a", "O")]).__reduce__()[2])
    state[-1] = 0
    return _Reduce(np.dtype, ("V8", False, True), tuple(state))


def _array(dtype, shape, raw):
    from numpy._core.multiarray import _reconstruct

    return _Reduce(_reconstruct, (np.ndarray, (0,), b"b"), (1, shape, dtype, False, raw))


@pytest.mark.fixture_data
@pytest.mark.skipif(not PICKLES, reason="../shared/fixtures is absent (a fresh clone has no ../shared)")
@pytest.mark.parametrize("path", PICKLES, ids=[p.parent.name for p in PICKLES])
def test_fixture_pickles_read_as_pickle_load_reads_them(path):
    with open(path, "rb") as f:
        reference = pickle.load(f)  # the fixtures are trusted; this is the oracle
    assert _same(load_data_pickle(path), reference)


@pytest.mark.parametrize("protocol", [2, 3, 4, 5])
def test_numeric_and_string_arrays_round_trip_under_every_protocol(tmp_path, protocol):
    data = {
        "big_endian": np.arange(6, dtype=">i4").reshape(2, 3), "fortran": np.asfortranarray(np.arange(6.0).reshape(2, 3)),
        "names": np.array(["car", "pedestrian"]), "bytes": np.array([b"xy"]), "flags": np.array([True, False]),
        "scalar": np.float32(2.5), "complex": np.array([1 + 2j]), "empty": np.zeros((0, 7)), "set": {1, 2},
        "nested": [{"t": (1, 2.0, "x", None)}], "bool": True,
    }
    back = load_data_pickle(_write(tmp_path, data, protocol))
    assert _same(back, data)
    assert back["big_endian"].dtype == np.dtype(">i4") and back["fortran"].flags.f_contiguous
    assert back["names"].flags.writeable


@pytest.mark.parametrize("make, words", [
    (lambda: {"x": _array(_object_dtype_with_flags_zero(), (16,), b"A" * 128)}, "dtype 'V8'"),
    (lambda: {"x": _array(_Reduce(np.dtype, ("O8", False, True), (3, "|", None, None, None, -1, -1, 63)),
                          (100_000_000,), [])}, "dtype 'O8'"),
    (lambda: {"x": _Reduce(np.dtype, ("f8", False, True), (3, "<", None, ("a",), {"a": (np.dtype("f8"), 0)},
                                                             8, 1, 0))}, "structured"),
    (lambda: {"x": _Reduce(bytearray, (1_500_000_000,))}, "builtins.bytearray"),
    (lambda: {"x": _Reduce(set, (range(10**10),))}, "range"),
    (lambda: {"x": _Reduce(__import__("os").system, ("true",))}, "posix.system"),
], ids=["object-field-flags-0", "object-array-1e8", "structured-dtype", "bytearray-1.5e9", "set-of-range", "os.system"])
def test_crafted_object_graphs_are_refused(tmp_path, make, words):
    with pytest.raises(ForbiddenPickleError, match="infos.pkl: pickle") as info:
        load_data_pickle(_write(tmp_path, make()))
    assert words in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("raw, words", [
    (b"\x80\x04\x8e" + struct.pack("<Q", 10**12) + b"ab.", "malformed"),  # BINBYTES8 declares 1 TB
    (b"\x80\x04N" + b"r" + struct.pack("<I", 2**31) + b".", "memo index"),  # LONG_BINPUT to 2^31
    (b"\x80\x04(" * 10 + b"\x00", "malformed"),  # unknown opcode
    (b"", "malformed"),
    (b"\x80\x02cnumpy.core.multiarray\n_reconstruct\ncnumpy\nndarray\n(K\x00tc__builtin__\nbytes\n)R\x87R.", "without content"),
], ids=["binbytes8-1TB", "memo-2^31", "bad-opcode", "empty", "array-without-state"])
def test_declared_sizes_are_checked_before_the_unpickler_allocates(tmp_path, raw, words):
    with pytest.raises(CorruptFileError, match="infos.pkl: (pickle|not a readable pickle)") as info:
        load_data_pickle(_write(tmp_path, raw))
    assert words in str(info.value)


def test_arrays_must_hold_exactly_their_declared_bytes(tmp_path):
    short = {"x": _array(_Reduce(np.dtype, ("f8", False, True), (3, "<", None, None, None, -1, -1, 0)),
                         (1_000_000_000,), b"\0" * 8)}
    with pytest.raises(CorruptFileError, match=r"array of shape \(1000000000,\) float64 needs 8e\+09 bytes"):
        load_data_pickle(_write(tmp_path, short))
    wrong = {"x": _array(_Reduce(np.dtype, ("f8", False, True), (3, "<", None, None, None, -1, -1, 0)), (3,), b"\0" * 8)}
    with pytest.raises(CorruptFileError, match="holds 8 bytes, expected 24"):
        load_data_pickle(_write(tmp_path, wrong))


def test_nesting_is_bounded(tmp_path):
    deep: list = []
    for _ in range(MAX_DEPTH + 5):
        deep = [deep]
    with pytest.raises(CorruptFileError, match=f"nests deeper than {MAX_DEPTH} levels"):
        load_data_pickle(_write(tmp_path, deep, protocol=4))
    raw = b"\x80\x04" + b"]" * 300_000 + b"a" * 299_999 + b"."  # a 3e5-deep list, built without recursion
    with pytest.raises(CorruptFileError, match="nests deeper"):
        load_data_pickle(_write(tmp_path, raw))


def test_a_finished_array_cannot_be_given_numpy_state(tmp_path):
    """numpy's own ``__setstate__`` would take a dtype from the file: BUILD on a built array is refused."""
    from numpy._core.numeric import _frombuffer

    dtype = _Reduce(np.dtype, ("u1", False, True), (3, "|", None, None, None, -1, -1, 0))
    built = _Reduce(_frombuffer, (b"\0" * 8, dtype, (8,), "C"), (1, (1,), "O", False, [1]))
    with pytest.raises(ForbiddenPickleError, match="sets the state of a finished array"):
        load_data_pickle(_write(tmp_path, built, protocol=2))


CRAFTED_UNDER_2GB = r"""
import pickle, resource, sys
import numpy as np
sys.path.insert(0, sys.argv[2])
from test_unpickle import _Reduce, _array, _object_dtype_with_flags_zero
resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))
kind = sys.argv[3]
obj = {
    "flags0": lambda: {"infos": [], "metadata": {}, "x": _array(_object_dtype_with_flags_zero(), (16,), b"A" * 128)},
    "huge-object-array": lambda: {"x": _array(_Reduce(np.dtype, ("O8", False, True),
                                                      (3, "|", None, None, None, -1, -1, 63)), (10**9,), [])},
}[kind]()
open(sys.argv[1], "wb").write(pickle.dumps(obj, protocol=2))
from ovrecon.cli.main import cli
cli(["info", "--dataroot", sys.argv[1]])
"""


@pytest.mark.parametrize("kind", ["flags0", "huge-object-array"])
def test_info_on_a_crafted_pickle_exits_with_one_line_under_2gb(tmp_path, kind):
    path = tmp_path / "infos.pkl"
    done = subprocess.run([sys.executable, "-c", CRAFTED_UNDER_2GB, str(path), str(Path(__file__).parent), kind],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode in (1, 2), done.stderr[-2000:]
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and "Traceback" not in done.stderr, done.stderr[-2000:]
