"""Byte comparison of run directories for the multi-scene tests."""

from __future__ import annotations

from pathlib import Path

CORRUPT_SCENE = "synth-0003"
# Files that record how a run went (wall times, the command line, attempts) rather than what it found.
RUN_RECORDS = {"manifest.json", "report.json", "report.md", ".lock"}


def label_files(run: Path) -> dict[str, bytes]:
    """Return {relative path: bytes} of a run directory's label outputs (run records and stats/ timings left out)."""
    out = {}
    for path in sorted(run.rglob("*")):
        rel = path.relative_to(run)
        if path.is_file() and rel.name not in RUN_RECORDS and rel.parts[0] not in ("stats", "recon"):
            out[str(rel)] = path.read_bytes()
    return out


def assert_same_labels(a: Path, b: Path) -> None:
    fa, fb = label_files(a), label_files(b)
    assert sorted(fa) == sorted(fb)
    assert len(fa) > 20 and any(k.startswith("boxes/") for k in fa) and any(k.startswith("bev/") for k in fa)
    differ = [k for k in fa if fa[k] != fb[k]]
    assert not differ, f"{len(differ)} file(s) differ between {a} and {b}, e.g. {differ[:3]}"
