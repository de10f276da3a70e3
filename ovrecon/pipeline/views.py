"""Where each 3D box shows in the six cameras, with occlusion from a LiDAR depth buffer.

Convention:
    A box's *view* in a camera is the part of its camera-facing surface that projects into
    the image and is not hidden behind LiDAR returns: the same depth test as the visibility
    token (`ovrecon.bev.visibility`), per camera. A surface sample is hidden when the coarse
    LiDAR depth map sees something more than `occlusion_margin` metres in front of it; cells
    without any LiDAR return count as free space (sky, glass, black paint).
    One-to-one rule (OVBEVSeg): each 3D box keeps the camera where its visible hull is largest.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ovrecon.bev.visibility import DepthMap, box_surface_samples
from ovrecon.geometry import Box3D, convex_hull
from ovrecon.segment.base import covers_pixel_centre


@dataclass(frozen=True)
class ViewConfig:
    """Parameters of the visibility test, in pixels of a ``reference_width``-wide camera (nuScenes' 1600).

    `scaled` gives the thresholds for another image width: cell sizes scale with the width,
    areas with its square, so 800x450 images keep the same geometry.

    Attributes:
        cell_px: size of the LiDAR depth map cells in pixels.
        surface_steps: samples per box edge on each face (steps**2 points per face).
        occlusion_margin: metres a LiDAR return must lie in front of the box to hide it.
        min_visible_fraction: views whose visible share of the projected surface is lower are dropped.
        min_hull_px: views whose visible hull is smaller (pixels) are dropped; so are views whose
            bounding box covers no pixel centre (a hull under a pixel tall or wide).
        reference_width: image width the pixel thresholds are given for.
    """

    cell_px: int = 8
    surface_steps: int = 12
    occlusion_margin: float = 0.5
    min_visible_fraction: float = 0.1
    min_hull_px: float = 64.0
    reference_width: int = 1600

    def scaled(self, width: int) -> "ViewConfig":
        """Return the config with its pixel thresholds scaled to images `width` pixels wide."""
        import dataclasses

        s = float(width) / self.reference_width
        return dataclasses.replace(self, cell_px=max(2, int(round(self.cell_px * s))),
                                   min_hull_px=self.min_hull_px * s * s, reference_width=int(width))


@dataclass(frozen=True, eq=False)
class BoxView:
    """A box seen in one camera.

    Attributes:
        box_index: index of the box in the list given to `box_views`.
        channel: camera channel.
        hull: [M, 2] convex hull (pixels) of the visible surface samples.
        bbox: (u0, v0, u1, v1) of `hull`, clipped to the image.
        projected_area: pixels of the whole projected box (unoccluded, clipped to the image).
        visible_fraction: share of the box's in-image surface cells that are not occluded.
        min_depth: metres to the nearest visible surface sample.
    """

    box_index: int
    channel: str
    hull: np.ndarray
    bbox: tuple[float, float, float, float]
    projected_area: float
    visible_fraction: float
    min_depth: float

    @property
    def hull_area(self) -> float:
        return polygon_area(self.hull)


def polygon_area(polygon: np.ndarray) -> float:
    """Return the area of a simple polygon [M, 2] (shoelace formula, always >= 0)."""
    if len(polygon) < 3:
        return 0.0
    x, y = polygon[:, 0], polygon[:, 1]
    return float(abs(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)) / 2.0)


def box_views(boxes: list[Box3D], depth_map: DepthMap, config: ViewConfig = ViewConfig()) -> list[BoxView]:
    """Return the views of `boxes` (ego frame) in the camera of `depth_map` that pass the thresholds."""
    camera = depth_map.camera
    views = []
    for i, box in enumerate(boxes):
        footprint = camera.project_box(box)
        if not footprint.visible:
            continue
        points, normals = box_surface_samples(box, config.surface_steps)
        facing = np.einsum("ij,ij->i", normals, camera.center_ego - points) > 0
        proj = camera.project(points)
        candidates = facing & proj.valid
        if not candidates.any():
            continue
        uv, d = proj.uv[candidates], proj.depth[candidates]
        lidar = depth_map.depth[(uv[:, 1] // depth_map.cell).astype(np.int64), (uv[:, 0] // depth_map.cell).astype(np.int64)]
        seen = d <= lidar + config.occlusion_margin
        fraction = float(seen.mean())
        if fraction < config.min_visible_fraction or seen.sum() < 3:
            continue
        hull = convex_hull(uv[seen])
        if polygon_area(hull) < config.min_hull_px:
            continue
        u0, v0 = np.clip(hull.min(0), 0, [camera.width, camera.height])
        u1, v1 = np.clip(hull.max(0), 0, [camera.width, camera.height])
        bbox = (float(u0), float(v0), float(u1), float(v1))
        if not covers_pixel_centre(bbox):  # a sliver between two pixel rows (a far top face seen edge-on)
            continue
        views.append(BoxView(i, camera.name, hull, bbox,
                             footprint.bbox_area, fraction, float(d[seen].min())))
    return views


def best_views(views: list[BoxView]) -> dict[int, BoxView]:
    """Return the largest view of each box (the paper's one-to-one rule), keyed by box index."""
    best: dict[int, BoxView] = {}
    for view in views:
        if view.box_index not in best or view.hull_area > best[view.box_index].hull_area:
            best[view.box_index] = view
    return best
