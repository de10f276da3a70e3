"""Benchmark of `ovrecon synth`: seconds to generate one 10-keyframe scene, and where they go.

    OMP_NUM_THREADS=1 python benchmarks/bench_synth.py [--samples 10] [--sweeps 2] [--image-size 800x450]
                                                       [--repeats 3] [--threads 1] [--json]

Generates a whole scene (the data_samples settings by default) `--repeats` times into a
temporary folder and reports the median wall time, beside the same scene with `--no-sensors`
(tables only) in the same run; then times the stages on that scene's world: world generation,
one LiDAR sweep (32 x 1090 rays), one keyframe's six cameras with and without the visibility pass.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from ovrecon.synth import SynthConfig, generate_dataset
from ovrecon.synth.sensors import CAMERA_RIG, LidarSpec, SnapshotScene, render_camera, simulate_lidar
from ovrecon.synth.world import generate_world


def _median_seconds(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=10)
    parser.add_argument("--sweeps", type=int, default=2)
    parser.add_argument("--image-size", default="800x450")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    width, height = (int(v) for v in args.image_size.lower().split("x"))
    config = SynthConfig(samples=args.samples, sweeps=args.sweeps, image_width=width, image_height=height, seed=1,
                         threads=args.threads)
    tables_only = SynthConfig(**{**config.to_dict(), "sensors": False})
    results = {"settings": config.to_dict()}
    with tempfile.TemporaryDirectory() as tmp:
        results["scene_seconds"] = _median_seconds(
            lambda: generate_dataset(Path(tmp) / "full", config, show_progress=False), args.repeats)
        results["tables_only_scene_seconds"] = _median_seconds(
            lambda: generate_dataset(Path(tmp) / "tables", tables_only, show_progress=False), args.repeats)
        results["bytes_per_scene"] = sum(p.stat().st_size for p in (Path(tmp) / "full").rglob("*") if p.is_file())

    rng_seed = np.random.SeedSequence([1, 0, 0])
    duration, t_first = (args.samples - 1) * 0.5, -args.sweeps * 0.05
    make_world = lambda: generate_world(np.random.Generator(np.random.PCG64(rng_seed)), config.classes,  # noqa: E731
                                        duration, t_first, config.annotation_range)
    results["world_seconds"] = _median_seconds(make_world, args.repeats)
    world = make_world()
    world.static_meshes  # noqa: B018 - build once, as generate_dataset does
    results["snapshot_seconds"] = _median_seconds(lambda: SnapshotScene(world, 1.0, 0.05, args.threads), args.repeats)
    snapshot = SnapshotScene(world, 1.0, 0.05, args.threads)
    T_street_ego = world.ego.T_street_ego(1.0)
    spec = LidarSpec()
    results["lidar_sweep_seconds"] = _median_seconds(
        lambda: simulate_lidar(snapshot, T_street_ego @ spec.T_ego_lidar(), spec, np.random.default_rng(0)),
        args.repeats)
    for visibility in (True, False):
        key = "six_cameras_seconds" + ("" if visibility else "_without_visibility")
        results[key] = _median_seconds(
            lambda: [render_camera(snapshot, T_street_ego @ c.T_ego_cam(), c.K(width, height), width, height,
                                   with_visibility=visibility) for c in CAMERA_RIG], args.repeats)
    results["sensors_vs_tables_only"] = results["scene_seconds"] / results["tables_only_scene_seconds"]
    if args.json:
        print(json.dumps(results))
    else:
        for key, value in results.items():
            if key != "settings":
                print(f"{key:40s} {value:.3f}" if isinstance(value, float) else f"{key:40s} {value}")


if __name__ == "__main__":
    main()
