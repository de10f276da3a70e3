"""An exclusive lock on an output folder for the life of the command that writes it.

Two ``ovrecon label`` runs with different configs on one ``--out`` would both succeed and leave
a manifest that describes neither. `locked` takes ``fcntl.flock(LOCK_EX | LOCK_NB)`` on
``<folder>/.lock`` and records the holder's pid in it; a second writer gets `RunLockedError`
naming that pid. The kernel drops the lock when the holder exits, even after kill -9, so a stale
``.lock`` file never blocks a later run. Within one process the lock is re-entrant (``label``
calls the proposal stage, which locks the same folder).

Convention:
    Holding the lock means no other process is writing the folder, so the holder removes the
    ``.*.tmp`` files a killed writer left behind (`ovrecon.atomic.remove_stale_temporaries`).
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
from collections.abc import Iterator
from pathlib import Path

from ovrecon.errors import OutputWriteError, RunLockedError

log = logging.getLogger(__name__)
LOCK_NAME = ".lock"
_HELD: dict[str, list] = {}  # resolved folder -> [fd, depth]


@contextlib.contextmanager
def locked(folder: str | os.PathLike) -> Iterator[Path]:
    """Hold the exclusive lock of `folder` (created if needed) for the ``with`` block; yield the folder."""
    from ovrecon.atomic import remove_stale_temporaries

    folder = Path(folder)
    created = not folder.exists()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputWriteError(folder, exc.strerror or str(exc), exc.errno) from None
    key = os.path.realpath(folder)
    if key in _HELD:
        _HELD[key][1] += 1
        try:
            yield folder
        finally:
            _HELD[key][1] -= 1
        return
    path = folder / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o666)
    except OSError as exc:
        raise OutputWriteError(path, exc.strerror or str(exc), exc.errno) from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = _read_pid(fd)
        os.close(fd)
        raise RunLockedError(f"{folder}: in use by another ovrecon process (pid {holder}); "
                             "wait for it to finish or choose another --out") from None
    except OSError:
        os.close(fd)  # a file system without flock: go on unlocked, as before locks existed
        fd = None
    if fd is None:
        log.warning("%s: cannot lock (file system without flock); concurrent writers are not detected", folder)
        yield folder
        return
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
    except OSError:
        pass  # the pid is only informative
    _HELD[key] = [fd, 1]
    try:
        removed = remove_stale_temporaries(folder)
        if removed:
            log.info("%s: removed %d temporary file(s) left by an interrupted run", folder, removed)
        yield folder
    finally:
        _HELD.pop(key, None)
        if created and [p.name for p in folder.iterdir()] == [LOCK_NAME]:
            with contextlib.suppress(OSError):  # a command that failed before its first write leaves no folder
                path.unlink()
                folder.rmdir()
        os.close(fd)  # closing the descriptor releases the lock


def _read_pid(fd: int) -> str:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return "unknown"
    return text if text.isdigit() else "unknown"


def holding_lock(argument: str):
    """Decorate a function so it runs holding the lock of the folder passed as its argument `argument`."""
    import functools
    import inspect

    def decorate(function):
        signature = inspect.signature(function)

        @functools.wraps(function)
        def wrapper(*args, **kwargs):
            from ovrecon.run import RunDirectory

            folder = signature.bind(*args, **kwargs).arguments[argument]
            with locked(folder.root if isinstance(folder, RunDirectory) else folder):
                return function(*args, **kwargs)

        return wrapper

    return decorate
