"""Student and distill configs are typed and bounded before any module is built (checkpoints are data)."""

from __future__ import annotations

import pytest

from ovrecon.distill.student import StudentConfig
from ovrecon.distill.train import DistillConfig, checkpoint_config
from ovrecon.errors import ConfigError, CorruptFileError


@pytest.mark.parametrize("field, value, words", [
    ("depth_bins", 10_000_000, "depth_bins: expected 2..256, got 10000000"),
    ("image_height", "224", "image_height: expected an integer, got '224'"),
    ("decoder_channels", 10**6, "decoder_channels: expected 1..1024"),
    ("embed_dim", True, "embed_dim: expected an integer, got True"),
    ("depth_max", float("inf"), "depth_max: expected a finite number"),
    ("logit_scale", 0.0, "logit_scale must lie in (0, 1e4]"),
    ("bev_resolution", 0.0, "BEV grid"),
    ("backbone", 3, "backbone: expected 'residual', 'tiny' or a model folder"),
])
def test_student_config_bounds(field, value, words):
    with pytest.raises(ConfigError) as info:
        StudentConfig(**{field: value})
    assert words in str(info.value)


def test_a_checkpoint_config_error_names_the_file():
    config = DistillConfig().to_dict()
    config["student"]["depth_bins"] = 10**7
    with pytest.raises(CorruptFileError, match=r"^ckpt.pt: config: depth_bins: expected 2..256"):
        checkpoint_config("ckpt.pt", {"config": config})
    for bad in ({"iters": "300"}, {"weights": [1, 2]}, {"student": 5}, {"lr": float("nan")}):
        with pytest.raises(CorruptFileError, match="^ckpt.pt: config: "):
            checkpoint_config("ckpt.pt", {"config": {**DistillConfig().to_dict(), **bad}})
    with pytest.raises(CorruptFileError, match="expected a mapping, got list"):
        checkpoint_config("ckpt.pt", {"config": [1]})
