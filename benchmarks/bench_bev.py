"""Milliseconds to rasterize 100 boxes into all channels (target <= 5 ms), and the ratio to the reference.

Run: ``OMP_NUM_THREADS=1 python benchmarks/bench_bev.py [--repeats 50]``. 100 random boxes
(sizes of pedestrians to buses, any yaw, some partly outside the grid) in 8 classes on the
200 x 200 grid; the reference is `rasterize_boxes_reference` (point-in-polygon of every cell
centre per box), timed in the same run. Prints medians.
"""

from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from timing import median_ms  # noqa: E402



def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--boxes", type=int, default=100)
    args = parser.parse_args(argv)
    from ovrecon.bev import rasterize_boxes, rasterize_boxes_reference
    from ovrecon.geometry import BEVGrid, Box3D

    classes = ("car", "truck", "trailer", "bus", "construction_vehicle", "pedestrian", "motorcycle", "bicycle")
    rng = np.random.default_rng(0)
    boxes = [Box3D.from_yaw([*rng.uniform(-55, 55, 2), 1.0], [rng.uniform(0.5, 3), rng.uniform(0.5, 12), 1.5],
                            rng.uniform(-np.pi, np.pi), "ego") for _ in range(args.boxes)]
    labels = [classes[i % len(classes)] for i in range(args.boxes)]
    vis = rng.integers(1, 5, args.boxes)
    grid = BEVGrid()
    fast = median_ms(lambda: rasterize_boxes(boxes, labels, classes, grid, vis), args.repeats)
    ref = median_ms(lambda: rasterize_boxes_reference(boxes, labels, classes, grid, vis), max(3, args.repeats // 10))
    print(f"{args.boxes} boxes, {len(classes)} classes, 200x200: fast {fast:.2f} ms, reference {ref:.1f} ms, "
          f"ratio {ref / fast:.0f}x (medians, OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
