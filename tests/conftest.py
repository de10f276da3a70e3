"""Shared test setup: nothing written to $HOME, no hub access, paths of the real fixtures."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

_TMP = Path(tempfile.mkdtemp(prefix="ovrecon-tests-"))
os.environ.setdefault("MPLCONFIGDIR", str(_TMP / "mpl"))
os.environ.setdefault("TORCH_EXTENSIONS_DIR", str(_TMP / "torch_extensions"))
os.environ["HF_HUB_OFFLINE"] = "1"
os.environ["TRANSFORMERS_OFFLINE"] = "1"
os.environ.setdefault("HF_HOME", str(_TMP / "hf"))
os.environ["OVRECON_NO_PROGRESS"] = "1"
os.environ.setdefault("OMP_NUM_THREADS", "2")

REPO = Path(__file__).resolve().parents[1]
SHARED_FIXTURES = REPO.parent / "shared" / "fixtures"
REAL_KEYFRAME = SHARED_FIXTURES / "nuscenes-scene-0061-kf0"
REAL_PKL = REAL_KEYFRAME / "n015-2018-07-24-11-22-45+0800.pkl"
DATA_SAMPLES = REPO / "data_samples"


@pytest.fixture(scope="session")
def real_pkl() -> Path:
    """The real nuScenes keyframe's mmdet3d info pickle (skips where ../shared is absent)."""
    if not REAL_PKL.is_file():
        pytest.skip(f"real nuScenes fixture not found at {REAL_PKL} (../shared is absent in a fresh clone)")
    return REAL_PKL


@pytest.fixture(scope="session")
def v0_infos() -> Path:
    """The real scene-0103 / scene-0916 infos in the mmdet3d v0.x layout (skips where ../shared is absent)."""
    path = SHARED_FIXTURES / "nuscenes-scene-0103" / "nuscenes_infos_val.pkl"
    if not path.is_file():
        pytest.skip(f"real nuScenes fixture not found at {path} (../shared is absent in a fresh clone)")
    return path


@pytest.fixture(scope="session")
def data_samples() -> Path:
    """The bundled synthetic scene (skips until it has been generated)."""
    if not any(DATA_SAMPLES.glob("v1.0-*")):
        pytest.skip("data_samples/ holds no generated dataset yet")
    return DATA_SAMPLES
