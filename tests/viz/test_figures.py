"""`ovrecon.viz.figures` and `ovrecon show`: the drawing checked against the geometry, not pixels at random."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from ovrecon.cli.main import cli
from ovrecon.viz.figures import (FILL_ALPHA, GT_COLOURS, PSEUDO_COLOURS, RunView, box_edges_pixels, camera_rows,
                                 draw_keyframe, score_curves)


def run_cli(*args):
    return CliRunner().invoke(cli, list(map(str, args)))


@pytest.fixture(scope="module")
def figure(gt_run_no_recon):
    view = RunView(gt_run_no_recon.root)
    sample = view.samples[0]
    data = view.keyframe(sample)
    return gt_run_no_recon, sample, data, draw_keyframe(data)


def _near(image, xy, colour, radius=1) -> bool:
    """Whether some pixel within `radius` of canvas point xy has exactly `colour`."""
    x, y = int(np.floor(xy[0])), int(np.floor(xy[1]))
    patch = image[max(0, y - radius):y + radius + 1, max(0, x - radius):x + radius + 1]
    return bool((patch == np.array(colour, np.uint8)).all(-1).any())


def test_rig_layout_follows_the_devkit():
    rows = camera_rows(["CAM_FRONT", "CAM_BACK", "CAM_FRONT_LEFT", "CAM_FRONT_RIGHT", "CAM_BACK_LEFT", "CAM_BACK_RIGHT"])
    assert rows == [["CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT"], ["CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT"]]
    assert camera_rows(["CAM_FRONT", "left_cam"]) == [[None, "CAM_FRONT", None], ["left_cam", None, None]]


def test_outcomes_are_evaluates_matching(figure):
    run, sample, data, _ = figure
    miss = run.missed[sample.token]
    assert data.outcomes.gt[miss[0]] == "missed"
    assert data.outcomes.predictions[-1] == "fp"  # the invented box
    assert data.outcomes.predictions.count("tp") >= 5


def test_missed_gt_corners_land_where_the_camera_projects_them(figure):
    run, sample, data, fig = figure
    index, channel = run.missed[sample.token]
    panel = fig.panels[channel]
    camera = sample.camera(channel).scaled(panel.width, panel.height)
    assert panel.camera.K == pytest.approx(camera.K)
    box = sample.annotations[index].box
    proj = camera.project(box.corners())
    assert proj.valid.all()
    canvas = panel.pixel_to_canvas(proj.uv)
    hits = [_near(fig.image, xy, GT_COLOURS["missed"]) for xy in canvas]
    assert sum(hits) >= 6, hits  # a corner may be overdrawn by a nearer box's edge
    assert _all_corners_drawn(data, index, channel)  # drawn alone, every corner
    # The edges the figure draws start and end at the same corners.
    ends = np.array([e for seg in box_edges_pixels(camera, box) for e in seg])
    assert all(np.min(np.hypot(*(ends - uv).T)) < 1e-6 for uv in proj.uv)


def test_bev_cells_take_the_matching_colour(figure):
    run, sample, data, fig = figure
    bev = fig.panels["bev"]
    grid = bev.grid

    def expected_and_actual(box, colour):
        (row,), (col,) = (np.floor(v).astype(int) for v in grid.xy_to_cell(box.center[:1], box.center[1:2]))
        x, y = bev.cell_to_canvas(row, col)
        under = fig.bev_under[y - bev.y, x - bev.x].astype(float)
        return (1 - FILL_ALPHA) * under + FILL_ALPHA * np.array(colour), fig.image[y, x].astype(float)

    cases = [(sample.annotations[run.missed[sample.token][0]].box, GT_COLOURS["missed"]),
             (run.false_positive[sample.token], PSEUDO_COLOURS["fp"])]
    tp = next(k for k, o in enumerate(data.outcomes.predictions)
              if o == "tp" and data.predictions[k].label == "car" and np.hypot(*data.predictions[k].box.center[:2]) < 40)
    cases.append((data.predictions[tp].box, PSEUDO_COLOURS["tp"]))
    for box, colour in cases:
        expected, actual = expected_and_actual(box, colour)
        assert actual == pytest.approx(expected, abs=1.01), (colour, actual, expected)


def test_score_curves_end_at_evaluates_recall_and_precision(gt_run_no_recon):
    from ovrecon.evaluate import EvalBox, SampleEval, evaluate_samples

    view = RunView(gt_run_no_recon.root)
    samples = []
    for s in view.samples:
        d = view.keyframe(s)
        samples.append(SampleEval(s.token, list(d.gt), list(d.predictions)))
    report = evaluate_samples(samples)
    curves = score_curves(samples)
    vehicle = report["boxes"]["vehicle"]["iou>=0.3"]
    assert curves["vehicle"]["recall"][-1] == pytest.approx(vehicle["recall"])
    assert curves["vehicle"]["precision"][-1] == pytest.approx(vehicle["precision"])
    assert curves["vehicle"]["score"] == sorted(curves["vehicle"]["score"], reverse=True)
    assert {"vehicle", "base"} <= set(curves)
    assert isinstance(samples[0].gt[0], EvalBox)


def test_show_writes_one_figure_per_keyframe_with_the_reconstruction(gt_run, tmp_path):
    from PIL import Image

    result = run_cli("show", gt_run.root, "--out", tmp_path / "show")
    assert result.exit_code == 0, result.output
    paths = result.output.split()
    assert len(paths) == 2 and all(p.endswith(".png") for p in paths)
    first = np.asarray(Image.open(paths[0]))
    second = np.asarray(Image.open(paths[1]))
    assert first.shape[0] > second.shape[0]  # the rendered keyframe has its render rows and BEV occupancy
    view = RunView(gt_run.root)
    fig = draw_keyframe(view.keyframe(view.samples[0]))
    assert {"render:CAM_FRONT", "bev:occupancy"} <= set(fig.panels)


def test_show_selects_keyframes_by_index_and_token(gt_run_no_recon, tmp_path):
    token = gt_run_no_recon.scene.samples[1].token
    result = run_cli("show", gt_run_no_recon.root, "1", token, "--out", tmp_path)
    assert result.exit_code == 0, result.output
    assert result.output.split() == [str(tmp_path / f"{token}.png")] * 2


def test_show_raster_run_draws_student_beside_gt(gt_run_no_recon, tmp_path):
    import shutil

    raster_run = tmp_path / "predict"
    shutil.copytree(gt_run_no_recon.root, raster_run)
    shutil.rmtree(raster_run / "boxes")
    view = RunView(raster_run)
    assert view.mode == "raster"
    fig = draw_keyframe(view.keyframe(view.samples[0]))
    assert {"bev", "bev:gt"} <= set(fig.panels)


@pytest.mark.parametrize("args, message", [
    (("/nonexistent/run",), "no such run directory"),
    (("{tmp}",), "not an ovrecon run directory"),
    (("{run}", "99"), "no keyframe '99'"),
])
def test_show_bad_input_is_one_line(gt_run_no_recon, tmp_path, args, message):
    args = [a.format(tmp=tmp_path, run=gt_run_no_recon.root) for a in args]
    result = run_cli("show", *args, "--out", tmp_path / "out")
    assert result.exit_code == 1
    assert message in result.output and len(result.output.strip().splitlines()) == 1


@pytest.mark.fixture_data
def test_show_real_keyframe(real_pkl, tmp_path):
    from viz.conftest import make_gt_run

    run = make_gt_run(real_pkl, None, tmp_path / "run", keyframes=1)
    view = RunView(run.root)
    fig = draw_keyframe(view.keyframe(view.samples[0]))
    sample = view.samples[0]
    index, channel = run.missed[sample.token]
    assert _all_corners_drawn(view.keyframe(sample), index, channel)
    assert fig.image.shape[1] > 3 * 480


def test_evaluate_links_the_worst_keyframes_and_the_score_curves(gt_run_no_recon, tmp_path):
    import json
    import shutil

    run = tmp_path / "run"
    shutil.copytree(gt_run_no_recon.root, run)
    result = run_cli("evaluate", run, "--figures", "1", "--json")
    assert result.exit_code == 0, result.output
    report = json.loads(result.output.strip().splitlines()[-1])
    worst = min(report["sample_vehicle_iou"], key=lambda t: report["sample_vehicle_iou"][t])
    markdown = (run / "report.md").read_text()
    assert f"(show/{worst}.png)" in markdown and "(show/score_curves.png)" in markdown
    assert (run / "show" / f"{worst}.png").is_file() and (run / "show" / "score_curves.png").is_file()
    assert len(list((run / "show").glob("*.png"))) == 2


@pytest.mark.fixture_data
def test_show_v0x_keyframes_with_missing_files(tmp_path):
    """mmdet3d v0.x infos of scene-0103: fdc39b23 has its LiDAR but no images, 3950bd41 its images but no LiDAR."""
    from pathlib import Path

    from viz.conftest import make_gt_run

    infos = Path(__file__).resolve().parents[2].parent / "shared/fixtures/nuscenes-scene-0103/nuscenes_infos_val.pkl"
    if not infos.is_file():
        pytest.skip(f"v0.x fixture not found at {infos} (../shared is absent in a fresh clone)")
    tokens = ("fdc39b23ab4242eda6ec5e1e6574fe33", "3950bd41f74548429c0f7700ff3d8269")
    run = make_gt_run(infos, "n008-2018-08-01-15-16-36-0400-0", tmp_path / "run", tokens=tokens)
    result = run_cli("show", run.root, *tokens, "--out", tmp_path / "show")
    assert result.exit_code == 0, result.output
    assert [p.rsplit("/", 1)[-1] for p in result.stdout.split()] == [f"{t}.png" for t in tokens]
    assert "drawn without LiDAR" in result.stderr
    view = RunView(run.root)
    for sample in view.select(tokens):
        index, channel = run.missed[sample.token]
        assert _all_corners_drawn(view.keyframe(sample), index, channel)


def _all_corners_drawn(data, index: int, channel: str) -> bool:
    """Draw GT box `index` alone (a missed box) and check that all its corners carry its colour where the camera puts them."""
    import dataclasses

    from ovrecon.evaluate import BoxOutcomes

    alone = dataclasses.replace(data, predictions=(), gt=(data.gt[index],), masks={},
                                outcomes=BoxOutcomes((), ("missed",)))
    fig = draw_keyframe(alone)
    panel = fig.panels[channel]
    proj = data.sample.camera(channel).scaled(panel.width, panel.height).project(data.gt[index].box.corners())
    return proj.valid.all() and all(_near(fig.image, xy, GT_COLOURS["missed"]) for xy in panel.pixel_to_canvas(proj.uv))
