"""The compiled CPU compositor ("cpp" backend): the rules of `ovrecon.splat.composite` in C++.

`ovrecon/splat/kernels/composite_cpu.cpp` (plain C ABI, OpenMP) is compiled on first use with the
system C++ compiler (``$CXX``, else ``c++``/``g++``) into ``$TORCH_EXTENSIONS_DIR`` (the Makefile
points it at ``.venv/tmp/torch_extensions``; torch's default cache otherwise), under a name that
hashes the source, the flags, the compiler and the CPU model, so a cached build is reused only
where it was made (it is built with ``-march=native``); later processes just load it. It takes
the same `TileBins` as the torch path and returns the same five outputs; the forward walks each
pixel's depth-sorted list front to back and stops at the 3DGS transmittance cut-off, saving the
final transmittance and the number of entries walked; the backward walks those entries back to
front from that state (no second forward). Per-(tile, splat) gradient rows come back from C and
are reduced to splats here with ``index_add_``. docs/rasterizer.md says why C++ (and not numba).

Convention:
    ``kernel_status()`` never raises: a missing compiler or a failed build becomes one line
    (``available=False, reason=...``), logged once as a warning; ``backend="auto"`` then keeps
    the torch compositor, ``backend="cpp"`` raises `ExtensionBuildError` with that line.

    python -m ovrecon.splat.composite_cpp    # build (or load the cached build) and say which
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ovrecon.errors import ExtensionBuildError, InvalidValueError

log = logging.getLogger(__name__)

SOURCE = Path(__file__).with_name("kernels") / "composite_cpu.cpp"
LIBRARY_NAME = "ovrecon_composite_cpu"
ABI_VERSION = 1
# No -ffast-math and no FMA contraction: the cut-offs (1/255, 0.99, 1e-4) must compare as in torch;
# -fno-trapping-math lets the masked comparisons vectorise (FP exceptions are not used, results are unchanged).
# -fopenmp links libgomp.so.1, which resolves to the copy torch has already loaded (one thread pool).
FLAGS = ["-O3", "-std=c++17", "-fPIC", "-shared", "-fopenmp", "-ffp-contract=off", "-fno-trapping-math", "-fno-math-errno"]
NATIVE = ["-march=native"]
PAIR_ROW = 7  # gradient row per (tile, splat) pair: mean x/y, conic A/B/C, opacity, depth, then the D features
BUILD_TIMEOUT_S = 600


@dataclass(frozen=True)
class KernelStatus:
    """Whether the compiled compositor can be used here, and why not."""

    available: bool
    reason: str = ""
    library: str = ""  # the shared library loaded
    build_s: float | None = None  # seconds spent compiling (0 when a cached build was loaded)


_STATUS: KernelStatus | None = None
_LIB = None


def _compiler() -> str | None:
    for name in ([os.environ["CXX"]] if os.environ.get("CXX") else ["c++", "g++", "clang++"]):
        found = shutil.which(name)
        if found:
            return found
    return None


def _build_root() -> Path:
    root = os.environ.get("TORCH_EXTENSIONS_DIR")
    if not root:
        from torch.utils.cpp_extension import get_default_build_root

        root = get_default_build_root()
    return Path(root)


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text(errors="replace").splitlines():
            if line.startswith(("model name", "flags", "Features")):
                return line
    except OSError:
        pass
    return platform.processor()


def _library_path(compiler: str, flags: list[str]) -> Path:
    version = subprocess.run([compiler, "--version"], capture_output=True, text=True, timeout=60).stdout
    key = hashlib.sha256()
    for part in (SOURCE.read_bytes(), " ".join(flags).encode(), version.encode(), _cpu_model().encode(),
                 platform.machine().encode()):
        key.update(part)
        key.update(b"\0")
    return _build_root() / LIBRARY_NAME / f"{LIBRARY_NAME}_{key.hexdigest()[:16]}.so"


def _compile(compiler: str, flags: list[str], target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f"{target.stem}.{os.getpid()}.tmp.so")
    try:
        done = subprocess.run([compiler, *flags, str(SOURCE), "-o", str(tmp)], capture_output=True, text=True,
                              timeout=BUILD_TIMEOUT_S)
        if done.returncode != 0:
            lines = (done.stderr or done.stdout).splitlines()
            first = next((ln.strip() for ln in lines if "error" in ln.lower()), lines[0] if lines else "no output")
            raise ExtensionBuildError(f"{compiler} failed on {SOURCE.name}: {first[:300]}")
        os.replace(tmp, target)  # atomic: a concurrent process sees no library or a whole one
    except subprocess.TimeoutExpired as exc:
        raise ExtensionBuildError(f"{compiler} took over {BUILD_TIMEOUT_S} s on {SOURCE.name}") from exc
    finally:
        tmp.unlink(missing_ok=True)


def _declare(lib) -> None:
    p, i64, i32 = ctypes.c_void_p, ctypes.c_int64, ctypes.c_int
    common = [p, p, p, p, p, p, i64, p, p, p, i64, i64, i64, i64, i64, i64, i32]
    for dt in ("f32", "f64"):
        getattr(lib, f"ovr_forward_{dt}").argtypes = common + [p] * 7
        getattr(lib, f"ovr_forward_{dt}").restype = None
        getattr(lib, f"ovr_backward_{dt}").argtypes = common + [p] * 6
        getattr(lib, f"ovr_backward_{dt}").restype = None
    lib.ovr_abi_version.restype = ctypes.c_int
    if lib.ovr_abi_version() != ABI_VERSION:
        raise ExtensionBuildError(f"{SOURCE.name}: ABI version {lib.ovr_abi_version()}, expected {ABI_VERSION}")


def _build():
    """Return (ctypes library, path, seconds compiling)."""
    import torch  # noqa: F401  (loads torch's libgomp first, so the kernel's OpenMP resolves to it)

    compiler = _compiler()
    if compiler is None:
        raise ExtensionBuildError("no C++ compiler on PATH (set CXX, or on Debian/Ubuntu: apt-get install g++)")
    t0 = time.perf_counter()
    built = 0.0
    for flags in (FLAGS + NATIVE, FLAGS):  # a compiler without -march=native gets the portable build
        target = _library_path(compiler, flags)
        try:
            if not target.is_file():
                _compile(compiler, flags, target)
                built = time.perf_counter() - t0
            lib = ctypes.CDLL(str(target))
            _declare(lib)
            return lib, target, built
        except (ExtensionBuildError, OSError) as exc:
            error = exc
    raise ExtensionBuildError(str(error)) from error


def kernel_status() -> KernelStatus:
    """Return the `KernelStatus` of the compiled compositor, building it on the first call of a process."""
    global _STATUS, _LIB
    if _STATUS is None:
        try:
            _LIB, path, built = _build()
            _STATUS = KernelStatus(True, library=str(path), build_s=built)
        except (ExtensionBuildError, OSError, subprocess.SubprocessError) as exc:
            _STATUS = KernelStatus(False, str(exc))
            log.warning("compiled CPU rasterizer unavailable, using the torch backend: %s", exc)
    return _STATUS


def _kernel():
    status = kernel_status()
    if not status.available:
        raise ExtensionBuildError(f"RasterConfig.backend='cpp': {status.reason}")
    return _LIB


def _ptr(t) -> int:
    return t.data_ptr()


def _common_args(tensors, extents, bins, num_views, width, height):
    import torch

    return ([_ptr(t) for t in tensors] + [_ptr(extents), tensors[4].shape[1], _ptr(bins.splats), _ptr(bins.starts),
                                         _ptr(bins.counts), num_views, width, height, bins.tile_size, bins.tiles_x,
                                         bins.tiles_y, torch.get_num_threads()])


def _check_bins(bins, num_views, means2d):
    import torch

    if bins.extents is None:
        raise InvalidValueError("composite_cpp: TileBins without extents (made by an old bin_splats?)")
    n_tiles = num_views * bins.tiles_x * bins.tiles_y
    if bins.starts.numel() != n_tiles or bins.counts.numel() != n_tiles:
        raise InvalidValueError(f"composite_cpp: bins hold {bins.starts.numel()} tiles, the tiling has {n_tiles}")
    for name, t in (("splats", bins.splats), ("starts", bins.starts), ("counts", bins.counts)):
        if t.dtype != torch.long or not t.is_contiguous() or t.is_cuda:
            raise InvalidValueError(f"composite_cpp: bins.{name} must be a contiguous int64 CPU tensor")
    if bins.splats.numel() and int(bins.splats.max()) >= means2d.shape[0]:
        raise InvalidValueError("composite_cpp: bins refer to splats beyond means2d")


def _make_function():
    import torch

    class CppComposite(torch.autograd.Function):
        """Compiled twin of `ovrecon.splat.composite`'s TileComposite (same inputs, same outputs)."""

        @staticmethod
        def forward(ctx, means2d, conics, opacities, depths, features, bins, num_views, width, height):
            lib = _kernel()
            dtype = features.dtype
            if dtype not in (torch.float32, torch.float64):
                raise InvalidValueError(f"composite_cpp: float32 or float64 tensors, got {dtype}")
            _check_bins(bins, num_views, means2d)
            inputs = [t.detach().to(dtype).contiguous() for t in (means2d, conics, opacities, depths, features)]
            extents = bins.extents.detach().to(dtype).contiguous()
            n_pix, D = num_views * height * width, features.shape[1]
            # pixels of tiles without splats are not visited by the kernel: they keep these values
            out_f = torch.zeros(n_pix, D, dtype=dtype)
            out_d, out_a, top_w = (torch.zeros(n_pix, dtype=dtype) for _ in range(3))
            final_T = torch.ones(n_pix, dtype=dtype)
            top_id = torch.full((n_pix,), -1, dtype=torch.long)
            last = torch.zeros(n_pix, dtype=torch.int32)
            fn = lib.ovr_forward_f32 if dtype == torch.float32 else lib.ovr_forward_f64
            fn(*_common_args(inputs, extents, bins, num_views, width, height),
               *(_ptr(t) for t in (out_f, out_d, out_a, top_id, top_w, final_T, last)))
            ctx.save_for_backward(*inputs, extents, final_T, last)
            ctx.meta = (bins, num_views, width, height, [t.dtype for t in (means2d, conics, opacities, depths)])
            ctx.mark_non_differentiable(top_id, top_w)
            shape = (num_views, height, width)
            return (out_f.reshape(*shape, D), out_d.reshape(shape), out_a.reshape(shape), top_id.reshape(shape),
                    top_w.reshape(shape))

        @staticmethod
        def backward(ctx, g_f, g_d, g_a, _g_id, _g_w):
            means2d, conics, opacities, depths, features, extents, final_T, last = ctx.saved_tensors
            bins, num_views, width, height, dtypes = ctx.meta
            dtype = features.dtype
            n_pix, D = num_views * height * width, features.shape[1]
            grads = [torch.zeros(n_pix * size, dtype=dtype) if g is None else g.detach().to(dtype).contiguous()
                     for g, size in ((g_f, D), (g_d, 1), (g_a, 1))]
            rows = torch.zeros(bins.splats.numel(), PAIR_ROW + D, dtype=dtype)  # pairs cut by max_per_tile stay 0
            lib = _kernel()
            fn = lib.ovr_backward_f32 if dtype == torch.float32 else lib.ovr_backward_f64
            fn(*_common_args([means2d, conics, opacities, depths, features], extents, bins, num_views, width, height),
               *(_ptr(t) for t in (*grads, final_T, last, rows)))
            per_splat = torch.zeros(means2d.shape[0], PAIR_ROW + D, dtype=dtype)
            per_splat.index_add_(0, bins.splats, rows)
            g_mean, g_conic, g_op, g_depth, g_feat = per_splat.split([2, 3, 1, 1, D], dim=1)
            grads = [g.to(dt) for g, dt in zip((g_mean, g_conic, g_op.reshape(-1), g_depth.reshape(-1)), dtypes)]
            return (*grads, g_feat, None, None, None, None)

    return CppComposite


_FUNCTION = None


def composite_cpp(means2d, conics, opacities, depths, features, bins, num_views: int, width: int, height: int):
    """Return (features [V,H,W,D], depth, alpha, top-1 splat, top-1 weight [V,H,W]), as `composite.composite`."""
    global _FUNCTION
    if _FUNCTION is None:
        _FUNCTION = _make_function()
    return _FUNCTION.apply(means2d, conics, opacities, depths, features, bins, num_views, width, height)


def main() -> int:
    """Build (or load) the kernel and print one line; exit status 0 even when unavailable (torch is the fallback)."""
    log.setLevel(logging.ERROR)  # the one line below says it; no second copy from the logger
    status = kernel_status()
    if status.available:
        how = f"built in {status.build_s:.1f} s" if status.build_s else "cached build"
        print(f"compiled CPU rasterizer ready ({how}: {status.library})")
    else:
        print(f"warning: compiled CPU rasterizer unavailable, the torch backend will be used: {status.reason}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
