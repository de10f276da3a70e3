"""A three-scene synthetic dataset whose third scene has a truncated LiDAR file, and its local multi-scene run."""

from __future__ import annotations

from pathlib import Path

import pytest

from support.scale_runs import CORRUPT_SCENE


@pytest.fixture(scope="session")
def three_scenes(tmp_path_factory) -> Path:
    """synth seed 7: three scenes of two keyframes at 192x108, one sweep; synth-0003's second LiDAR keyframe truncated."""
    from ovrecon.dataset import open_dataset
    from ovrecon.synth import SynthConfig, generate_dataset

    root = tmp_path_factory.mktemp("scale-data") / "data"
    generate_dataset(root, SynthConfig(scenes=3, samples=2, sweeps=1, image_width=192, image_height=108, seed=7,
                                       threads=1), show_progress=False)
    lidar = open_dataset(root).scene(CORRUPT_SCENE).samples[1].lidar.path
    data = lidar.read_bytes()
    lidar.write_bytes(data[: len(data) // 2 + 3])  # not a whole number of points
    return root


@pytest.fixture(scope="session")
def local_root(three_scenes, tmp_path_factory):
    """``ovrecon label --scenes all --jobs 2`` (local engine, box segmenter) of the three scenes: (ROOT, CLI result)."""
    from click.testing import CliRunner

    from ovrecon.cli.main import cli

    root = tmp_path_factory.mktemp("scale-local") / "root"
    result = CliRunner().invoke(cli, ["label", "--dataroot", str(three_scenes), "--scenes", "all", "--jobs", "2",
                                      "--out", str(root), "--segmenter", "box"])
    return root, result
