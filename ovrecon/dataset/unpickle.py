"""`load_data_pickle`: read a pickle that may hold only data (numbers, strings, containers, numeric arrays).

Info pickles (mmdet3d v1.x and v0.x) come from elsewhere, and `pickle.load` on them can run any
code. Refusing classes by name is not enough: numpy's own allowed constructors take their state
from the file, and a dtype rebuilt with flags 0 around an ``'O'`` field turns an array's raw bytes
into object pointers (a segfault at best). So nothing from the file reaches a numpy constructor:

1. **Opcode scan first** (`pickletools.genops`, which reads no more bytes than the file holds):
   persistent ids, extension codes, ``INST``/``OBJ``/``NEWOBJ`` and out-of-band buffers are
   refused; a memo index must not exceed the number of opcodes before it (the C unpickler grows
   its memo to the index it is given); a counted string or bytes must fit in what the file holds
   (the C unpickler allocates the declared length before reading).
2. **Stand-ins for numpy**: ``numpy.dtype``, ``_reconstruct``, ``scalar`` and ``_frombuffer``
   resolve to small classes of this module that accept plain dtype strings of fixed-width kinds
   only (bool, integers, floats, complex, ``S``/``U`` strings; no ``'O'``, no structured or void
   dtype, no subarray, no flags or metadata from the file), and build an array only from raw bytes
   whose length equals shape x itemsize, within `MAX_ARRAY_BYTES`.
3. **A bounded walk** replaces the stand-ins by real arrays, refuses any value that is not data,
   and bounds the nesting depth at `MAX_DEPTH`.

Every refusal is one `ForbiddenPickleError` / `CorruptFileError` naming the file and what was wrong.
"""

from __future__ import annotations

import io
import math
import os
import pickle
import pickletools
import re
from collections import OrderedDict
from pathlib import Path

import numpy as np

from ovrecon.errors import CorruptFileError, ForbiddenPickleError, MissingFileError

MAX_PICKLE_BYTES = 8 << 30  # nuScenes trainval's v0.x train infos are ~0.6 GB
MAX_ARRAY_BYTES = 1 << 30  # far above any info file's single array
MAX_DEPTH = 64  # an info pickle nests about 6 deep
_STRING_ITEMS = 1 << 20  # longest S/U item accepted (characters)

# Opcodes that reach objects other than builtins' data or the stand-ins below.
_FORBIDDEN_OPCODES = {
    "PERSID", "BINPERSID", "EXT1", "EXT2", "EXT4", "INST", "OBJ", "NEWOBJ", "NEWOBJ_EX",
    "NEXT_BUFFER", "READONLY_BUFFER",
}
_MEMO_PUTS = {"PUT", "BINPUT", "LONG_BINPUT"}
_DTYPE_SPEC = re.compile(r"^(b1|\?|[iu][1248]|f[248]|c(8|16|32)|[SU][0-9]{1,7})$")


class _Stand:
    """Base of the stand-ins: they never become part of what `load_data_pickle` returns."""

    path: Path = Path()


def _bad(path: Path, problem: str) -> CorruptFileError:
    return CorruptFileError(path, f"pickle {problem}")


def _make_dtype_stub(path: Path):
    class DtypeStub(_Stand):
        """``numpy.dtype(spec, align, copy)`` then ``__setstate__``: fixed-width kinds only."""

        def __init__(self, spec=None, align=False, copy=True, *rest):
            if not isinstance(spec, str) or not _DTYPE_SPEC.match(spec):
                raise ForbiddenPickleError(path, f"pickle asks for dtype {spec!r:.40} (only bool, integer, float, "
                                                 "complex and fixed-width string dtypes are allowed)")
            if spec[0] in "SU" and int(spec[1:]) > _STRING_ITEMS:
                raise _bad(path, f"dtype {spec} is wider than {_STRING_ITEMS} characters")
            self.spec = spec
            self.dtype = np.dtype(spec)

        def __setstate__(self, state):
            if not isinstance(state, tuple) or len(state) not in (8, 9):
                raise _bad(path, f"dtype {self.spec}: state is not a numpy dtype state ({type(state).__name__})")
            byteorder, subarray, names, fields = state[1:5]
            if subarray is not None or names is not None or fields is not None or (len(state) == 9 and state[8]):
                raise ForbiddenPickleError(path, f"pickle asks for a structured, subarray or tagged dtype "
                                                 f"(base {self.spec}); only plain dtypes are allowed")
            if byteorder not in ("<", ">", "|", "="):
                raise _bad(path, f"dtype {self.spec}: byte order {byteorder!r:.10}")
            elsize = state[5]
            if self.spec[0] in "SU" and elsize not in (-1, self.dtype.itemsize):
                raise _bad(path, f"dtype {self.spec}: item size {elsize!r:.20} does not match its width")
            # The flags (state[7]) are numpy's internal bookkeeping; they are derived here, never taken from the file.
            if byteorder in "<>" and self.dtype.itemsize > 1 and self.spec[0] != "S":
                self.dtype = self.dtype.newbyteorder(byteorder)

    return DtypeStub


class _NdarrayMarker(_Stand):
    """What ``numpy.ndarray`` resolves to: only `_reconstruct` may take it."""


class _Built(_Stand):
    """An array or scalar already built from checked bytes; a later ``BUILD`` on it is refused, since numpy's
    own ``__setstate__`` would take a dtype and bytes from the file."""

    def __init__(self, array, path: Path):
        self.array = array
        self.path = path

    def __setstate__(self, state):
        raise ForbiddenPickleError(self.path, "pickle sets the state of a finished array (only plain data is allowed)")


def _array_from_bytes(path: Path, dtype_stub, shape, data, fortran: bool) -> np.ndarray:
    if not isinstance(dtype_stub, _Stand) or not hasattr(dtype_stub, "dtype"):
        raise ForbiddenPickleError(path, f"pickle builds an array with dtype {type(dtype_stub).__name__} "
                                         "(only plain numeric and string dtypes are allowed)")
    dtype = dtype_stub.dtype
    if isinstance(shape, int):
        shape = (shape,)
    if (not isinstance(shape, tuple) or len(shape) > 32
            or not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s for s in shape)):
        raise _bad(path, f"array shape {shape!r:.60} is not a tuple of sizes")
    count = math.prod(shape)
    nbytes = count * dtype.itemsize
    if nbytes > MAX_ARRAY_BYTES:
        raise _bad(path, f"array of shape {shape} {dtype} needs {nbytes:.3g} bytes (at most {MAX_ARRAY_BYTES:.3g})")
    if isinstance(data, (bytearray, memoryview, pickle.PickleBuffer)):
        data = bytes(memoryview(data))
    if not isinstance(data, bytes):
        raise ForbiddenPickleError(path, f"pickle gives an array's content as {type(data).__name__} "
                                         "(only raw bytes are allowed)")
    if len(data) != nbytes:
        raise _bad(path, f"array of shape {shape} {dtype} holds {len(data)} bytes, expected {nbytes}")
    flat = np.frombuffer(data, dtype=dtype, count=count).copy()
    return flat.reshape(shape, order="F" if fortran else "C")


def _make_array_stub(path: Path):
    class ArrayStub(_Stand):
        """``_reconstruct(ndarray, shape, typecode)`` then ``__setstate__((version, shape, dtype, fortran, raw))``."""

        def __init__(self, cls=None, shape=None, typecode=None, *rest):
            if cls is not _NdarrayMarker:
                raise ForbiddenPickleError(path, f"pickle reconstructs {getattr(cls, '__name__', type(cls).__name__)}"
                                                 " (only plain numpy arrays are allowed)")
            self.array = None

        def __setstate__(self, state):
            if not isinstance(state, tuple) or len(state) not in (4, 5):
                raise _bad(path, f"array state is not a numpy array state ({type(state).__name__})")
            if len(state) == 5:
                state = state[1:]
            if self.array is not None:
                raise ForbiddenPickleError(path, "pickle sets the state of an array twice")
            shape, dtype, fortran, data = state
            self.array = _array_from_bytes(path, dtype, shape, data, bool(fortran))

    return ArrayStub


class _RestrictedUnpickler(pickle.Unpickler):
    def __init__(self, file, path: Path):
        super().__init__(file)
        self._path = path
        dtype_stub = _make_dtype_stub(path)
        array_stub = _make_array_stub(path)

        def scalar(dtype=None, data=None, *rest):
            return _Built(_array_from_bytes(path, dtype, (), data, False)[()], path)

        def frombuffer(buf=None, dtype=None, shape=None, order="C", *rest):
            return _Built(_array_from_bytes(path, dtype, shape, buf, order == "F"), path)

        def encode(obj=None, encoding="utf-8", *rest):
            # numpy arrays and scalars pickled under protocol 2 carry their bytes as latin-1 text
            if not isinstance(obj, str) or encoding not in ("latin1", "latin-1"):
                raise ForbiddenPickleError(path, f"pickle calls _codecs.encode with {encoding!r:.20} "
                                                 "(only latin-1 text is allowed)")
            return obj.encode("latin-1")

        def empty_bytes(*args):
            # protocol 2 pickles b"" as bytes(); bytes(N) would allocate N bytes, so only no argument is taken
            if args:
                raise ForbiddenPickleError(path, "pickle calls bytes() with arguments (only bytes() is allowed)")
            return b""

        def checked_set(kind):
            def build(items=(), *rest):
                if not isinstance(items, (list, tuple)):
                    raise ForbiddenPickleError(path, f"pickle builds a {kind.__name__} from {type(items).__name__}")
                return kind(items)

            return build

        self._globals = {
            ("numpy", "dtype"): dtype_stub,
            ("numpy", "ndarray"): _NdarrayMarker,
            ("numpy.core.multiarray", "_reconstruct"): array_stub,
            ("numpy._core.multiarray", "_reconstruct"): array_stub,
            ("numpy.core.multiarray", "scalar"): scalar,
            ("numpy._core.multiarray", "scalar"): scalar,
            ("numpy.core.numeric", "_frombuffer"): frombuffer,
            ("numpy._core.numeric", "_frombuffer"): frombuffer,
            ("_codecs", "encode"): encode,
            ("builtins", "bytes"): empty_bytes,
            ("builtins", "set"): checked_set(set),
            ("builtins", "frozenset"): checked_set(frozenset),
            ("collections", "OrderedDict"): OrderedDict,
        }

    def find_class(self, module: str, name: str):
        # protocol 2 names Python 2's modules; the default find_class maps them, an override must too
        module = {"__builtin__": "builtins", "copy_reg": "copyreg"}.get(module, module)
        found = self._globals.get((module, name))
        if found is None:
            raise ForbiddenPickleError(self._path, f"pickle refers to forbidden class {module}.{name} "
                                                   "(only plain data and numeric arrays are allowed)")
        return found

    def persistent_load(self, pid):
        raise ForbiddenPickleError(self._path, "pickle uses persistent ids (only plain data is allowed)")


def scan_opcodes(data: bytes, path: Path) -> None:
    """Refuse a pickle whose opcodes could allocate from a declared size or reach non-data objects."""
    count = 0
    try:
        for opcode, arg, _pos in pickletools.genops(io.BytesIO(data)):
            count += 1
            name = opcode.name
            if name in _FORBIDDEN_OPCODES:
                raise ForbiddenPickleError(path, f"pickle uses opcode {name} (only plain data is allowed)")
            if name in _MEMO_PUTS and not (isinstance(arg, int) and 0 <= arg <= count):
                raise _bad(path, f"memo index {arg!r:.20} at opcode {count} is out of range")
    except (ForbiddenPickleError, CorruptFileError):
        raise
    except Exception as exc:  # genops' ValueError for truncated counted data, bad opcodes...
        raise CorruptFileError(path, f"not a readable pickle (malformed: {' '.join(str(exc).split())[:160]})") from None


def _to_data(value, path: Path, depth: int, seen: dict):
    """Return `value` with stand-ins replaced by arrays; refuse anything that is not data."""
    if value is None or isinstance(value, (bool, int, float, complex, str, bytes, np.generic, np.ndarray)):
        return value
    if depth > MAX_DEPTH:
        raise _bad(path, f"nests deeper than {MAX_DEPTH} levels")
    key = id(value)
    if key in seen:
        return seen[key]
    if isinstance(value, _Stand):
        array = getattr(value, "array", None)
        if array is not None:
            seen[key] = array
            return array
        if hasattr(value, "dtype") and not hasattr(value, "array"):
            seen[key] = value.dtype
            return value.dtype
        raise _bad(path, "holds an array without content (no state was given)")
    if isinstance(value, list):
        seen[key] = value
        for i, item in enumerate(value):
            value[i] = _to_data(item, path, depth + 1, seen)
        return value
    if isinstance(value, dict):
        seen[key] = value
        for k in list(value):
            if isinstance(k, _Stand) or not isinstance(k, (str, int, float, bool, bytes, tuple, type(None), np.generic)):
                raise ForbiddenPickleError(path, f"pickle uses a {type(k).__name__} as a dict key")
            value[k] = _to_data(value[k], path, depth + 1, seen)
        return value
    if isinstance(value, (tuple, set, frozenset)):
        items = [_to_data(item, path, depth + 1, seen) for item in value]
        out = type(value)(items)
        seen[key] = out
        return out
    raise ForbiddenPickleError(path, f"pickle holds a {type(value).__name__} value (only plain data is allowed)")


def load_data_pickle(path: str | os.PathLike, max_bytes: int = MAX_PICKLE_BYTES):
    """Return the content of a pickle that holds only data; refuse anything else with one line.

    Args:
        path: the pickle file.
        max_bytes: the largest file accepted (read whole, then scanned before it is unpickled).
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "info pickle not found" if not path.exists() else "not a regular file")
    size = path.stat().st_size
    if size > max_bytes:
        raise _bad(path, f"is {size:.3g} bytes (at most {max_bytes:.3g})")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CorruptFileError(path, f"cannot read: {exc.strerror or exc}") from None
    scan_opcodes(data, path)
    try:
        content = _RestrictedUnpickler(io.BytesIO(data), path).load()
    except (ForbiddenPickleError, CorruptFileError):
        raise
    except RecursionError:
        raise _bad(path, "nests too deep") from None
    except Exception as exc:
        raise CorruptFileError(path, f"not a readable pickle: {type(exc).__name__}: "
                                     f"{' '.join(str(exc).split())[:160]}") from None
    return _to_data(content, path, 0, {})
