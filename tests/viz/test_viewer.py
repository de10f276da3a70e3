"""`ovrecon view`: the viser server, opened in a real headless Chromium, and its refusal of bad input."""

from __future__ import annotations

import io
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request

import numpy as np
import pytest
from click.testing import CliRunner

from ovrecon.cli.main import cli

viser = pytest.importorskip("viser", reason="the viz extra is not installed (pip install -c constraints.txt -e '.[viz]')")


def _port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_load_scene_holds_every_kind_of_node(gt_run):
    from ovrecon.viz.viewer import load_scene

    scene = load_scene(gt_run.root)
    assert scene.reference == gt_run.scene.samples[0].token and len(scene.keyframes) == 2
    kf = scene.keyframes[0]
    assert len(kf.sweeps) >= 2 and kf.sweeps[0][0].shape[1] == 3  # the keyframe and its earlier sweeps
    assert len(kf.gt) == len(gt_run.scene.samples[0].annotations) and kf.bev_rgba.shape == (200, 200, 4)
    assert {c[0] for c in kf.cameras} == set(gt_run.scene.samples[0].cameras)
    g = scene.gaussians
    assert g["centers"].shape == (2000, 3) and g["covariances"].shape == (2000, 3, 3)
    assert np.allclose(g["covariances"], g["covariances"].transpose(0, 2, 1), atol=1e-6)
    assert np.linalg.eigvalsh(g["covariances"].astype(np.float64)).min() > 0


def test_bev_texture_lies_under_its_boxes(gt_run):
    """A BEV cell shown by viser's image plane sits at that cell's centre, moved into the scene frame."""
    from ovrecon.geometry import BEVGrid
    from ovrecon.viz.viewer import _apply, texture_pixel_to_scene

    grid = BEVGrid()
    rows, cols = np.array([0, 10, 199, 57]), np.array([0, 180, 3, 120])
    x, y = grid.cell_to_xy(rows, cols)
    for sample in gt_run.scene.samples[:2]:
        T_ref_ego = gt_run.scene.samples[0].T_global_ego.inverse().matrix @ sample.T_global_ego.matrix
        shown = texture_pixel_to_scene(T_ref_ego, rows, cols, grid.size, 2 * grid.half_extent)
        expected = _apply(T_ref_ego, np.stack([x, y, np.full(len(x), 0.02)], -1))
        np.testing.assert_allclose(shown, expected, atol=1e-9)


def test_view_in_headless_chromium(gt_run, tmp_path):
    from PIL import Image

    from ovrecon.viz.browser import BrowserError, HeadlessPage, find_chromium
    from ovrecon.viz.viewer import serve

    if find_chromium() is None:
        pytest.skip("no Chromium: apt-get install chromium (scripts/system-deps.sh --browser does it as root)")
    viewer, _ = serve(gt_run.root, host="127.0.0.1", port=0)
    port = viewer.server.get_port()
    try:
        assert viewer.url == f"http://127.0.0.1:{port}/"
        names = set(viewer.nodes)
        for prefix in ("/lidar/kf_000/sweep_00", "/pseudo/kf_000", "/gt/kf_000", "/bev/kf_000",
                       "/cameras/kf_000/CAM_FRONT", "/gaussians"):
            assert any(n.startswith(prefix) for n in names), prefix
        try:
            page = HeadlessPage(960, 540, timeout=60)
            page.start()
        except BrowserError as exc:
            pytest.skip(f"Chromium cannot start here: {exc}")
        try:
            page.goto(viewer.url)
            deadline = time.monotonic() + 60
            while not viewer.server.get_clients():
                assert time.monotonic() < deadline, "the page never connected to the viser server"
                time.sleep(0.05)
            page.wait_for("document.querySelector('canvas') !== null", 60)
            page.wait_for("document.body.innerText.includes('pseudo boxes')", 60)  # the GUI (sent after the scene)
            time.sleep(1.0)
            png = page.screenshot()
        finally:
            page.close()
        (tmp_path / "view.png").write_bytes(png)
        image = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
        assert image.shape == (540, 960, 3)
        canvas_area = image[100:, :600]  # left of the GUI panel
        assert canvas_area.std() > 10 and len(np.unique(canvas_area.reshape(-1, 3), axis=0)) > 50
        # The slider's keyframe switch reaches the nodes: keyframe 1's boxes show, keyframe 0's hide.
        viewer.show_keyframe(1)
        assert viewer.nodes["/pseudo/kf_001"].visible and not viewer.nodes["/pseudo/kf_000"].visible
    finally:
        viewer.stop()
    deadline = time.monotonic() + 10
    while _port_open(port) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _port_open(port)


def test_view_command_prints_its_url_serves_the_page_and_stops_on_ctrl_c(gt_run_no_recon):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "ovrecon.cli.main", "-q", "view", str(gt_run_no_recon.root),
                             "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = ""
        while not line.startswith("ovrecon view: "):  # viser may print its own banner first
            line = proc.stdout.readline()
            assert line, proc.stderr.read()
        assert line.startswith("ovrecon view: http://127.0.0.1:"), line
        url = line.split()[2]
        with urllib.request.urlopen(url, timeout=10) as response:
            assert response.status == 200 and b"<html" in response.read(4096).lower()
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            assert proc.wait(20) == 0, proc.stderr.read()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            proc.stdout.close()
            proc.stderr.close()


def test_view_bad_run_is_one_line_and_starts_no_server(tmp_path, monkeypatch):
    started = []
    monkeypatch.setattr(viser, "ViserServer", lambda *a, **k: started.append(a) or pytest.fail("server started"))
    for path in (tmp_path / "missing", tmp_path):
        result = CliRunner().invoke(cli, ["view", str(path), "--port", "0"])
        assert result.exit_code == 1
        lines = result.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("Error: ") and str(path) in lines[0]
    assert not started


def test_label_reconstruct_and_distill_import_no_viz():
    code = ("import sys; import ovrecon.cli.label, ovrecon.cli.reconstruct, ovrecon.cli.distill, ovrecon.cli.show, "
            "ovrecon.cli.view, ovrecon.pipeline.label, ovrecon.evaluate; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('viser', 'matplotlib') or m.startswith('ovrecon.viz')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
