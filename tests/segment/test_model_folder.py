"""A model folder of another kind (a CLIP folder as --sam-model) is refused from its config.json, in one line."""

from __future__ import annotations

import json

import pytest

from ovrecon.errors import ConfigError
from ovrecon.segment.hf import check_model_folder

transformers = pytest.importorskip("transformers")


def test_model_type_must_match(tmp_path):
    (tmp_path / "config.json").write_text(json.dumps({"model_type": "clip"}))
    check_model_folder(tmp_path, transformers.CLIPModel, "--clip-model")
    with pytest.raises(ConfigError, match=r"--sam-model .*: cannot load this directory: a 'clip' model folder, "
                                          r"not a 'sam' one$"):
        check_model_folder(tmp_path, transformers.SamModel, "--sam-model")
    check_model_folder(tmp_path, transformers.AutoModel, "--text-model")  # Auto classes take any type


@pytest.mark.parametrize("content, words", [
    (None, "no config.json"),
    ("{not json", "unreadable config.json"),
    ("[1, 2]", "names no model_type"),
])
def test_not_a_model_folder(tmp_path, content, words):
    if content is not None:
        (tmp_path / "config.json").write_text(content)
    with pytest.raises(ConfigError, match=words):
        check_model_folder(tmp_path, transformers.SamModel, "--sam-model")
