"""--engine ray on a local two-CPU cluster started here: the local bytes, a killed actor retried, a corrupt scene."""

import json
import os

import pytest

from support.scale_runs import CORRUPT_SCENE, assert_same_labels, label_and_kill_once

ray = pytest.importorskip("ray", reason="Ray is an optional extra: pip install -c constraints.txt -e '.[distributed]'")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """One local cluster for the module (starting one takes seconds); Ray's files go to a temporary HOME."""
    home = os.environ.get("HOME")
    os.environ["HOME"] = str(tmp_path_factory.mktemp("ray-home"))  # Ray writes ~/.ray/auth_token
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(num_cpus=2, num_gpus=1, include_dashboard=False, log_to_driver=False)  # a logical GPU: placement only
    yield
    ray.shutdown()
    if home is not None:
        os.environ["HOME"] = home


@pytest.fixture(scope="module")
def local_reference(local_root):
    return local_root[0]


def test_ray_gives_the_local_bytes_and_reports_the_corrupt_scene(cluster, three_scenes, local_reference, tmp_path,
                                                                 monkeypatch):
    from click.testing import CliRunner

    from ovrecon.cli.main import cli

    monkeypatch.chdir(tmp_path)  # a relative --out: Ray's workers run in another working directory
    root = tmp_path / "ray"
    result = CliRunner().invoke(cli, ["label", "--dataroot", str(three_scenes), "--scenes", "all", "--engine", "ray",
                                      "--jobs", "2", "--out", "ray", "--segmenter", "box"])
    assert result.exit_code == 3, result.output
    scenes = json.loads((root / "summary.json").read_text())["stages"]["label"]["scenes"]
    assert {n: e["status"] for n, e in scenes.items()} == {"synth-0001": "done", "synth-0002": "done",
                                                           CORRUPT_SCENE: "failed"}
    assert ".pcd.bin" in scenes[CORRUPT_SCENE]["error"]
    assert json.loads((root / "dataset.json").read_text())["stages"]["label"]["engine"]["engine"] == "ray"
    for name in ("synth-0001", "synth-0002"):
        assert_same_labels(root / name, local_reference / name)


def test_a_killed_ray_worker_is_retried_with_the_same_bytes(cluster, three_scenes, local_reference, tmp_path):
    from ovrecon.scale.engine import RayEngine

    label_and_kill_once(three_scenes, "synth-0002", tmp_path / "killed", RayEngine(jobs=1, max_retries=2), local_reference)


def test_gpu_workers_get_their_gpu_and_the_pool_fits_the_cluster(cluster):
    """The cluster declares one (logical) GPU: three GPU workers asked for, one placed, each task sees GPU 0."""
    from ovrecon.scale.engine import RayEngine, Task
    from support import scale_tasks

    ray.cloudpickle.register_pickle_by_value(scale_tasks)  # Ray's workers cannot import tests/support
    results = list(RayEngine(jobs=3, gpus_per_worker=1).run(scale_tasks.visible_gpus, [Task(str(i), {}) for i in range(3)]))
    assert sorted(r.key for r in results) == ["0", "1", "2"]
    assert {r.value["cuda_visible_devices"] for r in results} == {"0"}
    assert len({r.value["pid"] for r in results}) == 1


def test_a_worker_the_cluster_cannot_place_is_refused(cluster):
    from ovrecon.errors import ConfigError
    from ovrecon.scale.engine import RayEngine, Task
    from ovrecon.scale.tasks import noop_task

    with pytest.raises(ConfigError, match=r"no room for one worker of 1 CPU\(s\) and 2 GPU\(s\)"):
        list(RayEngine(jobs=1, gpus_per_worker=2).run(noop_task, [Task("a", {"scene": "a"})]))
