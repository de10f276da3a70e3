"""The LiDAR clustering fallback's parameters, with UNION's published defaults where they exist."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ovrecon.config import require_known_keys
from ovrecon.errors import ConfigError


@dataclass(frozen=True)
class ClusterConfig:
    """Every parameter of `ovrecon.proposals.cluster`; defaults follow UNION (DESIGN.md).

    Distances are metres, angles degrees; "height" is above the local ground plane.

    Attributes:
        nsweeps: LiDAR sweeps aggregated into the keyframe's ego frame (keyframe included; fewer
            where the dataset has fewer). 10 (nuScenes' 20 Hz sweeps over 0.5 s): moving clusters
            are moved to the keyframe's time by their velocity across the sweeps.
        max_time_lag: sweeps older than this (s) before the keyframe are not aggregated (0.475:
            nuScenes' 10 sweeps span 0.45 s; datasets that keep fewer sweep files chain back to
            earlier keyframes, whose moving objects would smear).
        ego_box: (x_min, x_max, y_min, y_max) in the ego frame of the ego vehicle's own
            points, removed first (nuScenes' Renault Zoe: rear axle at the origin).
        max_range: points beyond this xy distance from the ego origin are dropped (UNION 55).
        max_height: points this far above the ground are dropped (UNION 4).
        high_point_height: points higher than this above the ground are kept aside as evidence
            of background (tree canopies, building faces, lamp posts continue upwards; no vehicle
            of the vocabulary is taller than ~4.4 m, so a trailer's top is not counted).
        ground_disc: radius of the disc whose points fit the global ground plane (UNION 40).
        ground_z_range: (lo, hi) ego z of candidate ground points for the global plane.
        ground_residual: RANSAC inlier distance of the global plane (UNION 0.10).
        ground_max_tilt: planes tilted more than this from horizontal are rejected.
        sector_count: angular sectors with their own plane (UNION 8).
        sector_residual: RANSAC inlier distance of a sector plane (UNION 0.05).
        sector_band: only points within this distance of the global plane fit a sector plane.
        sector_min_points: a sector plane needs this many inliers, else the global plane (UNION 500).
        sector_max_rise: a sector plane more than this above the global plane at the sector's
            centre is discarded for the global plane (UNION 0.15).
        ground_threshold: points within this height of their sector's plane are ground (UNION 0.30).
        ransac_iterations: plane hypotheses per fit.
        ransac_max_points: the fit uses at most this many (random) points.
        voxel_size: non-ground points are voxel-downsampled to this size before DBSCAN (0 = off).
        dbscan_eps: DBSCAN neighbourhood radius (UNION: HDBSCAN epsilon 0.5; DBSCAN on 0.15 m
            voxels splits trucks at 0.5 and recovers them at 0.7 on the real keyframe).
        dbscan_min_points: DBSCAN core-point neighbour count, counted on voxels.
        cluster_2d: cluster on (x, y) only (merges stacked parts of one object) instead of xyz.
            On by default (measured): a 32-beam scan leaves > 0.7 m between the rows that hit a
            car's side and its roof, so 3D clustering cut roofs off (a 1.6 m car got a 0.9 m box
            and was named a barrier). Class-agnostic vehicle recall at BEV IoU >= 0.3 went
            52.5 -> 59.9 % on data_samples and 33 -> 67 % at 2 m on the real keyframe.
        min_points: clusters with fewer LiDAR points (all sweeps) are dropped.
        yaw_step: the closeness search tries yaw 0..90 deg in these steps (UNION 1).
        closeness_d0: the closeness criterion's minimum distance (Zhang et al. 2017: 0.01).
        fit_max_points: the yaw search uses at most this many (random) points of a cluster.
        max_length, max_width, min_height, max_bottom, max_aspect, min_area: UNION's filters
            (20, 6, 0.25, 0.75, 8, 0.25): length <= 20 m, width <= 6 m, height >= 0.25 m,
            lowest point <= 0.75 m above the ground, length/width <= 8, area >= 0.25 m^2. The
            lowest point is measured from the road behind a kerb (`kerb_step`).
        split_gap: a cluster is split where its points leave an empty stretch this long (m) along
            its long axis (DBSCAN chains parked cars and pedestrians side by side; 0 disables).
        split_min_length: only clusters at least this long (m) are split.
        row_max_top: clusters no taller than this (m; a row of parked cars, vans included) are also
            split at gaps along the sides of their best-fitting rectangle (`split_at_gaps`): cars parked
            nose-in 0.5 m apart merge into one squarish cluster whose principal axes cross the gaps.
        person_pair_length, person_pair_width, person_pair_top, max_person_top, person_pair_valley, person_pair_dip:
            two people side by side in one cluster are split (`split_person_pairs`): a cluster
            person_pair_length (min, max) long and at most person_pair_width across, rising to at
            least person_pair_top (and at most max_person_top) m on both sides of a stretch whose
            0.1 m bins hold at most person_pair_valley of the lower side's peak and whose skyline dips
            person_pair_dip m below the lower head (length 0 disables).
        split_link_step, split_link_range: a gap that two consecutive object returns of one ring
            of the keyframe's sweep span (at most `split_link_step` degrees apart, ranges within
            `split_link_range` m) is the scan's spacing, not a gap, unless a beam between them saw
            past them (a farther return: the ground or a wall behind); beams that returned nothing
            (black paint, glass) or hit an occluder in front do not open a gap (`ring_links`). A
            car's side at 20 m seen at a grazing angle shows 0.3-0.4 m between the returns of one
            sweep, and lost returns at its dark corners leave more. 1.0 deg: three azimuth steps
            of nuScenes' HDL-32E at 20 Hz. Applied to single-sweep clouds only: where several
            sweeps are aggregated, those seen from elsewhere on the ego's path fill the spacing,
            and one sweep's links would join objects its beams could not resolve (measured: -1.3
            base mIoU on the 28 tuning datasets with 10 sweeps). 0 disables the test.
        wall_min_length, wall_min_top, wall_band, wall_gap: a person standing in
            front of a wall, fence or facade closer than DBSCAN's eps (half a metre from a shop front)
            is proposed on its own (`people_at_walls`): a straight run of returns at least
            `wall_min_length` m long, `wall_band` m thick and reaching `wall_min_top` m (90th
            percentile; taller than a car's side) is a wall, and a person-sized group of at least
            `min_points` of the cluster's other returns that keeps `wall_gap` m from every wall
            return is a person. The wall's cluster keeps those returns. wall_min_length 0 disables.
        split_step, split_step_length: a cluster is also split where its roof line steps by at least
            `split_step` (m) with at least `split_step_length` (m) on either side (a car beside a
            trailer; a truck's cab-to-box step is ~0.5 m, a car's hood-to-roof ~0.7 m). 0 disables.
        overhang_gap, overhang_max_top, overhang_max_extent: a low object (at most
            `overhang_max_top` m tall and `overhang_max_extent` m long) under an overhang that
            starts at least `overhang_gap` m above its top (a pedestrian under a tree's crown, an
            awning) is split from it (`split_overhangs`); 0 disables.
        hood_gap, hood_max_top, hood_max_depth, hood_min_width, hood_rise, hood_max_body_top,
        hood_max_length: a low, shallow, wide group (top at most `hood_max_top` m, at most
            `hood_max_depth` m deep in range, at least `hood_min_width` m across: a car's bumper
            seen from the front or back) joins the group at most `hood_gap` m behind it along the
            line of sight that rises at least `hood_rise` m above it and at most to
            `hood_max_body_top` m (the windshield and roof past the hood the rings skip;
            `join_across_hoods`), when both together are at most `hood_max_length` m deep in
            range. Needs the LiDAR's position; `hood_gap` 0 disables.
        occlusion_azimuth: a cluster whose lowest point fails the bottom test passes it when at
            least 3 returns within this many degrees of its azimuth, nearer to the sensor, lie
            below that point (its legs or wheels are hidden behind a parked car, not floating).
        occlusion_beam_step: ...and when the line from the LiDAR over those returns falls, at the
            cluster's range, at most two beam steps (of this many degrees, plus 0.1 m; nuScenes'
            HDL-32E: 1.33) below its lowest point: a lower occluder leaves a gap that the beams over
            it crossed and found empty (a tree's crown over a pedestrian floats). 0 skips this.
        bottom_slope: beyond 20 m the bottom test allows this much more per metre (m/m): a distant
            object's lower part is often hidden behind nearer ones.
        kerb_step, kerb_run: the bottom test counts the lowest point from the road, adding how far
            the ground under the box (its sector's plane) rises above the global plane, where the
            ground along the ray to it climbs at least `kerb_step` m within `kerb_run` m of range
            on the way (`kerb_between`): a kerb, then a bank or a terrace. Where it climbs no
            such step, the road itself climbs (a hill the sector's plane follows; an 8 % grade
            climbs 0.05 m over 0.6 m) and its traffic is kept. `kerb_step` 0 counts every rise.
        motion_min_sweep_points: a sweep counts in a cluster's velocity fit with this many points.
        motion_min_shift: a cluster is moved to the keyframe's time only when its estimated motion
            over the aggregated sweeps exceeds this (m); below, the centroid's drift is the
            viewpoint changing (a static object shows other faces as the ego passes).
        motion_small_extent, motion_small_shift: clusters at most `motion_small_extent` long (m,
            along their principal axis, smear included) use the lower threshold
            `motion_small_shift` (m): a pedestrian walks 0.6 m over 10 sweeps.
        motion_thin_width, motion_thin_extent, motion_thin_height, motion_thin_shift: a cluster at
            most `motion_thin_width` wide, `motion_thin_extent` long (m, smear included) and
            `motion_thin_height` tall (a rider, not a truck's side) moves above
            `motion_thin_shift` (m): a cyclist at 3 m/s shifts 1.35 m over 0.45 s of sweeps and
            smears to 3 m, which the vehicle threshold would leave uncompensated (and the cyclist
            named a car); a thin object's visible centre drifts little with the viewpoint.
        motion_edge_agreement, motion_edge_residual, motion_edge_max_length: where the centroid
            fit finds no motion, a cluster moves when its two ends along its axis move at speeds
            within `motion_edge_agreement` (relative; 0 disables) of each other, each fit within
            `motion_edge_residual` m RMS, and a sweep spans at most `motion_edge_max_length` m
            (`edge_velocity`): a car passing close by shows other faces each sweep and its centroid
            wanders. The pieces a still cluster splits into are tried the same way (a car
            smeared into a parked truck beside it).
        speed_min_span: a cluster's speed is a shape feature (`ShapeFeatures.speed`) only when its
            sweeps span at least this many seconds; over less (a single sweep, 2 sweeps 0.05 s
            apart) "no motion found" does not say the object stands, so the speed is unknown.
        roughness_max_step, roughness_min_triplets: the ring roughness (`ring_roughness`,
            `ShapeFeatures.roughness`) links consecutive returns of one ring at most
            `roughness_max_step` degrees apart (nuScenes' HDL-32E at 20 Hz steps 0.33 deg: one
            lost return is bridged) and is unknown with fewer than `roughness_min_triplets` runs.
        min_extent: a fitted footprint side shorter than this (m) is widened to it, away from the
            sensor: a LiDAR sees only an object's near faces, so a pedestrian or pole seen from
            one side otherwise gets a sliver box that the area filter drops (0 disables). 0.5
            (measured): 0.5 x 0.5 m just passes UNION's 0.25 m^2 area filter; pedestrian BEV IoU
            on data_samples 2.2 % at 0.4 -> 10.8 %, real keyframe 3.6 -> 7.3 %.
        score_points: the raw score is (1 - background posterior) x min(1, num_points / score_points).
        confidence: "shipped" (default: each clustered box's score is the calibrated confidence of
            `ovrecon.proposals.confidence`, fitted on synthetic scenes and the real fixtures), "raw"
            (the raw score above), or the path of another confidence model file.
        seed: random seed of RANSAC and subsampling (results are deterministic).
        backend: "auto" (Open3D when importable, else scikit-learn), "open3d" or "sklearn".
    """

    nsweeps: int = 10
    max_time_lag: float = 0.475
    ego_box: tuple[float, float, float, float] = (-1.5, 4.5, -1.2, 1.2)
    max_range: float = 55.0
    max_height: float = 4.0
    high_point_height: float = 4.6
    ground_disc: float = 40.0
    ground_z_range: tuple[float, float] = (-1.5, 0.6)
    ground_residual: float = 0.10
    ground_max_tilt: float = 15.0
    sector_count: int = 8
    sector_residual: float = 0.05
    sector_band: float = 0.5
    sector_min_points: int = 500
    sector_max_rise: float = 0.15
    ground_threshold: float = 0.30
    ransac_iterations: int = 100
    ransac_max_points: int = 4000
    voxel_size: float = 0.15
    dbscan_eps: float = 0.7
    dbscan_min_points: int = 3
    cluster_2d: bool = True
    min_points: int = 10
    yaw_step: float = 1.0
    closeness_d0: float = 0.01
    fit_max_points: int = 300
    max_length: float = 20.0
    max_width: float = 6.0
    min_height: float = 0.25
    max_bottom: float = 0.75
    max_aspect: float = 8.0
    min_area: float = 0.25
    split_gap: float = 0.3
    row_max_top: float = 2.6
    person_pair_length: tuple[float, float] = (0.7, 2.6)
    person_pair_width: float = 0.9
    person_pair_top: float = 1.3
    max_person_top: float = 2.2
    person_pair_valley: float = 0.35
    person_pair_dip: float = 0.25
    split_min_length: float = 1.0
    split_link_step: float = 1.0
    split_link_range: float = 1.0
    wall_min_length: float = 4.0
    wall_min_top: float = 2.0
    wall_band: float = 0.15
    wall_gap: float = 0.3
    split_step: float = 1.5
    split_step_length: float = 1.5
    overhang_gap: float = 0.8
    overhang_max_top: float = 2.3
    overhang_max_extent: float = 2.5
    hood_gap: float = 1.5
    hood_max_top: float = 1.2
    hood_max_depth: float = 1.0
    hood_min_width: float = 1.0
    hood_rise: float = 0.2
    hood_max_body_top: float = 2.2
    hood_max_length: float = 6.0
    occlusion_azimuth: float = 2.0
    occlusion_beam_step: float = 1.33
    bottom_slope: float = 0.02
    kerb_step: float = 0.10
    kerb_run: float = 0.6
    motion_min_sweep_points: int = 5
    motion_min_shift: float = 1.5
    motion_small_extent: float = 1.5
    motion_small_shift: float = 0.4
    speed_min_span: float = 0.3
    roughness_max_step: float = 0.75
    roughness_min_triplets: int = 5
    motion_thin_width: float = 1.0
    motion_thin_extent: float = 4.0
    motion_thin_height: float = 2.2
    motion_thin_shift: float = 0.8
    motion_edge_agreement: float = 0.25
    motion_edge_residual: float = 0.2
    motion_edge_max_length: float = 20.0
    min_extent: float = 0.5
    score_points: float = 100.0
    confidence: str = "shipped"
    seed: int = 0
    backend: str = "auto"

    def __post_init__(self):
        positive = ("max_range", "max_height", "ground_disc", "ground_residual", "sector_residual", "sector_band",
                    "ground_threshold", "dbscan_eps", "yaw_step", "closeness_d0", "max_length", "max_width",
                    "max_aspect", "score_points", "roughness_max_step")
        for name in positive:
            if not float(getattr(self, name)) > 0:
                raise ConfigError(f"ClusterConfig.{name}: must be > 0, got {getattr(self, name)}")
        for name in ("nsweeps", "sector_count", "ransac_iterations", "ransac_max_points", "dbscan_min_points",
                     "min_points", "fit_max_points", "sector_min_points", "motion_min_sweep_points",
                     "roughness_min_triplets"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"ClusterConfig.{name}: must be an integer >= 1, got {value!r}")
        if self.split_link_step < 0 or not self.split_link_range > 0:
            raise ConfigError(f"ClusterConfig: split_link_step must be >= 0 and split_link_range > 0, "
                              f"got {self.split_link_step} and {self.split_link_range}")
        if self.wall_min_length < 0 or not self.wall_gap > self.wall_band > 0:
            raise ConfigError(f"ClusterConfig: wall_min_length must be >= 0 (0 disables) and wall_gap > wall_band > 0, "
                              f"got {self.wall_min_length}, {self.wall_gap} and {self.wall_band}")
        if self.overhang_gap < 0 or not (self.overhang_max_top > 0 and self.overhang_max_extent > 0):
            raise ConfigError(f"ClusterConfig: overhang_gap must be >= 0 and overhang_max_top, overhang_max_extent > 0, "
                              f"got {self.overhang_gap}, {self.overhang_max_top} and {self.overhang_max_extent}")
        hood = ("hood_gap", "hood_max_top", "hood_max_depth", "hood_min_width", "hood_rise", "hood_max_body_top",
                "hood_max_length")
        if any(getattr(self, name) < 0 for name in hood):
            raise ConfigError("ClusterConfig: " + ", ".join(hood) + " must be >= 0, got "
                              + ", ".join(str(getattr(self, name)) for name in hood))
        if self.motion_edge_agreement < 0 or not (self.motion_edge_residual > 0 and self.motion_edge_max_length > 0):
            raise ConfigError("ClusterConfig: motion_edge_agreement must be >= 0 and motion_edge_residual, "
                              f"motion_edge_max_length > 0, got {self.motion_edge_agreement}, "
                              f"{self.motion_edge_residual} and {self.motion_edge_max_length}")
        if self.occlusion_beam_step < 0:
            raise ConfigError(f"ClusterConfig.occlusion_beam_step: must be >= 0, got {self.occlusion_beam_step}")
        if self.kerb_step < 0 or not self.kerb_run > 0:
            raise ConfigError(f"ClusterConfig: kerb_step must be >= 0 and kerb_run > 0, "
                              f"got {self.kerb_step} and {self.kerb_run}")
        if self.voxel_size < 0:
            raise ConfigError(f"ClusterConfig.voxel_size: must be >= 0, got {self.voxel_size}")
        if self.backend not in ("auto", "open3d", "sklearn"):
            raise ConfigError(f"ClusterConfig.backend: must be 'auto', 'open3d' or 'sklearn', got {self.backend!r}")
        if len(self.ego_box) != 4 or len(self.ground_z_range) != 2:
            raise ConfigError("ClusterConfig: ego_box needs 4 numbers and ground_z_range 2")
        object.__setattr__(self, "ego_box", tuple(float(v) for v in self.ego_box))
        object.__setattr__(self, "ground_z_range", tuple(float(v) for v in self.ground_z_range))

    def to_dict(self) -> dict:
        """Return every parameter as plain JSON values."""
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, d: dict) -> "ClusterConfig":
        """Return a config from a (partial) dict; unknown keys are a ConfigError."""
        require_known_keys(cls, d)
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**values)

    def replace(self, **changes) -> "ClusterConfig":
        return dataclasses.replace(self, **changes)
