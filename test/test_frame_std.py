"""A registration's or body frame's standard deviations in its published layout (x y z, then
the quaternion x y z w): the quaternion's propagated to first order from the rotation vector's
covariance, against a Monte Carlo of that covariance; read back as the 6 the engine keeps."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cable_calibration.io.published import published_values, std_from_values
from cable_calibration.io.settings import Settings
from cable_calibration.io.state_file import load_state, save_state
from cable_calibration.model.sensors.registration import (
    frame_std_from_published,
    published_frame,
    published_frame_std,
    quaternion_jacobian,
)
from cable_calibration.online.loop_types import CalibrationState

PARAMS = Path(__file__).resolve().parents[1] / "config" / "eight_cable_mocap.yaml"
FRAMES = {  # rotation vectors (rad): near the identity, a general turn, past a half turn (w < 0 unpublished)
    "small": [2e-3, -1e-3, 5e-4],
    "general": [0.7, -1.2, 0.4],
    "past a half turn": [2.0, 2.1, -1.5],
}


def _covariance(rng) -> np.ndarray:
    """A correlated rotation-vector covariance with sd of 5-20 mrad."""
    turn = Rotation.random(random_state=rng).as_matrix()
    return turn @ np.diag([5e-3, 1e-2, 2e-2]) ** 2 @ turn.T


@pytest.mark.parametrize("label", FRAMES)
def test_the_quaternion_sd_matches_a_monte_carlo_of_the_rotation_vector_covariance(label):
    rng = np.random.default_rng(16)
    values = np.concatenate([[0.3, -0.2, 1.1], FRAMES[label]])
    covariance = _covariance(rng)
    std = np.concatenate([[1e-4, 2e-4, 3e-4], np.sqrt(np.diag(covariance))])
    published = published_frame_std(values, std, covariance)
    drawn = values[3:] + rng.multivariate_normal(np.zeros(3), covariance, size=40000)
    quaternions = Rotation.from_rotvec(drawn).as_quat()
    estimate = np.array(published_frame(values)[3:])
    quaternions *= np.sign(quaternions @ estimate)[:, None]  # in the sign the estimate is published with
    sampled = quaternions.std(axis=0)
    assert published[:3] == std[:3].tolist()
    largest = max(published[3:])
    for first_order, monte_carlo in zip(published[3:], sampled):
        if first_order > 0.05 * largest:  # (a component flat to first order, e.g. w at the identity)
            assert abs(first_order / monte_carlo - 1) < 0.05, (published[3:], sampled.tolist())
        else:
            assert monte_carlo < 0.1 * largest


def test_the_jacobian_matches_finite_differences_in_the_published_sign():
    for r in FRAMES.values():
        r = np.asarray(r)
        step = 1e-6
        numeric = np.column_stack(
            [
                (np.array(published_frame(np.r_[0, 0, 0, r + d])[3:]) - published_frame(np.r_[0, 0, 0, r - d])[3:])
                / (2 * step)
                for d in step * np.eye(3)
            ]
        )
        np.testing.assert_allclose(quaternion_jacobian(r), numeric, atol=1e-8)


@pytest.mark.parametrize("label", FRAMES)
def test_the_published_sd_read_back_are_the_packed_ones(label):
    values = np.concatenate([[0.3, -0.2, 1.1], FRAMES[label]])
    std = np.array([1e-4, 0.0, 3e-4, 4e-3, 0.0, 2e-2])  # 0: held
    back = frame_std_from_published(published_frame_std(values, std), values)
    np.testing.assert_allclose(back, std, atol=1e-12)
    assert np.isnan(frame_std_from_published([1e-4, 1e-4, 1e-4, -1, -1, -1, -1], values)[3:]).all()


@pytest.fixture(scope="module")
def mocap_state():
    """A calibrated state of the bundled mocap configuration: the frames turned, sd 6 per frame
    (one not available)."""
    settings = Settings.from_file(PARAMS)
    nominal = settings.nominal()
    vector = nominal.to_vector()
    layout = nominal.layout
    frame = layout.slice("mocap_frame")
    vector[frame.start + 3 : frame.stop] = FRAMES["general"]
    geometry = nominal.with_vector(vector)
    std = np.linspace(1e-5, 1e-3, len(vector))
    std[layout.slice("mocap_body").start + 5] = np.nan
    noise = np.full(len(geometry.sensors.noise_groups), np.nan)
    state = CalibrationState(geometry, std, "calibrated", noise=noise, offset_rates=np.zeros(geometry.n_cables))
    return settings, state


def test_a_node_state_publishes_each_frame_sd_as_seven_and_reads_them_back(mocap_state):
    _, state = mocap_state
    values = published_values(state)
    layout = state.geometry.layout
    for name in ("mocap_frame", "mocap_body"):
        assert len(values[f"calibration.std.{name}"]) == len(values[f"geometry.{name}"]) == 7
        assert values[f"calibration.std.{name}"][:3] == state.std[layout.slice(name)][:3].tolist()
    assert values["calibration.std.mocap_body"][3:] == [-1.0] * 4  # an sd not available spreads to all four
    back = std_from_values(values, state.geometry)
    body = layout.slice("mocap_body")
    rest = np.ones(len(back), bool)
    rest[body.start + 3 : body.stop] = False
    np.testing.assert_allclose(back[rest], state.std[rest], rtol=1e-9)
    assert np.isnan(back[body.start + 3 : body.stop]).all()
    # A params file written before the 7-number layout (a frame's sd as 6) reads as it was.
    values["calibration.std.mocap_frame"] = state.std[layout.slice("mocap_frame")].tolist()
    np.testing.assert_allclose(std_from_values(values, state.geometry)[rest], state.std[rest], rtol=1e-9)


def test_a_state_file_of_the_previous_code_keeps_the_six_and_the_node_publishes_seven(tmp_path, mocap_state):
    """The previous code wrote the same file but for a field per sensor's residual RMS
    (``residual_rms_cable`` ... ``nominal_rms_swivel``, no mocap's): rewritten so, it loads
    with the frames' sd as the 6 it holds, and publishes them as 7."""
    settings, state = mocap_state
    state = replace(state, residual_rms={"cable": 1e-6, "mocap": 2e-4}, nominal_rms={"cable": 1e-2})
    path = tmp_path / "state.json"
    save_state(path, settings, state, [])
    data = json.loads(path.read_text())
    record = data["state"]
    del record["residual_rms"], record["nominal_rms"]
    for name in ("cable", "tilt", "swivel"):
        record[f"residual_rms_{name}"] = 1e-6 if name == "cable" else None
        record[f"nominal_rms_{name}"] = 1e-2 if name == "cable" else None
    path.write_text(json.dumps(data))
    loaded, _ = load_state(path, settings)
    assert len(loaded.std) == len(state.std) == len(state.geometry.to_vector())
    np.testing.assert_array_equal(loaded.std, state.std)
    assert loaded.residual_rms["cable"] == 1e-6 and "mocap" not in loaded.residual_rms
    values = published_values(loaded)
    assert len(values["calibration.std.mocap_frame"]) == 7
    assert values["calibration.residual_rms_cable"] == 1e-6 and values["calibration.residual_rms_mocap"] == -1.0
