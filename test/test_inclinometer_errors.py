"""Inclinometer zero bias and scale as parameters: recovered from data whose errors the
simulator made (not the estimator's model), and what leaving them out would cost.

The simulator's scale option is the error s (inclinometer k reads ``(1 + s_k) alpha_k +
b_k``); the geometry's and the published scale is the factor ``1 + s_k``.
"""

from pathlib import Path

import numpy as np
from helpers import observations
import pytest

from cable_calibration.model.sensors.inclinometers import errors_of, with_errors
from cable_calibration.cli.main import main
from cable_calibration.cli.simulate_bag import read_truth, truth_path
from cable_calibration.estimation.identification import IdentificationOptions, Status, identify
from cable_calibration.estimation.priors import prior_of
from cable_calibration.io.published import published_values
from cable_calibration.intake.replay import replay
from cable_calibration.io.settings import Settings
from cable_calibration.model.geometry import BIAS_SLICE, PARAM_NAMES, SCALE_SLICE, FrameConvention
from cable_calibration.model.kinematics import encoder_readings
from cable_calibration.model.sensors.tilt_model import angles_to_axes
from cable_calibration.sim.simulation import sample_poses

BIAS = np.deg2rad([0.02, -0.015])  # rad
SCALE_ERROR = np.array([3e-4, -2e-4])  # the simulator's s: reading = (1 + s) alpha + b
FREE = FrameConvention().free_indices
ERRORS = np.r_[BIAS_SLICE.start : SCALE_SLICE.stop]  # bias1 bias2 scale1 scale2
OTHERS = np.setdiff1d(FREE, ERRORS)
CABLE_SIGMA, TILT_SIGMA = 1e-6, 1.4e-6  # a dwell mean's: 1-2 s of 100 Hz samples


def _observations(truth, n, seed):
    """Dwell-level observations of n random feasible poses, the inclinometers reading
    ``(1 + s) alpha + b`` of their true angles, then noise."""
    rng = np.random.default_rng(seed)
    position, rotation = sample_poses(truth, n, rng)
    readings = encoder_readings(truth, position, rotation) + rng.normal(0.0, CABLE_SIGMA, (n, 6))
    angles = (
        (1.0 + SCALE_ERROR) * angles_to_axes(rotation, errors_of(truth).gamma)
        + BIAS
        + rng.normal(0.0, TILT_SIGMA, (n, 2))
    )
    return observations(readings, angles, CABLE_SIGMA, TILT_SIGMA)


def _z(geometry, std, truth_vector, index):
    return (geometry.to_vector() - truth_vector)[index] / std[index]


@pytest.mark.parametrize("seed", [31, 32])
def test_bias_and_scale_are_recovered_from_the_sensor_model(truth, nominal, home, seed):
    obs = _observations(truth, 100, seed)
    options = IdentificationOptions(prior=prior_of(nominal))  # the node's default prior
    result = identify(obs, nominal, home=home, options=options)
    assert result.status is Status.CONVERGED, result.message
    assert list(result.free_indices) == list(FREE) and {"bias1", "scale2"} <= {
        PARAM_NAMES[i] for i in result.free_indices
    }
    want = with_errors(truth, bias=BIAS, scale=1.0 + SCALE_ERROR).to_vector()
    z_errors = _z(result.geometry, result.std, want, ERRORS)
    assert np.all(np.abs(z_errors) < 3.0), z_errors
    # Determined: each error is more than two standard deviations from none.
    assert np.all(np.abs(want[ERRORS] - np.r_[0, 0, 1, 1]) > 2 * result.std[ERRORS])
    z_others = _z(result.geometry, result.std, want, OTHERS)
    assert np.sqrt(np.mean(z_others**2)) < 1.5, z_others
    assert 0.7 < result.chi2_dof < 1.4
    assert result.condition_number < 1e4  # far below acceptance.max_condition (1e5)


def test_left_out_the_same_errors_bias_the_geometry(truth, nominal, home):
    """Without bias and scale free (the former model) the same data leave the geometry many
    of its own standard deviations off (and the fit crawls: a wrong model)."""
    obs = _observations(truth, 100, 31)
    without = identify(obs, nominal, home=home, free_indices=OTHERS, options=IdentificationOptions(max_chi2_dof=1e9))
    assert without.status is not Status.NUMERICAL_ERROR and np.all(np.isfinite(without.std[OTHERS])), without.message
    z = _z(without.geometry, without.std, truth.to_vector(), OTHERS)
    print(
        f"left out: chi2/dof {without.chi2_dof:.2f}, worst z {np.max(np.abs(z)):.1f}, RMS z "
        f"{np.sqrt(np.mean(z**2)):.1f}"
    )
    assert np.max(np.abs(z)) > 8 and np.sqrt(np.mean(z**2)) > 2.5


@pytest.fixture(scope="module")
def biased_bag(tmp_path_factory):
    """A bag from ``cable-calibration simulate`` with the inclinometer errors, replayed."""
    bag = tmp_path_factory.mktemp("incl") / "biased"
    args = [
        "simulate",
        "--out",
        str(bag),
        "--poses",
        "100",
        "--candidates",
        "400",
        "--seed",
        "5",
        "--tilt-bias",
        *map(str, BIAS),
        "--tilt-scale",
        *map(str, SCALE_ERROR),
    ]
    assert main(args) == 0
    root = Path(__file__).resolve().parents[1]
    return bag, replay(bag, Settings.from_file(root / "config" / "paper_robot.yaml"))


def test_bias_and_scale_are_recovered_through_the_bag(biased_bag):
    bag, out = biased_bag
    truth = read_truth(truth_path(bag))  # the geometry; the sensors' errors are in the plan
    state = out.calibrator.state
    assert state.status == "calibrated" and state.poses_used >= 80, out.decisions
    want = with_errors(truth, bias=BIAS, scale=1.0 + SCALE_ERROR).to_vector()
    z_errors = (state.geometry.to_vector() - want)[ERRORS] / state.std[ERRORS]
    assert np.all(np.abs(z_errors) < 3.0), z_errors
    z_others = (state.geometry.to_vector() - want)[OTHERS] / state.std[OTHERS]
    assert np.sqrt(np.mean(z_others**2)) < 1.5, z_others
    # Published: the bias in radians, the scale as the factor 1 + s, with their std.
    values = published_values(state)
    np.testing.assert_allclose(
        values["geometry.inclinometer_bias"], BIAS, atol=3 * max(values["calibration.std.inclinometer_bias"])
    )
    np.testing.assert_allclose(
        values["geometry.inclinometer_scale"],
        1.0 + SCALE_ERROR,
        atol=3 * max(values["calibration.std.inclinometer_scale"]),
    )
    assert all(
        0 < s < 1e-4 for s in values["calibration.std.inclinometer_bias"] + values["calibration.std.inclinometer_scale"]
    )
