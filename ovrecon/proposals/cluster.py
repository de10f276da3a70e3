"""Class-agnostic 3D proposals from LiDAR alone: ground removal, DBSCAN, closeness box fit.

The recipe follows UNION (Lentsch et al. 2024) as DESIGN.md summarises it: aggregate sweeps,
fit a global RANSAC ground plane and per-sector planes, drop ground, far and high points and
the ego vehicle's own returns, cluster with DBSCAN, fit each cluster's box by a closeness search
over yaw (Zhang et al. 2017, robust to the L-shaped partial views LiDAR gives of vehicles),
extend the box down to the ground, and apply UNION's size and shape filters.

Convention:
    A ground plane is ``(a, b, c, d)`` with unit normal (a, b, c), c > 0; the height of a
    point p above it is ``a x + b y + c z + d`` (signed, metres). Sector k covers azimuths
    ``[-pi + k 2pi/S, -pi + (k+1) 2pi/S)`` of ``atan2(y, x)`` in the ego frame. Fitted boxes
    have yaw in (-pi/2, pi/2] along their longer side (a class-agnostic box has no heading).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np

from ovrecon.errors import ConfigError
from ovrecon.geometry import Box3D, require_finite, require_shape
from ovrecon.proposals.config import ClusterConfig
from ovrecon.proposals.model import Proposal

if TYPE_CHECKING:
    from ovrecon.dataset.model import Sample
    from ovrecon.proposals.shape import ShapeFeatures

log = logging.getLogger(__name__)

FLAT_GROUND = np.array([0.0, 0.0, 1.0, 0.0])  # z = 0: the ego frame's origin sits on the ground in nuScenes


@dataclass(frozen=True, eq=False)
class GroundModel:
    """The fitted ground: a global plane [4], one plane per sector [S, 4], and which sectors fell back.

    Attributes:
        global_plane: (a, b, c, d), see the module's Convention.
        sector_planes: [S, 4] the plane each sector uses (the global one where it fell back).
        fallback: [S] bool, True where the sector uses the global plane.
        global_found: False when no global plane could be fitted and z = 0 was assumed.
    """

    global_plane: np.ndarray
    sector_planes: np.ndarray
    fallback: np.ndarray
    global_found: bool = True

    def sector_of(self, xy: np.ndarray) -> np.ndarray:  # [N, 2] -> [N]
        """Return the sector index of each xy point."""
        return sector_index(xy, len(self.sector_planes))

    def height(self, xyz: np.ndarray) -> np.ndarray:  # [N, 3] -> [N]
        """Return each point's signed height above its sector's plane."""
        planes = self.sector_planes[self.sector_of(xyz[:, :2])]
        return np.einsum("ij,ij->i", xyz, planes[:, :3]) + planes[:, 3]

    def ground_z(self, xy: np.ndarray) -> np.ndarray:  # [N, 2] -> [N]
        """Return the z of the ground (the sector plane) below each xy point."""
        planes = self.sector_planes[self.sector_of(xy)]
        return -(planes[:, 0] * xy[:, 0] + planes[:, 1] * xy[:, 1] + planes[:, 3]) / planes[:, 2]


@dataclass(frozen=True)
class BoxFit2D:
    """A rectangle fitted to xy points: centre [2], length >= width, yaw of the long side."""

    center: np.ndarray
    length: float
    width: float
    yaw: float


def sector_index(xy: np.ndarray, count: int) -> np.ndarray:
    """Return the sector [N] of xy points [N, 2] among `count` equal azimuth sectors."""
    azimuth = np.arctan2(xy[:, 1], xy[:, 0])
    return np.minimum(((azimuth + np.pi) / (2 * np.pi / count)).astype(np.int64), count - 1)


def fit_plane_ransac(points: np.ndarray, residual: float, iterations: int, rng: np.random.Generator,
                     max_tilt_deg: float = 15.0, max_points: int = 4000) -> tuple[np.ndarray | None, int]:
    """Return the best near-horizontal plane [4] of points [N, 3] and its inlier count (None, 0 if none).

    Hypotheses come from random point triplets, all scored at once on at most `max_points`
    points; the winner is refined by least squares on its inliers.
    """
    points = require_shape("points", points, (None, 3))
    if len(points) < 3:
        return None, 0
    if len(points) > max_points:
        points = points[rng.choice(len(points), max_points, replace=False)]
    triplets = points[rng.integers(0, len(points), size=(iterations, 3))]  # [I, 3, 3]
    normals = np.cross(triplets[:, 1] - triplets[:, 0], triplets[:, 2] - triplets[:, 0])
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-9
    normals = normals[ok] / norms[ok, None]
    normals *= np.where(normals[:, 2:3] < 0, -1.0, 1.0)
    ok_tilt = normals[:, 2] >= np.cos(np.radians(max_tilt_deg))
    normals, anchors = normals[ok_tilt], triplets[ok][ok_tilt, 0]
    if len(normals) == 0:
        return None, 0
    d = -np.einsum("ij,ij->i", normals, anchors)
    counts = (np.abs(points @ normals.T + d) < residual).sum(axis=0)
    best = int(np.argmax(counts))
    plane = np.append(normals[best], d[best])
    inliers = points[np.abs(points @ plane[:3] + plane[3]) < residual]
    if len(inliers) >= 3:
        centroid = inliers.mean(axis=0)
        normal = np.linalg.svd(inliers - centroid, full_matrices=False)[2][-1]
        normal = -normal if normal[2] < 0 else normal
        if normal[2] >= np.cos(np.radians(max_tilt_deg)):
            plane = np.append(normal, -normal @ centroid)
    count = int((np.abs(points @ plane[:3] + plane[3]) < residual).sum())
    return plane, count


def plane_z(plane: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Return the plane's z at xy points [N, 2]."""
    return -(plane[0] * xy[:, 0] + plane[1] * xy[:, 1] + plane[3]) / plane[2]


def estimate_ground(points_ego: np.ndarray, config: ClusterConfig) -> GroundModel:
    """Return the ground model of ego points [N, 3]: global RANSAC plane, then per-sector planes.

    A sector keeps its own plane only when it has >= ``sector_min_points`` inliers and does not
    rise more than ``sector_max_rise`` above the global plane at the sector's centroid (UNION).
    """
    rng = np.random.default_rng(config.seed)
    xy_range = np.hypot(points_ego[:, 0], points_ego[:, 1])
    lo, hi = config.ground_z_range
    candidates = points_ego[(xy_range <= config.ground_disc) & (points_ego[:, 2] >= lo) & (points_ego[:, 2] <= hi)]
    plane, count = fit_plane_ransac(candidates, config.ground_residual, config.ransac_iterations, rng,
                                    config.ground_max_tilt, config.ransac_max_points)
    found = plane is not None and count >= 3
    if not found:
        log.warning("ground: no plane among %d candidate points, assuming the ego frame's z = 0", len(candidates))
        plane = FLAT_GROUND.copy()
    S = config.sector_count
    sector_planes = np.tile(plane, (S, 1))
    fallback = np.ones(S, bool)
    if found:
        height = points_ego @ plane[:3] + plane[3]
        near = (np.abs(height) < config.sector_band) & (xy_range <= config.max_range)
        sectors = sector_index(points_ego[near, :2], S)
        near_points = points_ego[near]
        for k in range(S):
            pts = near_points[sectors == k]
            if len(pts) < config.sector_min_points:
                continue
            own, own_count = fit_plane_ransac(pts, config.sector_residual, config.ransac_iterations, rng,
                                              config.ground_max_tilt, config.ransac_max_points)
            if own is None or own_count < min(config.sector_min_points, len(pts)):
                continue
            centroid = pts[:, :2].mean(axis=0, keepdims=True)
            if (plane_z(own, centroid) - plane_z(plane, centroid))[0] > config.sector_max_rise:
                continue
            sector_planes[k] = own
            fallback[k] = False
    return GroundModel(plane, sector_planes, fallback, found)


def voxel_downsample(points: np.ndarray, voxel_size: float) -> tuple[np.ndarray, np.ndarray]:
    """Return voxel centroids [M, 3] of points [N, 3] and each point's voxel index [N]."""
    if voxel_size <= 0 or len(points) == 0:
        return points, np.arange(len(points))
    keys = np.floor(points / voxel_size).astype(np.int64)
    keys -= keys.min(axis=0)
    dims = keys.max(axis=0) + 1
    flat = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
    _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    centroids = np.zeros((len(counts), 3))
    np.add.at(centroids, inverse, points)
    return centroids / counts[:, None], inverse


def cluster_dbscan(points: np.ndarray, eps: float, min_points: int, backend: str = "auto") -> np.ndarray:
    """Return DBSCAN labels [N] (-1 = noise) of points [N, 3], with Open3D or scikit-learn."""
    points = require_shape("points", points, (None, 3))
    if len(points) == 0:
        return np.zeros(0, np.int64)
    if backend in ("auto", "open3d"):
        try:
            import open3d as o3d
        except ImportError:
            if backend == "open3d":
                raise ConfigError("ClusterConfig.backend='open3d' but open3d cannot be imported") from None
        else:
            cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points, np.float64)))
            with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
                return np.asarray(cloud.cluster_dbscan(eps=eps, min_points=min_points, print_progress=False), np.int64)
    from sklearn.cluster import DBSCAN

    return DBSCAN(eps=eps, min_samples=min_points, algorithm="kd_tree").fit_predict(points).astype(np.int64)


def closeness_scores(xy: np.ndarray, yaws: np.ndarray, d0: float = 0.01) -> np.ndarray:
    """Return the closeness criterion [T] of xy points [N, 2] for each candidate yaw [T].

    For each yaw the points are projected on the rectangle's two axes; each point's distance to
    the nearer of the two closest edges (floored at `d0`) contributes 1/d (Zhang et al. 2017).
    """
    c, s = np.cos(yaws), np.sin(yaws)
    c1 = xy[:, :1] * c + xy[:, 1:2] * s  # [N, T]
    c2 = -xy[:, :1] * s + xy[:, 1:2] * c
    d1 = np.minimum(c1.max(axis=0) - c1, c1 - c1.min(axis=0))
    d2 = np.minimum(c2.max(axis=0) - c2, c2 - c2.min(axis=0))
    return (1.0 / np.maximum(np.minimum(d1, d2), d0)).sum(axis=0)


def fit_box_closeness(xy: np.ndarray, yaw_step_deg: float = 1.0, d0: float = 0.01,
                      search_xy: np.ndarray | None = None) -> BoxFit2D:
    """Return the rectangle of xy points [N, 2] whose yaw in [0, 90) deg maximises closeness.

    Args:
        xy: [N, 2] points whose extent the rectangle encloses.
        yaw_step_deg: search step (UNION: 1 deg).
        d0: the criterion's distance floor.
        search_xy: [M, 2] points scored in the search (default: xy), e.g. a subsample.
    """
    xy = require_finite("xy", require_shape("xy", xy, (None, 2)))
    if len(xy) == 0:
        raise ValueError("fit_box_closeness: no points")
    origin = xy.mean(axis=0)
    local = xy - origin
    search = local if search_xy is None else require_shape("search_xy", search_xy, (None, 2)) - origin
    yaws = np.radians(np.arange(0.0, 90.0, yaw_step_deg))
    yaw = float(yaws[int(np.argmax(closeness_scores(search, yaws, d0)))]) if len(search) > 1 else 0.0
    e1 = np.array([np.cos(yaw), np.sin(yaw)])
    e2 = np.array([-np.sin(yaw), np.cos(yaw)])
    c1, c2 = local @ e1, local @ e2
    ext1, ext2 = c1.max() - c1.min(), c2.max() - c2.min()
    center = origin + e1 * (c1.max() + c1.min()) / 2 + e2 * (c2.max() + c2.min()) / 2
    if ext2 > ext1:
        ext1, ext2, yaw = ext2, ext1, yaw + np.pi / 2
    yaw = float(np.arctan2(np.sin(yaw), np.cos(yaw)))
    if yaw <= -np.pi / 2:
        yaw += np.pi
    elif yaw > np.pi / 2:
        yaw -= np.pi
    return BoxFit2D(center, float(ext1), float(ext2), yaw)


def preprocess_points(points_ego: np.ndarray, config: ClusterConfig,
                      time_lag: np.ndarray | None = None, ring: np.ndarray | None = None) -> "Preprocessed":
    """Return an ego cloud split into object points (with heights, time lags, rings), high points and ground."""
    x0, x1, y0, y1 = config.ego_box
    own = (points_ego[:, 0] >= x0) & (points_ego[:, 0] <= x1) & (points_ego[:, 1] >= y0) & (points_ego[:, 1] <= y1)
    near = ~own & (np.hypot(points_ego[:, 0], points_ego[:, 1]) <= config.max_range)
    points = points_ego[near]
    lag = np.zeros(len(points)) if time_lag is None else np.asarray(time_lag, float)[near]
    rings = np.full(len(points), -1, np.int64) if ring is None else np.asarray(ring).astype(np.int64)[near]
    ground = estimate_ground(points, config)
    height = ground.height(points)
    keep = (height >= config.ground_threshold) & (height <= config.max_height)
    high = height > config.high_point_height
    index = np.flatnonzero(near)[keep]
    on_ground = np.abs(height) < config.ground_threshold
    return Preprocessed(points[keep], height[keep], lag[keep], points[high, :2], ground, rings[keep], index,
                        points[on_ground])


@dataclass(frozen=True, eq=False)
class Preprocessed:
    """An ego cloud after ground removal: object points [M, 3], heights [M], time lags [M] (s),
    xy of the points above ``high_point_height`` [K, 2] (kept for background tests), the ground
    model, the points' laser rings [M] (-1 where the data has none), their indices [M] into
    the input cloud, and the ground points [G, 3] (within ``ground_threshold`` of the plane)."""

    points: np.ndarray
    height: np.ndarray
    time_lag: np.ndarray
    high_xy: np.ndarray
    ground: GroundModel
    ring: np.ndarray | None = None
    index: np.ndarray | None = None
    ground_xyz: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Detection:
    """One cluster of one keyframe: its visible box fit, shape features and estimated velocity.

    Attributes:
        points: [N, 3] the cluster's points (ego frame), moved to the keyframe's time when the
            cluster was found moving.
        height: [N] their heights above ground.
        fit: the closeness fit of the visible footprint (ego frame).
        bottom, top: ego z of the ground under the box and of the highest point.
        features: `ShapeFeatures` of the points.
        velocity: [2] ego-frame xy velocity (m/s) from the sweeps' time lags, zeros when none was found.
        occluded_below: other returns lie between the sensor and the cluster, lower than its lowest
            point: its bottom is hidden (a pedestrian behind a parked car), not floating.
        time_lag: [N] the points' time lags (s) before the keyframe, or None (all from the keyframe).
        ground_rise: how far the ground under the box (its sector's plane) lies above the road
            plane (the global one, fitted where the ego drives) at its centre (m), where the ground
            climbs a kerb on the way to it (`kerb_between`); 0 where it does not (the road climbs).
    """

    points: np.ndarray
    height: np.ndarray
    fit: BoxFit2D
    bottom: float
    top: float
    features: "ShapeFeatures"
    velocity: np.ndarray
    occluded_below: bool = False
    time_lag: np.ndarray | None = None
    ground_rise: float = 0.0

    @property
    def lowest(self) -> float:
        """Height of the lowest point above the road for UNION's bottom test.

        Its height above its own ground (0 when the bottom is hidden), plus how far that ground
        rises above the road plane behind a kerb: what stands on a bank or a terrace 1.5 m over
        the street stands on the ground, but not where traffic does.
        """
        return (0.0 if self.occluded_below else float(self.height.min())) + max(0.0, self.ground_rise)


def principal_axes(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return (xy points [N, 2] less their mean, [2, 2] rows: unit principal axis, then the one across it)."""
    centred = xy - xy.mean(axis=0)
    return centred, np.linalg.svd(centred, full_matrices=False)[2]


def principal_frame(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return each point's coordinates ([N] along, [N] across) the principal axis of xy points [N, 2] (origin at their mean)."""
    centred, vt = principal_axes(xy)
    return centred @ vt[0], centred @ vt[1]


def principal_coordinates(xy: np.ndarray) -> np.ndarray:
    """Return each point's coordinate [N] along the principal axis of xy points [N, 2] (origin at their mean)."""
    return principal_frame(xy)[0]


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Return angles (rad) wrapped to [-pi, pi)."""
    return (np.asarray(angle, float) + np.pi) % (2 * np.pi) - np.pi


def motion_shift_threshold(points: np.ndarray, config: ClusterConfig) -> float:
    """Return the shift (m) over a cluster's sweeps below which `estimate_cluster_velocity` finds no motion.

    A static object's centroid drifts with the viewpoint by up to a metre (other faces come into
    view as the ego passes); a small one's hardly does, and a walking pedestrian's 0.6 m over
    0.45 s is motion.
    """
    along, across = principal_frame(points[:, :2]) if len(points) > 2 else (np.zeros(1), np.zeros(1))
    extent, width = float(np.ptp(along)), float(np.ptp(across))
    if extent <= config.motion_small_extent:
        return config.motion_small_shift
    if (width <= config.motion_thin_width and extent <= config.motion_thin_extent
            and np.ptp(points[:, 2]) <= config.motion_thin_height):
        return config.motion_thin_shift  # a cyclist smeared along its path
    return config.motion_min_shift


def estimate_cluster_velocity(points: np.ndarray, time_lag: np.ndarray, config: ClusterConfig,
                              centroids_too: bool = True) -> np.ndarray:
    """Return the xy velocity [2] (m/s) of a cluster from the centroids of its sweeps, zeros if it looks static.

    Each sweep's centroid is regressed on its time lag (c(lag) = c0 - v lag, weighted by the
    sweep's point count); the motion is kept when it spans more than ``motion_min_shift`` metres
    over the sweeps and explains the centroids better than a static object would. Else (and
    with `centroids_too` False, only) the cluster's two ends are tried (`edge_velocity`).
    """
    lags, inverse, counts = np.unique(np.round(time_lag, 3), return_inverse=True, return_counts=True)
    ok = counts >= config.motion_min_sweep_points
    if ok.sum() < 3 or np.ptp(lags[ok]) < 0.1:
        return np.zeros(2)
    min_shift = motion_shift_threshold(points, config)
    if not centroids_too:
        return edge_velocity(points, inverse, np.flatnonzero(ok), lags[ok], min_shift, config)
    centroids = np.zeros((len(lags), 2))
    np.add.at(centroids, inverse, points[:, :2])
    centroids = centroids[ok] / counts[ok, None]
    t, w = lags[ok], counts[ok].astype(float)
    tm = (w * t).sum() / w.sum()
    cm = (w[:, None] * centroids).sum(0) / w.sum()
    slope = (w[:, None] * (t - tm)[:, None] * (centroids - cm)).sum(0) / (w * (t - tm) ** 2).sum()
    velocity = -slope
    shift = float(np.hypot(*velocity) * np.ptp(t))
    residual = centroids - (cm + slope * (t - tm)[:, None])
    static = centroids - cm
    if (shift < min_shift
            or (w * (residual ** 2).sum(1)).sum() > 0.25 * (w * (static ** 2).sum(1)).sum()):
        return edge_velocity(points, inverse, np.flatnonzero(ok), t, min_shift, config)
    return velocity


def grouped_percentiles(values: np.ndarray, group: np.ndarray, groups: np.ndarray, q) -> np.ndarray:
    """Return the percentiles `q` [Q] of `values` [N] within each of `groups` [G] of `group` [N]: [G, Q].

    numpy's linear method, with one sort for all groups, where `np.percentile` per group would
    scan all N values once each. Every one of `groups` must occur in `group`.
    """
    order = np.lexsort((values, group))
    sorted_values, sorted_group = values[order], group[order]
    start = np.searchsorted(sorted_group, groups, side="left")
    count = np.searchsorted(sorted_group, groups, side="right") - start
    h = (count[:, None] - 1) * (np.asarray(q, float)[None] / 100.0)
    below = np.floor(h).astype(np.int64)
    lo = start[:, None] + below
    hi = np.minimum(lo + 1, (start + count - 1)[:, None])
    return sorted_values[lo] + (h - below) * (sorted_values[hi] - sorted_values[lo])


def edge_velocity(points: np.ndarray, sweep_of: np.ndarray, sweeps: np.ndarray, lags: np.ndarray,
                  min_shift: float, config: ClusterConfig) -> np.ndarray:
    """Return the xy velocity [2] (m/s) of a cluster from its two ends along its principal axis, zeros if they disagree.

    The centroid of a car passing close by wanders: each sweep sees other faces of it, and other
    objects of the cluster show more or fewer points as it moves. Its ends do not: per sweep
    (`sweeps` of the `sweep_of` indices, at time `lags`), the 2nd and 98th percentiles of the
    points along the cluster's axis are regressed on the lag. The cluster moves along that axis
    when both ends move the same way at speeds within ``motion_edge_agreement`` (relative) of each
    other, each fit leaves at most ``motion_edge_residual`` m RMS, the shift passes `min_shift`
    (`motion_shift_threshold`) and a sweep spans at most ``motion_edge_max_length`` m (a wall's
    ends, in and out of view as the ego passes, do not move together).
    """
    if config.motion_edge_agreement <= 0 or len(points) < 3:
        return np.zeros(2)
    centred, axes = principal_axes(points[:, :2])
    axis = axes[0]
    ends = grouped_percentiles(centred @ axis, sweep_of, sweeps, [2, 98])  # [K, 2]
    if float(np.median(ends[:, 1] - ends[:, 0])) > config.motion_edge_max_length:
        return np.zeros(2)
    design = np.column_stack([np.ones_like(lags), lags])
    coef, *_ = np.linalg.lstsq(design, ends, rcond=None)  # [2, 2]: intercepts, slopes of both ends
    rms = np.sqrt(np.mean((ends - design @ coef) ** 2, axis=0))
    speeds = -coef[1]
    mean = float(speeds.mean())
    if (np.sign(speeds[0]) != np.sign(speeds[1]) or abs(speeds[0] - speeds[1]) > config.motion_edge_agreement * abs(mean)
            or rms.max() > config.motion_edge_residual
            or abs(mean) * float(np.ptp(lags)) < min_shift):
        return np.zeros(2)
    return mean * axis


PERSON_SCAN_STEP_DEG = 0.33  # horizontal step of nuScenes' HDL-32E at 20 Hz
ROW_MIN_SPAN = 3.0  # m: two cars side by side span 4.3 m or more both ways; one car 1.9 m across


def split_at_gaps(members: np.ndarray, xy: np.ndarray, gap: float, min_length: float,
                  links: np.ndarray | None = None, rectangle_sides: bool = False) -> list[np.ndarray]:
    """Return `members` split where their points leave an empty stretch of at least `gap` along or across their long axis.

    DBSCAN chains objects whose points come closer than its eps: cars parked bumper to bumper,
    pedestrians side by side, a barrier row along the axis; a cyclist riding past parked cars,
    a pedestrian beside one, across it. Along the cluster's principal axis, then across it, the
    occupied 0.1 m bins are scanned for empty runs of at least `gap`; each piece is split again
    until none is left. Extents shorter than `min_length` are not split (0 disables splitting).
    A vehicle's own returns leave no such run: its faces seen from the sensor join up.

    `links` [L, 2] are index pairs into `members` of consecutive returns of one laser ring
    (`ring_links`): a run that a link spans is the scan's own spacing, not empty space (a car's
    side at 20 m seen at a grazing angle shows 0.3-0.4 m between the returns of one sweep).

    With `rectangle_sides`, a cluster that spans at least `ROW_MIN_SPAN` along both principal axes
    (squarish, as two or more cars parked nose-in 0.5 m apart make it; never one car) also has the
    sides of its best-fitting rectangle scanned (closeness fit at 2 deg on at most 400 points):
    its principal axes run diagonally across the gaps, the rectangle's sides meet each gap square on.
    """
    if gap <= 0 or len(members) < 4:
        return [members]
    step = 0.1
    need = int(np.ceil(gap / step))
    links = np.zeros((0, 2), np.int64) if links is None else np.asarray(links, np.int64).reshape(-1, 2)
    directions = list(principal_frame(xy))
    if rectangle_sides and len(xy) >= 8 and min(np.ptp(t) for t in directions) >= ROW_MIN_SPAN:
        # the sides of the best-fitting rectangle: a merged row of cars fits one whose sides run along the row
        search = xy if len(xy) <= 400 else xy[np.linspace(0, len(xy) - 1, 400).astype(np.int64)]
        yaw = fit_box_closeness(search, 2.0).yaw
        c, s_ = np.cos(yaw), np.sin(yaw)
        directions += [xy @ np.array([c, s_]), xy @ np.array([-s_, c])]
    for t in directions:
        if np.ptp(t) < min_length:
            continue
        bins = np.floor((t - t.min()) / step).astype(np.int64)
        occupied = np.zeros(bins.max() + 1, bool)
        occupied[bins] = True
        lo, hi = np.minimum(bins[links[:, 0]], bins[links[:, 1]]), np.maximum(bins[links[:, 0]], bins[links[:, 1]])
        for start, end in _gaps(~occupied, need):
            if np.any((lo < start) & (hi >= end)):
                continue  # one ring's consecutive returns span it
            left = bins < (start + end) / 2
            local = np.cumsum(left) - 1, np.cumsum(~left) - 1
            side = left[links[:, 0]]
            return (split_at_gaps(members[left], xy[left], gap, min_length, local[0][links[side]], rectangle_sides)
                    + split_at_gaps(members[~left], xy[~left], gap, min_length, local[1][links[~side]], rectangle_sides))
    return [members]


WALL_RANSAC_PAIRS = 96
WALL_MAX_LINES = 3
WALL_RUN_BIN = 0.25  # m: a wall's returns along its line are binned at this to find its longest run
WALL_RUN_BRIDGE = 4  # bins: a run goes on over at most this many empty bins (a doorway, a lost return)
WALL_PART_RADIUS = 0.3  # m: returns of one object in front of a wall lie within this of each other (xy)
WALL_PERSON_EXTENT = 1.2  # m: the most a person's (or two people's) returns span in xy either way
WALL_PERSON_TOP = 1.0  # m: the least a standing person's returns reach (a child's head, a ring's spacing below)


def wall_returns(xy: np.ndarray, height: np.ndarray, config: ClusterConfig,
                 rng: np.random.Generator) -> np.ndarray:
    """Return a mask [N] of the returns on walls: straight runs at least `wall_min_length` long and `wall_min_top` tall.

    Up to `WALL_MAX_LINES` lines are found one after the other (RANSAC over `WALL_RANSAC_PAIRS`
    point pairs, inliers within `wall_band` m); each keeps the inliers of its longest run along
    the line (0.25 m bins, gaps of up to 1 m bridged) and counts as a wall where that run is at
    least `wall_min_length` long and its returns' 90th-percentile height reaches `wall_min_top`.
    """
    on_wall = np.zeros(len(xy), bool)
    for _ in range(WALL_MAX_LINES):
        free = np.flatnonzero(~on_wall)
        if len(free) < 30:
            break
        pts = xy[free]
        i, j = rng.integers(0, len(pts), (2, WALL_RANSAC_PAIRS))
        d = pts[j] - pts[i]
        norm = np.hypot(d[:, 0], d[:, 1])
        ok = norm >= 0.5
        if not ok.any():
            break
        normal = np.stack([-d[ok, 1], d[ok, 0]], axis=1) / norm[ok, None]  # [K, 2]
        offset = (pts[i[ok]] * normal).sum(axis=1)
        scored = pts if len(pts) <= 2000 else pts[np.linspace(0, len(pts) - 1, 2000).astype(np.int64)]
        best = int(np.argmax((np.abs(scored @ normal.T - offset[None]) <= config.wall_band).sum(axis=0)))
        inliers = np.flatnonzero(np.abs(pts @ normal[best] - offset[best]) <= config.wall_band)
        if len(inliers) < 30:
            break
        along = pts[inliers] @ np.array([normal[best, 1], -normal[best, 0]])
        bins = np.floor((along - along.min()) / WALL_RUN_BIN).astype(np.int64)
        occupied = np.flatnonzero(np.bincount(bins) > 0)
        breaks = np.flatnonzero(np.diff(occupied) > WALL_RUN_BRIDGE + 1)
        starts, ends = np.r_[0, breaks + 1], np.r_[breaks, len(occupied) - 1]
        k = int(np.argmax(occupied[ends] - occupied[starts]))
        run = inliers[(bins >= occupied[starts[k]]) & (bins <= occupied[ends[k]])]
        length = (occupied[ends[k]] - occupied[starts[k]] + 1) * WALL_RUN_BIN
        if length < config.wall_min_length or float(np.percentile(height[free[run]], 90)) < config.wall_min_top:
            break
        on_wall[free[run]] = True
    return on_wall


def people_at_walls(members: np.ndarray, xy: np.ndarray, height: np.ndarray, config: ClusterConfig,
                    rng: np.random.Generator) -> list[np.ndarray]:
    """Return the groups of `members` that are people standing in front of a wall (none where there is no wall).

    A pedestrian half a metre from a shop front or a fence comes closer to it than DBSCAN's eps
    and makes one cluster with it; the wall's size then hides the person from every filter. The
    wall's returns are found (`wall_returns`: long, thin, taller than a car's side), the other
    returns are grouped (within `WALL_PART_RADIUS` m of each other in xy), and a group whose
    every return keeps at least `wall_gap` m from every wall return, holds at least
    `min_points` returns and has a person's size (at most `WALL_PERSON_EXTENT` m across
    either way, its top between `WALL_PERSON_TOP` and `max_person_top` m) is a person. A group
    that comes nearer is part of the structure (a bus's front beside its side, a pillar), and
    larger groups (cars along a fence, hedges, booths) are left to the cluster as it was: the
    structure keeps its returns either way, so what is judged of it does not change.
    """
    if config.wall_min_length <= 0 or len(members) < 60 or max(np.ptp(t) for t in principal_frame(xy)) < config.wall_min_length:
        return []
    on_wall = wall_returns(xy, height, config, rng)
    off = np.flatnonzero(~on_wall)
    if not on_wall.any() or len(off) < config.min_points:
        return []
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(xy[off]).query_pairs(WALL_PART_RADIUS, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(off), len(off)))
    _, part = connected_components(graph, directed=False)
    clearance = cKDTree(xy[on_wall]).query(xy[off])[0]
    nearest = np.full(part.max() + 1, np.inf)
    np.minimum.at(nearest, part, clearance)
    people = []
    for k in np.flatnonzero((nearest >= config.wall_gap) & (np.bincount(part) >= config.min_points)):
        group = off[part == k]
        top = float(height[group].max())
        if (max(np.ptp(t) for t in principal_frame(xy[group])) <= WALL_PERSON_EXTENT
                and WALL_PERSON_TOP <= top <= config.max_person_top):
            people.append(members[group])
    return people


def split_person_pairs(members: np.ndarray, xy: np.ndarray, height: np.ndarray,
                       config: ClusterConfig) -> list[np.ndarray]:
    """Return `members` split in two where they are two people standing close together, else ``[members]``.

    Two people side by side closer than DBSCAN's eps, with no empty 0.3 m between them
    (`split_at_gaps`), make one cluster of one person's width and two people's length. Such a
    cluster is told by its shape alone: along its principal axis it is `person_pair_length`
    long (0.7-2.6 m) and at most `person_pair_width` across, and its returns, binned at 0.1 m
    along that axis, rise to a person's height (`person_pair_top`) on both sides of a thin stretch
    where the bins hold at most `person_pair_valley` of the lower side's peak and the skyline dips by
    `person_pair_dip` below the lower head (a car's or van's face runs on at one height). A single walker's
    legs and torso leave no such stretch that rises to full height on both sides; a cyclist's
    front wheel does not reach a person's height; a barrier or bench is too low throughout.
    """
    lo_len, hi_len = config.person_pair_length
    if lo_len <= 0 or len(members) < 8:
        return [members]
    t, across = principal_frame(xy)
    length, width = float(np.ptp(t)), float(np.ptp(across))
    top = float(height.max())
    if not (lo_len <= length <= hi_len) or width > config.person_pair_width or not (
            config.person_pair_top <= top <= config.max_person_top):
        return [members]
    # Bins no finer than twice the scan's horizontal spacing at this range (HDL-32E: 0.33 deg at 20 Hz), so
    # the gaps between its azimuth columns (0.12 m at 20 m) are not taken for the space between two people.
    spacing = 2.0 * float(np.hypot(*xy.mean(axis=0))) * math.tan(math.radians(PERSON_SCAN_STEP_DEG))
    step = max(0.1, spacing)
    bins = np.floor((t - t.min()) / step).astype(np.int64)
    counts = np.bincount(bins)
    tops = np.full(len(counts), -np.inf)
    np.maximum.at(tops, bins, height)
    best, cut = None, None
    side_bins = max(2, int(round(0.3 / step)))
    for k in range(side_bins, len(counts) - side_bins + 1):  # each side at least about 0.3 m long
        left, right = counts[:k], counts[k:]
        valley = counts[max(k - 1, 0):k + 1].min()
        peak = min(left.max(), right.max())
        if valley > config.person_pair_valley * peak:
            continue
        side_top = min(tops[:k].max(), tops[k:].max())
        if side_top < config.person_pair_top:
            continue
        if tops[max(k - 1, 0):k + 1].max() > side_top - config.person_pair_dip:
            continue  # the skyline runs on across the stretch: one object's face (a van's rear), not two heads
        if left.sum() < 6 or right.sum() < 6:
            continue
        ratio = valley / max(peak, 1)
        if best is None or ratio < best:
            best, cut = ratio, k
    if cut is None:
        return [members]
    side = bins < cut
    return [members[side], members[~side]]


def _gaps(empty: np.ndarray, need: int) -> list[tuple[int, int]]:
    """Return (first, past-last) bins of each run of at least `need` True values in `empty`."""
    edges = np.diff(np.r_[0, empty.astype(np.int8), 0])
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [(int(a), int(b)) for a, b in zip(starts, ends) if b - a >= need]


def split_overhangs(members: np.ndarray, xyz: np.ndarray, height: np.ndarray,
                    config: ClusterConfig) -> tuple[list[np.ndarray], list[bool]]:
    """Return `members` with the low objects standing under an overhang split off, and which pieces are such objects.

    DBSCAN in (x, y) joins a pedestrian walking under a tree's crown, an awning or a signboard
    to what hangs above. Within the cluster, points are connected again in (x, y, height x
    eps / gap) (`dbscan_eps`, `overhang_gap`), so that points one above the other connect
    only when less than the gap apart. A component that then stands apart is split off when
    it stands on the ground (lowest point at most `max_bottom` up), has `min_points` points,
    is no taller than `overhang_max_top` and no longer than `overhang_max_extent`, and
    everything of the cluster within eps of its returns in (x, y) starts at least the gap above
    its top (within eps of the returns, not of their bounding box: a sign's post 0.8 m beside a
    sparsely seen pedestrian whose arm reaches over them is beside the person, not over them).
    The rest stays one piece, however few returns it keeps: a trailer's wheels under its body,
    an excavator's tracks under its boom are nearer than that to what hangs over them.
    """
    eps, gap, max_top = config.dbscan_eps, config.overhang_gap, config.overhang_max_top
    if gap <= 0 or len(members) <= config.min_points or float(height.min()) > max_top \
            or float(height.max()) < max_top + gap:
        return [members], [False]
    from scipy.spatial import cKDTree

    scaled = np.column_stack([xyz[:, :2], height * (eps / gap)])
    voxels, voxel_of_point = voxel_downsample(scaled, config.voxel_size)
    labels = cluster_dbscan(voxels, eps, 1)[voxel_of_point]
    pieces, rest = [], np.ones(len(members), bool)
    for label in np.unique(labels[labels >= 0]):
        part = labels == label
        top = float(height[part].max())
        if (top > max_top or float(height[part].min()) > config.max_bottom or part.sum() < config.min_points
                or part.all()):
            continue
        xy = xyz[part, :2]
        along, across = principal_frame(xy)
        if max(np.ptp(along), np.ptp(across)) > config.overhang_max_extent:
            continue
        above = ~part
        above[above] = cKDTree(xy).query(xyz[above, :2], distance_upper_bound=eps)[0] <= eps
        if above.any() and float(height[above].min()) >= top + gap:
            pieces.append(members[part])
            rest &= ~part
    if not pieces:
        return [members], [False]
    return [members[rest]] + pieces, [False] + [True] * len(pieces)


def join_across_hoods(groups: list[np.ndarray], points: np.ndarray, height: np.ndarray, sensor_xy: np.ndarray,
                      config: ClusterConfig) -> list[np.ndarray]:
    """Return `groups` (index arrays into `points` [N, 3]) with each vehicle's front face joined to the body behind it.

    Seen from the front or the back, a car's bumper is one or two laser rings, and the next ring
    up passes over the hood (or the boot) to the windshield 1-1.5 m farther: nothing between
    them was seen, yet DBSCAN and `split_at_gaps` part them, and the body alone is completed
    backwards from there. A group is joined to the one behind it along the line of sight when
    it is low (its top at most `hood_max_top` m), shallow (at most `hood_max_depth` m in
    range) and as wide as a car's front (at least `hood_min_width` m across the line of
    sight), and the other begins at most `hood_gap` m farther in range over the same
    azimuths, rises at least `hood_rise` m above it and no higher than a car
    (`hood_max_body_top`), and both together are no deeper than a car (`hood_max_length`).
    A car queued behind another rises no higher than the first; a pedestrian in front of a
    bus is taller than a bumper, a cone or a bicycle seen end-on narrower, a trailer behind
    them higher than a car. `hood_gap` 0 disables.
    """
    if config.hood_gap <= 0 or len(groups) < 2:
        return groups
    rel = points[:, :2] - np.asarray(sensor_xy, float)[None, :2]
    rng = np.hypot(rel[:, 0], rel[:, 1])
    az = np.arctan2(rel[:, 1], rel[:, 0])
    stats = []
    for g in groups:
        a = az[g]
        ref = float(np.median(a))
        d = wrap_angle(a - ref)  # azimuths about the group's own (no wrap at +-pi)
        stats.append((float(rng[g].min()), float(rng[g].max()), ref, float(d.min()), float(d.max()),
                      float(np.percentile(height[g], 98)), float(np.median(rng[g]))))
    S = np.array(stats)
    across = (S[:, 4] - S[:, 3]) * S[:, 6]  # metres across the line of sight
    near = np.flatnonzero((S[:, 5] <= config.hood_max_top) & (S[:, 1] - S[:, 0] <= config.hood_max_depth)
                          & (across >= config.hood_min_width))
    joined = {}
    for i in near:
        gap = S[:, 0] - S[i, 1]
        offset = wrap_angle(S[:, 2] - S[i, 2])
        lo, hi = offset + S[:, 3], offset + S[:, 4]  # the others' azimuth spans about group i's
        overlap = np.minimum(hi, S[i, 4]) - np.maximum(lo, S[i, 3])
        ok = ((gap > 0) & (gap <= config.hood_gap) & (overlap >= 0.5 * (S[i, 4] - S[i, 3]))
              & (S[:, 5] >= S[i, 5] + config.hood_rise) & (S[:, 5] <= config.hood_max_body_top)
              & (S[:, 1] - S[i, 0] <= config.hood_max_length))
        ok[i] = False
        if ok.any():
            joined[int(i)] = int(np.flatnonzero(ok)[np.argmin(gap[ok])])
    if not joined:
        return groups
    # Each front face goes to the nearest group behind it; a chain ends at the farthest (every
    # link leads farther in range, so there are no cycles).
    merged: dict[int, list[np.ndarray]] = {}
    for i, g in enumerate(groups):
        end = i
        while end in joined:
            end = joined[end]
        merged.setdefault(end, []).append(g)
    return [np.concatenate(parts) for parts in merged.values()]


def split_at_steps(members: np.ndarray, xy: np.ndarray, height: np.ndarray, min_step: float,
                   min_length: float) -> list[np.ndarray]:
    """Return `members` split where their roof line steps by at least `min_step` (m) along the long axis.

    A parked trailer (3.9 m) with a car (1.5 m) in its shadow makes one DBSCAN cluster with no gap;
    their tops do not match. The cluster is cut into 0.5 m slices along its principal axis and cut
    where the median slice top on either side differs most, when that difference is at least
    `min_step`, both sides are at least `min_length` long and the step between the two slices at
    the cut is sharp (at least half of it). Pieces are split again.
    """
    if min_step <= 0 or len(members) < 8:
        return [members]
    t = principal_coordinates(xy)
    if np.ptp(t) < 2 * min_length:
        return [members]
    slices = np.floor((t - t.min()) / 0.5).astype(np.int64)
    n = int(slices.max()) + 1
    tops = np.full(n, np.nan)
    np.fmax.at(tops, slices, height)
    occupied = np.flatnonzero(np.isfinite(tops))
    need = int(np.ceil(min_length / 0.5))
    best, cut = 0.0, None
    for j in range(need, len(occupied) - need + 1):
        left, right = tops[occupied[:j]], tops[occupied[j:]]
        step = abs(float(np.median(left)) - float(np.median(right)))
        sharp = abs(tops[occupied[j - 1]] - tops[occupied[j]]) >= step / 2
        if step > best and sharp:
            best, cut = step, occupied[j]
    if cut is None or best < min_step:
        return [members]
    left = slices < cut
    return (split_at_steps(members[left], xy[left], height[left], min_step, min_length)
            + split_at_steps(members[~left], xy[~left], height[~left], min_step, min_length))


def occluded_below(points: np.ndarray, height: np.ndarray, center_xy: np.ndarray, lowest: float,
                   half_angle_deg: float, min_points: int = 3, sensor_height: float | None = None,
                   beam_step_deg: float = 1.33) -> bool:
    """Return whether non-ground returns lie between the sensor and `center_xy`, below `lowest`, and hide it.

    Such returns (within `half_angle_deg` of the centre's azimuth, at least 0.5 m nearer) hide the
    object's lower part: its lowest visible point is high because it is occluded, not floating.
    With `sensor_height` (the LiDAR's height above the ground), they must also reach up to what
    they hide: the line from the sensor over them (the `min_points`-th highest such line) falls,
    at the object's range, at most two beam steps (`beam_step_deg` each, plus 0.1 m) below its
    lowest point: an occluder's highest return lies up to one step under its top, and the
    object's lowest up to one step over the line. Lower occluders leave a gap that the beams
    passing over them crossed and found empty: a tree's crown over a pedestrian floats.
    """
    distance = float(np.hypot(*center_xy))
    if distance < 1.0:
        return False
    azimuth = np.arctan2(center_xy[1], center_xy[0])
    r = np.hypot(points[:, 0], points[:, 1])
    d_az = np.abs(wrap_angle(np.arctan2(points[:, 1], points[:, 0]) - azimuth))
    near = (r < distance - 0.5) & (d_az <= np.radians(half_angle_deg)) & (height < lowest)
    if int(near.sum()) < min_points:
        return False
    if sensor_height is None:
        return True
    shadow = sensor_height + (height[near] - sensor_height) * distance / np.maximum(r[near], 0.5)
    reach = float(np.partition(shadow, len(shadow) - min_points)[len(shadow) - min_points])
    return reach >= lowest - (distance * np.tan(np.radians(2 * beam_step_deg)) + 0.1)


def kerb_between(ground_xyz: np.ndarray | None, sensor_xy: np.ndarray, target_xy: np.ndarray, near_range: float,
                 step: float, run: float, half_width: float = 1.0, bin_size: float = 0.25) -> bool:
    """Return whether the ground along the ray from the sensor to `target_xy` climbs a kerb before `near_range`.

    Ground points [G, 3] within `half_width` of the ray, from 1 m out to 0.5 m short of
    `near_range` (the object's nearest return: its own lowest returns are not ground), are
    binned every `bin_size` m of range. Each bin's ground is the lower fifth of its heights (at
    least 2 points: another object's low returns lie above the ground beside them); the ground
    climbs a kerb where a bin lies at least `step` m above one at most `run` m nearer.
    """
    offset = np.asarray(target_xy, float) - sensor_xy
    distance = float(np.hypot(*offset))
    end = near_range - 0.5
    if ground_xyz is None or len(ground_xyz) == 0 or distance < 1e-6 or end <= 1.0:
        return False
    u = offset / distance
    rel = ground_xyz[:, :2] - sensor_xy
    along = rel @ u
    inside = (along > 1.0) & (along < end) & (np.abs(rel @ np.array([-u[1], u[0]])) <= half_width)
    bins = np.floor(along[inside] / bin_size).astype(np.int64)
    z = ground_xyz[inside, 2]
    order = np.lexsort((z, bins))
    bins, z = bins[order], z[order]
    keys, first, counts = np.unique(bins, return_index=True, return_counts=True)
    enough = counts >= 2
    keys, low = keys[enough], z[first + (counts - 1) // 5][enough]
    lag_max = int(round(run / bin_size))
    for shift in range(1, lag_max + 1):
        if shift >= len(keys):
            break
        close = keys[shift:] - keys[:-shift] <= lag_max
        if np.any(low[shift:][close] - low[:-shift][close] >= step):
            return True
    return False


def _ring_scan_order(points: np.ndarray, ring: np.ndarray, sensor_xyz: np.ndarray):
    """Return (order, range, azimuth, ring) of returns sorted as the lasers scanned them: by ring, then
    azimuth about the sensor (measured from the points' mean direction, so a cluster straddling
    +-pi stays contiguous)."""
    rel = np.asarray(points, float) - np.asarray(sensor_xyz, float)[None]
    dist = np.linalg.norm(rel, axis=1)
    mean_dir = math.atan2(rel[:, 1].mean(), rel[:, 0].mean())
    c, s_ = math.cos(mean_dir), math.sin(mean_dir)
    azimuth = np.arctan2(rel[:, 1] * c - rel[:, 0] * s_, rel[:, 0] * c + rel[:, 1] * s_)
    order = np.lexsort((azimuth, ring))
    return order, dist[order], azimuth[order], np.asarray(ring)[order]


def ring_links(points: np.ndarray, ring: np.ndarray, sensor_xyz: np.ndarray, kept: np.ndarray,
               max_step_deg: float, max_range_step: float, see_through: float = 0.3) -> np.ndarray:
    """Return [L, 2] indices of pairs of `kept` returns of one sweep that no beam between them saw past.

    Two kept returns (object points, not ground) that follow each other in their laser ring,
    at most `max_step_deg` apart in azimuth with ranges within `max_range_step` (m), lie on one
    surface unless a return between them in the ring (ground, or anything not kept) lies
    farther than the nearer of the two less `see_through` (m): that beam saw through a gap.
    Beams between them that returned nothing (black paint, glass) or hit something nearer (an
    occluder) do not break the link.

    Args:
        points: [N, 3] one sweep's returns (ego frame); ring: [N] their rings; kept: [N] bool.
        sensor_xyz: [3] the LiDAR's position.
    """
    kept = np.asarray(kept, bool)
    if int(kept.sum()) < 2:
        return np.zeros((0, 2), np.int64)
    order, r, a, k = _ring_scan_order(points, ring, sensor_xyz)
    pos = np.flatnonzero(kept[order])  # sequence positions of the kept returns
    p, q = pos[:-1], pos[1:]
    near = np.minimum(r[p], r[q])
    ok = ((k[p] == k[q]) & (a[q] > a[p]) & (a[q] - a[p] <= math.radians(max_step_deg))
          & (np.abs(r[q] - r[p]) <= max_range_step))
    between = q - p - 1
    # Links this short span only a few beams: look at each of them.
    for offset in range(1, int(between[ok].max(initial=0)) + 1):
        has = ok & (between >= offset)
        ok[has] &= r[p[has] + offset] < near[has] - see_through
    return np.stack([order[p[ok]], order[q[ok]]], 1).astype(np.int64)


def ring_roughness(points: np.ndarray, ring: np.ndarray, sensor_xyz: np.ndarray, max_step_deg: float = 0.75,
                   min_triplets: int = 5) -> float:
    """Return how far a cluster's returns depart from a smooth surface along each laser ring (m).

    Along one ring the returns of a hard surface (a car's panels, a wall, a barrier) trace a
    smooth curve in range: each return's range differs from the value interpolated between
    its two neighbours by little more than the sensor's range noise (HDL-32E: 2 cm). Leaves and
    twigs scatter the beam, so a hedge's or a tree crown's neighbouring returns jump by
    decimetres. The measure is the median, over all runs of three consecutive returns of one
    ring whose azimuth steps are at most `max_step_deg`, of |range - interpolated range|.

    Args:
        points: [N, 3] the cluster's returns of one sweep (ego frame); ring: [N] their laser ring.
        sensor_xyz: [3] the LiDAR's position in the same frame.
        min_triplets: fewer such runs give `ROUGHNESS_UNKNOWN` (-1).

    Returns:
        the median deviation in metres, or -1 (unknown).
    """
    from ovrecon.proposals.shape import ROUGHNESS_UNKNOWN

    if len(points) < 3:
        return ROUGHNESS_UNKNOWN
    _, r, a, k = _ring_scan_order(points, ring, sensor_xyz)
    step = np.diff(a)
    linked = (k[1:] == k[:-1]) & (step > 0) & (step <= math.radians(max_step_deg))
    ok = linked[:-1] & linked[1:]
    if int(ok.sum()) < min_triplets:
        return ROUGHNESS_UNKNOWN
    left, right = step[:-1][ok], step[1:][ok]
    t = left / (left + right)  # where the middle return lies between its neighbours
    middle = np.flatnonzero(ok) + 1
    expected = (1 - t) * r[middle - 1] + t * r[middle + 1]
    return float(np.median(np.abs(r[middle] - expected)))


def detect_clusters(points_ego: np.ndarray, config: ClusterConfig | None = None,
                    time_lag: np.ndarray | None = None, ring: np.ndarray | None = None,
                    sensor_xyz: np.ndarray | None = None) -> list[Detection]:
    """Return the clusters of an ego cloud [N, 3] as `Detection` values (UNION's filters not yet applied).

    Points of several sweeps carry their `time_lag` (s); a cluster whose sweeps drift is moved
    to the keyframe's time with its estimated velocity before its box is fitted. Where the
    points carry their laser `ring` [N] and the LiDAR's ego position `sensor_xyz` [3] is given,
    each cluster's surface roughness along the rings of the keyframe's own sweep is measured
    (`ring_roughness`); else it is unknown. Clusters are split at gaps, roof-line steps and
    overhangs (`split_at_gaps`, `split_at_steps`, `split_overhangs`); with `sensor_xyz`, a car's
    bumper is then joined to the body behind its hood (`join_across_hoods`).
    """
    from ovrecon.proposals.shape import ROUGHNESS_UNKNOWN, SPEED_UNKNOWN, shape_features

    config = config or ClusterConfig()
    points_ego = require_finite("points_ego", require_shape("points_ego", points_ego, (None, 3))).astype(np.float64)
    if len(points_ego) == 0:
        log.warning("propose: empty point cloud, no proposals")
        return []
    pre = preprocess_points(points_ego, config, time_lag, ring)
    points, height, ground = pre.points, pre.height, pre.ground
    # The keyframe's own sweep, in the order its lasers scanned it: the roughness measure.
    own_sweep = (pre.ring >= 0) & (pre.time_lag <= 1e-6) if sensor_xyz is not None else np.zeros(len(points), bool)
    if len(points) < config.min_points:
        log.warning("propose: %d points above the ground (of %d), no proposals", len(points), len(points_ego))
        return []
    cluster_input = points.copy()
    if config.cluster_2d:
        cluster_input[:, 2] = 0.0
    voxels, voxel_of_point = voxel_downsample(cluster_input, config.voxel_size)
    voxel_labels = cluster_dbscan(voxels, config.dbscan_eps, config.dbscan_min_points, config.backend)
    labels = voxel_labels[voxel_of_point]
    valid = labels >= 0
    if not valid.any():
        return []
    order = np.argsort(labels[valid], kind="stable")
    idx = np.flatnonzero(valid)[order]
    sorted_labels = labels[idx]
    starts = np.flatnonzero(np.r_[True, sorted_labels[1:] != sorted_labels[:-1]])
    ends = np.r_[starts[1:], len(idx)]
    rng = np.random.default_rng(config.seed)
    wall_rng = np.random.default_rng([config.seed, 1])  # its own stream: the box fits' subsamples stay as they were
    sensor_xy = np.zeros(2) if sensor_xyz is None else np.asarray(sensor_xyz, float)[:2]
    sensor_height = (None if sensor_xyz is None or config.occlusion_beam_step <= 0
                     else float(sensor_xyz[2] - ground.ground_z(sensor_xy[None])[0]))
    span = float(np.ptp(pre.time_lag)) if len(pre.time_lag) else 0.0
    moving_sweeps = span > 0.05
    speed_known = span >= config.speed_min_span  # over less time, "no motion found" says little
    detections = []
    # Per DBSCAN cluster: its velocity from the sweeps, its points moved to the keyframe's time,
    # then split at gaps (objects in one lane at one speed smear into each other before that).
    moved = points.copy()
    velocity_of = np.zeros((len(points), 2))
    groups, overhung = [], []
    # Consecutive returns of one ring of the keyframe's sweep on one surface: a gap they span is
    # the scan's spacing, not space between two objects (`split_at_gaps`). Only where that sweep
    # is all there is: earlier sweeps, seen from elsewhere along the ego's path, fill the spacing
    # in, and a gap that stays is one.
    links = np.zeros((0, 2), np.int64)
    if own_sweep.any() and config.split_link_step > 0 and span <= 1e-6:
        lag_in = np.zeros(len(points_ego)) if time_lag is None else np.asarray(time_lag, float)
        sweep = np.flatnonzero((np.asarray(ring) >= 0) & (lag_in <= 1e-6))  # the whole keyframe sweep
        pre_of = np.full(len(points_ego), -1, np.int64)
        pre_of[pre.index] = np.arange(len(points))
        kept = pre_of[sweep] >= 0
        links = pre_of[sweep[ring_links(points_ego[sweep], np.asarray(ring)[sweep], sensor_xyz, kept,
                                        config.split_link_step, config.split_link_range)]]
        links = links[(labels[links[:, 0]] == labels[links[:, 1]]) & (labels[links[:, 0]] >= 0)]
    link_label = labels[links[:, 0]]
    local_of = np.full(len(points), -1, np.int64)
    for start, end in zip(starts, ends):
        if end - start < config.min_points:
            continue
        members = idx[start:end]
        local_of[members] = np.arange(len(members))
        member_links = local_of[links[link_label == labels[members[0]]]]
        if moving_sweeps:
            velocity = estimate_cluster_velocity(points[members], pre.time_lag[members], config)
            if velocity.any():
                moved[members, :2] += velocity[None] * pre.time_lag[members, None]
                velocity_of[members] = velocity
        for front in people_at_walls(members, moved[members, :2], height[members], config, wall_rng):
            people = split_person_pairs(front, moved[front, :2], height[front], config)
            groups += people  # copies: the wall's cluster keeps these returns
            overhung += [False] * len(people)
        # a row of parked cars is no taller than its tallest van: only such clusters search the rectangle's sides
        row_like = float(height[members].max()) <= config.row_max_top
        pieces = split_at_gaps(members, moved[members, :2], config.split_gap, config.split_min_length, member_links,
                               row_like)
        if moving_sweeps and not velocity_of[members[0]].any() and len(pieces) > 1:
            # A car passing a parked one smears into it; apart, its ends may show its motion.
            again = []
            for piece in pieces:
                piece_velocity = estimate_cluster_velocity(points[piece], pre.time_lag[piece], config,
                                                           centroids_too=False)
                if piece_velocity.any():
                    moved[piece, :2] += piece_velocity[None] * pre.time_lag[piece, None]
                    velocity_of[piece] = piece_velocity
                    again += split_at_gaps(piece, moved[piece, :2], config.split_gap, config.split_min_length)
                else:
                    again.append(piece)
            pieces = again
        for piece in pieces:
            for part in split_at_steps(piece, moved[piece, :2], height[piece], config.split_step,
                                       config.split_step_length):
                parts, under = split_overhangs(part, moved[part], height[part], config)
                for piece2, u in zip(parts, under):
                    people = split_person_pairs(piece2, moved[piece2, :2], height[piece2], config)
                    groups += people
                    overhung += [u] * len(people)
    if sensor_xyz is not None:
        under_groups = [g for g, u in zip(groups, overhung) if u]
        plain = join_across_hoods([g for g, u in zip(groups, overhung) if not u], moved, height,
                                  np.asarray(sensor_xyz, float)[:2], config)
        groups, overhung = plain + under_groups, [False] * len(plain) + [True] * len(under_groups)
    for members, under in zip(groups, overhung):
        if len(members) < config.min_points:
            continue
        xyz, h = moved[members], height[members]
        velocity = velocity_of[members[0]]
        search = xyz[:, :2]
        if len(search) > config.fit_max_points:
            search = search[rng.choice(len(search), config.fit_max_points, replace=False)]
        fit = fit_box_closeness(xyz[:, :2], config.yaw_step, config.closeness_d0, search)
        center_xy = np.asarray(fit.center, float)[None]
        bottom = float(ground.ground_z(center_xy)[0])
        speed = float(np.hypot(*velocity)) if speed_known else SPEED_UNKNOWN
        scan = members[own_sweep[members]]
        roughness = (ring_roughness(points[scan], pre.ring[scan], sensor_xyz, config.roughness_max_step,
                                    config.roughness_min_triplets) if len(scan) else ROUGHNESS_UNKNOWN)
        # What rises above an object split from its overhang is the overhang's.
        features = shape_features(xyz, h, center_xy[0], fit.yaw, None if under else pre.high_xy,
                                  speed=speed, roughness=roughness, sensor_xy=sensor_xy)
        occluded = bool(h.min() > config.max_bottom) and occluded_below(
            points, height, center_xy[0], float(h.min()), config.occlusion_azimuth,
            sensor_height=sensor_height, beam_step_deg=config.occlusion_beam_step)
        rise = bottom - float(plane_z(ground.global_plane, center_xy)[0])
        if rise > 0 and config.kerb_step > 0 and (0.0 if occluded else float(h.min())) + rise > config.max_bottom:
            near = float(np.hypot(*(xyz[:, :2] - sensor_xy).T).min())
            if not kerb_between(pre.ground_xyz, sensor_xy, center_xy[0], near, config.kerb_step, config.kerb_run):
                rise = 0.0  # the road itself climbs: a hill the sector's plane follows
        detections.append(Detection(xyz, h, fit, bottom, float(xyz[:, 2].max()), features, velocity, occluded,
                                    pre.time_lag[members], rise))
    return detections


def passes_filters(length: float, width: float, height: float, lowest: float, distance: float,
                   config: ClusterConfig) -> bool:
    """Return whether a (completed) box passes UNION's size and shape filters (range-aware bottom test)."""
    if length > config.max_length or width > config.max_width or height < config.min_height:
        return False
    if length * width < config.min_area or length > config.max_aspect * max(width, 1e-6):
        return False
    # A distant object's lowest return sits higher: the lowest beam reaches the ground only so far.
    return lowest <= config.max_bottom + config.bottom_slope * max(0.0, distance - 20.0)


def propose_from_points(points_ego: np.ndarray, config: ClusterConfig | None = None,
                        source: str = "cluster", time_lag: np.ndarray | None = None,
                        ring: np.ndarray | None = None, sensor_xyz: np.ndarray | None = None) -> list[Proposal]:
    """Return class-agnostic proposals of one keyframe's ego points [N, 3], best score first.

    The visible footprint of each cluster is widened to ``min_extent`` away from the sensor;
    no class prior is used (the scene-level `propose_scene_boxes` completes boxes amodally).
    An empty or all-ground cloud gives [] with a logged warning, never an error.
    """
    config = config or ClusterConfig()
    proposals = []
    for det in detect_clusters(points_ego, config, time_lag, ring, sensor_xyz):
        proposal = _box_from_detection(det, config, source)
        if proposal is not None:
            proposals.append(proposal)
    proposals.sort(key=lambda p: -p.score)
    return proposals


def grow_away_from_sensor(center: np.ndarray, yaw: float, length: float, width: float, min_length: float,
                          min_width: float, sensor_xy: np.ndarray, toward: tuple[bool, bool] = (False, False),
                          far_share: tuple[float, float] = (1.0, 1.0)) -> tuple[np.ndarray, float, float]:
    """Return (centre [2], length, width) of a footprint rectangle grown to at least (min_length, min_width).

    The rectangle is centred at `center` [2] with its length along `yaw`. Each side that grows
    grows away from the sensor at `sensor_xy` [2]: a LiDAR sees only an object's near faces;
    `toward` (length axis, width axis) turns a side's growth towards the sensor instead.
    `far_share` (length axis, width axis) is the share of the growth on the far side, the rest
    on the near one: 1 for solid bodies, 0.5 (about the centre) for a bicycle seen from its
    side, whose returns lie along its wheels' plane and not on a near face.
    """
    center = np.asarray(center, float)
    e1 = np.array([math.cos(yaw), math.sin(yaw)])
    e2 = np.array([-e1[1], e1[0]])
    out_l, out_w = max(min_length, length), max(min_width, width)
    for axis, extent, target, flip, share in ((e1, length, out_l, toward[0], far_share[0]),
                                              (e2, width, out_w, toward[1], far_share[1])):
        away = 1.0 if float((center - sensor_xy) @ axis) >= 0 else -1.0
        away = -away if flip else away
        center = center + axis * away * (target - extent) * (share - 0.5)
    return center, out_l, out_w


def _box_from_detection(det: Detection, config: ClusterConfig, source: str) -> Proposal | None:
    """Return the proposal of one detection's visible footprint, or None when UNION's filters reject it."""
    fit = det.fit
    center, length, width = grow_away_from_sensor(fit.center, fit.yaw, fit.length, fit.width, config.min_extent,
                                                  config.min_extent, np.zeros(2))
    box_height = det.top - det.bottom
    if not passes_filters(length, width, box_height, det.lowest, float(np.hypot(*center)), config):
        return None
    box = Box3D.from_yaw([center[0], center[1], (det.top + det.bottom) / 2], [width, length, box_height], fit.yaw, "ego")
    return Proposal(box, min(1.0, len(det.points) / config.score_points), source, len(det.points))


def sweep_count(sample: "Sample", config: ClusterConfig) -> int:
    """Return how many sweeps (keyframe included) to aggregate: at most ``nsweeps``, none older than ``max_time_lag``."""
    count = 1
    for sweep in sample.sweeps[: config.nsweeps - 1]:
        if (sample.timestamp - sweep.timestamp) / 1e6 > config.max_time_lag + 1e-6:
            break
        count += 1
    return count


def propose_sample(sample: "Sample", config: ClusterConfig | None = None,
                   imported: Sequence[Proposal] | None = None) -> list[Proposal]:
    """Return a sample's proposals: the `imported` ones when given, else clustered from its LiDAR.

    Args:
        sample: the keyframe (its LiDAR is read only when clustering).
        config: clustering parameters (default `ClusterConfig()`); ``config.nsweeps`` sweeps are aggregated.
        imported: proposals already in the sample's ego frame (from `ovrecon.proposals.importers`);
            an empty sequence means "the importer had no boxes for this sample" and gives [].
    """
    if imported is not None:
        return sorted(imported, key=lambda p: -p.score)
    config = config or ClusterConfig()
    cloud = sample.load_lidar(nsweeps=sweep_count(sample, config))
    if len(cloud) == 0:
        log.warning("sample %s: empty LiDAR sweep, no proposals", sample.token)
        return []
    return propose_from_points(cloud.xyz, config, time_lag=cloud.time_lag, ring=cloud.ring,
                               sensor_xyz=sample.T_ego_lidar.matrix[:3, 3])
