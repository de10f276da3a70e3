"""Box footprints in the xy plane: convex polygon clipping, areas, BEV IoU and overlap (numpy only)."""

from __future__ import annotations

import numpy as np

from ovrecon.geometry.box import Box3D


def clip_polygon(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Return subject [N, 2] clipped by the convex counter-clockwise polygon clip [M, 2] (Sutherland-Hodgman)."""
    out = subject
    for k in range(len(clip)):
        if len(out) == 0:
            break
        a, b = clip[k], clip[(k + 1) % len(clip)]
        edge = b - a
        side = edge[0] * (out[:, 1] - a[1]) - edge[1] * (out[:, 0] - a[0])
        new = []
        for i in range(len(out)):
            j = (i + 1) % len(out)
            pi, pj, si, sj = out[i], out[j], side[i], side[j]
            if si >= 0:
                new.append(pi)
            if (si >= 0) != (sj >= 0):
                t = si / (si - sj)
                new.append(pi + t * (pj - pi))
        out = np.array(new).reshape(-1, 2)
    return out


def polygon_area(poly: np.ndarray) -> float:
    """Return the area of a simple polygon [N, 2] (shoelace, >= 0)."""
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return float(abs(0.5 * (x @ np.roll(y, -1) - np.roll(x, -1) @ y)))


def bev_iou(a: Box3D, b: Box3D) -> float:
    """Return the IoU of two boxes' footprints (rotated rectangles in xy)."""
    return footprint_overlap(a, b)[0]


def counter_clockwise(poly: np.ndarray) -> np.ndarray:
    """Return the polygon [N, 2] with its vertices in counter-clockwise order."""
    x, y = poly[:, 0], poly[:, 1]
    return poly if (x @ np.roll(y, -1) - np.roll(x, -1) @ y) >= 0 else poly[::-1]


def footprint_overlap(a: Box3D, b: Box3D) -> tuple[float, float]:
    """Return (IoU, intersection over the smaller footprint) of two boxes' footprints."""
    fa, fb = counter_clockwise(a.footprint()), counter_clockwise(b.footprint())
    inter = polygon_area(clip_polygon(fa, fb))
    area_a, area_b = polygon_area(fa), polygon_area(fb)
    union = area_a + area_b - inter
    return (inter / union if union > 0 else 0.0), (inter / min(area_a, area_b) if min(area_a, area_b) > 0 else 0.0)
