import numpy as np

from ovrecon.pipeline.label import plausible_sizes
from ovrecon.vocab import Vocabulary


def test_size_gate_keeps_class_sizes_and_drops_walls():
    vocab = Vocabulary.load(None)
    mean, std = vocab.size_priors()
    car = mean[vocab.index("car")]
    wlh = np.array([car, car[[1, 0, 2]], [0.3, 15.0, 3.0], [8.0, 30.0, 6.0], [0.2, 0.2, 0.2]])
    assert plausible_sizes(wlh, mean, std, 3.0).tolist() == [True, True, False, False, False]


def test_size_gate_bound_holds_per_dimension():
    mean, std = np.array([[1.0, 2.0, 1.0]]), np.array([[0.1, 0.1, 0.1]])
    wlh = np.array([[1.29, 2.0, 1.0], [1.31, 2.0, 1.0], [1.0, 2.0, 0.69]])
    assert plausible_sizes(wlh, mean, std, 3.0).tolist() == [True, False, False]


def test_size_gate_empty():
    assert plausible_sizes(np.zeros((0, 3)), np.ones((2, 3)), np.ones((2, 3)), 3.0).shape == (0,)


def test_own_box_points_take_the_older_sweeps_inside_the_box():
    from types import SimpleNamespace

    import pytest

    from ovrecon.errors import ConfigError
    from ovrecon.geometry import Box3D
    from ovrecon.pipeline.config import LabelConfig
    from ovrecon.pipeline.label import own_box_points

    ped = Box3D.from_yaw([20.0, 3.0, 0.9], [0.7, 0.7, 1.8], 0.0, "ego")
    key = np.array([[20.0, 3.0, 1.0], [20.1, 3.1, 1.5], [19.9, 2.9, 0.5]])  # 3 returns in the keyframe's sweep
    older = np.array([[20.2, 3.0, 1.2], [19.8, 3.2, 0.8], [25.0, 3.0, 1.0], [20.0, 3.0, 3.0]])  # 2 inside, 2 not
    clouds = {1: key, 10: np.concatenate([key, older])}
    sample = SimpleNamespace(load_lidar=lambda n: SimpleNamespace(xyz=clouds[n]))
    inside = ped.contains(key)[None]
    (pts,) = own_box_points(sample, [ped], LabelConfig(), key, inside)
    assert len(pts) == 5 and ped.contains(pts).all()
    (pts,) = own_box_points(sample, [ped], LabelConfig(prompt_sweeps=1), key, inside)
    np.testing.assert_array_equal(pts, key)
    with pytest.raises(ConfigError, match="prompt_sweeps must be >= 1"):
        LabelConfig(prompt_sweeps=0)


def test_own_box_points_of_boxes_far_apart_skip_the_grid_but_not_the_points():
    from types import SimpleNamespace

    from ovrecon.geometry import Box3D
    from ovrecon.pipeline.config import LabelConfig
    from ovrecon.pipeline.label import own_box_points

    near = Box3D.from_yaw([20.0, 3.0, 0.9], [0.7, 0.7, 1.8], 0.0, "ego")
    far = Box3D.from_yaw([5000.0, -4000.0, 0.9], [0.7, 0.7, 1.8], 0.0, "ego")  # an imported box 6 km out
    key = np.zeros((0, 3))
    older = np.array([[20.1, 3.0, 1.0], [5000.1, -4000.0, 1.0], [30.0, 0.0, 1.0]])
    clouds = {1: key, 10: older}
    sample = SimpleNamespace(load_lidar=lambda n: SimpleNamespace(xyz=clouds[n]))
    own = own_box_points(sample, [near, far], LabelConfig(), key, np.zeros((2, 0), bool))
    np.testing.assert_array_equal(own[0], older[:1])
    np.testing.assert_array_equal(own[1], older[1:2])
    # A box with enough points of its own in the keyframe's sweep keeps them.
    dense = np.tile([[20.0, 3.0, 1.0]], (LabelConfig().prompt_min_points, 1))
    (pts,) = own_box_points(sample, [near], LabelConfig(), dense, near.contains(dense)[None])
    np.testing.assert_array_equal(pts, dense)
