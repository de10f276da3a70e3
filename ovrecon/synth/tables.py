"""Writing nuScenes tables: deterministic tokens, the fixed tables, and streamed JSON arrays.

Convention:
    Tokens are 32 hex digits, the MD5 of ``"ovrecon-synth/<seed>/<kind>/<key...>"``: the same
    seed and structure give the same tokens, different seeds different ones. Tables are JSON
    arrays with one row per line, rows keyed as in nuScenes v1.0 (the devkit's README).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
from pathlib import Path

from ovrecon.atomic import atomic_open
from ovrecon.synth.catalog import NUSCENES_ATTRIBUTES, NUSCENES_CATEGORIES, NUSCENES_VISIBILITY
from ovrecon.synth.sensors import CAMERA_RIG

LIDAR_CHANNEL = "LIDAR_TOP"
TABLE_NAMES = (
    "category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor", "ego_pose", "log",
    "scene", "sample", "sample_data", "sample_annotation", "map",
)


def make_token(seed: int, kind: str, *key) -> str:
    """Return the deterministic 32-hex token of a record."""
    text = "/".join(["ovrecon-synth", str(seed), kind, *map(str, key)])
    return hashlib.md5(text.encode()).hexdigest()


def fixed_tables(seed: int) -> dict[str, list[dict]]:
    """Return the category, attribute, visibility and sensor tables (the same for every scene)."""
    return {
        "category": [{"token": make_token(seed, "category", name), "name": name, "description": desc, "index": i}
                     for i, (name, desc) in enumerate(NUSCENES_CATEGORIES)],
        "attribute": [{"token": make_token(seed, "attribute", name), "name": name, "description": desc}
                      for name, desc in NUSCENES_ATTRIBUTES],
        "visibility": [{"description": desc, "token": tok, "level": level} for tok, level, desc in NUSCENES_VISIBILITY],
        "sensor": [{"token": make_token(seed, "sensor", ch), "channel": ch, "modality": "camera"}
                   for ch in (c.channel for c in CAMERA_RIG)]
        + [{"token": make_token(seed, "sensor", LIDAR_CHANNEL), "channel": LIDAR_CHANNEL, "modality": "lidar"}],
    }


class TableWriter:
    """Streams rows into ``<version dir>/<table>.json``, each file replaced atomically on close."""

    def __init__(self, version_dir: Path):
        self.version_dir = Path(version_dir)
        self._stack = contextlib.ExitStack()
        self._files = {}
        self._count = dict.fromkeys(TABLE_NAMES, 0)

    def __enter__(self) -> "TableWriter":
        self.version_dir.mkdir(parents=True, exist_ok=True)
        for name in TABLE_NAMES:
            f = self._stack.enter_context(atomic_open(self.version_dir / f"{name}.json", "w"))
            f.write("[")
            self._files[name] = f
        return self

    def write(self, table: str, rows: list[dict]) -> None:
        """Append rows to `table`."""
        f = self._files[table]
        for row in rows:
            f.write(",\n" if self._count[table] else "\n")
            f.write(json.dumps(row, separators=(", ", ": ")))
            self._count[table] += 1

    @property
    def counts(self) -> dict[str, int]:
        return dict(self._count)

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            for f in self._files.values():
                f.write("\n]\n")
        return self._stack.__exit__(exc_type, exc, tb)
