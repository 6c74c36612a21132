import numpy as np
import pytest

from cable_calibration.model.sensors.inclinometers import errors_of, with_errors
from cable_calibration.model import paper_robot
from cable_calibration.errors import InputError
from cable_calibration.model.geometry import Geometry
from cable_calibration.estimation.identifiability import PAPER_FIXED, analyze, check_fixed_set, gauge_basis
from cable_calibration.model.kinematics import cable_lengths
from cable_calibration.model.sensors.tilt_model import tilts
from cable_calibration.estimation.observability import information_factors
from cable_calibration.model.rotations import rot_z


@pytest.fixture(scope="module")
def factors(truth, poses):
    return information_factors(truth, *poses, np.r_[np.full(6, 1e-5), np.full(2, 1.745e-5)])


def test_exactly_seven_gauge_directions(truth, factors):
    report = analyze(truth, factors)
    # 47 parameters, 40 identifiable: the inclinometers' biases and scales add no gauge.
    assert report.rank == 40 and report.n_unidentifiable == 7
    assert report.gauge_match < 1e-4  # the null space found is the analytic gauge
    assert report.fixed_set.removes_gauge and not report.fixed_set.overconstrained
    assert "= the 7 gauge directions" in report.summary()
    assert report.free_names[-4:] == ("bias1", "bias2", "scale1", "scale2") and len(report.free_names) == 40


def test_inclinometer_bias_and_scale_are_identifiable_and_cost_little_condition(truth):
    """The figures of the module docstring (100 random feasible poses, dwell-level noise):
    every bias and scale has a finite Cramer-Rao sd well under the datasheet prior, and
    freeing all four raises the scaled condition by a fifth at most, far under
    acceptance.max_condition."""
    from cable_calibration.sim.simulation import sample_poses

    position, rotation = sample_poses(truth, 100, np.random.default_rng(0))
    f = information_factors(truth, position, rotation, np.r_[np.full(6, 1e-6), np.full(2, 1.4e-6)])
    with_errors = analyze(truth, f)
    without = analyze(truth, f, fixed=list(with_errors.fixed_set.fixed) + ["bias1", "bias2", "scale1", "scale2"])
    for name in ("bias1", "bias2"):
        assert 2e-5 < with_errors.std_of(name) < 1e-4  # rad: 0.001-0.006 deg, against a 0.05 deg prior
    for name in ("scale1", "scale2"):
        assert 2e-5 < with_errors.std_of(name) < 1.2e-4  # against a 1e-3 prior
    assert 1e3 < without.condition < with_errors.condition < 1.2 * without.condition < 1e5
    # Fixing them is reported as biasing: they are identifiable, not gauge.
    assert without.fixed_set.removes_gauge and set(without.fixed_set.biasing) == {"bias1", "bias2", "scale1", "scale2"}
    assert "inclinometer errors, Cramer-Rao sd: bias1" in with_errors.summary()


def test_gauge_directions_change_no_measurement(truth, poses):
    position, rotation = poses
    basis = gauge_basis(truth)
    yaw = rot_z(1e-3)
    moved = truth.replace(base=truth.base @ yaw.T)  # rotate A about the vertical
    direction = (moved.to_vector() - truth.to_vector()) / 1e-3
    assert np.allclose(direction / np.linalg.norm(direction), basis[:, 3], atol=1e-3)
    # The same yaw applied to the poses leaves every length and tilt as it was.
    assert np.allclose(cable_lengths(moved, position @ yaw.T, yaw @ rotation), cable_lengths(truth, position, rotation))
    assert np.allclose(tilts(yaw @ rotation, errors_of(truth).gamma), tilts(rotation, errors_of(truth).gamma))


def test_papers_fixed_set_is_reported(factors):
    real = with_errors(
        Geometry(paper_robot.REAL_BASE, paper_robot.REAL_PLATFORM, paper_robot.REAL_OFFSETS),
        gamma=paper_robot.REAL_GAMMA,
    )
    report = check_fixed_set(real, PAPER_FIXED)
    assert report.removes_gauge
    assert report.weak_gauge and "rotation of A about the vertical" in report.weak_gauge[0]
    assert report.overconstrained == 1 and report.biasing == ("b2.y",)
    text = " ".join(report.messages())
    assert "b2.y" in text and "biased" in text and "weakly" in text
    full = analyze(real, factors, fixed=PAPER_FIXED)
    assert full.free_singular_values[-1] < 0.1 * analyze(real, factors).free_singular_values[-1]


def test_paper_fixed_set_at_the_nominal_leaves_yaw_free(nominal):
    # Nominally a2 = a1, so a2.y = 0 pins nothing that a1.y does not.
    report = check_fixed_set(nominal, PAPER_FIXED)
    assert report.free_gauge == 1
    assert "a2.y" in report.biasing and "b2.y" in report.biasing
    assert "not unique" in " ".join(report.messages())


def test_too_few_fixed(truth):
    report = check_fixed_set(truth, ["a1.x", "a1.y", "a1.z", "b1.x", "b1.y"])
    assert report.free_gauge == 2 and not report.removes_gauge


def test_bad_arguments(truth, factors):
    with pytest.raises(InputError):
        analyze(truth, factors[:, :, :36])
    with pytest.raises(InputError):
        check_fixed_set(truth, [99])
    with pytest.raises(ValueError):
        check_fixed_set(truth, ["z9.q"])
