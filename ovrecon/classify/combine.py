"""Combining classifiers: a weighted geometric mean (log-linear pooling) of their probabilities."""

from __future__ import annotations

import numpy as np

from ovrecon.classify.base import Classifier, CropItem, check_items, softmax
from ovrecon.errors import InvalidValueError
from ovrecon.vocab import Vocabulary

_FLOOR = 1e-12  # a backend's zero probability vetoes a class only down to this


class CombinedClassifier(Classifier):
    """Scores proportional to prod_i p_i ** w_i over the backends, renormalised per row.

    A backend's uniform row (no evidence for that item) shifts every class equally and so
    leaves the combination to the others.
    """

    def __init__(self, backends: list[tuple[Classifier, float]]):
        backends = list(backends)
        if not backends:
            raise InvalidValueError("CombinedClassifier: needs at least one (backend, weight) pair")
        for k, pair in enumerate(backends):
            if not (isinstance(pair, tuple) and len(pair) == 2 and isinstance(pair[0], Classifier)):
                raise InvalidValueError(f"CombinedClassifier: backends[{k}] must be a (Classifier, weight) pair")
            if not np.isfinite(pair[1]) or pair[1] < 0:
                raise InvalidValueError(f"CombinedClassifier: backends[{k}] weight must be >= 0, got {pair[1]}")
        self.backends = [(b, float(w)) for b, w in backends]
        self.name = "+".join(b.name for b, _ in self.backends)

    def config(self) -> dict:
        return {"name": self.name, "backends": [dict(b.config(), weight=w) for b, w in self.backends]}

    def classify(self, items: list[CropItem], vocab: Vocabulary) -> np.ndarray:
        """Return the log-linear pool [N, C] of the backends' probabilities (rows sum to 1)."""
        items = check_items(items)
        total = np.zeros((len(items), len(vocab)))
        for backend, weight in self.backends:
            scores = np.asarray(backend.classify(items, vocab), dtype=np.float64)
            if scores.shape != total.shape:
                raise InvalidValueError(f"{backend.name}: returned scores of shape {scores.shape}, expected {total.shape}")
            total += weight * np.log(np.maximum(scores, _FLOOR))
        return softmax(total, axis=1)
