import numpy as np
import pytest

from cable_calibration.errors import InputError, InsufficientDataError
from cable_calibration.model.geometry import FrameConvention
from cable_calibration.estimation.identification import IdentificationOptions, Prior, Status, identify, refine_poses
from cable_calibration.model.kinematics import encoder_readings
from cable_calibration.model.measurement import Observations, tilts
from cable_calibration.sim.simulation import measure


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_recovers_the_papers_real_geometry_from_nominal(truth, nominal, home, seed, simulate):
    obs, _, _ = simulate(truth, 100, seed)
    result = identify(obs, nominal, home=home)
    assert result.status is Status.CONVERGED, result.message
    free = result.free_indices
    z = (result.geometry.to_vector() - truth.to_vector())[free] / result.std[free]
    assert 0.7 < result.chi2_dof < 1.35  # 200 degrees of freedom: 1 +- 0.1 is one sigma
    assert np.max(np.abs(z)) < 4.5
    assert 0.6 < np.sqrt(np.mean(z**2)) < 1.5  # errors at the Cramer-Rao level
    fixed = FrameConvention().fixed_indices
    assert np.all(result.geometry.to_vector()[fixed] == 0) and np.all(result.std[fixed] == 0)
    assert result.residuals.shape == (100, 8) and result.tilt_residuals.shape == (100, 2)


def test_warm_start_from_a_solution_stops_at_once(truth, nominal, home, simulate):
    obs, _, _ = simulate(truth, 60, 4)
    first = identify(obs, nominal, home=home)
    again = identify(obs, first.geometry, position0=first.position, rotation0=first.rotation)
    assert again.success and again.iterations <= 2
    assert np.allclose(again.geometry.to_vector(), first.geometry.to_vector(), atol=1e-9)


def test_robust_loss_resists_outlier_poses(truth, nominal, home, simulate):
    obs, _, _ = simulate(truth, 100, 5)
    tilt = obs.tilts.copy()
    tilt[:5, 0] += np.deg2rad(0.5)  # five poses read while the platform still swung
    bad = Observations(obs.readings, tilt, obs.sigma_readings, obs.sigma_tilts)
    plain = identify(bad, nominal, home=home, options=IdentificationOptions(loss="linear", max_chi2_dof=1e9))
    robust = identify(bad, nominal, home=home, options=IdentificationOptions(loss="cauchy"))
    huber = identify(bad, nominal, home=home, options=IdentificationOptions(loss="huber", max_chi2_dof=1e9))
    err_plain = np.max(np.abs(plain.geometry.to_vector() - truth.to_vector()))
    err_robust = np.max(np.abs(robust.geometry.to_vector() - truth.to_vector()))
    err_huber = np.max(np.abs(huber.geometry.to_vector() - truth.to_vector()))
    assert robust.success, robust.message
    assert robust.iterations < 40
    assert err_robust < 0.25 * err_plain
    assert err_huber < 0.5 * err_plain  # bounded influence, not rejection
    assert np.all(np.max(np.abs(robust.residuals[:5]), axis=1) > 10)  # the outliers stand out
    assert np.median(np.abs(robust.residuals[5:])) < 2
    strict = identify(bad, nominal, home=home, options=IdentificationOptions(loss="linear"))  # plain least squares, default chi2 limit
    assert strict.status is Status.POOR_FIT


def test_prior_makes_a_small_window_well_posed(truth, nominal, home, simulate):
    obs, _, _ = simulate(truth, 12, 6)
    with pytest.raises(InsufficientDataError, match="at least 18 poses"):
        identify(obs, nominal, home=home)
    prior = Prior(nominal, np.full(43, 0.1))
    result = identify(obs, nominal, home=home, options=IdentificationOptions(prior=prior, max_iterations=400))
    assert result.status is Status.CONVERGED, result.message
    assert np.all(np.isfinite(result.std[result.free_indices]))
    assert np.all(result.std[result.free_indices] <= 0.1 + 1e-12)  # never less certain than the prior


def test_first_order_model_option_fits_first_order_data(truth, nominal, home):
    from cable_calibration.sim.simulation import sample_poses

    rng = np.random.default_rng(8)
    position, rotation = sample_poses(truth, 80, rng)
    geometry = truth.replace(gamma=np.deg2rad(5.0))
    readings = encoder_readings(geometry, position, rotation) + rng.normal(0, 1e-5, (80, 6))
    angles = tilts(rotation, geometry.gamma, first_order=True) + rng.normal(0, 1.745e-5, (80, 2))
    obs = Observations(readings, angles, 1e-5, 1.745e-5)
    first = identify(obs, nominal, home=home, options=IdentificationOptions(first_order=True))
    exact = identify(obs, nominal, home=home, options=IdentificationOptions(max_chi2_dof=1e9))
    assert first.success and abs(first.chi2_dof - 1) < 0.4
    assert exact.chi2_dof > first.chi2_dof + 0.3  # the O(g^2) difference shows at 5 deg (not at 2: it is absorbed)


def test_refine_poses_solves_the_poses_for_a_known_geometry(truth, poses, home):
    position, rotation = poses
    obs = measure(truth, position, rotation, np.random.default_rng(0))
    p, r, chi2 = refine_poses(truth, obs, *home)
    assert np.allclose(p, position, atol=1e-4)
    assert np.median(chi2) < 10


# --- bad input --------------------------------------------------------------------------


def test_malformed_arguments_raise(truth, nominal, home, simulate):
    obs, position, rotation = simulate(truth, 30, 9)
    with pytest.raises(InputError, match="Observations"):
        identify(np.zeros((30, 8)), nominal, home=home)
    with pytest.raises(InputError, match="Geometry"):
        identify(obs, nominal.to_vector(), home=home)
    with pytest.raises(InputError, match="or a home pose"):
        identify(obs, nominal)
    with pytest.raises(InputError, match="shapes"):
        identify(obs, nominal, position0=position[:5], rotation0=rotation[:5])
    with pytest.raises(InputError, match="free_indices"):
        identify(obs, nominal, home=home, free_indices=[50])
    with pytest.raises(InputError, match="loss"):
        IdentificationOptions(loss="l1")
    with pytest.raises(InputError, match="positive"):
        Prior(nominal, np.zeros(43))


def test_identical_poses_are_not_identifiable(truth, nominal, home, simulate):
    obs, position, rotation = simulate(truth, 1, 10)
    same = np.repeat(np.arange(1), 40)
    result = identify(obs.subset(same), nominal, home=home)
    assert result.status in (Status.NOT_IDENTIFIABLE, Status.POOR_FIT, Status.STALLED)
    assert not result.success
    assert result.message


def test_estimating_a_gauge_parameter_is_reported(truth, nominal, home, simulate):
    obs, _, _ = simulate(truth, 60, 11)
    # Freeing b1.z as well leaves B's vertical translation free: not identifiable.
    free = np.append(FrameConvention().free_indices, 20)
    result = identify(obs, nominal, home=home, free_indices=free)
    assert result.status is Status.NOT_IDENTIFIABLE
    assert "not identifiable" in result.message


def test_unexplainable_measurements_end_without_success(truth, nominal, home, simulate):
    obs, _, _ = simulate(truth, 60, 12)
    rng = np.random.default_rng(0)
    scrambled = Observations(obs.readings[rng.permutation(60)], obs.tilts, obs.sigma_readings, obs.sigma_tilts)
    result = identify(scrambled, nominal, home=home)
    assert not result.success
    assert result.status in (Status.POOR_FIT, Status.STALLED, Status.MAX_ITERATIONS, Status.NOT_IDENTIFIABLE)


def test_iteration_budget_is_reported(truth, nominal, home, simulate):
    obs, _, _ = simulate(truth, 60, 13)
    result = identify(obs, nominal, home=home, options=IdentificationOptions(max_iterations=2))
    assert result.status is Status.MAX_ITERATIONS
    assert result.iterations == 2 and "2 iterations" in result.message
