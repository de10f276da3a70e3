"""The `size-prior` classifier: how likely a box's dimensions (and its LiDAR height profile) are per class."""

from __future__ import annotations

import numpy as np

from ovrecon.classify.base import Classifier, CropItem, check_items, softmax
from ovrecon.errors import InvalidValueError
from ovrecon.proposals.shape import gaussian_log_pdf
from ovrecon.vocab import Vocabulary


class SizePriorClassifier(Classifier):
    """Posterior of each class given the box size, under Gaussian (w, l, h) priors and a flat class prior.

    The size term is orientation-agnostic in the footprint: a box's (w, l) is compared with
    both (w, l) and (l, w) of the prior, as an equal mixture of the two orientations
    (proposal boxes fitted to LiDAR often swap width and length). With at least `min_points`
    LiDAR points in the box, a height-profile term adds the likelihood of the points' top
    above the box bottom (98th percentile of z minus the bottom) under the class's height
    prior widened by `height_noise` (sparse beams miss the very top). Scores are the softmax of
    the summed log-likelihoods, i.e. the posterior with equal class priors.

    Args:
        height_weight: weight of the height-profile term (0 disables it).
        height_noise: std (metres) added in quadrature to the prior height std for that term.
        min_points: fewest points for the height-profile term.
        temperature: divides the log-likelihoods before the softmax (> 1 softens the scores).
    """

    name = "size-prior"

    def __init__(self, height_weight: float = 1.0, height_noise: float = 0.15, min_points: int = 5,
                 temperature: float = 1.0):
        if height_weight < 0 or height_noise <= 0 or int(min_points) < 1 or temperature <= 0:
            raise InvalidValueError(
                "size-prior: needs height_weight >= 0, height_noise > 0, min_points >= 1, temperature > 0; got "
                f"{height_weight}, {height_noise}, {min_points}, {temperature}"
            )
        self.height_weight = float(height_weight)
        self.height_noise = float(height_noise)
        self.min_points = int(min_points)
        self.temperature = float(temperature)

    def config(self) -> dict:
        return {"name": self.name, "height_weight": self.height_weight, "height_noise": self.height_noise,
                "min_points": self.min_points, "temperature": self.temperature}

    def log_likelihoods(self, items: list[CropItem], vocab: Vocabulary) -> np.ndarray:
        """Return the summed log-likelihoods [N, C] of the size and height-profile terms."""
        items = check_items(items)
        mean, std = vocab.size_priors()  # [C, 3]
        if not items:
            return np.zeros((0, len(vocab)))
        wlh = np.stack([it.box.wlh for it in items])  # [N, 3]
        return self.size_log_likelihood(wlh, mean, std) + self.height_weight * self._height_term(items, mean, std)

    @staticmethod
    def size_log_likelihood(wlh: np.ndarray, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
        """Return log p(w, l, h | class) [N, C] for sizes [N, 3] under priors mean/std [C, 3]."""
        x = wlh[:, None, :]  # [N, 1, 3]
        swapped = x[..., [1, 0, 2]]
        as_is = gaussian_log_pdf(x, mean[None], std[None]).sum(-1)
        turned = gaussian_log_pdf(swapped, mean[None], std[None]).sum(-1)
        return np.logaddexp(as_is, turned) - np.log(2.0)

    def _height_term(self, items: list[CropItem], mean: np.ndarray, std: np.ndarray) -> np.ndarray:
        term = np.zeros((len(items), len(mean)))
        if self.height_weight == 0:
            return term
        sigma = np.sqrt(std[:, 2] ** 2 + self.height_noise ** 2)
        for n, item in enumerate(items):
            if item.points is None or len(item.points) < self.min_points:
                continue
            bottom = item.box.center[2] - item.box.wlh[2] / 2.0
            observed = float(np.percentile(item.points[:, 2], 98)) - bottom
            term[n] = gaussian_log_pdf(observed, mean[:, 2], sigma)
        return term

    def classify(self, items: list[CropItem], vocab: Vocabulary) -> np.ndarray:
        """Return the size-prior posterior [N, C] (rows sum to 1)."""
        return softmax(self.log_likelihoods(items, vocab) / self.temperature, axis=1)
