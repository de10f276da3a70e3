"""The paper's BAGD ablation on synthetic scenes, scaled to a shared 2-core CPU (docs/distill.md).

    python benchmarks/bench_distill.py [--train-seeds 101,...,106] [--eval-seeds 201,202] [--synth /work/synth]
                                       [--work DIR] [--iters 1500] [--image-size 64x128] [--bev-resolution 1.0]
                                       [--recon-iters 60] [--render-width 96] [--groups I,II,III,IV]

Per training seed (one `ovrecon synth` scene of 10 keyframes at 800x450: reused from
``--synth/seed<N>`` when it exists, else generated into WORK): `ovrecon label` (grabcut +
shape-prior, every 2nd keyframe: 5 samples), and two teachers from `ovrecon reconstruct`
(keyframe 0, ``--recon-iters`` steps at ``--render-width`` px): BAGS and vanilla 3DGS
(``--no-bev``). Then four students, all with the same seed, size and schedule:

- **I**: GT base classes only (``--base-only --no-bagd``);
- **II**: + PBL pseudo-labels for the novel classes (``--no-bagd``);
- **III**: + vanilla-3DGS teacher with BAGD;
- **IV**: + BAGS teacher with BAGD.

Each predicts every keyframe of the evaluation seeds (`ovrecon predict`) and is scored with
`ovrecon evaluate` (min_visibility 2, threshold 0.5, the paper's base/novel split); the table
gives base / novel / mean BEV IoU (%) over all evaluation samples (intersections and unions
summed over the scenes), the same on the first training seed (all 10 keyframes, 5 of them trained on:
a sanity check that the student fits its training data) and, threshold-free, the per-class average precision of the cell scores
(`scores` in the predicted npz) over the same evaluated cells. Every step skips what WORK already holds, so an interrupted run resumes.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
GROUPS = {
    "I": ("--base-only", "--no-bagd"),
    "II": ("--no-bagd",),
    "III": ("teacher:vanilla",),
    "IV": ("teacher:bags",),
}


def ovrecon(*args: str) -> str:
    out = subprocess.run([sys.executable, "-m", "ovrecon.cli.main", "-q", *map(str, args)], check=True, cwd=ROOT,
                         stdout=subprocess.PIPE, text=True)
    return out.stdout


def dataset(seed: int, synth: Path, work: Path) -> Path:
    """Return the dataroot of a seed: ``synth/seed<N>`` when present, else one generated into WORK."""
    path = synth / f"seed{seed}"
    if (path / "v1.0-mini").is_dir():
        return path
    path = work / "synth" / f"seed{seed}"
    if not (path / "v1.0-mini").is_dir():
        ovrecon("synth", path, "--scenes", 1, "--samples", 10, "--sweeps", 9, "--image-size", "800x450", "--seed", seed)
    return path


def scene_name(root: Path) -> str:
    from ovrecon.dataset import open_dataset

    return open_dataset(root).default_scene()


def average_precision(pos, neg) -> float | None:
    """Return the AP of score histograms (256 levels) of positive and negative cells: sum (R_i - R_i-1) P_i."""
    import numpy as np

    pos, neg = np.asarray(pos, float), np.asarray(neg, float)
    if pos.sum() == 0:
        return None
    tp = np.cumsum(pos[::-1])  # cells with score >= level, highest level first
    fp = np.cumsum(neg[::-1])
    recall = tp / pos.sum()
    precision = np.where(tp + fp > 0, tp / np.maximum(tp + fp, 1), 1.0)
    return float(np.sum(np.diff(np.concatenate([[0.0], recall])) * precision))


def merged_iou(reports: list[dict], split: dict) -> dict:
    """Return per-class IoU (threshold 0.5) and AP over several scenes (counts summed) and the base/novel/all means."""
    inter, union, pos, neg = {}, {}, {}, {}
    for r in reports:
        for c, v in r["counts"].items():
            inter[c] = inter.get(c, 0) + v[0]
            union[c] = union.get(c, 0) + v[1]
            if "pos" in r and c in r["pos"]:
                pos[c] = [a + b for a, b in zip(pos.get(c, [0] * 256), r["pos"][c])]
                neg[c] = [a + b for a, b in zip(neg.get(c, [0] * 256), r["neg"][c])]
    per = {c: (inter[c] / union[c] if union[c] else None) for c in inter}
    ap = {c: average_precision(pos[c], neg[c]) for c in pos}

    def mean(values, names):
        got = [values[c] for c in names if values.get(c) is not None]
        return sum(got) / len(got) if got else None

    names = split["base"] + split["novel"]
    return {"per_class": per, "base": mean(per, split["base"]), "novel": mean(per, split["novel"]), "all": mean(per, names),
            "ap_per_class": ap, "ap_base": mean(ap, split["base"]), "ap_novel": mean(ap, split["novel"]),
            "ap_all": mean(ap, names)}


def scene_counts(run: Path, root: Path) -> dict:
    """Return {"counts": {class: [intersection, union]}, "pos"/"neg": {class: score histogram [256]}} of a
    predicted run against GT (the evaluate rules per cell; histograms over the evaluated cells)."""
    import numpy as np

    from ovrecon.bev.export import read_bev_npz
    from ovrecon.bev.rasterize import rasterize_boxes
    from ovrecon.dataset import open_dataset
    from ovrecon.evaluate import DEFAULT_SPLIT, evaluation_mask, gt_visibility
    from ovrecon.run import RunDirectory

    rd = RunDirectory(run)
    scene = open_dataset(root).scene(rd.read_manifest()["scene"])
    classes = DEFAULT_SPLIT["base"] + DEFAULT_SPLIT["novel"]
    counts = {c: [0, 0] for c in classes}
    pos = {c: np.zeros(256, np.int64) for c in classes}
    neg = {c: np.zeros(256, np.int64) for c in classes}
    for s in scene.samples:
        pred = read_bev_npz(rd.bev_path(s.token))
        with np.load(rd.bev_path(s.token)) as data:
            scores = data["scores"] if "scores" in data.files else None
        gt = rasterize_boxes([a.box for a in s.annotations], [a.detection_class or "" for a in s.annotations], classes,
                             pred.grid, gt_visibility(s))
        valid = evaluation_mask(gt.visibility, 2)
        for c in classes:
            p, g = pred.channel(c) > 0, gt.channel(c) > 0
            counts[c][0] += int(np.sum(p & g & valid))
            counts[c][1] += int(np.sum((p | g) & valid))
            if scores is not None:
                sc = scores[pred.classes.index(c)]
                pos[c] += np.bincount(sc[g & valid], minlength=256)
                neg[c] += np.bincount(sc[~g & valid], minlength=256)
    return {"counts": counts, "pos": {c: v.tolist() for c, v in pos.items()}, "neg": {c: v.tolist() for c, v in neg.items()}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train-seeds", default="101,102,103,104,105,106")
    ap.add_argument("--eval-seeds", default="201,202")
    ap.add_argument("--synth", type=Path, default=Path("/work/synth"))
    ap.add_argument("--work", type=Path, default=Path("/tmp/ovrecon-bench-distill"))
    ap.add_argument("--iters", type=int, default=1500)
    ap.add_argument("--image-size", default="64x128")
    ap.add_argument("--bev-resolution", default="1.0")
    ap.add_argument("--recon-iters", type=int, default=60)
    ap.add_argument("--render-width", type=int, default=96)
    ap.add_argument("--groups", default="I,II,III,IV")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--name", default="", help="Suffix of WORK/models, WORK/pred and WORK/results.json (several "
                                              "settings beside one set of teachers).")
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    train = [int(s) for s in args.train_seeds.split(",")]
    evals = [int(s) for s in args.eval_seeds.split(",")]
    groups = [g.strip() for g in args.groups.split(",")]
    timings = {}

    runs = []
    for seed in train:
        root = dataset(seed, args.synth, work)
        run = work / "runs" / f"s{seed}"
        t0 = time.perf_counter()
        if not (run / "bev").is_dir() or len(list((run / "bev").glob("*.npz"))) < 5:
            ovrecon("label", scene_name(root), "--dataroot", root, "--out", run, "--every", 2)
        teachers = [k for k, g in (("vanilla", "III"), ("bags", "IV")) if g in groups]
        for kind, extra in (("bags", ()), ("vanilla", ("--no-bev",))):
            if kind not in teachers:
                continue
            out = run / f"recon_{kind}"
            if not (out / "metrics.json").is_file():
                ovrecon("reconstruct", scene_name(root), "--dataroot", root, "--labels", run, "--iters", args.recon_iters,
                        "--render-width", args.render_width, "--sh-degree", 0, "--out", out, *extra)
        timings[f"teacher data s{seed}"] = time.perf_counter() - t0
        runs.append(run)

    split = {"base": ["car", "trailer", "construction_vehicle", "pedestrian", "bicycle"],
             "novel": ["truck", "bus", "motorcycle"]}
    results = {}
    for group in groups:
        model = work / f"models{args.name}" / group
        flags = []
        for f in GROUPS[group]:
            if f.startswith("teacher:"):
                flags += ["--teacher", ",".join(str(r / f"recon_{f.split(':')[1]}") for r in runs)]
            else:
                flags.append(f)
        t0 = time.perf_counter()
        ovrecon("distill", "--train", ",".join(map(str, runs)), *flags, "--iters", args.iters, "--image-size",
                args.image_size, "--bev-resolution", args.bev_resolution, "--seed", args.seed, "--out", model)
        timings[f"distill {group}"] = time.perf_counter() - t0
        reports = []
        for seed in evals:
            root = dataset(seed, args.synth, work)
            pred = work / f"pred{args.name}" / group / f"s{seed}"
            ovrecon("predict", model, scene_name(root), "--dataroot", root, "--out", pred)
            report = json.loads(ovrecon("evaluate", pred, "--gt", root, "--json"))
            reports.append({"seed": seed, "iou": report["iou"], **scene_counts(pred, root)})
        sanity = work / f"pred{args.name}" / group / f"train-s{train[0]}"
        root = dataset(train[0], args.synth, work)
        ovrecon("predict", model, scene_name(root), "--dataroot", root, "--out", sanity)
        metrics = json.loads((model / "metrics.json").read_text())
        results[group] = {"iou": merged_iou(reports, split), "per_scene": reports,
                          "train_iou": merged_iou([scene_counts(sanity, root)], split),
                          "seconds_per_iter": metrics["seconds_per_iter_median"]}
        print(f"group {group}: {json.dumps({k: v for k, v in results[group]['iou'].items() if 'per_class' not in k})}",
              flush=True)

    summary = {"settings": vars(args) | {"synth": str(args.synth), "work": str(args.work)}, "results": results,
               "timings_s": timings, "omp_num_threads": os.environ.get("OMP_NUM_THREADS")}
    (work / f"results{args.name}.json").write_text(json.dumps(summary, indent=2, default=str))
    pct = lambda v: "-" if v is None else f"{100 * v:.2f}"  # noqa: E731
    print("\n| group | IoU base | IoU novel | IoU mean | AP base | AP novel | AP mean |\n|---|---|---|---|---|---|---|")
    for g, r in results.items():
        i = r["iou"]
        print(f"| {g} | {pct(i['base'])} | {pct(i['novel'])} | {pct(i['all'])} | {pct(i['ap_base'])} | "
              f"{pct(i['ap_novel'])} | {pct(i['ap_all'])} |")
    print(f"\ntraining seed {train[0]} (sanity, IoU base / novel / mean):")
    for g, r in results.items():
        i = r["train_iou"]
        print(f"| {g} | {pct(i['base'])} | {pct(i['novel'])} | {pct(i['all'])} |")
    print("\nper class (IoU / AP):")
    for g, r in results.items():
        print(g, ", ".join(f"{c} {pct(v)}/{pct(r['iou']['ap_per_class'].get(c))}" for c, v in r["iou"]["per_class"].items()))
    print(f"\nper class: see {work / f'results{args.name}.json'}")


if __name__ == "__main__":
    main()
