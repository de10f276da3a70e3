import logging

import numpy as np
import pytest

from ovrecon.errors import ConfigError, ShapeError
from ovrecon.geometry import Box3D
from ovrecon.proposals import ClusterConfig, propose_from_points, propose_sample
from ovrecon.proposals.cluster import (
    closeness_scores, cluster_dbscan, detect_clusters, estimate_ground, fit_box_closeness, fit_plane_ransac,
    kerb_between, voxel_downsample,
)
from proposals.synthetic_lidar import CARS, box_surface_points, ground_points, make_scene, scene_points


def _yaw_error(a, b):
    d = (a - b) % (np.pi / 2)
    return min(d, np.pi / 2 - d)


def test_fit_box_closeness_recovers_an_l_shaped_view():
    rng = np.random.default_rng(1)
    box = Box3D.from_yaw([12.0, 5.0, 0.8], [1.8, 4.6, 1.6], 0.5, "ego")
    pts = box_surface_points(box, rng)
    fit = fit_box_closeness(pts[:, :2])
    assert _yaw_error(fit.yaw, 0.5) < np.radians(2)
    assert fit.length == pytest.approx(4.6, abs=0.1) and fit.width == pytest.approx(1.8, abs=0.1)
    assert np.allclose(fit.center, [12.0, 5.0], atol=0.1)
    assert -np.pi / 2 < fit.yaw <= np.pi / 2


def test_closeness_prefers_the_true_yaw_over_pca():
    # An L-shaped view where PCA's principal axis is the diagonal: closeness picks the true yaw.
    side = np.stack([np.linspace(0, 4, 80), np.zeros(80)], 1)
    front = np.stack([np.zeros(40), np.linspace(0, 1.8, 40)], 1)
    pts = np.concatenate([side, front])
    yaws = np.radians(np.arange(0, 90, 1.0))
    assert np.argmax(closeness_scores(pts - pts.mean(0), yaws)) == 0
    evecs = np.linalg.eigh(np.cov((pts - pts.mean(0)).T))[1]
    assert abs(np.degrees(np.arctan2(evecs[1, -1], evecs[0, -1]))) % 90 > 3  # PCA is off


def test_fit_box_closeness_rejects_no_points():
    with pytest.raises(ValueError, match="fit_box_closeness: no points"):
        fit_box_closeness(np.zeros((0, 2)))


def test_ransac_plane_and_sector_fallback():
    rng = np.random.default_rng(0)
    pts = ground_points(rng)
    pts[:, 2] += 0.02 * pts[:, 0] - 0.3  # tilted ground 0.3 m below the origin
    plane, count = fit_plane_ransac(pts, 0.1, 100, rng)
    assert count > 0.95 * min(len(pts), 4000)
    assert plane[2] > 0.99 and plane[0] == pytest.approx(-0.02 * plane[2], abs=2e-3)
    ground = estimate_ground(pts, ClusterConfig())
    assert ground.global_found and not ground.fallback.any()
    assert np.abs(ground.height(pts)).max() < 0.1
    # Too few points in every sector: all sectors fall back to the global plane.
    sparse = estimate_ground(pts[:1000], ClusterConfig())
    assert sparse.fallback.all()
    np.testing.assert_allclose(sparse.sector_planes, np.tile(sparse.global_plane, (8, 1)))


def test_no_ground_assumes_flat_and_logs(caplog):
    with caplog.at_level(logging.WARNING):
        ground = estimate_ground(np.array([[0.0, 0, 5], [1, 0, 5]]), ClusterConfig())
    assert not ground.global_found and "assuming the ego frame's z = 0" in caplog.text
    np.testing.assert_array_equal(ground.global_plane, [0, 0, 1, 0])


def test_voxel_downsample_maps_points_to_centroids():
    pts = np.array([[0.01, 0.01, 0.01], [0.02, 0.02, 0.02], [1.0, 1.0, 1.0]])
    centroids, inverse = voxel_downsample(pts, 0.5)
    assert len(centroids) == 2 and inverse[0] == inverse[1] != inverse[2]
    np.testing.assert_allclose(centroids[inverse[0]], [0.015] * 3)


@pytest.mark.parametrize("backend", ["open3d", "sklearn"])
def test_dbscan_backends_agree(backend):
    rng = np.random.default_rng(0)
    pts = np.concatenate([rng.normal(0, 0.1, (50, 3)), rng.normal(5, 0.1, (50, 3)), [[20.0, 20, 20]]])
    labels = cluster_dbscan(pts, 0.5, 3, backend)
    assert labels[-1] == -1 and len(set(labels[:50])) == 1 and len(set(labels[50:100])) == 1
    assert labels[0] != labels[50]


def test_propose_from_points_finds_the_boxes():
    proposals = propose_from_points(scene_points(CARS), ClusterConfig())
    assert len(proposals) == len(CARS)
    for car in CARS:
        p = min(proposals, key=lambda p: np.linalg.norm(p.box.center[:2] - car.center[:2]))
        assert np.linalg.norm(p.box.center[:2] - car.center[:2]) < 0.3
        assert _yaw_error(p.box.yaw, car.yaw) < np.radians(3)
        assert p.box.wlh[1] == pytest.approx(car.wlh[1], abs=0.25)
        # Bottom extended to the ground (z = 0).
        assert p.box.center[2] - p.box.wlh[2] / 2 == pytest.approx(0.0, abs=0.05)
        assert p.source == "cluster" and p.num_points >= 10 and 0 < p.score <= 1
    assert [p.score for p in proposals] == sorted((p.score for p in proposals), reverse=True)


def test_filters_drop_walls_and_ego_points():
    rng = np.random.default_rng(0)
    wall = Box3D.from_yaw([0.0, 20.0, 1.5], [0.3, 30.0, 3.0], 0.0, "ego")  # 30 m long: over max_length
    ego = Box3D.from_yaw([1.5, 0.0, 0.8], [1.8, 4.0, 1.6], 0.0, "ego")  # the ego car's own returns
    pts = np.concatenate([ground_points(rng), box_surface_points(wall, rng), box_surface_points(ego, rng, visible_from=np.array([1.5, 0.0]) + 9)])
    assert propose_from_points(pts, ClusterConfig()) == []


def test_empty_cloud_is_a_logged_skip(caplog):
    with caplog.at_level(logging.WARNING):
        assert propose_from_points(np.zeros((0, 3))) == []
    assert "empty point cloud" in caplog.text


def test_nan_points_are_an_error():
    with pytest.raises(ValueError, match="points_ego: 1 non-finite value"):
        propose_from_points(np.array([[0.0, 0, np.nan]]))
    with pytest.raises(ShapeError, match=r"points_ego: expected shape \(N, 3\), got \(4,\)"):
        propose_from_points(np.zeros(4))


def test_propose_sample_reads_lidar_and_passes_imports(tmp_path):
    scene = make_scene(tmp_path, CARS, n_samples=1)
    proposals = propose_sample(scene.samples[0], ClusterConfig())
    assert len(proposals) == 3
    imported = propose_sample(scene.samples[0], imported=[proposals[2], proposals[0]])
    assert [p.score for p in imported] == sorted((p.score for p in imported), reverse=True)


def test_config_round_trip_and_errors():
    config = ClusterConfig(nsweeps=10, dbscan_eps=0.6)
    assert ClusterConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ConfigError, match="ClusterConfig: unknown key\\(s\\) eps"):
        ClusterConfig.from_dict({"eps": 1})
    with pytest.raises(ConfigError, match="ClusterConfig.nsweeps: must be an integer >= 1, got 0"):
        ClusterConfig(nsweeps=0)
    with pytest.raises(ConfigError, match="ClusterConfig.backend: must be 'auto', 'open3d' or 'sklearn'"):
        ClusterConfig(backend="cuml")
    with pytest.raises(ConfigError, match="ClusterConfig: kerb_step must be >= 0 and kerb_run > 0, got 0.1 and 0.0"):
        ClusterConfig(kerb_run=0.0)
    with pytest.raises(ConfigError, match="ClusterConfig.occlusion_beam_step: must be >= 0, got -1.0"):
        ClusterConfig(occlusion_beam_step=-1.0)


def _scan_ground(rng, n=40000, radius=50.0):
    """Ground points as dense in range as a scan's (uniform in r), at z = 0 +- 2 cm."""
    r, azimuth = rng.uniform(2.0, radius, n), rng.uniform(-np.pi, np.pi, n)
    return np.stack([r * np.cos(azimuth), r * np.sin(azimuth), rng.normal(0, 0.02, n)], 1), r, azimuth


def test_a_box_on_a_bank_behind_a_kerb_fails_the_bottom_test(monkeypatch):
    # The road is flat; in one sector a 0.15 m kerb 7 m out leads onto a bank that climbs at 6 %,
    # and the sector's plane follows the bank (as on the real keyframe; UNION's own sector fit
    # falls back here, so the ground model is given). A car-sized thing standing on it 25 m out
    # stands on its ground, 1.2 m above the road: no road user. The same car on the road passes.
    import ovrecon.proposals.cluster as cluster

    rng = np.random.default_rng(3)
    ground, _, azimuth = _scan_ground(rng)
    direction = np.array([np.cos(-np.pi * 7 / 8), np.sin(-np.pi * 7 / 8)])
    across_kerb = ground[:, :2] @ direction - 7.0
    bank = (azimuth < -np.pi * 3 / 4) & (across_kerb > 0)  # in sector 0 of 8
    ground[bank, 2] += 0.15 + 0.06 * across_kerb[bank]
    bank_plane = np.array([-0.06 * direction[0], -0.06 * direction[1], 1.0, 0.06 * 7.0 - 0.15])
    bank_plane /= np.linalg.norm(bank_plane[:3])
    fitted = cluster.estimate_ground

    def following_the_bank(points, config):
        model = fitted(points, config)
        planes = model.sector_planes.copy()
        planes[0] = bank_plane
        return cluster.GroundModel(model.global_plane, planes, model.fallback, model.global_found)

    monkeypatch.setattr(cluster, "estimate_ground", following_the_bank)
    on_bank = Box3D.from_yaw([*(25.0 * direction), 0.15 + 0.06 * 18.0 + 0.8], [1.9, 4.5, 1.6], 0.4, "ego")
    on_road = Box3D.from_yaw([0.0, 25.0, 0.8], [1.9, 4.5, 1.6], 0.4, "ego")
    pts = np.concatenate([ground, box_surface_points(on_bank, rng), box_surface_points(on_road, rng)])
    config = ClusterConfig()
    detections = detect_clusters(pts, config)
    bank_det, road_det = (min(detections, key=lambda d: np.linalg.norm(d.fit.center - b.center[:2]))
                          for b in (on_bank, on_road))
    true_rise = 0.15 + 0.06 * (bank_det.fit.center @ direction - 7.0)  # at the visible footprint's centre
    assert true_rise > 0.9 and bank_det.ground_rise == pytest.approx(true_rise, abs=0.05)
    assert bank_det.height.min() < config.max_bottom  # it stands on its own ground...
    assert bank_det.lowest > config.max_bottom + config.bottom_slope * 5.0  # ...far above the road's
    assert abs(road_det.ground_rise) < 0.05 and road_det.lowest < config.max_bottom
    proposals = propose_from_points(pts, config)
    assert len(proposals) == 1
    np.testing.assert_allclose(proposals[0].box.center[:2], on_road.center[:2], atol=0.5)


def test_traffic_up_a_hill_keeps_its_bottom_test():
    # The road climbs at 5 % from 10 m ahead, and the sector planes follow it: a car 30 m up
    # the hill stands 1 m above the ego's plane, with no kerb on the way, and is kept.
    rng = np.random.default_rng(1)
    ground, _, _ = _scan_ground(rng, n=60000, radius=55.0)
    ground[:, 2] += 0.05 * np.maximum(ground[:, 0] - 10.0, 0.0)
    car = Box3D.from_yaw([30.0, 3.0, 1.0 + 0.8], [1.9, 4.5, 1.6], 0.0, "ego")
    pts = np.concatenate([ground, box_surface_points(car, rng)])
    config = ClusterConfig()
    det = min(detect_clusters(pts, config), key=lambda d: np.linalg.norm(d.fit.center - car.center[:2]))
    assert det.ground_rise == 0.0 and det.lowest < config.max_bottom
    assert any(np.linalg.norm(p.box.center[:2] - car.center[:2]) < 1.0 for p in propose_from_points(pts, config))
    # Counting every rise would drop it.
    assert not any(np.linalg.norm(p.box.center[:2] - car.center[:2]) < 1.0
                   for p in propose_from_points(pts, ClusterConfig(kerb_step=0.0)))


def test_kerb_between_finds_a_step_and_not_a_grade():
    rng = np.random.default_rng(0)
    along = rng.uniform(1.0, 30.0, 3000)
    flat = np.stack([along, rng.uniform(-0.8, 0.8, len(along)), rng.normal(0, 0.02, len(along))], 1)
    kerb, grade = flat.copy(), flat.copy()
    kerb[along > 6.0, 2] += 0.15
    grade[:, 2] += 0.08 * along  # an 8 % climb
    origin, target = np.zeros(2), np.array([30.0, 0.0])
    assert kerb_between(kerb, origin, target, 28.0, 0.10, 0.6)
    assert not kerb_between(grade, origin, target, 28.0, 0.10, 0.6)
    assert not kerb_between(flat, origin, target, 28.0, 0.10, 0.6)
    assert not kerb_between(kerb, origin, target, 6.0, 0.10, 0.6)  # the step lies past the object's near face
    assert not kerb_between(kerb, origin, np.array([0.0, 30.0]), 28.0, 0.10, 0.6)  # another direction: no ground
    assert not kerb_between(None, origin, target, 28.0, 0.10, 0.6)


def _column(rng, x, y, top, n=20, radius=0.18):
    """Returns of one upright object (a person, a pole) standing at (x, y): heights up to `top`."""
    h = rng.uniform(0.2, top, n)
    h[0] = top
    a = rng.uniform(0, 2 * np.pi, n)
    return np.c_[x + radius * np.cos(a), y + radius * np.sin(a) * 0.5, h]


@pytest.mark.parametrize("case, parts", [
    ("two people 0.6 m apart", 2),
    ("one person", 1),
    ("a van's rear face", 1),
    ("a cyclist (rider and front wheel)", 1),
    ("a barrier", 1),
])
def test_split_person_pairs_tells_two_people_by_their_shape(case, parts):
    from ovrecon.proposals.cluster import split_person_pairs

    rng = np.random.default_rng(7)
    if case == "two people 0.6 m apart":
        pts = np.r_[_column(rng, 10.0, 0.0, 1.75), _column(rng, 10.0, 0.6, 1.65)]
    elif case == "one person":
        pts = _column(rng, 10.0, 0.0, 1.8, n=30)
    elif case == "a van's rear face":  # returns over 1.9 m at one height, thinned in the middle by the ring spacing
        y = np.r_[rng.uniform(-0.95, -0.2, 14), [-0.05, 0.05], rng.uniform(0.2, 0.95, 14)]
        pts = np.c_[np.full(len(y), 10.0), y, rng.uniform(1.5, 1.9, len(y))]
        pts[[14, 15], 2] = 1.8  # the roof edge's returns run on across the thin stretch
    elif case == "a cyclist (rider and front wheel)":
        wheel = _column(rng, 10.0, 0.9, 0.7, n=12)
        pts = np.r_[_column(rng, 10.0, 0.0, 1.7), wheel]
    else:
        y = rng.uniform(-1.2, 1.2, 40)
        pts = np.c_[np.full(40, 10.0) + rng.normal(0, 0.05, 40), y, rng.uniform(0.1, 1.0, 40)]
    members = np.arange(len(pts))
    pieces = split_person_pairs(members, pts[:, :2], pts[:, 2], ClusterConfig())
    assert len(pieces) == parts, case
    assert sorted(np.concatenate(pieces).tolist()) == members.tolist()
    if parts == 2:
        assert {len(p) for p in pieces} == {20}


def test_split_person_pairs_is_disabled_by_a_zero_length():
    from ovrecon.proposals.cluster import split_person_pairs

    rng = np.random.default_rng(7)
    pts = np.r_[_column(rng, 10.0, 0.0, 1.75), _column(rng, 10.0, 0.6, 1.65)]
    config = ClusterConfig().replace(person_pair_length=(0.0, 2.6))
    assert len(split_person_pairs(np.arange(40), pts[:, :2], pts[:, 2], config)) == 1


@pytest.mark.parametrize("row_max_top, found", [(2.6, 6), (0.0, 2)])
def test_a_row_of_cars_parked_nose_in_is_split_along_its_rectangle(row_max_top, found):
    """Six cars nose-in 0.5 m apart at 14 m: their merged clusters are squarish, their principal axes diagonal."""
    from ovrecon.evaluate import bev_box_iou

    boxes = [Box3D.from_yaw([14.0, -6 + k * 2.4, 0.85], [1.9, 4.6, 1.7], 0.0, "ego") for k in range(6)]
    proposals = propose_from_points(scene_points(boxes, seed=1), ClusterConfig(nsweeps=1, row_max_top=row_max_top))
    assert sum(any(bev_box_iou(p.box, b) >= 0.3 for p in proposals) for b in boxes) == found


def _wall(rng, y=-10.0, x0=4.0, x1=14.0, top=3.0, step=0.1):
    """Returns of a wall's face along x at `y`: columns every `step` m, heights up to `top`."""
    x = np.arange(x0, x1, step)
    h = rng.uniform(0.1, top, (len(x), 8))
    h[:, 0] = top
    return np.c_[np.repeat(x, 8), np.full(h.size, y) + rng.normal(0, 0.02, h.size), h.ravel()]


@pytest.mark.parametrize("case, found", [
    ("a person 0.7 m in front of a wall", 1),
    ("two people 0.8 m apart in front of a wall", 2),
    ("a person 0.2 m from a wall", 0),
    ("a car 0.7 m in front of a wall", 0),
    ("a person in front of a low fence", 0),
    ("a bus's side and its front", 0),
])
def test_people_at_walls_are_told_from_the_wall_and_what_belongs_to_it(case, found):
    from ovrecon.proposals.cluster import people_at_walls

    rng = np.random.default_rng(3)
    wall = _wall(rng)
    if case == "a person 0.7 m in front of a wall":
        pts = np.r_[wall, _column(rng, 9.0, -9.3, 1.75, n=25)]
    elif case == "two people 0.8 m apart in front of a wall":
        pts = np.r_[wall, _column(rng, 9.0, -9.3, 1.75, n=25), _column(rng, 9.8, -9.2, 1.65, n=25)]
    elif case == "a person 0.2 m from a wall":
        pts = np.r_[wall, _column(rng, 9.0, -9.6, 1.75, n=25)]
    elif case == "a car 0.7 m in front of a wall":  # the car's side face, 4.5 m along the wall
        x = rng.uniform(7.0, 11.5, 150)
        pts = np.r_[wall, np.c_[x, np.full(150, -7.4), rng.uniform(0.3, 1.5, 150)],
                    np.c_[np.full(40, 7.0), rng.uniform(-9.3, -7.4, 40), rng.uniform(0.3, 1.5, 40)]]
    elif case == "a person in front of a low fence":
        pts = np.r_[_wall(rng, top=1.2), _column(rng, 9.0, -9.3, 1.75, n=25)]
    else:  # a bus seen at its front corner: the front face runs on from the side
        front = np.c_[np.full(120, 4.0), rng.uniform(-10.0, -7.5, 120), rng.uniform(0.3, 3.0, 120)]
        pts = np.r_[wall, front]
    members = np.arange(100, 100 + len(pts))
    people = people_at_walls(members, pts[:, :2], pts[:, 2], ClusterConfig(), np.random.default_rng(0))
    assert len(people) == found, case
    if found:
        person = np.concatenate(people) - 100
        assert (person >= len(wall)).all() and len(person) == len(pts) - len(wall)  # every person return, no wall
    off = ClusterConfig().replace(wall_min_length=0.0)
    assert people_at_walls(members, pts[:, :2], pts[:, 2], off, np.random.default_rng(0)) == []


def test_a_person_beside_a_wall_is_proposed_and_the_wall_keeps_its_returns():
    """A pedestrian 0.45 m in front of a 3 m facade at 12 m, where the facade turns towards the street.

    DBSCAN joins them, and the turn fills the gap between them along both principal axes, so
    `split_at_gaps` leaves them joined; `people_at_walls` proposes the person.
    """
    from ovrecon.evaluate import bev_box_iou

    person = Box3D.from_yaw([12.0, -1.0, 0.85], [0.6, 0.6, 1.75], 0.0, "ego")
    wall = Box3D.from_yaw([12.9, 0.0, 1.5], [8.0, 0.3, 3.0], 0.0, "ego")
    turn = Box3D.from_yaw([11.8, -4.15, 1.5], [0.3, 2.5, 3.0], 0.0, "ego")
    points = scene_points([person, wall, turn], seed=4)
    found = propose_from_points(points, ClusterConfig(nsweeps=1))
    assert any(bev_box_iou(p.box, person) > 0.2 for p in found)
    without = propose_from_points(points, ClusterConfig(nsweeps=1, wall_min_length=0.0))
    assert not any(bev_box_iou(p.box, person) > 0.2 for p in without)
