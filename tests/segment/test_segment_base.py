"""The segmentation interface: pixel conventions, prompt validation, registry errors."""

from __future__ import annotations

import numpy as np
import pytest

from ovrecon.errors import ConfigError, InvalidValueError, ShapeError
from ovrecon.segment import SEGMENTERS, BoxPrompt, box_mask, get_segmenter, polygon_mask
from ovrecon.segment.base import check_prompts, pixel_range


def test_pixel_range_uses_pixel_centres():
    assert pixel_range(0.5, 2.5) == (0, 2)  # centres 0.5, 1.5
    assert pixel_range(0.6, 2.5) == (1, 2)
    assert pixel_range(0.0, 3.0) == (0, 3)


def test_box_mask_convention():
    mask = box_mask((0.5, 0.5, 2.5, 1.5), width=4, height=3)
    expected = np.zeros((3, 4), bool)
    expected[0, 0:2] = True
    np.testing.assert_array_equal(mask, expected)


def test_polygon_mask_matches_point_in_polygon_reference():
    from matplotlib.path import Path

    rng = np.random.default_rng(3)
    angles = np.sort(rng.uniform(0, 2 * np.pi, 9))
    poly = np.stack([60 + 40 * np.cos(angles), 45 + 30 * np.sin(angles)], 1)
    mask = polygon_mask(poly, 120, 90)
    rows, cols = np.mgrid[0:90, 0:120]
    centres = np.stack([cols.ravel() + 0.5, rows.ravel() + 0.5], 1)
    reference = Path(poly).contains_points(centres).reshape(90, 120)
    np.testing.assert_array_equal(mask, reference)


def test_polygon_mask_non_convex_and_offset():
    from matplotlib.path import Path

    # A "U" shape, drawn into a crop at offset (5, 3) and scale 2.
    poly = np.array([[10, 10], [40, 10], [40, 40], [30, 40], [30, 20], [20, 20], [20, 40], [10, 40]], float)
    mask = polygon_mask(poly, 80, 80, offset=(5, 3), scale=2.0)
    rows, cols = np.mgrid[0:80, 0:80]
    centres = np.stack([cols.ravel() + 0.5, rows.ravel() + 0.5], 1)
    reference = Path((poly - [5, 3]) * 2.0).contains_points(centres).reshape(80, 80)
    np.testing.assert_array_equal(mask, reference)
    assert not mask[45, 40]  # the notch of the U is empty


def test_degenerate_polygon_gives_empty_mask():
    assert not polygon_mask(np.array([[1.0, 1.0], [5.0, 5.0]]), 10, 10).any()


def test_prompt_validation_messages():
    with pytest.raises(InvalidValueError, match=r"prompts\[0\]\.box_xyxy: empty box \(needs u1 > u0 and v1 > v0\), got \(10\.0, 10\.0, 10\.0, 20\.0\)"):
        check_prompts([BoxPrompt((10, 10, 10, 20))], 100, 50)
    with pytest.raises(InvalidValueError, match=r"prompts\[1\]\.box_xyxy: \(120\.0, 10\.0, 150\.0, 20\.0\) covers no pixel centre of the 100x50 image"):
        check_prompts([BoxPrompt((1, 1, 5, 5)), BoxPrompt((120, 10, 150, 20))], 100, 50)
    with pytest.raises(InvalidValueError, match=r"prompts\[0\]: expected a BoxPrompt, got tuple"):
        check_prompts([(1, 2, 3, 4)], 100, 50)
    # Partly outside: clipped to the image.
    assert check_prompts([BoxPrompt((-10, -5, 30, 80))], 100, 50) == [(0.0, 0.0, 30.0, 50.0)]


def test_box_prompt_validates_arrays():
    with pytest.raises(ShapeError, match=r"hull: expected shape \(N, 2\), got \(4, 3\)"):
        BoxPrompt((0, 0, 1, 1), hull=np.zeros((4, 3)))
    with pytest.raises(InvalidValueError, match=r"box_xyxy: 1 non-finite value"):
        BoxPrompt((0, 0, np.nan, 1))


@pytest.mark.parametrize("name", SEGMENTERS[:1] + SEGMENTERS[2:])
def test_bad_images(name):
    seg = get_segmenter(name)
    prompt = [BoxPrompt((1, 1, 5, 5))]
    with pytest.raises(InvalidValueError, match=r"image: expected dtype uint8 \(RGB 0\.\.255\), got float32"):
        seg.segment(np.zeros((10, 10, 3), np.float32), prompt)
    with pytest.raises(ShapeError, match=r"image: expected shape \(N, N, 3\), got \(10, 10\)"):
        seg.segment(np.zeros((10, 10), np.uint8), prompt)
    assert seg.segment(np.zeros((10, 10, 3), np.uint8), []) == []


def test_registry_errors():
    with pytest.raises(ConfigError, match=r"segmenter 'magic': unknown backend \(choose from grabcut, sam, box\)"):
        get_segmenter("magic")
    with pytest.raises(ConfigError, match=r"segmenter 'grabcut': unknown option\(s\) iters \(it takes: box_margin, context, iterations, max_side, min_side, point_radius\)"):
        get_segmenter("grabcut", iters=3)
    with pytest.raises(ConfigError, match=r"segmenter 'box': unknown option\(s\) iterations \(it takes: no options\)"):
        get_segmenter("box", iterations=3)
    with pytest.raises(InvalidValueError, match=r"grabcut: iterations must be >= 1, got 0"):
        get_segmenter("grabcut", iterations=0)
