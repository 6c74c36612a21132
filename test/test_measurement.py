import numpy as np
import pytest

from cable_calibration.errors import InputError
from cable_calibration.model.geometry import GAMMA_INDEX, N_PARAMS, Geometry
from cable_calibration.model.measurement import Observations, predict, tilt_jacobians, tilts
from cable_calibration.model.pose_solver import apply_pose_increment


@pytest.mark.parametrize("first_order", [False, True])
def test_tilt_jacobians_match_finite_differences(poses, first_order):
    rotation = poses[1][:10]
    gamma = 0.03
    angles, jac_pose, jac_gamma = tilt_jacobians(rotation, gamma, first_order)
    assert np.allclose(angles, tilts(rotation, gamma, first_order))
    h = 1e-7
    for k in range(3):
        d = np.zeros((10, 6))
        d[:, 3 + k] = h
        _, plus = apply_pose_increment(np.zeros((10, 3)), rotation, d)
        _, minus = apply_pose_increment(np.zeros((10, 3)), rotation, -d)
        fd = (tilts(plus, gamma, first_order) - tilts(minus, gamma, first_order)) / (2 * h)
        assert np.allclose(fd, jac_pose[:, :, 3 + k], atol=1e-7)
    assert np.all(jac_pose[:, :, :3] == 0) and np.all(jac_pose[:, :, 5] == 0)  # no position, no yaw
    fd_gamma = (tilts(rotation, gamma + h, first_order) - tilts(rotation, gamma - h, first_order)) / (2 * h)
    assert np.allclose(fd_gamma, jac_gamma, atol=1e-7)


def test_first_order_and_exact_models_differ_at_second_order(poses):
    rotation = poses[1]
    gamma = np.deg2rad(2.0)
    diff = np.abs(tilts(rotation, gamma) - tilts(rotation, gamma, first_order=True))[:, 1]
    assert diff.max() > 1e-5  # 1 - cos(2 deg) times a tilt: above a good sensor's noise
    assert diff.max() < gamma**2


def test_prediction_jacobians_match_finite_differences(truth, poses):
    position, rotation = poses[0][:4], poses[1][:4]
    geometry = truth.replace(gamma=0.02)
    pred = predict(geometry, position, rotation)
    vec = geometry.to_vector()
    h = 1e-7
    fd = np.zeros((4, 8, N_PARAMS))
    for j in range(N_PARAMS):
        e = np.zeros(N_PARAMS)
        e[j] = h
        fd[:, :, j] = (predict(Geometry.from_vector(vec + e), position, rotation).values - predict(Geometry.from_vector(vec - e), position, rotation).values) / (2 * h)
    assert np.allclose(fd, pred.geometry, atol=1e-7)
    assert np.all(pred.geometry[:, 6:, :GAMMA_INDEX] == 0)  # tilts see gamma only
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
