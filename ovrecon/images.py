"""Reading image files from a dataset or a run directory, with one error type for every bad file.

Pillow raises `OSError`, `SyntaxError`, `ValueError` or `DecompressionBombError` (not an
OSError) for truncated, corrupt or huge files; here each becomes `CorruptFileError` naming the
file. Images above `MAX_IMAGE_PIXELS` are refused from their header, before any decoding, so a
30000 x 30000 PNG of a few kilobytes cannot take gigabytes.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ovrecon.errors import CorruptFileError

# nuScenes cameras are 1600 x 900 (1.4 Mpx); 64 Mpx leaves room for any automotive camera.
MAX_IMAGE_PIXELS = 64_000_000


def image_size(path: str | os.PathLike, what: str = "image") -> tuple[int, int]:
    """Return (width, height) of an image file from its header, refusing huge or unreadable files."""
    with _open(Path(path), what) as im:
        return im.size


def read_image(path: str | os.PathLike, mode: str | None = None, what: str = "image") -> np.ndarray:
    """Return the pixels of an image file (converted to `mode`, e.g. "RGB", when given)."""
    path = Path(path)
    with _open(path, what) as im:
        try:
            return np.asarray(im.convert(mode) if mode else im)
        except (OSError, SyntaxError, ValueError) as exc:
            raise CorruptFileError(path, f"unreadable {what}: {' '.join(str(exc).split())}") from None


def _open(path: Path, what: str):
    from PIL import Image

    from ovrecon.paths import check_regular_file

    check_regular_file(path, what)  # a FIFO would block Pillow's read, a folder say "not found"
    try:
        im = Image.open(path)
    except Image.DecompressionBombError as exc:
        raise CorruptFileError(path, f"{what} is above the limit of {MAX_IMAGE_PIXELS:,} pixels, too large to decode "
                                     f"({' '.join(str(exc).split())[:120]})") from None
    except (OSError, SyntaxError, ValueError) as exc:
        raise CorruptFileError(path, f"unreadable {what}: {' '.join(str(exc).split())}") from None
    width, height = im.size
    if width * height > MAX_IMAGE_PIXELS:
        im.close()
        raise CorruptFileError(path, f"{what} of {width} x {height} pixels is above the limit of "
                                     f"{MAX_IMAGE_PIXELS:,} pixels")
    return im


def camera_record(image) -> str:
    """Return how errors name a camera image's record: its channel and sample_data token."""
    return f"{image.channel} sample_data {image.token}" if image.token else image.channel


def check_camera_image(image) -> tuple[int, int]:
    """Return (width, height) of a `CameraImage`'s file after checking its header against the declared size.

    Only the header is read. A file of another size than its record declares (320 x 180 declared
    1600 x 900) is refused: the camera would project at the wrong scale and write masks of the
    declared size.
    """
    from ovrecon.dataset.schema import check_image_file

    return check_image_file(image.path, image.camera.width, image.camera.height, camera_record(image))


def read_camera_image(image, mode: str = "RGB") -> np.ndarray:
    """Return the pixels of a `CameraImage` [H, W, 3] after `check_camera_image` (header first, then decoding)."""
    check_camera_image(image)
    return read_image(image.path, mode, what="camera image")


def check_camera_images(samples) -> None:
    """Read the header of every camera image of `samples`: missing, unreadable, huge or mis-sized files fail here.

    Called before a command's first write, so a 30000 x 30000 image stops the run with nothing
    written instead of being decoded (Pillow's own guard can be switched off by other libraries),
    and an image whose size differs from its record's stops it before any mask is written.
    """
    for sample in samples:
        for image in sample.cameras.values():
            check_camera_image(image)
