"""Speed and memory of the figures (`ovrecon show`) and the browser viewer (`ovrecon view`).

Run: ``python benchmarks/bench_viz.py [--repeats 3] [--gaussians 50000]``.

- show: seconds per keyframe (read the run's boxes and masks, draw, write the PNG), pinned to one
  core, on the real nuScenes keyframe of ../shared/fixtures (six 1600x900 cameras; skipped where
  absent) and on data_samples (800x450), both labeled here first with the default backends. The
  floor in the same run: decoding the six images alone, and the ratio. Target: <= 1 s per
  1600x900 keyframe on one core.
- view: start-up (a fresh ``ovrecon view RUN --port 0`` process, from its start to the printed
  URL: Python, imports, the scene read, the server up) and the page's first frame in headless
  Chromium with software WebGL (navigation until the GUI, sent after every scene node, is on the
  page, plus two animation frames), for data_samples and for the same run with a random
  ``--gaussians``-Gaussian reconstruction; the server process's resident memory after start-up,
  with one browser connected, and its peak. Medians of --repeats fresh starts.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
REPO = Path(__file__).resolve().parents[1]
REAL = REPO.parent / "shared/fixtures/nuscenes-scene-0061-kf0/n015-2018-07-24-11-22-45+0800.pkl"


def label(dataroot: Path, out: Path) -> Path:
    subprocess.run([sys.executable, "-m", "ovrecon.cli.main", "-q", "label", "--dataroot", str(dataroot),
                    "--out", str(out)], check=True)
    return out


def bench_show(run: Path, repeats: int) -> dict:
    from ovrecon.viz.figures import RunView, _read_rgb, draw_keyframe, figure_name

    view = RunView(run)
    out = Path(tempfile.mkdtemp(prefix="bench-show-"))
    times, floor = [], []
    for _ in range(repeats):
        for sample in view.samples:
            t0 = time.perf_counter()
            figure = draw_keyframe(view.keyframe(sample))
            figure.write(out / figure_name(sample))
            times.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            for image in sample.cameras.values():
                cam = image.camera
                _read_rgb(image.path, 480, int(round(480 * cam.height / cam.width)))
            floor.append(time.perf_counter() - t0)
    cam = view.samples[0].camera(next(iter(view.samples[0].cameras)))
    return {"keyframes": len(view.samples), "image": f"{cam.width}x{cam.height}", "canvas": figure.image.shape[:2],
            "s_per_keyframe": statistics.median(times), "decode_floor_s": statistics.median(floor)}


def add_random_reconstruction(run: Path, n: int, seed: int = 0) -> Path:
    import json

    import numpy as np

    from ovrecon.atomic import write_json
    from ovrecon.splat.ply import GaussianCloud, write_ply

    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    cloud = GaussianCloud(means=rng.uniform([-40, -40, 0], [40, 40, 4], (n, 3)), quats=q / np.linalg.norm(q, axis=1)[:, None],
                          log_scales=np.log(rng.uniform(0.05, 0.4, (n, 3))), opacity_logits=rng.normal(1.0, 0.5, n),
                          sh_dc=rng.normal(0, 1, (n, 3)))
    recon = run / "recon"
    write_ply(recon / "gaussians.ply", cloud, 0)
    manifest = json.loads((run / "manifest.json").read_text())
    from ovrecon.dataset import open_dataset

    first = open_dataset(manifest["dataroot"]).scene(manifest["scene"]).samples[0].token
    write_json(recon / "metrics.json", {"keyframes": [first], "gaussians": n})
    return recon


def _rss_of(pid: int) -> tuple[float, float]:
    """Return (resident set, its peak) of process `pid` in MiB (Linux /proc)."""
    fields = dict(line.split(":", 1) for line in Path(f"/proc/{pid}/status").read_text().splitlines() if ":" in line)
    return int(fields["VmRSS"].split()[0]) / 1024, int(fields["VmHWM"].split()[0]) / 1024


def bench_view(run: Path, repeats: int) -> dict:
    """Start `ovrecon view RUN` as a user would (a fresh process), `repeats` times; time it, load its page, read its memory."""
    import signal

    from ovrecon.viz.browser import HeadlessPage, find_chromium

    startups, frames, rss = [], [], {}
    for attempt in range(repeats):
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-m", "ovrecon.cli.main", "-q", "view", str(run), "--port", "0"],
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        try:
            line = ""
            while not line.startswith("ovrecon view: "):
                line = proc.stdout.readline()
                if not line:
                    raise RuntimeError(f"ovrecon view exited with {proc.wait()}")
            startups.append(time.perf_counter() - t0)
            url = line.split()[2]
            rss["start"] = _rss_of(proc.pid)[0]
            if find_chromium() is None:
                continue
            with HeadlessPage(1280, 720, timeout=120) as page:
                t0 = time.perf_counter()
                page.goto(url)
                page.wait_for("document.querySelector('canvas') !== null && "
                              "document.body.innerText.includes('pseudo boxes')", 120, 0.02)
                page.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => r(true))))")
                frames.append(time.perf_counter() - t0)
                rss["client"], rss["peak"] = _rss_of(proc.pid)
        finally:
            proc.send_signal(signal.SIGINT)
            proc.wait(30)
            proc.stdout.close()
    return {"startup_s": statistics.median(startups), "first_frame_s": statistics.median(frames) if frames else None,
            "rss_start_mb": rss.get("start"), "rss_client_mb": rss.get("client"), "rss_peak_mb": rss.get("peak")}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--gaussians", type=int, default=50_000)
    args = parser.parse_args(argv)
    import cv2

    cv2.setNumThreads(1)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    tmp = Path(tempfile.mkdtemp(prefix="bench-viz-"))
    rows = []
    if REAL.is_file():
        rows.append(("real keyframe", bench_show(label(REAL, tmp / "real"), args.repeats)))
    ds = label(REPO / "data_samples", tmp / "ds")
    rows.append(("data_samples", bench_show(ds, args.repeats)))
    print("show (one core): data | image | canvas | s/keyframe | six-image decode floor | ratio")
    for name, r in rows:
        print(f"  {name} | {r['image']} | {r['canvas'][1]}x{r['canvas'][0]} | {r['s_per_keyframe']:.3f} | "
              f"{r['decode_floor_s']:.3f} | {r['s_per_keyframe'] / r['decode_floor_s']:.1f}x")
    if hasattr(os, "sched_setaffinity"):  # the viewer and the browser get the machine back
        os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
    views = [("data_samples (10 keyframes)", bench_view(ds, args.repeats))]
    add_random_reconstruction(ds, args.gaussians)
    views.append((f"data_samples + {args.gaussians} Gaussians", bench_view(ds, args.repeats)))
    print("view: scene | start-up s (process start to URL) | first frame s | server RSS after start / with a client / peak (MiB)")
    for name, r in views:
        ff = "-" if r.get("first_frame_s") is None else f"{r['first_frame_s']:.2f}"
        mb = lambda v: "-" if v is None else f"{v:.0f}"  # noqa: E731
        print(f"  {name} | {r['startup_s']:.2f} | {ff} | {mb(r['rss_start_mb'])} / {mb(r['rss_client_mb'])} / "
              f"{mb(r['rss_peak_mb'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
