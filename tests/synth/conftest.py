"""A small synthetic dataset shared by the synth tests (1 scene, 2 keyframes, 2 sweeps, 160x90)."""

from __future__ import annotations

import pytest

from ovrecon.synth import SynthConfig, generate_dataset

SMALL = SynthConfig(scenes=1, samples=2, sweeps=2, image_width=160, image_height=90, seed=7, threads=1)


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory):
    """Return (root, config) of a generated dataset."""
    root = tmp_path_factory.mktemp("synth") / "small"
    generate_dataset(root, SMALL, show_progress=False)
    return root, SMALL
