import numpy as np

from semanticflow_core.geometry import (
    inv_se3,
    make_se3,
    quat_to_mat,
    rot_z,
    rot_zyx,
    rotation_angle_deg,
    transform_points,
)


def test_quaternion_of_90_degrees_about_z():
    s = np.sqrt(0.5)
    R = quat_to_mat(np.array([s, 0.0, 0.0, s]))
    np.testing.assert_allclose(R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(R, rot_z(np.pi / 2), atol=1e-12)


def test_quaternions_are_normalised_and_batched():
    q = np.array([[2.0, 0, 0, 0], [0.0, 3.0, 0, 0]])
    R = quat_to_mat(q)
    np.testing.assert_allclose(R[0], np.eye(3))
    np.testing.assert_allclose(R[1], np.diag([1.0, -1.0, -1.0]), atol=1e-12)


def test_inverse_and_transform():
    T = make_se3(rot_zyx(0.3, -0.1, 0.05), np.array([5.0, -2.0, 1.0]))
    np.testing.assert_allclose(inv_se3(T) @ T, np.eye(4), atol=1e-12)
    p = np.array([[1.0, 0.0, 0.0]], np.float32)
    q = transform_points(make_se3(rot_z(np.pi / 2), np.array([1.0, 1.0, 0.0])), p)
    np.testing.assert_allclose(q, [[1.0, 2.0, 0.0]], atol=1e-6)
    assert q.dtype == np.float32


def test_rotation_angle():
    assert abs(rotation_angle_deg(rot_z(np.radians(30))) - 30.0) < 1e-9


def test_rotation_angle_is_exact_for_rotations_and_blind_to_a_near_orthonormal_error():
    from semanticflow_core.geometry import rot_zyx

    for deg in (0.0, 0.01, 1.0, 30.0, 90.0, 179.0):
        R = rot_zyx(np.radians(deg), 0.0, 0.0)
        assert abs(rotation_angle_deg(R) - deg) < 1e-9
    R = rot_zyx(0.3, -0.2, 0.1)  # a general rotation: the angle of its axis-angle form
    c = (np.trace(R) - 1) / 2
    assert abs(rotation_angle_deg(R) - np.degrees(np.arccos(c))) < 1e-9
    # a motion scored against itself when the poses are orthonormal only to 1e-6 (KITTI):
    # a symmetric error of 1e-6 is no rotation; arccos of the trace alone read 0.06-0.09°
    E = np.eye(3) + 1e-6 * np.array([[-1.0, 0.5, 0.2], [0.5, -0.8, 0.3], [0.2, 0.3, -1.2]])
    assert rotation_angle_deg(E) < 1e-6
    assert np.degrees(np.arccos(np.clip((np.trace(E) - 1) / 2, -1, 1))) > 0.05
