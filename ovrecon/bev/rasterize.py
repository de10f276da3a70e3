"""Boxes -> BEV rasters: per-class occupancy, instance ids and visibility on a `BEVGrid`.

Convention:
    Two raster rules (``rule``):

    - ``"centre"`` (the default): a cell belongs to a box when the cell's centre lies inside (or
      on the edge of) the box's footprint, the xy polygon of its bottom face (`Box3D.footprint`).
    - ``"polygon"``: CVT's and GaussianLSS's generator convention. The footprint's vertices are
      mapped to pixel coordinates with their view matrix (``u = W/2 - y / res``,
      ``v = H/2 - x / res``: pixel (v, u) = (row, col) sits at x = 50 - 0.5 v, y = 50 - 0.5 u,
      half a cell from ovrecon's cell centres), rounded with ``np.round`` (half to even) and
      filled with ``cv2.fillPoly`` (8-connected, boundary included).
 Rasters are indexed
    ``[row, col]`` with the grid's axes (row 0 = front, col 0 = left, see `BEVGrid`).
    ``labels[c]`` is 1 where some box of class ``classes[c]`` covers the cell; ``instance`` is
    ``i + 1`` for the **highest** index i among the boxes covering the cell (later boxes are
    drawn on top), 0 where none; ``visibility`` the **maximum** visibility token (1..4) of the
    boxes covering the cell, 0 where none (or where only boxes of unknown visibility 0 cover it).
    Boxes whose label is not in ``classes`` are left out of all three rasters.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ovrecon.errors import FrameMismatchError, InvalidValueError, ShapeError
from ovrecon.geometry import BEVGrid, Box3D

log = logging.getLogger(__name__)
RASTER_RULES = ("centre", "polygon")


@dataclass(frozen=True, eq=False)
class BEVRaster:
    """Rasterized boxes: labels [C, H, W] uint8, instance [H, W] int32, visibility [H, W] uint8.

    Attributes:
        labels: [C, H, W] uint8 in {0, 1}, one channel per entry of `classes`.
        instance: [H, W] int32, i + 1 of the box drawn last at the cell, 0 = none.
        visibility: [H, W] uint8, max visibility token of the covering boxes, 0 = none.
        classes: the channel names.
        grid: the BEV grid.
        empty_boxes: indices of boxes that were drawn but cover no cell centre (tiny, or outside the grid).
        rule: the raster rule that drew it, one of `RASTER_RULES`.
    """

    labels: np.ndarray
    instance: np.ndarray
    visibility: np.ndarray
    classes: tuple[str, ...]
    grid: BEVGrid = field(default_factory=BEVGrid)
    empty_boxes: tuple[int, ...] = ()
    rule: str = "centre"

    def __post_init__(self):
        require_raster_rule(self.rule)
        H, W = self.grid.shape
        C = len(self.classes)
        for name, array, shape, dtype in (("labels", self.labels, (C, H, W), np.uint8),
                                          ("instance", self.instance, (H, W), np.int32),
                                          ("visibility", self.visibility, (H, W), np.uint8)):
            if array.shape != shape:
                raise ShapeError(f"BEVRaster.{name}: expected shape {shape}, got {array.shape}")
            if array.dtype != dtype:
                raise InvalidValueError(f"BEVRaster.{name}: expected dtype {np.dtype(dtype)}, got {array.dtype}")
        object.__setattr__(self, "classes", tuple(self.classes))

    def channel(self, name: str) -> np.ndarray:
        """Return the [H, W] occupancy of class `name`."""
        return self.labels[self.classes.index(name)]

    def union(self, names: Sequence[str]) -> np.ndarray:
        """Return the [H, W] bool union of the channels in `names` that this raster has."""
        picked = [self.classes.index(n) for n in names if n in self.classes]
        if not picked:
            return np.zeros(self.grid.shape, bool)
        return self.labels[picked].any(axis=0)


def require_raster_rule(rule: str) -> str:
    """Return `rule` when it is one of `RASTER_RULES`; raise `InvalidValueError` naming it otherwise."""
    if rule not in RASTER_RULES:
        raise InvalidValueError(f"raster rule: expected one of {', '.join(RASTER_RULES)}, got {rule!r}")
    return rule


def footprints(boxes: Sequence[Box3D]) -> np.ndarray:
    """Return the footprints [B, 4, 2] of boxes, each counter-clockwise seen from above."""
    if len(boxes) == 0:
        return np.zeros((0, 4, 2))
    for i, b in enumerate(boxes):
        if not isinstance(b, Box3D):
            raise InvalidValueError(f"boxes[{i}]: expected a Box3D, got {type(b).__name__}")
        if b.frame != "ego":
            raise FrameMismatchError(f"boxes[{i}]: BEV rasters are in the 'ego' frame, box is in '{b.frame}'")
    fp = _footprints_vectorised(np.stack([b.center for b in boxes]), np.stack([b.wlh for b in boxes]),
                                np.stack([b.wxyz for b in boxes]))
    area = _signed_area(fp)
    fp[area < 0] = fp[area < 0, ::-1]
    return fp


# Bottom-face corner signs (x: length, y: width, z: height) in `Box3D.footprint`'s order (2, 3, 7, 6).
_FOOTPRINT_SIGNS = np.array([[1, -1, -1], [1, 1, -1], [-1, 1, -1], [-1, -1, -1]], dtype=np.float64)


def _footprints_vectorised(center: np.ndarray, wlh: np.ndarray, wxyz: np.ndarray) -> np.ndarray:
    """Return `Box3D.footprint` of B boxes at once: centres [B, 3], wlh [B, 3], unit wxyz [B, 4] -> [B, 4, 2]."""
    w, x, y, z = (wxyz / np.linalg.norm(wxyz, axis=1, keepdims=True)).T
    R = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
    ], 1)  # [B, 2, 3]: the xy rows of the rotation
    local = _FOOTPRINT_SIGNS[None] * (wlh[:, [1, 0, 2]] / 2.0)[:, None, :]  # [B, 4, 3]
    return np.einsum("bij,bkj->bki", R, local) + center[:, None, :2]


def _signed_area(fp: np.ndarray) -> np.ndarray:
    x, y = fp[..., 0], fp[..., 1]
    return 0.5 * (x * np.roll(y, -1, axis=-1) - np.roll(x, -1, axis=-1) * y).sum(axis=-1)


def footprint_cells(fp: np.ndarray, grid: BEVGrid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (box index [K], row [K], col [K]) of every cell whose centre is inside a footprint.

    Args:
        fp: [B, 4, 2] convex counter-clockwise footprints (ego xy).
        grid: the BEV grid.

    Each footprint is tested only on the cell centres of its bounding window (clipped to the
    grid), all boxes at once, with four half-plane tests (the fast path).
    """
    B = len(fp)
    if B == 0:
        empty = np.zeros(0, np.int64)
        return empty, empty, empty
    rows_f, cols_f = grid.xy_to_cell(fp[..., 0], fp[..., 1])  # integer values are cell centres
    n = grid.size
    r0 = np.clip(np.ceil(rows_f.min(axis=1)), 0, n).astype(np.int64)
    r1 = np.clip(np.floor(rows_f.max(axis=1)), -1, n - 1).astype(np.int64)
    c0 = np.clip(np.ceil(cols_f.min(axis=1)), 0, n).astype(np.int64)
    c1 = np.clip(np.floor(cols_f.max(axis=1)), -1, n - 1).astype(np.int64)
    nr = np.maximum(r1 - r0 + 1, 0)
    nc = np.maximum(c1 - c0 + 1, 0)
    counts = nr * nc
    K = int(counts.sum())
    if K == 0:
        empty = np.zeros(0, np.int64)
        return empty, empty, empty
    box = np.repeat(np.arange(B), counts)
    local = np.arange(K) - np.repeat(np.cumsum(counts) - counts, counts)
    width = nc[box]
    rows = r0[box] + local // width
    cols = c0[box] + local % width
    x, y = grid.cell_to_xy(rows, cols)
    # Half-plane k of box b: ex * (y - ay) - ey * (x - ax) >= 0, i.e. ex * y - ey * x >= ex * ay - ey * ax.
    edge = np.roll(fp, -1, axis=1) - fp  # [B, 4, 2]
    bound = edge[..., 0] * fp[..., 1] - edge[..., 1] * fp[..., 0]  # [B, 4]
    inside = np.ones(K, bool)
    for k in range(4):
        inside &= edge[box, k, 0] * y - edge[box, k, 1] * x >= bound[box, k]
    return box[inside], rows[inside], cols[inside]


def polygon_cells(fp: np.ndarray, grid: BEVGrid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (box index [K], row [K], col [K]) of the cells ``cv2.fillPoly`` marks for each footprint.

    Args:
        fp: [B, 4, 2] footprints (ego xy).
        grid: the BEV grid.

    The ``"polygon"`` rule (CVT's generator): vertices in CVT's pixel coordinates (see the
    module's Convention), rounded, filled 8-connected with the boundary included.
    """
    import cv2

    H, W = grid.shape
    fp = np.asarray(fp, float).reshape(-1, 4, 2)
    u = (grid.half_extent - fp[..., 1]) / grid.resolution  # CVT's view matrix: u = W/2 - y / res
    v = (grid.half_extent - fp[..., 0]) / grid.resolution
    pixels = np.round(np.stack([u, v], axis=-1))  # [B, 4, (u, v)], half to even as numpy's round
    buf = np.zeros((H, W), np.uint8)
    parts_k, parts_r, parts_c = [], [], []
    for b in range(len(fp)):
        buf.fill(0)
        cv2.fillPoly(buf, [pixels[b].astype(np.int32)], 1, cv2.LINE_8)
        r, c = np.nonzero(buf)
        parts_k.append(np.full(len(r), b, np.int64))
        parts_r.append(r.astype(np.int64))
        parts_c.append(c.astype(np.int64))
    if not parts_k:
        empty = np.zeros(0, np.int64)
        return empty, empty, empty
    return np.concatenate(parts_k), np.concatenate(parts_r), np.concatenate(parts_c)


def box_cells(fp: np.ndarray, grid: BEVGrid, rule: str = "centre") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (box index [K], row [K], col [K]) of the cells of footprints [B, 4, 2] under `rule`."""
    if require_raster_rule(rule) == "polygon":
        return polygon_cells(fp, grid)
    return footprint_cells(fp, grid)


def rasterize_boxes(boxes: Sequence[Box3D], labels: Sequence[str], classes: Sequence[str],
                    grid: BEVGrid | None = None, visibility: Sequence[int] | None = None,
                    rule: str = "centre") -> BEVRaster:
    """Return the `BEVRaster` of boxes (ego frame) with one label each, on `grid`.

    Args:
        boxes: B boxes in the ego frame.
        labels: B class names; boxes whose label is not in `classes` are left out.
        classes: the C channel names, in order.
        grid: the BEV grid (default 200 x 200 at 0.5 m).
        visibility: B visibility tokens 0..4 (0 = unknown), default all 0.
        rule: ``"centre"`` (cell centre inside the footprint) or ``"polygon"`` (CVT's fillPoly).
    """
    require_raster_rule(rule)
    grid = grid or BEVGrid()
    classes = tuple(classes)
    if len(set(classes)) != len(classes):
        raise InvalidValueError(f"classes: duplicate names in {list(classes)}")
    B = len(boxes)
    if len(labels) != B:
        raise InvalidValueError(f"labels: {len(labels)} labels for {B} boxes")
    vis = np.zeros(B, np.int64) if visibility is None else np.asarray(visibility, np.int64).reshape(-1)
    if len(vis) != B:
        raise InvalidValueError(f"visibility: {len(vis)} values for {B} boxes")
    if np.any((vis < 0) | (vis > 4)):
        raise InvalidValueError(f"visibility: tokens must be 0..4, got {sorted(set(vis.tolist()))}")
    index = {name: i for i, name in enumerate(classes)}
    cls = np.array([index.get(label, -1) for label in labels], np.int64)
    skipped = int((cls < 0).sum())
    if skipped:
        log.debug("rasterize: %d box(es) with labels outside %s left out", skipped, list(classes))
    kept = np.flatnonzero(cls >= 0)
    H, W = grid.shape
    out_labels = np.zeros((len(classes), H, W), np.uint8)
    instance = np.zeros((H, W), np.int32)
    visibility_map = np.zeros((H, W), np.uint8)
    fp = footprints([boxes[i] for i in kept])
    k, rows, cols = box_cells(fp, grid, rule)
    box_index = kept[k]
    out_labels[cls[box_index], rows, cols] = 1
    flat = rows * W + cols
    np.maximum.at(instance.reshape(-1), flat, (box_index + 1).astype(np.int32))
    np.maximum.at(visibility_map.reshape(-1), flat, vis[box_index].astype(np.uint8))
    covered = np.zeros(len(kept), bool)
    covered[k] = True
    empty = tuple(int(i) for i in kept[~covered])
    if empty:
        log.debug("rasterize: %d box(es) cover no cell centre (smaller than a cell, or outside the grid)", len(empty))
    return BEVRaster(out_labels, instance, visibility_map, classes, grid, empty, rule)


def rasterize_boxes_reference(boxes: Sequence[Box3D], labels: Sequence[str], classes: Sequence[str],
                              grid: BEVGrid | None = None, visibility: Sequence[int] | None = None) -> BEVRaster:
    """Return the same raster as `rasterize_boxes` by a plain point-in-polygon test of every cell centre.

    The slow, obviously-correct reference: for each box, an even-odd crossing test of all
    H x W cell centres against its footprint polygon.
    """
    grid = grid or BEVGrid()
    classes = tuple(classes)
    H, W = grid.shape
    centers = grid.cell_centers().reshape(-1, 2)
    out_labels = np.zeros((len(classes), H, W), np.uint8)
    instance = np.zeros(H * W, np.int32)
    vis_map = np.zeros(H * W, np.uint8)
    vis = [0] * len(boxes) if visibility is None else list(visibility)
    empty = []
    for i, (box, label) in enumerate(zip(boxes, labels)):
        if label not in classes:
            continue
        inside = points_in_polygon(centers, box.footprint())
        if not inside.any():
            empty.append(i)
        out_labels[classes.index(label)].reshape(-1)[inside] = 1
        instance[inside] = i + 1
        vis_map[inside] = np.maximum(vis_map[inside], vis[i])
    return BEVRaster(out_labels, instance.reshape(H, W), vis_map.reshape(H, W), classes, grid, tuple(empty))


def points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Return a bool mask [N] of points [N, 2] inside `polygon` [M, 2] (even-odd crossing rule)."""
    x, y = points[:, 0], points[:, 1]
    inside = np.zeros(len(points), bool)
    M = len(polygon)
    for k in range(M):
        (xa, ya), (xb, yb) = polygon[k], polygon[(k + 1) % M]
        straddles = (ya > y) != (yb > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = xa + (y - ya) * (xb - xa) / (yb - ya)
        inside ^= straddles & (x < x_cross)
    return inside


def rasterize_labeled_boxes(boxes, classes: Sequence[str], grid: BEVGrid | None = None,
                            rule: str = "centre") -> BEVRaster:
    """Return the raster of `ovrecon.labels.LabeledBox` values (their label and visibility) under `rule`."""
    return rasterize_boxes([b.box for b in boxes], [b.label for b in boxes], classes, grid,
                           [b.visibility for b in boxes], rule)


def rasterize_annotations(annotations, classes: Sequence[str], grid: BEVGrid | None = None) -> BEVRaster:
    """Return the raster of GT `Annotation` values, labelled by their detection class."""
    return rasterize_boxes([a.box for a in annotations], [a.detection_class or a.category for a in annotations],
                           classes, grid, [a.visibility for a in annotations])
