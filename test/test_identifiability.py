import numpy as np
import pytest

from cable_calibration.model import paper_robot
from cable_calibration.errors import InputError
from cable_calibration.model.geometry import Geometry
from cable_calibration.estimation.identifiability import PAPER_FIXED, analyze, check_fixed_set, gauge_basis
from cable_calibration.model.kinematics import cable_lengths
from cable_calibration.model.measurement import tilts
from cable_calibration.estimation.observability import information_factors
from cable_calibration.model.rotations import rot_z


@pytest.fixture(scope="module")
def factors(truth, poses):
    return information_factors(truth, *poses, np.r_[np.full(6, 1e-5), np.full(2, 1.745e-5)])


def test_exactly_seven_gauge_directions(truth, factors):
    report = analyze(truth, factors)
    assert report.rank == 36 and report.n_unidentifiable == 7
    assert report.gauge_match < 1e-4  # the null space found is the analytic gauge
    assert report.fixed_set.removes_gauge and not report.fixed_set.overconstrained
    assert "= the 7 gauge directions" in report.summary()


def test_gauge_directions_change_no_measurement(truth, poses):
    position, rotation = poses
    basis = gauge_basis(truth)
    yaw = rot_z(1e-3)
    moved = truth.replace(base=truth.base @ yaw.T)  # rotate A about the vertical
    direction = (moved.to_vector() - truth.to_vector()) / 1e-3
    assert np.allclose(direction / np.linalg.norm(direction), basis[:, 3], atol=1e-3)
    # The same yaw applied to the poses leaves every length and tilt as it was.
    assert np.allclose(cable_lengths(moved, position @ yaw.T, yaw @ rotation), cable_lengths(truth, position, rotation))
    assert np.allclose(tilts(yaw @ rotation, truth.gamma), tilts(rotation, truth.gamma))


def test_papers_fixed_set_is_reported(factors):
    real = Geometry(paper_robot.REAL_BASE, paper_robot.REAL_PLATFORM, paper_robot.REAL_OFFSETS, paper_robot.REAL_GAMMA)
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
