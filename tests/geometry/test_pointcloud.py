import numpy as np
import pytest

from ovrecon.errors import FrameMismatchError, InvalidValueError
from ovrecon.geometry import PointCloud, RigidTransform, yaw_to_quat


def test_transform_select_concatenate():
    pc = PointCloud(np.array([[1.0, 0, 0], [2.0, 0, 0]]), "lidar", intensity=np.array([1.0, 2.0]))
    T = RigidTransform.from_quat(yaw_to_quat(np.pi / 2), np.zeros(3), "ego", "lidar")
    ego = pc.transform(T)
    assert ego.frame == "ego"
    np.testing.assert_allclose(ego.xyz, [[0, 1, 0], [0, 2, 0]], atol=1e-12)
    both = PointCloud.concatenate([ego, ego.select(np.array([True, False]))])
    assert len(both) == 3 and both.intensity.tolist() == [1.0, 2.0, 1.0]
    with pytest.raises(FrameMismatchError):
        pc.transform(T).transform(T)
    with pytest.raises(FrameMismatchError, match="different frames"):
        PointCloud.concatenate([pc, ego])


def test_nan_points_refused():
    with pytest.raises(InvalidValueError, match="xyz: 1 non-finite"):
        PointCloud(np.array([[np.nan, 0, 0]]), "ego")


def test_empty_cloud():
    pc = PointCloud(np.zeros((0, 3)), "ego")
    assert len(pc) == 0
    assert len(pc.transform(RigidTransform.identity("ego"))) == 0
