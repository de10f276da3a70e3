"""Depth targets, the input cache and augmentation against direct computations on a synthetic keyframe (data_samples)."""

from __future__ import annotations

import os

import numpy as np
import pytest

torch = pytest.importorskip("torch")

W, H = 176, 64  # the student's input size in these tests
FH, FW = 8, 22  # its stride-8 feature map


@pytest.fixture(scope="module")
def sample(data_samples):
    from ovrecon.dataset import open_dataset

    return open_dataset(data_samples).scene("synth-0001").samples[0]


def direct_depth_bins(sample, bins):
    """Every LiDAR return projected by hand (K [R | t]), nearest return per feature pixel, nearest bin centre."""

    points = sample.load_lidar(1).xyz
    step = bins[1] - bins[0]
    expected = np.full((len(sample.cameras), FH, FW), -1, np.int64)
    best = np.full(expected.shape, np.inf)
    for v, channel in enumerate(sample.cameras):
        cam = sample.cameras[channel].camera.scaled(W, H)
        T = np.linalg.inv(cam.T_ego_cam.matrix)
        for p in points:
            x, y, z = T[:3, :3] @ p + T[:3, 3]
            if z < 0.1:  # NEAR_PLANE
                continue
            u, vv = (cam.K @ np.array([x / z, y / z, 1.0]))[:2]
            u, vv, z = (float(np.float32(t)) for t in (u, vv, z))  # the cache stores float32 coordinates
            if not (0 <= u < W and 0 <= vv < H) or not (bins[0] - step / 2 <= z < bins[-1] + step / 2):
                continue
            i, j = int(vv * FH // H), int(u * FW // W)
            if z < best[v, i, j]:
                best[v, i, j] = z
                expected[v, i, j] = int(np.clip(np.floor((z - bins[0]) / step + 0.5), 0, len(bins) - 1))
    return expected


def test_depth_targets_equal_a_direct_projection_of_the_lidar(sample):
    from ovrecon.distill.cache import build_entry
    from ovrecon.distill.data import depth_targets
    from ovrecon.distill.lifting import depth_bins

    bins = depth_bins()
    _, _, lidar = build_entry(sample, W, H)
    got = depth_targets(lidar, len(sample.cameras), W, H, FH, FW, bins)
    expected = direct_depth_bins(sample, bins)
    assert (expected >= 0).sum() > 100  # the keyframe has returns in most cameras
    np.testing.assert_array_equal(got, expected)


def test_depth_targets_follow_the_image_affine(sample):
    """A mirrored, scaled and cropped view gets the bins of the same returns at their moved pixels."""
    from ovrecon.distill.augment import image_affine
    from ovrecon.distill.data import depth_targets
    from ovrecon.distill.lifting import depth_bins

    bins = depth_bins()
    lidar = np.array([[0, 10.5, 20.5, 12.0], [1, 100.0, 40.0, 30.0], [0, 10.6, 20.2, 9.0]], np.float32)
    A = np.array([[-1.0, 0.0, W], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) @ np.array([[1.1, 0, -3.0], [0, 1.1, -2.0], [0, 0, 1]])
    got = depth_targets(lidar, 2, W, H, FH, FW, bins, np.stack([A, A]))
    step = bins[1] - bins[0]
    u0, v0 = A[0, 0] * 10.5 + A[0, 2], A[1, 1] * 20.5 + A[1, 2]
    assert got[0, int(v0 * FH // H), int(u0 * FW // W)] == round((9.0 - 1.0) / step)  # the nearer of two returns
    u1, v1 = A[0, 0] * 100.0 + A[0, 2], A[1, 1] * 40.0 + A[1, 2]
    assert got[1, int(v1 * FH // H), int(u1 * FW // W)] == round((30.0 - 1.0) / step)
    assert (got >= 0).sum() == 2
    assert callable(image_affine)


def test_cache_reuses_and_invalidates_on_source_or_size(sample, tmp_path, monkeypatch):
    import ovrecon.distill.cache as cache

    first = cache.cached_sample(sample, W, H, tmp_path)
    path = cache.entry_path(tmp_path, sample.token, W, H)
    assert path.is_file() and first.images.dtype == np.uint8 and first.images.shape == (6, 3, H, W)
    calls = []
    real = cache.build_entry
    monkeypatch.setattr(cache, "build_entry", lambda *a: calls.append(a) or real(*a))
    again = cache.cached_sample(sample, W, H, tmp_path)
    assert calls == []  # read from the cache: no decoding
    np.testing.assert_array_equal(again.images, first.images)
    np.testing.assert_array_equal(again.lidar, first.lidar)
    cache.cached_sample(sample, 2 * W, 2 * H, tmp_path)  # another size: its own entry, built
    assert len(calls) == 1 and cache.entry_path(tmp_path, sample.token, 2 * W, 2 * H).is_file()
    image = next(iter(sample.cameras.values())).path
    st = os.stat(image)
    os.utime(image, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))  # the source changed
    try:
        cache.cached_sample(sample, W, H, tmp_path)
        assert len(calls) == 2
        cache.cached_sample(sample, W, H, tmp_path)
        assert len(calls) == 2  # rebuilt once, then reused
    finally:
        os.utime(image, ns=(st.st_atime_ns, st.st_mtime_ns))


def test_image_augmentation_moves_content_and_intrinsics_together(sample):
    """A bright patch at the projection of a 3D point is found, after the warp, where the augmented camera projects it."""
    from ovrecon.distill.augment import augmented_cameras, warp_images

    cam = sample.cameras["CAM_FRONT"].camera.scaled(W, H)
    point = cam.T_ego_cam.apply(np.array([[3.0, 1.0, 20.0]]))  # 20 m in front of the camera
    uv = cam.project(point).uv[0]
    image = torch.zeros(1, 3, H, W)
    u, v = int(uv[0]), int(uv[1])
    image[:, :, v - 2:v + 3, u - 2:u + 3] = 1.0
    for flip in (False, True):
        A = np.array([[1.08, 0.0, -5.0], [0.0, 1.08, -2.0], [0.0, 0.0, 1.0]])
        if flip:
            A = np.array([[-1.0, 0.0, W], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) @ A
        warped = warp_images(image, [A])[0, 0]
        aug = augmented_cameras([cam], [A])[0]
        pc = np.linalg.inv(aug.T_ego_cam.matrix) @ np.append(point[0], 1.0)
        u2, v2 = (aug.K @ (pc[:3] / pc[2]))[:2]
        assert warped[int(v2), int(u2)] > 0.9, flip
        ys, xs = np.nonzero(warped.numpy() > 0.5)
        assert abs(xs.mean() + 0.5 - u2) < 1.0 and abs(ys.mean() + 0.5 - v2) < 1.0


def dilate(mask):
    out = mask.copy()
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            out |= np.roll(np.roll(mask, dr, 0), dc, 1)
    return out


def box_cells(box, grid):
    from ovrecon.bev.rasterize import rasterize_boxes

    return rasterize_boxes([box], ["car"], ["car"], grid).channel("car") > 0


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_bev_augmentation_lands_a_box_on_its_augmented_cells(sample, seed):
    """The student's ray through the box centre's augmented pixel, moved by R, meets the box's cells in the
    augmented targets, which match the box rasterized after moving it by R; the teacher moves with it."""
    from ovrecon.distill.augment import (augmented_cameras, bev_matrix, image_affine, transform_targets,
                                         transform_teacher)
    from ovrecon.distill.lifting import pixel_rays
    from ovrecon.distill.targets import TeacherTargets
    from ovrecon.geometry import BEVGrid, Box3D

    grid = BEVGrid(50.0, 0.5)
    rng = np.random.default_rng(seed)
    cam = sample.cameras["CAM_FRONT"].camera.scaled(W, H)
    centre = cam.T_ego_cam.apply(np.array([[0.5, 0.3, 18.0]]))[0]
    box = Box3D.from_yaw(centre, [1.9, 4.5, 1.6], 0.4, "ego")
    cells = box_cells(box, grid)
    targets, supervised = transform_targets(torch.as_tensor(cells[None].astype(np.float32)),
                                            torch.ones(1, *grid.shape, dtype=torch.bool), grid, R := bev_matrix(rng))
    moved = R @ centre
    yaw = np.arctan2(*(R[:2, :2] @ np.array([np.cos(0.4), np.sin(0.4)]))[::-1])
    expected = box_cells(Box3D.from_yaw(moved, box.wlh, float(yaw), "ego"), grid)
    got = targets[0].numpy() > 0
    # nearest-cell resampling of a rotated raster: equal up to the cells along the outline
    assert (got & expected).sum() / (got | expected).sum() >= 0.6 and got.sum() >= 0.8 * expected.sum()
    assert not (got & ~dilate(expected)).any() and not (expected & ~dilate(got)).any()
    # through the augmented camera: the pixel where the centre projects, lifted at its depth, moved by R
    A = image_affine(rng, W, H)
    aug = augmented_cameras([cam], [A])[0]
    pc = np.linalg.inv(aug.T_ego_cam.matrix) @ np.append(centre, 1.0)
    u, v = (aug.K @ (pc[:3] / pc[2]))[:2]
    rays = pixel_rays([aug], H, W)  # one feature pixel per image pixel
    k = int(v) * W + int(u)
    d = torch.as_tensor(R, dtype=torch.float32)
    hit = (rays.origins[0] @ d.T + pc[2] * (rays.directions[0, k] @ d.T)).numpy()
    r, c = grid.xy_to_cell(hit[0], hit[1])
    assert got[int(np.floor(r + 0.5)), int(np.floor(c + 0.5))] or np.linalg.norm(hit[:2] - moved[:2]) < 0.3
    assert np.linalg.norm(hit[:2] - moved[:2]) < 0.3  # within a pixel's footprint at 18 m
    # the teacher: a Gaussian at the centre in its cell appears at R c, rotated, in the augmented cell
    S = grid.size
    means = torch.zeros(1, S, S, 3)
    covs = torch.eye(3).expand(1, S, S, 3, 3).clone()
    index = torch.full((1, S, S), -1, dtype=torch.long)
    rc = [int(np.floor(x + 0.5)) for x in grid.xy_to_cell(centre[0], centre[1])]
    means[0, rc[0], rc[1]] = torch.as_tensor(centre, dtype=torch.float32)
    covs[0, rc[0], rc[1]] = torch.diag(torch.tensor([4.0, 1.0, 0.25]))
    index[0, rc[0], rc[1]] = 7
    teacher = transform_teacher(TeacherTargets(means, covs, torch.ones(1, S, S), torch.ones(1, S, S), index), grid, R)
    found = torch.nonzero(teacher.index[0] == 7)
    assert len(found) >= 1
    i, j = found[0].tolist()
    np.testing.assert_allclose(teacher.means[0, i, j].numpy(), moved, atol=1e-5)
    Rt = torch.as_tensor(R, dtype=torch.float32)
    np.testing.assert_allclose(teacher.covariances[0, i, j].numpy(),
                               (Rt @ torch.diag(torch.tensor([4.0, 1.0, 0.25])) @ Rt.T).numpy(), atol=1e-5)
    x, y = grid.cell_to_xy(i, j)
    assert np.hypot(x - moved[0], y - moved[1]) <= grid.resolution


def test_ray_geometry_gives_the_depth_where_each_ray_meets_the_ground(sample):
    from ovrecon.distill.lifting import pixel_rays
    from ovrecon.distill.student import StudentConfig, ray_geometry

    cams = [sample.cameras[c].camera.scaled(W, H) for c in sample.cameras]
    rays = pixel_rays(cams, FH, FW)
    geom = ray_geometry(rays, FH, FW, 61.0).reshape(len(cams), 5, -1)
    d, o = rays.directions.numpy(), rays.origins.numpy()
    hit = geom[:, 4].numpy() > 0
    assert hit.any() and (~hit).any()  # the lower rows see the road, the upper ones the sky
    t = geom[:, 3].numpy() * 61.0
    ground = o[:, None, :] + t[..., None] * d  # the point at camera depth t along each ray
    np.testing.assert_allclose(ground[hit][:, 2], 0.0, atol=1e-4)
    assert (d[hit][:, 2] < 0).all()
    np.testing.assert_allclose(geom[:, 3].numpy()[~hit], 1.0)  # sky, or ground beyond depth_max
    np.testing.assert_allclose(np.linalg.norm(geom[:, :3].numpy(), axis=1), 1.0, atol=1e-5)
    # a checkpoint's config from before the field builds the plain heads it was trained with
    old = {k: v for k, v in StudentConfig().to_dict().items() if k != "geometry_inputs"}
    assert StudentConfig.from_dict(old).geometry_inputs is False and StudentConfig().geometry_inputs is True
