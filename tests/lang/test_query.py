"""LERF relevancy, and `ovrecon label --classifier clip` -> `reconstruct --language` -> `query` end to end on
data_samples with a tiny random CLIP (loaded through --clip-model like real weights)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

pytest.importorskip("transformers")
torch = pytest.importorskip("torch")

from ovrecon.cli.main import cli  # noqa: E402
from ovrecon.errors import ShapeError  # noqa: E402
from ovrecon.lang.query import CANONICAL_NEGATIVES, relevancy  # noqa: E402
from support.tiny_models import build_tiny_clip  # noqa: E402


def run(*args):
    return CliRunner().invoke(cli, list(map(str, args)))


def test_relevancy_is_lerf_min_over_pairwise_softmax():
    rng = np.random.default_rng(0)
    unit = lambda a: a / np.linalg.norm(a, axis=-1, keepdims=True)  # noqa: E731
    e, q, n = unit(rng.normal(size=(6, 5))), unit(rng.normal(size=5)), unit(rng.normal(size=(3, 5)))
    expected = [min(np.exp(10 * (r @ q)) / (np.exp(10 * (r @ q)) + np.exp(10 * (r @ m))) for m in n) for r in e]
    np.testing.assert_allclose(relevancy(e, q, n), expected, rtol=1e-12)
    # the query among the negatives caps relevancy at 0.5; a query equal to the embedding beats unrelated negatives
    assert relevancy(e, q, np.vstack([n, q])).max() <= 0.5 + 1e-12
    assert relevancy(q[None], q, -q[None])[0] == pytest.approx(1 / (1 + np.exp(-20)))
    with pytest.raises(ShapeError, match=r"^relevancy: expected embeddings \[N, D\], query \[D\], negatives \[M >= 1, D\]; "
                                         r"got \(6, 5\), \(5,\), \(0, 5\)$"):
        relevancy(e, q, np.zeros((0, 5)))


@pytest.fixture(scope="module")
def lang_recon(data_samples, tmp_path_factory):
    root = tmp_path_factory.mktemp("lang")
    clip = build_tiny_clip(root / "clip")
    labels = root / "run"
    result = run("label", "--dataroot", data_samples, "--out", labels, "--segmenter", "box", "--classifier", "clip",
                 "--clip-model", clip, "--samples", "0")
    assert result.exit_code == 0, result.output
    result = run("reconstruct", "synth-0001", "--dataroot", data_samples, "--labels", labels, "--language",
                 "--iters", "2", "--render-width", "24", "--out", root / "recon")
    assert result.exit_code == 0, result.output
    return clip, labels, root / "recon", json.loads(result.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_label_stores_one_unit_clip_embedding_per_kept_instance(lang_recon, data_samples):
    from ovrecon.classify.clip import ClipClassifier
    from ovrecon.labels import read_labeled_boxes
    from ovrecon.lang.embeddings import read_run_embeddings
    from ovrecon.vocab import Vocabulary

    clip, labels, _, _ = lang_recon
    (token, emb), = read_run_embeddings(labels).items()
    boxes = read_labeled_boxes(labels / "boxes" / f"{token}.json")[1]
    assert len(boxes) > 0 and emb.box_index.tolist() == list(range(len(boxes)))  # the box segmenter crops every one
    np.testing.assert_allclose(np.linalg.norm(emb.embedding, axis=1), 1.0, rtol=1e-5)
    np.testing.assert_allclose(emb.text_embedding, ClipClassifier(str(clip)).text_embeddings(Vocabulary.load()), atol=1e-6)
    assert emb.classes == tuple(Vocabulary.load().names)


@pytest.mark.slow
def test_reconstruct_language_writes_latents_and_autoencoder(lang_recon):
    from ovrecon.lang.autoencoder import load_autoencoder
    from ovrecon.splat.ply import read_ply

    clip, _, recon, metrics = lang_recon
    losses = metrics["final_losses"]
    assert np.isfinite(losses["lang"]) and np.isfinite(losses["bev_lang"]) and metrics["language_l1"] is not None
    assert 0 <= metrics["language_hit_rate_image"] <= 1 and 0 <= metrics["language_hit_rate_bev"] <= 1
    cloud = read_ply(recon / "gaussians.ply")
    assert cloud.lang.shape == (metrics["gaussians"], 3) and np.abs(cloud.lang).max() > 0  # the latents moved from 0
    model, config, extra = load_autoencoder(recon / "lang" / "autoencoder.pt")
    assert model.dim == 16 and config.latent_dim == 3 and extra["text_model"] == str(clip)
    assert np.load(recon / "lang" / "objects.npy").sum() == metrics["object_gaussians"]


@pytest.mark.slow
def test_query_writes_heat_maps_and_the_bev_mask(lang_recon, tmp_path):
    from PIL import Image

    _, _, recon, _ = lang_recon
    result = run("query", recon, "a car", "--out", tmp_path / "q", "--threshold", "0.4")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["negatives"] == list(CANONICAL_NEGATIVES) and summary["camera"] == "CAM_FRONT"
    with np.load(tmp_path / "q" / "bev_mask.npz") as z:
        mask, rel = z["mask"], z["relevancy"]
        assert mask.shape == rel.shape == (200, 200) and str(z["query"]) == "a car"
        np.testing.assert_array_equal(mask, rel > 0.4)
    assert summary["bev_cells"] == int(mask.sum()) and 0 < rel.max() < 1
    cam = json.loads((recon / "lang" / "scene.json").read_text())["cameras"][0]
    assert np.asarray(Image.open(tmp_path / "q" / "CAM_FRONT_relevancy.png")).shape == (cam["height"], cam["width"], 3)
    assert np.asarray(Image.open(tmp_path / "q" / "bev_relevancy.png")).shape == (200, 200, 3)
    # A query that is one of the negatives can at best tie with it: relevancy <= 0.5 everywhere, no cell passes 0.5.
    tie = run("query", recon, "object", "--out", tmp_path / "tie", "--camera", "CAM_BACK", "--width", "32")
    assert tie.exit_code == 0, tie.output
    assert json.loads(tie.stdout)["bev_cells"] == 0 and json.loads(tie.stdout)["bev_max_relevancy"] <= 0.5 + 1e-9
    default = run("query", recon, "a red bus!")
    assert default.exit_code == 0 and (recon / "queries" / "a_red_bus" / "bev_mask.npz").is_file()


@pytest.mark.slow
def test_query_and_reconstruct_errors(lang_recon, data_samples, tmp_path):
    _, labels, recon, _ = lang_recon
    result = run("query", labels, "a car", "--out", tmp_path / "q")
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert "autoencoder.pt: language autoencoder not found (reconstruct with --language writes it)" in result.stderr
    result = run("query", recon, "a car", "--camera", "CAM_NOPE", "--out", tmp_path / "q")
    assert result.exit_code == 1 and "--camera CAM_NOPE: not a camera of the reconstruction (CAM_FRONT" in result.stderr
    assert run("query", recon, "  ").exit_code == 2
    plain = tmp_path / "plain"
    shutil.copytree(labels, plain, ignore=shutil.ignore_patterns("embeddings"))
    result = run("reconstruct", "synth-0001", "--dataroot", data_samples, "--labels", plain, "--language", "--iters", "1",
                 "--render-width", "24", "--out", tmp_path / "r")
    assert result.exit_code == 1 and "embeddings: no instance embeddings; label the scene with --classifier clip" \
        in result.stderr


def test_viewer_colours_the_gaussians_by_a_query(lang_recon):
    """`ovrecon view --language`: each Gaussian's decoded latent scored against the text (ovrecon.viz.viewer)."""
    pytest.importorskip("viser")
    from ovrecon.splat.ply import read_ply
    from ovrecon.viz.viewer import Viewer, gaussian_relevancy, load_scene

    clip, labels, recon, _ = lang_recon
    scores = gaussian_relevancy(recon, "a car", text_model=str(clip))
    assert scores.shape == (len(read_ply(recon / "gaussians.ply")),) and 0 <= scores.min() <= scores.max() <= 1
    scene = load_scene(labels, recon=recon, language="a car", text_model=str(clip))
    np.testing.assert_allclose(scene.relevancy, scores)
    viewer = Viewer(scene, "127.0.0.1", 0)
    try:
        assert {"/gaussians", "/relevancy"} <= set(viewer.nodes)
        viewer.show_relevancy.value = True
        viewer.show_keyframe(0)
        assert viewer.nodes["/relevancy"].visible and not viewer.nodes["/gaussians"].visible
    finally:
        viewer.stop()
