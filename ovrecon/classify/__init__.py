"""Classification backends behind one interface (`Classifier`), their combination and registry.

    from ovrecon.classify import CropItem, get_classifier, make_masked_crop
    clf = get_classifier("clip+size-prior", model="/models/clip-vit-base-patch32")
    scores = clf.classify([CropItem(box_ego, crop=make_masked_crop(image, mask, bbox))], vocab)  # [N, C]

Names: "shape-prior" (default, no weights: LiDAR shape, visible extents as lower bounds,
class frequencies), "size-prior" (box size alone), "clip", and combinations joined by "+"
(weighted geometric mean; weights with ``weights={"clip": 1.0, "shape-prior": 0.5}``).
Options go to every backend whose constructor takes them; an option no backend takes is an error.
"""

from __future__ import annotations

from ovrecon.classify.base import Classifier, CropItem, softmax
from ovrecon.classify.combine import CombinedClassifier
from ovrecon.classify.crop import make_masked_crop
from ovrecon.classify.pipelined import run_pipelined
from ovrecon.config import constructor_keywords
from ovrecon.errors import ConfigError

CLASSIFIERS = ("shape-prior", "size-prior", "clip", "clip+shape-prior", "clip+size-prior")
DEFAULT_CLASSIFIER = "shape-prior"


def _backend_class(name: str):
    if name == "shape-prior":
        from ovrecon.classify.shape_prior import ShapePriorClassifier

        return ShapePriorClassifier
    if name == "size-prior":
        from ovrecon.classify.size_prior import SizePriorClassifier

        return SizePriorClassifier
    if name == "clip":
        from ovrecon.classify.clip import ClipClassifier

        return ClipClassifier
    raise ConfigError(f"classifier '{name}': unknown backend (choose from {', '.join(CLASSIFIERS)})")


def get_classifier(name: str = DEFAULT_CLASSIFIER, weights: dict[str, float] | None = None, **options) -> Classifier:
    """Return the classifier `name` ("size-prior", "clip", or "a+b" combinations) built with `options`.

    Raises:
        ConfigError: for an unknown backend, an unknown option, or weights of backends not in `name`.
    """
    parts = [p.strip() for p in name.split("+")]
    if len(set(parts)) != len(parts) or not all(parts):
        raise ConfigError(f"classifier '{name}': each backend may appear once, joined by '+'")
    classes = [_backend_class(p) for p in parts]
    accepted = [constructor_keywords(c) for c in classes]
    unknown = sorted(set(options) - set().union(*accepted))
    if unknown:
        takes = ", ".join(sorted(set().union(*accepted))) or "no options"
        raise ConfigError(f"classifier '{name}': unknown option(s) {', '.join(unknown)} (it takes: {takes})")
    weights = dict(weights or {})
    stray = sorted(set(weights) - set(parts))
    if stray:
        raise ConfigError(f"classifier '{name}': weights given for backend(s) not in it: {', '.join(stray)}")
    backends = [cls(**{k: v for k, v in options.items() if k in acc}) for cls, acc in zip(classes, accepted)]
    if len(backends) == 1:
        return backends[0]
    return CombinedClassifier([(b, float(weights.get(p, 1.0))) for b, p in zip(backends, parts)])


__all__ = [
    "CLASSIFIERS", "Classifier", "CombinedClassifier", "CropItem", "DEFAULT_CLASSIFIER", "get_classifier",
    "make_masked_crop", "run_pipelined", "softmax",
]
