"""Fixtures of the bad-input catalogue: a tiny dataset to break and a labeled run to break."""

from __future__ import annotations

from pathlib import Path

import pytest

from support.catalogue import DATA_SAMPLES, SCENE
from support.tiny_nuscenes import write_tiny_nuscenes


@pytest.fixture(scope="session")
def tiny_template(tmp_path_factory) -> Path:
    return write_tiny_nuscenes(tmp_path_factory.mktemp("reliability-tiny") / "data")


@pytest.fixture(scope="session")
def labeled_template(tmp_path_factory) -> Path:
    """data_samples' first keyframe labeled with the box segmenter (about a second)."""
    if not any(DATA_SAMPLES.glob("v1.0-*")):
        pytest.skip("data_samples/ holds no generated dataset yet")
    from ovrecon.dataset import open_dataset
    from ovrecon.pipeline.config import LabelConfig
    from ovrecon.pipeline.scene import label_scene

    out = tmp_path_factory.mktemp("reliability-run") / "run"
    label_scene(open_dataset(DATA_SAMPLES), SCENE, out, LabelConfig(segmenter="box"), samples="0")
    return out
