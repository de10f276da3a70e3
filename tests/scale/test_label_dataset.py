"""`ovrecon label --scenes` on the local engine: per-scene run directories, summary, failures, resume, SIGKILL."""

import json
import time

from click.testing import CliRunner

from support.scale_runs import CORRUPT_SCENE, assert_same_labels, label_and_kill_once, label_files
from ovrecon.cli.main import cli

BOX = ("--segmenter", "box")


def run(*args):
    return CliRunner().invoke(cli, list(map(str, args)))


def test_one_corrupt_scene_fails_alone_and_the_exit_code_says_so(local_root):
    root, result = local_root
    assert result.exit_code == 3, result.output
    assert result.stdout.strip() == str(root)
    assert "label: 2 of 3 scene(s) done (0 finished before), 1 failed" in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.startswith("Error:")]
    assert len(lines) == 1 and f"first {CORRUPT_SCENE}:" in lines[0] and ".pcd.bin" in lines[0]
    summary = json.loads((root / "summary.json").read_text())["stages"]["label"]
    assert summary["totals"]["done"] == 2 and summary["totals"]["failed"] == 1
    assert summary["totals"]["keyframes_done"] == 4
    bad = summary["scenes"][CORRUPT_SCENE]
    assert bad["status"] == "failed" and bad["attempts"] == 1 and "LIDAR_TOP" in bad["error"]
    good = summary["scenes"]["synth-0001"]
    assert good["status"] == "done" and good["result"]["keyframes"] == 2 and good["result"]["labeled"] == 2
    assert good["result"]["evaluation"]["iou_all"] is not None  # synthetic GT: evaluated
    assert len(list((root / "synth-0001" / "boxes").glob("*.json"))) == 2
    assert f"| {CORRUPT_SCENE} | failed | 1 |" in (root / "summary.md").read_text()
    manifest = json.loads((root / "dataset.json").read_text())
    assert manifest["stages"]["label"]["engine"]["engine"] == "local"


def test_each_scene_is_what_the_single_scene_command_writes(local_root, three_scenes, tmp_path):
    root, _ = local_root
    single = tmp_path / "single"
    result = run("label", "synth-0002", "--dataroot", three_scenes, "--out", single, *BOX)
    assert result.exit_code == 0, result.output
    assert_same_labels(root / "synth-0002", single)
    assert label_files(root / "synth-0001").keys() != label_files(single).keys()  # scenes do differ


def test_rerun_skips_finished_scenes_and_retries_the_failed_one(local_root, three_scenes):
    root, _ = local_root
    before = {p: p.stat().st_mtime_ns for p in (root / "synth-0001").rglob("*.json")}
    again = run("label", "--dataroot", three_scenes, "--scenes", "all", "--jobs", 2, "--out", root, *BOX)
    assert again.exit_code == 3
    assert "2 of 3 scene(s) done (2 finished before), 1 failed" in again.stderr
    scenes = json.loads((root / "summary.json").read_text())["stages"]["label"]["scenes"]
    assert scenes["synth-0001"]["this_run"] == "skipped" and scenes[CORRUPT_SCENE]["this_run"] == "failed"
    assert {p: p.stat().st_mtime_ns for p in (root / "synth-0001").rglob("*.json")} == before


def test_a_worker_killed_mid_scene_is_retried_with_the_same_bytes(local_root, three_scenes, tmp_path):
    from ovrecon.scale.engine import LocalEngine

    reference, _ = local_root
    label_and_kill_once(three_scenes, "synth-0001", tmp_path / "killed", LocalEngine(jobs=1, max_retries=2), reference)


def test_usage_errors(three_scenes, tmp_path):
    result = run("label", "synth-0001", "--scenes", "all", "--dataroot", three_scenes, "--out", tmp_path)
    assert result.exit_code == 2 and "give SCENE or --scenes, not both" in result.output
    result = run("label", "--scenes", "all", "--dataroot", three_scenes)
    assert result.exit_code == 2 and "--scenes needs --out ROOT" in result.output
    result = run("label", "--scenes", "all", "--samples", "0", "--dataroot", three_scenes, "--out", tmp_path)
    assert result.exit_code == 2 and "--samples applies to a single scene" in result.output
    result = run("label", "synth-0001", "--engine", "ray", "--dataroot", three_scenes)
    assert result.exit_code == 2 and "--engine need(s) --scenes" in result.output
    result = run("label", "--scenes", "synth-0001,scene-9", "--dataroot", three_scenes, "--out", tmp_path / "r")
    assert result.exit_code == 1 and f"{three_scenes}: no scene scene-9" in result.stderr
    result = run("label", "--scenes", "@" + str(tmp_path / "none.txt"), "--dataroot", three_scenes, "--out", tmp_path)
    assert result.exit_code == 1 and "none.txt: no such scene list file" in result.stderr


def test_dry_run_prints_the_plan(three_scenes, tmp_path):
    (tmp_path / "list.txt").write_text("# two scenes\nsynth-0002\n\nsynth-0001  # first\n")
    result = run("label", "--scenes", "@" + str(tmp_path / "list.txt"), "--dataroot", three_scenes,
                 "--out", tmp_path / "r", "--dry-run", "--jobs", 2)
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("2 scene(s), 4 keyframe(s), 2 worker(s)")
    assert not (tmp_path / "r").exists()


def test_reconstruct_many_scenes_from_a_label_root(local_root, three_scenes):
    root, _ = local_root
    args = ("reconstruct", "--labels", root, "--dataroot", three_scenes, "--iters", 2, "--render-width", 32,
            "--sh-degree", 0)
    result = run(*args, "--scenes", f"synth-0002,{CORRUPT_SCENE}")
    assert result.exit_code == 3, result.output  # the corrupt scene's label run failed: no masks to fit
    assert "reconstruct: 1 of 2 scene(s) done (0 finished before), 1 failed" in result.stderr
    metrics = json.loads((root / "synth-0002" / "recon" / "metrics.json").read_text())
    assert metrics["iters"] == 2 and (root / "synth-0002" / "recon" / "gaussians.ply").is_file()
    scenes = json.loads((root / "summary.json").read_text())["stages"]["reconstruct"]["scenes"]
    assert scenes["synth-0002"]["result"]["iters"] == 2 and "instance mask not found" in scenes[CORRUPT_SCENE]["error"]
    again = run(*args, "--scenes", "synth-0002")
    assert again.exit_code == 0 and "1 of 1 scene(s) done (1 finished before)" in again.stderr
    summary = json.loads((root / "summary.json").read_text())["stages"]
    assert sorted(summary["reconstruct"]["scenes"]) == ["synth-0002", CORRUPT_SCENE]  # earlier selections kept
    assert summary["label"]["totals"]["done"] == 2  # the label stage's record is untouched


def test_a_driver_killed_mid_run_resumes_from_disk(local_root, three_scenes, tmp_path):
    """SIGKILL the driver while its worker labels a scene: the worker exits with it, the re-run finishes the same bytes."""
    import subprocess
    import sys

    reference, _ = local_root
    root = tmp_path / "crashed"
    command = [sys.executable, "-m", "ovrecon.cli.main", "-q", "label", "--dataroot", str(three_scenes), "--scenes",
               "synth-0001", "--out", str(root), "--segmenter", "box"]
    driver = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while driver.poll() is None and not any((root / "synth-0001" / "boxes").glob("*.json")):
        assert time.monotonic() < deadline
        time.sleep(0.01)
    driver.kill()
    driver.wait()
    assert len(list((root / "synth-0001" / "boxes").glob("*.json"))) < 2, "the run ended before the kill"
    again = run("label", "--dataroot", three_scenes, "--scenes", "synth-0001", "--out", root, *BOX)
    assert again.exit_code == 0, again.output
    assert "1 of 1 scene(s) done (0 finished before)" in again.stderr
    assert not list(root.rglob(".*.tmp"))
    assert_same_labels(root / "synth-0001", reference / "synth-0001")
