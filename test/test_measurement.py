import numpy as np
import pytest
from helpers import central_differences, observations, pose_differences

from cable_calibration.errors import InputError
from cable_calibration.model.geometry import BIAS_SLICE, GAMMA_INDEX, N_PARAMS, SCALE_SLICE, Geometry
from cable_calibration.model.measurement import predict
from cable_calibration.model.sensors.inclinometers import with_errors
from cable_calibration.model.sensors.tilt_model import angles_to_axes, tilt_jacobians, tilts

BIAS = np.array([3e-4, -2.5e-4])  # rad
SCALE = np.array([1.0004, 0.9997])


@pytest.mark.parametrize("bias, scale", [(np.zeros(2), np.ones(2)), (BIAS, SCALE)], ids=["ideal", "bias-and-scale"])
def test_tilt_jacobians_match_finite_differences(poses, bias, scale):
    rotation = poses[1][:10]
    gamma = 0.03
    readings, jac_pose, jac_gamma, jac_scale = tilt_jacobians(rotation, gamma, bias, scale)
    assert np.allclose(readings, tilts(rotation, gamma, bias, scale), atol=1e-15)
    h = 1e-7
    fd = pose_differences(lambda _, r: tilts(r, gamma, bias, scale), np.zeros((10, 3)), rotation, h)
    for k in range(3):
        assert np.allclose(fd[:, :, 3 + k], jac_pose[:, :, 3 + k], atol=1e-7)
    assert np.all(jac_pose[:, :, :3] == 0) and np.all(jac_pose[:, :, 5] == 0)  # no position, no yaw
    fd_gamma = central_differences(lambda g: tilts(rotation, g, bias, scale), gamma, h)
    assert np.allclose(fd_gamma, jac_gamma, atol=1e-7)
    fd_scale = central_differences(lambda s: tilts(rotation, gamma, bias, s), scale, h)
    fd_bias = central_differences(lambda b: tilts(rotation, gamma, b, scale), bias, h)
    for k in range(2):
        assert np.allclose(fd_scale[:, k, k], jac_scale[:, k], atol=1e-7) and np.all(fd_scale[:, 1 - k, k] == 0)
        assert np.allclose(fd_bias[:, k, k], 1.0, atol=1e-7) and np.all(fd_bias[:, 1 - k, k] == 0)


def test_readings_are_scale_times_angle_plus_bias(poses):
    rotation = poses[1]
    alpha = angles_to_axes(rotation, 0.01)
    np.testing.assert_allclose(tilts(rotation, 0.01, BIAS, SCALE), SCALE * alpha + BIAS, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(tilts(rotation, 0.01), alpha)  # no bias, scale 1 by default


@pytest.mark.parametrize("errors", [False, True], ids=["ideal", "bias-and-scale"])
def test_prediction_jacobians_match_finite_differences(truth, poses, errors):
    position, rotation = poses[0][:4], poses[1][:4]
    geometry = with_errors(truth, gamma=0.02)
    if errors:
        geometry = with_errors(geometry, bias=BIAS, scale=SCALE)
    pred = predict(geometry, position, rotation)
    h = 1e-7
    fd = central_differences(
        lambda vec: predict(Geometry.from_vector(vec), position, rotation).values, geometry.to_vector(), h
    )
    assert fd.shape == (4, 8, N_PARAMS)
    assert np.allclose(fd, pred.geometry, atol=1e-7)
    assert np.all(pred.geometry[:, 6:, :GAMMA_INDEX] == 0)  # tilts see gamma, biases and scales only
    assert np.all(pred.geometry[:, :6, GAMMA_INDEX:] == 0)  # cables see none of them
    assert np.array_equal(pred.geometry[:, 6:, BIAS_SLICE], np.broadcast_to(np.eye(2), (4, 2, 2)))
    np.testing.assert_allclose(
        pred.geometry[:, 6:, SCALE_SLICE], angles_to_axes(rotation, 0.02)[:, :, None] * np.eye(2), atol=1e-15
    )
    fd = pose_differences(lambda p, r: predict(geometry, p, r).values, position, rotation, h)
    for k in range(6):
        assert np.allclose(fd[:, :, k], pred.pose[:, :, k], atol=1e-7)


def test_observations_validate():
    ok = dict(readings=np.ones((3, 6)), tilts=np.zeros((3, 2)), sigma_readings=1e-5, sigma_tilts=1e-5)
    obs = observations(**ok)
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
            observations(**{**ok, **change})
