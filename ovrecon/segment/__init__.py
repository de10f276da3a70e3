"""Box-prompted segmentation backends behind one interface (`Segmenter`), and their registry.

    from ovrecon.segment import BoxPrompt, get_segmenter
    seg = get_segmenter("grabcut", iterations=2)          # or "sam" (model=...), "box"
    results = seg.segment(image_rgb_uint8, [BoxPrompt((u0, v0, u1, v1), hull=hull_uv)])

The heavy dependencies (cv2, torch, transformers) are imported when a backend is built.
"""

from __future__ import annotations

import inspect

from ovrecon.config import constructor_keywords
from ovrecon.errors import ConfigError
from ovrecon.segment.base import BoxPrompt, MaskResult, Segmenter, box_mask, polygon_mask

SEGMENTERS = ("grabcut", "sam", "box")
DEFAULT_SEGMENTER = "grabcut"


def _keywords(cls) -> set[str]:
    """Return the keyword options a backend's constructor takes."""
    params = inspect.signature(cls.__init__).parameters.values()
    return {p.name for p in params if p.name != "self" and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}


def _backend_class(name: str):
    if name == "grabcut":
        from ovrecon.segment.grabcut import GrabCutSegmenter

        return GrabCutSegmenter
    if name == "sam":
        from ovrecon.segment.sam import SamSegmenter

        return SamSegmenter
    if name == "box":
        from ovrecon.segment.box import BoxSegmenter

        return BoxSegmenter
    raise ConfigError(f"segmenter '{name}': unknown backend (choose from {', '.join(SEGMENTERS)})")


def get_segmenter(name: str = DEFAULT_SEGMENTER, **options) -> Segmenter:
    """Return the segmentation backend `name` built with `options` (its constructor's keywords).

    Raises:
        ConfigError: for an unknown backend or an option the backend does not take.
    """
    cls = _backend_class(name)
    accepted = _keywords(cls)
    unknown = sorted(set(options) - accepted)
    if unknown:
        takes = ", ".join(sorted(accepted)) or "no options"
        raise ConfigError(f"segmenter '{name}': unknown option(s) {', '.join(unknown)} (it takes: {takes})")
    return cls(**options)


__all__ = [
    "BoxPrompt", "DEFAULT_SEGMENTER", "MaskResult", "SEGMENTERS", "Segmenter", "box_mask", "get_segmenter",
    "polygon_mask",
]
