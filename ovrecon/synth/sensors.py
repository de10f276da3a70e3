"""The synthetic sensor rig (nuScenes geometry) and ray casting of the world with Open3D.

Convention:
    Calibrations are nuScenes': ``T_ego_lidar`` puts LIDAR_TOP 1.84 m above the rear axle with
    its x to the car's right and y forward; each camera's ``T_ego_cam`` maps OpenCV camera axes
    (x right, y down, z forward) to ego axes, facing the yaw of `CameraSpec.yaw_deg` (0 = ego +x,
    counter-clockwise). Intrinsics are given for 1600x900 and scaled per axis to the image size.
    A LiDAR ray leaves the sensor at azimuth phi (about LiDAR +z, from LiDAR +y, clockwise, so
    columns sweep the way a roof LiDAR spins) and elevation theta; ring r is the r-th beam from
    the lowest. Points are written in the LiDAR frame. Depth maps hold the camera-frame z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ovrecon.geometry import RigidTransform
from ovrecon.synth.world import World, facade_appearance, ground_appearance

REFERENCE_SIZE = (1600, 900)


@dataclass(frozen=True)
class CameraSpec:
    """One camera of the rig, at the 1600x900 reference resolution."""

    channel: str
    translation: tuple[float, float, float]  # in the ego frame, metres
    yaw_deg: float
    focal: float  # pixels at 1600x900
    cx: float
    cy: float

    def K(self, width: int, height: int) -> np.ndarray:
        """Return the intrinsics [3, 3] for an image of width x height (scaled per axis)."""
        sx, sy = width / REFERENCE_SIZE[0], height / REFERENCE_SIZE[1]
        return np.array([[self.focal * sx, 0.0, self.cx * sx], [0.0, self.focal * sy, self.cy * sy], [0.0, 0.0, 1.0]])

    def T_ego_cam(self) -> RigidTransform:
        """Return the camera's calibration ``ego <- cam:<channel>``."""
        a = np.deg2rad(self.yaw_deg)
        forward = np.array([np.cos(a), np.sin(a), 0.0])
        right = np.array([np.sin(a), -np.cos(a), 0.0])
        down = np.array([0.0, 0.0, -1.0])
        return RigidTransform.from_rt(np.stack([right, down, forward], axis=1), np.array(self.translation),
                                      "ego", f"cam:{self.channel}")


# nuScenes-like rig (positions, yaws and focal lengths close to the real calibration of the
# Renault Zoe fleet; CAM_BACK has the wide lens).
CAMERA_RIG = (
    CameraSpec("CAM_FRONT", (1.700, 0.016, 1.511), 0.0, 1266.4, 816.3, 491.5),
    CameraSpec("CAM_FRONT_RIGHT", (1.551, -0.493, 1.496), -55.0, 1260.8, 807.9, 495.3),
    CameraSpec("CAM_BACK_RIGHT", (1.015, -0.480, 1.562), -110.0, 1259.5, 807.3, 501.2),
    CameraSpec("CAM_BACK", (0.028, 0.003, 1.579), 180.0, 809.2, 829.2, 481.8),
    CameraSpec("CAM_BACK_LEFT", (1.036, 0.485, 1.591), 110.0, 1256.7, 817.8, 451.9),
    CameraSpec("CAM_FRONT_LEFT", (1.524, 0.495, 1.510), 55.0, 1272.6, 826.6, 479.8),
)


@dataclass(frozen=True)
class LidarSpec:
    """A 32-beam spinning LiDAR like nuScenes' Velodyne HDL-32E."""

    beams: int = 32
    elevation_min_deg: float = -30.67
    elevation_max_deg: float = 10.67
    azimuth_steps: int = 1090
    max_range: float = 70.0
    min_range: float = 0.5
    range_noise: float = 0.015  # metres, standard deviation
    noise_clip: float = 0.045  # noise is truncated at this magnitude
    dropout: float = 0.01  # probability that a return is lost
    translation: tuple[float, float, float] = (0.943, 0.0, 1.841)

    def T_ego_lidar(self) -> RigidTransform:
        """Return the calibration ``ego <- lidar`` (LiDAR x = ego -y, LiDAR y = ego x)."""
        R = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
        return RigidTransform.from_rt(R, np.array(self.translation), "ego", "lidar")

    def directions(self) -> tuple[np.ndarray, np.ndarray]:
        """Return unit ray directions [beams * steps, 3] in the LiDAR frame and each ray's ring [N]."""
        elev = np.deg2rad(np.linspace(self.elevation_min_deg, self.elevation_max_deg, self.beams))
        phi = 2 * np.pi * np.arange(self.azimuth_steps) / self.azimuth_steps
        P, E = np.meshgrid(phi, elev, indexing="ij")  # column-major: one azimuth column after another
        dirs = np.stack([np.sin(P) * np.cos(E), np.cos(P) * np.cos(E), np.sin(E)], axis=-1).reshape(-1, 3)
        ring = np.broadcast_to(np.arange(self.beams), P.shape).reshape(-1)
        return dirs, ring


_KIND_GROUND, _KIND_FACADE, _KIND_PLAIN, _KIND_OBJECT = 0, 1, 2, 3


class SnapshotScene:
    """The world frozen at one instant, ready for ray casting (Open3D RaycastingScene).

    Geometry ids map to `kind` (ground, facade, plain, object) and to `object_index` (-1 for
    static geometry); per-triangle colour and reflectivity are looked up through `tri_offset`.
    """

    def __init__(self, world: World, t: float, margin: float, threads: int = 0):
        import open3d as o3d

        self.world = world
        self.threads = threads
        self.scene = o3d.t.geometry.RaycastingScene()
        kinds, objects, offsets, colors, refls = [], [], [], [], []
        total = 0
        parts = [(_KIND_GROUND, -1, world.static_meshes["ground"]), (_KIND_FACADE, -1, world.static_meshes["facade"]),
                 (_KIND_PLAIN, -1, world.static_meshes["plain"])]
        parts += [(_KIND_OBJECT, obj.index, obj.mesh_at(t, margin)) for obj in world.objects]
        for kind, index, mesh in parts:
            gid = self.scene.add_triangles(mesh.vertices.astype(np.float32), mesh.triangles.astype(np.uint32))
            if gid != len(kinds):  # pragma: no cover - Open3D numbers geometries consecutively
                raise RuntimeError(f"unexpected Open3D geometry id {gid}")
            kinds.append(kind)
            objects.append(index)
            offsets.append(total)
            colors.append(mesh.colors)
            refls.append(mesh.reflectivity)
            total += mesh.num_triangles
        self.kind = np.array(kinds + [-1], np.int64)  # the extra entry answers misses (remapped to -1)
        self.object_index = np.array(objects + [-1], np.int64)
        self.tri_offset = np.array(offsets + [0], np.int64)
        self.tri_color = np.concatenate(colors).astype(np.float64)
        self.tri_refl = np.concatenate(refls).astype(np.float64)

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> dict:
        """Return first hits of rays (origins [N, 3] or [3], unit directions [N, 3], street frame).

        Keys: ``t`` [N] distance (inf for a miss), ``gid`` [N] geometry slot (-1 for a miss),
        ``normal`` [N, 3] facing the ray, ``point`` [N, 3], ``object`` [N] object index or -1,
        ``kind`` [N] material kind or -1, ``tri`` [N] row into the triangle tables.
        """
        rays = np.empty((len(directions), 6), np.float32)
        rays[:, :3] = origins
        rays[:, 3:] = directions
        out = self.scene.cast_rays(rays, nthreads=self.threads)
        t = out["t_hit"].numpy().astype(np.float64)
        hit = np.isfinite(t)
        gid = out["geometry_ids"].numpy().astype(np.int64)
        gid = np.where(hit, gid, len(self.kind) - 1)
        prim = np.where(hit, out["primitive_ids"].numpy().astype(np.int64), 0)
        normal = out["primitive_normals"].numpy().astype(np.float64)
        flip = np.sum(normal * directions, axis=1) > 0
        normal[flip] *= -1
        point = origins + np.where(hit, t, 0.0)[:, None] * directions
        return {
            "t": t, "hit": hit, "gid": np.where(hit, gid, -1), "normal": normal, "point": point,
            "object": self.object_index[gid], "kind": np.where(hit, self.kind[gid], -1),
            "tri": self.tri_offset[gid] + prim,
        }

    def silhouette_counts(self, origins: np.ndarray, directions: np.ndarray, num_objects: int) -> np.ndarray:
        """Return, per object, how many rays pass through it at all, occluders ignored [num_objects]."""
        rays = np.empty((len(directions), 6), np.float32)
        rays[:, :3] = origins
        rays[:, 3:] = directions
        out = self.scene.list_intersections(rays, nthreads=self.threads)
        ray_ids = out["ray_ids"].numpy().astype(np.int64)
        objects = self.object_index[out["geometry_ids"].numpy().astype(np.int64)]
        keep = objects >= 0
        pairs = np.unique(ray_ids[keep] * (num_objects + 1) + objects[keep])
        return np.bincount(pairs % (num_objects + 1), minlength=num_objects)[:num_objects]

    def appearance(self, hits: dict) -> tuple[np.ndarray, np.ndarray]:
        """Return albedo RGB [N, 3] (0-255 floats) and reflectivity [N] at the hit points."""
        n = len(hits["t"])
        rgb = np.zeros((n, 3))
        refl = np.zeros(n)
        hit = hits["hit"]
        rgb[hit] = self.tri_color[hits["tri"][hit]]
        refl[hit] = self.tri_refl[hits["tri"][hit]]
        ground = hits["kind"] == _KIND_GROUND
        if ground.any():
            rgb[ground], refl[ground] = ground_appearance(hits["point"][ground], self.world.layout)
        facade = hits["kind"] == _KIND_FACADE
        if facade.any():
            rgb[facade] = facade_appearance(hits["point"][facade], hits["normal"][facade], rgb[facade])
        return rgb, refl


SUN = np.array([0.35, 0.45, 0.82]) / np.linalg.norm([0.35, 0.45, 0.82])  # street frame


def shade(rgb: np.ndarray, hits: dict, directions: np.ndarray) -> np.ndarray:
    """Return uint8 colours [N, 3]: Lambertian sun plus sky ambient, distance haze, and sky for misses."""
    normal = hits["normal"]
    lambert = np.clip(normal @ SUN, 0.0, None)
    ambient = 0.35 + 0.15 * np.clip(normal[:, 2], 0.0, None)
    lit = rgb * (ambient + 0.65 * lambert)[:, None]
    haze = 1.0 - np.exp(-np.where(hits["hit"], hits["t"], 0.0) / 600.0)
    sky_near, sky_top = np.array([205.0, 215.0, 228.0]), np.array([105.0, 145.0, 205.0])
    lit = lit * (1 - haze[:, None]) + sky_near * haze[:, None]
    up = np.clip(directions[:, 2], 0.0, 1.0)[:, None] ** 0.6
    sky = sky_near * (1 - up) + sky_top * up
    out = np.where(hits["hit"][:, None], lit, sky)
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


@dataclass(frozen=True, eq=False)
class CameraRender:
    """One rendered camera image with its exact ground truth.

    Attributes:
        rgb: uint8 [H, W, 3].
        depth: float32 [H, W] camera-frame z in metres, 0 where the ray meets nothing.
        object_index: int32 [H, W] index of the world object seen, -1 for background and sky.
        visible_pixels: int64 [num_objects] pixels where each object is the first surface.
        silhouette_pixels: int64 [num_objects] pixels whose ray meets the object at all.
    """

    rgb: np.ndarray
    depth: np.ndarray
    object_index: np.ndarray
    visible_pixels: np.ndarray
    silhouette_pixels: np.ndarray


def camera_ray_directions(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """Return unit camera-frame directions [H * W, 3] through the pixel centres, row-major."""
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1).reshape(-1, 3)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def render_camera(snapshot: SnapshotScene, T_street_cam: RigidTransform, K: np.ndarray, width: int, height: int,
                  with_visibility: bool = True) -> CameraRender:
    """Return the image, depth and instance ground truth of a camera at pose ``T_street_cam``."""
    dirs_cam = camera_ray_directions(K, width, height)
    dirs = dirs_cam @ T_street_cam.rotation.T
    origin = T_street_cam.translation
    hits = snapshot.cast(origin, dirs)
    albedo, _ = snapshot.appearance(hits)
    rgb = shade(albedo, hits, dirs).reshape(height, width, 3)
    depth = np.where(hits["hit"], hits["t"] * dirs_cam[:, 2], 0.0).astype(np.float32).reshape(height, width)
    object_index = hits["object"].astype(np.int32).reshape(height, width)
    n = len(snapshot.world.objects)
    visible = np.bincount(object_index[object_index >= 0], minlength=n)[:n]
    silhouette = snapshot.silhouette_counts(origin, dirs, n) if with_visibility else np.zeros(n, np.int64)
    return CameraRender(rgb, depth, object_index, visible, silhouette)


@dataclass(frozen=True, eq=False)
class LidarSweepData:
    """One simulated LiDAR sweep.

    Attributes:
        points: float32 [N, 5] x, y, z (LiDAR frame), intensity (0-255), ring.
        object_index: int32 [N] index of the world object each return came from, -1 for background.
    """

    points: np.ndarray
    object_index: np.ndarray


def simulate_lidar(snapshot: SnapshotScene, T_street_lidar: RigidTransform, spec: LidarSpec,
                   rng: np.random.Generator) -> LidarSweepData:
    """Return one sweep: first returns within range, with truncated Gaussian range noise and dropout."""
    dirs_lidar, ring = spec.directions()
    dirs = dirs_lidar @ T_street_lidar.rotation.T
    hits = snapshot.cast(T_street_lidar.translation, dirs)
    _, refl = snapshot.appearance(hits)
    noise = np.clip(rng.normal(0.0, spec.range_noise, len(dirs)), -spec.noise_clip, spec.noise_clip)
    dropped = rng.random(len(dirs)) < spec.dropout
    keep = hits["hit"] & (hits["t"] <= spec.max_range) & (hits["t"] >= spec.min_range) & ~dropped
    r = hits["t"][keep] + noise[keep]
    xyz = dirs_lidar[keep] * r[:, None]
    cos_incidence = np.abs(np.sum(hits["normal"][keep] * dirs[keep], axis=1))
    intensity = np.clip(np.round(255.0 * refl[keep] * (0.3 + 0.7 * cos_incidence) * np.exp(-r / 80.0)), 0, 255)
    points = np.column_stack([xyz, intensity, ring[keep]]).astype(np.float32)
    return LidarSweepData(points, hits["object"][keep].astype(np.int32))
