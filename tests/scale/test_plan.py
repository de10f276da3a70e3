import itertools
import json

import pytest
from click.testing import CliRunner

from ovrecon.cli.main import cli
from ovrecon.errors import ConfigError, MissingFileError
from ovrecon.scale.plan import makespan, measured_costs, plan_run


def run(*args):
    return CliRunner().invoke(cli, list(map(str, args)))


def test_makespan_closed_forms():
    assert makespan([], 4) == 0.0
    assert makespan([3.0, 1.0, 2.0], 1) == 6.0  # one worker: the sum
    assert makespan([3.0, 1.0, 2.0], 8) == 3.0  # more workers than tasks: the longest
    assert makespan([2.0] * 850, 8) == 2.0 * 107  # equal tasks: ceil(850 / 8) rounds
    with pytest.raises(ConfigError, match="workers: expected at least 1, got 0"):
        makespan([1.0], 0)


def test_makespan_is_within_lpt_bound_of_the_optimum():
    """Against brute force over every assignment: LPT is optimal-or-within 4/3 - 1/(3m) (Graham 1969)."""
    durations = [7.0, 5.0, 4.0, 4.0, 3.0, 3.0, 2.0]
    for workers in (2, 3):
        best = min(max(sum(d for d, w in zip(durations, assign) if w == k) for k in range(workers))
                   for assign in itertools.product(range(workers), repeat=len(durations)))
        got = makespan(durations, workers)
        assert best <= got <= best * (4 / 3 - 1 / (3 * workers)) + 1e-9


def test_plan_per_keyframe_and_per_scene_costs():
    plan = plan_run([40, 40, 10], workers=2, stages=("label", "reconstruct"),
                    costs={"label": (1.5, "given"), "reconstruct": (100.0, "given")})
    label, recon = plan.stages
    assert (plan.scenes, plan.keyframes) == (3, 90)
    assert (label.serial_s, label.makespan_s, label.longest_scene_s) == (135.0, 75.0, 60.0)
    assert (recon.serial_s, recon.makespan_s) == (300.0, 200.0)
    unmeasured = plan_run([5], 1, ("label",)).stages[0]
    assert unmeasured.makespan_s is None and "not measured" in unmeasured.source


def test_costs_are_measured_from_a_dataset_run(local_root, three_scenes):
    root, _ = local_root
    manifest = json.loads((root / "dataset.json").read_text())
    per = sorted(e["result"]["seconds_per_keyframe"] for e in manifest["stages"]["label"]["scenes"].values()
                 if e["status"] == "done")
    cost, source = measured_costs(root)["label"]
    assert cost == pytest.approx(sum(per) / 2) and "median of 2 scene(s)" in source
    assert measured_costs(root / "synth-0001")["label"][0] > 0  # one scene's run directory: its report.json
    with pytest.raises(MissingFileError, match="no dataset.json, report.json or recon/metrics.json"):
        measured_costs(root / "synth-0001" / "boxes")
    dry = run("label", "--scenes", "all", "--dataroot", three_scenes, "--out", root, "--dry-run", "--jobs", 2)
    assert dry.exit_code == 0 and "median of 2 scene(s)" in dry.stdout
    assert f"| label | {round(cost, 4):g} s/keyframe |" in dry.stdout


def test_plan_command_bad_costs(three_scenes):
    result = run("plan", "--dataroot", three_scenes, "--cost", "label=fast")
    assert result.exit_code == 2 and "expected STAGE=SECONDS (seconds >= 0), got 'label=fast'" in result.output
    result = run("plan", "--dataroot", three_scenes, "--stages", "label,paint")
    assert result.exit_code == 2 and "expected stages among label, reconstruct, noop" in result.output


@pytest.mark.slow
def test_trainval_sized_table_set_plans_and_schedules_850_tasks(tmp_path):
    """850 scenes from `ovrecon synth --no-sensors`: the index opens them, the plan counts them, 850 no-op tasks run."""
    import tracemalloc

    from ovrecon.dataset import open_dataset
    from ovrecon.scale.engine import LocalEngine
    from ovrecon.scale.stages import noop_dataset

    data = tmp_path / "trainval"
    result = run("-q", "synth", data, "--scenes", 850, "--samples", 1, "--sweeps", 0, "--no-sensors",
                 "--version", "v1.0-trainval", "--seed", 3, "--classes", "barrier")  # one class: 3x faster
    assert result.exit_code == 0, result.output
    result = run("plan", "--dataroot", data, "--workers", 8, "--cost", "label=2", "--stages", "label", "--json")
    assert result.exit_code == 0, result.output
    plan = json.loads(result.stdout)
    assert (plan["scenes"], plan["keyframes"]) == (850, 850)
    assert plan["stages"][0]["makespan_s"] == 2.0 * 107

    names = open_dataset(data).scene_names()
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    done = noop_dataset(names, tmp_path / "noop", LocalEngine(jobs=2))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert len(done.names("done")) == 850 and not done.failed
    manifest = json.loads((tmp_path / "noop" / "dataset.json").read_text())
    assert len(manifest["stages"]["noop"]["scenes"]) == 850
    # the driver keeps one small entry per scene, nothing per attempt: well under 4 kB a scene
    assert (peak - base) / 850 < 4000, f"{(peak - base) / 850:.0f} bytes per task"
