"""The labeling pipeline's configuration: one dataclass, saved resolved in the run manifest."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from ovrecon.config import require_known_keys
from ovrecon.errors import ConfigError
from ovrecon.pipeline.views import ViewConfig


@dataclass(frozen=True)
class PruneConfig:
    """Mask-box agreement bounds (OVBEVSeg's pruning), as mask area / visible projected hull area.

    Attributes:
        min_area_ratio: below it the mask is too small for its box: an over-sized box, or no
            object (a false proposal on a wall or a bush), so the instance is dropped.
        max_area_ratio: above it the mask spills far beyond the box: an under-sized box, or a
            mask leaking into the background; dropped too.
        min_mask_score: masks the segmenter itself rates lower are dropped.
        min_point_agreement: a mask below `min_area_ratio` is kept when at least this share of the
            box's own projected LiDAR points lands inside it: thin objects (bicycles, poles of a
            barrier, a pedestrian's legs) fill little of their hull, and the LiDAR says the mask is
            on the object. Values above 1 disable the rescue.
        max_size_sigma: a box is dropped before segmentation when its (w, l, h) lies more than
            this many standard deviations (any dimension, w/l in either order) from the size
            prior of every vocabulary class: walls, hedges and bus shelters that the clustering
            proposes but no class fits. None keeps every box.
    """

    min_area_ratio: float = 0.15
    max_area_ratio: float = 1.5
    min_mask_score: float = 0.0
    min_point_agreement: float = 0.5
    max_size_sigma: float | None = 3.0


@dataclass(frozen=True)
class LabelConfig:
    """Everything `label_sample` and `label_scene` need besides the data.

    Attributes:
        segmenter: "grabcut" (default, no weights), "sam" or "box".
        segmenter_options: keyword options of the segmenter (e.g. {"model": PATH} for sam).
        classifier: "shape-prior" (default, no weights), "size-prior", "clip", "clip+shape-prior"
            or "clip+size-prior".
        classifier_options: keyword options of the classifier (e.g. {"model": PATH}).
        batch_size: crops per classifier batch (the SAM -> CLIP producer/consumer queue).
        nsweeps: LiDAR sweeps aggregated for occlusion tests and background point prompts.
        prompt_sweeps: sweeps aggregated for a box's own (foreground) points: its point prompts
            and the LiDAR agreement test of thin masks. A pedestrian at 30 m has 3 returns in one
            sweep, too few to prompt or to vouch for its mask; the older sweeps' returns that
            still fall inside the box are on the object too (a moving one leaves its older returns
            behind the box). Fewer where the data has fewer. Only boxes with fewer than
            `prompt_min_points` own points in the `nsweeps` cloud take them (near objects have plenty).
        views: visibility test parameters.
        prune: mask-box agreement bounds.
        min_visibility_points: a view's box needs this many of its own LiDAR points in the camera
            to give foreground point prompts (fewer: the hull alone initialises the segmenter).
        raster_rule: how boxes become BEV cells: "centre" (default: a cell whose centre lies in
            the footprint) or "polygon" (CVT's and GaussianLSS's cv2.fillPoly on rounded
            vertices, boundary included); see `ovrecon.bev.rasterize`.
        min_score: proposals scoring below it are not labeled (nor written to ``boxes/`` and the
            BEV rasters; ``proposals/`` keep them). None (default): the threshold of the
            confidence model that scored clustered proposals (`ovrecon.proposals.confidence`),
            and no threshold for imported boxes, whose scores are their detector's.
        occluded_min_points: a box that passes every test but that no camera sees (hidden from
            the cameras, 1.5-1.7 m up at the car's corners, behind a nearer object, while the LiDAR
            on the roof sees over it: the second row of a car park) is labeled from its LiDAR
            points alone, with no mask, when it holds at least this many of its own returns (the
            `nsweeps` cloud) and the classifier names boxes without image crops (``shape-prior``).
            None drops every box no camera sees, as the paper does.
    """

    segmenter: str = "grabcut"
    segmenter_options: dict = field(default_factory=dict)
    classifier: str = "shape-prior"
    classifier_options: dict = field(default_factory=dict)
    batch_size: int = 16
    nsweeps: int = 1
    prompt_sweeps: int = 10
    prompt_min_points: int = 30
    views: ViewConfig = field(default_factory=ViewConfig)
    prune: PruneConfig = field(default_factory=PruneConfig)
    min_visibility_points: int = 3
    raster_rule: str = "centre"
    min_score: float | None = None
    occluded_min_points: int | None = 10

    def __post_init__(self):
        from ovrecon.bev.rasterize import RASTER_RULES

        if self.raster_rule not in RASTER_RULES:
            raise ConfigError(f"raster_rule must be one of {', '.join(RASTER_RULES)}, got {self.raster_rule!r}")
        if self.batch_size < 1:
            raise ConfigError(f"batch_size must be >= 1, got {self.batch_size}")
        if self.nsweeps < 1:
            raise ConfigError(f"nsweeps must be >= 1, got {self.nsweeps}")
        if self.min_score is not None and not 0.0 <= float(self.min_score) <= 1.0:
            raise ConfigError(f"min_score must lie in [0, 1], got {self.min_score}")
        if self.occluded_min_points is not None and self.occluded_min_points < 1:
            raise ConfigError(f"occluded_min_points must be >= 1 or None, got {self.occluded_min_points}")
        if self.prompt_sweeps < 1:
            raise ConfigError(f"prompt_sweeps must be >= 1, got {self.prompt_sweeps}")
        if not 0 <= self.prune.min_area_ratio < self.prune.max_area_ratio:
            raise ConfigError(f"prune: need 0 <= min_area_ratio < max_area_ratio, got {self.prune}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "LabelConfig":
        require_known_keys(cls, data, "label config")
        data = dict(data)
        if "views" in data:
            data["views"] = ViewConfig(**data["views"])
        if "prune" in data:
            data["prune"] = PruneConfig(**data["prune"])
        return cls(**data)
