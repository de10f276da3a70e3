"""Rasterizer forward + backward on CPU: compiled kernel vs torch tile path vs dense reference, 1 and 2 threads.

Throughput is counted in Gaussian-pixel pairs per second, pairs = Gaussians x pixels x views of
the problem (whether or not a path evaluates them). The compiled ("cpp") and torch tile paths run
the full problem (default 50k Gaussians, six 450x800 views around the ego); the dense reference
runs a subsampled problem (fewer Gaussians, one view at reduced resolution) since its cost is
linear in pairs, and is expressed per pair. All in the same run, for each thread count; medians
of --repeats (--torch-repeats for the slow torch tile path).

Also reported: the compiled compositing's arithmetic rate (timed alone, forward + backward from the
screen-space Gaussians, projection and binning excluded) against a float32 2048^2 matmul on the same
threads, counting FLOPS_PER_PAIR(D) = 75 + 6 D per walked (pixel, splat) pair (forward 22 + 2 D:
offset 2, quadratic form 9, exp 1, alpha and cut-offs 6, weight 1, depth 2, top-1 1, features 2 D;
backward 53 + 4 D: the forward's 16 up to alpha, transmittance 2, dL/dw 2 D + 2, dL/dalpha 3, the
mean/conic/opacity/depth sums 25, suffix 2, feature sums 2 D; exp, divide and compare/select count
one each), where walked pairs are the entries each pixel visits before its 1e-4 stop, forward plus
backward; and the float32 agreement of the compiled path with the torch tile path on the full
problem (max relative output difference, top-1 agreement, relative gradient norm difference).

    OMP_NUM_THREADS=1 python benchmarks/bench_rasterizer.py [--gaussians 50000] [--threads 1,2] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time

import numpy as np


def flops_per_pair(dim: int) -> int:
    """Return the FLOPs of one walked (pixel, splat) pair, forward + backward, for `dim` feature channels."""
    return 75 + 6 * dim


def nuscenes_like_cameras(width: int, height: int):
    """Return six ego-origin cameras, 60-degree steps in yaw, nuScenes-like focal length."""
    from ovrecon.geometry import Camera, RigidTransform

    f = 1266.0 * width / 1600.0
    K = np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1.0]])
    R_ego_camfront = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    cams = []
    for i, yaw_deg in enumerate((0, -55, -110, 180, 110, 55)):
        c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
        Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        T = RigidTransform.from_rt(Rz @ R_ego_camfront, np.array([1.0, 0.0, 1.5]), "ego", f"cam:{i}")
        cams.append(Camera(f"CAM_{i}", K, width, height, T))
    return cams


def street_gaussians(n: int, seed: int = 0):
    """Return float32 parameters of n Gaussians scattered over a street scene (50 m around the ego)."""
    import torch

    g = torch.Generator().manual_seed(seed)
    r = torch.rand(n, generator=g) * 45 + 3
    phi = torch.rand(n, generator=g) * 2 * math.pi
    means = torch.stack([r * torch.cos(phi), r * torch.sin(phi), torch.rand(n, generator=g) * 4 - 1.0], -1)
    quats = torch.randn(n, 4, generator=g)
    log_scales = torch.log(0.05 + 0.3 * torch.rand(n, 3, generator=g))
    logits = torch.randn(n, generator=g)
    colours = torch.rand(n, 3, generator=g)
    return means, quats, log_scales, logits, colours


def run_fwd_bwd(render, params):
    """Return (seconds, RenderOutput, gradients) of one forward + backward."""
    import torch

    leaves = [p.clone().requires_grad_() for p in params]
    t0 = time.perf_counter()
    out = render(*leaves)
    loss = out.features.sum() + out.depth.sum() * 0.01 + out.alpha.sum()
    grads = torch.autograd.grad(loss, leaves)
    return time.perf_counter() - t0, out, grads


def time_fwd_bwd(render, params, repeats: int) -> float:
    return statistics.median(run_fwd_bwd(render, params)[0] for _ in range(repeats))


def matmul_gflops(size: int = 2048, repeats: int = 3) -> float:
    import torch

    a, b = torch.randn(size, size), torch.randn(size, size)
    a @ b
    best = min(_timed(lambda: a @ b) for _ in range(repeats))
    return 2 * size ** 3 / best / 1e9


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def walked_pairs(render, params) -> int:
    """Return the (pixel, splat) entries the compiled forward walks (its backward walks the same), from its saved state."""
    out = render(*[p.clone().requires_grad_() for p in params])
    last = out.features.grad_fn.saved_tensors[-1]  # int32 [pixels]: entries walked before the stop
    return int(last.long().sum())


def agreement(fast, fast_grads, ref, ref_grads) -> dict:
    """Return how far the compiled outputs/gradients are from the torch path's (relative to each output's max / norm)."""
    import torch

    outs = ("features", "depth", "alpha", "top1_weight")
    diffs = {k: (getattr(fast, k).detach() - getattr(ref, k).detach()).abs() for k in outs}
    scales = {k: getattr(ref, k).detach().abs().max().clamp(min=1e-30) for k in outs}
    off = torch.zeros(fast.alpha.shape, dtype=torch.bool)
    for k in outs:
        d = diffs[k] if diffs[k].dim() == 3 else diffs[k].amax(-1)
        off |= d > 1e-5 * scales[k]
    return {
        "max_rel_output_diff": max(float(diffs[k].max() / scales[k]) for k in outs),
        "max_rel_output_norm_diff": max(float(diffs[k].norm() / getattr(ref, k).detach().norm()) for k in outs),
        "pixels_over_1e-5": int(off.sum()), "pixels": off.numel(),
        "top1_disagreements": int((fast.top1_index != ref.top1_index).sum()),
        "max_rel_grad_norm_diff": max(float((a - b).norm() / b.norm()) for a, b in zip(fast_grads, ref_grads)),
    }


def kernel_inputs(params, cams):
    """Return the screen-space leaves (means2d, conics, opacities, depths, features) and bins of the problem."""
    import torch

    from ovrecon.splat.composite import bin_splats
    from ovrecon.splat.projection import project_pinhole

    with torch.no_grad():
        proj = [project_pinhole(*params[:4], c) for c in cams]
        valid = torch.stack([p.valid for p in proj])
        view_ids, gauss_ids = torch.nonzero(valid, as_tuple=True)
        pick = lambda name: torch.stack([getattr(p, name) for p in proj])[view_ids, gauss_ids]  # noqa: E731
        leaves = [pick("means2d"), pick("conics"), pick("opacities"), pick("depths"), params[4][gauss_ids]]
        bins = bin_splats(leaves[0], pick("extents"), leaves[3], view_ids, len(cams), cams[0].width, cams[0].height,
                          chunked=False)
    return leaves, bins


def time_kernel_only(leaves, bins, cams, repeats: int) -> float:
    """Return the median seconds of the compiled compositing alone (forward + backward from screen space)."""
    import torch

    from ovrecon.splat.composite_cpp import composite_cpp

    times = []
    for _ in range(repeats):
        xs = [t.clone().requires_grad_() for t in leaves]
        t0 = time.perf_counter()
        f, d, a, _, _ = composite_cpp(*xs, bins, len(cams), cams[0].width, cams[0].height)
        torch.autograd.grad(f.sum() + d.sum() * 0.01 + a.sum(), xs)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    import torch

    from ovrecon.splat.composite_cpp import kernel_status
    from ovrecon.splat.rasterize import RasterConfig, rasterize_dense, rasterize_views

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gaussians", type=int, default=50_000)
    ap.add_argument("--width", type=int, default=800)
    ap.add_argument("--height", type=int, default=450)
    ap.add_argument("--dense-gaussians", type=int, default=2000)
    ap.add_argument("--dense-width", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--torch-repeats", type=int, default=1, help="repeats of the slow torch tile path")
    ap.add_argument("--threads", default="1,2", help="comma-separated thread counts")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    status = kernel_status()
    if not status.available:
        raise SystemExit(f"compiled rasterizer unavailable: {status.reason}")
    cams = nuscenes_like_cameras(args.width, args.height)
    params = street_gaussians(args.gaussians)
    dim = params[4].shape[1]
    pairs = args.gaussians * len(cams) * args.width * args.height
    dense_h = round(args.dense_width * args.height / args.width)
    dense_cam = nuscenes_like_cameras(args.dense_width, dense_h)[0]
    dense_params = street_gaussians(args.dense_gaussians, seed=1)
    dense_pairs = args.dense_gaussians * args.dense_width * dense_h
    cpp = lambda *p: rasterize_views(*p, cams, RasterConfig(backend="cpp"))  # noqa: E731
    tile = lambda *p: rasterize_views(*p, cams, RasterConfig(backend="torch"))  # noqa: E731
    dense = lambda *p: rasterize_dense(*p, dense_cam)  # noqa: E731

    leaves, bins = kernel_inputs(params, cams)
    before = torch.get_num_threads()
    rows, compare, walked, coverage = [], None, None, None
    try:
        for threads in [int(t) for t in args.threads.split(",")]:
            torch.set_num_threads(threads)
            cpp_s = time_fwd_bwd(cpp, params, args.repeats)
            kernel_s = time_kernel_only(leaves, bins, cams, args.repeats)
            tile_runs = [run_fwd_bwd(tile, params) for _ in range(args.torch_repeats)]
            tile_s = statistics.median(r[0] for r in tile_runs)
            dense_s = time_fwd_bwd(dense, dense_params, args.repeats)
            gflops = matmul_gflops()
            if compare is None:
                _, out, grads = run_fwd_bwd(cpp, params)
                walked = 2 * walked_pairs(cpp, params)
                coverage = float((out.alpha > 0.5).float().mean())
                compare = agreement(out, grads, tile_runs[-1][1], tile_runs[-1][2])
            del tile_runs
            kernel_gflops = walked * flops_per_pair(dim) / kernel_s / 1e9
            rows.append({
                "threads": threads, "cpp_s_per_iter": cpp_s, "cpp_compositing_s": kernel_s, "tile_s_per_iter": tile_s, "dense_s_per_iter": dense_s,
                "cpp_pairs_per_s": pairs / cpp_s, "tile_pairs_per_s": pairs / tile_s,
                "dense_pairs_per_s": dense_pairs / dense_s,
                "cpp_vs_tile": tile_s / cpp_s, "cpp_vs_dense_per_pair": (pairs / cpp_s) / (dense_pairs / dense_s),
                "tile_vs_dense_per_pair": (pairs / tile_s) / (dense_pairs / dense_s),
                "cpp_gflops": kernel_gflops, "matmul_gflops": gflops, "cpp_share_of_matmul": kernel_gflops / gflops,
            })
    finally:
        torch.set_num_threads(before)
    result = {
        "gaussians": args.gaussians, "views": len(cams), "size": [args.height, args.width], "channels": dim,
        "dense_problem": {"gaussians": args.dense_gaussians, "size": [dense_h, args.dense_width]},
        "walked_pairs_fwd_plus_bwd": walked, "flops_per_pair": flops_per_pair(dim),
        "pixels_alpha_gt_0.5": coverage, "float32_cpp_vs_tile": compare, "per_threads": rows,
        "repeats": args.repeats, "torch_repeats": args.torch_repeats,
    }
    if args.json:
        print(json.dumps(result))
        return
    print(f"problem   : {args.gaussians} Gaussians, {len(cams)} x {args.height}x{args.width}, D={dim}, "
          f"{coverage:.0%} pixels alpha>0.5; dense reference on {args.dense_gaussians} Gaussians, "
          f"1 x {dense_h}x{args.dense_width}")
    for r in rows:
        print(f"threads {r['threads']}: cpp {r['cpp_s_per_iter']:.2f} s/iter, torch tile {r['tile_s_per_iter']:.2f} s, "
              f"dense {r['dense_s_per_iter']:.2f} s -> cpp {r['cpp_vs_tile']:.1f}x torch tile, "
              f"{r['cpp_vs_dense_per_pair']:.0f}x dense per pair (tile {r['tile_vs_dense_per_pair']:.0f}x); "
              f"compositing alone {r['cpp_compositing_s']:.2f} s: {r['cpp_gflops']:.1f} GFLOP/s = "
              f"{r['cpp_share_of_matmul']:.1%} of matmul "
              f"{r['matmul_gflops']:.1f} GFLOP/s")
    c = compare
    print(f"float32 cpp vs torch tile: outputs max rel diff {c['max_rel_output_diff']:.1e} (norm "
          f"{c['max_rel_output_norm_diff']:.1e}; {c['pixels_over_1e-5']} of {c['pixels']} pixels over 1e-5), "
          f"{c['top1_disagreements']} top-1 differences, gradients rel norm diff {c['max_rel_grad_norm_diff']:.1e}; "
          f"{walked:.3e} walked pairs x {flops_per_pair(dim)} FLOP")


if __name__ == "__main__":
    main()
