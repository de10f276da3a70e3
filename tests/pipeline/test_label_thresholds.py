"""View thresholds that follow the image size, and the LiDAR rescue of thin masks."""

import numpy as np
import pytest

from ovrecon.pipeline.label import point_agreement
from ovrecon.pipeline.views import ViewConfig


def test_view_thresholds_scale_with_image_width():
    half = ViewConfig().scaled(800)
    assert half.cell_px == 4 and half.min_hull_px == pytest.approx(16.0)
    assert ViewConfig().scaled(1600) == ViewConfig()
    assert ViewConfig().scaled(100).cell_px == 2  # never below 2 px cells


def test_point_agreement_counts_projected_points_inside_the_mask():
    mask = np.zeros((10, 10), bool)
    mask[:, :5] = True
    uv = np.array([[1.5, 2.0], [3.2, 9.9], [7.0, 1.0], [9.9, 9.9]])
    assert point_agreement(uv, mask) == pytest.approx(0.5)
    assert point_agreement(None, mask) == 0.0
    assert point_agreement(np.zeros((0, 2)), mask) == 0.0


def test_occluded_min_points_must_be_positive_or_none():
    import pytest

    from ovrecon.errors import ConfigError
    from ovrecon.pipeline.config import LabelConfig

    with pytest.raises(ConfigError, match="occluded_min_points must be >= 1 or None, got 0"):
        LabelConfig(occluded_min_points=0)
    assert LabelConfig.from_dict({"occluded_min_points": None}).occluded_min_points is None
