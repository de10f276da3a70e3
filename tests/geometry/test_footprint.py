"""Footprint IoU and overlap of rotated boxes against a dense point-sampling reference."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ovrecon.geometry import Box3D
from ovrecon.geometry.footprint import bev_iou, footprint_overlap, polygon_area


def _dense_overlap(a, b, n=400):
    lo = np.minimum(a.footprint().min(0), b.footprint().min(0))
    hi = np.maximum(a.footprint().max(0), b.footprint().max(0))
    xs, ys = np.meshgrid(np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n))
    pts = np.c_[xs.ravel(), ys.ravel(), np.full(n * n, a.center[2])]
    ina, inb = a.contains(pts), b.contains(pts)
    return (ina & inb).sum() / max((ina | inb).sum(), 1), (ina & inb).sum() / max(min(ina.sum(), inb.sum()), 1)


@settings(max_examples=30, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-np.pi, np.pi), st.floats(0.5, 5), st.floats(0.5, 5))
def test_iou_and_cover_match_dense_sampling(dx, dy, yaw, w, l):
    a = Box3D.from_yaw([0, 0, 1], [1.9, 4.6, 1.6], 0.3, "ego")
    b = Box3D.from_yaw([dx, dy, 1], [w, l, 1.6], yaw, "ego")
    iou, cover = footprint_overlap(a, b)
    ref_iou, ref_cover = _dense_overlap(a, b)
    assert iou == pytest.approx(ref_iou, abs=0.02)
    assert cover == pytest.approx(ref_cover, abs=0.03)
    assert bev_iou(a, b) == pytest.approx(iou, abs=1e-12)


def test_polygon_area_and_disjoint_boxes():
    assert polygon_area(np.array([[0, 0], [2, 0], [2, 3], [0, 3]], float)) == pytest.approx(6.0)
    assert polygon_area(np.zeros((2, 2))) == 0.0
    a = Box3D.from_yaw([0, 0, 1], [2, 4, 1], 0.0, "ego")
    assert footprint_overlap(a, Box3D.from_yaw([10, 0, 1], [2, 4, 1], 0.0, "ego")) == (0.0, 0.0)
    assert footprint_overlap(a, a) == pytest.approx((1.0, 1.0))
