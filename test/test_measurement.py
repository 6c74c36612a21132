import numpy as np
import pytest

from cable_calibration.errors import InputError
from cable_calibration.model.geometry import BIAS_SLICE, GAMMA_INDEX, N_PARAMS, SCALE_SLICE, Geometry
from cable_calibration.model.measurement import Observations, angles_to_axes, predict, tilt_jacobians, tilts
from cable_calibration.model.pose_solver import apply_pose_increment

BIAS = np.array([3e-4, -2.5e-4])  # rad
SCALE = np.array([1.0004, 0.9997])


@pytest.mark.parametrize("bias, scale", [(np.zeros(2), np.ones(2)), (BIAS, SCALE)], ids=["ideal", "bias-and-scale"])
def test_tilt_jacobians_match_finite_differences(poses, bias, scale):
    rotation = poses[1][:10]
    gamma = 0.03
    readings, jac_pose, jac_gamma, jac_scale = tilt_jacobians(rotation, gamma, bias, scale)
    assert np.allclose(readings, tilts(rotation, gamma, bias, scale), atol=1e-15)
    h = 1e-7
    for k in range(3):
        d = np.zeros((10, 6))
        d[:, 3 + k] = h
        _, plus = apply_pose_increment(np.zeros((10, 3)), rotation, d)
        _, minus = apply_pose_increment(np.zeros((10, 3)), rotation, -d)
        fd = (tilts(plus, gamma, bias, scale) - tilts(minus, gamma, bias, scale)) / (2 * h)
        assert np.allclose(fd, jac_pose[:, :, 3 + k], atol=1e-7)
    assert np.all(jac_pose[:, :, :3] == 0) and np.all(jac_pose[:, :, 5] == 0)  # no position, no yaw
    fd_gamma = (tilts(rotation, gamma + h, bias, scale) - tilts(rotation, gamma - h, bias, scale)) / (2 * h)
    assert np.allclose(fd_gamma, jac_gamma, atol=1e-7)
    for k in range(2):
        e = np.eye(2)[k] * h
        fd_scale = (tilts(rotation, gamma, bias, scale + e) - tilts(rotation, gamma, bias, scale - e)) / (2 * h)
        fd_bias = (tilts(rotation, gamma, bias + e, scale) - tilts(rotation, gamma, bias - e, scale)) / (2 * h)
        assert np.allclose(fd_scale[:, k], jac_scale[:, k], atol=1e-7) and np.all(fd_scale[:, 1 - k] == 0)
        assert np.allclose(fd_bias[:, k], 1.0, atol=1e-7) and np.all(fd_bias[:, 1 - k] == 0)


def test_readings_are_scale_times_angle_plus_bias(poses):
    rotation = poses[1]
    alpha = angles_to_axes(rotation, 0.01)
    np.testing.assert_allclose(tilts(rotation, 0.01, BIAS, SCALE), SCALE * alpha + BIAS, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(tilts(rotation, 0.01), alpha)  # no bias, scale 1 by default


@pytest.mark.parametrize("errors", [False, True], ids=["ideal", "bias-and-scale"])
def test_prediction_jacobians_match_finite_differences(truth, poses, errors):
    position, rotation = poses[0][:4], poses[1][:4]
    geometry = truth.replace(gamma=0.02)
    if errors:
        geometry = geometry.replace(inclinometer_bias=BIAS, inclinometer_scale=SCALE)
    pred = predict(geometry, position, rotation)
    vec = geometry.to_vector()
    h = 1e-7
    fd = np.zeros((4, 8, N_PARAMS))
    for j in range(N_PARAMS):
        e = np.zeros(N_PARAMS)
        e[j] = h
        fd[:, :, j] = (predict(Geometry.from_vector(vec + e), position, rotation).values - predict(Geometry.from_vector(vec - e), position, rotation).values) / (2 * h)
    assert np.allclose(fd, pred.geometry, atol=1e-7)
    assert np.all(pred.geometry[:, 6:, :GAMMA_INDEX] == 0)  # tilts see gamma, biases and scales only
    assert np.all(pred.geometry[:, :6, GAMMA_INDEX:] == 0)  # cables see none of them
    assert np.array_equal(pred.geometry[:, 6:, BIAS_SLICE], np.broadcast_to(np.eye(2), (4, 2, 2)))
    np.testing.assert_allclose(pred.geometry[:, 6:, SCALE_SLICE], angles_to_axes(rotation, 0.02)[:, :, None] * np.eye(2), atol=1e-15)
    for k in range(6):
        d = np.zeros((4, 6))
        d[:, k] = h
        plus = predict(geometry, *apply_pose_increment(position, rotation, d)).values
        minus = predict(geometry, *apply_pose_increment(position, rotation, -d)).values
        assert np.allclose((plus - minus) / (2 * h), pred.pose[:, :, k], atol=1e-7)


def test_observations_validate():
    ok = dict(readings=np.ones((3, 6)), tilts=np.zeros((3, 2)), sigma_readings=1e-5, sigma_tilts=1e-5)
    obs = Observations(**ok)
    assert len(obs) == 3 and obs.sigmas.shape == (3, 8)
    bad = [
        (dict(readings=np.ones((3, 5))), "shape"),
        (dict(tilts=np.zeros((2, 2))), "shape"),
        (dict(readings=np.where(np.eye(3, 6) > 0, np.nan, 1.0)), "NaN"),
        (dict(tilts=np.full((3, 2), np.inf)), "NaN"),
        (dict(sigma_readings=0.0), "positive"),
        (dict(sigma_tilts=-1.0), "positive"),
        (dict(tilts=np.full((3, 2), 2.0)), "pi/2"),
    ]
    for change, match in bad:
        with pytest.raises(InputError, match=match):
            Observations(**{**ok, **change})
