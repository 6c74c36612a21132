import numpy as np
import pytest
from helpers import central_differences, observations, sigma_tilts_of, tilts_of

import cable_calibration.estimation.joint_problem as joint
from cable_calibration.model.sensors.inclinometers import with_errors
from cable_calibration.errors import InputError, InsufficientDataError
from cable_calibration.estimation import lm
from cable_calibration.estimation.identification import IdentificationOptions, Prior, Status, identify
from cable_calibration.model.geometry import N_PARAMS, FrameConvention
from cable_calibration.model.measurement import predict
from cable_calibration.model.pose_refinement import refine_poses
from cable_calibration.model.pose_solver import apply_pose_increment
from cable_calibration.model.geometry import SIX_CABLES
from cable_calibration.model.sparse_model import jacobian_params, model_point
from cable_calibration.sim.simulation import measure

FREE = FrameConvention().free_indices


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
    assert result.residuals.shape == (100, 8) and result.residuals_of("inclinometers").shape == (100, 2)
    assert result.dof == 2 * 100 - len(free)  # no prior: every free parameter counts


@pytest.mark.parametrize("loss", ["linear", "huber", "cauchy"])
def test_warm_start_from_a_solution_stops_at_once(truth, nominal, home, simulate, loss):
    obs, _, _ = simulate(truth, 60, 4)
    options = IdentificationOptions(loss=loss)
    first = identify(obs, nominal, home=home, options=options)
    again = identify(obs, first.geometry, position0=first.position, rotation0=first.rotation, options=options)
    # Under a robust loss the plain-least-squares pose fit at the start would move the
    # poses off the robust solution; the solver keeps the given ones where they score better.
    assert again.success and again.iterations == 1, again.message
    assert again.cost <= first.cost * (1 + 1e-12)
    assert np.allclose(again.geometry.to_vector(), first.geometry.to_vector(), rtol=0, atol=1e-9)


def test_robust_loss_resists_outlier_poses(truth, nominal, home, simulate):
    obs, _, _ = simulate(truth, 100, 5)
    tilt = tilts_of(obs).copy()
    tilt[:5, 0] += np.deg2rad(0.5)  # five poses read while the platform still swung
    bad = observations(obs.readings, tilt, obs.sigma_readings, sigma_tilts_of(obs))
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
    strict = identify(
        bad, nominal, home=home, options=IdentificationOptions(loss="linear")
    )  # plain least squares, default chi2 limit
    assert strict.status is Status.POOR_FIT


def test_prior_makes_a_small_window_well_posed(truth, nominal, home, simulate):
    obs, _, _ = simulate(truth, 12, 6)
    with pytest.raises(InsufficientDataError, match="at least 20 poses"):
        identify(obs, nominal, home=home)
    prior = Prior(nominal, np.full(N_PARAMS, 0.1))
    result = identify(obs, nominal, home=home, options=IdentificationOptions(prior=prior, max_iterations=400))
    assert result.status is Status.CONVERGED, result.message
    assert np.all(np.isfinite(result.std[result.free_indices]))
    assert np.all(result.std[result.free_indices] <= 0.1 + 1e-12)  # never less certain than the prior
    assert 0 < result.dof < 2 * 12  # the prior determines some parameters: fewer than 40 count


def test_refine_poses_solves_the_poses_for_a_known_geometry(truth, poses, home):
    position, rotation = poses
    obs = measure(truth, position, rotation, np.random.default_rng(0))
    p, r, chi2 = refine_poses(truth, obs, *home)
    assert np.allclose(p, position, atol=1e-4)
    assert np.median(chi2) < 10


# --- the pieces, each against a dense computation of the full joint problem ---------------


def _perturbed_problem(truth, nominal, poses, n, loss, prior=None, free=FREE):
    """A joint problem away from its solution: nominal geometry, true poses moved a little."""
    position, rotation = poses[0][:n], poses[1][:n]
    obs = measure(truth, position, rotation, np.random.default_rng(20))
    problem = joint.JointProblem(obs, nominal, free, IdentificationOptions(loss=loss, prior=prior))
    rng = np.random.default_rng(21)
    position, rotation = apply_pose_increment(position, rotation, rng.normal(0, 1e-3, (n, 6)))
    theta = nominal.to_vector()[free]
    here = problem.anneal(theta, problem.evaluate(theta, position, rotation))
    return problem, theta, position, rotation, here


def _dense_system(problem, theta, position, rotation, here):
    """J (8N [+ prior rows], n_f + 6N) and r of the joint problem, dense, from the model's
    dense Jacobians (:func:`predict`), with the rows scaled for the robust loss as the solver
    scales them."""
    pred, res = predict(problem.geometry(theta), position, rotation), here.residuals
    n, nf = res.shape[0], len(theta)
    row = lm.scale_for_robust_loss(problem.options.loss, problem.threshold, res)
    sw = row / problem.sigmas
    jac = np.zeros((8 * n, nf + 6 * n))
    for k in range(n):
        jac[8 * k : 8 * k + 8, :nf] = pred.geometry[k][:, problem.free] * sw[k][:, None]
        jac[8 * k : 8 * k + 8, nf + 6 * k : nf + 6 * k + 6] = pred.pose[k] * sw[k][:, None]
    r = (res * row).ravel()
    idx = problem.prior_index
    if idx.size:
        prior_rows = np.zeros((idx.size, nf + 6 * n))
        prior_rows[np.arange(idx.size), idx] = 1.0 / problem.prior_sigma
        jac = np.vstack([jac, prior_rows])
        r = np.concatenate([r, problem.prior_residuals(theta)])
    return jac, r


@pytest.mark.parametrize("errors", [False, True], ids=["ideal", "bias-and-scale"])
def test_the_sparse_model_point_is_predict(truth, poses, errors):
    geometry = with_errors(truth, gamma=0.03)
    if errors:
        geometry = with_errors(geometry, bias=[3e-4, -2e-4], scale=[1.0003, 0.9998])
    dense = predict(geometry, *poses)
    sparse = model_point(geometry, *poses)
    assert np.array_equal(sparse.values, dense.values) and np.array_equal(sparse.pose, dense.pose)
    rebuilt = np.zeros_like(dense.geometry)
    for m in range(8):
        for k, p in enumerate(jacobian_params(SIX_CABLES)[m]):
            if p >= 0:
                rebuilt[:, m, p] = sparse.geometry[:, m, k]
            else:
                assert np.all(sparse.geometry[:, m, k] == 0)
    assert np.array_equal(rebuilt, dense.geometry)  # nothing outside the sparse layout


@pytest.mark.parametrize(
    "loss, free",
    [
        ("linear", FREE),
        ("cauchy", FREE),
        ("linear", np.r_[0:12, 30:36, 40]),
        ("linear", np.r_[0:12, 30:36, 40, 44, 45]),
        ("linear", np.arange(N_PARAMS)),
    ],
    ids=["linear", "cauchy", "subset-without-gamma", "subset-with-bias2-scale1", "all-47"],
)
def test_normal_equations_are_those_of_the_dense_jacobian(truth, nominal, poses, loss, free):
    prior = Prior(nominal, np.where(np.arange(N_PARAMS) % 5 == 0, 0.01, np.inf))
    problem, theta, position, rotation, here = _perturbed_problem(truth, nominal, poses, 8, loss, prior, free)
    if loss == "cauchy":
        assert problem.threshold > problem.options.loss_scale  # annealed: the weights matter
        assert np.ptp(lm.scale_for_robust_loss(loss, problem.threshold, here.residuals)) > 0.1
    ne = problem.normal_equations(theta, position, rotation, here)
    jac, r = _dense_system(problem, theta, position, rotation, here)
    h, grad = jac.T @ jac, jac.T @ r
    nf, n = len(theta), len(position)
    scale = np.abs(h).max()
    assert np.allclose(ne.u, h[:nf, :nf], rtol=1e-10, atol=1e-12 * scale)
    assert np.allclose(ne.g, grad[:nf], rtol=1e-10, atol=1e-12 * np.abs(grad).max())
    for k in range(n):
        cols = slice(nf + 6 * k, nf + 6 * k + 6)
        assert np.allclose(ne.v[k], h[cols, cols], rtol=1e-10, atol=1e-12 * scale)
        assert np.allclose(ne.w[k], h[:nf, cols], rtol=1e-10, atol=1e-12 * scale)
        assert np.allclose(ne.gp[k], grad[cols], rtol=1e-10, atol=1e-12 * np.abs(grad).max())
    assert np.all(h[nf : nf + 6, nf + 6 :] == 0)  # poses do not couple to each other


@pytest.mark.parametrize("loss", ["linear", "cauchy"])
@pytest.mark.parametrize("damping", [1e-2, 1e-5])
def test_damped_step_solves_the_damped_joint_normal_equations(truth, nominal, poses, loss, damping):
    problem, theta, position, rotation, here = _perturbed_problem(truth, nominal, poses, 24, loss)
    ne = problem.normal_equations(theta, position, rotation, here)
    step = lm.damped_step(ne, damping)
    jac, r = _dense_system(problem, theta, position, rotation, here)
    h, grad = jac.T @ jac, jac.T @ r
    nf = len(theta)
    diag = np.diag(h)
    ridge = np.concatenate([lm.GEOMETRY_RIDGE * (1 + diag[:nf]), np.full(len(diag) - nf, lm.POSE_RIDGE)])
    damped = h + np.diag(damping * diag + ridge)
    # The dense solve, column-scaled so that metres and radians do not spoil its accuracy.
    s = 1.0 / np.sqrt(np.diag(damped))
    dense = -s * np.linalg.solve(damped * np.outer(s, s), s * grad)
    ours = np.concatenate([step.d_theta, step.d_pose.ravel()])
    assert np.allclose(ours, dense, rtol=1e-7, atol=1e-9 * np.abs(dense).max())
    assert np.linalg.norm(damped @ ours + grad) < 1e-9 * np.linalg.norm(grad)
    # ... and it promises the decrease of the linearized cost it was solved from.
    model = 0.5 * (r @ r - np.sum((r + jac @ ours) ** 2))
    assert step.predicted == pytest.approx(model, rel=1e-7)
    assert step.predicted > 0
    # The damped reduced matrix is the dense one's Schur complement over the poses.
    schur = damped[:nf, :nf] - damped[:nf, nf:] @ np.linalg.solve(damped[nf:, nf:], damped[nf:, :nf])
    assert np.allclose(step.schur, schur, rtol=1e-8, atol=1e-10 * np.abs(schur).max())
    sigma = np.sqrt(np.diag(np.linalg.inv(schur)))
    assert lm.step_in_sigmas(step) == pytest.approx(np.max(np.abs(step.d_theta) / sigma), rel=1e-6)


def test_the_undamped_step_solves_the_gauss_newton_equations(truth, nominal, poses):
    problem, theta, position, rotation, here = _perturbed_problem(truth, nominal, poses, 24, "linear")
    ne = problem.normal_equations(theta, position, rotation, here)
    step = lm.damped_step(ne, 0.0)
    jac, r = _dense_system(problem, theta, position, rotation, here)
    ours = np.concatenate([step.d_theta, step.d_pose.ravel()])
    # Gauss-Newton: J^T (r + J d) = 0 (up to the ridges), the least-squares solution.
    assert np.linalg.norm(jac.T @ (r + jac @ ours)) < 1e-7 * np.linalg.norm(jac.T @ r)
    dense = np.linalg.lstsq(jac, -r, rcond=None)[0]
    assert np.allclose(ours, dense, rtol=1e-5, atol=1e-6 * np.abs(dense).max())


def test_a_singular_pose_block_raises(truth, nominal, poses):
    problem, theta, position, rotation, here = _perturbed_problem(truth, nominal, poses, 24, "linear")
    ne = problem.normal_equations(theta, position, rotation, here)
    v = ne.v.copy()
    v[3] = -np.eye(6)  # not positive definite: no step can be solved
    with pytest.raises(np.linalg.LinAlgError):
        lm.damped_step(ne._replace(v=v), 1e-3)


def _solution(truth, nominal, home, simulate, n=30, seed=22, **options):
    obs, _, _ = simulate(truth, n, seed)
    result = identify(obs, nominal, home=home, options=IdentificationOptions(loss="linear", **options))
    assert result.success, result.message
    problem = joint.JointProblem(obs, nominal, FREE, IdentificationOptions(loss="linear", **options))
    theta = result.geometry.to_vector()[FREE]
    here = problem.evaluate(theta, result.position, result.rotation)
    return result, problem, theta, here


def test_covariance_is_the_marginal_of_the_dense_inverse(truth, nominal, home, simulate):
    result, problem, theta, here = _solution(truth, nominal, home, simulate)
    ne = problem.normal_equations(theta, result.position, result.rotation, here)
    info = lm.reduced_information(ne.u, ne.v, ne.w)
    uncertainty = lm.covariance_at_solution(info, problem.prior_information(), 1e6)
    jac, _ = _dense_system(problem, theta, result.position, result.rotation, here)
    h = jac.T @ jac
    s = 1.0 / np.sqrt(np.diag(h))
    marginal = (s[:, None] * np.linalg.inv(h * np.outer(s, s)) * s)[: len(theta), : len(theta)]
    assert np.allclose(uncertainty.covariance, marginal, rtol=1e-6, atol=1e-8 * np.abs(marginal).max())
    assert np.allclose(result.std[FREE], np.sqrt(np.diag(marginal)), rtol=1e-6)
    assert uncertainty.n_eff == len(FREE) and uncertainty.identifiable
    assert uncertainty.condition == pytest.approx(result.condition_number)


def test_with_a_prior_the_data_determine_fewer_parameters(truth, nominal, home, simulate):
    prior = Prior(truth, np.full(N_PARAMS, 1e-4))  # as certain as the data: both count
    result, problem, theta, here = _solution(truth, nominal, home, simulate, prior=prior)
    ne = problem.normal_equations(theta, result.position, result.rotation, here)
    info = lm.reduced_information(ne.u, ne.v, ne.w)
    prior_info = problem.prior_information()
    uncertainty = lm.covariance_at_solution(info, prior_info, 1e6)
    assert np.allclose(
        uncertainty.covariance, np.linalg.inv(info), rtol=1e-6, atol=1e-8 * np.abs(uncertainty.covariance).max()
    )
    data_info = info - np.diag(prior_info)
    assert uncertainty.n_eff == pytest.approx(np.trace(uncertainty.covariance @ data_info), rel=1e-8)
    assert 0 < uncertainty.n_eff < len(FREE) - 1
    assert result.dof == pytest.approx(lm.degrees_of_freedom(30, uncertainty.n_eff))
    assert uncertainty.total_condition < uncertainty.condition  # the prior helps


def test_a_singular_information_has_no_covariance():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(50, 5))
    a[:, 4] = a[:, 0] - 2 * a[:, 1]  # a combination of parameters the data cannot see
    uncertainty = lm.covariance_at_solution(a.T @ a, np.zeros(5), 1e6)
    assert not uncertainty.identifiable and np.all(np.isinf(uncertainty.std))
    assert uncertainty.condition > 1e6


# --- termination tests --------------------------------------------------------------------


def test_check_termination_on_constructed_inputs():
    assert lm.check_termination(1e-3, 1.0, 1e-10, 1e-4) == (None, "")
    status, message = lm.check_termination(1e-12, 1.0, 1e-10, 1e-4)
    assert status is Status.CONVERGED and "ftol" in message
    status, message = lm.check_termination(1e-3, 1e-6, 1e-10, 1e-4)
    assert status is Status.CONVERGED and "xtol_sigma" in message


def test_gradient_test_is_scale_free_and_exact_at_zero():
    rng = np.random.default_rng(1)
    u = np.eye(3) * 4.0
    v = np.tile(np.eye(6), (2, 1, 1))
    ne = lm.NormalEquations(u, np.zeros(3), v, rng.normal(size=(2, 3, 6)), np.zeros((2, 6)))
    assert lm.check_gradient(ne, 1.0, 1e-10)[0] is Status.CONVERGED
    ne = ne._replace(g=np.array([0.0, 2.0, 0.0]))  # |J_1 . r| = 2 with |J_1| = 2: cosine 1 / |r|
    assert lm.scaled_gradient(ne, 2.0) == pytest.approx(0.5)
    assert lm.scaled_gradient(ne._replace(u=u * 100, g=ne.g * 10), 2.0) == pytest.approx(0.5)  # scale free
    assert lm.check_gradient(ne, 2.0, 1e-10) == (None, "")


def test_predicted_decrease_and_no_descent_judge_a_minimum_from_a_stall(truth, nominal, home, poses, simulate):
    result, problem, theta, here = _solution(truth, nominal, home, simulate)
    at_min = problem.normal_equations(theta, result.position, result.rotation, here)
    step = lm.damped_step(at_min, 1e-3)
    assert lm.check_predicted_decrease(at_min, step, here.cost, 1e-10)[0] is Status.CONVERGED
    assert lm.judge_no_descent(at_min, here.cost)[0] is Status.CONVERGED
    problem, theta, position, rotation, far = _perturbed_problem(truth, nominal, poses, 24, "linear")
    away = problem.normal_equations(theta, position, rotation, far)
    assert lm.check_predicted_decrease(away, lm.damped_step(away, 1e-3), far.cost, 1e-10) == (None, "")
    # A heavily damped step promises almost nothing, but the Gauss-Newton step does.
    timid = lm.damped_step(away, 1e14)
    assert timid.predicted < 1e-10 * far.cost
    assert lm.check_predicted_decrease(away, timid, far.cost, 1e-10) == (None, "")
    status, message = lm.judge_no_descent(away, far.cost)
    assert status is Status.STALLED and "predicted" in message


# --- the robust loss ----------------------------------------------------------------------


def test_loss_functions_and_their_weights():
    r = np.linspace(-20, 20, 401)
    rho, w = lm.loss_function("linear", 3.0, r)
    assert np.array_equal(rho, r**2) and np.all(w == 1)
    for loss in ("huber", "cauchy"):
        rho, w = lm.loss_function(loss, 3.0, r)
        inside = np.abs(r) < 0.5
        assert np.allclose(rho[inside], r[inside] ** 2, rtol=0.02)  # quadratic near zero
        s, ds = r**2, 1e-6
        slope = (
            lm.loss_function(loss, 3.0, np.sqrt(s + ds))[0]
            - lm.loss_function(loss, 3.0, np.sqrt(np.maximum(s - ds, 0)))[0]
        ) / (np.sqrt(s + ds) ** 2 - np.sqrt(np.maximum(s - ds, 0)) ** 2)
        assert np.allclose(w, slope, rtol=1e-5, atol=1e-9)  # the weight is d rho / d s
        assert np.all(np.diff(rho[r >= 0]) > 0)
    assert lm.loss_function("huber", 3.0, np.array([30.0]))[0][0] == pytest.approx(2 * 3 * 30 - 9)  # linear growth
    assert lm.loss_function("cauchy", 3.0, np.array([30.0]))[0][0] == pytest.approx(9 * np.log(101))


@pytest.mark.parametrize("loss", ["linear", "huber", "cauchy"])
def test_scale_for_robust_loss_gives_the_gradient_of_the_robust_cost(loss):
    rng = np.random.default_rng(2)
    jac, b = rng.normal(size=(40, 3)), rng.normal(0, 4, 40)
    b[:4] += 40.0  # outliers
    x = rng.normal(size=3)

    def cost(x):
        return 0.5 * np.sum(lm.loss_function(loss, 3.0, jac @ x - b)[0])

    r = jac @ x - b
    c = lm.scale_for_robust_loss(loss, 3.0, r)
    gradient = (c[:, None] * jac).T @ (c * r)
    numeric = central_differences(cost, x, 1e-6)
    assert np.allclose(gradient, numeric, rtol=1e-6)


def test_robust_threshold_anneals_down_to_loss_scale():
    rng = np.random.default_rng(3)
    small = rng.normal(0, 0.5, 1000)  # fitted residuals: the poses absorb part of the noise
    assert lm.robust_threshold("cauchy", 3.0, small) == 3.0
    large = rng.normal(0, 100.0, 1000)
    assert lm.robust_threshold("cauchy", 3.0, large) == pytest.approx(3 * 1.4826 * np.median(np.abs(large)))
    assert lm.robust_threshold("cauchy", 3.0, large) == pytest.approx(300, rel=0.1)  # three robust sigmas
    assert lm.robust_threshold("linear", 3.0, large) == 3.0


# --- bad input and failures -------------------------------------------------------------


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
        Prior(nominal, np.zeros(N_PARAMS))


def test_a_model_at_the_start_is_one_at_the_given_poses(truth, nominal, home, simulate):
    obs, position, rotation = simulate(truth, 30, 9)
    model = model_point(nominal, position, rotation)
    with pytest.raises(InputError, match="model0"):
        identify(obs, nominal, home=home, model0=model)
    with pytest.raises(InputError, match="model0"):
        identify(obs.subset(np.arange(25)), nominal, position0=position[:25], rotation0=rotation[:25], model0=model)


@pytest.mark.parametrize("loss", ["linear", "cauchy"])
def test_a_refit_from_its_own_solution_starts_where_the_fit_ended(truth, nominal, home, simulate, loss):
    """A refit with rescaled noise from a fit's own solution, started at the fit's damping
    with its poses taken as they are, reaches the minimum the cold-damped refit reaches (both
    stop within xtol_sigma of it), in fewer iterations."""
    obs, _, _ = simulate(truth, 60, 5)
    options = IdentificationOptions(loss=loss)
    fit = identify(obs, nominal, home=home, options=options)
    assert fit.success and 0.0 < fit.damping < lm.INITIAL_DAMPING
    rescaled = obs.rescaled(np.concatenate([np.ones(6), [2.0, 2.0]]))
    again = dict(free_indices=fit.free_indices, position0=fit.position, rotation0=fit.rotation, options=options)
    cold = identify(rescaled, fit.geometry, model0=fit.model, **again)
    warm = identify(rescaled, fit.geometry, model0=fit.model, damping0=fit.damping, poses_solved=True, **again)
    assert cold.success and warm.success
    free = fit.free_indices
    moved = (warm.geometry.to_vector() - cold.geometry.to_vector())[free] / cold.std[free]
    assert np.max(np.abs(moved)) < 2e-3
    assert warm.iterations < cold.iterations
    with pytest.raises(InputError, match="poses_solved"):
        identify(obs, nominal, home=home, poses_solved=True)


def test_identical_poses_are_not_identifiable(truth, nominal, home, simulate):
    obs, position, rotation = simulate(truth, 1, 10)
    same = np.repeat(np.arange(1), 40)
    result = identify(obs.subset(same), nominal, home=home)
    assert result.status is Status.NOT_IDENTIFIABLE, result.message
    assert "not identifiable" in result.message
    assert np.all(np.isinf(result.std[result.free_indices]))


def test_estimating_a_gauge_parameter_is_reported(truth, nominal, home, simulate):
    obs, _, _ = simulate(truth, 60, 11)
    # Freeing b1.z as well leaves B's vertical translation free: not identifiable.
    free = np.append(FrameConvention().free_indices, 20)
    result = identify(obs, nominal, home=home, free_indices=free)
    assert result.status is Status.NOT_IDENTIFIABLE
    assert "not identifiable" in result.message


def test_unexplainable_measurements_are_a_poor_fit(truth, nominal, home, simulate):
    obs, _, _ = simulate(truth, 60, 12)
    rng = np.random.default_rng(0)
    scrambled = observations(obs.readings[rng.permutation(60)], tilts_of(obs), obs.sigma_readings, sigma_tilts_of(obs))
    # Without the inclinometer errors free, the fit converges to nonsense (gamma at its bound).
    result = identify(scrambled, nominal, home=home, free_indices=FREE[:-4])
    assert result.status is Status.POOR_FIT, result.message
    assert result.chi2_dof > 10
    # With them free, the scales wander off too (1.7) and the budget runs out first: either
    # way no success.
    result = identify(scrambled, nominal, home=home)
    assert result.status in (Status.POOR_FIT, Status.MAX_ITERATIONS) and not result.success, result.message
    assert result.chi2_dof > 10


def test_a_refit_starts_no_more_damped_than_a_cold_start(truth, nominal, home, simulate):
    """A refit handed a damping far above the cold start's (a fit's final damping holds the
    raises of its last rejected steps) reaches the cold-damped refit's minimum, where started
    at that damping it would stop at once short of it; a damping that is not a positive
    number is refused."""
    obs, _, _ = simulate(truth, 60, 5)
    fit = identify(obs, nominal, home=home)
    rescaled = obs.rescaled(np.concatenate([np.ones(6), [3.0, 3.0]]))
    again = dict(free_indices=fit.free_indices, position0=fit.position, rotation0=fit.rotation, poses_solved=True)
    cold = identify(rescaled, fit.geometry, **again)
    free = fit.free_indices
    for damping in (1e5, 1e20):
        damped = identify(rescaled, fit.geometry, damping0=damping, **again)
        assert damped.success
        moved = (damped.geometry.to_vector() - cold.geometry.to_vector())[free] / cold.std[free]
        assert np.max(np.abs(moved)) < 2e-3
    for damping in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(InputError, match="damping0"):
            identify(rescaled, fit.geometry, damping0=damping, **again)


def test_outliers_of_the_data_are_not_taken_for_trapped_poses(truth, nominal, home, simulate, monkeypatch):
    """A cold robust fit with five outlier poses (tilts read while the platform swung): the
    recovery of trapped poses solves them again from their neighbours, finds their cost the
    data's, and leaves the fit as it was, to the bit; a fit out of iterations is left as it
    is, within its budget."""
    import cable_calibration.estimation.trapped_poses as trapped_poses

    obs, _, _ = simulate(truth, 100, 5)
    tilt = tilts_of(obs).copy()
    tilt[:5, 0] += np.deg2rad(0.5)
    bad = observations(obs.readings, tilt, obs.sigma_readings, sigma_tilts_of(obs))
    options = IdentificationOptions(loss="cauchy")
    fit = identify(bad, nominal, home=home, options=options)
    assert np.all(np.max(np.abs(fit.residuals[:5]), axis=1) > trapped_poses.TRAPPED_SIGMA)  # suspects
    monkeypatch.setattr(trapped_poses, "TRAPPED_SIGMA", np.inf)  # no pose is a suspect
    plain = identify(bad, nominal, home=home, options=options)
    np.testing.assert_array_equal(fit.geometry.to_vector(), plain.geometry.to_vector())
    assert fit.iterations == plain.iterations
    monkeypatch.undo()
    short = identify(bad, nominal, home=home, options=IdentificationOptions(loss="cauchy", max_iterations=6))
    assert short.status is Status.MAX_ITERATIONS and short.iterations == 6


def test_iteration_budget_is_reported(truth, nominal, home, simulate):
    obs, _, _ = simulate(truth, 60, 13)
    result = identify(obs, nominal, home=home, options=IdentificationOptions(max_iterations=2))
    assert result.status is Status.MAX_ITERATIONS
    assert result.iterations == 2 and "2 iterations" in result.message


def test_nan_observations_are_a_numerical_error(truth, nominal, home, simulate):
    obs, _, _ = simulate(truth, 30, 14)
    values = obs.values.copy()
    values[3, 7] = np.nan  # inclinometer 2's tilt
    object.__setattr__(obs, "values", values)  # past the validation Observations does on construction
    result = identify(obs, nominal, home=home)
    assert result.status is Status.NUMERICAL_ERROR and "not finite" in result.message
    assert not result.success


def test_a_nan_jacobian_is_a_numerical_error(truth, nominal, simulate, monkeypatch):
    obs, position, rotation = simulate(truth, 30, 15)
    real = joint.model_point

    def nan_jacobian(*args, **kwargs):
        model = real(*args, **kwargs)
        geometry = model.geometry.copy()
        geometry[0, 1, 0] = np.nan  # d q_2 / d a2.x, a free parameter
        return model._replace(geometry=geometry)

    monkeypatch.setattr(joint, "model_point", nan_jacobian)
    result = identify(
        obs, nominal, position0=position, rotation0=rotation, options=IdentificationOptions(loss="linear")
    )
    assert result.status is Status.NUMERICAL_ERROR and "Jacobian" in result.message
    assert result.iterations == 1


def test_a_wrong_jacobian_stalls(truth, nominal, simulate, monkeypatch):
    # Every step the (sign-flipped) model proposes goes uphill: no step lowers the cost,
    # though the model predicts a decrease.
    obs, position, rotation = simulate(truth, 30, 16)
    real = joint.model_point

    def flipped(*args, **kwargs):
        model = real(*args, **kwargs)
        return model._replace(pose=-model.pose, geometry=-model.geometry)

    monkeypatch.setattr(joint, "model_point", flipped)
    result = identify(
        obs, nominal, position0=position, rotation0=rotation, options=IdentificationOptions(loss="linear")
    )
    assert result.status is Status.STALLED, result.message
    assert "no step lowers the cost" in result.message and result.iterations == 1


def test_the_batched_pose_elimination_is_the_per_pose_formula():
    """The Schur complement over the pose blocks and the damped step, batched over the
    stacked (N, 6, 6) blocks, against the formula written pose by pose."""
    rng = np.random.default_rng(3)
    n, nf = 25, 11
    rows = rng.normal(size=(n, 9, 6 + nf))  # each pose's Jacobian rows: its 6 pose columns, then theta's
    u = np.einsum("nki,nkj->ij", rows[:, :, 6:], rows[:, :, 6:]) + np.eye(nf)
    v = rows[:, :, :6].transpose(0, 2, 1) @ rows[:, :, :6]
    w = (rows[:, :, :6].transpose(0, 2, 1) @ rows[:, :, 6:]).transpose(0, 2, 1)  # (N, n_f, 6)
    g, gp = rng.normal(size=nf), rng.normal(size=(n, 6))
    pose_diag = rng.uniform(0.1, 1.0, size=(n, 6))
    complement, g_poses, *_ = lm._eliminate_poses(u, v, w, gp, pose_diag)
    expected, expected_g = u.copy(), np.zeros(nf)
    for k in range(n):
        damped_inv = np.linalg.inv(v[k] + np.diag(pose_diag[k]))
        expected -= w[k] @ damped_inv @ w[k].T
        expected_g += w[k] @ damped_inv @ gp[k]
    np.testing.assert_allclose(complement, expected, rtol=0, atol=1e-10 * np.max(np.abs(expected)))
    np.testing.assert_allclose(g_poses, expected_g, rtol=0, atol=1e-10 * np.max(np.abs(expected_g)))
    damping = 1e-2
    step = lm.damped_step(lm.NormalEquations(u, g, v, w, gp), damping)
    dv = np.einsum("nii->ni", v)
    for k in range(n):
        damped = v[k] + np.diag(damping * dv[k] + lm.POSE_RIDGE)
        d_pose = -np.linalg.solve(damped, gp[k] + w[k].T @ step.d_theta)
        np.testing.assert_allclose(step.d_pose[k], d_pose, rtol=0, atol=1e-10 * np.max(np.abs(d_pose)))
