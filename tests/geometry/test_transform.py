import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ovrecon.errors import FrameMismatchError, InvalidValueError
from ovrecon.geometry import RigidTransform, matrix_to_quat, quat_to_matrix, yaw_to_quat


def random_transform(rng, to_frame="a", from_frame="b"):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return RigidTransform.from_quat(q, rng.normal(size=3) * 10, to_frame, from_frame)


def test_quaternion_is_scalar_first_like_pyquaternion():
    pyquaternion = pytest.importorskip("pyquaternion")
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        np.testing.assert_allclose(quat_to_matrix(q), pyquaternion.Quaternion(q).rotation_matrix, atol=1e-12)


def test_yaw_rotates_x_towards_y_counter_clockwise():
    R = quat_to_matrix(yaw_to_quat(np.pi / 2))
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1))
def test_matrix_quat_round_trip(q):
    q = np.asarray(q) / np.linalg.norm(q)
    back = matrix_to_quat(quat_to_matrix(q))
    assert back[0] >= 0
    assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-9  # q and -q are one rotation


def test_compose_and_inverse_track_frames():
    rng = np.random.default_rng(1)
    T_a_b = random_transform(rng, "a", "b")
    T_b_c = random_transform(rng, "b", "c")
    T_a_c = T_a_b @ T_b_c
    assert (T_a_c.to_frame, T_a_c.from_frame) == ("a", "c")
    p_c = rng.normal(size=(5, 3))
    np.testing.assert_allclose(T_a_c.apply(p_c), T_a_b.apply(T_b_c.apply(p_c)), atol=1e-9)
    identity = T_a_b.inverse() @ T_a_b
    assert (identity.to_frame, identity.from_frame) == ("b", "b")
    np.testing.assert_allclose(identity.matrix, np.eye(4), atol=1e-12)


def test_compose_across_frames_raises():
    rng = np.random.default_rng(2)
    with pytest.raises(FrameMismatchError, match="'b' != 'c'"):
        random_transform(rng, "a", "b") @ random_transform(rng, "c", "d")


def test_non_orthonormal_rotation_is_refused():
    M = np.eye(4)
    M[0, 0] = 1.2
    with pytest.raises(InvalidValueError, match="not an orthonormal rotation"):
        RigidTransform(M, "a", "b")
    M = np.diag([1.0, 1.0, -1.0, 1.0])  # a reflection
    with pytest.raises(InvalidValueError, match="not an orthonormal rotation"):
        RigidTransform(M, "a", "b")


def test_bad_quaternion_and_nan():
    with pytest.raises(InvalidValueError, match="quaternion norm"):
        quat_to_matrix(np.array([2.0, 0, 0, 0]))
    with pytest.raises(InvalidValueError, match="non-finite"):
        RigidTransform.from_quat(np.array([1.0, 0, 0, 0]), np.array([np.nan, 0, 0]), "a", "b")
