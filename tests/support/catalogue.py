"""Helpers of the bad-input catalogue (tests/reliability): a workspace per case and the checks every case
gets (exit code, words of the message, no traceback, nothing written outside the output folder,
nothing half-written inside it)."""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from click.testing import CliRunner

from ovrecon.cli.main import cli

DATA_SAMPLES = Path(__file__).resolve().parents[2] / "data_samples"
SCENE = "synth-0001"  # the bundled data_samples scene


@dataclass
class Workspace:
    """Folders of one case: ``tmp`` holds everything; the command may write only under ``out``."""

    tmp: Path
    template: Path | None = None
    labeled: Path | None = None
    allowed: list = field(default_factory=list)  # extra folders a command may write (the scene index)

    @property
    def out(self) -> Path:
        return self.tmp / "out"

    @property
    def work(self) -> Path:
        return self.tmp / "work"

    def tiny(self) -> Path:
        """A fresh copy of the tiny nuScenes dataset (3 keyframes, empty images)."""
        root = self.tmp / "data"
        if not root.exists():
            shutil.copytree(self.template, root, ignore=shutil.ignore_patterns(".ovrecon-index"))
        self.allowed.append(root / ".ovrecon-index")
        return root

    def data_samples(self) -> Path:
        """data_samples with its own copy of the tables (sensor folders linked, not copied)."""
        root = self.tmp / "ds"
        if not root.exists():
            root.mkdir()
            shutil.copytree(DATA_SAMPLES / "v1.0-mini", root / "v1.0-mini")
            for name in ("samples", "sweeps", "maps", "gt"):
                if (DATA_SAMPLES / name).exists():
                    (root / name).symlink_to(DATA_SAMPLES / name)
        self.allowed.append(root / ".ovrecon-index")
        return root

    def labeled_run(self, dest: Path | None = None) -> Path:
        """A copy of the labeled data_samples run (at `out` by default)."""
        dest = dest or self.out
        shutil.copytree(self.labeled, dest, ignore=shutil.ignore_patterns(".lock"))
        return dest


def edit_table(root: Path, table: str, edit) -> None:
    """Apply `edit(rows)` to ``<root>/v1.0-mini/<table>.json`` (it may change rows in place or return new ones)."""
    path = root / "v1.0-mini" / f"{table}.json"
    rows = json.loads(path.read_text())
    result = edit(rows)
    path.write_text(json.dumps(rows if result is None else result))


def snapshot(folder: Path, skip: list) -> dict:
    """Return {path: (size, mtime_ns)} of every file under `folder`, leaving out the folders in `skip`."""
    found = {}
    skip = [os.path.realpath(s) for s in skip]
    for dirpath, dirnames, filenames in os.walk(folder):
        real = os.path.realpath(dirpath)
        if any(real == s or real.startswith(s + os.sep) for s in skip):
            dirnames[:] = []
            continue
        for name in filenames:
            p = Path(dirpath) / name
            st = p.lstat()
            found[str(p)] = (st.st_size, st.st_mtime_ns)
    return found


def invoke(args, workdir: Path, env: dict | None = None):
    os.makedirs(workdir, exist_ok=True)
    old = os.getcwd()
    os.chdir(workdir)
    try:
        return CliRunner().invoke(cli, [str(a) for a in args], env=env)
    finally:
        os.chdir(old)


def check_result(result, code: int, words, ws: Workspace, before: dict, out_before: dict | None = None) -> None:
    """The catalogue's checks, the same for every case."""
    output = result.output
    assert result.exit_code == code, f"exit {result.exit_code}, expected {code}:\n{output}"
    assert result.exception is None or isinstance(result.exception, SystemExit), \
        f"unhandled {type(result.exception).__name__}: {result.exception}"
    assert "Traceback" not in output
    for word in words:
        assert word in output, f"{word!r} not in the message:\n{output}"
    if code:
        errors = [line for line in result.stderr.splitlines() if "Error:" in line]
        assert len(errors) == 1, result.stderr  # one line, whatever logging came before it
    after = snapshot(ws.tmp, [ws.out, *ws.allowed])
    changed = sorted(set(after.items()) ^ set(before.items()))
    assert not changed, f"written outside the output folder: {changed[:5]}"
    if ws.out.is_dir():
        out_after = snapshot(ws.out, [])
        for name, stat in out_after.items():  # what the command wrote (the case's planted inputs left aside)
            p = Path(name)
            assert not p.name.endswith(".tmp"), f"half-written file left: {p}"
            if p.suffix == ".json" and (out_before or {}).get(name) != stat:
                json.loads(p.read_text())  # whole files only
