"""Variance components per sensor group: the hat matrix of the joint problem, the factors
that make the reported standard deviations honest when the dwells' noise is wrong, and the
misfit description. Data come from the simulator, their noise scaled apart from what the
observations claim, so the estimator is told the wrong noise."""

from dataclasses import replace

import numpy as np
from helpers import observations, rest_pose, sensor_set, sigma_tilts_of
import pytest

from cable_calibration.model.sensors.inclinometers import errors_of
from cable_calibration import FrameConvention, IdentificationOptions, identify
from cable_calibration.estimation.noise_components import (
    MAX_ROUNDS,
    SETTLED,
    _coupled_step,
    _redundancy_matrix,
    _rows_and_parts,
    describe_misfit,
    hat_diagonal,
    identify_with_noise_scales,
    scaled,
    variance_estimate,
)
from cable_calibration.model.kinematics import encoder_readings
from cable_calibration.model.measurement import predict
from cable_calibration.model.sensors.tilt_model import tilts
from cable_calibration.sim.simulation import measure, sample_poses

LINEAR = IdentificationOptions(loss="linear", max_chi2_dof=1e9)


def _observations(truth, n, seed, factors=(1.0, 1.0, 1.0), extra=None):
    """Observations of n poses whose true noise is ``factors`` times the sigmas they carry
    (cables, inclinometer 1, inclinometer 2); ``extra(position, rotation)`` (N, 8) is added to
    the values (a model error)."""
    rng = np.random.default_rng(seed)
    position, rotation = sample_poses(truth, n, rng)
    sig = measure(truth, position, rotation, rng).sigmas
    values = np.concatenate(
        [encoder_readings(truth, position, rotation), tilts(rotation, errors_of(truth).gamma)], axis=1
    )
    scale = np.concatenate([np.full(6, factors[0]), factors[1:]])
    values = values + rng.normal(0.0, 1.0, values.shape) * sig * scale
    if extra is not None:
        values = values + extra(position, rotation)
    return observations(values[:, :6], values[:, 6:], sig[:, :6], sig[:, 6:]), position, rotation


def _fit_and_dense_basis(obs, nominal, home):
    """A plain fit of ``obs`` from the nominal, and an orthonormal basis (8 N, nf + 6 N) of
    the columns of its dense weighted Jacobian (the free geometry, then each pose's 6): the
    hat matrix is q q^T."""
    fit = identify(obs, nominal, home=home, options=LINEAR)
    free = fit.free_indices
    pred = predict(fit.geometry, fit.position, fit.rotation)
    n, nf = len(obs), len(free)
    dense = np.zeros((8 * n, nf + 6 * n))
    for k in range(n):
        rows = slice(8 * k, 8 * k + 8)
        dense[rows, :nf] = pred.geometry[k][:, free] / obs.sigmas[k][:, None]
        dense[rows, nf + 6 * k : nf + 6 * k + 6] = pred.pose[k] / obs.sigmas[k][:, None]
    return fit, np.linalg.qr(dense)[0]


def test_hat_diagonal_is_the_dense_one(truth, nominal, home):
    obs, _, _ = _observations(truth, 20, 3)
    fit, q = _fit_and_dense_basis(obs, nominal, home)
    n, nf = len(obs), len(fit.free_indices)
    expected = np.sum(q**2, axis=1).reshape(n, 8)
    np.testing.assert_allclose(hat_diagonal(fit, obs, LINEAR), expected, atol=1e-8)
    assert hat_diagonal(fit, obs, LINEAR).sum() == pytest.approx(6 * n + nf, abs=1e-6)


def test_redundancy_matrix_is_the_dense_one(truth, nominal, home):
    """Helmert's matrix of the groups (sums of the squared blocks of I - H) from the block
    structure equals the one of the dense hat matrix; each row sums to the group's
    redundancy (I - H a projection, no prior)."""
    obs, _, _ = _observations(truth, 40, 3)
    fit, q = _fit_and_dense_basis(obs, nominal, home)
    n = len(obs)
    squared = (np.eye(8 * n) - q @ q.T) ** 2
    groups = [cols for _, cols in obs.sensors.noise_groups]
    column = np.tile(np.arange(8), n)  # each dense row's measurement column
    of = [np.isin(column, np.arange(8)[cols]) for cols in groups]
    expected = np.array([[squared[np.ix_(a, b)].sum() for b in of] for a in of])
    matrix = _redundancy_matrix(*_rows_and_parts(fit, obs, LINEAR), groups)
    np.testing.assert_allclose(matrix, expected, rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(matrix.sum(axis=1), variance_estimate(fit, obs, LINEAR).redundancy, rtol=1e-7)


def test_the_coupled_step_lumped_is_the_plain_one():
    """Helmert's equations with each row lumped onto its diagonal (the redundancies) give the
    plain estimate sqrt(spread / redundancy); no positive variances: no coupled step."""
    spread, redundancy = np.array([120.0, 30.0]), np.array([100.0, 40.0])
    np.testing.assert_allclose(_coupled_step(np.diag(redundancy), spread, redundancy), np.sqrt(spread / redundancy))
    shared = np.array([[80.0, 20.0], [20.0, 20.0]])  # rows sum to the redundancies
    spread = np.array([110.0, 36.0])
    step, plain = _coupled_step(shared, spread, redundancy), np.sqrt(spread / redundancy)
    assert step[0] > plain[0] > 1.0 > plain[1] > step[1]  # each moves farther than its share
    assert _coupled_step(np.diag(redundancy), np.array([120.0, -30.0]), redundancy) is None


@pytest.fixture(scope="module")
def cables_three_times_off(truth, nominal, home):
    """100 poses whose cables are three times noisier than their sigmas say, and a plain fit of
    them from the nominal."""
    obs, _, _ = _observations(truth, 100, 31, (3.0, 1.0, 1.0))
    return obs, identify(obs, nominal, home=home, options=LINEAR)


def test_noise_scales_settle_near_their_fixed_point(cables_three_times_off, monkeypatch):
    """The factors returned are within SETTLED of their fixed point (the same iteration run
    to 1e-6 in at most 100 rounds), from a start three times off."""
    import cable_calibration.estimation.noise_components as noise_components

    obs, first = cables_three_times_off
    fit, scales = identify_with_noise_scales(obs, first, convention=FrameConvention(), options=LINEAR)
    monkeypatch.setattr(noise_components, "SETTLED", 1e-6)
    monkeypatch.setattr(noise_components, "MAX_ROUNDS", 100)
    _, fixed = identify_with_noise_scales(obs, first, convention=FrameConvention(), options=LINEAR)
    assert fit.success and scales.rounds <= MAX_ROUNDS
    assert np.max(np.abs(scales.factors / fixed.factors - 1.0)) <= SETTLED


def test_factors_are_one_when_the_noise_is_right(truth, nominal, home):
    factors = []
    for seed in range(6):
        obs, _, _ = _observations(truth, 100, seed)
        fit = identify(obs, nominal, home=home, options=LINEAR)
        factors.append(variance_estimate(fit, obs, LINEAR).factors)
    mean = np.mean(factors, axis=0)
    assert abs(mean[0] - 1.0) < 0.05  # ~150 redundant cable equations a fit
    assert np.all(np.abs(mean[1:] - 1.0) < 0.2)  # ~9 redundant equations each: the tilts are mostly spent on the poses


@pytest.mark.parametrize("factors", [(3.0, 1.0, 1.0), (1.0, 3.0, 3.0), (0.4, 1.0, 1.0)])
def test_rescaled_standard_deviations_are_honest(truth, nominal, home, factors):
    told, rescaled = [], []
    for seed in range(6):
        obs, _, _ = _observations(truth, 100, 10 + seed, factors)
        first = identify(obs, nominal, home=home, options=LINEAR)
        fit, scales = identify_with_noise_scales(obs, first, convention=FrameConvention(), options=LINEAR)
        assert fit.success and 1 <= scales.rounds <= MAX_ROUNDS
        free = fit.free_indices
        err = (fit.geometry.to_vector() - truth.to_vector())[free]
        told.append(np.mean((err / first.std[free]) ** 2))
        rescaled.append(np.mean((err / fit.std[free]) ** 2))
    z_told, z = np.sqrt(np.mean(told)), np.sqrt(np.mean(rescaled))
    assert 0.7 < z < 1.4, (z_told, z)
    assert abs(np.log(z)) < 0.5 * abs(np.log(z_told))  # far nearer 1 than with the noise as told


def test_a_cable_model_error_is_described(truth, nominal, home):
    def error(position, _rotation):  # cable 3 reads long where the platform is off-centre in x
        out = np.zeros((len(position), 8))
        out[:, 2] = 200e-6 * ((position[:, 0] - position[:, 0].mean()) / 0.1) ** 2
        return out

    obs, _, _ = _observations(truth, 100, 5, extra=error)
    first = identify(obs, nominal, home=home, options=LINEAR)
    fit, scales = identify_with_noise_scales(obs, first, convention=FrameConvention(), options=LINEAR)
    assert scales.factors[0] > 2.0
    text = describe_misfit(fit, obs, convention=FrameConvention(), options=LINEAR)
    # Cables 3 and 4 share a base point in the paper's 3-3 design, so an error on one of them
    # may be told only as "3 and 4": cable 3 must be named, and no inclinometer.
    assert text.startswith("residuals above the noise, most on cable ") and "cable 3 (" in text, text
    assert "inclinometer" not in text.split(":")[0], text


def test_scaled_multiplies_each_group(truth):
    obs, _, _ = _observations(truth, 5, 1)
    out = scaled(obs, np.array([2.0, 3.0, 4.0]))
    np.testing.assert_allclose(out.sigma_readings, 2.0 * obs.sigma_readings)
    np.testing.assert_allclose(sigma_tilts_of(out), sigma_tilts_of(obs) * [3.0, 4.0])
    np.testing.assert_array_equal(out.readings, obs.readings)


def test_the_factors_returned_are_those_the_returned_fit_used(truth, nominal, home, monkeypatch):
    import dataclasses

    import cable_calibration.estimation.noise_components as nc
    from cable_calibration.estimation.lm import Status

    obs, _, _ = _observations(truth, 100, 21, (3.0, 1.0, 1.0))
    first = identify(obs, nominal, home=home, options=LINEAR)
    real = nc.identify
    monkeypatch.setattr(
        nc, "identify", lambda *a, **k: dataclasses.replace(real(*a, **k), status=Status.NOT_IDENTIFIABLE)
    )
    fit, scales = identify_with_noise_scales(obs, first, convention=FrameConvention(), options=LINEAR)
    assert fit is first and np.all(scales.factors == 1.0)  # the refit failed: the first fit, with its own weights
    monkeypatch.setattr(nc, "identify", real)
    fit, scales = identify_with_noise_scales(obs, first, convention=FrameConvention(), options=LINEAR)
    assert fit is not first and scales.factors[0] > 2.0
    # Fitted again under exactly those factors, the fit does not move.
    again = identify(
        scaled(obs, scales.factors), fit.geometry, position0=fit.position, rotation0=fit.rotation, options=LINEAR
    )
    assert np.allclose(again.std, fit.std, rtol=0.05)


def test_per_sample_noise_of_white_dwells():
    from cable_calibration.estimation.noise_components import per_sample_noise

    poses = [
        rest_pose(0.0, 1.0, np.ones(6), np.zeros(2), 1e-5 / np.sqrt(n), np.array([2e-5, 3e-5]) / np.sqrt(n), n, (n, n))
        for n in (100, 150, 200)
    ]
    sensors = sensor_set()
    np.testing.assert_allclose(per_sample_noise(poses, np.array([2.0, 1.0, 0.5]), sensors), [2e-5, 2e-5, 1.5e-5])
    assert np.all(np.isnan(per_sample_noise([], np.ones(3), sensors)))


def test_warm_started_noise_scales_reach_the_cold_started_ones(truth, nominal, home):
    """From the factors of the last identification (a window of 80 of these 100 poses), the
    cables' factor of the whole window comes out as from a cold start (factors 1), to the
    convergence tolerance. (The inclinometers' factors are left out:
    with some ten redundant equations each they creep from round to round, and neither start
    settles them within MAX_ROUNDS here.)"""
    from cable_calibration.estimation.noise_components import SETTLED

    obs, _, _ = _observations(truth, 100, 31, (3.0, 1.0, 1.0))
    convention = FrameConvention()
    first = identify(obs, nominal, home=home, options=LINEAR)
    cold_fit, cold = identify_with_noise_scales(obs, first, convention=convention, options=LINEAR)
    earlier = obs.subset(np.arange(80))
    first_earlier = identify(earlier, nominal, home=home, options=LINEAR)
    _, last = identify_with_noise_scales(earlier, first_earlier, convention=convention, options=LINEAR)
    start = identify(scaled(obs, last.factors), cold_fit.geometry, home=home, options=LINEAR)
    warm_fit, warm = identify_with_noise_scales(
        obs, start, convention=convention, options=LINEAR, factors0=last.factors
    )
    assert warm_fit.success and cold_fit.success
    assert abs(warm.factors[0] / cold.factors[0] - 1.0) <= 2 * SETTLED
    assert abs(cold.factors[0] / last.factors[0] - 1.0) <= 2 * SETTLED  # the warm start begins near them


def test_a_fits_own_model_is_what_evaluating_it_again_gives(truth, nominal, home):
    """The noise estimate and a refit from a fit's solution reuse the fit's last model
    (IdentificationResult.model): the same numbers to the last bit as evaluating it again."""
    obs, _, _ = _observations(truth, 40, 5, factors=(1.0, 2.0, 2.0))
    options = IdentificationOptions()
    fit = identify(obs, nominal, home=home, options=options)
    again = predict(fit.geometry, fit.position, fit.rotation)
    np.testing.assert_array_equal(fit.model.values, again.values)
    np.testing.assert_array_equal(fit.model.pose, again.pose)
    bare = replace(fit, model=None)
    for a, b in zip(variance_estimate(fit, obs, options), variance_estimate(bare, obs, options)):
        np.testing.assert_array_equal(a, b)
    rescaled = scaled(obs, np.array([1.0, 2.0, 2.0]))
    warm = dict(free_indices=fit.free_indices, position0=fit.position, rotation0=fit.rotation, options=options)
    reused = identify(rescaled, fit.geometry, model0=fit.model, **warm)
    evaluated = identify(rescaled, fit.geometry, **warm)
    np.testing.assert_array_equal(reused.geometry.to_vector(), evaluated.geometry.to_vector())
    np.testing.assert_array_equal(reused.std, evaluated.std)
    assert reused.iterations == evaluated.iterations


def test_tilt_factors_the_cables_can_take_are_not_estimated(truth, nominal, home):
    """Six cables fix a pose's six unknowns, so each pose's two redundant equations are what
    the cables and the tilts disagree on, and either may be the noisy sensor: the tilts'
    redundancy (some ten equations at 100 poses) is shared with the cables', and their
    factor estimated alone creeps round after round along a ridge where the cables' falls as
    theirs rises (issue 19: 3 of 10 jobs of a replay at the cap, tilt factors of 1.3 and 2.5
    on a true 1). The tilts keep 1 and the iteration settles in a few rounds."""
    for seed in range(3):
        obs, _, _ = _observations(truth, 100, 50 + seed, (1.0, 2.0, 2.0))
        first = identify(obs, nominal, home=home, options=LINEAR)
        factors, redundancy, _ = variance_estimate(first, obs, LINEAR)
        assert np.all(redundancy[1:] > 3.0)  # enough equations in number, but not the tilts' own
        np.testing.assert_array_equal(factors[1:], 1.0)
        fit, scales = identify_with_noise_scales(obs, first, convention=FrameConvention(), options=LINEAR)
        assert fit.success and scales.rounds <= 3


def test_the_coupled_step_settles_in_fewer_rounds_and_its_guard_falls_back(cables_three_times_off, monkeypatch):
    """Cables three times noisier than said: the coupled step (Helmert's equations) reaches the
    plain iteration's fixed point in fewer rounds; a coupled step larger than ACCELERATION
    times the plain one is not taken (at 0 none is: the plain one is)."""
    import cable_calibration.estimation.noise_components as noise_components

    obs, first = cables_three_times_off
    estimate = variance_estimate(first, obs, LINEAR)
    assert estimate.coupled[0] > estimate.factors[0] > 2.5  # the plain step goes only part of the way
    _, coupled = identify_with_noise_scales(obs, first, convention=FrameConvention(), options=LINEAR)
    monkeypatch.setattr(noise_components, "ACCELERATION", 0.0)
    guarded = variance_estimate(first, obs, LINEAR)
    np.testing.assert_array_equal(guarded.coupled, guarded.factors)
    _, plain = identify_with_noise_scales(obs, first, convention=FrameConvention(), options=LINEAR)
    assert coupled.rounds < plain.rounds
    assert np.max(np.abs(coupled.factors / plain.factors - 1.0)) <= SETTLED
