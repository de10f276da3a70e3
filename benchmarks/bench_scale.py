"""Multi-scene throughput: keyframes per hour on 1 and 2 local workers, local vs Ray, and the 850-scene no-op schedule.

Run: ``OMP_NUM_THREADS=1 python benchmarks/bench_scale.py [--scenes 4 --samples 8 --width 640] [--repeats 1] [--trainval PATH]``.

1. A synthetic dataset (``--scenes`` x ``--samples`` keyframes, 640x360 cameras, seed 11) is
   labeled (grabcut + shape-prior, the defaults) four ways, each into a fresh root: the
   reference, a plain in-process loop of `label_scene` over the scenes (what a shell loop of
   ``ovrecon label SCENE`` does, minus the interpreter start-ups); ``--engine local --jobs 1``;
   ``--jobs 2``; and ``--engine ray --jobs 2`` on a local cluster of this machine. Printed:
   keyframes per hour, the ratio of each to the reference, Ray's ratio to local at the same
   jobs (its overhead), and a check that all four wrote the same label bytes.
2. A trainval-sized table set (850 scenes; ``--trainval`` reuses one, else ``ovrecon synth
   --no-sensors`` writes 850 one-keyframe scenes) is indexed and planned (seconds), then 850
   no-op tasks are scheduled on the local pool and on Ray, each in a fresh driver process:
   seconds and the driver's peak RSS, beside the same driver with 85 tasks (RSS per task).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OVRECON_NO_PROGRESS", "1")
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
REPO = Path(__file__).resolve().parents[1]

NOOP_DRIVER = """
import json, sys, time
from ovrecon.scale.engine import get_engine
from ovrecon.scale.stages import noop_dataset
if __name__ == "__main__":
    names = json.loads(sys.argv[3])
    engine = get_engine(sys.argv[1], jobs=2)
    if sys.argv[1] == "ray":
        import ray
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    t = time.perf_counter()
    run = noop_dataset(names, sys.argv[2], engine)
    seconds = time.perf_counter() - t
    # VmHWM, not ru_maxrss: Linux carries ru_maxrss over from the (large) parent across fork + exec
    hwm = next(line for line in open("/proc/self/status") if line.startswith("VmHWM"))
    print(json.dumps({"seconds": seconds, "done": len(run.names("done")), "peak_rss_mb": int(hwm.split()[1]) / 1024}))
"""


RUN_RECORDS = {"manifest.json", "report.json", "report.md", ".lock"}  # how a run went, not what it found


def label_bytes(root: Path, names) -> dict:
    """Return {scene/relative path: bytes} of the label outputs (run records and stats/ timings left out)."""
    out = {}
    for name in names:
        for path in sorted((root / name).rglob("*")):
            rel = path.relative_to(root / name)
            if path.is_file() and rel.name not in RUN_RECORDS and rel.parts[0] != "stats":
                out[f"{name}/{rel}"] = path.read_bytes()
    return out


def label_runs(data: Path, work: Path, repeats: int, segmenter: str, with_ray: bool) -> None:
    from ovrecon.dataset import open_dataset
    from ovrecon.pipeline.config import LabelConfig
    from ovrecon.pipeline.scene import label_scene
    from ovrecon.scale.engine import LocalEngine, RayEngine
    from ovrecon.scale.stages import label_dataset

    dataset = open_dataset(data)
    names = dataset.scene_names()
    keyframes = sum(len(dataset.scene(n).samples) for n in names)
    config = LabelConfig(segmenter=segmenter)

    def loop(root):
        for name in names:
            label_scene(dataset, name, root / name, config)

    ways = {"reference: in-process loop of label_scene": loop,
            "local --jobs 1": lambda root: label_dataset(dataset, names, root, config, LocalEngine(jobs=1)),
            "local --jobs 2": lambda root: label_dataset(dataset, names, root, config, LocalEngine(jobs=2))}
    if with_ray:
        import ray

        t = time.perf_counter()
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
        print(f"ray.init (local cluster, 2 CPUs): {time.perf_counter() - t:.1f} s (not counted below)")
        ways["ray --jobs 2"] = lambda root: label_dataset(dataset, names, root, config, RayEngine(jobs=2))
    import resource

    def cpu_seconds():  # this process and its finished children (local pool workers; Ray's workers are not ours)
        own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime

    seconds, cpu, outputs = {}, {}, {}
    load = [os.getloadavg()[0]]
    for way, function in ways.items():
        times, cpus = [], []
        for r in range(repeats):
            root = work / f"{way.split(':')[0].replace(' ', '_')}-{r}"
            t, c = time.perf_counter(), cpu_seconds()
            function(root)
            times.append(time.perf_counter() - t)
            cpus.append(cpu_seconds() - c)
            outputs[way] = label_bytes(root, names)
        seconds[way], cpu[way] = statistics.median(times), statistics.median(cpus)
        load.append(os.getloadavg()[0])
    reference = seconds[next(iter(ways))]
    print(f"\nlabel ({segmenter} + shape-prior), {len(names)} scenes, {keyframes} keyframes, median of {repeats}; "
          f"1-min load average {min(load):.1f}-{max(load):.1f} on {os.cpu_count()} CPUs:")
    for way, s in seconds.items():
        used = "" if way.startswith("ray") else f", CPU {cpu[way] / keyframes:.2f} s/keyframe"
        print(f"  {way:45s} {s:7.1f} s  {keyframes * 3600 / s:8.0f} keyframes/hour  x{reference / s:.2f} vs reference"
              + used)
    if with_ray:
        print(f"  Ray overhead at 2 workers: ray / local time = {seconds['ray --jobs 2'] / seconds['local --jobs 2']:.2f}")
    first = next(iter(outputs.values()))
    same = all(o == first for o in outputs.values())
    print(f"  label bytes identical across all ways: {same} ({len(first)} files)")
    if not same:
        raise SystemExit("outputs differ between engines")


def noop_schedule(trainval: Path | None, work: Path, with_ray: bool) -> None:
    if trainval is None:
        trainval = work / "trainval"
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "ovrecon.cli.main", "-q", "synth", str(trainval), "--scenes", "850",
                        "--samples", "1", "--sweeps", "0", "--no-sensors", "--version", "v1.0-trainval",
                        "--classes", "barrier", "--seed", "5"], check=True, stdout=subprocess.DEVNULL)
        print(f"\nsynth --no-sensors, 850 scenes: {time.perf_counter() - t:.1f} s")
    plan = [sys.executable, "-m", "ovrecon.cli.main", "-q", "plan", "--dataroot", str(trainval), "--workers", "8",
            "--cost", "label=2", "--stages", "label", "--json"]
    for what in ("plan, first open (builds the index)", "plan, index built"):
        t = time.perf_counter()
        out = subprocess.run(plan, check=True, capture_output=True, text=True).stdout
        counts = json.loads(out)
        print(f"{what}: {time.perf_counter() - t:.1f} s ({counts['scenes']} scenes, {counts['keyframes']} keyframes)")
    from ovrecon.dataset import open_dataset

    names = open_dataset(trainval).scene_names()
    for engine in ("local", "ray") if with_ray else ("local",):
        for n in (85, len(names)):
            out = subprocess.run([sys.executable, "-c", NOOP_DRIVER, engine, str(work / f"noop-{engine}-{n}"),
                                  json.dumps(names[:n])], check=True, capture_output=True, text=True).stdout
            r = json.loads(out.strip().splitlines()[-1])
            print(f"no-op schedule, {engine} (2 workers), {n} tasks: {r['seconds']:.2f} s "
                  f"({1000 * r['seconds'] / n:.1f} ms per task), driver peak RSS {r['peak_rss_mb']:.0f} MB")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=4)
    parser.add_argument("--samples", type=int, default=8)
    parser.add_argument("--width", type=int, default=640, help="camera width (height 9/16 of it)")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--segmenter", default="grabcut")
    parser.add_argument("--trainval", type=Path, default=None, help="an existing 850-scene table set")
    parser.add_argument("--skip-label", action="store_true")
    args = parser.parse_args(argv)
    try:
        import ray

        with_ray = bool(ray.__version__)
    except ImportError:
        print("Ray not installed: local engine only (pip install -c constraints.txt -e '.[distributed]')")
        with_ray = False
    work = Path(tempfile.mkdtemp(prefix="bench-scale-"))
    try:
        if not args.skip_label:
            from ovrecon.synth import SynthConfig, generate_dataset

            data = work / "data"
            generate_dataset(data, SynthConfig(scenes=args.scenes, samples=args.samples, sweeps=1, image_width=args.width,
                                               image_height=args.width * 9 // 16, seed=11), show_progress=False)
            label_runs(data, work, args.repeats, args.segmenter, with_ray)
        noop_schedule(args.trainval, work, with_ray)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
