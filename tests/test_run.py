import json

import pytest

from ovrecon.errors import CorruptFileError, RunDirectoryError, UnsafePathError
from ovrecon.run import RunDirectory


def test_layout_and_is_done(tmp_path):
    run = RunDirectory(tmp_path / "run")
    assert run.proposal_path("abc") == tmp_path / "run" / "proposals" / "abc.json"
    assert run.bev_path("abc").name == "abc.npz" and run.boxes_path("abc").parent.name == "boxes"
    assert not run.is_done("abc")
    run.proposal_path("abc").parent.mkdir(parents=True)
    run.proposal_path("abc").write_text("{}")
    (run.proposals_dir / ".abc.json.x.tmp").write_text("")  # a temporary file is not a finished sample
    assert run.is_done("abc") and run.samples_done("proposals") == ["abc"]
    with pytest.raises(RunDirectoryError, match="unknown stage 'splat'"):
        run.stage_path("splat", "abc")
    with pytest.raises(UnsafePathError, match="sample token '../x' is not usable as a file name"):
        run.proposal_path("../x")


def test_manifest_merges_stages(tmp_path):
    run = RunDirectory(tmp_path)
    run.start(command="ovrecon propose s", scene="s", dataroot="/d")
    run.update_manifest(stage="proposals", config={"a": 1}, stage_info={"status": "running"})
    run.update_manifest(stage="boxes", stage_info={"status": "done"})
    run.update_manifest(stage="proposals", stage_info={"written": 3})
    m = json.loads(run.manifest_path.read_text())
    assert m["command"] == "ovrecon propose s" and m["scene"] == "s" and m["dataroot"] == "/d"
    assert m["stages"] == {"proposals": {"status": "running", "written": 3}, "boxes": {"status": "done"}}
    assert m["config"] == {"proposals": {"a": 1}} and "numpy" in m["versions"]
    assert run.stage_config("proposals") == {"a": 1}


def test_corrupt_manifest(tmp_path):
    (tmp_path / "manifest.json").write_text("[1")
    with pytest.raises(CorruptFileError, match="manifest.json: invalid JSON"):
        RunDirectory(tmp_path).read_manifest()
    f = tmp_path / "file"
    f.write_text("")
    with pytest.raises(RunDirectoryError, match="exists and is not a folder"):
        RunDirectory(f)


def test_the_dataroot_is_recorded_absolute(tmp_path, monkeypatch):
    """So `distill`, `evaluate` and `reconstruct` find the dataset from another working directory."""
    monkeypatch.chdir(tmp_path)
    run = RunDirectory(tmp_path / "run")
    run.start(command="label", dataroot="data", scene="s")
    assert run.read_manifest()["dataroot"] == str(tmp_path / "data")
