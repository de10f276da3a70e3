"""Run one stage over many scenes: resume from disk, hand the rest to an engine, record every scene's fate.

Layout::

    ROOT/<scene>/          one run directory per scene, exactly what the single-scene command writes
    ROOT/dataset.json      the dataset manifest: per stage, the command, engine, config key and
                           per scene {status, attempts, seconds, error, result}
    ROOT/summary.json|.md  the summary report: per-scene status, counts, timings, evaluation

Convention:
    Everything that differs between runs of the same work (wall times, engine, attempts, the
    command line) lives in ``dataset.json`` and the summary only; a scene's run directory gets
    the same label files whichever engine wrote them and however often its worker was killed.
    A scene counts as finished when the dataset manifest says so for the same config key *and*
    its own run directory confirms it (`finished` callback); anything else is (re)submitted,
    and the single-scene code skips the keyframes already on disk. The dataset manifest is
    rewritten atomically at most every `flush_s` seconds and at the end, so a driver killed at
    any moment resumes from what is on disk.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ovrecon.atomic import write_json, write_text
from ovrecon.errors import CorruptFileError
from ovrecon.scale.engine import Engine, Task

log = logging.getLogger(__name__)
MANIFEST_NAME = "dataset.json"
SUMMARY_JSON = "summary.json"
SUMMARY_MD = "summary.md"


@dataclass(frozen=True)
class StageRun:
    """What `run_stage` did: per-scene entries and the totals."""

    root: Path
    stage: str
    scenes: dict  # name -> {"status", "attempts", "seconds", "error", "result", "this_run"}, the selected scenes
    seconds: float

    def names(self, status: str) -> list[str]:
        return [n for n, e in self.scenes.items() if e["status"] == status]

    @property
    def failed(self) -> list[str]:
        return self.names("failed")


def config_key(config: dict) -> str:
    """Return a short hash of a stage's resolved config: a finished scene is reused only under the same key."""
    text = json.dumps(config, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def read_dataset_manifest(root: Path) -> dict:
    """Return ROOT/dataset.json, or {} when there is none."""
    path = Path(root) / MANIFEST_NAME
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CorruptFileError(path, f"invalid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise CorruptFileError(path, "dataset manifest is not a JSON object")
    return data


def run_stage(stage: str, root: str | Path, tasks: list[Task], function: Callable[[dict], dict], engine: Engine,
              config: dict, finished: Callable[[str], bool] | None = None, force: bool = False,
              command: str | None = None, dataroot: str | None = None, flush_s: float = 2.0) -> StageRun:
    """Run `function` for every task (one per scene) on `engine`, skipping scenes finished before; return the run.

    Args:
        stage: the stage's name in the manifest (``label``, ``reconstruct``...).
        root: the dataset run root (ROOT/<scene>/ are the scenes' run directories).
        tasks: one `Task` per scene, key = scene name.
        function: the module-level task function (`ovrecon.scale.tasks`).
        engine: where the tasks run.
        config: the stage's resolved config (JSON-able); its `config_key` decides what "finished" means.
        finished: ``finished(scene)`` says whether the scene's own run directory holds a finished
            stage; default: trust the dataset manifest alone.
        force: resubmit every scene.
    """
    from ovrecon.lock import locked
    from ovrecon.progress import progress

    root = Path(root)
    key = config_key(config)
    with locked(root):
        manifest = read_dataset_manifest(root)
        manifest.update({"format": 1, "dataroot": dataroot})
        previous = manifest.get("stages", {}).get(stage, {})
        old = previous.get("scenes", {}) if previous.get("config_key") == key else {}
        entries: dict = dict(old)  # scenes of earlier runs under the same config stay in the record
        selected: list[str] = []
        todo = []
        for task in tasks:
            selected.append(task.key)
            entry = old.get(task.key)
            if (not force and entry and entry.get("status") == "done"
                    and (finished is None or finished(task.key))):
                entries[task.key] = {**entry, "this_run": "skipped"}
            else:
                entries[task.key] = {"status": "pending", "attempts": 0, "seconds": None, "error": None,
                                     "result": None, "this_run": "pending"}
                todo.append(task)
        stage_entry = {"command": command, "engine": engine.describe(), "config": config, "config_key": key,
                       "scenes": entries}
        manifest.setdefault("stages", {})[stage] = stage_entry
        write_json(root / MANIFEST_NAME, manifest)
        log.info("%s: %d scene(s), %d finished before, %d to run on %s", stage, len(tasks), len(tasks) - len(todo),
                 len(todo), engine.describe())
        start = time.perf_counter()
        last_flush = start
        bar = progress(total=len(todo), desc=f"{stage} scenes", unit="scene")
        for result in engine.run(function, todo):
            entries[result.key] = {"status": "done" if result.ok else "failed", "attempts": result.attempts,
                                   "seconds": result.seconds, "error": result.error, "result": result.value,
                                   "this_run": "done" if result.ok else "failed"}
            if not result.ok:
                log.warning("%s %s failed: %s", stage, result.key, result.error)
            bar.update()
            now = time.perf_counter()
            if now - last_flush >= flush_s:
                write_json(root / MANIFEST_NAME, manifest)
                last_flush = now
        bar.close()
        seconds = time.perf_counter() - start
        stage_entry["seconds"] = round(seconds, 3)
        write_json(root / MANIFEST_NAME, manifest)
        run = StageRun(root, stage, {name: entries[name] for name in selected}, seconds)
        write_summary(root, manifest)
    return run


def stage_totals(stage_entry: dict) -> dict:
    """Return the totals of one stage's scenes: counts by status, keyframes, keyframes per hour of this run."""
    scenes = stage_entry.get("scenes", {})
    by_status: dict = {}
    for entry in scenes.values():
        by_status[entry["status"]] = by_status.get(entry["status"], 0) + 1
    ran = [e for e in scenes.values() if e.get("this_run") == "done" and e.get("result")]
    keyframes = sum(int((e.get("result") or {}).get("keyframes", 0)) for e in scenes.values() if e["status"] == "done")
    worked = sum(int(e["result"].get("labeled", e["result"].get("keyframes", 0))) for e in ran)
    seconds = stage_entry.get("seconds") or 0.0
    return {"scenes": len(scenes), **{k: by_status.get(k, 0) for k in ("done", "failed", "pending")},
            "skipped_this_run": sum(1 for e in scenes.values() if e.get("this_run") == "skipped"),
            "keyframes_done": keyframes, "keyframes_this_run": worked, "wall_seconds": seconds,
            "keyframes_per_hour": round(worked * 3600.0 / seconds, 1) if seconds > 0 and worked else None}


def write_summary(root: Path, manifest: dict) -> dict:
    """Write ROOT/summary.json and ROOT/summary.md from the dataset manifest (every stage); return the summary."""
    summary = {"dataroot": manifest.get("dataroot"), "stages": {}}
    lines = ["# Dataset run summary", ""]
    for stage, entry in manifest.get("stages", {}).items():
        totals = stage_totals(entry)
        summary["stages"][stage] = {"engine": entry.get("engine"), "totals": totals, "scenes": entry.get("scenes", {})}
        lines += [f"## {stage}", "",
                  f"Scenes: {totals['scenes']} ({totals['done']} done, {totals['failed']} failed, "
                  f"{totals['skipped_this_run']} finished before this run); keyframes done: {totals['keyframes_done']}; "
                  f"wall {totals['wall_seconds']:.1f} s" + (f", {totals['keyframes_per_hour']} keyframes/hour"
                                                           if totals["keyframes_per_hour"] else ""), "",
                  "| scene | status | attempts | keyframes | seconds | details |", "|---|---|---|---|---|---|"]
        for name, e in entry.get("scenes", {}).items():
            result = e.get("result") or {}
            details = e.get("error") or _details(result)
            lines.append(f"| {name} | {e['status']} | {e.get('attempts', 0)} | {result.get('keyframes', '')} | "
                         f"{'' if e.get('seconds') is None else e['seconds']} | {details.replace('|', '/')} |")
        lines.append("")
    write_json(Path(root) / SUMMARY_JSON, summary)
    write_text(Path(root) / SUMMARY_MD, "\n".join(lines))
    return summary


def _details(result: dict) -> str:
    parts = []
    if "boxes" in result:
        parts.append(f"{result['boxes']} boxes")
    if "labeled" in result:
        parts.append(f"{result['labeled']} labeled, {result.get('skipped', 0)} skipped")
    evaluation = result.get("evaluation") or {}
    for k in ("iou_base", "iou_novel", "iou_all"):
        if evaluation.get(k) is not None:
            parts.append(f"{k} {evaluation[k]:.3f}")
    for k in ("psnr", "bev_iou", "wall_s"):
        if isinstance(result.get(k), (int, float)):
            parts.append(f"{k} {result[k]:.3f}")
    return ", ".join(parts)
