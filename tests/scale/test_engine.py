import os

import pytest

from ovrecon.errors import ConfigError
from ovrecon.scale.engine import LocalEngine, Task, error_line, get_engine
from support import scale_tasks


def test_local_engine_returns_every_result_once():
    tasks = [Task(f"t{i}", {"x": i}) for i in range(7)]
    results = {r.key: r for r in LocalEngine(jobs=2).run(scale_tasks.square, tasks)}
    assert sorted(results) == sorted(t.key for t in tasks)
    assert all(r.ok and r.attempts == 1 and r.error is None for r in results.values())
    assert {k: r.value["value"] for k, r in results.items()} == {f"t{i}": i * i for i in range(7)}
    pids = {r.value["pid"] for r in results.values()}
    assert len(pids) <= 2 and os.getpid() not in pids  # long-lived workers, not the driver


def test_an_exception_fails_its_task_only_with_one_line():
    results = {r.key: r for r in LocalEngine(jobs=2).run(scale_tasks.fail_on_odd, [Task(str(i), {"x": i}) for i in range(4)])}
    assert [k for k, r in sorted(results.items()) if not r.ok] == ["1", "3"]
    assert results["1"].error == "ValueError: odd input 1 second line"
    assert results["1"].attempts == 1  # an exception is not retried in the same run
    assert results["2"].ok and results["2"].value == {"value": 2}


def test_a_killed_worker_is_replaced_and_its_task_retried(tmp_path):
    tasks = [Task("a", {"x": 1, "marker": str(tmp_path / "a")}), Task("b", {"x": 2, "marker": str(tmp_path / "b")})]
    results = {r.key: r for r in LocalEngine(jobs=2, max_retries=1).run(scale_tasks.die_once, tasks)}
    assert all(r.ok and r.attempts == 2 for r in results.values())
    for key in "ab":  # the retry ran in a new worker, not in the one that died
        assert results[key].value["pid"] != int((tmp_path / key).read_text())


def test_a_task_that_always_kills_its_worker_gives_up_after_max_retries():
    (result,) = LocalEngine(jobs=1, max_retries=2).run(scale_tasks.die_always, [Task("x", {})])
    assert not result.ok and result.attempts == 3
    assert result.error == "worker died 3 times (exit code -9); giving up after max_retries=2"


def test_engine_options_are_checked():
    with pytest.raises(ConfigError, match="jobs: expected at least 1, got 0"):
        LocalEngine(jobs=0)
    with pytest.raises(ConfigError, match="max_retries: expected 0 or more, got -1"):
        LocalEngine(max_retries=-1)
    with pytest.raises(ConfigError, match="--address applies to --engine ray only"):
        get_engine("local", address="auto")
    with pytest.raises(ConfigError, match="unknown engine 'spark'"):
        get_engine("spark")


def test_ray_engine_without_ray_says_how_to_install(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(ConfigError, match=r"--engine ray needs Ray, an optional extra: "
                                          r"pip install -c constraints.txt -e '\.\[distributed\]'"):
        get_engine("ray")


def test_error_line():
    assert error_line(ValueError("a\n  b")) == "ValueError: a b"
    assert error_line(ConfigError("bad value")) == "bad value"
    assert len(error_line(RuntimeError("x" * 900))) == 500
