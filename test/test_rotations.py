import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cable_calibration.model.rotations import exp_so3, from_euler_zyx, log_so3, rot_z
from cable_calibration.model.sensors.registration import rotation_of


def test_exp_log_round_trip(rng):
    w = rng.normal(size=(200, 3))
    w *= (rng.uniform(0, np.pi - 1e-3, 200) / np.linalg.norm(w, axis=1))[:, None]
    rot = exp_so3(w)
    assert rot.shape == (200, 3, 3)
    assert np.allclose(rot @ rot.transpose(0, 2, 1), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(rot), 1.0)
    assert np.allclose(log_so3(rot), w, atol=1e-9)


def test_exp_is_rodrigues(rng):
    # exp([w]_x) = I + sin(t)/t [w]_x + (1 - cos t)/t^2 [w]_x^2, t = |w|
    w = rng.normal(size=3)
    t = np.linalg.norm(w)
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    assert np.allclose(exp_so3(w), np.eye(3) + np.sin(t) / t * k + (1 - np.cos(t)) / t**2 * k @ k, atol=1e-14)
    assert exp_so3(rng.normal(size=(4, 5, 3))).shape == (4, 5, 3, 3)
    assert exp_so3(np.zeros((0, 3))).shape == (0, 3, 3)


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-7, 1e-5, 0.3, 2.0, np.pi - 1e-4, np.pi - 1e-7, np.pi])
def test_log_matches_scipy_small_and_near_half_turn(rng, angle):
    axis = rng.normal(size=(20, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    rot = Rotation.from_rotvec(axis * angle).as_matrix()
    got = log_so3(rot)
    want = Rotation.from_matrix(rot).as_rotvec()
    assert np.allclose(np.linalg.norm(got, axis=1), angle, rtol=1e-6, atol=1e-9)
    if angle < np.pi - 1e-3:
        assert np.allclose(got, want, rtol=1e-6, atol=1e-13)
    else:  # at a half turn w and -w are the same rotation
        assert np.allclose(exp_so3(got), rot, atol=1e-6)


def test_euler_order_and_rot_z():
    yaw, pitch, roll = 0.3, -0.2, 0.1
    c, s = np.cos, np.sin
    rz = np.array([[c(yaw), -s(yaw), 0], [s(yaw), c(yaw), 0], [0, 0, 1]])
    ry = np.array([[c(pitch), 0, s(pitch)], [0, 1, 0], [-s(pitch), 0, c(pitch)]])
    rx = np.array([[1, 0, 0], [0, c(roll), -s(roll)], [0, s(roll), c(roll)]])
    assert np.allclose(from_euler_zyx(yaw, pitch, roll), rz @ ry @ rx, atol=1e-15)
    assert np.allclose(rot_z(yaw), rz, atol=1e-15)
    batch = from_euler_zyx(np.array([yaw, 0.0]), pitch, np.array([[roll], [0.0]]))  # broadcast to (2, 2)
    assert batch.shape == (2, 2, 3, 3) and np.allclose(batch[0, 0], rz @ ry @ rx)


def test_registration_rotation_of_one_vector_is_shared_and_the_same():
    # One vector (a frame's, a body's) is computed once per value and shared read-only; its
    # matrix is the one of the same vector in a batch, to the last bit.
    rng = np.random.default_rng(3)
    vectors = rng.normal(size=(5, 3))
    batch = rotation_of(vectors)
    for k, v in enumerate(vectors):
        one = rotation_of(v)
        assert one.shape == (3, 3) and np.array_equal(one, batch[k])
        assert rotation_of(v.copy()) is one and not one.flags.writeable
        assert rotation_of(v[None]).shape == (1, 3, 3)


def test_exp_of_one_vector_gives_scipys_bits():
    # The one-vector path (Python floats) repeats scipy's arithmetic: the same bits, on both
    # sides of the series' 1 mrad switch, and for a (3,) and a (1, 3) vector alike.
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(7)
    for scale in (0.0, 1e-9, 1e-4, 9e-4, 1.1e-3, 1e-2, 0.5, 3.0):
        for w in rng.normal(size=(300, 3)) * scale:
            expected = Rotation.from_rotvec(w[None]).as_matrix()
            assert np.array_equal(exp_so3(w[None]), expected)
            assert np.array_equal(exp_so3(w), expected[0])
    assert np.all(np.isnan(exp_so3(np.array([np.inf, 0.0, 0.0]))))  # not finite: scipy's answer
