import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ovrecon.bev import rasterize_boxes, rasterize_boxes_reference
from ovrecon.bev.rasterize import footprints, rasterize_annotations
from ovrecon.dataset.model import Annotation
from ovrecon.errors import FrameMismatchError, InvalidValueError
from ovrecon.geometry import BEVGrid, Box3D

CLASSES = ("car", "truck", "pedestrian")


def test_cell_centre_rule_on_an_axis_aligned_box():
    grid = BEVGrid()
    # x in [0.1, 1.1], y in [-0.4, 0.6]: centres x = 0.25, 0.75 (rows 99, 98), y = -0.25, 0.25 (cols 100, 99).
    box = Box3D.from_yaw([0.6, 0.1, 0.5], [1.0, 1.0, 1.0], 0.0, "ego")
    r = rasterize_boxes([box], ["car"], CLASSES, grid, [3])
    rows, cols = np.nonzero(r.channel("car"))
    assert sorted(zip(rows.tolist(), cols.tolist())) == [(98, 99), (98, 100), (99, 99), (99, 100)]
    assert r.instance[98, 99] == 1 and r.visibility[99, 100] == 3 and r.labels.sum() == 4
    assert r.labels.dtype == np.uint8 and r.instance.dtype == np.int32 and r.visibility.dtype == np.uint8


def test_front_is_row_zero_and_left_is_column_zero():
    box = Box3D.from_yaw([49.0, 49.0, 0.5], [1.0, 1.0, 1.0], 0.0, "ego")
    r = rasterize_boxes([box], ["car"], CLASSES)
    rows, cols = np.nonzero(r.labels[0])
    assert rows.max() < 3 and cols.max() < 3


def test_overlap_rules_and_unknown_labels():
    a = Box3D.from_yaw([0, 0, 0.5], [2, 2, 1], 0.0, "ego")
    b = Box3D.from_yaw([0.5, 0, 0.5], [2, 2, 1], 0.3, "ego")
    cone = Box3D.from_yaw([10, 10, 0.5], [2, 2, 1], 0.0, "ego")
    r = rasterize_boxes([a, b, cone], ["car", "truck", "traffic_cone"], CLASSES, visibility=[4, 1, 2])
    both = (r.channel("car") > 0) & (r.channel("truck") > 0)
    assert both.any() and (r.instance[both] == 2).all() and (r.visibility[both] == 4).all()
    assert r.instance.max() == 2 and r.empty_boxes == ()


def test_tiny_and_outside_boxes_are_reported():
    tiny = Box3D.from_yaw([0.0, 0.0, 0.5], [0.1, 0.1, 1], 0.0, "ego")  # between cell centres
    far = Box3D.from_yaw([80.0, 0.0, 0.5], [2, 4, 1], 0.0, "ego")
    r = rasterize_boxes([tiny, far], ["car", "car"], CLASSES)
    assert r.empty_boxes == (0, 1) and r.labels.sum() == 0


def test_bad_input_messages():
    box = Box3D.from_yaw([0, 0, 0], [1, 1, 1], 0.0, "ego")
    with pytest.raises(InvalidValueError, match="labels: 2 labels for 1 boxes"):
        rasterize_boxes([box], ["car", "car"], CLASSES)
    with pytest.raises(InvalidValueError, match=r"visibility: tokens must be 0..4, got \[7\]"):
        rasterize_boxes([box], ["car"], CLASSES, visibility=[7])
    with pytest.raises(FrameMismatchError, match="boxes\\[0\\]: BEV rasters are in the 'ego' frame, box is in 'lidar'"):
        rasterize_boxes([Box3D.from_yaw([0, 0, 0], [1, 1, 1], 0.0, "lidar")], ["car"], CLASSES)
    with pytest.raises(InvalidValueError, match="classes: duplicate names"):
        rasterize_boxes([box], ["car"], ("car", "car"))
    with pytest.raises(ValueError, match="wlh: values must be > 0"):
        Box3D.from_yaw([0, 0, 0], [0, 1, 1], 0.0, "ego")


def test_empty_input_gives_empty_rasters():
    r = rasterize_boxes([], [], CLASSES)
    assert r.labels.shape == (3, 200, 200) and r.labels.sum() == 0 and r.instance.max() == 0


def test_footprints_match_box3d():
    rng = np.random.default_rng(0)
    boxes = [Box3D.from_yaw(rng.uniform(-5, 5, 3), rng.uniform(0.5, 5, 3), rng.uniform(-4, 4), "ego") for _ in range(20)]
    np.testing.assert_allclose(footprints(boxes), np.stack([b.footprint() for b in boxes]), atol=1e-12)


def test_annotations_use_detection_class_and_visibility():
    ann = Annotation("a", Box3D.from_yaw([0, 0, 0.5], [2, 4, 1], 0.0, "ego"), "vehicle.bus.rigid", visibility=2)
    r = rasterize_annotations([ann], ("bus",))
    assert r.labels[0].sum() == 32 and set(np.unique(r.visibility)) == {0, 2}


box_strategy = st.tuples(
    st.floats(-60, 60), st.floats(-60, 60), st.floats(0.2, 15), st.floats(0.2, 8), st.floats(-np.pi, np.pi),
    st.sampled_from(CLASSES), st.integers(0, 4),
)


def _near_an_edge(boxes, grid, rows, cols, tol=1e-9):
    x, y = grid.cell_to_xy(rows, cols)
    for xi, yi in zip(x, y):
        near = False
        for b in boxes:
            fp = b.footprint()
            for k in range(4):
                a, c = fp[k], fp[(k + 1) % 4]
                t = np.clip(np.dot([xi, yi] - a, c - a) / np.dot(c - a, c - a), 0, 1)
                near |= np.hypot(*([xi, yi] - (a + t * (c - a)))) < tol
        if not near:
            return False
    return True


@settings(max_examples=60, deadline=None)
@given(st.lists(box_strategy, min_size=0, max_size=12))
def test_fast_path_matches_point_in_polygon_reference(specs):
    grid = BEVGrid()
    boxes = [Box3D.from_yaw([x, y, 0.5], [w, l, 1.0], yaw, "ego") for x, y, l, w, yaw, _, _ in specs]
    labels = [s[5] for s in specs]
    vis = [s[6] for s in specs]
    fast = rasterize_boxes(boxes, labels, CLASSES, grid, vis)
    ref = rasterize_boxes_reference(boxes, labels, CLASSES, grid, vis)
    for name in ("labels", "instance", "visibility"):
        diff = getattr(fast, name) != getattr(ref, name)
        if diff.any():  # only cell centres exactly on an edge may differ between the two rules
            idx = np.nonzero(diff)
            assert _near_an_edge(boxes, grid, idx[-2], idx[-1]), name


def test_polygon_rule_fills_cvt_pixels_boundary_included():
    # Footprint x in [-1, 1], y in [-0.5, 0.5]: CVT pixels v = 100 - 2x in [98, 102], u = 100 - 2y in [99, 101].
    box = Box3D.from_yaw([0.0, 0.0, 0.5], [1.0, 2.0, 1.0], 0.0, "ego")
    poly = rasterize_boxes([box], ["car"], ["car"], rule="polygon")
    rows, cols = np.nonzero(poly.channel("car"))
    assert (rows.min(), rows.max(), cols.min(), cols.max()) == (98, 102, 99, 101) and len(rows) == 15
    assert poly.rule == "polygon" and poly.instance[100, 100] == 1
    centre = rasterize_boxes([box], ["car"], ["car"])
    rows, cols = np.nonzero(centre.channel("car"))
    assert (rows.min(), rows.max(), cols.min(), cols.max()) == (98, 101, 99, 100) and len(rows) == 8
    assert centre.rule == "centre"


def test_polygon_rule_rounds_vertices_half_to_even():
    # A vertex at v = 98.5 rounds to 98 (even), at v = 101.5 to 102: numpy's round, as CVT's ``.round()``.
    box = Box3D.from_yaw([0.0, 0.0, 0.5], [1.0, 1.5, 1.0], 0.0, "ego")  # x in [-0.75, 0.75]: v in [98.5, 101.5]
    rows, _ = np.nonzero(rasterize_boxes([box], ["car"], ["car"], rule="polygon").channel("car"))
    assert (rows.min(), rows.max()) == (98, 102)


def test_polygon_rule_on_a_rotated_box_covers_its_centre_rule_cells():
    box = Box3D.from_yaw([7.3, -4.1, 0.8], [1.9, 4.6, 1.6], 0.7, "ego")
    poly = rasterize_boxes([box], ["car"], ["car"], rule="polygon").channel("car")
    centre = rasterize_boxes([box], ["car"], ["car"]).channel("car")
    assert poly.sum() > centre.sum() > 0
    # CVT's pixels sit half a cell before ovrecon's (towards the front-left): shift to compare.
    shifted = np.zeros_like(poly)
    shifted[1:, 1:] = centre[:-1, :-1]
    assert (poly[shifted > 0] > 0).mean() > 0.95


def test_unknown_raster_rule_is_refused():
    box = Box3D.from_yaw([0.0, 0.0, 0.5], [1.0, 2.0, 1.0], 0.0, "ego")
    with pytest.raises(InvalidValueError, match="raster rule: expected one of centre, polygon, got 'fill'"):
        rasterize_boxes([box], ["car"], ["car"], rule="fill")
    from ovrecon.errors import ConfigError
    from ovrecon.pipeline.config import LabelConfig

    with pytest.raises(ConfigError, match="raster_rule must be one of centre, polygon"):
        LabelConfig(raster_rule="fill")
    assert LabelConfig.from_dict(LabelConfig(raster_rule="polygon").to_dict()).raster_rule == "polygon"


def test_polygon_rule_with_no_boxes():
    raster = rasterize_boxes([], [], ["car"], rule="polygon")
    assert raster.labels.sum() == 0 and raster.rule == "polygon"
