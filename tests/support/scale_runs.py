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


def label_and_kill_once(dataroot: Path, scene: str, root: Path, engine, reference: Path) -> None:
    """Label `scene` into `root` on `engine`, SIGKILL its worker after the first keyframe, and check the retry.

    The scene must end done after two attempts, with no temporary file left and the same label
    bytes as the uninterrupted `reference` run directory.
    """
    import os
    import signal
    import threading
    import time

    from ovrecon.dataset import open_dataset
    from ovrecon.pipeline.config import LabelConfig
    from ovrecon.scale.stages import label_dataset

    done = {}
    thread = threading.Thread(target=lambda: done.update(run=label_dataset(
        open_dataset(dataroot), [scene], root, LabelConfig(segmenter="box"), engine)))
    thread.start()
    killed = None
    deadline = time.monotonic() + 120
    while killed is None and thread.is_alive() and time.monotonic() < deadline:
        pid = engine.busy().get(scene)
        if pid and any((root / scene / "boxes").glob("*.json")):  # one keyframe done, more to go
            os.kill(pid, signal.SIGKILL)
            killed = pid
        time.sleep(0.01)
    thread.join(180)
    assert killed is not None, "the scene finished before the worker could be killed"
    entry = done["run"].scenes[scene]
    assert entry["status"] == "done" and entry["attempts"] == 2
    assert not list(root.rglob(".*.tmp"))
    assert_same_labels(root / scene, reference / scene)
