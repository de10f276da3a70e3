"""LiDAR shape features of an object cluster, and the weight-free shape model that names and completes it.

A LiDAR sees only the faces of an object that turn towards the sensor, so a cluster's extents
are *lower bounds* of the object's size: a car seen head-on shows its 1.9 m width and a few
decimetres of depth. The shape model scores every class of the vocabulary (and a background
outcome) from what the points do show:

- **visible extents** (length along the fitted long side, width, height above ground), each
  either fully seen (Gaussian around the class's true size) or cut short by self-occlusion
  (uniform below the true size), with both footprint orientations tried. How likely each extent
  is seen whole depends on how its axis lies to the sensor's ray (`ShapePrior.full_by_ray_angle`):
  a car seen end-on shows its whole width and little of its length, one seen side-on the reverse,
  so a 1.5 m face turned to the sensor is a car's rear, not a motorcycle's cut-short side;
- **ground clearance**: the median, over 0.5 m slices along the long side, of the lowest point
  above ground (a trailer's container floats ~1 m above the road, a bus body ~0.3 m, crawler
  tracks touch it);
- **top spread**: how uneven the roof line is over the slices (a truck's cab is lower than its
  cargo box, an excavator's boom is one peak; buses and trailers are flat);
- **edge fit**: the mean distance of the points to the nearest footprint edge, over half the
  footprint's width: returns of a vehicle lie on its faces, a tree's or a hedge's fill its outline;
- **high points**: LiDAR returns above 4.6 m over the footprint: tree canopies,
  building faces and lamp posts continue upwards, vehicles do not;
- **ring roughness** (one-sided): along a laser ring a hard surface's returns trace a smooth
  range profile, leaves scatter them by decimetres; a cluster rougher than `ShapePrior.rough_surface`
  is unlikely to be a rigid object (`ShapePrior.rigid_classes`: a hedge or a tree crown is no car).
  A smooth profile says nothing (walls, poles and cars are all smooth);
- **speed** measured from the sweeps' time lags, where they span enough time: trailers and
  construction machines stand, cyclists ride at 3-6 m/s, motorcycles at traffic speed, clutter
  does not move (a per-class histogram with a "standing" first bin);
- class-frequency priors and a background prior.

The outcome besides the vocabulary's classes is "no object of the vocabulary": background
clutter, or an object of a kind the prior was fitted on that the vocabulary does not list (with
the default vocabulary, strollers and wheelchairs; with a vocabulary of cars and pedestrians, also
trucks and cyclists). Such a kind is scored like a class, from the prior's fitted mean and std
(`ShapePrior.size_mean`), so a wheelchair is not named the pedestrian it resembles most.

Convention:
    ``visible_lwh`` is (length, width, height): length >= width are the extents of the points
    along the fitted footprint's long and short sides, height the top (98th percentile) above
    the local ground. A class's size prior is the vocabulary's (w, l, h) mean and std.
    Log-likelihoods are natural logs of densities in metres. ``ray_angles`` are degrees in
    [0, 90] between the visible long side and the ray from the sensor to the footprint's centre
    (0: the long side points at the sensor), one per view.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ovrecon.errors import ConfigError

DEFAULT_SHAPE_PRIOR_PATH = Path(__file__).resolve().parent.parent / "data" / "shape_prior.yaml"
BACKGROUND = "background"
_LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)
_SLICE = 0.5  # metres per slice along the long side for clearance and roof-line features
SPEED_UNKNOWN = -1.0  # ShapeFeatures.speed of a cluster whose sweeps cannot tell (see ClusterConfig.speed_min_span)
ROUGHNESS_UNKNOWN = -1.0  # ShapeFeatures.roughness without ring data or with too few returns per ring
RAY_ANGLE_BINS = 6  # ShapePrior.full_by_ray_angle: bins of 15 degrees over [0, 90]
FULL_SHARE_BOUNDS = (0.05, 0.95)  # a footprint extent's probability of being seen whole, combined over views


def ray_angle(axis_yaw: float, center_xy, sensor_xy=(0.0, 0.0)) -> float:
    """Return the angle (degrees, [0, 90]) between the line along `axis_yaw` and the ray from
    `sensor_xy` to `center_xy`."""
    ray = np.asarray(center_xy, float)[:2] - np.asarray(sensor_xy, float)[:2]
    norm = float(np.hypot(*ray))
    if norm < 1e-6:
        return 90.0
    cos = abs(math.cos(axis_yaw) * ray[0] + math.sin(axis_yaw) * ray[1]) / norm
    return math.degrees(math.acos(min(1.0, cos)))


def ray_angle_bin(angles) -> np.ndarray:
    """Return the `ShapePrior.full_by_ray_angle` bin of angles (degrees in [0, 90])."""
    width = 90.0 / RAY_ANGLE_BINS
    return np.clip(np.floor(np.asarray(angles, float) / width), 0, RAY_ANGLE_BINS - 1).astype(np.int64)


@dataclass(frozen=True)
class ShapeFeatures:
    """What a cluster's points show of its object (see the module's Convention)."""

    visible_lwh: tuple[float, float, float]
    clearance: float
    top_spread: float
    high_points: int
    num_points: int
    range: float
    edge_fit: float = 0.1
    speed: float = -1.0  # m/s from the sweeps; SPEED_UNKNOWN where they span too little time
    roughness: float = -1.0  # m along the rings (see `ring_roughness`); ROUGHNESS_UNKNOWN where unmeasured
    ray_angles: tuple[float, ...] = ()  # degrees per view (see the module's Convention); () where unknown

    def to_dict(self) -> dict:
        return {"visible_lwh": [round(float(v), 4) for v in self.visible_lwh], "clearance": round(self.clearance, 4),
                "top_spread": round(self.top_spread, 4), "high_points": int(self.high_points),
                "num_points": int(self.num_points), "range": round(self.range, 3),
                "edge_fit": round(self.edge_fit, 4), "speed": round(float(self.speed), 3),
                "roughness": round(float(self.roughness), 4),
                "ray_angles": [round(float(a), 1) for a in self.ray_angles]}

    @classmethod
    def from_dict(cls, d: dict) -> "ShapeFeatures":
        lwh = tuple(float(v) for v in d["visible_lwh"])
        if len(lwh) != 3:
            raise ValueError(f"visible_lwh: expected 3 numbers, got {d['visible_lwh']!r}")
        angles = tuple(float(a) for a in d.get("ray_angles", ()))
        if any(not 0.0 <= a <= 90.0 for a in angles):
            raise ValueError(f"ray_angles: expected degrees in [0, 90], got {d['ray_angles']!r}")
        return cls(lwh, float(d["clearance"]), float(d["top_spread"]), int(d["high_points"]),
                   int(d["num_points"]), float(d["range"]), float(d.get("edge_fit", 0.1)),
                   float(d.get("speed", SPEED_UNKNOWN)), float(d.get("roughness", ROUGHNESS_UNKNOWN)), angles)

    def replace(self, **changes) -> "ShapeFeatures":
        import dataclasses

        return dataclasses.replace(self, **changes)


def shape_features(xyz: np.ndarray, height: np.ndarray, center_xy: np.ndarray, yaw: float,
                   high_xy: np.ndarray | None = None, high_margin: float = 0.3,
                   speed: float = SPEED_UNKNOWN, roughness: float = ROUGHNESS_UNKNOWN,
                   sensor_xy=(0.0, 0.0)) -> ShapeFeatures:
    """Return the shape features of one cluster.

    Args:
        xyz: [N, 3] the cluster's points (ego frame).
        height: [N] their heights above the local ground.
        center_xy: [2] centre of the fitted footprint; yaw: its long side's direction.
        high_xy: [M, 2] xy of the points above the height cut (not clustered), or None.
        high_margin: the footprint is grown by this (m) when counting high points.
        speed: the cluster's speed (m/s) from its sweeps, or `SPEED_UNKNOWN`.
        roughness: its ring roughness (m, `ovrecon.proposals.cluster.ring_roughness`), or `ROUGHNESS_UNKNOWN`.
        sensor_xy: [2] where the rays come from (ego frame), for ``ray_angles``.
    """
    e1 = np.array([math.cos(yaw), math.sin(yaw)])
    e2 = np.array([-e1[1], e1[0]])
    local = xyz[:, :2] - center_xy
    q1, q2 = local @ e1, local @ e2  # along the fitted long side and across it
    length, width = float(np.ptp(q1)), float(np.ptp(q2))
    c1, long_yaw = q1, yaw
    if width > length:
        length, width, c1, long_yaw = width, length, q2, yaw + math.pi / 2
    top = float(np.percentile(height, 98))
    slices = np.floor((c1 - c1.min()) / _SLICE).astype(np.int64)
    order = np.argsort(slices, kind="stable")
    s_sorted, h_sorted = slices[order], height[order]
    starts = np.flatnonzero(np.r_[True, s_sorted[1:] != s_sorted[:-1]])
    counts = np.diff(np.r_[starts, len(s_sorted)])
    lows = np.minimum.reduceat(h_sorted, starts)
    tops = np.maximum.reduceat(h_sorted, starts)
    dense = counts >= 2
    clearance = float(np.median(lows[dense])) if dense.any() else float(height.min())
    spread = float(np.percentile(tops, 90) - np.percentile(tops, 10)) / max(top, 0.5) if len(tops) >= 3 else 0.0
    high = 0
    if high_xy is not None and len(high_xy):
        hl = high_xy - center_xy
        h1, h2 = hl @ e1, hl @ e2
        high = int(((h1 >= q1.min() - high_margin) & (h1 <= q1.max() + high_margin)
                    & (h2 >= q2.min() - high_margin) & (h2 <= q2.max() + high_margin)).sum())
    rng = float(np.hypot(*np.asarray(center_xy, float)))
    # Surfaces vs volumes: a vehicle's returns lie on the faces turned to the sensor (near the
    # footprint's edges), a tree's or a bush's fill its outline.
    d1 = np.minimum(q1 - q1.min(), q1.max() - q1)
    d2 = np.minimum(q2 - q2.min(), q2.max() - q2)
    half = max(min(np.ptp(q1), np.ptp(q2)) / 2, 0.05)
    edge_fit = float(np.mean(np.minimum(d1, d2)) / half)
    return ShapeFeatures((max(length, 0.05), max(width, 0.05), max(top, 0.05)), clearance, spread, high, len(xyz), rng,
                         edge_fit, float(speed), float(roughness), (ray_angle(long_yaw, center_xy, sensor_xy),))


def gaussian_log_pdf(x, mean, std):
    """Return log N(x; mean, std) elementwise (broadcasting)."""
    return -0.5 * ((x - mean) / std) ** 2 - np.log(std) - _LOG_SQRT_2PI


def _log_norm_cdf(z):
    from scipy.special import log_ndtr

    return log_ndtr(z)


HISTOGRAM_FEATURES = ("clearance", "top_spread", "edge_fit")
BACKGROUND_SIZE_FEATURES = ("log_length", "log_width", "height")


@dataclass(frozen=True)
class Histogram:
    """A smoothed histogram density of one feature: bin edges [B + 1] and counts per group [B].

    Values outside the edges fall into the first or last bin. `density` mixes a group's counts
    with the pooled object counts (``smoothing`` pseudo-observations) and a floor, so a class
    seen rarely in the fitting data borrows the shape of all objects.
    """

    edges: tuple[float, ...]
    counts: dict  # group name ("background", "objects" or a class) -> tuple of counts

    def bin_of(self, x: np.ndarray) -> np.ndarray:
        edges = np.asarray(self.edges)
        return np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)

    def log_density(self, x: np.ndarray, group: str, smoothing: float = 20.0) -> np.ndarray:
        """Return log densities [N] of values x [N] under `group` (unknown groups use the pooled objects)."""
        edges = np.asarray(self.edges)
        widths = np.diff(edges)
        pooled = np.asarray(self.counts.get("objects", np.ones(len(widths))), float)
        pooled = (pooled + 0.5) / (pooled + 0.5).sum()
        own = np.asarray(self.counts.get(group, ()), float)
        if group == "background" and own.size:
            probs = (own + 0.5) / (own + 0.5).sum()
        elif own.size:
            probs = (own + smoothing * pooled) / (own.sum() + smoothing)
        else:
            probs = pooled
        return np.log(probs / widths)[self.bin_of(np.asarray(x, float))]


@dataclass(frozen=True)
class ShapePrior:
    """All parameters of the shape model (loaded from ``ovrecon/data/shape_prior.yaml``; see that file's sources).

    Attributes:
        full_footprint: probabilities that (both, only the length, only the width, neither) of the
            object's footprint extents are seen whole, where the ray angles are unknown.
        full_height: probability that the top is seen (the rest: hidden, uniform below the true height).
        beam_spacing_deg: vertical angle between LiDAR beams (HDL-32E, nuScenes: 1.33 deg): the top
            return lies up to range x tan(spacing) below the true top.
        height_cut: points above this height are not clustered (`ClusterConfig.max_height`).
        measurement_std: (footprint, height) std (m) of a fully seen extent around the true one.
        size_std: {class: (w, l, h) std (m)} replacing the vocabulary's size std in this model
            (spreads measured on annotated boxes; the vocabulary's are broad guesses).
        size_mean: {class: (w, l, h) mean (m)} of the annotated boxes: the size of the kinds of
            object the vocabulary does not list (`ShapeModel.other_names`), which are scored as
            alternatives that count as "no object of the vocabulary". A vocabulary class keeps
            the vocabulary's mean.
        full_view_ratio: {class: (width, length)} the share of each true footprint extent that
            a fully seen one spans (the LiDAR's returns lie inside the annotated box: a
            pedestrian's arms and far side, a bicycle's handlebar ends); 1 where not listed.
        full_by_ray_angle: {class or "objects": ((length), (width))} the probability that one view
            shows the whole length (whole width) of an object, per `RAY_ANGLE_BINS` bins of the
            angle between its length axis and the sensor's ray (0-15 deg: seen end-on). A track's
            views combine (seen whole in at least one; views in one bin count once), within
            `FULL_SHARE_BOUNDS`; a class not listed takes "objects"; without the field, or for a
            cluster without ray angles, the footprint's visibility is `full_footprint` whatever
            the geometry.
        far_share: {class: (width, length)} the share of what a view leaves unseen of each
            footprint extent (beyond `full_view_ratio`) that lies on its far side from the sensor:
            near 1 for solid bodies, whose near faces return; near 0.5 for a bicycle or a
            motorcycle seen from its side, whose returns lie along its wheels' plane; 1 where not
            listed.
        histograms: {feature: Histogram} of clearance, top spread and edge fit per class, for
            all objects ("objects") and for background; and of the background's visible log
            length, log width and height. Optional: ``visible_height`` per class, and ``speed``
            (m/s from the sweeps) per class and for background.
        frequency: {class: relative frequency}; classes not listed get `default_frequency`.
        default_frequency: frequency of unlisted classes.
        frequency_power: the log prior is multiplied by this (0 = flat prior over classes).
        background_prior: prior probability that a cluster is no object of the vocabulary.
        high_point_min: a cluster "continues upwards" with at least this many points above the cut.
        high_point_share: (object, background): share of clusters that continue upwards.
        smoothing: pseudo-observations of the pooled object histogram added to each class's.
        min_class_samples: a class's measured visible-height histogram is used from this many samples.
        rigid_classes: classes with hard, continuous surfaces (vehicle bodies, barriers, cones); not
            construction machines (booms, tracks and lattices are many small surfaces at other
            depths), riders or pedestrians.
        rough_surface: a cluster whose ring roughness is at least this (m) is not a hard surface.
        rough_rigid_likelihood: the likelihood of a rigid class is multiplied by this where the
            cluster is rough (the share of rigid objects that measure rough), and the background's
            fitted size density (synthetic clutter: walls, poles, trunks) gives way to a scale-free
            one (foliage comes in any size); nothing changes where it is smooth or unmeasured.
        rough_class_likelihood: {class: factor} for classes in between: a construction machine's
            boom and tracks are many small surfaces (a synthetic excavator measures rough in some
            views), but a hedge is no excavator either (0.1).
    """

    full_footprint: tuple[float, float, float, float] = (0.3, 0.3, 0.3, 0.1)
    full_height: float = 0.9
    beam_spacing_deg: float = 1.33
    height_cut: float = 4.0
    measurement_std: tuple[float, float] = (0.15, 0.15)
    size_std: dict = field(default_factory=dict)
    size_mean: dict = field(default_factory=dict)
    full_view_ratio: dict = field(default_factory=dict)
    far_share: dict = field(default_factory=dict)
    full_by_ray_angle: dict = field(default_factory=dict)
    histograms: dict = field(default_factory=dict)
    frequency: dict = field(default_factory=dict)
    default_frequency: float = 0.01
    frequency_power: float = 1.0
    background_prior: float = 0.5
    high_point_min: int = 5
    high_point_share: tuple[float, float] = (0.09, 0.82)
    smoothing: float = 20.0
    min_class_samples: int = 20
    rigid_classes: tuple = ("car", "truck", "bus", "trailer", "barrier", "traffic_cone")
    rough_surface: float = 0.05
    rough_rigid_likelihood: float = 0.001
    rough_class_likelihood: dict = field(default_factory=lambda: {"construction_vehicle": 0.1})

    @classmethod
    def load(cls, path: str | os.PathLike | None = None) -> "ShapePrior":
        """Return the prior of a YAML file (default: the built-in ``shape_prior.yaml``)."""
        import yaml

        source = Path(path) if path is not None else DEFAULT_SHAPE_PRIOR_PATH
        try:
            # libyaml's loader where installed: the pure-Python one takes 0.1 s on this file.
            data = yaml.load(source.read_text(encoding="utf-8"), Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
        except OSError as exc:
            raise ConfigError(f"{source}: cannot read shape prior ({exc.strerror or exc})") from None
        except yaml.YAMLError as exc:
            raise ConfigError(f"{source}: invalid YAML: {exc}") from None
        return cls.from_dict(data, str(source))

    @classmethod
    def from_dict(cls, data: dict, source: str = "shape prior") -> "ShapePrior":
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: expected a mapping")
        known = {f for f in cls.__dataclass_fields__} | {"version", "source"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"{source}: unknown key(s) {', '.join(unknown)}")
        values = {k: v for k, v in data.items() if k not in ("version", "source")}
        try:
            for key in ("full_footprint", "measurement_std", "high_point_share"):
                if key in values:
                    values[key] = tuple(float(v) for v in values[key])
            if "rigid_classes" in values:
                values["rigid_classes"] = tuple(str(v) for v in values["rigid_classes"])
            if "rough_class_likelihood" in values:
                values["rough_class_likelihood"] = {str(k): float(v) for k, v in values["rough_class_likelihood"].items()}
            if "frequency" in values:
                values["frequency"] = {str(k): float(v) for k, v in values["frequency"].items()}
            for key in ("size_std", "size_mean"):
                if key in values:
                    values[key] = {str(k): tuple(float(x) for x in v) for k, v in values[key].items()}
                    if any(len(v) != 3 or min(v) <= 0 for v in values[key].values()):
                        raise ConfigError(f"{source}: {key}: expected 3 positive numbers (w, l, h) per class")
            if "full_view_ratio" in values:
                values["full_view_ratio"] = {str(k): tuple(float(x) for x in v)
                                             for k, v in values["full_view_ratio"].items()}
                if any(len(v) != 2 or not all(0 < x <= 1 for x in v) for v in values["full_view_ratio"].values()):
                    raise ConfigError(f"{source}: full_view_ratio: expected 2 numbers in (0, 1] (w, l) per class")
            if "far_share" in values:
                values["far_share"] = {str(k): tuple(float(x) for x in v) for k, v in values["far_share"].items()}
                if any(len(v) != 2 or not all(0.5 <= x <= 1 for x in v) for v in values["far_share"].values()):
                    raise ConfigError(f"{source}: far_share: expected 2 numbers in [0.5, 1] (w, l) per class")
            if "full_by_ray_angle" in values:
                values["full_by_ray_angle"] = {str(k): tuple(tuple(float(x) for x in axis) for axis in v)
                                               for k, v in values["full_by_ray_angle"].items()}
                if any(len(v) != 2 or any(len(a) != RAY_ANGLE_BINS or not all(0 <= x <= 1 for x in a) for a in v)
                       for v in values["full_by_ray_angle"].values()):
                    raise ConfigError(f"{source}: full_by_ray_angle: expected 2 lists (length, width) of "
                                      f"{RAY_ANGLE_BINS} probabilities per class")
            if "histograms" in values:
                hists = {}
                for name, h in values["histograms"].items():
                    edges = tuple(float(e) for e in h["edges"])
                    counts = {str(g): tuple(float(c) for c in v) for g, v in h["counts"].items()}
                    if len(edges) < 2 or any(b <= a for a, b in zip(edges, edges[1:])) \
                            or any(len(v) != len(edges) - 1 for v in counts.values()):
                        raise ConfigError(f"{source}: histograms.{name}: needs increasing edges and one count per bin")
                    hists[str(name)] = Histogram(edges, counts)
                values["histograms"] = hists
            prior = cls(**values)
        except ConfigError:
            raise
        except (TypeError, ValueError, AttributeError, KeyError) as exc:
            raise ConfigError(f"{source}: {exc}") from None
        if len(prior.full_footprint) != 4 or abs(sum(prior.full_footprint) - 1) > 1e-6:
            raise ConfigError(f"{source}: full_footprint: expected 4 probabilities summing to 1")
        if not 0 < prior.background_prior < 1 or not 0 < prior.full_height < 1:
            raise ConfigError(f"{source}: background_prior and full_height must lie in (0, 1)")
        if not 0 < prior.rough_rigid_likelihood <= 1 or not prior.rough_surface > 0 \
                or not all(0 < v <= 1 for v in prior.rough_class_likelihood.values()):
            raise ConfigError(f"{source}: rough_rigid_likelihood and rough_class_likelihood must lie in (0, 1] "
                              "and rough_surface be > 0")
        missing = [f for f in HISTOGRAM_FEATURES + BACKGROUND_SIZE_FEATURES if f not in prior.histograms]
        if missing:
            raise ConfigError(f"{source}: histograms: missing {', '.join(missing)}")
        return prior


@dataclass(frozen=True, eq=False)
class ShapeScores:
    """The shape model's verdict on N clusters over C classes.

    Attributes:
        class_log_likelihood: [N, C] log p(features | class), best orientation mixture.
        posterior: [N, C + 1] posterior over the classes and, last, no object of the vocabulary
            (background, or a kind of object it does not list).
        swapped: [N, C] bool, True where the class fits better with the visible long side as its width.
        background_log_likelihood: [N] log p(features | background).
        other_log_likelihood: [N, O] log p(features | kind) of the kinds the vocabulary does not
            list (`ShapeModel.other_names`).
        unlisted: [N] the share of the last outcome's posterior that is such a kind, not clutter.
    """

    class_log_likelihood: np.ndarray
    posterior: np.ndarray
    swapped: np.ndarray
    background_log_likelihood: np.ndarray | None = None
    other_log_likelihood: np.ndarray | None = None
    unlisted: np.ndarray | None = None

    @property
    def background(self) -> np.ndarray:  # [N]
        return self.posterior[:, -1]


class ShapeModel:
    """Scores shape features against the vocabulary's classes and background, and completes boxes.

        model = ShapeModel(vocab)                         # built-in shape_prior.yaml
        scores = model.score([features, ...])             # ShapeScores
        l, w, h = model.complete(features, class_index, swapped)
    """

    def __init__(self, vocab, prior: ShapePrior | None = None):
        self.vocab = vocab
        self.prior = prior or ShapePrior.load()
        p = self.prior
        # Kinds of object the prior knows (fitted size, frequency) that the vocabulary lacks:
        # scored after the vocabulary's classes, counted as "no object of the vocabulary".
        listed = set(vocab.names)
        self.other_names = [n for n in sorted(p.size_mean) if n not in listed and n in p.size_std and n in p.frequency]
        self.names = list(vocab.names) + self.other_names  # every scored kind, vocabulary first
        mean, std = vocab.size_priors()  # [C, 3] w, l, h
        other_mean = np.array([p.size_mean[n] for n in self.other_names], float).reshape(-1, 3)
        other_std = np.array([p.size_std[n] for n in self.other_names], float).reshape(-1, 3)
        self.mean_lwh = np.concatenate([mean, other_mean])[:, [1, 0, 2]]
        self.std_lwh = np.concatenate([std, other_std])[:, [1, 0, 2]].copy()
        for c, name in enumerate(vocab.names):
            if name in p.size_std:
                self.std_lwh[c] = np.asarray(p.size_std[name], float)[[1, 0, 2]]
        # [C + O, 2] (length, width): what a fully seen footprint spans of the true one
        self.full_ratio_lw = np.array([p.full_view_ratio.get(n, (1.0, 1.0))[::-1] for n in self.names], float)
        # [C + O, 2] (length, width): the share of the unseen rest of the footprint on the far side
        self.far_share_lw = np.array([p.far_share.get(n, (1.0, 1.0))[::-1] for n in self.names], float)
        # [2 (length, width), RAY_ANGLE_BINS, C + O]: log P(one view leaves the extent unseen | angle bin)
        tables = [p.full_by_ray_angle.get(n, p.full_by_ray_angle.get("objects")) for n in self.names]
        self._log_unseen_by_angle = None
        if all(t is not None for t in tables):
            seen = np.array(tables, float)  # [C + O, 2, B]
            self._log_unseen_by_angle = np.log(np.clip(1.0 - seen, 1e-6, 1.0)).transpose(1, 2, 0)
        self._rough_log_factor = np.log([p.rough_class_likelihood.get(n, p.rough_rigid_likelihood if n in p.rigid_classes
                                                                     else 1.0) for n in self.names])
        freq = np.array([p.frequency.get(n, p.default_frequency) for n in self.names], float)
        freq = freq / freq.sum()
        self.log_class_prior = p.frequency_power * np.log(freq)

    def _dim_terms(self, v: np.ndarray, mean: np.ndarray, std: np.ndarray, noise: float):
        """Return log densities [N, C] of visible extents v [N] being the full extent, and being cut short."""
        sd = np.sqrt(std ** 2 + noise ** 2)
        full = gaussian_log_pdf(v[:, None], mean[None], sd[None])
        cut = _log_norm_cdf((mean[None] - v[:, None]) / std[None]) - np.log(mean[None])
        return full, cut

    def height_terms(self, h: np.ndarray, ranges: np.ndarray) -> np.ndarray:
        """Return log p(visible height | class) [N, C] of visible heights h [N] at xy ranges [N].

        The top return lies up to one beam gap (range x tan(beam spacing)) below the true top; a
        visible height at the height cut only says the object reaches it (censored). With
        probability 1 - `full_height` the top is hidden (uniform below the true height).
        """
        p = self.prior
        gap = np.asarray(ranges, float) * math.tan(math.radians(p.beam_spacing_deg))
        mean = self.mean_lwh[None, :, 2] - gap[:, None] / 2
        sd = np.sqrt(self.std_lwh[None, :, 2] ** 2 + (gap[:, None] ** 2) / 12 + p.measurement_std[1] ** 2)
        at_cut = h >= p.height_cut - 0.1
        full = np.where(at_cut[:, None], _log_norm_cdf((mean - (p.height_cut - 0.1)) / sd),
                        gaussian_log_pdf(h[:, None], mean, sd))
        _, cut = self._dim_terms(h, self.mean_lwh[:, 2], self.std_lwh[:, 2], p.measurement_std[1])
        model = np.logaddexp(math.log(p.full_height) + full, math.log(1 - p.full_height) + cut)
        # Where the fitting data saw a class often enough, its measured visible heights (glass that
        # returns nothing, roofs missed end-on) are mixed in half and half.
        hist = p.histograms.get("visible_height")
        if hist is not None:
            for c, name in enumerate(self.names):
                if sum(hist.counts.get(name, ())) >= p.min_class_samples:
                    model[:, c] = np.logaddexp(model[:, c], hist.log_density(h, name, p.smoothing)) - math.log(2.0)
        return model

    def footprint_weights(self, angle_counts: np.ndarray | None, n: int) -> list[np.ndarray]:
        """Return, per orientation (as is, turned), log weights [4, N, C] that (both, only the
        length, only the width, neither) of the object's footprint extents are seen whole.

        `angle_counts` [N, RAY_ANGLE_BINS] counts each cluster's views per bin of its visible long
        side's ray angle (`ShapeFeatures.ray_angles`). As is, the object's length lies along the
        visible long side; turned, along the visible short side, at 90 degrees less. An extent is
        seen whole where one view shows it whole; views in one bin count once (a parked car ahead
        seen end-on in ten keyframes shows the same faces ten times, not ten chances of its length).
        Rows without views, or a prior without `full_by_ray_angle`, take `ShapePrior.full_footprint`.
        """
        C = len(self.names)
        constant = np.broadcast_to(np.log(np.asarray(self.prior.full_footprint))[:, None, None], (4, n, C))
        if angle_counts is None or self._log_unseen_by_angle is None:
            return [constant, constant]
        counts = np.minimum(np.asarray(angle_counts, float), 1.0)
        known = counts.sum(axis=1) > 0
        lo, hi = FULL_SHARE_BOUNDS
        out = []
        for turned in (False, True):
            rows = counts[:, ::-1] if turned else counts
            # seen whole in at least one bin's views: 1 - prod over bins of P(unseen | angle)
            p_len, p_wid = (np.clip(1.0 - np.exp(rows @ self._log_unseen_by_angle[a]), lo, hi) for a in (0, 1))
            w = np.log(np.stack([p_len * p_wid, p_len * (1 - p_wid), (1 - p_len) * p_wid, (1 - p_len) * (1 - p_wid)]))
            out.append(np.where(known[None, :, None], w, constant))
        return out

    def size_log_likelihood(self, lwh: np.ndarray, ranges: np.ndarray | None = None,
                            axis_known: np.ndarray | None = None,
                            angle_counts: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Return (log p(visible extents | class) [N, C], swapped [N, C]) under the visibility mixture
        (`footprint_weights` for `angle_counts`)."""
        p = self.prior
        terms = []
        weights = self.footprint_weights(angle_counts, len(lwh))
        for swap in (False, True):
            a, b = (lwh[:, 0], lwh[:, 1]) if not swap else (lwh[:, 1], lwh[:, 0])
            k = self.full_ratio_lw  # the visible extents of a fully seen object
            la_full, la_cut = self._dim_terms(a, k[:, 0] * self.mean_lwh[:, 0], k[:, 0] * self.std_lwh[:, 0],
                                              p.measurement_std[0])
            lb_full, lb_cut = self._dim_terms(b, k[:, 1] * self.mean_lwh[:, 1], k[:, 1] * self.std_lwh[:, 1],
                                              p.measurement_std[0])
            w = weights[int(swap)]
            foot = np.logaddexp.reduce(np.stack([w[0] + la_full + lb_full, w[1] + la_full + lb_cut,
                                                 w[2] + la_cut + lb_full, w[3] + la_cut + lb_cut]), axis=0)
            terms.append(foot)
        height = self.height_terms(lwh[:, 2], np.zeros(len(lwh)) if ranges is None else ranges)
        as_is, turned = terms
        either = np.logaddexp(as_is, turned) - math.log(2.0)
        if axis_known is not None:  # a moving track's length lies along its motion
            either = np.where(np.asarray(axis_known, bool)[:, None], as_is, either)
        return either + height, turned > as_is

    def score(self, features: list[ShapeFeatures], background_prior: float | None = None,
              views: list[list[ShapeFeatures]] | None = None, axis_known: np.ndarray | None = None) -> ShapeScores:
        """Return the class likelihoods and the posterior (classes + background) of each cluster.

        Args:
            features: one `ShapeFeatures` per cluster or track (its fused visible extents).
            background_prior: overrides the prior's share of background clusters (see `fit_background_prior`).
            views: per track, the features of each of its detections: the clearance, roof-line and
                edge-fit terms are then averaged over the views (a track seen ten times is named
                from all ten, not from its best view alone).
            axis_known: [N] bool, True where the visible length is known to lie along the object's
                length (a moving track): the swapped footprint orientation is then not tried.
        """
        C, O = len(self.vocab), len(self.other_names)
        if not features:
            return ShapeScores(np.zeros((0, C)), np.zeros((0, C + 1)), np.zeros((0, C), bool), np.zeros(0),
                               np.zeros((0, O)), np.zeros(0))
        p = self.prior
        lwh = np.array([f.visible_lwh for f in features], float)
        values = {"log_length": np.log(lwh[:, 0]), "log_width": np.log(lwh[:, 1]), "height": lwh[:, 2]}
        high = np.array([f.high_points >= p.high_point_min for f in features])
        angle_counts = np.zeros((len(features), RAY_ANGLE_BINS))
        for i, f in enumerate(features):
            np.add.at(angle_counts[i], ray_angle_bin(f.ray_angles), 1.0)
        size, swapped = self.size_log_likelihood(lwh, np.array([f.range for f in features]), axis_known, angle_counts)
        shape = np.zeros_like(size)
        bg_ll = np.zeros(len(features))
        # Per-view features are averaged over a track's views (one view each without `views`);
        # a view whose value is unknown (speed where the sweeps span too little time) is left out,
        # and a track with no known view gets no term.
        sources = features if views is None else [f for v in views for f in v]
        owner = (np.arange(len(features)) if views is None else
                 np.concatenate([np.full(len(v), i) for i, v in enumerate(views)]).astype(np.int64))
        names = HISTOGRAM_FEATURES + (("speed",) if "speed" in p.histograms else ())
        for name in names:
            hist = p.histograms[name]
            x = np.array([getattr(f, name) for f in sources], float)
            known = x >= 0 if name == "speed" else np.ones(len(x), bool)
            n_known = np.maximum(np.bincount(owner[known], minlength=len(features)), 1).astype(float)
            average = lambda a: np.bincount(owner[known], a, minlength=len(features)) / n_known  # noqa: E731
            for c, cls_name in enumerate(self.names):
                shape[:, c] += average(hist.log_density(x[known], cls_name, p.smoothing))
            bg_ll += average(hist.log_density(x[known], "background"))
        # The background's visible size, as densities in metres (d log x / dx = 1 / x). Foliage
        # (what measures rough) is not in the fitted background: any size is as likely for it.
        fitted_size = (p.histograms["log_length"].log_density(values["log_length"], "background") - values["log_length"]
                       + p.histograms["log_width"].log_density(values["log_width"], "background") - values["log_width"]
                       + p.histograms["height"].log_density(values["height"], "background"))
        rough = np.array([f.roughness >= p.rough_surface for f in features], bool)  # unknown (-1) is not rough
        bg_ll += np.where(rough, self._any_size_log_density(lwh), fitted_size)
        obj_share, bg_share = p.high_point_share
        high_obj = np.where(high, math.log(obj_share), math.log(1 - obj_share))
        bg_ll += np.where(high, math.log(bg_share), math.log(1 - bg_share))
        kind_ll = size + shape + high_obj[:, None] + np.where(rough[:, None], self._rough_log_factor[None], 0.0)
        pi_bg = p.background_prior if background_prior is None else float(background_prior)
        class_ll, other_ll = kind_ll[:, :C], kind_ll[:, C:]
        posterior, background = self._posterior(class_ll, bg_ll, pi_bg, other_ll)
        unlisted = np.clip(posterior[:, -1] - background, 0.0, 1.0)
        return ShapeScores(class_ll, posterior, swapped[:, :C], bg_ll, other_ll, unlisted)

    def _any_size_log_density(self, lwh: np.ndarray) -> np.ndarray:
        """Return log densities [N] (metres) of visible sizes under a scale-free prior: log length and
        log width uniform over what clustering yields (0.05-20 m, 0.05-6 m), height uniform up to the cut."""
        log_l = -np.log(lwh[:, 0]) - math.log(math.log(20.0 / 0.05))
        log_w = -np.log(lwh[:, 1]) - math.log(math.log(6.0 / 0.05))
        return log_l + log_w - math.log(self.prior.height_cut)

    def _posterior(self, class_ll: np.ndarray, bg_ll: np.ndarray, pi_bg: float,
                   other_ll: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Return the posterior [N, C + 1] (last: background or an unlisted kind) and that of background alone [N]."""
        other_ll = np.zeros((len(class_ll), 0)) if other_ll is None else other_ll
        joint = np.concatenate([np.concatenate([class_ll, other_ll], axis=1) + self.log_class_prior[None]
                                + math.log(1 - pi_bg), (bg_ll + math.log(pi_bg))[:, None]], axis=1)
        joint -= joint.max(axis=1, keepdims=True)
        posterior = np.exp(joint)
        posterior /= posterior.sum(axis=1, keepdims=True)
        C = class_ll.shape[1]
        return np.concatenate([posterior[:, :C], posterior[:, C:].sum(1, keepdims=True)], axis=1), posterior[:, -1]

    def fit_background_prior(self, features: list[ShapeFeatures], iterations: int = 20,
                             bounds: tuple[float, float] = (0.05, 0.95),
                             views: list[list[ShapeFeatures]] | None = None,
                             axis_known: np.ndarray | None = None) -> float:
        """Return the share of background among a scene's clusters, fitted by EM on the clusters themselves.

        The share of clutter (walls, trees, poles) among LiDAR clusters differs between a sparse
        suburb and a dense city block, so it is a mixture weight to estimate per scene rather
        than a constant: starting from the prior's value, each step sets it to the mean
        background posterior of the scene's clusters (empirical Bayes), within `bounds`.
        """
        pi = self.prior.background_prior
        if not features:
            return pi
        scores = self.score(features, pi, views, axis_known)
        for _ in range(iterations):
            _, background = self._posterior(scores.class_log_likelihood, scores.background_log_likelihood, pi,
                                            scores.other_log_likelihood)
            new = float(np.clip(background.mean(), *bounds))
            if abs(new - pi) < 1e-4:
                return new
            pi = new
        return pi

    def complete(self, visible_lwh, class_index: int, swapped: bool) -> tuple[float, float, float]:
        """Return the amodal (length, width, height) of a cluster of class `class_index`.

        Each extent is the posterior mean of the true extent: the visible one over the class's
        `full_view_ratio` where the model believes it fully seen, else the class prior's mean
        truncated below at that (E[s | s >= v / ratio]), weighted by how likely each case is.
        `swapped` says the visible long side is the object's width.
        """
        from scipy.special import ndtr

        v = np.asarray(visible_lwh, float)
        along = np.array([v[1], v[0], v[2]]) if swapped else v
        out = []
        noise = (self.prior.measurement_std[0],) * 2 + (self.prior.measurement_std[1],)
        q = (0.5, 0.5, self.prior.full_height)
        ratio = (*self.full_ratio_lw[class_index], 1.0)
        for d in range(3):
            mu, sd = self.mean_lwh[class_index, d], self.std_lwh[class_index, d]
            k, seen = ratio[d], along[d]
            full, cut = self._dim_terms(np.array([seen]), np.array([k * mu]), np.array([k * sd]), noise[d])
            x = seen / k  # the true extent a full view of this size shows
            lf, lc = math.log(q[d]) + float(full[0, 0]), math.log(1 - q[d]) + float(cut[0, 0])
            r = 1.0 / (1.0 + math.exp(min(50.0, lc - lf)))
            alpha = (x - mu) / sd
            tail = max(1.0 - float(ndtr(alpha)), 1e-12)
            truncated = mu + sd * math.exp(-0.5 * alpha * alpha - _LOG_SQRT_2PI) / tail
            out.append(max(x, r * x + (1 - r) * max(truncated, x)))  # x >= seen
        return float(out[0]), float(out[1]), float(out[2])


__all__ = ["BACKGROUND", "RAY_ANGLE_BINS", "ROUGHNESS_UNKNOWN", "Histogram", "ShapeFeatures", "ShapeModel",
           "ShapePrior", "ShapeScores", "ray_angle", "ray_angle_bin", "shape_features"]
