import numpy as np

from cable_calibration.model.rotations import exp_so3, from_euler_zyx, log_so3, matrix_to_quaternion, quaternion_to_matrix, skew


def test_exp_log_round_trip(rng):
    w = rng.normal(size=(200, 3))
    w *= (rng.uniform(0, np.pi - 1e-3, 200) / np.linalg.norm(w, axis=1))[:, None]
    rot = exp_so3(w)
    assert np.allclose(rot @ rot.transpose(0, 2, 1), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(rot), 1.0)
    assert np.allclose(log_so3(rot), w, atol=1e-9)


def test_small_and_half_turn_angles():
    assert np.allclose(exp_so3(np.zeros(3)), np.eye(3))
    assert np.allclose(log_so3(exp_so3(np.array([1e-10, 0, 0]))), [1e-10, 0, 0])
    w = np.array([0.0, np.pi, 0.0])
    assert np.allclose(np.abs(log_so3(exp_so3(w))), np.abs(w), atol=1e-6)


def test_skew_is_cross_product(rng):
    a, b = rng.normal(size=(2, 3))
    assert np.allclose(skew(a) @ b, np.cross(a, b))


def test_quaternion_round_trip(rng):
    rot = from_euler_zyx(*rng.uniform(-1, 1, (3, 50)))
    q = matrix_to_quaternion(rot)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    assert np.allclose(quaternion_to_matrix(q), rot, atol=1e-12)
