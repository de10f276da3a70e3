"""Seconds per keyframe of the LiDAR clustering fallback with 1 and 10 sweeps (target <= 0.5 s, one core).

Run: ``OMP_NUM_THREADS=1 python benchmarks/bench_proposals.py [--dataroot PATH] [--repeats 7]``.
Uses data_samples/ when it exists (real sweeps), else the real keyframe of ../shared/fixtures,
whose pickle has no sweeps: "10 sweeps" is then the keyframe repeated 10 times, each copy
jittered by 2 cm and turned by up to 0.5 deg (about the point count and spread of 10 real
sweeps of a slowly moving car; said so in the output). Prints medians of `--repeats` runs.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
REAL_PKL = REPO.parent / "shared/fixtures/nuscenes-scene-0061-kf0/n015-2018-07-24-11-22-45+0800.pkl"


def _clouds(dataroot: Path | None):
    from ovrecon.dataset import open_dataset

    if dataroot is None:
        dataroot = REPO / "data_samples" if any((REPO / "data_samples").glob("v1.0-*")) else REAL_PKL
    ds = open_dataset(dataroot)
    samples = ds.scene(ds.scenes()[0].name).samples
    # the last keyframe has the longest chain of earlier sweeps (data_samples: 2 per keyframe)
    sample = max(samples, key=lambda s: len(s.sweeps))
    one = sample.load_lidar(1).xyz
    if len(sample.sweeps) >= 9:
        return dataroot, one, sample.load_lidar(10).xyz, "10 real sweeps"
    rng = np.random.default_rng(0)
    copies = []
    for k in range(10):
        a = np.radians(rng.uniform(-0.5, 0.5)) if k else 0.0
        R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        copies.append(one @ R.T + (rng.normal(0, 0.02, one.shape) if k else 0))
    return dataroot, one, np.concatenate(copies), "keyframe x10 with jitter (no sweeps in the data)"


def _median_seconds(fn, repeats: int) -> float:
    fn()  # warm-up: imports (Open3D), caches
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataroot", type=Path, default=None)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args(argv)
    from ovrecon.proposals import ClusterConfig, propose_from_points

    dataroot, one, ten, how = _clouds(args.dataroot)
    print(f"data: {dataroot}\nOMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}")
    for label, pts, config in (("1 sweep", one, ClusterConfig(nsweeps=1)),
                               (f"10 sweeps ({how})", ten, ClusterConfig(nsweeps=10)),
                               ("10 sweeps, scikit-learn DBSCAN", ten, ClusterConfig(nsweeps=10, backend="sklearn"))):
        n = len(propose_from_points(pts, config))
        s = _median_seconds(lambda: propose_from_points(pts, config), args.repeats)
        print(f"{label:60s} {len(pts):7d} points  {n:3d} proposals  median {s * 1e3:7.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
