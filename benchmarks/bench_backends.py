"""Benchmark of the weight-free backends: GrabCut seconds per 2D instance, size-prior seconds per box.

    OMP_NUM_THREADS=1 python benchmarks/bench_backends.py [--repeats 5] [--json]

GrabCut runs on a synthetic 1600x900 image (textured background, textured ellipses) with
instances of typical projected sizes (40 to 700 px); each timing is the median over
`--repeats` runs, reported per instance, beside the `box` baseline in the same run. The
size-prior classifier is timed on 1000 boxes with LiDAR points. Mask IoU against the known
objects is printed too.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "segment"))

from synthetic_scenes import iou, lidar_like_points, loose_hull, textured_background  # noqa: E402

from ovrecon.classify import CropItem, get_classifier  # noqa: E402
from ovrecon.geometry import Box3D  # noqa: E402
from ovrecon.segment import BoxPrompt, get_segmenter  # noqa: E402
from ovrecon.vocab import Vocabulary  # noqa: E402

# (centre u, centre v, semi-axis u, semi-axis v): a spread of projected object sizes.
OBJECTS = [(200, 500, 20, 30), (500, 450, 60, 40), (900, 500, 150, 90), (1300, 420, 300, 200),
           (700, 700, 100, 60), (1100, 250, 40, 70), (350, 250, 90, 120), (1450, 780, 120, 80)]


def make_scene(seed: int = 0):
    import cv2

    rng = np.random.default_rng(seed)
    image = textured_background(900, 1600, seed)
    truths, prompts = [], []
    for k, (cu, cv, au, av) in enumerate(OBJECTS):
        truth = np.zeros((900, 1600), np.uint8)
        cv2.ellipse(truth, (cu, cv), (au, av), 0, 0, 360, 1, -1)
        truth = truth.astype(bool)
        colour = rng.uniform(30, 230, 3)
        image[truth] = np.clip(colour + rng.normal(0, 12, (truth.sum(), 3)), 0, 255).astype(np.uint8)
        truths.append(truth)
    for k, (cu, cv, au, av) in enumerate(OBJECTS):
        hull = loose_hull((cu, cv), (au, av))
        box = tuple(float(x) for x in (*hull.min(0), *hull.max(0)))
        others = np.any([t for j, t in enumerate(truths) if j != k], axis=0)
        fg, _ = lidar_like_points(truths[k] & ~others, box, seed=k)
        _, bg = lidar_like_points(truths[k] | others, box, seed=k)
        prompts.append(BoxPrompt(box, hull, fg, bg))
    return image, truths, prompts


def time_segmenter(seg, image, prompts, repeats: int) -> tuple[float, list]:
    times, results = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        results = seg.segment(image, prompts)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) / len(prompts), results


REAL_PKL = Path(__file__).resolve().parents[2] / "shared" / "fixtures" / "nuscenes-scene-0061-kf0" / \
    "n015-2018-07-24-11-22-45+0800.pkl"


def real_keyframe_prompts():
    """Return [(image, prompts)] per camera of the real keyframe, GT boxes projected (None when absent)."""
    if not REAL_PKL.is_file():
        return None
    from PIL import Image

    from ovrecon.dataset import open_dataset

    ds = open_dataset(REAL_PKL)
    sample = ds.scene(ds.scenes()[0].name).samples[0]
    views = []
    for channel, cam_image in sample.cameras.items():
        image = np.asarray(Image.open(cam_image.path).convert("RGB"))
        prompts = []
        for ann in sample.annotations:
            proj = cam_image.camera.project_box(ann.box)
            u0, v0, u1, v1 = proj.bbox or (0, 0, 0, 0)
            if proj.visible and min(u1 - u0, v1 - v0) >= 1:
                prompts.append(BoxPrompt(proj.bbox, proj.hull))
        views.append((channel, image, prompts))
    return views


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    image, truths, prompts = make_scene()
    report = {"image": "1600x900", "instances": len(prompts), "repeats": args.repeats}
    for name, options in [("box", {}), ("grabcut", {"iterations": 1}), ("grabcut", {"iterations": 2}),
                          ("grabcut", {"iterations": 5}), ("grabcut", {"iterations": 2, "max_side": 400}),
                          ("grabcut", {"iterations": 2, "max_side": 128})]:
        seg = get_segmenter(name, **options)
        per_instance, results = time_segmenter(seg, image, prompts, args.repeats)
        label = name + "".join(f"-{k}{v}" for k, v in options.items())
        ious = [iou(r.mask, t) for r, t in zip(results, truths)]
        report[label] = {"s_per_instance": round(per_instance, 5), "mean_iou": round(float(np.mean(ious)), 4),
                         "min_iou": round(float(np.min(ious)), 4)}
        # Without LiDAR point prompts (hull only).
        if options == {"iterations": 2}:
            bare = [BoxPrompt(p.box_xyxy, p.hull) for p in prompts]
            t_bare, res_bare = time_segmenter(seg, image, bare, args.repeats)
            ious = [iou(r.mask, t) for r, t in zip(res_bare, truths)]
            report["grabcut-iterations2-no-points"] = {"s_per_instance": round(t_bare, 5),
                                               "mean_iou": round(float(np.mean(ious)), 4),
                                               "min_iou": round(float(np.min(ious)), 4)}

    views = real_keyframe_prompts()
    if views is not None:
        seg = get_segmenter("grabcut")
        n = sum(len(p) for _, _, p in views)
        times = []
        for _ in range(max(1, args.repeats // 2)):
            t0 = time.process_time()  # CPU seconds: less sensitive to a shared machine than wall time
            for _, image, prompts in views:
                if prompts:
                    seg.segment(image, prompts)
            times.append(time.process_time() - t0)
        report["grabcut-default-real-keyframe"] = {
            "instances": n, "cpu_s_per_instance": round(statistics.median(times) / n, 5),
            "cpu_s_all_views": round(statistics.median(times), 3)}

    vocab = Vocabulary.load()
    rng = np.random.default_rng(0)
    items = []
    for _ in range(1000):
        wlh = rng.uniform([0.4, 0.4, 0.8], [3.0, 12.0, 4.0])
        box = Box3D.from_yaw([10.0, 0.0, wlh[2] / 2], wlh, rng.uniform(-3, 3), "ego")
        pts = np.column_stack([rng.uniform(9, 11, 50), rng.uniform(-1, 1, 50), rng.uniform(0, wlh[2], 50)])
        items.append(CropItem(box, points=pts))
    clf = get_classifier("size-prior")
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        clf.classify(items, vocab)
        times.append(time.perf_counter() - t0)
    report["size-prior"] = {"s_per_box": round(statistics.median(times) / len(items), 7), "boxes": len(items)}

    if args.json:
        print(json.dumps(report))
        return
    for key, value in report.items():
        print(f"{key:24s} {value}")


if __name__ == "__main__":
    main()
