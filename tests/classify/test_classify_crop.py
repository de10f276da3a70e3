"""make_masked_crop: square, object-centred, background filled, image borders handled."""

from __future__ import annotations

import numpy as np
import pytest

from ovrecon.classify import make_masked_crop
from ovrecon.classify.crop import GREY
from ovrecon.errors import InvalidValueError, ShapeError


def scene():
    image = np.zeros((50, 80, 3), np.uint8)
    image[:] = (10, 20, 30)
    mask = np.zeros((50, 80), bool)
    mask[20:30, 30:50] = True  # a 20 x 10 object
    image[mask] = (200, 100, 50)
    return image, mask


def test_square_centred_crop_with_grey_background():
    image, mask = scene()
    crop = make_masked_crop(image, mask, (30, 20, 50, 30), context=0.0, fill="grey")
    assert crop.shape == (20, 20, 3) and crop.dtype == np.uint8
    # Rows 5..14 hold the object (box centred vertically), the rest is grey.
    np.testing.assert_array_equal(crop[5:15], np.broadcast_to([200, 100, 50], (10, 20, 3)))
    np.testing.assert_array_equal(crop[:5], np.broadcast_to(GREY, (5, 20, 3)))
    np.testing.assert_array_equal(crop[15:], np.broadcast_to(GREY, (5, 20, 3)))


def test_context_and_mean_fill():
    image, mask = scene()
    crop = make_masked_crop(image, mask, (30, 20, 50, 30), context=0.25, fill="mean")
    assert crop.shape == (30, 30, 3)
    mean = np.round(image.reshape(-1, 3).mean(0)).astype(np.uint8)
    np.testing.assert_array_equal(crop[0, 0], mean)
    assert (crop == [200, 100, 50]).all(-1).sum() == 200


def test_crop_beyond_image_border_is_filled():
    image, mask = scene()
    mask[:] = False
    mask[0:10, 0:10] = True
    crop = make_masked_crop(image, mask, (-5, -5, 10, 10), context=0.0, fill=(1, 2, 3))
    assert crop.shape == (15, 15, 3)
    np.testing.assert_array_equal(crop[:5, :5], np.broadcast_to([1, 2, 3], (5, 5, 3)))
    np.testing.assert_array_equal(crop[5:, 5:], image[0:10, 0:10])


def test_bad_inputs():
    image, mask = scene()
    with pytest.raises(InvalidValueError, match=r"bbox: empty box \(needs u1 > u0 and v1 > v0\), got \(30, 20, 30, 30\)"):
        make_masked_crop(image, mask, (30, 20, 30, 30))
    with pytest.raises(ShapeError, match=r"mask: expected shape \(50, 80\), got \(10, 10\)"):
        make_masked_crop(image, mask[:10, :10], (30, 20, 50, 30))
    with pytest.raises(InvalidValueError, match=r"fill: expected 'mean', 'grey' or an RGB triple, got 'black'"):
        make_masked_crop(image, mask, (30, 20, 50, 30), fill="black")
    with pytest.raises(InvalidValueError, match=r"image: expected dtype uint8"):
        make_masked_crop(image.astype(float), mask, (30, 20, 50, 30))
