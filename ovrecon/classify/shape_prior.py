"""The `shape-prior` classifier: a weight-free posterior over classes from LiDAR shape, not from the image.

It is the naming half of `ovrecon.proposals.shape.ShapeModel`: visible extents as lower bounds
of the true size (a fully seen side is Gaussian around the class's size, a cut-short one uniform
below it), ground clearance and roof-line spread per class, points above the height cut, and
class-frequency priors, all from ``ovrecon/data/shape_prior.yaml`` (estimated on synthetic
training data, see docs/quality.md) and the vocabulary's size priors. The background outcome is
used by the proposal stage to drop clusters; here the posterior is renormalised over the classes.

Features come from the proposal (``Proposal.features``: fused over the object's track; when it
carries the proposal stage's ``class_posterior`` over the same classes, that posterior is used, so
a box is named for the class it was completed for), or, for imported boxes, from the LiDAR points
inside the box (its own frame, bottom as ground).
"""

from __future__ import annotations

import numpy as np

from ovrecon.classify.base import Classifier, CropItem, check_items, softmax
from ovrecon.errors import InvalidValueError
from ovrecon.vocab import Vocabulary


def features_from_box(item: CropItem):
    """Return the `ShapeFeatures` of the LiDAR points inside an item's box (the box's long side as axis)."""
    from ovrecon.proposals.shape import ShapeFeatures, shape_features

    box = item.box
    yaw = box.yaw
    bottom = box.center[2] - box.wlh[2] / 2
    points = item.points if item.points is not None else np.zeros((0, 3))
    points = points[points[:, 2] - bottom >= 0.3] if len(points) else points
    if len(points) < 3:  # nothing seen: the box's own size stands for the visible one
        l, w = sorted(box.wlh[:2], reverse=True)
        return ShapeFeatures((float(l), float(w), float(box.wlh[2])), 0.3, 0.1, 0, len(points),
                             float(np.hypot(*box.center[:2])))
    return shape_features(points, points[:, 2] - bottom, box.center[:2], yaw)


class ShapePriorClassifier(Classifier):
    """Posterior of each vocabulary class from LiDAR shape features (see the module docstring).

    Args:
        prior: path of a shape-prior YAML (default: the built-in ``shape_prior.yaml``).
        frequency_power: overrides the prior's exponent of the class-frequency prior (0 = flat).
        temperature: divides the log posterior before normalising (> 1 softens the scores).
    """

    name = "shape-prior"
    uses_crops = False

    def __init__(self, prior: str | None = None, frequency_power: float | None = None, temperature: float = 1.0):
        from ovrecon.proposals.shape import ShapePrior

        if temperature <= 0:
            raise InvalidValueError(f"shape-prior: temperature must be > 0, got {temperature}")
        self.prior_path = prior
        shape_prior = ShapePrior.load(prior)
        if frequency_power is not None:
            import dataclasses

            shape_prior = dataclasses.replace(shape_prior, frequency_power=float(frequency_power))
        self.shape_prior = shape_prior
        self.temperature = float(temperature)
        self._models: dict = {}

    def config(self) -> dict:
        return {"name": self.name, "prior": self.prior_path, "frequency_power": self.shape_prior.frequency_power,
                "temperature": self.temperature}

    def _model(self, vocab: Vocabulary):
        from ovrecon.proposals.shape import ShapeModel

        mean, std = vocab.size_priors()
        key = vocab.cache_key() + (tuple(map(tuple, mean)), tuple(map(tuple, std)))
        if key not in self._models:
            self._models[key] = ShapeModel(vocab, self.shape_prior)
        return self._models[key]

    def classify(self, items: list[CropItem], vocab: Vocabulary) -> np.ndarray:
        """Return the class posterior [N, C] (rows sum to 1) of each item's shape features."""
        from ovrecon.proposals.shape import ShapeFeatures

        items = check_items(items)
        if not items:
            return np.zeros((0, len(vocab)))
        posterior = np.zeros((len(items), len(vocab)))
        to_score, features = [], []
        for n, item in enumerate(items):
            if item.features is not None:
                try:
                    f = ShapeFeatures.from_dict(item.features)
                except (KeyError, TypeError, ValueError) as exc:
                    raise InvalidValueError(f"shape-prior: malformed proposal features: {exc}") from None
            else:
                f = features_from_box(item)
            stored = (item.features or {}).get("class_posterior")
            if isinstance(stored, dict) and set(stored) >= set(vocab.names):
                # Named at the proposal stage from the whole track (every view), with the scene's
                # fitted background share: the box was completed for this class, keep it.
                row = np.array([float(stored[c]) for c in vocab.names])
                if np.all(np.isfinite(row)) and row.sum() > 0:
                    posterior[n] = row / row.sum()
                    continue
            to_score.append(n)
            features.append(f)
        if to_score:
            posterior[to_score] = self._model(vocab).score(features).posterior[:, :-1]
        return softmax(np.log(np.maximum(posterior, 1e-300)) / self.temperature, axis=1)


__all__ = ["ShapePriorClassifier", "features_from_box"]
