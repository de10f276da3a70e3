"""Lang-BAGS hit rate with and without the disentanglement term, per vehicle subclass, on held-out descriptions.

Run: ``OMP_NUM_THREADS=1 python benchmarks/bench_lang.py [--seeds 3] [--json out.json]``.

Weight-free measurement (no CLIP weights here): each instance is a generated description of a
vehicle subclass (`ovrecon.lang.descriptions`: sizes, colours, kinds, contexts), embedded
with the real all-MiniLM-L6-v2 (`load_text_encoder(None)`); W is the ViLD prompt-ensemble
embedding of the seven subclasses with the same encoder. The autoencoder is trained on the
"train" split (a held-out share of it for model selection) and measured on the "heldout"
split, whose templates and context phrases never occur in training. Hit rate = share of
held-out descriptions whose decoded reconstruction picks the same class as the original
embedding (per class: grouped by the original's class). ``--configs`` lists the
disentanglement weight:tau pairs to compare (weight 0 = LangSplat's autoencoder; the default
tau is `AutoencoderConfig`'s 4, s its 100). The hot paths (the KL term
and LERF relevancy over a 200 x 200 BEV) are also timed against per-row reference loops in the
same run. Prints a Markdown table and medians.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OVRECON_NO_PROGRESS", "1")

import numpy as np  # noqa: E402
from timing import median_ms  # noqa: E402



def kl_reference(x, r, W, tau, scale):
    """The disentanglement term one row at a time, with math.exp: tau^2 mean_n sum_c p log(p / q)."""
    import math

    total = 0.0
    for xn, rn in zip(x.tolist(), r.tolist()):
        a = [scale * sum(u * v for u, v in zip(xn, w)) / tau for w in W.tolist()]
        b = [scale * sum(u * v for u, v in zip(rn, w)) / tau for w in W.tolist()]
        za, zb = max(a), max(b)
        sa = sum(math.exp(v - za) for v in a)
        sb = sum(math.exp(v - zb) for v in b)
        for va, vb in zip(a, b):
            p = math.exp(va - za) / sa
            q = math.exp(vb - zb) / sb
            total += p * (math.log(p) - math.log(q)) if p > 0 else 0.0
    return tau ** 2 * total / len(x)


def relevancy_reference(e, q, negs, t=10.0):
    """LERF relevancy one embedding at a time: min over negatives of the two-way softmax."""
    out = np.empty(len(e))
    for i, row in enumerate(e):
        sq = float(row @ q)
        out[i] = min(np.exp(t * sq) / (np.exp(t * sq) + np.exp(t * float(row @ n))) for n in negs)
    return out


def timings(repeats: int = 5) -> dict:
    import torch

    from ovrecon.lang.autoencoder import disentanglement_loss
    from ovrecon.lang.query import relevancy

    rng = np.random.default_rng(0)
    unit = lambda a: a / np.linalg.norm(a, axis=-1, keepdims=True)  # noqa: E731
    x, r, W = unit(rng.normal(size=(256, 384))), unit(rng.normal(size=(256, 384))), unit(rng.normal(size=(7, 384)))
    xt, rt, Wt = (torch.as_tensor(a) for a in (x, r, W))
    fast_kl = median_ms(lambda: disentanglement_loss(xt, rt, Wt, 4.0, 100.0), repeats * 4)
    ref_kl = median_ms(lambda: kl_reference(x, r, W, 4.0, 100.0), 1)
    e, q, negs = unit(rng.normal(size=(200 * 200, 16))), unit(rng.normal(size=16)), unit(rng.normal(size=(4, 16)))
    fast_rel = median_ms(lambda: relevancy(e, q, negs), repeats)
    ref_rel = median_ms(lambda: relevancy_reference(e, q, negs), 1)
    return {"kl_ms": fast_kl, "kl_reference_ms": ref_kl, "relevancy_ms": fast_rel, "relevancy_reference_ms": ref_rel}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-class", type=int, default=300, help="training descriptions per class")
    parser.add_argument("--heldout-per-class", type=int, default=100, help="held-out descriptions per class")
    parser.add_argument("--epochs", type=int, default=300)
    parser.add_argument("--seeds", type=int, default=1, help="autoencoder seeds per weight (results averaged)")
    parser.add_argument("--configs", default="0:4,1:4", help="comma-separated disentanglement weight:tau pairs")
    parser.add_argument("--latent-dim", type=int, default=3)
    parser.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = parser.parse_args(argv)

    from ovrecon.lang.autoencoder import AutoencoderConfig, train_autoencoder
    from ovrecon.lang.descriptions import VEHICLE_CLASSES, vehicle_descriptions
    from ovrecon.lang.hitrate import hit_rate, zero_shot_classes
    from ovrecon.lang.text import class_embeddings, load_text_encoder
    from ovrecon.vocab import Vocabulary

    t0 = time.perf_counter()
    encoder = load_text_encoder(None)
    W = class_embeddings(encoder, Vocabulary.load(), VEHICLE_CLASSES)
    train = vehicle_descriptions("train", args.per_class, seed=0)
    held = vehicle_descriptions("heldout", args.heldout_per_class, seed=0)
    x_train, x_held = encoder.encode(train.texts), encoder.encode(held.texts)
    encode_s = time.perf_counter() - t0
    teacher_acc = float(np.mean(zero_shot_classes(x_held, W) == np.asarray(held.labels)))
    # How entangled each held-out row is: the teacher's cosine margin between its top two classes.
    top2 = np.sort(x_held.astype(np.float64) @ W.T.astype(np.float64), axis=1)[:, -2:]
    margin = top2[:, 1] - top2[:, 0]
    edges = np.quantile(margin, [0.25, 0.5, 0.75])
    bins = np.searchsorted(edges, margin)
    results = {}
    for spec in args.configs.split(","):
        weight, tau = (float(v) for v in spec.split(":"))
        runs = []
        for seed in range(args.seeds):
            config = AutoencoderConfig(disentangle_weight=weight, tau=tau, epochs=args.epochs, seed=seed,
                                       latent_dim=args.latent_dim)
            t = time.perf_counter()
            trained = train_autoencoder(x_train, W, config)
            model = trained.model
            h = hit_rate(x_held, model.decode_numpy(model.encode_numpy(x_held)), W, VEHICLE_CLASSES)
            h_train = hit_rate(x_train, model.decode_numpy(model.encode_numpy(x_train)), W, VEHICLE_CLASSES)
            hits = h.teacher == h.student
            by_margin = [float(hits[bins == b].mean()) for b in range(4)]
            runs.append({"heldout": h.to_dict(), "train_overall": h_train.overall, "best_epoch": trained.best_epoch,
                         "by_margin_quartile": by_margin, "train_s": round(time.perf_counter() - t, 1)})
        per_class = {c: float(np.mean([r["heldout"]["per_class"][c] for r in runs])) for c in VEHICLE_CLASSES}
        results[spec] = {"overall": float(np.mean([r["heldout"]["overall"] for r in runs])),
                           "overall_runs": [r["heldout"]["overall"] for r in runs],
                           "train_overall": float(np.mean([r["train_overall"] for r in runs])),
                           "per_class": per_class, "counts": runs[0]["heldout"]["counts"],
                           "by_margin_quartile": np.mean([r["by_margin_quartile"] for r in runs], axis=0).tolist(),
                           "runs": runs}
    times = timings()

    weights = list(results)
    head = " | ".join(f"weight {w.split(':')[0]}, tau {w.split(':')[1]}" for w in weights)
    print(f"MiniLM descriptions: {len(train.texts)} train, {len(held.texts)} held-out (unseen templates and contexts); "
          f"zero-shot teacher accuracy on held-out {100 * teacher_acc:.1f} %; encoding {encode_s:.0f} s; "
          f"latent {args.latent_dim}, {args.epochs} epochs, {args.seeds} seed(s)")
    print(f"\n| class (teacher) | held-out n | {head} |\n|---|---|" + "---|" * len(weights))
    for c in VEHICLE_CLASSES:
        cells = " | ".join(f"{100 * results[w]['per_class'][c]:.1f} %" for w in weights)
        print(f"| {c} | {results[weights[0]]['counts'][c]} | {cells} |")
    print("| **all** | {} | {} |".format(sum(results[weights[0]]["counts"].values()),
                                        " | ".join(f"**{100 * results[w]['overall']:.1f} %**" for w in weights)))
    print("| (train split) | {} | {} |".format(len(train.texts),
                                             " | ".join(f"{100 * results[w]['train_overall']:.1f} %" for w in weights)))
    print("| by teacher margin (quartiles of top-1 minus top-2 cosine: "
          + ", ".join(f"{e:.3f}" for e in edges) + f") | {len(held.texts) // 4} each | "
          + " | ".join("/".join(f"{100 * v:.0f}" for v in results[w]["by_margin_quartile"]) + " %" for w in weights)
          + " |")
    print(f"\nKL term, 256 x 384 vs 7 classes: {times['kl_ms']:.2f} ms, reference loop {times['kl_reference_ms']:.0f} ms, "
          f"ratio {times['kl_reference_ms'] / times['kl_ms']:.0f}x; relevancy of 200 x 200 cells: "
          f"{times['relevancy_ms']:.1f} ms, reference loop {times['relevancy_reference_ms']:.0f} ms, ratio "
          f"{times['relevancy_reference_ms'] / times['relevancy_ms']:.0f}x (medians, "
          f"OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']})")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"teacher_accuracy": teacher_acc, "margin_quartile_edges": edges.tolist(), "results": {str(k): v for k, v in results.items()},
                       "timings": times, "args": vars(args)}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
