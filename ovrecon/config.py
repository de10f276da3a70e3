"""Checks shared by the config dataclasses and the backend registries."""

from __future__ import annotations

import dataclasses
import inspect

from ovrecon.errors import ConfigError


def require_known_keys(cls, data: dict, owner: str | None = None) -> None:
    """Raise `ConfigError` naming the keys of `data` that are not fields of the dataclass `cls`."""
    unknown = sorted(set(data) - {f.name for f in dataclasses.fields(cls)})
    if unknown:
        raise ConfigError(f"{owner or cls.__name__}: unknown key(s) {', '.join(unknown)}")


def constructor_keywords(cls) -> set[str]:
    """Return the keyword options a backend class's constructor takes."""
    params = inspect.signature(cls.__init__).parameters.values()
    return {p.name for p in params if p.name != "self" and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
