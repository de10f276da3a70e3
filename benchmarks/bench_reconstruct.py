"""Wall time and metrics of BAGS with and without the BEV term on one scene (GT supervision).

    OMP_NUM_THREADS=1 python benchmarks/bench_reconstruct.py --dataroot PATH [--scene NAME] [--iters 60]
        [--render-width 128] [--ratio 1.0] [--out /tmp/bags-bench]

Builds a labels run from the scene's ground truth (ovrecon.splat.supervision), runs
`reconstruct` twice (BEV term on, then --no-bev) with the same seed and prints both metrics.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main() -> None:
    from ovrecon.dataset import open_dataset
    from ovrecon.splat.reconstruct import ReconstructConfig, reconstruct, select_keyframes
    from ovrecon.splat.supervision import build_gt_supervision

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataroot", required=True)
    ap.add_argument("--scene", default=None)
    ap.add_argument("--iters", type=int, default=60)
    ap.add_argument("--render-width", type=int, default=128)
    ap.add_argument("--ratio", type=float, default=1.0)
    ap.add_argument("--out", default="/tmp/bags-bench")
    args = ap.parse_args()
    ds = open_dataset(args.dataroot)
    scene = ds.scene(args.scene or ds.scenes()[0].name)
    out = Path(args.out)
    picked = [scene.samples[i] for i in select_keyframes(len(scene.samples), args.ratio)]
    labels = build_gt_supervision(scene, out / "labels", args.dataroot, picked)
    results = {}
    for name, use_bev in (("bev", True), ("no_bev", False)):
        config = ReconstructConfig(iters=args.iters, render_width=args.render_width, ratio=args.ratio, use_bev=use_bev)
        results[name] = reconstruct(scene, labels, out / name, config)
    keys = ("psnr", "psnr_masked", "depth_mae_m", "bev_iou", "bev_mass_in_boxes", "gaussians", "wall_s")
    print(json.dumps({n: {k: r[k] for k in keys} for n, r in results.items()}, indent=1))


if __name__ == "__main__":
    main()
