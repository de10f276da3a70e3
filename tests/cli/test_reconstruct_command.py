"""``ovrecon reconstruct``: the options reach the library's config (the optimisation is tested in tests/splat)."""

import pytest
from click.testing import CliRunner

from ovrecon.cli.main import cli


def run(*args):
    return CliRunner().invoke(cli, list(map(str, args)))


@pytest.mark.parametrize("args, expected", [((), 3), (("--sh-degree", "0"), 0), (("--sh-degree", "3"), 3)])
def test_sh_degree_reaches_the_config(data_samples, tmp_path, monkeypatch, args, expected):
    import ovrecon.splat.reconstruct as recon

    seen = {}

    def fake(scene, labels_dir, out, config):
        seen.update(scene=scene.name, config=config)
        return {"gaussians": 0}

    monkeypatch.setattr(recon, "reconstruct", fake)
    result = run("reconstruct", "synth-0001", "--labels", tmp_path, "--dataroot", data_samples, *args)
    assert result.exit_code == 0, result.output
    assert seen["scene"] == "synth-0001" and seen["config"].sh_degree == expected


def test_sh_degree_other_than_0_or_3_is_refused(data_samples, tmp_path):
    result = run("reconstruct", "synth-0001", "--labels", tmp_path, "--dataroot", data_samples, "--sh-degree", "2")
    assert result.exit_code == 2
    assert "Invalid value for '--sh-degree': '2' is not one of '0', '3'." in result.output
