"""GrabCut and box masks on synthetic images with known objects."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic_scenes import iou, lidar_like_points, loose_hull, object_scene

from ovrecon.segment import BoxPrompt, box_mask, get_segmenter, polygon_mask

CENTRE, AXES = (200, 120), (80, 50)


@pytest.fixture(scope="module")
def scene():
    image, truth = object_scene(centre=CENTRE, axes=AXES)
    hull = loose_hull(CENTRE, AXES)
    box = tuple(float(x) for x in (*hull.min(0), *hull.max(0)))
    fg, bg = lidar_like_points(truth, box)
    return image, truth, hull, box, fg, bg


def test_grabcut_recovers_object_from_hull(scene):
    image, truth, hull, box, _, _ = scene
    result = get_segmenter("grabcut").segment(image, [BoxPrompt(box, hull=hull)])[0]
    assert result.mask.shape == truth.shape and result.mask.dtype == bool
    assert iou(result.mask, truth) > 0.9
    # The hull alone (the box backend) is a much looser fit.
    assert iou(polygon_mask(hull, 400, 225), truth) < 0.8


def test_grabcut_with_lidar_points(scene):
    image, truth, hull, box, fg, bg = scene
    result = get_segmenter("grabcut", iterations=3).segment(image, [BoxPrompt(box, hull, fg, bg)])[0]
    assert iou(result.mask, truth) > 0.9
    # Sure-foreground points end up in the mask, sure-background points outside it.
    assert result.mask[fg[:, 1].astype(int), fg[:, 0].astype(int)].all()
    assert not result.mask[bg[:, 1].astype(int), bg[:, 0].astype(int)].any()
    assert 0.0 <= result.score <= 1.0


def test_grabcut_box_only_prompt(scene):
    image, truth, _, box, _, _ = scene
    result = get_segmenter("grabcut").segment(image, [BoxPrompt(box)])[0]
    assert iou(result.mask, truth) > 0.85


def test_grabcut_mask_stays_in_box_and_is_deterministic(scene):
    image, _, hull, box, _, _ = scene
    seg = get_segmenter("grabcut")
    small_box = (150.0, 80.0, 240.0, 150.0)  # cuts through the object
    first = seg.segment(image, [BoxPrompt(small_box, hull=hull), BoxPrompt(box, hull=hull)])
    second = seg.segment(image, [BoxPrompt(small_box, hull=hull), BoxPrompt(box, hull=hull)])
    assert not (first[0].mask & ~box_mask(small_box, 400, 225)).any()
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a.mask, b.mask)
        assert a.score == b.score
    # Batched per image = one by one.
    alone = seg.segment(image, [BoxPrompt(box, hull=hull)])[0]
    np.testing.assert_array_equal(alone.mask, first[1].mask)


def test_grabcut_downscales_large_crops():
    image, truth = object_scene(height=900, width=1600, centre=(800, 450), axes=(400, 250))
    hull = loose_hull((800, 450), (400, 250))
    box = tuple(float(x) for x in (*hull.min(0), *hull.max(0)))
    result = get_segmenter("grabcut", max_side=200).segment(image, [BoxPrompt(box, hull=hull)])[0]
    assert iou(result.mask, truth) > 0.85


def test_grabcut_tiny_box_falls_back_to_prior():
    image, _ = object_scene()
    result = get_segmenter("grabcut").segment(image, [BoxPrompt((10.0, 10.0, 13.0, 30.0))])[0]
    np.testing.assert_array_equal(result.mask, box_mask((10.0, 10.0, 13.0, 30.0), 400, 225))
    assert result.score == 1.0


def test_grabcut_box_covering_whole_image():
    image, truth = object_scene(height=60, width=80, centre=(40, 30), axes=(20, 12))
    result = get_segmenter("grabcut").segment(image, [BoxPrompt((0.0, 0.0, 80.0, 60.0))])[0]
    assert result.mask.shape == (60, 80)


def test_box_segmenter_is_the_clipped_hull(scene):
    image, truth, hull, box, _, _ = scene
    result = get_segmenter("box").segment(image, [BoxPrompt(box, hull=hull)])[0]
    np.testing.assert_array_equal(result.mask, polygon_mask(hull, 400, 225) & box_mask(box, 400, 225))
    assert result.score == 1.0
    no_hull = get_segmenter("box").segment(image, [BoxPrompt((10.5, 20.5, 30.5, 25.5))])[0]
    assert no_hull.area == 20 * 5
