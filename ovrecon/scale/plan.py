"""Plan a dataset run before starting it: scenes, keyframes, and the time per stage on N workers.

Costs are measured, never assumed: the median seconds per keyframe (label) or per scene
(reconstruct) of an earlier run (``--costs ROOT``: a multi-scene root's dataset.json, or one
scene's run directory), or given explicitly (``--cost label=2.5``). The time on N workers is the
makespan of the longest-processing-time-first schedule of the scenes (each scene one task), so
a few long scenes show up as a bound that more workers cannot beat.

Convention:
    label cost: seconds per keyframe, a scene costs keyframes x cost. reconstruct cost: seconds
    per scene (BAGS runs a fixed number of steps whatever the scene's length).
"""

from __future__ import annotations

import heapq
import json
import math
import statistics
from dataclasses import dataclass, field
from pathlib import Path

from ovrecon.errors import ConfigError, CorruptFileError, MissingFileError

PER_KEYFRAME = {"label": True, "reconstruct": False, "noop": True}


@dataclass(frozen=True)
class StagePlan:
    """The estimate of one stage: its cost, where it came from, and the time on `workers` workers."""

    stage: str
    cost_s: float | None  # per keyframe (label) or per scene (reconstruct)
    unit: str
    source: str
    serial_s: float | None
    makespan_s: float | None
    longest_scene_s: float | None


@dataclass(frozen=True)
class Plan:
    """Scenes and keyframes of a dataset run, and one `StagePlan` per stage."""

    scenes: int
    keyframes: int
    workers: int
    stages: list[StagePlan] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"scenes": self.scenes, "keyframes": self.keyframes, "workers": self.workers,
                "stages": [s.__dict__ for s in self.stages]}


def makespan(durations: list[float], workers: int) -> float:
    """Return the finish time of `durations` scheduled longest first, each to the worker free earliest (LPT)."""
    if workers < 1:
        raise ConfigError(f"workers: expected at least 1, got {workers}")
    free = [0.0] * min(workers, max(1, len(durations)))
    heapq.heapify(free)
    for d in sorted(durations, reverse=True):
        heapq.heappush(free, heapq.heappop(free) + d)
    return max(free) if durations else 0.0


def measured_costs(root: str | Path) -> dict[str, tuple[float, str]]:
    """Return {stage: (median cost, description)} measured in an earlier run under `root`.

    `root` is a multi-scene root (``dataset.json``: per scene seconds per keyframe of label, wall
    seconds of reconstruct) or a single scene's run directory (``report.json``, ``recon/metrics.json``).
    """
    root = Path(root)
    found: dict = {}
    manifest_path = root / "dataset.json"
    if manifest_path.is_file():
        try:
            stages = json.loads(manifest_path.read_text(encoding="utf-8")).get("stages", {})
        except (json.JSONDecodeError, UnicodeDecodeError, AttributeError) as exc:
            raise CorruptFileError(manifest_path, f"invalid JSON: {exc}") from None
        label = [e["result"]["seconds_per_keyframe"] for e in stages.get("label", {}).get("scenes", {}).values()
                 if e.get("status") == "done" and (e.get("result") or {}).get("seconds_per_keyframe")]
        recon = [e["result"]["wall_s"] for e in stages.get("reconstruct", {}).get("scenes", {}).values()
                 if e.get("status") == "done" and (e.get("result") or {}).get("wall_s")]
        if label:
            found["label"] = (statistics.median(label), f"median of {len(label)} scene(s) in {manifest_path}")
        if recon:
            found["reconstruct"] = (statistics.median(recon), f"median of {len(recon)} scene(s) in {manifest_path}")
        return found
    report = root / "report.json"
    if report.is_file():
        try:
            per = json.loads(report.read_text(encoding="utf-8"))["labeling"]["seconds_per_keyframe"]["total"]
            found["label"] = (float(per), f"{report}")
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            raise CorruptFileError(report, "no labeling.seconds_per_keyframe.total to plan with") from None
    metrics = root / "recon" / "metrics.json"
    if metrics.is_file():
        try:
            found["reconstruct"] = (float(json.loads(metrics.read_text(encoding="utf-8"))["wall_s"]), f"{metrics}")
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            raise CorruptFileError(metrics, "no wall_s to plan with") from None
    if not found:
        raise MissingFileError(root, "no dataset.json, report.json or recon/metrics.json to measure costs from")
    return found


def plan_run(keyframes_per_scene: list[int], workers: int, stages=("label",), costs: dict | None = None) -> Plan:
    """Return the plan of running `stages` over scenes with these keyframe counts on `workers` workers.

    Args:
        keyframes_per_scene: [S] keyframes each scene will process (after --every).
        costs: {stage: (cost seconds, source)}; a stage without one gets no time estimate.
    """
    costs = costs or {}
    plans = []
    for stage in stages:
        if stage not in PER_KEYFRAME:
            raise ConfigError(f"unknown stage '{stage}' (known: {', '.join(PER_KEYFRAME)})")
        per_keyframe = PER_KEYFRAME[stage]
        unit = "s/keyframe" if per_keyframe else "s/scene"
        if stage not in costs:
            plans.append(StagePlan(stage, None, unit, "not measured (pass --costs ROOT or --cost STAGE=SECONDS)",
                                   None, None, None))
            continue
        cost, source = costs[stage]
        if not math.isfinite(cost) or cost < 0:
            raise ConfigError(f"cost of {stage}: expected a finite number >= 0, got {cost}")
        durations = [cost * (n if per_keyframe else 1) for n in keyframes_per_scene]
        plans.append(StagePlan(stage, round(cost, 4), unit, source, round(sum(durations), 1),
                               round(makespan(durations, workers), 1), round(max(durations, default=0.0), 1)))
    return Plan(len(keyframes_per_scene), int(sum(keyframes_per_scene)), workers, plans)


def format_duration(seconds: float | None) -> str:
    if seconds is None:
        return "-"
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} days"


def plan_markdown(plan: Plan) -> str:
    """Return the plan as a few lines of text and a table."""
    lines = [f"{plan.scenes} scene(s), {plan.keyframes} keyframe(s), {plan.workers} worker(s)", "",
             "| stage | cost | serial | on workers | longest scene | cost from |", "|---|---|---|---|---|---|"]
    for s in plan.stages:
        cost = "-" if s.cost_s is None else f"{s.cost_s:g} {s.unit}"
        lines.append(f"| {s.stage} | {cost} | {format_duration(s.serial_s)} | {format_duration(s.makespan_s)} | "
                     f"{format_duration(s.longest_scene_s)} | {s.source} |")
    return "\n".join(lines)
