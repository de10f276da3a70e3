"""BEV label rasters from boxes, pseudo-box visibility, and exports for BEV trainers."""

from ovrecon.bev.rasterize import (
    BEVRaster, rasterize_annotations, rasterize_boxes, rasterize_boxes_reference, rasterize_labeled_boxes,
)

__all__ = ["BEVRaster", "rasterize_annotations", "rasterize_boxes", "rasterize_boxes_reference",
           "rasterize_labeled_boxes"]
