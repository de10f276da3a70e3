"""Same seed, identical tables and point clouds; another seed, another dataset."""

from __future__ import annotations

import hashlib

from ovrecon.synth import SynthConfig, generate_dataset


def _digests(root, pattern):
    return {p.relative_to(root).as_posix(): hashlib.md5(p.read_bytes()).hexdigest() for p in sorted(root.glob(pattern))}


def test_same_seed_gives_identical_tables_and_points(small_dataset, tmp_path):
    root, config = small_dataset
    again = tmp_path / "again"
    generate_dataset(again, config, show_progress=False)
    for pattern in (f"{config.version}/*.json", "samples/LIDAR_TOP/*", "sweeps/LIDAR_TOP/*", "gt/*/*"):
        first, second = _digests(root, pattern), _digests(again, pattern)
        assert first and first == second, pattern


def test_other_seed_differs_and_tables_only_mode_matches_the_world(small_dataset, tmp_path):
    import json

    root, config = small_dataset
    other = tmp_path / "other"
    generate_dataset(other, SynthConfig(**{**config.to_dict(), "seed": 8, "sensors": False}), show_progress=False)
    assert _digests(root, "v1.0-mini/sample_annotation.json") != _digests(other, "v1.0-mini/sample_annotation.json")
    assert not (other / "samples").exists() and not (other / "gt").exists()
    tables_only = tmp_path / "tables-only"
    generate_dataset(tables_only, SynthConfig(**{**config.to_dict(), "sensors": False}), show_progress=False)
    with_sensors = json.loads((root / "v1.0-mini/sample_annotation.json").read_text())
    without = json.loads((tables_only / "v1.0-mini/sample_annotation.json").read_text())
    # the same world and tracks; only what needs the sensors is unknown
    assert [(a["token"], a["translation"], a["rotation"]) for a in with_sensors] == \
        [(a["token"], a["translation"], a["rotation"]) for a in without]
    assert {a["num_lidar_pts"] for a in without} == {-1} and {a["visibility_token"] for a in without} == {""}
