"""SAM end to end with a tiny randomly initialised model loaded through the user-facing `model=PATH`."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("transformers")

from ovrecon.errors import ConfigError  # noqa: E402
from ovrecon.segment import BoxPrompt, box_mask, get_segmenter  # noqa: E402
from support.tiny_models import SAM_SIZE, build_tiny_sam  # noqa: E402

SIZE = SAM_SIZE


@pytest.fixture(scope="module")
def tiny_sam(tmp_path_factory):
    return build_tiny_sam(tmp_path_factory.mktemp("tiny-sam"), SIZE)


@pytest.fixture(scope="module")
def image():
    rng = np.random.default_rng(0)
    return rng.integers(0, 256, (90, 160, 3), dtype=np.uint8)


PROMPTS = [
    BoxPrompt((10, 10, 50, 60)),
    BoxPrompt((60, 20, 150, 80), hull=np.array([[60, 50], [100, 20], [150, 50], [100, 80]], float)),
    BoxPrompt((-20, 30, 40, 120), fg_points=np.array([[20.0, 60.0], [25.0, 70.0]]),
              bg_points=np.array([[5.0, 40.0]])),
]


def test_sam_masks_shapes_scores_and_boxes(tiny_sam, image):
    seg = get_segmenter("sam", model=str(tiny_sam), device="cpu")
    results = seg.segment(image, PROMPTS)
    assert len(results) == len(PROMPTS)
    for prompt, result in zip(PROMPTS, results):
        assert result.mask.shape == (90, 160) and result.mask.dtype == bool
        assert 0.0 <= result.score <= 1.0
        clipped = tuple(np.clip(prompt.box_xyxy, 0, [160, 90, 160, 90]))
        assert not (result.mask & ~box_mask(clipped, 160, 90)).any()
    assert seg.config() == {"name": "sam", "model": str(tiny_sam), "device": "cpu", "max_points": 0,
                            "box_batch": 64, "multimask": True}


def test_sam_deterministic_and_batching_equals_one_by_one(tiny_sam, image):
    batched = get_segmenter("sam", model=str(tiny_sam), device="cpu").segment(image, PROMPTS)
    again = get_segmenter("sam", model=str(tiny_sam), device="cpu").segment(image, PROMPTS)
    one = get_segmenter("sam", model=str(tiny_sam), device="cpu", box_batch=1)
    single = [one.segment(image, [p])[0] for p in PROMPTS]
    for a, b, c in zip(batched, again, single):
        np.testing.assert_array_equal(a.mask, b.mask)
        assert a.score == b.score
        assert np.count_nonzero(a.mask != c.mask) <= 2  # float summation order only
        assert abs(a.score - c.score) < 1e-5


def test_sam_point_prompts(tiny_sam, image):
    seg = get_segmenter("sam", model=str(tiny_sam), device="cpu", max_points=2)
    results = seg.segment(image, PROMPTS)
    assert [r.mask.shape for r in results] == [(90, 160)] * 3
    points, labels = seg._point_prompts(PROMPTS, np.array([0.4, 0.4]))
    assert tuple(points.shape) == (1, 3, 3, 2)
    np.testing.assert_array_equal(labels[0].numpy(), [[-10, -10, -10], [-10, -10, -10], [1, 1, 0]])
    np.testing.assert_allclose(points[0, 2].numpy(), [[8.0, 24.0], [10.0, 28.0], [2.0, 16.0]])


def test_sam_missing_model_messages(tmp_path):
    with pytest.raises(ConfigError, match=r"--sam-model .*/nowhere: no such model directory"):
        get_segmenter("sam", model=str(tmp_path / "nowhere"))
    with pytest.raises(ConfigError, match=r"--sam-model nobody/no-such-sam: cannot load this model id \(not a directory, looked up in the Hugging Face cache only\)"):
        get_segmenter("sam", model="nobody/no-such-sam")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match=r"--sam-model .*/empty: cannot load this directory"):
        get_segmenter("sam", model=str(tmp_path / "empty"))
