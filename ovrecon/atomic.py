"""Atomic file writes: a temporary file in the same folder, fsync, then rename.

A reader (or a resumed run) therefore sees either the old file, the whole new file, or no
file, never a half-written one. Temporary files are named ``.<name>.<random>.tmp`` and are
removed when the write fails.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ovrecon.errors import OutputWriteError, OvreconError

# mkstemp creates files readable by the owner only; written files get the mode a plain open()
# would give them (0o666 less the umask), read once here since os.umask can only be set to read it.
_UMASK = os.umask(0)
os.umask(_UMASK)
_FILE_MODE = 0o666 & ~_UMASK


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb") -> Iterator[io.IOBase]:
    """Open a temporary file that replaces `path` on successful exit of the ``with`` block."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open: mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise _write_error(path, exc) from None
    try:
        with os.fdopen(fd, mode, **({"encoding": "utf-8"} if mode == "w" else {})) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and not isinstance(exc, OvreconError):
            raise _write_error(path, exc) from None
        raise


def _write_error(path: Path, exc: OSError) -> OutputWriteError:
    """One-line error for a failed write (disk full, read-only folder, a file where a folder should be)."""
    return OutputWriteError(path, exc.strerror or str(exc), exc.errno)


def remove_stale_temporaries(root: str | os.PathLike) -> int:
    """Remove the ``.<name>.<random>.tmp`` files an earlier killed writer left under `root`; return how many.

    Only call it while holding the folder's lock (`ovrecon.lock`), so no live writer's file goes.
    """
    removed = 0
    for folder, _, names in os.walk(root):  # symlinked folders are not entered
        for name in names:
            tmp = Path(folder) / name
            if name.startswith(".") and name.endswith(".tmp") and not tmp.is_symlink():
                with contextlib.suppress(FileNotFoundError):
                    tmp.unlink()
                    removed += 1
    return removed


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Atomically write `data` to `path`."""
    with atomic_open(path, "wb") as f:
        f.write(data)


def write_text(path: str | os.PathLike, text: str) -> None:
    """Atomically write UTF-8 `text` to `path`."""
    write_bytes(path, text.encode("utf-8"))


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """Atomically write `obj` as indented JSON (numpy scalars and arrays converted)."""
    write_text(path, json.dumps(obj, indent=2, default=_json_default) + "\n")


def write_npz(path: str | os.PathLike, **arrays: np.ndarray) -> None:
    """Atomically write a compressed ``.npz`` (deterministic bytes for equal arrays)."""
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    write_bytes(path, buffer.getvalue())


def write_png(path: str | os.PathLike, image: np.ndarray) -> None:
    """Atomically write a uint8 (H, W[, 3|4]) or uint16 (H, W) array as PNG."""
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG")
    write_bytes(path, buffer.getvalue())


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
