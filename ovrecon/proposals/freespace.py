"""Free-space evidence: LiDAR rays that run through where a completed box would be solid.

A LiDAR return at range r says that the ray from the sensor to it met nothing before r. An
amodal box claims space the rays may have crossed: where many of the rays that reach its core
run on through it, the object is not there (free-space carving, as in visibility-aware LiDAR
detection). Completion (`ovrecon.proposals.complete`) grows a box's hidden sides away from the
sensor, which sees only near faces; where the rays say that space is free (the visible part is
an object's far end, seen past its occluder), the side grows towards the sensor instead.

Convention:
    The *core* of a box is its central `CORE_FRACTION` of the footprint's length and width and
    the heights `CORE_BAND` (fractions of its height above its bottom): completion errors of a
    few decimetres at the faces and the gap under a body do not count. A ray *reaches* the core
    when the segment from the sensor to its return enters it; it *passes* when it runs at least
    `MIN_DEPTH` through the core before its return (beyond the core, or inside it on a surface
    deep within: either way that much of the core is free). A ray that clips a corner of the core
    does not pass. Counts come from one sweep (the keyframe's), whose rays share one origin.
"""

from __future__ import annotations

import math

import numpy as np

from ovrecon.proposals.cluster import wrap_angle

CORE_FRACTION = 0.6
CORE_BAND = (0.35, 0.85)
MIN_DEPTH = 0.3  # m a ray must run through a core to pass


class RayCaster:
    """The rays of one sweep, indexed by azimuth, for counting passes through boxes.

        caster = RayCaster(xyz, origin)                 # [N, 3] returns, [3] sensor (same frame)
        passes, reach = caster.count(center_xy, bottom, lwh, yaw)
    """

    def __init__(self, xyz: np.ndarray, origin: np.ndarray):
        xyz = np.asarray(xyz, np.float64).reshape(-1, 3)
        self.origin = np.asarray(origin, np.float64).reshape(3)
        rel = xyz - self.origin
        azimuth = np.arctan2(rel[:, 1], rel[:, 0])
        order = np.argsort(azimuth, kind="stable")
        self.azimuth = azimuth[order]
        self.points = xyz[order]

    def __len__(self) -> int:
        return len(self.points)

    def _window(self, lo: float, hi: float) -> np.ndarray:
        """Return the returns whose azimuth lies in [lo, hi] (radians, hi - lo < 2 pi, wrapping at +-pi)."""
        def span(a: float, b: float) -> np.ndarray:
            i, j = np.searchsorted(self.azimuth, a, "left"), np.searchsorted(self.azimuth, b, "right")
            return self.points[i:j]
        if lo < -math.pi:
            return np.concatenate([span(lo + 2 * math.pi, math.pi), span(-math.pi, hi)])
        if hi > math.pi:
            return np.concatenate([span(lo, math.pi), span(-math.pi, hi - 2 * math.pi)])
        return span(lo, hi)

    def count(self, center_xy, bottom: float, lwh, yaw: float) -> tuple[int, int]:
        """Return (passes, reach): rays that run `MIN_DEPTH` or more through the box's core, and rays that enter it.

        The box stands on `bottom` (z) with footprint centre `center_xy` [2], size `lwh`
        (length along `yaw`, width, height). A sensor inside the footprint counts nothing.
        """
        l, w, h = (float(v) for v in lwh)
        cx, cy = float(center_xy[0]), float(center_xy[1])
        c, s = math.cos(yaw), math.sin(yaw)
        half = np.array([CORE_FRACTION * l / 2, CORE_FRACTION * w / 2])
        ox, oy = self.origin[0] - cx, self.origin[1] - cy
        o_local = np.array([c * ox + s * oy, -s * ox + c * oy, self.origin[2]])
        if abs(o_local[0]) <= half[0] and abs(o_local[1]) <= half[1]:
            return 0, 0
        corners = np.array([[sx * half[0], sy * half[1]] for sx in (-1, 1) for sy in (-1, 1)])
        world = corners @ np.array([[c, s], [-s, c]]) + np.array([cx, cy])
        az = np.arctan2(world[:, 1] - self.origin[1], world[:, 0] - self.origin[0])
        mid = math.atan2(cy - self.origin[1], cx - self.origin[0])
        offset = wrap_angle(az - mid)
        points = self._window(mid + float(offset.min()), mid + float(offset.max()))
        if not len(points):
            return 0, 0
        px, py = points[:, 0] - cx, points[:, 1] - cy
        p_local = np.stack([c * px + s * py, -s * px + c * py, points[:, 2]], axis=1)
        lo = np.array([-half[0], -half[1], bottom + CORE_BAND[0] * h])
        hi = np.array([half[0], half[1], bottom + CORE_BAND[1] * h])
        d = p_local - o_local
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (lo - o_local) / d
            t2 = (hi - o_local) / d
        near = np.minimum(t1, t2)
        far = np.maximum(t1, t2)
        # An axis the ray runs parallel to: inside the slab on it (nan/inf) constrains nothing,
        # outside it the ray never enters.
        parallel = d == 0
        inside = (o_local >= lo) & (o_local <= hi)
        near = np.where(parallel, np.where(inside, -np.inf, np.inf), near)
        far = np.where(parallel, np.where(inside, np.inf, -np.inf), far)
        t_in, t_out = near.max(axis=1), far.min(axis=1)
        reach = (t_in < t_out) & (t_out > 0) & (t_in < 1.0)
        depth = (np.minimum(t_out, 1.0) - np.maximum(t_in, 0.0)) * np.linalg.norm(d, axis=1)
        passes = reach & (depth >= MIN_DEPTH)
        return int(passes.sum()), int(reach.sum())


def keyframe_caster(cloud, sensor: np.ndarray) -> RayCaster:
    """Return the `RayCaster` of a cloud's keyframe sweep (its returns with the smallest time lag)."""
    if cloud.time_lag is None or not len(cloud.time_lag):
        return RayCaster(cloud.xyz, sensor)
    return RayCaster(cloud.xyz[cloud.time_lag <= float(np.min(cloud.time_lag)) + 1e-6], sensor)


__all__ = ["CORE_BAND", "CORE_FRACTION", "MIN_DEPTH", "RayCaster", "keyframe_caster"]
