"""The notebooks run headless, top to bottom, on the bundled scene."""

from pathlib import Path

import pytest

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["01_label_a_scene.ipynb"])
def test_notebook_runs(name, data_samples, monkeypatch):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    monkeypatch.setenv("OVRECON_DATAROOT", str(data_samples))
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    outputs = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    assert "vehicle BEV IoU on this keyframe" in outputs
    assert "green: true positive" in outputs  # the show figure cell (ovrecon.viz.figures)
