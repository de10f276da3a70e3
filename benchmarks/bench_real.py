"""Label quality on every real keyframe in ../shared/fixtures, frame by frame and leave-one-frame-out.

    python benchmarks/bench_real.py [--fixtures ../shared/fixtures] [--work DIR] [--json OUT]

Frames (read their README for what each holds):

- **kf0**: nuScenes scene-0061, first keyframe (mmdet3d v1.x pickle; LiDAR and six cameras);
- **fdc39b23**: scene-0103's LiDAR keyframe (v0.x infos; no images: named from the LiDAR alone);
- **3950bd41**: scene-0103's camera keyframe (v0.x infos; no LiDAR): the image stages with the
  GT boxes imported (``label --boxes``), what segmentation and naming lose on their own.

Each frame goes through the same library calls as ``ovrecon label`` with the default backends
(grabcut + shape-prior), single sweep (what the frames have), then ``evaluate`` (min_visibility
2, objects within 50 m with >= 10 LiDAR points): vehicle recall / precision at BEV IoU 0.3 and at
2 m, pedestrian recall / precision at 1 m, per-class BEV IoU, pseudo / GT instance counts, and the
class-agnostic AP that UNION reports (nuScenes centre distance 0.5 / 1 / 2 / 4 m, ranked by
score, GT with >= 1 point) for the proposals and the labeled boxes.

**Leave-one-frame-out**: what is fitted on real data (the proposal confidence of
`ovrecon.proposals.confidence`, the only such fit) is refitted on one LiDAR frame and the other is
labeled and scored with that fit; the rows say which frame each fit saw.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


@dataclass(frozen=True)
class RealFrame:
    name: str
    infos: str  # relative to the fixtures folder
    token: str
    mode: str  # "lidar": propose + label; "gt-boxes": label --boxes with the info's own GT boxes


FRAMES = (
    RealFrame("kf0", "nuscenes-scene-0061-kf0/n015-2018-07-24-11-22-45+0800.pkl",
              "ca9a282c9e77460f8360f564131a8af5", "lidar"),
    RealFrame("fdc39b23", "nuscenes-scene-0103/nuscenes_infos_val.pkl", "fdc39b23ab4242eda6ec5e1e6574fe33", "lidar"),
    RealFrame("3950bd41", "nuscenes-scene-0103/nuscenes_infos_val.pkl", "3950bd41f74548429c0f7700ff3d8269", "gt-boxes"),
)


def _scene_of(dataset, token: str):
    for summary in dataset.scenes():
        scene = dataset.scene(summary.name)
        for sample in scene.samples:
            if sample.token == token:
                return scene, sample
    raise LookupError(f"no keyframe {token}")


def label_frame(frame: RealFrame, fixtures: Path, work: Path, confidence=None) -> dict:
    """Label one real frame as `ovrecon label` does and return its evaluation (+ proposal AP, seconds)."""
    from ovrecon.dataset import open_dataset
    from ovrecon.evaluate import EvalBox, SampleEval, evaluate_run, evaluate_samples, gt_visibility
    from ovrecon.pipeline.config import LabelConfig
    from ovrecon.pipeline.scene import label_scene
    from ovrecon.proposals.model import read_proposals
    from ovrecon.run import RunDirectory

    infos = fixtures / frame.infos
    dataset = open_dataset(infos)
    scene, sample = _scene_of(dataset, frame.token)
    run_root = work / frame.name
    boxes = infos if frame.mode == "gt-boxes" else None
    start = time.perf_counter()
    from ovrecon.proposals.config import ClusterConfig

    cluster = ClusterConfig() if confidence is None else ClusterConfig(confidence=str(confidence))
    label_scene(dataset, scene.name, run_root, LabelConfig(), boxes=boxes, cluster_config=cluster,
                samples=str(sample.index))
    seconds = time.perf_counter() - start
    run = RunDirectory(run_root)
    subset = replace(scene, samples=(sample,))
    report = evaluate_run(run, scene=subset)
    gt = [EvalBox(a.box, a.detection_class, 1.0, v, a.num_lidar_pts) for a, v in zip(sample.annotations, gt_visibility(sample))]
    proposals = read_proposals(run.proposal_path(sample.token)).proposals
    proposal_report = evaluate_samples([SampleEval(sample.token, gt, [EvalBox(p.box, None, p.score, 0, p.num_points)
                                                                      for p in proposals])])
    report["proposal_ap"] = proposal_report["ap"]
    report["proposals"] = len(proposals)
    report["seconds"] = round(seconds, 3)
    return report


def summarize(name: str, report: dict, fitted_on: str = "all") -> dict:
    boxes = report["boxes"]
    iou = report["iou"]["per_class"]
    veh, veh2 = boxes["vehicle"]["iou>=0.3"], boxes["vehicle"]["distance<=2.0m"]
    ped = boxes.get("pedestrian", {}).get("distance<=1m", {})
    return {
        "frame": name, "fitted_on": fitted_on,
        "vehicle_recall": veh["recall"], "vehicle_precision": veh["precision"], "vehicles": f"{veh['tp']}/{veh['gt']} +{veh['fp']} fp",
        "vehicle_recall_2m": veh2["recall"], "vehicle_precision_2m": veh2["precision"],
        "pedestrian_recall": ped.get("recall"), "pedestrian_precision": ped.get("precision"),
        "pedestrians": f"{ped.get('tp', 0)}/{ped.get('gt', 0)} +{ped.get('fp', 0)} fp",
        "car_iou": iou.get("car"), "pedestrian_iou": iou.get("pedestrian"), "base_miou": report["iou"]["base"],
        "novel_miou": report["iou"]["novel"], "vehicle_iou": report["vehicle_iou"],
        "ap_vehicle_boxes": report["ap"]["vehicle"]["mean"], "ap_object_boxes": report["ap"]["object"]["mean"],
        "ap_vehicle_proposals": report["proposal_ap"]["vehicle"]["mean"],
        "ap_object_proposals": report["proposal_ap"]["object"]["mean"],
        "counts": {"gt": report["statistics"]["gt"], "pseudo": report["statistics"]["pseudo"]},
        "seconds": report["seconds"],
    }


def _pct(v):
    return "-" if v is None else f"{100 * v:.1f}"


def print_table(rows: list[dict]) -> None:
    head = ("frame", "fit on", "veh R/P @0.3", "veh R/P @2m", "ped R/P @1m", "car IoU", "ped IoU", "base", "novel",
            "AP veh (boxes/props)", "AP obj (boxes/props)", "s")
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        print(f"| {r['frame']} | {r['fitted_on']} | {_pct(r['vehicle_recall'])} / {_pct(r['vehicle_precision'])} "
              f"({r['vehicles']}) | {_pct(r['vehicle_recall_2m'])} / {_pct(r['vehicle_precision_2m'])} | "
              f"{_pct(r['pedestrian_recall'])} / {_pct(r['pedestrian_precision'])} ({r['pedestrians']}) | "
              f"{_pct(r['car_iou'])} | {_pct(r['pedestrian_iou'])} | {_pct(r['base_miou'])} | {_pct(r['novel_miou'])} | "
              f"{_pct(r['ap_vehicle_boxes'])} / {_pct(r['ap_vehicle_proposals'])} | "
              f"{_pct(r['ap_object_boxes'])} / {_pct(r['ap_object_proposals'])} | {r['seconds']:.2f} |")
    print()
    print("instance counts (pseudo / GT, countable: <= 50 m, visibility >= 2):")
    for r in rows:
        gt, pseudo = r["counts"]["gt"], r["counts"]["pseudo"]
        names = sorted(set(gt) | set(pseudo))
        print(f"  {r['frame']:9s} ({r['fitted_on']}): " + ", ".join(f"{n} {pseudo.get(n, 0)}/{gt.get(n, 0)}" for n in names))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--fixtures", type=Path, default=ROOT.parent / "shared" / "fixtures")
    parser.add_argument("--work", type=Path, default=None)
    parser.add_argument("--json", type=Path, default=None, help="write the rows as JSON here")
    parser.add_argument("--no-lofo", action="store_true", help="skip the leave-one-frame-out rows")
    args = parser.parse_args(argv)
    os.environ.setdefault("OVRECON_NO_PROGRESS", "1")
    logging.basicConfig(level=logging.ERROR)
    if not (args.fixtures / FRAMES[0].infos).is_file():
        print(f"no real fixtures under {args.fixtures}: nothing to measure", file=sys.stderr)
        return 1
    work = Path(tempfile.mkdtemp(prefix="bench-real-")) if args.work is None else args.work
    rows = []
    import yaml

    from ovrecon.proposals.confidence import fit_from_rows, load_confidence, load_rows

    shipped = load_confidence()
    for frame in FRAMES:
        rows.append(summarize(frame.name, label_frame(frame, args.fixtures, work / "default"),
                              "synthetic + " + shipped.fitted_on_label.replace("real:", "")))
    if not args.no_lofo:
        stored = load_rows()
        real_share = float(shipped.notes.get("real_share", 0.5))
        for held_out in [f for f in FRAMES if f.mode == "lidar"]:
            names = [n for n in shipped.fitted_on if n != f"real:{held_out.name}"]
            fit = fit_from_rows(stored, names, real_share, shipped.threshold)
            path = work / f"confidence-without-{held_out.name}.yaml"
            path.write_text(yaml.safe_dump(fit.to_dict(), sort_keys=False), encoding="utf-8")
            report = label_frame(held_out, args.fixtures, work / f"lofo-{held_out.name}", confidence=path)
            seen = "+".join(n.replace("real:", "") for n in names if not n.startswith("synth"))
            rows.append(summarize(held_out.name, report, f"synthetic + {seen} (LOFO)"))
    print_table(rows)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
