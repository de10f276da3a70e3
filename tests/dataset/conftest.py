import shutil
from pathlib import Path

import pytest

from support.tiny_nuscenes import write_tiny_nuscenes


@pytest.fixture(scope="session")
def _tiny_master(tmp_path_factory) -> Path:
    return write_tiny_nuscenes(tmp_path_factory.mktemp("tiny-master"))


@pytest.fixture
def tiny_root(_tiny_master, tmp_path) -> Path:
    """A fresh copy of the tiny nuScenes dataset that a test may modify."""
    root = tmp_path / "tiny"
    shutil.copytree(_tiny_master, root, ignore=shutil.ignore_patterns(".ovrecon-index"))
    return root


@pytest.fixture(scope="session")
def tiny_shared(_tiny_master) -> Path:
    """The tiny dataset, read-only by convention."""
    return _tiny_master
