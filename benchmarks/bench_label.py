"""Seconds per keyframe of `label_sample` with the default backends (grabcut + shape-prior), six cameras.

Run: ``OMP_NUM_THREADS=1 python benchmarks/bench_label.py [--dataroot PATH] [--repeats 3]``.
Default data: the real nuScenes keyframe of ../shared/fixtures (six 1600x900 cameras), else
data_samples/. Proposals (scene-level: clustering, tracking, completion) are made once and timed
separately, with the share that tracking and completion add to clustering alone; the timed call is
the whole per-keyframe labeling (views with occlusion, masks, pruning, naming). The `box` segmenter
(filled hulls, no image work) is timed in the same run as the reference floor, and the ratio
printed. Target: <= 1 s per 1600x900 keyframe on one core (the paper's SAM + CLIP: 33 s on an A100).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
REPO = Path(__file__).resolve().parents[1]
REAL = REPO.parent / "shared/fixtures/nuscenes-scene-0061-kf0/n015-2018-07-24-11-22-45+0800.pkl"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataroot", type=Path, default=REAL if REAL.is_file() else REPO / "data_samples")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from ovrecon.dataset import open_dataset
    from ovrecon.pipeline.config import LabelConfig
    from ovrecon.pipeline.label import label_sample
    from ovrecon.pipeline.scene import build_models
    from ovrecon.proposals.cluster import detect_clusters, sweep_count
    from ovrecon.proposals.complete import propose_scene_boxes
    from ovrecon.proposals.config import ClusterConfig

    dataset = open_dataset(args.dataroot)
    scene = dataset.scene(dataset.default_scene())
    sample = scene.samples[0]
    config = ClusterConfig()
    detect_s, scene_s = [], []
    for _ in range(args.repeats):
        t = time.perf_counter()
        for s in scene.samples:
            cloud = s.load_lidar(sweep_count(s, config))
            detect_clusters(cloud.xyz, config, cloud.time_lag, cloud.ring, s.T_ego_lidar.matrix[:3, 3])
        detect_s.append(time.perf_counter() - t)
        t = time.perf_counter()
        proposals = propose_scene_boxes(scene.samples, config).proposals[sample.token]
        scene_s.append(time.perf_counter() - t)
    n = len(scene.samples)
    d, p = statistics.median(detect_s) / n, statistics.median(scene_s) / n
    print(f"proposals {p:.3f} s per keyframe (clustering alone {d:.3f} s; tracking + completion "
          f"{100 * (p - d) / max(p, 1e-9):.0f} % of the proposal stage)")
    results = {}
    for name in ("grabcut", "box"):
        config = LabelConfig(segmenter=name)
        models = build_models(config)
        label_sample(sample, proposals, *models, config)  # warm-up (imports, caches)
        times, steps = [], []
        for _ in range(args.repeats):
            t = time.perf_counter()
            out = label_sample(sample, proposals, *models, config)
            times.append(time.perf_counter() - t)
            steps.append(out.seconds)
        results[name] = statistics.median(times)
        step = {k: round(statistics.median(s[k] for s in steps), 3) for k in steps[0]}
        print(f"{name:8s} {results[name]:.3f} s per keyframe  ({len(proposals)} proposals, "
              f"{out.counts['kept']} kept; steps {step})")
    print(f"grabcut / box ratio: {results['grabcut'] / results['box']:.1f}x;  target <= 1 s: "
          f"{'met' if results['grabcut'] <= 1.0 else 'missed'}  ({args.dataroot.name})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
