"""A calibrated confidence per clustered proposal: P(the box holds an object of the ten classes).

The clustering score ((1 - background posterior) x a point-count factor) ranks boxes within one
scene, but its scale is not a probability and does not carry across scenes: on the real fixtures a
car 39 m away on an open road and a kiosk at 38 m score alike. `ConfidenceModel` is a logistic
regression over what a proposal file records of each box (`confidence_features`), fitted on
proposals matched against ground truth: synthetic scenes (exact GT, many objects) and the real
fixture frames, whose unmatched clusters are all real background (booths, gates, bollards,
hedges, walls, vegetation). The label stage writes only boxes whose confidence reaches the
model's threshold into ``boxes/`` and the BEV rasters (`LabelConfig.min_score`, ``label
--min-score``); ``proposals/`` keep every box with its confidence.

The fitted model lives in ``ovrecon/data/proposal_confidence.yaml`` with the frames and seeds it
was fitted on; its training rows in ``proposal_confidence_rows.npz`` beside it, so that the real
frames can be refitted leave-one-frame-out (``benchmarks/bench_real.py``) without regenerating
the synthetic scenes. ``scripts/fit_proposal_confidence.py`` refits both.

Convention:
    A proposal matches a GT box when their centres lie within `MATCH_DISTANCE_M` (1 m for GT
    under 1.5 m long: pedestrians, cones; 2 m otherwise), greedy by descending raw score, as
    nuScenes matches detections. A proposal nearest to a GT box outside the ten detection classes
    (a bicycle rack, a pushable cart) is left out of the fit: it is an object, not clutter.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from ovrecon.errors import ConfigError

DATA = Path(__file__).resolve().parents[1] / "data"
CONFIDENCE_FILE = DATA / "proposal_confidence.yaml"
ROWS_FILE = DATA / "proposal_confidence_rows.npz"
FORMAT = "ovrecon.proposal_confidence"
VERSION = 1
MATCH_DISTANCE_M = (1.0, 2.0)  # (GT shorter than 1.5 m, others)

FEATURES = (
    "log_points", "range_50", "object_posterior", "top_class_posterior", "visible_length_share",
    "visible_width_share", "visible_height_share", "log_footprint", "box_height", "clearance", "top_spread",
    "edge_fit", "points_per_m2_at_range",
)


def confidence_features(proposal) -> np.ndarray:
    """Return the feature vector [F] of one clustered proposal (`FEATURES`), from its box and ``features``."""
    f = proposal.features or {}
    w, l, h = (max(float(v), 1e-3) for v in proposal.box.wlh)
    visible = [float(v) for v in f.get("visible_lwh", (l, w, h))]
    n = max(int(f.get("num_points", proposal.num_points)), 0)
    distance = float(np.hypot(*proposal.box.center[:2]))
    posterior = f.get("class_posterior") or {}
    raw = float(f.get("raw_score", proposal.score))
    return np.array([
        math.log1p(n), distance / 50.0, float(f.get("object_posterior", raw)),
        max(posterior.values()) if posterior else 1.0,
        min(visible[0] / l, 1.5), min(visible[1] / w, 1.5), min(visible[2] / h, 1.5),
        math.log(l * w), h, float(f.get("clearance", 0.0)), float(f.get("top_spread", 0.0)),
        float(f.get("edge_fit", 0.1)),
        # a lidar's returns thin with range squared: points per visible side area, range-normalised
        math.log1p(n * (max(distance, 5.0) / 10.0) ** 2 / max(visible[0] * visible[2], 0.05)),
    ], float)


@dataclass(frozen=True)
class ConfidenceModel:
    """Logistic regression over standardized `FEATURES`; `threshold` is the default ``min_score``."""

    mean: tuple[float, ...]
    scale: tuple[float, ...]
    coef: tuple[float, ...]
    intercept: float
    threshold: float = 0.5
    fitted_on: tuple[str, ...] = ()
    features: tuple[str, ...] = FEATURES
    notes: dict = field(default_factory=dict)

    def __post_init__(self):
        k = len(self.features)
        if tuple(self.features) != FEATURES:
            raise ConfigError(f"proposal confidence: features {list(self.features)} differ from this version's "
                              f"{list(FEATURES)}; refit it (scripts/fit_proposal_confidence.py)")
        for name in ("mean", "scale", "coef"):
            values = getattr(self, name)
            if len(values) != k or not all(math.isfinite(float(v)) for v in values):
                raise ConfigError(f"proposal confidence: {name} must hold {k} finite numbers")
        if any(float(v) <= 0 for v in self.scale) or not math.isfinite(self.intercept):
            raise ConfigError("proposal confidence: scales must be positive and the intercept finite")
        if not 0.0 <= self.threshold <= 1.0:
            raise ConfigError(f"proposal confidence: threshold must lie in [0, 1], got {self.threshold}")

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Return P(object) [N] of feature rows X [N, F]."""
        X = np.asarray(X, float).reshape(-1, len(FEATURES))
        z = ((X - np.asarray(self.mean)) / np.asarray(self.scale)) @ np.asarray(self.coef) + self.intercept
        return 1.0 / (1.0 + np.exp(-np.clip(z, -40, 40)))

    def score(self, proposals: Sequence) -> np.ndarray:
        """Return the confidence [N] of proposals (clustered ones: their ``features`` are read)."""
        if not proposals:
            return np.zeros(0)
        return self.predict(np.stack([confidence_features(p) for p in proposals]))

    @property
    def fitted_on_label(self) -> str:
        return "+".join(n for n in self.fitted_on if not n.startswith("synth")) or "synthetic"

    def to_dict(self) -> dict:
        return {"format": FORMAT, "version": VERSION, "features": list(self.features),
                "mean": [round(float(v), 8) for v in self.mean], "scale": [round(float(v), 8) for v in self.scale],
                "coef": [round(float(v), 8) for v in self.coef], "intercept": round(float(self.intercept), 8),
                "threshold": round(float(self.threshold), 4), "fitted_on": list(self.fitted_on), "notes": self.notes}

    @classmethod
    def from_dict(cls, d: dict, source: str = "proposal confidence") -> "ConfidenceModel":
        if not isinstance(d, dict) or d.get("format") != FORMAT or d.get("version") != VERSION:
            raise ConfigError(f"{source}: not an {FORMAT} v{VERSION} file")
        try:
            return cls(tuple(float(v) for v in d["mean"]), tuple(float(v) for v in d["scale"]),
                       tuple(float(v) for v in d["coef"]), float(d["intercept"]), float(d.get("threshold", 0.5)),
                       tuple(str(v) for v in d.get("fitted_on", ())), tuple(d["features"]), dict(d.get("notes", {})))
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"{source}: malformed ({type(exc).__name__}: {exc})") from None


def load_confidence(path: str | os.PathLike | None = None) -> ConfidenceModel:
    """Return the shipped confidence model (or the one at `path`)."""
    import yaml

    path = Path(path) if path is not None else CONFIDENCE_FILE
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read the proposal confidence: {exc}") from None
    return ConfidenceModel.from_dict(data, str(path))


# -- fitting ------------------------------------------------------------------------------------
def match_targets(proposals: Sequence, annotations: Sequence) -> np.ndarray:
    """Return per proposal 1 (matches a GT box of the ten classes), 0 (clutter) or -1 (another object: left out)."""
    from ovrecon.dataset.model import DETECTION_CLASSES

    target = np.zeros(len(proposals), int)
    if not annotations or not proposals:
        return target
    centers = np.array([a.box.center[:2] for a in annotations])
    limit = np.where(np.array([a.box.wlh[1] for a in annotations]) < 1.5, *MATCH_DISTANCE_M)
    counted = np.array([a.detection_class in DETECTION_CLASSES for a in annotations])
    taken = np.zeros(len(annotations), bool)
    raw = [float((p.features or {}).get("raw_score", p.score)) for p in proposals]
    for i in sorted(range(len(proposals)), key=lambda k: -raw[k]):
        d = np.hypot(*(centers - proposals[i].box.center[:2]).T)
        free = np.where(~taken & (d <= limit), d, np.inf)
        j = int(np.argmin(free))
        if np.isfinite(free[j]):
            taken[j] = True
            target[i] = 1 if counted[j] else -1
        elif (d <= limit).any():
            target[i] = -1 if not counted[np.argmin(d)] else 0  # a second box on one object: clutter
    return target


def training_rows(samples: Sequence, proposals_by_token: dict) -> tuple[np.ndarray, np.ndarray]:
    """Return (X [N, F], y [N]) of clustered proposals against the samples' GT, other objects left out."""
    X, y = [], []
    for sample in samples:
        props = [p for p in proposals_by_token.get(sample.token, []) if p.features]
        target = match_targets(props, sample.annotations)
        for p, t in zip(props, target):
            if t >= 0:
                X.append(confidence_features(p))
                y.append(t)
    return np.array(X, float).reshape(-1, len(FEATURES)), np.array(y, int)


def fit_confidence(X: np.ndarray, y: np.ndarray, weight: np.ndarray | None = None, c: float = 0.3,
                   threshold: float = 0.5, fitted_on: Sequence[str] = (), notes: dict | None = None) -> ConfidenceModel:
    """Fit the logistic regression (L2, strength 1/`c`) on rows X [N, F], targets y [N] and sample weights."""
    from sklearn.linear_model import LogisticRegression

    X = np.asarray(X, float)
    if len(X) < 10 or len(set(np.asarray(y).tolist())) < 2:
        raise ConfigError(f"proposal confidence: {len(X)} rows with {len(set(np.asarray(y).tolist()))} classes "
                          "are too few to fit")
    mean, scale = X.mean(axis=0), X.std(axis=0)
    scale[scale < 1e-6] = 1.0
    model = LogisticRegression(C=c, max_iter=2000)
    model.fit((X - mean) / scale, y, sample_weight=weight)
    return ConfidenceModel(tuple(mean), tuple(scale), tuple(model.coef_[0]), float(model.intercept_[0]),
                           threshold, tuple(fitted_on), FEATURES, dict(notes or {}))


def load_rows(path: str | os.PathLike | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Return the stored training rows {source name: (X, y)} (`ROWS_FILE`)."""
    path = Path(path) if path is not None else ROWS_FILE
    try:
        with np.load(path, allow_pickle=False) as data:
            names = [str(n) for n in data["names"]]
            return {n: (data[f"X_{k}"], data[f"y_{k}"]) for k, n in enumerate(names)}
    except (OSError, KeyError, ValueError) as exc:
        raise ConfigError(f"{path}: cannot read the proposal confidence rows: {exc}") from None


def fit_from_rows(rows: dict[str, tuple[np.ndarray, np.ndarray]], names: Sequence[str], real_share: float = 0.5,
                  threshold: float = 0.5, c: float = 0.3) -> ConfidenceModel:
    """Fit on the stored rows of the sources `names`.

    The real frames' rows together weigh `real_share` of the total (the synthetic street has little
    clutter: 9 in 10 of its clusters are objects, against 1 in 2 on the real frames), synthetic
    rows the rest; each source's rows weigh alike within their kind.
    """
    real = [n for n in names if not n.startswith("synth")]
    synth = [n for n in names if n.startswith("synth")]
    n_real = sum(len(rows[n][1]) for n in real)
    n_synth = sum(len(rows[n][1]) for n in synth)
    share = real_share if real and synth else (1.0 if real else 0.0)
    X = np.concatenate([rows[n][0] for n in names])
    y = np.concatenate([rows[n][1] for n in names])
    weight = np.concatenate([np.full(len(rows[n][1]), share / n_real if n in real else (1 - share) / n_synth)
                             for n in names]) * len(y)
    return fit_confidence(X, y, weight, c, threshold, names,
                          {"rows": {n: int(len(rows[n][1])) for n in names}, "real_share": real_share, "c": c})
