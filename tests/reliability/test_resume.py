"""Interrupted runs: `reconstruct` killed with SIGKILL right after a mid-run checkpoint resumes to the same
final state as an uninterrupted run; a re-run of a finished reconstruction keeps its losses; stale
temporary files of a killed writer go when the next run takes the lock."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from support.catalogue import DATA_SAMPLES, SCENE

# A tiny schedule that still densifies (refine at steps 2, 5, 8) and checkpoints every 2 steps, on a
# coarse initialisation (a few hundred Gaussians within 20 m) so that the four runs take seconds.
CONFIG = ("dict(iters=10, ratio=0.1, render_width=16, nsweeps=1, checkpoint_every=2, "
          "densify=DensifyConfig(refine_start_iter=1, refine_stop_iter=10, refine_every=3, reset_every=100), "
          "init=InitConfig(voxel=3.0, object_voxel=1.0, max_range=20.0))")


def _config():
    from ovrecon.splat.model import DensifyConfig, InitConfig  # noqa: F401 (used by eval)
    from ovrecon.splat.reconstruct import ReconstructConfig

    return ReconstructConfig(**eval(CONFIG))


def _reconstruct(labels, out):
    from ovrecon.dataset import open_dataset
    from ovrecon.splat.reconstruct import reconstruct

    return reconstruct(open_dataset(DATA_SAMPLES).scene(SCENE), labels, out, _config())


KILLED_RUN = textwrap.dedent("""
    import os, signal, sys
    import torch
    torch.set_num_threads(int(sys.argv[3]))
    import ovrecon.splat.reconstruct as R
    from ovrecon.dataset import open_dataset
    from ovrecon.splat.model import DensifyConfig, InitConfig
    save = R._save_checkpoint
    def save_then_die(path, model, step, config, losses):
        save(path, model, step, config, losses)
        if step == 4:  # the checkpoint is whole on disk (atomic write); die as kill -9 would
            os.kill(os.getpid(), signal.SIGKILL)
    R._save_checkpoint = save_then_die
    R.reconstruct(open_dataset(sys.argv[4]).scene(sys.argv[5]), sys.argv[1], sys.argv[2], R.ReconstructConfig(**CONFIG))
""").replace("CONFIG", CONFIG)


def _tensors(path):
    import torch

    state = torch.load(path, weights_only=True)
    return state["step"], state["model"]["params"]


@pytest.mark.slow
def test_kill_9_after_a_checkpoint_resumes_to_the_uninterrupted_result(labeled_template, tmp_path):
    import torch

    labels = tmp_path / "labels"
    shutil.copytree(labeled_template, labels, ignore=shutil.ignore_patterns(".lock"))
    whole = _reconstruct(labels, tmp_path / "whole")

    out = tmp_path / "killed"
    proc = subprocess.run([sys.executable, "-c", KILLED_RUN, str(labels), str(out), str(torch.get_num_threads()),
                           str(DATA_SAMPLES), SCENE], capture_output=True, text=True, timeout=300)
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    step, _ = _tensors(out / "checkpoints" / "last.pt")
    assert step == 4 and not (out / "gaussians.ply").exists()

    resumed = _reconstruct(labels, out)
    assert (out / "gaussians.ply").read_bytes() == (tmp_path / "whole" / "gaussians.ply").read_bytes()
    _, params_whole = _tensors(tmp_path / "whole" / "checkpoints" / "last.pt")
    _, params_resumed = _tensors(out / "checkpoints" / "last.pt")
    assert params_whole.keys() == params_resumed.keys()
    for name in params_whole:
        assert torch.equal(params_whole[name], params_resumed[name]), name
    drop = {"wall_s"}
    assert {k: v for k, v in resumed.items() if k not in drop} == {k: v for k, v in whole.items() if k not in drop}

    again = _reconstruct(labels, out)  # a finished run: nothing left to do, the losses stay
    assert again["final_losses"] == whole["final_losses"] != {}
    assert json.loads((out / "metrics.json").read_text())["final_losses"] == whole["final_losses"]


def test_stale_temporaries_go_when_the_next_writer_takes_the_lock(tmp_path):
    from ovrecon.lock import locked

    run = tmp_path / "run"
    (run / "boxes").mkdir(parents=True)
    stale = [run / ".manifest.json.abc123.tmp", run / "boxes" / ".tok.json.x1.tmp"]
    for p in stale:
        p.write_text("half")
    keep = [run / "boxes" / "tok.json", run / "notes.tmp"]  # whole files, and a user's file not named as ours
    for p in keep:
        p.write_text("{}")
    with locked(run):
        assert not any(p.exists() for p in stale)
    assert all(p.exists() for p in keep)


def test_lock_is_reentrant_in_one_process_and_released_after(tmp_path):
    from ovrecon.errors import RunLockedError
    from ovrecon.lock import locked

    run = tmp_path / "run"
    with locked(run), locked(run):  # label -> propose: the same process takes it again
        probe = subprocess.run([sys.executable, "-c", "import sys\nfrom ovrecon.lock import locked\n"
                                "with locked(sys.argv[1]): pass", str(run)], capture_output=True, text=True)
        assert probe.returncode == 1 and "in use by another ovrecon process (pid " f"{os.getpid()})" in probe.stderr
        assert RunLockedError.__name__ in probe.stderr
    again = subprocess.run([sys.executable, "-c", "import sys\nfrom ovrecon.lock import locked\n"
                            "with locked(sys.argv[1]): print('ok')", str(run)], capture_output=True, text=True)
    assert again.stdout.strip() == "ok"


def test_a_failed_command_leaves_no_run_folder_behind(tmp_path):
    from ovrecon.lock import locked

    run = tmp_path / "new-run"
    with pytest.raises(ValueError):
        with locked(run):
            raise ValueError("bad option found before the first write")
    assert not run.exists()


def test_workers_exit_when_their_parent_is_killed(tmp_path):
    """A --jobs worker calls exit_with_parent: once the parent dies (kill -9) the worker goes too."""
    pid_file = tmp_path / "worker.pid"
    parent = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import os, subprocess, sys, time
        worker = subprocess.Popen([sys.executable, "-c",
            "import os, time\\nfrom ovrecon.workers import exit_with_parent\\nexit_with_parent({{}})\\n"
            "open({str(pid_file)!r}, 'w').write(str(os.getpid()))\\ntime.sleep(60)".format(os.getpid())])
        time.sleep(60)
    """)])
    deadline = time.time() + 30
    while not (pid_file.exists() and pid_file.read_text()) and time.time() < deadline:
        time.sleep(0.05)
    worker = int(pid_file.read_text())
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait()
    deadline = time.time() + 5
    while time.time() < deadline:
        try:
            os.kill(worker, 0)
        except ProcessLookupError:
            break
        with open(f"/proc/{worker}/stat") as f:  # a zombie (exited, not yet reaped by init) is gone too
            if f.read().split(")")[-1].split()[0] == "Z":
                break
        time.sleep(0.05)
    else:
        os.kill(worker, signal.SIGKILL)
        pytest.fail("the worker outlived its parent by 5 s")


def test_shared_scene_index_keeps_the_umask_mode(tmp_path):
    from ovrecon.dataset import open_dataset
    from support.tiny_nuscenes import write_tiny_nuscenes

    from ovrecon.atomic import _FILE_MODE

    root = write_tiny_nuscenes(tmp_path / "data")
    open_dataset(root)
    (index,) = (root / ".ovrecon-index").glob("*.sqlite")
    mode = index.stat().st_mode & 0o777
    assert mode == _FILE_MODE == 0o666 & ~_umask()  # as open() would create it, not mkstemp's 0600


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
