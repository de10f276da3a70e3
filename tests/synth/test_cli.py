"""`ovrecon synth` on the command line: clear errors for bad arguments, tables-only runs."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from ovrecon.cli.main import cli


@pytest.mark.parametrize(
    "args, message",
    [
        (["--image-size", "0x0"], "image size must be at least 16x16 pixels, got 0x0"),
        (["--image-size", "wide"], "expected WIDTHxHEIGHT such as 1600x900, got 'wide'"),
        (["--classes", "car,unicorn"], "unknown class 'unicorn'; choose from car, truck"),
        (["--sweeps", "10"], "10 is not in the range 0<=x<=9"),
        (["--samples", "0"], "0 is not in the range x>=1"),
        (["--clutter", "5"], "5.0 is not in the range 0<=x<=4"),
    ],
)
def test_bad_arguments_exit_2_with_a_clear_message(tmp_path, args, message):
    result = CliRunner().invoke(cli, ["synth", str(tmp_path / "out"), *args])
    assert result.exit_code == 2
    assert message in result.output
    assert not (tmp_path / "out").exists()


def test_tables_only_run_and_refusal_to_overwrite(tmp_path):
    out = tmp_path / "ds"
    args = ["-q", "synth", str(out), "--samples", "3", "--sweeps", "1", "--no-sensors", "--classes", "car",
            "--classes", "stroller", "--seed", "3"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert summary["counts"]["sample"] == 3 and summary["counts"]["sample_data"] == 3 * (2 + 6)
    assert not (out / "samples").exists() and not (out / "gt").exists()
    instances = json.loads((out / "v1.0-mini/instance.json").read_text())
    names = {c["token"]: c["name"] for c in json.loads((out / "v1.0-mini/category.json").read_text())}
    assert {names[i["category_token"]] for i in instances} == {"vehicle.car", "human.pedestrian.stroller"}
    again = CliRunner().invoke(cli, args)
    assert again.exit_code == 2 and "already exists; pass --force to overwrite" in again.output
