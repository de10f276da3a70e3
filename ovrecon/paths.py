"""Paths built from data stay inside their root folder.

Scene names, sample tokens and camera channels come from dataset tables or pickles, which may
be hostile or careless (``../../X``, ``/etc``, a 300-character token). Every output path that
embeds such a value is built with `safe_name` (one plain file-name component) and `inside`
(no symlinked folder on the way below the root), so no write can land outside the output
directory.
"""

from __future__ import annotations

import os
from pathlib import Path

from ovrecon.errors import UnsafePathError

# Most file systems allow 255 bytes per name; outputs add a prefix and suffix (".bev_", ".npz.<random>.tmp").
MAX_NAME_BYTES = 200


def safe_name(value, what: str = "name") -> str:
    """Return `value` when it is usable as one file-name component, else raise `UnsafePathError`.

    Refused: empty, ``.`` and ``..``, a leading ``.``, path separators, NUL and other control
    characters, and names longer than `MAX_NAME_BYTES` bytes in UTF-8.
    """
    if not isinstance(value, str):
        raise UnsafePathError(f"{what} {value!r}: expected a string usable as a file name")
    if not value or value.startswith(".") or "/" in value or "\\" in value or any(ord(c) < 32 for c in value):
        raise UnsafePathError(f"{what} {value!r} is not usable as a file name (empty, leading '.', "
                              "path separator or control character)")
    if len(value.encode("utf-8", "surrogatepass")) > MAX_NAME_BYTES:
        raise UnsafePathError(f"{what} {value[:40]!r}... is {len(value.encode('utf-8', 'surrogatepass'))} bytes, "
                              f"too long for a file name (at most {MAX_NAME_BYTES})")
    return value


def inside(root: str | os.PathLike, *parts: str, what: str = "name") -> Path:
    """Return ``root / parts...`` after checking each part with `safe_name` and that no folder below `root` is a symlink.

    The root itself may be a symlink (the user chose it); a symlinked ``boxes/`` inside it is
    refused, since writing through it would land wherever it points.
    """
    path = Path(root)
    for i, part in enumerate(parts):
        path = path / safe_name(part, what)
        if i < len(parts) - 1 and path.is_symlink():
            raise UnsafePathError(f"{path} is a symbolic link; ovrecon does not write through links inside an output folder")
    return path


def check_no_symlink(root: str | os.PathLike, folder: str) -> Path:
    """Return ``root / folder`` (a fixed sub-folder name), refusing it when it is a symbolic link."""
    path = Path(root) / folder
    if path.is_symlink():
        raise UnsafePathError(f"{path} is a symbolic link; ovrecon does not write through links inside an output folder")
    return path


def check_output_root(out: str | os.PathLike, dataroot: str | os.PathLike | None = None) -> Path:
    """Return `out` as a Path after refusing ``""``, an existing non-folder, and the dataset's own folders."""
    text = os.fspath(out)
    if not text.strip():
        raise UnsafePathError("--out: empty path (name a run directory)")
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise UnsafePathError(f"--out {path}: exists and is not a folder")
    parent = next((p for p in path.parents if p.exists()), None)
    if parent is not None and not parent.is_dir():
        raise UnsafePathError(f"--out {path}: {parent} is a file, not a folder")
    if dataroot is not None:
        root = Path(dataroot)
        if root.is_file():  # an info pickle: its folder and the dataset's own folders beside it
            root = root.parent
            forbidden = {root.resolve(), *(p.resolve() for p in root.glob("v1.0-*") if p.is_dir())}
            for name in ("samples", "sweeps"):
                forbidden.add((root / name).resolve())
            if path.resolve() in forbidden:
                raise UnsafePathError(f"--out {path}: is the dataset's own folder; choose a separate run directory")
        elif _inside_dataroot(path, root):
            raise UnsafePathError(f"--out {path}: is the dataset's own folder or inside it ({root}); "
                                  "choose a run directory outside the dataset")
    return path


def _inside_dataroot(path: Path, root: Path) -> bool:
    """Return whether `path` is `root` or below it, lexically or once links are resolved.

    The dataroot's own entries may be symbolic links (``samples -> /data/nuscenes/samples``):
    below their targets is inside the dataset too.
    """
    def below(p: Path, top: Path) -> bool:
        return p == top or top in p.parents

    lexical, root_abs = Path(os.path.abspath(path)), Path(os.path.abspath(root))
    resolved, root_real = path.resolve(), root.resolve()
    if below(lexical, root_abs) or below(resolved, root_real):
        return True
    try:
        linked = [entry.resolve() for entry in root.iterdir() if entry.is_symlink() and entry.is_dir()]
    except OSError:
        return False
    return any(below(resolved, target) for target in linked)


def check_regular_file(path: str | os.PathLike, what: str = "file") -> os.stat_result:
    """Return the stat of `path` (links followed) after checking it is a regular file.

    A missing path raises `MissingFileError` ("<what> not found"); a folder, a FIFO, a device
    (``/dev/zero`` behind a link) or a socket raises `CorruptFileError` saying what it is, since
    reading one would block, never end or fail with a confusing message.
    """
    import stat

    from ovrecon.errors import CorruptFileError, MissingFileError

    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise MissingFileError(path, f"{what} not found") from None
    except OSError as exc:
        raise CorruptFileError(path, f"cannot read the {what}: {exc.strerror or exc}") from None
    mode = st.st_mode
    if not stat.S_ISREG(mode):
        kind = ("a folder" if stat.S_ISDIR(mode) else "a FIFO (named pipe)" if stat.S_ISFIFO(mode)
                else "a character device" if stat.S_ISCHR(mode) else "a block device" if stat.S_ISBLK(mode)
                else "a socket" if stat.S_ISSOCK(mode) else "not a regular file")
        raise CorruptFileError(path, f"{what} is {kind}, not a regular file")
    return st


def check_scene_names(scene, samples=None) -> None:
    """Refuse a scene whose name, sample tokens or camera channels would not be plain file names.

    Called before a command's first write, so a hostile table fails with nothing written.
    """
    safe_name(scene.name, "scene name")
    for sample in scene.samples if samples is None else samples:
        safe_name(sample.token, "sample token")
        for channel in sample.cameras:
            safe_name(channel, "camera channel")
