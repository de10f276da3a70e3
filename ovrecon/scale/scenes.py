"""Which scenes a multi-scene command runs on: ``all``, ``NAME,NAME`` or ``@file.txt``, optionally within a split."""

from __future__ import annotations

from pathlib import Path

from ovrecon.errors import ConfigError, MissingFileError, SceneNotFoundError
from ovrecon.paths import safe_name

DEVKIT_HINT = "pip install --no-deps nuscenes-devkit"


def parse_scene_list(spec: str) -> list[str] | None:
    """Return the scene names of `spec`, or None for ``all``.

    ``@path`` reads one name per line (blank lines and ``#`` comments skipped); otherwise a
    comma-separated list. Duplicates are dropped, first occurrence kept.
    """
    spec = (spec or "").strip()
    if not spec:
        raise ConfigError("--scenes: empty (give all, NAME,NAME or @file.txt)")
    if spec == "all":
        return None
    if spec.startswith("@"):
        path = Path(spec[1:])
        if not path.is_file():
            raise MissingFileError(path, "no such scene list file (--scenes @FILE)")
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise MissingFileError(path, f"cannot read the scene list: {exc}") from None
        names = [line.split("#", 1)[0].strip() for line in text.splitlines()]
        names = [n for n in names if n]
        if not names:
            raise ConfigError(f"{path}: the scene list names no scene")
    else:
        names = [n.strip() for n in spec.split(",") if n.strip()]
        if not names:
            raise ConfigError(f"--scenes {spec!r}: names no scene")
    return list(dict.fromkeys(names))


def _clip(name: str, limit: int) -> str:
    return name if len(name) <= limit else name[: limit - 3] + "..."


def split_scenes(split: str) -> set[str]:
    """Return the scene names of the official nuScenes split `split` (train, val, test, mini_train, mini_val, ...).

    The lists are the nuScenes devkit's (``nuscenes.utils.splits``); without the devkit this
    says how to install it, or to pass the names with ``--scenes @file.txt``.
    """
    try:
        from nuscenes.utils import splits
    except ImportError:
        raise ConfigError(f"--split needs the nuScenes devkit's scene lists ({DEVKIT_HINT}), "
                          "or pass the scenes with --scenes @file.txt") from None
    table = splits.create_splits_scenes(verbose=False)
    if split not in table:
        raise ConfigError(f"--split {split!r}: unknown split (known: {', '.join(sorted(table))})")
    return set(table[split])


def select_scenes(available: list[str], spec: str = "all", split: str | None = None,
                  dataroot: str | Path = "dataset") -> list[str]:
    """Return the scenes to run, in the dataset's order for ``all`` and in the given order otherwise.

    Args:
        available: the dataset's scene names (`Dataset.scene_names`).
        spec: ``all``, ``NAME,NAME`` or ``@file.txt`` (see `parse_scene_list`).
        split: keep only the scenes of this official split.
        dataroot: named in the errors.
    """
    wanted = parse_scene_list(spec)
    known = set(available)
    if wanted is None:
        names = list(available)
    else:
        missing = [n for n in wanted if n not in known]
        if missing and spec.strip().startswith("@"):
            # The file may be anything (@/etc/passwd): say how many names were unknown, show a few, clipped.
            shown = ", ".join(repr(_clip(n, 12)) for n in missing[:3])
            raise SceneNotFoundError(f"{dataroot}: {len(missing)} of the {len(wanted)} name(s) in {spec.strip()[1:]} "
                                     f"are no scene of the dataset (first: {shown})")
        if missing:
            shown = ", ".join(_clip(n, 40) for n in missing[:5]) + (f", ... ({len(missing)} in all)" if len(missing) > 5 else "")
            raise SceneNotFoundError(f"{dataroot}: no scene {shown}")
        names = wanted
    if split is not None:
        members = split_scenes(split)
        names = [n for n in names if n in members]
        if not names:
            raise SceneNotFoundError(f"{dataroot}: none of the selected scenes is in split '{split}'")
    for name in names:
        safe_name(name, "scene name")  # it becomes ROOT/<scene>/
    return names
