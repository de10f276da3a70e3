"""Refit the proposal confidence (ovrecon/data/proposal_confidence.yaml and its training rows).

    python scripts/fit_proposal_confidence.py --synthetic DIR [DIR ...] [--fixtures ../shared/fixtures]

Rows come from clustered proposals with raw scores (``ClusterConfig(confidence="raw")``) matched
against GT (`ovrecon.proposals.confidence.match_targets`):

- each synthetic dataset (``ovrecon synth``; pass seeds that are not used for reporting) at 10
  sweeps and at 1 sweep, every keyframe;
- each real LiDAR keyframe of the fixtures (scene-0061 kf0, scene-0103 fdc39b23), single sweep.

The default threshold is chosen on the real frames, leave-one-frame-out: each candidate threshold
is scored by the mean F1 (objects of the ten classes, matched as above) of each real frame under
the model fitted without it, and the best candidate is kept. The model shipped is then fitted on
all rows. Prints the rows per source, the coefficients and the threshold's table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

REAL = (("real:kf0", "nuscenes-scene-0061-kf0/n015-2018-07-24-11-22-45+0800.pkl", "ca9a282c9e77460f8360f564131a8af5"),
        ("real:fdc39b23", "nuscenes-scene-0103/nuscenes_infos_val.pkl", "fdc39b23ab4242eda6ec5e1e6574fe33"))
THRESHOLDS = tuple(np.round(np.arange(0.2, 0.91, 0.05), 2))


def rows_of(samples, nsweeps: int):
    from ovrecon.proposals.complete import propose_scene_boxes
    from ovrecon.proposals.confidence import training_rows
    from ovrecon.proposals.config import ClusterConfig

    result = propose_scene_boxes(list(samples), ClusterConfig(nsweeps=nsweeps, confidence="raw"))
    return training_rows(samples, result.proposals)


def real_sample(fixtures: Path, infos: str, token: str):
    from ovrecon.dataset import open_dataset

    dataset = open_dataset(fixtures / infos)
    for summary in dataset.scenes():
        for sample in dataset.scene(summary.name).samples:
            if sample.token == token:
                return sample
    raise LookupError(token)


def f1(model, X, y, threshold: float) -> float:
    keep = model.predict(X) >= threshold
    tp = int((keep & (y == 1)).sum())
    return 2 * tp / max(int(keep.sum()) + int((y == 1).sum()), 1)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--synthetic", type=Path, nargs="+", default=[])
    parser.add_argument("--from-rows", action="store_true", help="refit from the stored rows (no proposals rerun)")
    parser.add_argument("--real-share", type=float, default=0.5)
    parser.add_argument("--fixtures", type=Path, default=ROOT.parent / "shared" / "fixtures")
    args = parser.parse_args(argv)
    import logging

    import yaml

    from ovrecon.dataset import open_dataset
    from ovrecon.proposals.confidence import CONFIDENCE_FILE, ROWS_FILE, fit_from_rows, load_rows

    logging.basicConfig(level=logging.ERROR)
    rows = load_rows() if args.from_rows else {}
    for root in [] if args.from_rows else args.synthetic:
        dataset = open_dataset(root)
        for name in dataset.scene_names():
            samples = dataset.scene(name).samples
            for nsweeps in (10, 1):
                rows[f"synth:{root.name}:{nsweeps}"] = rows_of(samples, nsweeps)
    for name, infos, token in [] if args.from_rows else REAL:
        rows[name] = rows_of([real_sample(args.fixtures, infos, token)], 1)
    for name, (X, y) in rows.items():
        print(f"{name:28s} {len(y):5d} rows, {int(y.sum()):4d} objects")
    names = list(rows)
    real = [n for n in names if n.startswith("real:")]
    table = {}
    for threshold in THRESHOLDS:
        scores = []
        for held_out in real:
            model = fit_from_rows(rows, [n for n in names if n != held_out], args.real_share, threshold)
            scores.append(f1(model, *rows[held_out], threshold))
        table[float(threshold)] = float(np.mean(scores))
        print(f"threshold {threshold:.2f}: leave-one-frame-out F1 " + " ".join(f"{s:.3f}" for s in scores))
    best = max(table, key=lambda t: (round(table[t], 3), -abs(t - 0.5)))
    model = fit_from_rows(rows, names, args.real_share, best)
    model = type(model)(**{**model.__dict__, "notes": {**model.notes, "threshold_lofo_f1": table}})
    CONFIDENCE_FILE.write_text(yaml.safe_dump(model.to_dict(), sort_keys=False), encoding="utf-8")
    arrays = {"names": np.array(names)}
    for k, n in enumerate(names):
        arrays[f"X_{k}"], arrays[f"y_{k}"] = rows[n]
    np.savez_compressed(ROWS_FILE, **arrays)
    print(f"threshold {best:.2f}; coefficients:")
    for name, c in zip(model.features, model.coef):
        print(f"  {name:24s} {c:+.3f}")
    print(f"wrote {CONFIDENCE_FILE} and {ROWS_FILE}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
