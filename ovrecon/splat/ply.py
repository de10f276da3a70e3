"""The standard 3DGS PLY: write and read Gaussians as common splat viewers and gsplat do.

Convention:
    Binary little-endian, one float32 vertex property each, in this order: ``x y z``,
    ``nx ny nz`` (zeros), ``f_dc_0..2`` (SH degree-0 coefficients), ``f_rest_*`` (the higher SH
    bands, channel-major: all of red's coefficients, then green's, then blue's; 3 ((d + 1)^2 - 1)
    of them for SH degree d, 45 for the default d = 3, zeros where the cloud has fewer fitted
    coefficients), ``opacity`` (a logit), ``scale_0..2`` (log standard deviations), ``rot_0..3``
    (a wxyz quaternion, scalar first), then Lang-BAGS' language latents ``lang_0..k-1`` when the
    cloud has them (viewers ignore properties they do not know). Extra ``f_*`` feature columns are not written. Degree 3
    is what the reference 3DGS loader (graphdeco-inria ``GaussianModel.load_ply``) expects by
    default; degree 0 (no ``f_rest_*``) is the smallest file, for viewers that show colours only.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ovrecon.atomic import write_bytes
from ovrecon.errors import CorruptFileError, InvalidValueError, MissingFileError, ShapeError

SH_C0 = 0.28209479177387814  # Y_0^0; colour = 0.5 + SH_C0 * f_dc
SH_DEGREES = (0, 1, 2, 3)
DEFAULT_SH_DEGREE = 3  # the reference 3DGS loader's default max_sh_degree


def sh_rest_count(sh_degree: int) -> int:
    """Return the number of higher-band SH coefficients per colour channel of an SH degree ((d + 1)^2 - 1)."""
    if sh_degree not in SH_DEGREES:
        raise InvalidValueError(f"sh_degree: expected one of {SH_DEGREES}, got {sh_degree!r}")
    return (sh_degree + 1) ** 2 - 1


@dataclass(frozen=True, eq=False)
class GaussianCloud:
    """Gaussians as arrays: means [N, 3], quats [N, 4] wxyz, log_scales [N, 3], opacity_logits [N],
    sh_dc [N, 3], sh_rest [N, K, 3] (K = 0 for SH degree 0), lang [N, L] (L = 0 without language
    latents), all float32."""

    means: np.ndarray
    quats: np.ndarray
    log_scales: np.ndarray
    opacity_logits: np.ndarray
    sh_dc: np.ndarray
    sh_rest: np.ndarray | None = None
    lang: np.ndarray | None = None

    def __post_init__(self):
        n = len(self.means)
        for name, shape in (("means", (n, 3)), ("quats", (n, 4)), ("log_scales", (n, 3)),
                            ("opacity_logits", (n,)), ("sh_dc", (n, 3))):
            value = np.asarray(getattr(self, name), dtype=np.float32)
            if value.shape != shape:
                raise ShapeError(f"{name}: expected shape {shape}, got {value.shape}")
            object.__setattr__(self, name, value)
        rest = np.zeros((n, 0, 3), np.float32) if self.sh_rest is None else np.asarray(self.sh_rest, np.float32)
        if rest.ndim != 3 or rest.shape[0] != n or rest.shape[2] != 3:
            raise ShapeError(f"sh_rest: expected shape ({n}, K, 3), got {rest.shape}")
        object.__setattr__(self, "sh_rest", rest)
        lang = np.zeros((n, 0), np.float32) if self.lang is None else np.asarray(self.lang, np.float32)
        if lang.ndim != 2 or lang.shape[0] != n:
            raise ShapeError(f"lang: expected shape ({n}, L), got {lang.shape}")
        object.__setattr__(self, "lang", lang)

    def __len__(self) -> int:
        return len(self.means)

    @property
    def colours(self) -> np.ndarray:
        """Return the SH-0 RGB colours [N, 3] (0.5 + C0 f_dc, unclipped)."""
        return 0.5 + SH_C0 * self.sh_dc


def _property_names(rest_count: int, lang_count: int = 0) -> list[str]:
    names = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
    names += [f"f_rest_{i}" for i in range(rest_count)]
    names += ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    names += [f"lang_{i}" for i in range(lang_count)]
    return names


def write_ply(path: str | os.PathLike, cloud: GaussianCloud, sh_degree: int = DEFAULT_SH_DEGREE) -> None:
    """Atomically write `cloud` as a binary little-endian 3DGS PLY of SH degree `sh_degree` at `path`.

    The cloud's higher SH bands (``sh_rest``, K coefficients per channel) are padded with zeros
    to the degree's ``(d + 1)^2 - 1``; a cloud with more fitted coefficients than the degree holds
    is refused rather than cut.
    """
    n, fitted = len(cloud), cloud.sh_rest.shape[1]
    k = sh_rest_count(sh_degree)
    if fitted > k:
        raise InvalidValueError(f"sh_degree: {sh_degree} holds {k} higher SH coefficients per channel, "
                                f"the cloud has {fitted}; write it with a higher sh_degree")
    sh_rest = np.zeros((n, k, 3), np.float32)
    sh_rest[:, :fitted] = cloud.sh_rest
    rest = sh_rest.transpose(0, 2, 1).reshape(n, 3 * k)  # channel-major
    columns = [cloud.means, np.zeros((n, 3), np.float32), cloud.sh_dc, rest, cloud.opacity_logits[:, None],
               cloud.log_scales, cloud.quats, cloud.lang]
    data = np.ascontiguousarray(np.concatenate(columns, axis=1), dtype="<f4")
    names = _property_names(3 * k, cloud.lang.shape[1])
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {n}"]
    header += [f"property float {name}" for name in names] + ["end_header"]
    write_bytes(path, ("\n".join(header) + "\n").encode("ascii") + data.tobytes())


_TYPES = {"float": "f4", "float32": "f4", "double": "f8", "float64": "f8", "uchar": "u1", "uint8": "u1",
          "char": "i1", "int8": "i1", "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
          "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4"}


MAX_HEADER_BYTES = 1 << 16  # a 3DGS header with 45 f_rest and 512 language properties is ~15 kB
MAX_COORDINATE_M = 1e7  # as dataset poses: a mean farther than this is no position on Earth
MAX_ABS_LOG_SCALE = 40.0  # exp(2 * 40) still fits float32 covariances; 3DGS scales live within [-15, 5]
_REQUIRED = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity", "scale_0", "scale_1", "scale_2",
             "rot_0", "rot_1", "rot_2", "rot_3"]


@dataclass(frozen=True)
class _Element:
    name: str
    count: int
    props: list  # (name, numpy dtype string); empty when the element has a list property
    has_list: bool


def _read_header(path: Path, f) -> tuple[list[_Element], int]:
    """Return the header's elements and the byte offset where the body starts (reading at most `MAX_HEADER_BYTES`)."""
    head = f.read(MAX_HEADER_BYTES)
    end = head.find(b"end_header\n")
    if not head.startswith(b"ply") or end < 0:
        more = " within its first 64 KiB" if len(head) == MAX_HEADER_BYTES else ""
        raise CorruptFileError(path, f"not a PLY file (no 'ply' magic or 'end_header'{more})")
    lines = head[:end].decode("ascii", "replace").splitlines()
    if "format binary_little_endian 1.0" not in lines:
        raise CorruptFileError(path, "only binary_little_endian 1.0 PLY is supported")
    elements: list[_Element] = []
    for number, line in enumerate(lines, 1):
        parts = line.split()
        if parts[:1] == ["element"]:
            if len(parts) != 3 or not parts[2].isdigit():
                raise CorruptFileError(path, f"header line {number}: {line[:80]!r}: the element count must be a "
                                             "non-negative integer")
            elements.append(_Element(parts[1], int(parts[2]), [], False))
        elif parts[:1] == ["property"]:
            if not elements:
                raise CorruptFileError(path, f"header line {number}: property before any element")
            element = elements[-1]
            if len(parts) >= 2 and parts[1] == "list":
                elements[-1] = _Element(element.name, element.count, element.props, True)
                continue
            if len(parts) != 3 or parts[1] not in _TYPES:
                raise CorruptFileError(path, f"unsupported {element.name} property '{line[:80]}'")
            if any(name == parts[2] for name, _ in element.props):
                raise CorruptFileError(path, f"header line {number}: duplicate {element.name} property '{parts[2]}'")
            element.props.append((parts[2], "<" + _TYPES[parts[1]]))
    return elements, end + len(b"end_header\n")


def read_ply(path: str | os.PathLike) -> GaussianCloud:
    """Return the `GaussianCloud` of a binary little-endian 3DGS PLY (any property order, float or double).

    The header is read first (at most 64 KiB) and the vertex count checked against the file's
    size before the body is read, so a header claiming 10^12 vertices fails at once; only the
    vertex element's bytes are read. Refused, naming the file (and the vertex): a count that is
    not a non-negative integer, zero vertices, a duplicate property, a list property in the vertex
    element, a non-finite value, a mean beyond `MAX_COORDINATE_M`, a log-scale beyond
    `MAX_ABS_LOG_SCALE` and a zero quaternion.
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "PLY file not found")
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        elements, offset = _read_header(path, f)
        vertex = next((e for e in elements if e.name == "vertex"), None)
        if vertex is None:
            raise CorruptFileError(path, "no vertex element")
        for element in elements[: elements.index(vertex) + 1]:
            if element.has_list:
                raise CorruptFileError(path, f"element '{element.name}' has a list property; a 3DGS PLY's vertices "
                                             "come first and hold plain values")
            offset += element.count * np.dtype(element.props).itemsize if element is not vertex else 0
        if vertex.count == 0:
            raise CorruptFileError(path, "the PLY holds 0 vertices (no Gaussians)")
        dtype = np.dtype(vertex.props)
        need, have = vertex.count * dtype.itemsize, max(size - offset, 0)
        if have < need:
            raise CorruptFileError(path, f"truncated: {vertex.count} vertices need {need} bytes, got {have}")
        f.seek(offset)
        v = np.fromfile(f, dtype=dtype, count=vertex.count)
    if len(v) != vertex.count:
        raise CorruptFileError(path, f"truncated: {vertex.count} vertices need {need} bytes (the file shrank while read)")
    count = vertex.count
    names = set(dtype.names)
    missing = [r for r in _REQUIRED if r not in names]
    if missing:
        raise CorruptFileError(path, f"missing 3DGS properties {missing}")
    stack = lambda keys: np.stack([v[key].astype(np.float32) for key in keys], axis=1)  # noqa: E731
    rest_keys = sorted((k for k in names if re.fullmatch(r"f_rest_\d+", k)), key=lambda k: int(k[7:]))
    if len(rest_keys) % 3:
        raise CorruptFileError(path, f"{len(rest_keys)} f_rest_* properties is not a multiple of 3")
    lang_keys = sorted((k for k in names if re.fullmatch(r"lang_\d+", k)), key=lambda k: int(k[5:]))
    if lang_keys != [f"lang_{i}" for i in range(len(lang_keys))]:
        raise CorruptFileError(path, f"language properties {lang_keys} are not lang_0..lang_{len(lang_keys) - 1}")
    _check_values(path, v, _REQUIRED + rest_keys + lang_keys)
    rest = stack(rest_keys).reshape(count, 3, -1).transpose(0, 2, 1) if rest_keys else None
    return GaussianCloud(
        means=stack(["x", "y", "z"]),
        quats=stack(["rot_0", "rot_1", "rot_2", "rot_3"]),
        log_scales=stack(["scale_0", "scale_1", "scale_2"]),
        opacity_logits=v["opacity"].astype(np.float32),
        sh_dc=stack(["f_dc_0", "f_dc_1", "f_dc_2"]),
        sh_rest=rest,
        lang=stack(lang_keys) if lang_keys else None,
    )


def _check_values(path: Path, v: np.ndarray, keys: list[str]) -> None:
    """Refuse the first vertex holding a non-finite value, an absurd mean or scale, or a zero quaternion."""
    def refuse(mask: np.ndarray, problem: str):
        index = int(np.flatnonzero(mask)[0])
        raise CorruptFileError(path, f"vertex {index}: {problem(index)} ({int(mask.sum())} vertex(es) in all)")

    for key in keys:
        values = v[key].astype(np.float32)
        bad = ~np.isfinite(values)
        if bad.any():
            refuse(bad, lambda i, key=key, values=values: f"property '{key}' is {float(values[i])} (NaN or inf)")
    for key in ("x", "y", "z"):
        far = np.abs(v[key].astype(np.float64)) > MAX_COORDINATE_M
        if far.any():
            refuse(far, lambda i, key=key: f"mean '{key}' = {float(v[key][i]):.3g} m is beyond {MAX_COORDINATE_M:g} m")
    for key in ("scale_0", "scale_1", "scale_2"):
        big = np.abs(v[key].astype(np.float64)) > MAX_ABS_LOG_SCALE
        if big.any():
            refuse(big, lambda i, key=key: f"log-scale '{key}' = {float(v[key][i]):.3g} is beyond "
                                           f"+-{MAX_ABS_LOG_SCALE:g} (a scale of e^{float(v[key][i]):.0f} m)")
    norm = np.sqrt(sum(v[f"rot_{j}"].astype(np.float64) ** 2 for j in range(4)))
    zero = norm < 1e-8
    if zero.any():
        refuse(zero, lambda i: "quaternion rot_0..rot_3 is zero (no rotation)")
