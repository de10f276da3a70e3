"""The open vocabulary: classes with prompt names, base/novel split, 3D size priors and prompt templates.

    vocab = Vocabulary.load()                                   # the ten nuScenes classes
    vocab = Vocabulary.load("my_vocab.yaml", extra_classes=["stroller", "wheelchair"])
    vocab.names, vocab.base, vocab.novel, vocab.prompts("car")  # -> ["There is a car in the scene.", ...]

Convention:
    Size priors are (w, l, h) in metres as nuScenes `wlh`: width across the heading, length
    along it, height. A class's `split` is "base" (seen when training the student), "novel"
    (evaluated as unseen) or "other" (labeled and rasterized, but in neither mean).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ovrecon.errors import ConfigError

DEFAULT_VOCAB_PATH = Path(__file__).resolve().parent / "data" / "vocab_default.yaml"
SPLITS = ("base", "novel", "other")

# ViLD's hand-crafted templates (Gu et al., "Open-vocabulary Object Detection via Vision and
# Language Knowledge Distillation", ICLR 2022; tensorflow/tpu models/official/detection/projects/vild),
# with its "This is ..." prefix on the templates that start with "a", "an" or "the" (VILD_TEMPLATES).
_VILD_RAW = (
    "There is {article} {} in the scene.", "There is the {} in the scene.",
    "a photo of {article} {} in the scene.", "a photo of the {} in the scene.", "a photo of one {} in the scene.",
    "itap of {article} {}.", "itap of my {}.", "itap of the {}.",
    "a photo of {article} {}.", "a photo of my {}.", "a photo of the {}.", "a photo of one {}.", "a photo of many {}.",
    "a good photo of {article} {}.", "a good photo of the {}.", "a bad photo of {article} {}.", "a bad photo of the {}.",
    "a photo of a nice {}.", "a photo of the nice {}.", "a photo of a cool {}.", "a photo of the cool {}.",
    "a photo of a weird {}.", "a photo of the weird {}.",
    "a photo of a small {}.", "a photo of the small {}.", "a photo of a large {}.", "a photo of the large {}.",
    "a photo of a clean {}.", "a photo of the clean {}.", "a photo of a dirty {}.", "a photo of the dirty {}.",
    "a bright photo of {article} {}.", "a bright photo of the {}.", "a dark photo of {article} {}.",
    "a dark photo of the {}.",
    "a photo of a hard to see {}.", "a photo of the hard to see {}.",
    "a low resolution photo of {article} {}.", "a low resolution photo of the {}.",
    "a cropped photo of {article} {}.", "a cropped photo of the {}.",
    "a close-up photo of {article} {}.", "a close-up photo of the {}.",
    "a jpeg corrupted photo of {article} {}.", "a jpeg corrupted photo of the {}.",
    "a blurry photo of {article} {}.", "a blurry photo of the {}.",
    "a pixelated photo of {article} {}.", "a pixelated photo of the {}.",
    "a black and white photo of the {}.", "a black and white photo of {article} {}.",
    "a plastic {}.", "the plastic {}.", "a toy {}.", "the toy {}.", "a plushie {}.", "the plushie {}.",
    "a cartoon {}.", "the cartoon {}.", "an embroidered {}.", "the embroidered {}.",
    "a painting of the {}.", "a painting of a {}.",
)
VILD_TEMPLATES = tuple("This is " + t if t.startswith(("a ", "an ", "the ")) else t for t in _VILD_RAW)
TEMPLATE_SETS = {"vild": VILD_TEMPLATES, "single": ("a photo of {article} {}.",)}


def _article(name: str) -> str:
    return "an" if name[:1].lower() in "aeiou" else "a"


def format_prompt(template: str, name: str) -> str:
    """Return `template` with "{}" replaced by `name` and "{article}" by "a" or "an"."""
    return template.replace("{article}", _article(name)).replace("{}", name)


@dataclass(frozen=True, eq=False)
class ClassSpec:
    """One class: its name, prompt names (synonyms), split and size prior (w, l, h mean and std, metres)."""

    name: str
    prompts: tuple[str, ...]
    split: str
    size_mean: np.ndarray  # [3] w, l, h
    size_std: np.ndarray  # [3]

    def to_dict(self) -> dict:
        return {
            "name": self.name, "split": self.split, "prompts": list(self.prompts),
            "size_prior": {"mean": [float(x) for x in self.size_mean], "std": [float(x) for x in self.size_std]},
        }


@dataclass(frozen=True, eq=False)
class Vocabulary:
    """An ordered set of classes (the column order of every score matrix) and the prompt templates."""

    classes: tuple[ClassSpec, ...]
    templates: tuple[str, ...] = VILD_TEMPLATES
    template_set: str | None = "vild"  # the named set `templates` came from, None for a custom list
    extras: tuple[ClassSpec, ...] = field(default=())  # classes available to add by name

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.classes]

    @property
    def base(self) -> list[str]:
        return [c.name for c in self.classes if c.split == "base"]

    @property
    def novel(self) -> list[str]:
        return [c.name for c in self.classes if c.split == "novel"]

    @property
    def other(self) -> list[str]:
        return [c.name for c in self.classes if c.split == "other"]

    def __len__(self) -> int:
        return len(self.classes)

    def index(self, name: str) -> int:
        """Return the column of class `name`."""
        for i, c in enumerate(self.classes):
            if c.name == name:
                return i
        raise ConfigError(f"class '{name}': not in the vocabulary ({', '.join(self.names)})")

    def spec(self, name: str) -> ClassSpec:
        return self.classes[self.index(name)]

    def prompts(self, name: str) -> list[str]:
        """Return the prompt texts of class `name`: every synonym in every template."""
        return [format_prompt(t, synonym) for synonym in self.spec(name).prompts for t in self.templates]

    def size_priors(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the size prior means [C, 3] and stds [C, 3] (w, l, h), in class order."""
        return (np.stack([c.size_mean for c in self.classes]), np.stack([c.size_std for c in self.classes]))

    def cache_key(self) -> tuple:
        """Return a hashable key that changes whenever any prompt text would change."""
        return (self.templates, tuple((c.name, c.prompts) for c in self.classes))

    def with_classes(self, names: list[str] | tuple[str, ...]) -> "Vocabulary":
        """Return the vocabulary with the extras `names` appended (names already present are kept once)."""
        added = list(self.classes)
        have = {c.name for c in added}
        extras = {c.name: c for c in self.extras}
        for name in names:
            name = name.strip()
            if not name or name in have:
                continue
            if name not in extras:
                known = ", ".join(sorted(extras)) or "none"
                raise ConfigError(
                    f"--classes: unknown class '{name}' (built-in extras: {known}); define it with a size prior "
                    f"in a vocabulary file passed with --vocab"
                )
            added.append(extras[name])
            have.add(name)
        return Vocabulary(tuple(added), self.templates, self.template_set, self.extras)

    def to_dict(self) -> dict:
        return {
            "version": 1,
            "templates": self.template_set if self.template_set else list(self.templates),
            "classes": [c.to_dict() for c in self.classes],
            "extras": [c.to_dict() for c in self.extras],
        }

    @classmethod
    def from_dict(cls, data: dict, source: str = "vocabulary") -> "Vocabulary":
        """Build a vocabulary from its dict form; errors name `source` (the file)."""
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: expected a mapping with 'classes', got {type(data).__name__}")
        unknown = sorted(set(data) - {"version", "templates", "classes", "extras"})
        if unknown:
            raise ConfigError(f"{source}: unknown key(s) {', '.join(unknown)} (expected version, templates, classes, extras)")
        if data.get("version", 1) != 1:
            raise ConfigError(f"{source}: unsupported version {data.get('version')!r} (expected 1)")
        templates, template_set = _parse_templates(data.get("templates", "vild"), source)
        classes = _parse_classes(data.get("classes"), source, "classes", required=True)
        extras = _parse_classes(data.get("extras") or [], source, "extras", required=False)
        return cls(classes, templates, template_set, extras)

    @classmethod
    def load(cls, path: str | os.PathLike | None = None, extra_classes: list[str] | tuple[str, ...] = ()) -> "Vocabulary":
        """Return the vocabulary of a YAML file (the built-in default when None) plus `extra_classes`.

        Extra classes come from the file's own ``extras`` section, then from the built-in extras
        (stroller, wheelchair, ...).
        """
        import yaml

        source = Path(path) if path is not None else DEFAULT_VOCAB_PATH
        try:
            text = source.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"{source}: cannot read vocabulary file ({exc.strerror or exc})") from exc
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f" at line {mark.line + 1}" if mark is not None else ""
            raise ConfigError(f"{source}: invalid YAML{where}: {getattr(exc, 'problem', None) or exc}") from exc
        vocab = cls.from_dict(data, str(source))
        if path is not None:
            # Built-in extras stay available behind the file's own.
            builtin = cls.load(None).extras
            own = {c.name for c in vocab.extras} | set(vocab.names)
            vocab = Vocabulary(vocab.classes, vocab.templates, vocab.template_set,
                               vocab.extras + tuple(c for c in builtin if c.name not in own))
        return vocab.with_classes(list(extra_classes)) if extra_classes else vocab

    def save(self, path: str | os.PathLike) -> None:
        """Write the vocabulary as YAML (atomically)."""
        import yaml

        from ovrecon.atomic import write_text

        write_text(path, yaml.safe_dump(self.to_dict(), sort_keys=False, allow_unicode=True))


def _parse_templates(value, source: str) -> tuple[tuple[str, ...], str | None]:
    if isinstance(value, str):
        if value not in TEMPLATE_SETS:
            raise ConfigError(f"{source}: templates: unknown set '{value}' (choose from {', '.join(TEMPLATE_SETS)} or give a list)")
        return TEMPLATE_SETS[value], value
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{source}: templates: expected a set name or a non-empty list of strings")
    for i, t in enumerate(value):
        if not isinstance(t, str) or t.count("{}") != 1:
            raise ConfigError(f"{source}: templates[{i}]: expected a string with exactly one '{{}}', got {t!r}")
    return tuple(value), None


def _parse_classes(value, source: str, key: str, required: bool) -> tuple[ClassSpec, ...]:
    if not isinstance(value, list) or (required and not value):
        raise ConfigError(f"{source}: {key}: expected a {'non-empty ' if required else ''}list of classes")
    specs, seen = [], set()
    for i, entry in enumerate(value):
        where = f"{source}: {key}[{i}]"
        if not isinstance(entry, dict):
            raise ConfigError(f"{where}: expected a mapping with name, split, prompts, size_prior")
        unknown = sorted(set(entry) - {"name", "split", "prompts", "size_prior"})
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}")
        name = entry.get("name")
        if not isinstance(name, str) or not name.strip() or "," in name:
            raise ConfigError(f"{where}: name: expected a non-empty string without commas, got {name!r}")
        where = f"{source}: {key}[{i}] ({name})"
        if name in seen:
            raise ConfigError(f"{where}: duplicate class name")
        seen.add(name)
        split = entry.get("split", "novel")
        if split not in SPLITS:
            raise ConfigError(f"{where}: split: expected one of {', '.join(SPLITS)}, got {split!r}")
        prompts = entry.get("prompts", [name.replace("_", " ")])
        if isinstance(prompts, str):
            prompts = [prompts]
        if not isinstance(prompts, list) or not prompts or not all(isinstance(p, str) and p.strip() for p in prompts):
            raise ConfigError(f"{where}: prompts: expected a non-empty list of strings")
        prior = entry.get("size_prior")
        if not isinstance(prior, dict) or set(prior) != {"mean", "std"}:
            raise ConfigError(f"{where}: size_prior: expected {{mean: [w, l, h], std: [w, l, h]}} in metres")
        arrays = []
        for part in ("mean", "std"):
            try:
                arr = np.asarray(prior[part], dtype=np.float64)
            except (TypeError, ValueError):
                raise ConfigError(f"{where}: size_prior.{part}: expected 3 numbers, got {prior[part]!r}") from None
            if arr.shape != (3,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
                raise ConfigError(f"{where}: size_prior.{part}: expected 3 positive numbers (w, l, h), got {prior[part]!r}")
            arrays.append(arr)
        specs.append(ClassSpec(name, tuple(p.strip() for p in prompts), split, arrays[0], arrays[1]))
    return tuple(specs)


__all__ = ["ClassSpec", "DEFAULT_VOCAB_PATH", "SPLITS", "TEMPLATE_SETS", "VILD_TEMPLATES", "Vocabulary", "format_prompt"]
