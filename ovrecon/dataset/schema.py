"""The validation layer at the readers' edge: one small named check per kind of value a record holds.

Every reader (the nuScenes tables, the mmdet3d v1.x and v0.x infos, camera images) calls these on
the values it hands on, so the stages downstream receive values that are typed, finite, bounded and
consistent, and never re-check them. Each check returns the value it accepted (converted: an int,
a float64 array) or raises `CorruptFileError` naming the file, the record and the field in one line::

    <path>: <record>: field '<field>': <problem>

`record` is printed as given, so each reader names its records its own way: ``row <token>`` for a
nuScenes table, ``data_list[3]`` for an info pickle, ``images.CAM_FRONT`` and so on; an empty
record leaves that part out.

Bounds (each a module constant, documented in docs/reliability.md):

- poses: finite, rotation orthonormal (det +1, |R R^T - I| <= 1e-5; a quaternion of norm in
  [0.9, 1.1]), translation within ``MAX_TRANSLATION_M`` = 1e7 m of the origin (a planet-sized box:
  1e308 used to pass with numpy overflow warnings); a sensor's mounting offset within
  ``MAX_MOUNT_OFFSET_M`` = 1e3 m of the ego origin;
- intrinsics: 3 x 3, finite, last row [0, 0, 1], focal lengths in [``MIN_FOCAL_PX``,
  ``MAX_FOCAL_PX``] = [1, 1e5] px, skew at most 1e5 px, principal point within one image size of the
  image (cx in [-width, 2 width], cy in [-height, 2 height]);
- image sizes: integers in [``MIN_IMAGE_SIDE``, ``MAX_IMAGE_SIDE``] = [16, 16384] px, and an image
  file's header (read without decoding) must give exactly the declared size;
- timestamps: integer microseconds between 2000-01-01 and 2100-01-01 (`TIMESTAMP_RANGE_US`); a
  keyframe's sensor data within ``KEYFRAME_TOLERANCE_US`` = 0.1 s of its sample (nuScenes cameras
  fire within about 45 ms of the LiDAR sweep they are paired with; 0.1 s is one LiDAR period at
  10 Hz, so a camera of another keyframe, 0.5 s away, is refused);
- one sensor per channel in a sample: two CAM_FRONT records used to drop one silently.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ovrecon.errors import CorruptFileError, DatasetError

MAX_TRANSLATION_M = 1e7
MAX_MOUNT_OFFSET_M = 1e3
ORTHONORMAL_TOL = 1e-5
MIN_FOCAL_PX = 1.0
MAX_FOCAL_PX = 1e5
MIN_IMAGE_SIDE = 16
MAX_IMAGE_SIDE = 16384
TIMESTAMP_RANGE_US = (946_684_800_000_000, 4_102_444_800_000_000)  # 2000-01-01 .. 2100-01-01 UTC
KEYFRAME_TOLERANCE_US = 100_000

__all__ = [
    "KEYFRAME_TOLERANCE_US", "MAX_FOCAL_PX", "MAX_IMAGE_SIDE", "MAX_MOUNT_OFFSET_M", "MAX_TRANSLATION_M",
    "MIN_FOCAL_PX", "MIN_IMAGE_SIDE", "TIMESTAMP_RANGE_US",
    "MAX_BOX_SIDE_M", "as_corrupt", "bad_record", "check_box", "check_image_file", "check_image_size", "check_intrinsics", "check_keyframe_timestamps",
    "check_pose", "check_timestamp_us", "check_transform", "check_unique_channels",
]


def bad_record(path: str | os.PathLike, record: str, field: str | None, problem: str) -> CorruptFileError:
    """Return the one-line `CorruptFileError` ``<path>: <record>: field '<field>': <problem>``."""
    parts = [p for p in (record, f"field '{field}'" if field else "", problem) if p]
    return CorruptFileError(path, ": ".join(" ".join(str(p).split()) for p in parts))


def _short(value, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _floats(path, record, field, value, shape: tuple[int, ...]) -> np.ndarray:
    """Return `value` as a finite float64 array of `shape`, or the error naming what it got."""
    if isinstance(value, (str, bytes, dict)) or value is None:
        raise bad_record(path, record, field, f"expected numbers of shape {shape}, got {_short(value)}")
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise bad_record(path, record, field, f"expected numbers of shape {shape}, got {_short(value)}") from None
    if array.shape != shape:
        raise bad_record(path, record, field, f"expected shape {shape}, got {array.shape}")
    if not np.isfinite(array).all():
        raise bad_record(path, record, field, f"{int((~np.isfinite(array)).sum())} non-finite value(s) (NaN or inf)")
    return array


def _check_rotation(path, record, field, R: np.ndarray) -> None:
    error = float(np.abs(R @ R.T - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if not error <= ORTHONORMAL_TOL or det < 0:
        raise bad_record(path, record, field, f"rotation is not orthonormal (|R R^T - I| = {error:.2e}, det = {det:.4f})")


def _check_translation(path, record, field, t: np.ndarray, limit: float) -> None:
    largest = float(np.abs(t).max())
    if largest > limit:
        why = " (not a position on Earth)" if limit >= MAX_TRANSLATION_M else ""
        raise bad_record(path, record, field, f"translation {largest:.3g} m is beyond the bound of {limit:g} m{why}")


def check_pose(path: str | os.PathLike, record: str, rotation, translation, *, rotation_field: str = "rotation",
               translation_field: str = "translation", max_translation: float = MAX_TRANSLATION_M) -> np.ndarray:
    """Return the 4 x 4 float64 matrix of a pose given as a wxyz quaternion and a translation, checked.

    Args:
        path, record: named in the error (``sample_data.json``, ``row <token>``).
        rotation: [4] unit quaternion, wxyz (scalar first); its norm must lie in [0.9, 1.1].
        translation: [3] metres; each coordinate at most `max_translation` in magnitude.
        rotation_field, translation_field: the field names the error gives.
        max_translation: `MAX_TRANSLATION_M` for ego poses, `MAX_MOUNT_OFFSET_M` for sensor mounts.
    """
    q = _floats(path, record, rotation_field, rotation, (4,))
    t = _floats(path, record, translation_field, translation, (3,))
    with np.errstate(over="ignore"):  # a quaternion of 1e200s has norm inf: refused below, without a warning
        norm = float(np.linalg.norm(q))
    if not 0.9 < norm < 1.1:
        raise bad_record(path, record, rotation_field, f"quaternion norm {norm:.4g} is not ~1 (wxyz expected)")
    _check_translation(path, record, translation_field, t, max_translation)
    w, x, y, z = q / norm
    M = np.eye(4)
    M[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                 [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                 [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]
    M[:3, 3] = t
    return M


def check_transform(path: str | os.PathLike, record: str, field: str, matrix,
                    max_translation: float = MAX_TRANSLATION_M) -> np.ndarray:
    """Return a 4 x 4 rigid transform (``ego2global``, ``lidar2ego``...) as float64, checked.

    Finite, last row [0, 0, 0, 1], rotation block orthonormal with det +1, translation within
    `max_translation` metres.
    """
    M = _floats(path, record, field, matrix, (4, 4))
    if not np.allclose(M[3], [0, 0, 0, 1]):
        raise bad_record(path, record, field, f"last row must be [0, 0, 0, 1], got {M[3].tolist()}")
    _check_rotation(path, record, field, M[:3, :3])
    _check_translation(path, record, field, M[:3, 3], max_translation)
    return M


MAX_BOX_SIDE_M = 1e3  # the longest nuScenes boxes (bendy buses, trailers) are about 20 m


def check_box(path: str | os.PathLike, record: str, center, size, *, center_field: str = "translation",
              size_field: str = "size") -> tuple[np.ndarray, np.ndarray]:
    """Return a box's centre [3] and size [3] (float64) after checking them: finite, the centre within
    `MAX_TRANSLATION_M`, each side in (0, `MAX_BOX_SIDE_M`] metres. The orientation is checked by the box itself.
    """
    c = _floats(path, record, center_field, center, (3,))
    wlh = _floats(path, record, size_field, size, (3,))
    _check_translation(path, record, center_field, c, MAX_TRANSLATION_M)
    if not (wlh > 0).all() or wlh.max() > MAX_BOX_SIDE_M:
        raise bad_record(path, record, size_field, f"box sides {wlh.tolist()} m must lie in (0, {MAX_BOX_SIDE_M:g}]")
    return c, wlh


def check_intrinsics(path: str | os.PathLike, record: str, field: str, K,
                     width: int | None = None, height: int | None = None) -> np.ndarray:
    """Return a 3 x 3 pinhole matrix K as float64, checked.

    Finite, last row [0, 0, 1], fx and fy in [`MIN_FOCAL_PX`, `MAX_FOCAL_PX`], skew at most
    `MAX_FOCAL_PX`; with `width`/`height` given, the principal point within one image size of the
    image (cx in [-width, 2 width], cy in [-height, 2 height]).
    """
    K = _floats(path, record, field, K, (3, 3))
    if not np.allclose(K[2], [0, 0, 1]):
        raise bad_record(path, record, field, f"last row must be [0, 0, 1], got {K[2].tolist()}")
    fx, fy = float(K[0, 0]), float(K[1, 1])
    if not (MIN_FOCAL_PX <= fx <= MAX_FOCAL_PX and MIN_FOCAL_PX <= fy <= MAX_FOCAL_PX):
        raise bad_record(path, record, field, f"focal lengths must lie in [{MIN_FOCAL_PX:g}, {MAX_FOCAL_PX:g}] px, "
                                              f"got fx={fx:g}, fy={fy:g}")
    if abs(K[0, 1]) > MAX_FOCAL_PX or K[1, 0] != 0 or K[2, 0] != 0:
        raise bad_record(path, record, field, f"skew {K[0, 1]:g} or a non-zero K[1][0] is not a pinhole camera")
    cx, cy = float(K[0, 2]), float(K[1, 2])
    if width is not None and height is not None:
        if not (-width <= cx <= 2 * width and -height <= cy <= 2 * height):
            raise bad_record(path, record, field, f"principal point ({cx:g}, {cy:g}) lies far outside the "
                                                  f"{width} x {height} image")
    elif abs(cx) > 2 * MAX_IMAGE_SIDE or abs(cy) > 2 * MAX_IMAGE_SIDE:
        raise bad_record(path, record, field, f"principal point ({cx:g}, {cy:g}) beyond {2 * MAX_IMAGE_SIDE} px")
    return K


def _integer(path, record, field, value) -> int:
    if isinstance(value, float) and value.is_integer() and abs(value) < 2**63:
        value = int(value)
    if isinstance(value, np.integer):
        value = int(value)
    if not isinstance(value, int) or isinstance(value, bool):
        raise bad_record(path, record, field, f"expected an integer, got {_short(value)}")
    return value


def check_image_size(path: str | os.PathLike, record: str, width, height,
                     fields: tuple[str, str] = ("width", "height")) -> tuple[int, int]:
    """Return (width, height) as ints after checking each lies in [`MIN_IMAGE_SIDE`, `MAX_IMAGE_SIDE`] px."""
    out = []
    for field, value in zip(fields, (width, height)):
        value = _integer(path, record, field, value)
        if not MIN_IMAGE_SIDE <= value <= MAX_IMAGE_SIDE:
            raise bad_record(path, record, field, f"image side {value} px outside [{MIN_IMAGE_SIDE}, {MAX_IMAGE_SIDE}]")
        out.append(value)
    return out[0], out[1]


def check_timestamp_us(path: str | os.PathLike, record: str, field: str, value) -> int:
    """Return a timestamp as int microseconds after checking it lies between 2000 and 2100 (`TIMESTAMP_RANGE_US`).

    A float is accepted when it is a whole number (JSON writers turn big ints into 1.5e15);
    1e30, negative values, seconds (1.6e9) and nanoseconds (1.6e18) are refused.
    """
    if isinstance(value, float) and not math.isfinite(value):
        raise bad_record(path, record, field, f"timestamp {value!r} is not finite")
    value = _integer(path, record, field, value)
    low, high = TIMESTAMP_RANGE_US
    if not low <= value < high:
        raise bad_record(path, record, field, f"timestamp {value} us is not a time between 2000 and 2100 "
                                              "(microseconds since 1970 expected)")
    return value


def check_keyframe_timestamps(path: str | os.PathLike, record: str, sample_timestamp: int,
                              keyframes: dict[str, tuple[str, int]],
                              tolerance_us: int = KEYFRAME_TOLERANCE_US) -> None:
    """Refuse a sample whose keyframe sensor data lie more than `tolerance_us` from the sample's timestamp.

    Args:
        path, record: the sample's file and record (named in the error).
        sample_timestamp: the sample's timestamp (us).
        keyframes: channel -> (the sensor data's record label, its timestamp in us).
        tolerance_us: `KEYFRAME_TOLERANCE_US` (0.1 s) by default.
    """
    for channel, (sd_record, timestamp) in keyframes.items():
        gap = timestamp - sample_timestamp
        if abs(gap) > tolerance_us:
            raise bad_record(path, record, "timestamp", f"{sample_timestamp} is {gap / 1e6:+.3f} s from its {channel} "
                                                        f"keyframe ({sd_record}); at most {tolerance_us / 1e6:g} s apart")


def check_unique_channels(path: str | os.PathLike, record: str, channels: Iterable[tuple[str, str]]) -> None:
    """Refuse two sensor records of one channel (one would be dropped silently).

    Args:
        record: the record holding them (``sample <token>``), or "" for a whole table (``sensor.json``).
        channels: (record label, channel) for every sensor (or keyframe sensor data) record.
    """
    seen: dict[str, str] = {}
    for sd_record, channel in channels:
        if channel in seen:
            raise bad_record(path, record, None, f"two records of channel {channel} ({seen[channel]} and "
                                                 f"{sd_record}); one sensor per channel expected")
        seen[channel] = sd_record


def check_image_file(image_path: str | os.PathLike, width: int, height: int, record: str = "",
                     what: str = "camera image") -> tuple[int, int]:
    """Return (width, height) of an image file read from its header only, refusing one of another size.

    The declared size is what cameras are projected with: a 320 x 180 file declared 1600 x 900
    would give masks at the wrong scale. Missing, unreadable and huge files are refused as
    `ovrecon.images.image_size` does (header first, 64 Mpx at most); nothing is decoded here.
    """
    from ovrecon.images import image_size

    image_path = Path(image_path)
    actual = image_size(image_path, what)
    if actual != (width, height):
        where = f" ({record})" if record else ""
        raise CorruptFileError(image_path, f"{what} is {actual[0]} x {actual[1]} px but its record{where} declares "
                                           f"{width} x {height}")
    return actual


def as_corrupt(exc: Exception, path, record: str) -> DatasetError:
    """Return a one-line `CorruptFileError` for an error a value raised inside a record (OverflowError, RecursionError...).

    For a reader's ``except (OverflowError, RecursionError, TypeError, ValueError) as exc: raise
    as_corrupt(exc, path, f"data_list[{i}]") from None``; an ovrecon error passes through unchanged.
    """
    if isinstance(exc, DatasetError):
        return exc
    if isinstance(exc, RecursionError):
        return bad_record(path, record, None, "values nested too deeply")
    return bad_record(path, record, None, f"malformed value ({type(exc).__name__}: {' '.join(str(exc).split())[:120]})")
