"""CLIP end to end with a tiny randomly initialised model loaded through the user-facing `model=PATH`."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("transformers")

from ovrecon.classify import CombinedClassifier, CropItem, get_classifier, run_pipelined  # noqa: E402
from ovrecon.classify.size_prior import SizePriorClassifier  # noqa: E402
from ovrecon.errors import ConfigError  # noqa: E402
from ovrecon.geometry import Box3D  # noqa: E402
from ovrecon.vocab import Vocabulary  # noqa: E402
from support.tiny_models import build_tiny_clip  # noqa: E402


@pytest.fixture(scope="module")
def tiny_clip(tmp_path_factory):
    return build_tiny_clip(tmp_path_factory.mktemp("tiny-clip"))


@pytest.fixture(scope="module")
def vocab():
    # Fewer templates keep the tiny test fast; the full ViLD set goes through the same code.
    return Vocabulary.from_dict(dict(Vocabulary.load().to_dict(), templates=["a photo of {article} {}.", "There is the {} in the scene."]))


@pytest.fixture(scope="module")
def clip(tiny_clip):
    return get_classifier("clip", model=str(tiny_clip), device="cpu", batch_size=4)


def make_items(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    items = []
    for k in range(n):
        h, w = rng.integers(20, 80, 2)
        crop = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        items.append(CropItem(Box3D.from_yaw([10.0, k, 0.0], [1.9, 4.5, 1.6], 0.0, "ego"), crop=crop, key=k))
    return items


def test_scores_shape_probabilities_and_determinism(clip, vocab):
    items = make_items(6)
    scores = clip.classify(items, vocab)
    assert scores.shape == (6, len(vocab))
    np.testing.assert_allclose(scores.sum(1), 1.0, atol=1e-9)
    assert (scores >= 0).all()
    np.testing.assert_array_equal(scores, clip.classify(items, vocab))


def test_batching_equals_one_by_one(clip, tiny_clip, vocab):
    items = make_items(7)
    batched = clip.classify(items, vocab)
    one = get_classifier("clip", model=str(tiny_clip), device="cpu", batch_size=1)
    single = np.concatenate([one.classify([it], vocab) for it in items])
    np.testing.assert_allclose(batched, single, atol=1e-5)


def test_text_ensemble_matches_manual_mean(clip, vocab):
    import torch

    text = clip.text_embeddings(vocab)
    assert text.shape == (len(vocab), 16)
    np.testing.assert_allclose(np.linalg.norm(text, axis=1), 1.0, atol=1e-5)
    assert clip.text_embeddings(vocab) is text  # cached per vocabulary
    prompts = vocab.prompts("truck")
    assert len(prompts) == len(vocab.spec("truck").prompts) * 2
    with torch.no_grad():
        tokens = clip.processor.tokenizer(prompts, padding=True, return_tensors="pt")
        out = clip.model.get_text_features(**tokens)
        emb = (out if isinstance(out, torch.Tensor) else out.pooler_output).numpy()
    emb /= np.linalg.norm(emb, axis=1, keepdims=True)
    mean = emb.mean(0)
    np.testing.assert_allclose(text[vocab.index("truck")], mean / np.linalg.norm(mean), atol=1e-5)


def test_scores_are_softmax_of_scaled_cosine(clip, vocab):
    items = make_items(3)
    img = clip.image_embeddings([it.crop for it in items])
    logits = clip.logit_scale * img @ clip.text_embeddings(vocab).T
    expected = np.exp(logits - logits.max(1, keepdims=True))
    expected /= expected.sum(1, keepdims=True)
    np.testing.assert_allclose(clip.classify(items, vocab), expected, atol=1e-5)


def test_items_without_crop_get_uniform_rows(clip, vocab):
    items = make_items(2)
    items.insert(1, CropItem(items[0].box))
    scores = clip.classify(items, vocab)
    np.testing.assert_allclose(scores[1], 1.0 / len(vocab))
    np.testing.assert_allclose(scores[[0, 2]], clip.classify([items[0], items[2]], vocab), atol=1e-9)


def test_combined_is_weighted_geometric_mean(clip, tiny_clip, vocab):
    items = make_items(4)
    combined = get_classifier("clip+size-prior", model=str(tiny_clip), device="cpu", weights={"clip": 0.5})
    assert isinstance(combined, CombinedClassifier) and combined.name == "clip+size-prior"
    got = combined.classify(items, vocab)
    p_clip, p_size = clip.classify(items, vocab), SizePriorClassifier().classify(items, vocab)
    expected = p_clip ** 0.5 * p_size
    expected /= expected.sum(1, keepdims=True)
    np.testing.assert_allclose(got, expected, atol=1e-6)
    # No crop: the clip row is uniform and the size prior decides alone.
    bare = [CropItem(it.box) for it in items]
    np.testing.assert_allclose(combined.classify(bare, vocab), SizePriorClassifier().classify(bare, vocab), atol=1e-9)


def test_pipelined_clip_equals_direct(clip, vocab):
    items = make_items(9)

    def produce():
        yield from items  # in the pipeline: segment, crop, yield

    scores = np.stack(run_pipelined(produce(), lambda batch: clip.classify(batch, vocab), batch_size=4))
    np.testing.assert_allclose(scores, clip.classify(items, vocab), atol=1e-5)


def test_registry_and_loading_errors(tmp_path):
    with pytest.raises(ConfigError, match=r"--clip-model .*/absent: no such model directory"):
        get_classifier("clip", model=str(tmp_path / "absent"))
    with pytest.raises(ConfigError, match=r"--clip-model nobody/no-clip: cannot load this model id"):
        get_classifier("clip", model="nobody/no-clip")
    with pytest.raises(ConfigError, match=r"classifier 'bert': unknown backend \(choose from shape-prior, size-prior, clip, clip\+shape-prior, clip\+size-prior\)"):
        get_classifier("bert")
    with pytest.raises(ConfigError, match=r"classifier 'size-prior': unknown option\(s\) model \(it takes: height_noise, height_weight, min_points, temperature\)"):
        get_classifier("size-prior", model="x")
    with pytest.raises(ConfigError, match=r"classifier 'size-prior': weights given for backend\(s\) not in it: clip"):
        get_classifier("size-prior", weights={"clip": 1.0})
    with pytest.raises(ConfigError, match=r"classifier 'size-prior\+size-prior': each backend may appear once"):
        get_classifier("size-prior+size-prior")
