"""Reconstruction on the real keyframe at a tiny resolution: outputs, resume, and bad input."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from ovrecon.errors import MissingFileError, RunDirectoryError  # noqa: E402
from ovrecon.splat import reconstruct as recon  # noqa: E402
from ovrecon.splat.ply import read_ply  # noqa: E402
from ovrecon.splat.reconstruct import NonFiniteLossError, ReconstructConfig, select_keyframes  # noqa: E402
from ovrecon.splat.supervision import build_gt_supervision  # noqa: E402

TINY = dict(render_width=24, nsweeps=1, checkpoint_every=1)


@pytest.fixture(scope="module")
def scene_and_labels(real_pkl, tmp_path_factory):
    from ovrecon.dataset import open_dataset

    ds = open_dataset(real_pkl)
    scene = ds.scene(ds.scenes()[0].name)
    labels = build_gt_supervision(scene, tmp_path_factory.mktemp("labels"), real_pkl)
    return scene, labels


def test_select_keyframes_by_ratio():
    assert select_keyframes(40, 0.1) == [0, 13, 26, 39]
    assert select_keyframes(3, 0.1) == [0]
    assert select_keyframes(5, 1.0) == [0, 1, 2, 3, 4]


def test_gt_supervision_layout(scene_and_labels):
    scene, labels = scene_and_labels
    token = scene.samples[0].token
    assert json.loads((labels / "manifest.json").read_text())["scene"] == scene.name
    from PIL import Image

    mask = np.asarray(Image.open(labels / "masks" / token / "CAM_FRONT.png"))
    assert mask.dtype == np.uint16 and mask.shape == (900, 1600) and mask.max() > 0
    with np.load(labels / "bev" / f"{token}.npz") as z:
        assert z["labels"].shape[1:] == (200, 200) and z["labels"].any()


@pytest.mark.slow
def test_reconstruct_writes_outputs_and_resumes(scene_and_labels, tmp_path):
    scene, labels = scene_and_labels
    config = ReconstructConfig(iters=2, **TINY)
    metrics = recon.reconstruct(scene, labels, tmp_path, config)
    for key in ("psnr", "bev_iou", "bev_mass_in_boxes"):
        assert metrics[key] is not None and np.isfinite(metrics[key]), key
    assert "depth_mae_m" in metrics  # None until some pixel reaches alpha > 0.5
    assert read_ply(tmp_path / "gaussians.ply").means.shape[0] == metrics["gaussians"]
    token = scene.samples[0].token
    assert (tmp_path / "renders" / f"{token}_CAM_FRONT_colour.png").is_file()
    assert (tmp_path / "renders" / f"{token}_bev_occupancy.png").is_file()
    assert torch.load(tmp_path / "checkpoints" / "last.pt", weights_only=False)["step"] == 2
    # the default PLY is the degree-3 layout, higher bands zero (BAGS fits colours only)
    cloud = read_ply(tmp_path / "gaussians.ply")
    assert cloud.sh_rest.shape == (metrics["gaussians"], 15, 3) and not cloud.sh_rest.any()
    # same config again: resumes at step 2 and runs nothing more
    again = recon.reconstruct(scene, labels, tmp_path, config)
    assert again["gaussians"] == metrics["gaussians"]
    # another PLY degree changes no optimisation: it resumes too and only rewrites the PLY
    degree0 = recon.reconstruct(scene, labels, tmp_path, ReconstructConfig(iters=2, sh_degree=0, **TINY))
    assert degree0["gaussians"] == metrics["gaussians"]
    cloud0 = read_ply(tmp_path / "gaussians.ply")
    assert cloud0.sh_rest.shape == (metrics["gaussians"], 0, 3)
    np.testing.assert_array_equal(cloud0.means, cloud.means)
    assert json.loads((tmp_path / "config.json").read_text())["sh_degree"] == 0


@pytest.mark.parametrize("value", [4, -1, True, "3"])
def test_sh_degree_must_be_0_to_3(value):
    from ovrecon.errors import ConfigError

    with pytest.raises(ConfigError, match=rf"^sh_degree: expected 0, 1, 2 or 3, got {value!r}$"):
        ReconstructConfig(sh_degree=value)


def test_labels_of_another_scene(scene_and_labels, tmp_path):
    scene, labels = scene_and_labels
    other = tmp_path / "other"
    other.mkdir()
    (other / "manifest.json").write_text(json.dumps({"scene": "scene-0103"}))
    with pytest.raises(RunDirectoryError, match="labels are for scene .scene-0103., not ." + re.escape(scene.name)):
        recon.reconstruct(scene, other, tmp_path / "out", ReconstructConfig(iters=1, **TINY))


def test_missing_mask(scene_and_labels, tmp_path):
    import shutil

    scene, labels = scene_and_labels
    broken = tmp_path / "labels"
    shutil.copytree(labels, broken)
    (broken / "masks" / scene.samples[0].token / "CAM_BACK.png").unlink()
    with pytest.raises(MissingFileError, match=r"CAM_BACK.png: instance mask not found"):
        recon.reconstruct(scene, broken, tmp_path / "out", ReconstructConfig(iters=1, **TINY))


@pytest.mark.slow
def test_nan_stops_and_keeps_last_good_checkpoint(scene_and_labels, tmp_path, monkeypatch):
    scene, labels = scene_and_labels
    real = recon._losses
    calls = {"n": 0}

    def poisoned(*args, **kwargs):
        terms = real(*args, **kwargs)
        calls["n"] += 1
        if calls["n"] == 3:
            terms["total"] = terms["total"] * float("nan")
        return terms

    monkeypatch.setattr(recon, "_losses", poisoned)
    with pytest.raises(NonFiniteLossError, match=r"^step 2: loss is nan .* last good checkpoint kept at .*last.pt$"):
        recon.reconstruct(scene, labels, tmp_path, ReconstructConfig(iters=5, **TINY))
    assert torch.load(tmp_path / "checkpoints" / "last.pt", weights_only=False)["step"] == 2
