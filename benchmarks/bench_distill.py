"""The paper's BAGD ablation at dataset scale on synthetic scenes, sized for a 2-core CPU (docs/distill.md).

    python benchmarks/bench_distill.py [--work DIR] [--train-seeds 4001,4002] [--train-scenes 8]
                                       [--eval-seeds 4101,4102] [--eval-scenes 2] [--seeds 0,1,2]
                                       [--groups I,II,III,IV] [--iters 5000] [--recon-iters 60]
                                       [--render-width 96] [--jobs 2] [--prepare-only] [--name SUFFIX]
                                       [-- extra distill flags]

Stages, each timed and each skipping what WORK already holds (an interrupted run resumes):

1. **data**: ``ovrecon synth`` datasets of ``--train-scenes`` scenes per training seed and
   ``--eval-scenes`` per evaluation seed (10 keyframes each at 800 x 450; fresh seeds, never
   tuned on). Defaults: 16 training scenes (160 keyframes) and 4 unseen evaluation scenes.
2. **labels**: ``ovrecon label --scenes all`` per training dataset (grabcut + shape-prior): the
   PBL pseudo-labels of the novel classes.
3. **teachers**: ``ovrecon reconstruct --scenes all`` per training dataset, BAGS and vanilla 3DGS
   (``--no-bev``), only for the groups that need them.
4. **students**, all with the distill defaults and the same schedule, ``--seeds`` training seeds each:
   **I** GT base only (``--base-only --no-bagd``); **II** + PBL novel (``--no-bagd``);
   **III** + vanilla-3DGS teacher (BAGD); **IV** + BAGS teacher (BAGD). ``--jobs`` students train
   at once (one torch thread each).
5. **evaluation**: ``ovrecon predict`` + ``ovrecon evaluate`` on every keyframe of the evaluation
   scenes; per-class IoU with intersections and unions summed over all evaluation keyframes, the
   paper's base / novel split, vehicle IoU (`ovrecon evaluate`'s union of vehicle classes).

The table gives each group's mean +- std over the training seeds (IoU at the thresholds that
``predict`` applies: those calibrated on the ``--val`` scenes passed after ``--``, else 0.5; and
the threshold-free AP of the stored cell scores over the evaluated cells), and whether II > I on
novel, III > II and IV > III hold (on the mean over all classes). ``--report-only`` re-scores the
predictions WORK holds.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
GROUPS = {
    "I": ("--base-only", "--no-bagd"),
    "II": ("--no-bagd",),
    "III": ("teacher:vanilla",),
    "IV": ("teacher:bags",),
}
SPLIT = {"base": ["car", "trailer", "construction_vehicle", "pedestrian", "bicycle"], "novel": ["truck", "bus", "motorcycle"]}


def ovrecon(*args: str, threads: int | None = None) -> str:
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    if threads:
        env["OMP_NUM_THREADS"] = str(threads)
    out = subprocess.run([sys.executable, "-m", "ovrecon.cli.main", "-q", *map(str, args)], check=True, cwd=ROOT,
                         stdout=subprocess.PIPE, text=True, env=env)
    return out.stdout


def synth(path: Path, scenes: int, seed: int, clutter: float = 0.0) -> Path:
    if not (path / "v1.0-mini").is_dir():
        ovrecon("synth", path, "--scenes", scenes, "--samples", 10, "--image-size", "800x450", "--seed", seed,
                "--clutter", f"{clutter:g}")
    return path


def scene_names(root: Path) -> list[str]:
    from ovrecon.dataset import open_dataset

    return list(open_dataset(root).scene_names())


def finished(root: Path, names: list[str], marker: str) -> bool:
    return all((root / n / marker).is_file() for n in names)


def average_precision(pos, neg) -> float | None:
    """Return the AP of score histograms (256 levels) of positive and negative cells: sum (R_i - R_i-1) P_i."""
    import numpy as np

    pos, neg = np.asarray(pos, float), np.asarray(neg, float)
    if pos.sum() == 0:
        return None
    tp, fp = np.cumsum(pos[::-1]), np.cumsum(neg[::-1])  # cells with score >= level, highest level first
    precision = np.where(tp + fp > 0, tp / np.maximum(tp + fp, 1), 1.0)
    return float(np.sum(np.diff(np.concatenate([[0.0], tp / pos.sum()])) * precision))


def merged(reports: list[dict]) -> dict:
    """Return per-class IoU (threshold 0.5) and threshold-free AP with counts summed over reports, and the split means."""
    inter, union, pos, neg = {}, {}, {}, {}
    for r in reports:
        for c, (i, u) in r["counts"].items():
            inter[c] = inter.get(c, 0) + i
            union[c] = union.get(c, 0) + u
            pos[c] = [a + b for a, b in zip(pos.get(c, [0] * 256), r["pos"][c])]
            neg[c] = [a + b for a, b in zip(neg.get(c, [0] * 256), r["neg"][c])]
    per = {c: (inter[c] / union[c] if union[c] else None) for c in inter}
    ap = {c: average_precision(pos[c], neg[c]) for c in pos}

    def mean(values, names):
        got = [values[c] for c in names if values.get(c) is not None]
        return sum(got) / len(got) if got else None

    vi = sum(r["vehicle"][0] for r in reports)
    vu = sum(r["vehicle"][1] for r in reports)
    names = SPLIT["base"] + SPLIT["novel"]
    return {"per_class": per, "base": mean(per, SPLIT["base"]), "novel": mean(per, SPLIT["novel"]),
            "all": mean(per, names), "vehicle": vi / vu if vu else None, "ap_per_class": ap,
            "ap_base": mean(ap, SPLIT["base"]), "ap_novel": mean(ap, SPLIT["novel"]), "ap_all": mean(ap, names)}


def scene_counts(run: Path, root: Path) -> dict:
    """Return {"counts": {class: [intersection, union]}, "vehicle": [i, u], "pos"/"neg": {class: score histogram
    [256]}} of a predicted run (evaluate's rules; histograms of the stored scores over the evaluated cells)."""
    import numpy as np

    from ovrecon.bev.export import read_bev_npz
    from ovrecon.bev.rasterize import rasterize_boxes
    from ovrecon.dataset import open_dataset
    from ovrecon.evaluate import DETECTION_CLASSES, VEHICLE_CLASSES, evaluation_mask, gt_visibility
    from ovrecon.run import RunDirectory

    rd = RunDirectory(run)
    scene = open_dataset(root).scene(rd.read_manifest()["scene"])
    classes = SPLIT["base"] + SPLIT["novel"]
    eval_classes = tuple(dict.fromkeys(classes + list(DETECTION_CLASSES)))
    counts, vehicle = {c: [0, 0] for c in classes}, [0, 0]
    pos = {c: np.zeros(256, np.int64) for c in classes}
    neg = {c: np.zeros(256, np.int64) for c in classes}
    for s in scene.samples:
        pred = read_bev_npz(rd.bev_path(s.token))
        with np.load(rd.bev_path(s.token)) as data:
            scores = data["scores"]
        gt = rasterize_boxes([a.box for a in s.annotations], [a.detection_class or "" for a in s.annotations],
                             eval_classes, pred.grid, gt_visibility(s))
        valid = evaluation_mask(gt.visibility, 2)
        for c in classes:
            p, g = pred.channel(c) > 0, gt.channel(c) > 0
            counts[c][0] += int(np.sum(p & g & valid))
            counts[c][1] += int(np.sum((p | g) & valid))
            sc = scores[pred.classes.index(c)]
            pos[c] += np.bincount(sc[g & valid], minlength=256)
            neg[c] += np.bincount(sc[~g & valid], minlength=256)
        pv, gv = pred.union(VEHICLE_CLASSES) > 0, gt.union(VEHICLE_CLASSES) > 0
        vehicle[0] += int(np.sum(pv & gv & valid))
        vehicle[1] += int(np.sum((pv | gv) & valid))
    return {"counts": counts, "vehicle": vehicle, "pos": {c: v.tolist() for c, v in pos.items()},
            "neg": {c: v.tolist() for c, v in neg.items()}}


def mean_std(values):
    got = [v for v in values if v is not None]
    if not got:
        return None, None
    return statistics.fmean(got), (statistics.stdev(got) if len(got) > 1 else 0.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/ovrecon-bench-distill-scale"))
    ap.add_argument("--train-seeds", default="4001,4002")
    ap.add_argument("--train-scenes", type=int, default=8, help="Scenes per training seed.")
    ap.add_argument("--eval-seeds", default="4101,4102")
    ap.add_argument("--eval-scenes", type=int, default=2, help="Scenes per evaluation seed.")
    ap.add_argument("--data", type=Path, default=None, help="Folder holding train<seed>/ and eval<seed>/ datasets "
                                                            "(default: WORK/data).")
    ap.add_argument("--clutter", type=float, default=0.0,
                    help="ovrecon synth --clutter of the generated datasets: 0 (the default here) is the street of "
                         "docs/distill.md's tables, generated before the furniture; 1 adds it (ovrecon synth's default). "
                         "A folder already generated is reused as it is.")
    ap.add_argument("--seeds", default="0,1,2", help="Student training seeds.")
    ap.add_argument("--groups", default="I,II,III,IV")
    ap.add_argument("--iters", type=int, default=5000, help="Steps per student (the distill default).")
    ap.add_argument("--recon-iters", type=int, default=60)
    ap.add_argument("--render-width", type=int, default=96)
    ap.add_argument("--jobs", type=int, default=2, help="Students trained at once (one thread each).")
    ap.add_argument("--prepare-only", action="store_true", help="Stop after data, labels and teachers.")
    ap.add_argument("--report-only", action="store_true", help="Score the predictions already in WORK (no training).")
    ap.add_argument("--name", default="", help="Suffix of WORK/models, WORK/pred and WORK/results.json.")
    args, extra = ap.parse_known_args()
    extra = [e for e in extra if e != "--"]
    work, data = args.work, args.data or args.work / "data"
    work.mkdir(parents=True, exist_ok=True)
    groups = [g.strip() for g in args.groups.split(",")]
    seeds = [int(s) for s in args.seeds.split(",")]
    timings: dict[str, float] = {}

    def timed(key, fn, *a):
        t0 = time.perf_counter()
        out = fn(*a)
        timings[key] = timings.get(key, 0.0) + time.perf_counter() - t0
        return out

    train_roots = [timed("data", synth, data / f"train{s}", args.train_scenes, int(s), args.clutter)
                   for s in args.train_seeds.split(",")]
    eval_roots = [timed("data", synth, data / f"eval{s}", args.eval_scenes, int(s), args.clutter)
                  for s in args.eval_seeds.split(",")]
    label_roots, teachers = [], {"bags": [], "vanilla": []}
    for root in train_roots:
        names = scene_names(root)
        labels = work / "labels" / root.name
        if not finished(labels, names, "manifest.json") or not (labels / "dataset.json").is_file():
            timed("labels", ovrecon, "label", "--dataroot", root, "--scenes", "all", "--out", labels, "--jobs", 2)
        label_roots.append(labels)
        need = {"vanilla": "III" in groups, "bags": "IV" in groups}
        for kind, extra_flag in (("bags", ()), ("vanilla", ("--no-bev",))):
            if not need[kind]:
                continue
            out = work / f"recon_{kind}" / root.name
            if not finished(out, names, "gaussians.ply"):
                timed(f"teachers {kind}", ovrecon, "reconstruct", "--dataroot", root, "--scenes", "all", "--labels",
                      labels, "--iters", args.recon_iters, "--render-width", args.render_width, "--sh-degree", 0,
                      "--jobs", 2, "--out", out, *extra_flag)
            teachers[kind] += [out / n for n in names]
    print(f"data: {sum(len(scene_names(r)) for r in train_roots)} training scenes, "
          f"{sum(len(scene_names(r)) for r in eval_roots)} evaluation scenes; {json.dumps(timings)}", flush=True)
    if args.prepare_only:
        return
    if args.report_only:
        timings = json.loads((work / f"results{args.name}.json").read_text()).get("timings_s", timings) \
            if (work / f"results{args.name}.json").is_file() else timings

    def train_and_score(group: str, seed: int) -> dict:
        model = work / f"models{args.name}" / f"{group}-s{seed}"
        if args.report_only:
            return score(group, seed, model, None)
        flags = []
        for f in GROUPS[group]:
            if f.startswith("teacher:"):
                flags += ["--teacher", ",".join(map(str, teachers[f.split(":")[1]]))]
            else:
                flags.append(f)
        t0 = time.perf_counter()
        ovrecon("distill", "--train", ",".join(map(str, label_roots)), *flags, "--iters", args.iters, "--seed", seed,
                *extra, "--out", model, threads=1)
        return score(group, seed, model, time.perf_counter() - t0)

    def score(group: str, seed: int, model: Path, t_train: float | None) -> dict:
        t0 = time.perf_counter()
        reports = []
        for root in eval_roots:
            for name in scene_names(root):
                pred = work / f"pred{args.name}" / f"{group}-s{seed}" / root.name / name
                if not args.report_only:
                    ovrecon("predict", model, name, "--dataroot", root, "--out", pred, threads=1)
                reports.append(scene_counts(pred, root))
        metrics = json.loads((model / "metrics.json").read_text())
        # the training's wall time over every distill call, from its metrics: a student trained (or resumed)
        # by earlier calls, or report-only
        recorded = metrics.get("wall_seconds") or metrics.get("wall_seconds_this_call")
        t_train = recorded if t_train is None else max(t_train, recorded or 0.0)
        result = {"group": group, "seed": seed, "iou": merged(reports), "train_s": t_train,
                  "eval_s": time.perf_counter() - t0, "s_per_iter": metrics["seconds_per_iter_median"]}
        print(f"{group} seed {seed}: vehicle {result['iou']['vehicle']}, base {result['iou']['base']}, "
              f"novel {result['iou']['novel']} ({t_train:.0f} s training)", flush=True)
        return result

    jobs = [(g, s) for g in groups for s in seeds]
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        runs = list(pool.map(lambda gs: train_and_score(*gs), jobs))
    table = {}
    for g in groups:
        rows = [r for r in runs if r["group"] == g]
        table[g] = {k: mean_std([r["iou"][k] for r in rows])
                    for k in ("vehicle", "base", "novel", "all", "ap_base", "ap_novel", "ap_all")}
        table[g]["per_class"] = {c: mean_std([r["iou"]["per_class"][c] for r in rows]) for c in SPLIT["base"] + SPLIT["novel"]}
        table[g]["train_s"] = mean_std([r["train_s"] for r in rows])
    summary = {"settings": vars(args) | {"work": str(work), "data": str(data), "extra": extra}, "runs": runs,
               "table": table, "timings_s": timings}
    (work / f"results{args.name}.json").write_text(json.dumps(summary, indent=2, default=str))
    pct = lambda ms: "-" if ms[0] is None else f"{100 * ms[0]:.1f} +- {100 * ms[1]:.1f}"  # noqa: E731
    print("\n| group | vehicle IoU | base mIoU | novel mIoU | mIoU | AP base | AP novel | AP mean | training s / run |\n"
          "|---|---|---|---|---|---|---|---|---|")
    for g in groups:
        t = table[g]
        print(f"| {g} | {pct(t['vehicle'])} | {pct(t['base'])} | {pct(t['novel'])} | {pct(t['all'])} | "
              f"{pct(t['ap_base'])} | {pct(t['ap_novel'])} | {pct(t['ap_all'])} | {t['train_s'][0]:.0f} |")
    print("\nper class (IoU %, mean +- std):")
    for g in groups:
        print(g, ", ".join(f"{c} {pct(v)}" for c, v in table[g]["per_class"].items()))

    def holds(a, b, key):
        if a in table and b in table and table[a][key][0] is not None and table[b][key][0] is not None:
            return f"{a} > {b} on {key}: {'yes' if table[a][key][0] > table[b][key][0] else 'no'} " \
                   f"({100 * table[a][key][0]:.1f} vs {100 * table[b][key][0]:.1f})"
        return f"{a} > {b}: not run"

    print("\n" + "\n".join([holds("II", "I", "novel"), holds("III", "II", "all"), holds("IV", "III", "all"),
                             holds("II", "I", "ap_novel"), holds("III", "II", "ap_all"), holds("IV", "III", "ap_all")]))
    print(f"\nstage wall times (s): {json.dumps({k: round(v) for k, v in timings.items()})}")


if __name__ == "__main__":
    main()
