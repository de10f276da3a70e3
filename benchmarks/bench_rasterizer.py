"""Rasterizer forward + backward throughput on CPU: tile path vs the dense reference, as a ratio.

Throughput is counted in Gaussian-pixel pairs per second, pairs = Gaussians x pixels x views of
the problem (whether or not a path evaluates them). The tile path runs the full problem
(default 50k Gaussians, six 450x800 views around the ego); the dense reference runs a subsampled
problem (fewer Gaussians, one view at reduced resolution) since its cost is linear in pairs, and
is expressed per pair. Both in the same run; medians of --repeats.

    OMP_NUM_THREADS=1 python benchmarks/bench_rasterizer.py [--gaussians 50000] [--repeats 3] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time

import numpy as np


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


def time_fwd_bwd(render, params, repeats: int) -> float:
    import torch

    times = []
    for _ in range(repeats):
        leaves = [p.clone().requires_grad_() for p in params]
        t0 = time.perf_counter()
        out = render(*leaves)
        loss = out.features.sum() + out.depth.sum() * 0.01 + out.alpha.sum()
        loss.backward()
        times.append(time.perf_counter() - t0)
        del out, loss, leaves
    return statistics.median(times)


def main() -> None:
    import torch

    from ovrecon.splat.rasterize import rasterize_dense, rasterize_views

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gaussians", type=int, default=50_000)
    ap.add_argument("--width", type=int, default=800)
    ap.add_argument("--height", type=int, default=450)
    ap.add_argument("--dense-gaussians", type=int, default=2000)
    ap.add_argument("--dense-width", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    cams = nuscenes_like_cameras(args.width, args.height)
    params = street_gaussians(args.gaussians)
    fast_s = time_fwd_bwd(lambda *p: rasterize_views(*p, cams), params, args.repeats)
    fast_pairs = args.gaussians * len(cams) * args.width * args.height

    dense_h = round(args.dense_width * args.height / args.width)
    dense_cam = nuscenes_like_cameras(args.dense_width, dense_h)[0]
    dense_params = street_gaussians(args.dense_gaussians, seed=1)
    dense_s = time_fwd_bwd(lambda *p: rasterize_dense(*p, dense_cam), dense_params, args.repeats)
    dense_pairs = args.dense_gaussians * args.dense_width * dense_h

    with torch.no_grad():
        out = rasterize_views(*params, cams)
        coverage = float((out.alpha > 0.5).float().mean())
    result = {
        "gaussians": args.gaussians, "views": len(cams), "size": [args.height, args.width],
        "fast_s_per_iter": fast_s, "fast_pairs_per_s": fast_pairs / fast_s,
        "dense_problem": {"gaussians": args.dense_gaussians, "size": [dense_h, args.dense_width]},
        "dense_s_per_iter": dense_s, "dense_pairs_per_s": dense_pairs / dense_s,
        "ratio": (fast_pairs / fast_s) / (dense_pairs / dense_s),
        "pixels_alpha_gt_0.5": coverage, "threads": torch.get_num_threads(), "repeats": args.repeats,
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(f"tile path : {fast_s:.2f} s/iter (fwd+bwd), {result['fast_pairs_per_s']:.3e} pairs/s "
              f"({args.gaussians} Gaussians, {len(cams)} x {args.height}x{args.width}, {coverage:.0%} pixels alpha>0.5)")
        print(f"dense ref : {dense_s:.2f} s/iter, {result['dense_pairs_per_s']:.3e} pairs/s "
              f"({args.dense_gaussians} Gaussians, 1 x {dense_h}x{args.dense_width})")
        print(f"ratio     : {result['ratio']:.0f}x")


if __name__ == "__main__":
    main()
