"""The vocabulary: default classes and split, prompts, extras, YAML round trip, bad files."""

from __future__ import annotations

import numpy as np
import pytest

from ovrecon.dataset.model import DETECTION_CLASSES
from ovrecon.errors import ConfigError
from ovrecon.vocab import VILD_TEMPLATES, Vocabulary, format_prompt


def test_default_vocabulary_is_the_paper_split():
    vocab = Vocabulary.load()
    assert tuple(vocab.names) == DETECTION_CLASSES
    assert vocab.base == ["car", "trailer", "construction_vehicle", "bicycle", "pedestrian"]
    assert vocab.novel == ["truck", "bus", "motorcycle"]
    assert vocab.other == ["traffic_cone", "barrier"]
    mean, std = vocab.size_priors()
    assert mean.shape == std.shape == (10, 3)
    np.testing.assert_allclose(mean[vocab.index("car")], [1.95, 4.61, 1.72])
    assert (std > 0).all()


def test_vild_templates_and_prompts():
    assert len(VILD_TEMPLATES) == 63
    assert format_prompt("a photo of {article} {}.", "excavator") == "a photo of an excavator."
    assert VILD_TEMPLATES[8] == "This is a photo of {article} {}."  # ViLD's "This is" prefix
    assert format_prompt("There is the {} in the scene.", "bus") == "There is the bus in the scene."
    assert format_prompt("itap of my {}.", "car") == "itap of my car."
    vocab = Vocabulary.load()
    prompts = vocab.prompts("traffic_cone")
    assert len(prompts) == 63 * 3
    assert prompts[0] == "There is a traffic cone in the scene."
    assert "This is a photo of a road cone." in prompts


def test_extra_classes_from_builtin_table():
    vocab = Vocabulary.load(extra_classes=["stroller", "wheelchair", "car"])
    assert vocab.names[-2:] == ["stroller", "wheelchair"]
    assert len(vocab) == 12
    assert "stroller" in vocab.novel
    np.testing.assert_allclose(vocab.spec("wheelchair").size_mean, [0.68, 1.08, 1.30])


def test_unknown_extra_class_message():
    with pytest.raises(ConfigError, match=r"^--classes: unknown class 'hovercraft' \(built-in extras: animal, emergency_vehicle, "
                       r"personal_mobility, pushable_pullable, stroller, wheelchair\); define it with a size prior in a "
                       r"vocabulary file passed with --vocab$"):
        Vocabulary.load(extra_classes=["hovercraft"])


def test_yaml_round_trip(tmp_path):
    vocab = Vocabulary.load(extra_classes=["stroller"])
    path = tmp_path / "vocab.yaml"
    vocab.save(path)
    again = Vocabulary.load(path)
    assert again.to_dict() == vocab.to_dict()
    assert again.prompts("stroller") == vocab.prompts("stroller")


def test_file_defines_its_own_classes_and_extras(tmp_path):
    path = tmp_path / "custom.yaml"
    path.write_text(
        "templates: ['a {} on the road.', 'a photo of {article} {}.']\n"
        "classes:\n"
        "  - {name: car, split: base, size_prior: {mean: [1.9, 4.6, 1.7], std: [0.2, 0.4, 0.2]}}\n"
        "extras:\n"
        "  - {name: hovercraft, prompts: [hovercraft], size_prior: {mean: [3, 6, 2], std: [0.5, 1, 0.5]}}\n"
    )
    vocab = Vocabulary.load(path, extra_classes=["hovercraft", "stroller"])
    assert vocab.names == ["car", "hovercraft", "stroller"]
    assert vocab.prompts("car") == ["a car on the road.", "a photo of a car."]  # custom templates verbatim
    assert vocab.spec("hovercraft").split == "novel"
    assert vocab.to_dict()["templates"] == ["a {} on the road.", "a photo of {article} {}."]


@pytest.mark.parametrize("text, message", [
    ("classes: [\n  - name: car\n", r"invalid YAML at line \d+"),
    ("- just\n- a list\n", r"expected a mapping with 'classes', got list"),
    ("classes: []\n", r"classes: expected a non-empty list of classes"),
    ("classes:\n  - {name: car, split: base}\n", r"classes\[0\] \(car\): size_prior: expected \{mean: \[w, l, h\], std: \[w, l, h\]\} in metres"),
    ("classes:\n  - {name: car, split: seen, size_prior: {mean: [1, 1, 1], std: [1, 1, 1]}}\n",
     r"classes\[0\] \(car\): split: expected one of base, novel, other, got 'seen'"),
    ("classes:\n  - {name: car, size_prior: {mean: [1, 1], std: [1, 1, 1]}}\n",
     r"classes\[0\] \(car\): size_prior\.mean: expected 3 positive numbers \(w, l, h\), got \[1, 1\]"),
    ("classes:\n  - {name: car, size_prior: {mean: [1, 1, 1], std: [1, 0, 1]}}\n",
     r"classes\[0\] \(car\): size_prior\.std: expected 3 positive numbers"),
    ("classes:\n  - {name: a, size_prior: {mean: [1, 1, 1], std: [1, 1, 1]}}\n  - {name: a, size_prior: {mean: [1, 1, 1], std: [1, 1, 1]}}\n",
     r"classes\[1\] \(a\): duplicate class name"),
    ("templates: fancy\nclasses:\n  - {name: a, size_prior: {mean: [1, 1, 1], std: [1, 1, 1]}}\n",
     r"templates: unknown set 'fancy' \(choose from vild, single or give a list\)"),
    ("templates: ['no slot']\nclasses:\n  - {name: a, size_prior: {mean: [1, 1, 1], std: [1, 1, 1]}}\n",
     r"templates\[0\]: expected a string with exactly one '\{\}', got 'no slot'"),
    ("colour: red\nclasses: []\n", r"unknown key\(s\) colour"),
])
def test_bad_files_name_the_file(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=f"^{tmp_path / 'bad.yaml'}: {message}".replace(".yaml", r"\.yaml")):
        Vocabulary.load(path)


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match=r"nope\.yaml: cannot read vocabulary file \(No such file or directory\)"):
        Vocabulary.load(tmp_path / "nope.yaml")


def test_unknown_class_lookup():
    with pytest.raises(ConfigError, match=r"class 'tram': not in the vocabulary \(car, truck"):
        Vocabulary.load().prompts("tram")
