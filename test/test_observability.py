import numpy as np
import pytest

from cable_calibration.errors import InputError
from cable_calibration.model.geometry import FrameConvention
from cable_calibration.estimation.identification import IdentificationOptions, reduced_information
from cable_calibration.estimation.joint_problem import JointProblem
from cable_calibration.estimation.observability import (
    indices,
    information,
    information_factors,
    projected_residuals,
    select_poses,
)
from cable_calibration.model.robot import Noise
from cable_calibration.sim.simulation import measure

FREE = FrameConvention().free_indices


@pytest.fixture(scope="module")
def factors(truth, poses):
    sig = np.r_[np.full(6, Noise().cable), np.full(2, Noise().tilt)]
    return information_factors(truth, *poses, sig)


def test_factors_equal_the_solvers_schur_complement(truth, poses, factors):
    obs = measure(truth, *poses, np.random.default_rng(0))
    problem = JointProblem(
        obs, truth, FREE, IdentificationOptions(loss="linear")
    )  # the unweighted Gauss-Newton information
    u, _, v, w, _ = problem.normal_equations(truth.to_vector()[FREE], *poses)
    schur = reduced_information(u, v, w)
    info = information(factors[:, :, FREE])
    assert np.allclose(info, schur, rtol=1e-6, atol=1e-6 * np.abs(schur).max())


def test_factors_of_the_free_parameters_alone_are_the_same_numbers(truth, poses, factors):
    # Formed from the sparse model without the dense Jacobian: the same bits as the columns
    # taken from the whole factor, for one pose and for many.
    sig = np.r_[np.full(6, Noise().cable), np.full(2, Noise().tilt)]
    assert np.array_equal(information_factors(truth, *poses, sig, free=FREE), factors[:, :, FREE])
    one = information_factors(truth, poses[0][:1], poses[1][:1], sig, free=FREE)
    assert np.array_equal(one, factors[:1, :, FREE])
    # (one pose's null space by LAPACK called directly: the same bits for the residuals too)
    values = measure(truth, *poses, np.random.default_rng(1)).values
    z, f = projected_residuals(truth, *poses, values, sig)
    z_one, f_one = projected_residuals(truth, poses[0][:1], poses[1][:1], values[:1], sig, free=FREE)
    assert np.array_equal(z_one, z[:1]) and np.array_equal(f_one, f[:1, :, FREE])


def test_indices_of_a_pose_set(factors):
    idx = indices(factors[:, :, FREE])
    assert idx.n_poses == len(factors)
    assert np.isfinite(idx.condition) and idx.condition > 1
    assert idx.max_std < 1e-2 and idx.min_singular > 0
    few = indices(factors[:10, :, FREE])  # 20 equations for 36 unknowns
    assert few.condition == np.inf and few.log_det == -np.inf and few.max_std == np.inf


@pytest.mark.parametrize("criterion", ["d_optimal", "condition"])
def test_selection_beats_the_first_poses(factors, criterion):
    f = factors[:, :, FREE]
    chosen = select_poses(f, 25, criterion)
    assert len(set(chosen.tolist())) == 25
    picked, first = indices(f[chosen]), indices(f[:25])
    if criterion == "d_optimal":
        assert picked.log_det > first.log_det
    else:
        assert picked.condition < first.condition


def test_selection_rejects_bad_arguments(factors):
    with pytest.raises(InputError):
        select_poses(factors, 0)
    with pytest.raises(InputError):
        select_poses(factors, len(factors) + 1)
    with pytest.raises(InputError):
        select_poses(factors, 3, "a_optimal")
    with pytest.raises(InputError):
        select_poses(factors[:, :1], 3)


@pytest.mark.parametrize("n", [1, 3])
def test_a_pose_with_a_nan_raises_rather_than_giving_a_zero_factor(truth, poses, n):
    # One pose's null space comes from LAPACK called directly, which refuses a NaN (and leaves
    # U zero) where numpy's SVD, for several poses, says it did not converge: both raise.
    sig = np.r_[np.full(6, Noise().cable), np.full(2, Noise().tilt)]
    position = poses[0][:n].copy()
    position[0, 0] = np.nan
    with pytest.raises(np.linalg.LinAlgError):
        information_factors(truth, position, poses[1][:n], sig, free=FREE)
