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
# size_mean: mean of the annotated (w, l, h) per class, used only for kinds a vocabulary does not list
# (a vocabulary's classes keep its means, the nuScenes class means); size_std: std of the
# annotated (w, l, h) per class (per annotation, so long-lived objects weigh more); full_view_ratio:
# the 90th percentile of visible over annotated footprint extent (w, l) per class, at most 1
# (FULL_VIEW_QUANTILE: the best-seen views show what a fully seen object spans); far_share: of what
# a view leaves unseen of each footprint extent (w, l) beyond full_view_ratio, the share on its far
# side from the sensor, the weighted median that minimises the summed centre error, in [0.5, 1],
# over views that span the other extent (FULL_OTHER_AXIS), not fragments; full_by_ray_angle: per class
# (and "objects"), the share of views whose cluster spans the whole length (width) of its GT box, at
# least FULL_SEEN of what full_view_ratio says a full view spans, per 15-degree bin of the angle
# between the box's length axis and the sensor's ray (shrunk towards "objects" by RAY_SMOOTHING views).
# frequency: share of each class among LiDAR clusters matched to GT; background_prior: share of
# clusters matched to no object; high_point_share: share of (object, background) clusters with >= 5
# returns above 4.6 m over their footprint (ClusterConfig.high_point_height); histograms: counts of
# ground clearance, top spread and edge fit per class, for all objects and for background, and of
# the background clusters' visible log length, log width and height; visible_height: measured
# visible heights per class; speed: measured speeds (sweeps spanning >= 0.3 s) per class and background.
"""

HIGH_POINT_MIN = 5  # ShapePrior.high_point_min
FULL_VIEW_QUANTILE = 90
MIN_CLASS_CLUSTERS = 30  # matched clusters a class needs for its full_view_ratio and far_share
FULL_OTHER_AXIS = 0.9  # far_share: share of the other extent's full view a view must span
FULL_SEEN = 0.85  # full_by_ray_angle: a view spans an extent whole from this share of its full view
RAY_SMOOTHING = 5.0  # full_by_ray_angle: pseudo-views of the pooled table added to each class's bins


def collect(roots, nsweeps: int = 10, jobs: int = 1):
    """Return (rows, sizes) over all roots, `jobs` roots at a time."""
    if jobs > 1 and len(roots) > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(min(jobs, len(roots))) as pool:
            parts = list(pool.map(_collect_root, roots, [nsweeps] * len(roots)))
    else:
        parts = [_collect_root(root, nsweeps) for root in roots]
    rows, sizes = [], defaultdict(list)
    for part_rows, part_sizes in parts:
        rows.extend(part_rows)
        for c, wlh in part_sizes.items():
            sizes[c].extend(wlh)
    return rows, sizes


def _collect_root(root, nsweeps: int):
    from ovrecon.dataset import open_dataset
    from ovrecon.proposals.cluster import detect_clusters, sweep_count
    from ovrecon.proposals.config import ClusterConfig
    from ovrecon.proposals.shape import ray_angle

    config = ClusterConfig(nsweeps=nsweeps)
    rows = []  # (class or "background", features, GT wlh, spans (see _spans), GT length axis' ray angle; or Nones)
    sizes = defaultdict(list)  # class -> GT wlh of every annotation
    dataset = open_dataset(root)
    for summary in dataset.scenes():
        scene = dataset.scene(summary.name)
        for sample in scene.samples:
            cloud = sample.load_lidar(sweep_count(sample, config))
            dets = detect_clusters(cloud.xyz, config, cloud.time_lag, cloud.ring, sample.T_ego_lidar.matrix[:3, 3])
            anns = [a for a in sample.annotations if a.detection_class]
            for a in anns:
                sizes[a.detection_class].append(a.box.wlh)
            for det in dets:
                best, best_n = None, 0
                for a in anns:
                    n = int(a.box.contains(det.points, margin=0.2).sum())
                    if n > best_n:
                        best, best_n = a, n
                matched = best is not None and best_n >= 0.5 * len(det.points)
                sensor_xy = sample.T_ego_lidar.matrix[:2, 3]
                rows.append((best.detection_class, det.features, best.box.wlh, _spans(det.points, best.box, sensor_xy),
                             ray_angle(best.box.yaw, best.box.center, sensor_xy)) if matched
                            else ("background", det.features, None, None, None))
    return rows, sizes


def _spans(points: np.ndarray, box, sensor_xy: np.ndarray) -> tuple[float, float, float, float]:
    """Return (lo, hi) of points [N, 3] along the box's length axis, then along its width axis,
    from its centre and positive away from the sensor."""
    e1 = np.array([np.cos(box.yaw), np.sin(box.yaw)])
    ray = box.center[:2] - sensor_xy
    out = []
    for axis in (e1, np.array([-e1[1], e1[0]])):
        u = (points[:, :2] - box.center[:2]) @ axis * (1.0 if ray @ axis >= 0 else -1.0)
        out += [float(u.min()), float(u.max())]
    return tuple(out)


def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    order = np.argsort(x)
    cum = np.cumsum(w[order])
    return float(x[order][np.searchsorted(cum, cum[-1] / 2)])


def fit_far_share(spans: list, wlh: list, ratio_wl: tuple[float, float]) -> list[float]:
    """Return (w, l) far shares of one class's matched clusters (`_spans`, GT wlh), whose views
    first grow about their centres to their extents over `ratio_wl` (as completion does).

    A share s puts the centre of the grown footprint at c + r (s - 1/2), c the centre of the
    grown view and r what is left to grow; the weighted median of 1/2 - c / r (weights r)
    minimises the summed |centre error|. An extent's views count where more than 2 % of it is
    left unseen and the other extent is seen whole (FULL_OTHER_AXIS of its full view): a
    fragment (a truck's cab, an excavator's arm) says nothing of where the rest of the object
    lies. With fewer than MIN_CLASS_CLUSTERS such views the share is 1 (all away).
    """
    spans, wlh = np.asarray(spans, float).reshape(-1, 4), np.asarray(wlh, float).reshape(-1, 3)
    seen = {"w": spans[:, 3] - spans[:, 2], "l": spans[:, 1] - spans[:, 0]}
    true = {"w": wlh[:, 0], "l": wlh[:, 1]}
    ratio = {"w": ratio_wl[0], "l": ratio_wl[1]}
    low = {"w": spans[:, 2], "l": spans[:, 0]}
    out = []
    for axis, other in (("w", "l"), ("l", "w")):
        grown = np.minimum(true[axis], seen[axis] / ratio[axis])
        rest = true[axis] - grown
        ok = (rest > 0.02 * true[axis]) & (seen[other] >= FULL_OTHER_AXIS * ratio[other] * true[other])
        if ok.sum() < MIN_CLASS_CLUSTERS:
            out.append(1.0)
            continue
        center = low[axis][ok] + seen[axis][ok] / 2
        out.append(round(float(np.clip(_weighted_median(0.5 - center / rest[ok], rest[ok]), 0.5, 1.0)), 3))
    return out


def fit_full_by_ray_angle(views: dict, full_view_ratio: dict) -> dict:
    """Return {class or "objects": [[length], [width]]}: per ray-angle bin, the share of a class's
    views (`views[c]`: (spans, GT wlh, ray angle)) that span the whole length (width) of the box.

    Classes with fewer than MIN_CLASS_CLUSTERS views take the pooled "objects" table; a class's
    bins are shrunk towards it by RAY_SMOOTHING pseudo-views, the pooled bins towards 1/2 by one.
    """
    from ovrecon.proposals.shape import RAY_ANGLE_BINS, ray_angle_bin

    def counts(rows, ratio_wl):
        spans = np.array([r[0] for r in rows], float).reshape(-1, 4)
        wlh = np.array([r[1] for r in rows], float).reshape(-1, 3)
        bins = ray_angle_bin([r[2] for r in rows])
        whole = [(spans[:, 1] - spans[:, 0]) >= FULL_SEEN * ratio_wl[1] * wlh[:, 1],
                 (spans[:, 3] - spans[:, 2]) >= FULL_SEEN * ratio_wl[0] * wlh[:, 0]]
        n = np.bincount(bins, minlength=RAY_ANGLE_BINS).astype(float)
        return n, [np.bincount(bins, weights=w.astype(float), minlength=RAY_ANGLE_BINS) for w in whole]

    per_class = {c: counts(rows, full_view_ratio.get(c, (1.0, 1.0))) for c, rows in sorted(views.items()) if rows}
    n_all = sum(n for n, _ in per_class.values())
    k_all = [sum(k[a] for _, k in per_class.values()) for a in (0, 1)]
    pooled = [(k_all[a] + 0.5) / (n_all + 1.0) for a in (0, 1)]
    out = {"objects": [[round(float(v), 3) for v in pooled[a]] for a in (0, 1)]}
    for c, (n, k) in per_class.items():
        if n.sum() >= MIN_CLASS_CLUSTERS:
            out[c] = [[round(float(v), 3) for v in (k[a] + RAY_SMOOTHING * pooled[a]) / (n + RAY_SMOOTHING)]
                      for a in (0, 1)]
    return out


BINS = {
    "clearance": np.round(np.arange(0.25, 4.01, 0.15), 3),
    "top_spread": np.round(np.arange(0.0, 1.001, 0.05), 3),
    "edge_fit": np.round(np.arange(0.0, 1.001, 0.05), 3),
    "log_length": np.round(np.linspace(np.log(0.05), np.log(30.0), 25), 4),
    "log_width": np.round(np.linspace(np.log(0.05), np.log(8.0), 20), 4),
    "height": np.round(np.arange(0.0, 4.51, 0.25), 3),
    "visible_height": np.round(np.arange(0.0, 4.51, 0.2), 3),
    # m/s: the first bin is "standing" (no motion found over the sweeps); only measured speeds count
    "speed": np.array([0.0, 0.3, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0, 15.0, 20.0, 40.0]),
}


def feature_value(f, name: str) -> float:
    if name == "log_length":
        return float(np.log(f.visible_lwh[0]))
    if name == "log_width":
        return float(np.log(f.visible_lwh[1]))
    if name in ("height", "visible_height"):
        return float(f.visible_lwh[2])
    return float(getattr(f, name))


def histogram(fs, name: str) -> list[int]:
    edges = BINS[name]
    if name == "speed":
        fs = [f for f in fs if f.speed >= 0]
    x = np.array([feature_value(f, name) for f in fs])
    idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
    return np.bincount(idx, minlength=len(edges) - 1).tolist()


def summarise(rows, sizes) -> dict:
    by, ratios, views = defaultdict(list), defaultdict(list), defaultdict(list)
    for label, f, wlh, span, angle in rows:
        by[label].append(f)
        if wlh is not None:  # visible short / true width, visible long / true length
            ratios[label].append((f.visible_lwh[1] / min(wlh[0], wlh[1]), f.visible_lwh[0] / max(wlh[0], wlh[1])))
            views[label].append((span, wlh, angle))
    objects = [f for c, fs in by.items() if c != "background" for f in fs]
    background = by.get("background", [])
    counts = {c: len(fs) for c, fs in sorted(by.items()) if c != "background"}
    total = sum(counts.values())
    histograms = {}
    for name in BINS:
        groups = {"objects": histogram(objects, name), "background": histogram(background, name)}
        if name in ("clearance", "top_spread", "edge_fit", "visible_height", "speed"):
            groups.update({c: histogram(fs, name) for c, fs in sorted(by.items()) if c != "background"})
        histograms[name] = {"edges": [float(e) for e in BINS[name]], "counts": groups}
    size_std = {c: [round(max(float(v), 0.02), 3) for v in np.std(np.array(w), axis=0)]
                for c, w in sorted(sizes.items()) if len(w) >= 10}
    size_mean = {c: [round(float(v), 3) for v in np.mean(np.array(w), axis=0)]
                 for c, w in sorted(sizes.items()) if len(w) >= 10}
    full_view_ratio = {c: [round(float(min(1.0, v)), 3) for v in np.percentile(np.array(r), FULL_VIEW_QUANTILE, axis=0)]
                       for c, r in sorted(ratios.items()) if len(r) >= MIN_CLASS_CLUSTERS}
    far_share = {c: fit_far_share([s for s, _, _ in views[c]], [w for _, w, _ in views[c]], tuple(ratio))
                 for c, ratio in full_view_ratio.items()}
    share = lambda fs: round(float(np.mean([f.high_points >= HIGH_POINT_MIN for f in fs])), 3) if fs else 0.5  # noqa: E731
    return {
        "size_std": size_std,
        "size_mean": size_mean,
        "full_view_ratio": full_view_ratio,
        "far_share": far_share,
        "full_by_ray_angle": fit_full_by_ray_angle(views, full_view_ratio),
        "frequency": {c: round(n / total, 4) for c, n in counts.items()},
        "background_prior": round(len(background) / max(1, len(rows)), 3),
        "high_point_share": [max(share(objects), 0.002), min(share(background), 0.998)],
        "histograms": histograms,
        "source": f"scripts/fit_shape_prior.py: {total} object and {len(background)} background clusters",
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("roots", nargs="+")
    parser.add_argument("--sweeps", type=int, default=10)
    parser.add_argument("--jobs", type=int, default=1, help="datasets read in parallel")
    parser.add_argument("--out", default=None)
    parser.add_argument("--update", default=None, metavar="PRIOR",
                        help="refit only --fields into this prior file, keeping its other fields and its header")
    parser.add_argument("--fields", default="full_by_ray_angle", help="with --update: comma-separated fields to refit")
    args = parser.parse_args(argv)
    import yaml

    result = summarise(*collect(args.roots, args.sweeps, args.jobs))
    datasets = f"{', '.join(Path(r).name for r in args.roots)} (--sweeps {args.sweeps})"
    result["source"] += f" of {datasets}"
    if args.update:
        text = _updated(Path(args.update), result, [f.strip() for f in args.fields.split(",") if f.strip()], datasets)
    else:
        text = HEADER + yaml.safe_dump({"version": 1, **result}, sort_keys=False, default_flow_style=None, width=200)
    print(text)
    if args.out:
        from ovrecon.atomic import write_text

        write_text(args.out, text)
    return 0


def _updated(path: Path, result: dict, fields: list[str], source: str) -> str:
    """Return the text of the prior at `path` with `fields` replaced by `result`'s, their source noted in its header."""
    import yaml

    unknown = [f for f in fields if f not in result or f == "source"]
    if unknown:
        raise SystemExit(f"--fields: not fitted by this script: {', '.join(unknown)}")
    text = path.read_text(encoding="utf-8")
    header = [line for line in text.splitlines() if line.startswith("#")]
    data = yaml.safe_load(text)
    for f in fields:
        data[f] = result[f]
    note = f"# {', '.join(fields)} refitted by --update from {source}."
    header = [line for line in header if not line.startswith(f"# {', '.join(fields)} refitted by --update")]
    body = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=200)
    return "\n".join(header + [note]) + "\n" + body


if __name__ == "__main__":
    sys.exit(main())
