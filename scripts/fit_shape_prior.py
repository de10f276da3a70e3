"""Estimate the shape model's per-class feature statistics from synthetic datasets with exact GT.

    python scripts/fit_shape_prior.py /work/synth/seed101 /work/synth/seed102 [--out FILE]

For every keyframe, the LiDAR clusters (`detect_clusters`, default `ClusterConfig`) are matched
to the GT box holding most of their points (at least half); unmatched clusters are background.
Prints, and with --out writes as YAML, the mean and std of ground clearance and top spread per
class and for background, the rate of points above the height cut, the class frequencies among
matched clusters and the background share. Use datasets you do not report on: these figures
become defaults (``ovrecon/data/shape_prior.yaml``).
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict

import numpy as np
from pathlib import Path

HEADER = """\
# ovrecon's shape-model parameters (ovrecon/proposals/shape.py), written by scripts/fit_shape_prior.py
# from synthetic training datasets that are not used for reporting (see docs/quality.md).
# Size means are not here: the vocabulary's (nuScenes class means) are used; size_std: std of the
# annotated (w, l, h) per class (per annotation, so long-lived objects weigh more).
# frequency: share of each class among LiDAR clusters matched to GT; background_prior: share of
# clusters matched to no object; classes: mean and std of ground clearance and top spread of the
# matched clusters; high_point_share: share of (object, background) clusters with >= 5 returns
# above 4.6 m over their footprint (ClusterConfig.high_point_height).
"""

HIGH_POINT_MIN = 5  # ShapePrior.high_point_min


def collect(roots, nsweeps: int = 10):
    from ovrecon.dataset import open_dataset
    from ovrecon.proposals.cluster import detect_clusters, sweep_count
    from ovrecon.proposals.config import ClusterConfig

    config = ClusterConfig(nsweeps=nsweeps)
    rows = []  # (class or "background", features)
    sizes = defaultdict(list)  # class -> GT wlh of every annotation
    for root in roots:
        dataset = open_dataset(root)
        for summary in dataset.scenes():
            scene = dataset.scene(summary.name)
            for sample in scene.samples:
                cloud = sample.load_lidar(sweep_count(sample, config))
                dets = detect_clusters(cloud.xyz, config, cloud.time_lag)
                anns = [a for a in sample.annotations if a.detection_class]
                for a in anns:
                    sizes[a.detection_class].append(a.box.wlh)
                for det in dets:
                    best, best_n = None, 0
                    for a in anns:
                        n = int(a.box.contains(det.points, margin=0.2).sum())
                        if n > best_n:
                            best, best_n = a, n
                    label = best.detection_class if best is not None and best_n >= 0.5 * len(det.points) else "background"
                    rows.append((label, det.features))
    return rows, sizes


def summarise(rows, sizes) -> dict:
    by = defaultdict(list)
    for label, f in rows:
        by[label].append(f)

    def stats(fs, key, floor):
        x = np.array([getattr(f, key) for f in fs])
        return [round(float(np.mean(x)), 3), round(max(float(np.std(x)), floor), 3)]

    classes = {c: {"clearance": stats(fs, "clearance", 0.05), "top_spread": stats(fs, "top_spread", 0.05)}
               for c, fs in sorted(by.items()) if c != "background" and len(fs) >= 3}
    objects = [f for c, fs in by.items() if c != "background" for f in fs]
    background = by.get("background", [])
    counts = {c: len(fs) for c, fs in sorted(by.items()) if c != "background"}
    total = sum(counts.values())
    size_std = {c: [round(max(float(v), 0.02), 3) for v in np.std(np.array(w), axis=0)]
                for c, w in sorted(sizes.items()) if len(w) >= 10}
    return {
        "size_std": size_std,
        "classes": classes,
        "background": {"clearance": stats(background, "clearance", 0.05),
                       "top_spread": stats(background, "top_spread", 0.05)} if background else None,
        "high_point_share": [round(float(np.mean([f.high_points >= HIGH_POINT_MIN for f in objects])), 3),
                             round(float(np.mean([f.high_points >= HIGH_POINT_MIN for f in background])), 3)
                             if background else None],
        "frequency": {c: round(n / total, 4) for c, n in counts.items()},
        "background_prior": round(len(background) / max(1, len(rows)), 3),
        "source": f"scripts/fit_shape_prior.py: {total} object and {len(background)} background clusters",
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("roots", nargs="+")
    parser.add_argument("--sweeps", type=int, default=10)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    import yaml

    result = summarise(*collect(args.roots, args.sweeps))
    result["source"] += f" of {', '.join(Path(r).name for r in args.roots)} (--sweeps {args.sweeps})"
    text = HEADER + yaml.safe_dump({"version": 1, **result}, sort_keys=False)
    print(text)
    if args.out:
        from ovrecon.atomic import write_text

        write_text(args.out, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
