"""Label quality on synthetic datasets with exact GT: per-class BEV IoU, base/novel means, recall/precision.

    python benchmarks/bench_quality.py [--seeds 201,202,203] [--data-samples] [--work DIR] [--real PKL] [--sweeps N]

Generates one synthetic scene per seed (`ovrecon synth`, 10 keyframes, 9 sweeps, 800x450), labels
each with the default backends (`ovrecon label`), evaluates it (`ovrecon evaluate`, min_visibility 2)
and prints per dataset and as a mean:

- **default**: the whole pipeline;
- **GT labels**: the same boxes, each renamed to the class of the GT box it matches (centre within
  2 m, else left as is): what is lost to naming rather than to geometry;
- the class-agnostic vehicle recall / precision at BEV IoU 0.3 and the pseudo/GT instance ratios
  of car and pedestrian.

Report on seeds the defaults were neither fitted nor tuned on (`ovrecon/data/shape_prior.yaml`
was fitted on seeds 101-104 and 109-128; the defaults were tuned on 105-108, 201-204, 301-304 and
601-616, see docs/quality.md). `--real` adds the real keyframe (an mmdet3d .pkl) for the vehicle figures.
`--sweeps 3` (or 2, 1) clusters fewer LiDAR reads per keyframe: the same scenes as a dataset that
keeps fewer sweep files records them.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def ovrecon(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "ovrecon.cli.main", "-q", *args], check=True, cwd=ROOT,
                   stdout=subprocess.DEVNULL)


def relabel_with_gt(run: Path, dataroot: str) -> dict:
    """Return the evaluation of a run's boxes after renaming each to its matched GT box's class."""
    from ovrecon.dataset import open_dataset
    from ovrecon.evaluate import EvalBox, SampleEval, evaluate_samples, gt_visibility
    from ovrecon.labels import read_labeled_boxes
    from ovrecon.run import RunDirectory

    rd = RunDirectory(run)
    scene = open_dataset(dataroot).scene(rd.read_manifest()["scene"])
    samples = []
    for s in scene.samples:
        _, boxes = read_labeled_boxes(rd.boxes_path(s.token))
        gts = [EvalBox(a.box, a.detection_class, 1.0, v, a.num_lidar_pts)
               for a, v in zip(s.annotations, gt_visibility(s))]
        centers = np.array([g.box.center[:2] for g in gts]).reshape(-1, 2)
        preds = []
        for b in boxes:
            label = b.label
            if len(centers):
                d = np.hypot(*(centers - b.box.center[:2]).T)
                j = int(np.argmin(d))
                if d[j] <= 2.0 and gts[j].label:
                    label = gts[j].label
            preds.append(EvalBox(b.box, label, b.score, b.visibility))
        samples.append(SampleEval(s.token, gts, preds))
    return evaluate_samples(samples)


def label_ablated(root: str, run: Path, sweeps: int, ablate: set) -> None:
    """Label as `ovrecon label --sweeps N` does, in-process, with the `ablate` stages switched off."""
    from ovrecon.dataset import open_dataset
    from ovrecon.pipeline.config import LabelConfig
    from ovrecon.pipeline.scene import label_scene
    from ovrecon.proposals.config import ClusterConfig

    cluster = ClusterConfig(nsweeps=sweeps)
    if "confidence" in ablate:
        cluster = cluster.replace(confidence="raw")
    if "person-pairs" in ablate:
        cluster = cluster.replace(person_pair_length=(0.0, cluster.person_pair_length[1]))
    if "walls" in ablate:
        cluster = cluster.replace(wall_min_length=0.0)
    dataset = open_dataset(root)
    label_scene(dataset, dataset.default_scene(), run, LabelConfig(min_score=0.0 if "confidence" in ablate else None),
                cluster_config=cluster, force=True)


def summary(report: dict) -> dict:
    v = report["boxes"]["vehicle"]["iou>=0.3"]
    ratio = report["statistics"]["ratio"]
    return {"base": report["iou"]["base"], "novel": report["iou"]["novel"], "per_class": report["iou"]["per_class"],
            "vehicle_recall": v["recall"], "vehicle_precision": v["precision"],
            "ratio_car": ratio.get("car"), "ratio_pedestrian": ratio.get("pedestrian")}


def fmt(x, scale=100.0, digits=1):
    return "-" if x is None else f"{scale * x:.{digits}f}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="201,202,203")
    parser.add_argument("--data-samples", action="store_true", help="Also evaluate the bundled data_samples/.")
    parser.add_argument("--work", default=None, help="Keep datasets and runs here (default: a temporary folder).")
    parser.add_argument("--real", default=None, help="An mmdet3d .pkl of a real keyframe (vehicle figures only).")
    parser.add_argument("--json", default=None, help="Write all figures to this JSON file.")
    parser.add_argument("--sweeps", type=int, default=10,
                        help="LiDAR reads per keyframe to cluster (label --sweeps): 3 reads the 10-sweep "
                             "datasets as data_samples is recorded (the keyframe and 2 sweeps, 0.1 s).")
    parser.add_argument("--clutter", type=float, default=1.0,
                        help="ovrecon synth --clutter: street furniture and car parks (0: the bare street of "
                             "the tables in docs/quality.md before the furniture; datasets are kept apart per value).")
    parser.add_argument("--ablate", default="", help="Comma-separated stages to switch off, labeling in-process: "
                        "confidence (raw clustering scores, no min_score), person-pairs (no split of two people), "
                        "walls (no people proposed apart from the walls they stand at).")
    args = parser.parse_args(argv)
    ablate = {a.strip() for a in args.ablate.split(",") if a.strip()}
    unknown = ablate - {"confidence", "person-pairs", "walls"}
    if unknown:
        parser.error(f"--ablate: unknown stage(s) {sorted(unknown)}")
    work = Path(args.work or tempfile.mkdtemp(prefix="ovrecon-quality-"))
    work.mkdir(parents=True, exist_ok=True)
    datasets = []
    for seed in [int(s) for s in args.seeds.split(",") if s.strip()]:
        root = work / (f"synth-seed{seed}" + ("" if args.clutter == 1.0 else f"-clutter{args.clutter:g}"))
        if not (root / "v1.0-mini").is_dir():
            t0 = time.perf_counter()
            ovrecon("synth", str(root), "--scenes", "1", "--samples", "10", "--sweeps", "9", "--image-size", "800x450",
                    "--seed", str(seed), "--jpeg-quality", "85", "--clutter", f"{args.clutter:g}")
            print(f"generated seed {seed} in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        datasets.append((f"seed {seed}" + ("" if args.clutter == 1.0 else f" clutter {args.clutter:g}"), str(root)))
    if args.data_samples:
        datasets.append(("data_samples", str(ROOT / "data_samples")))
    rows = {}
    for name, root in datasets:
        run = work / ("run-" + name.replace(" ", "") + ("" if args.sweeps == 10 else f"-sweeps{args.sweeps}")
                      + "".join(f"-no-{a}" for a in sorted(ablate)))
        t0 = time.perf_counter()
        if ablate:
            label_ablated(root, run, args.sweeps, ablate)
        else:
            ovrecon("label", "--dataroot", root, "--out", str(run), "--force", "--sweeps", str(args.sweeps))
        seconds = time.perf_counter() - t0
        report = json.loads((run / "report.json").read_text())
        rows[name] = {"default": summary(report), "gt_labels": summary(relabel_with_gt(run, root)),
                      "seconds": round(seconds, 1)}
    classes = list(next(iter(rows.values()))["default"]["per_class"]) if rows else []
    print("| dataset | setup | " + " | ".join(classes) + " | base | novel | veh. recall | veh. precision | car ratio | ped. ratio |")
    print("|---" * (len(classes) + 8) + "|")
    means = {}
    for name, r in rows.items():
        for setup in ("default", "gt_labels"):
            s = r[setup]
            print(f"| {name} | {setup} | " + " | ".join(fmt(s["per_class"][c]) for c in classes)
                  + f" | {fmt(s['base'])} | {fmt(s['novel'])} | {fmt(s['vehicle_recall'])} | {fmt(s['vehicle_precision'])}"
                  f" | {fmt(s['ratio_car'], 1, 2)} | {fmt(s['ratio_pedestrian'], 1, 2)} |")
            for key in ("base", "novel", "vehicle_recall", "vehicle_precision", "ratio_car", "ratio_pedestrian"):
                if s[key] is not None:
                    means.setdefault((setup, key), []).append(s[key])
    for setup in ("default", "gt_labels"):
        m = {k: float(np.mean(v)) for (st, k), v in means.items() if st == setup}
        print(f"| **mean** | {setup} | " + " | ".join("" for _ in classes)
              + f" | {fmt(m.get('base'))} | {fmt(m.get('novel'))} | {fmt(m.get('vehicle_recall'))}"
              f" | {fmt(m.get('vehicle_precision'))} | {fmt(m.get('ratio_car'), 1, 2)} | {fmt(m.get('ratio_pedestrian'), 1, 2)} |")
    if args.real:
        run = work / "run-real"
        ovrecon("label", "--dataroot", args.real, "--out", str(run), "--force")
        report = json.loads((run / "report.json").read_text())
        rows["real"] = {"default": summary(report)}
        s = rows["real"]["default"]
        print(f"\nreal keyframe: vehicle recall {fmt(s['vehicle_recall'])} %, precision {fmt(s['vehicle_precision'])} % "
              f"(BEV IoU >= 0.3, within 50 m, >= 10 points)")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    print(f"\nworking folder: {work}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
