"""Maximum-likelihood identification of the geometry, with the poses as unknowns.

Unknowns: the free geometry parameters theta (all but the 7 a frame convention fixes: 40 for
the paper's six cables, 36 geometric ones and the inclinometers' zero biases and scale
factors; metres, radians, dimensionless) and one pose per observation (6 each: position of
B in A, metres, and rotation B to A). Residuals per pose: the m encoder readings and the two
tilts, prediction minus measurement, each divided by its standard deviation (the sparse
measurement model of :mod:`~cable_calibration.model.sparse_model`); optionally a Gaussian
prior on theta around a nominal geometry. Minimizing their sum of squares is the maximum-likelihood
estimate; a robust loss (Huber, Cauchy) bounds the pull of outlier poses.

Each pose couples only to theta, so the Gauss-Newton normal matrix is block-arrow shaped and
a Levenberg-Marquardt step reduces, through the Schur complement over the 6 x 6 pose blocks,
to a system in theta alone; the cost of an iteration grows linearly with the number of poses.
The undamped Schur complement at the solution is the information matrix of theta with the
poses marginalized; its inverse is the parameter covariance. The linear algebra, the
termination tests, the robust loss and the covariance are the pieces of :mod:`.lm`;
:func:`identify` strings them together.
"""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

import numpy as np

from ..errors import InputError, InsufficientDataError
from ..model.geometry import FrameConvention, Geometry, Layout
from ..model.measurement import Observations
from ..model.pose_refinement import refine_poses
from ..model.pose_solver import apply_pose_increment
from ..model.sparse_model import ModelPoint
from .blas_threads import on_one_thread
from .joint_problem import Evaluation, JointProblem
from .identification_types import IdentificationOptions, IdentificationResult, Prior
from .trapped_poses import freed_poses
from .lm import (
    DAMPING_DECREASE,
    DAMPING_INCREASE,
    INITIAL_DAMPING,
    LOSSES,
    MAX_TRIES,
    MIN_DAMPING,
    NormalEquations,
    Status,
    Step,
    check_gradient,
    check_predicted_decrease,
    check_termination,
    covariance_at_solution,
    damped_step,
    degrees_of_freedom,
    judge_no_descent,
    reduced_information,
    step_in_sigmas,
)

__all__ = [
    "LOSSES",
    "IdentificationOptions",
    "IdentificationResult",
    "Prior",
    "Status",
    "identify",
    "reduced_information",
]

# The starting poses: each pose fitted to its observation with the start geometry fixed. The
# fit need not be tight (the joint iteration refines the poses with the geometry): a pose
# stops once a step lowers its chi-square by less than this fraction, or after this many steps.
START_POSE_RTOL = 1e-4
START_POSE_ITERATIONS = 50


def _validate(obs: Observations, free: np.ndarray, options: IdentificationOptions) -> None:
    n_free = len(free)
    n_prior = 0 if options.prior is None else int(np.sum(np.isfinite(options.prior.sigma[free])))
    # Each pose brings R measurements (m + 2 with two inclinometers) and 6 unknowns.
    net = obs.sensors.net_equations
    if net <= 0:
        raise InsufficientDataError(
            f"each rest pose gives {obs.sensors.rows} readings ({obs.sensors.describe()}) for its 6 unknowns: "
            "nothing is left to identify the geometry with"
        )
    if net * len(obs) + n_prior < n_free:
        raise InsufficientDataError(
            f"{len(obs)} poses give {net * len(obs)} net equations for {n_free} free parameters: "
            f"at least {int(np.ceil((n_free - n_prior) / net))} poses are needed (without a prior on the geometry)"
        )


def _free_indices(convention: FrameConvention, free_indices, layout: Layout) -> np.ndarray:
    if free_indices is None:
        return convention.free(layout)
    free = np.unique(np.asarray(free_indices, dtype=int))
    if free.size == 0 or free.min() < 0 or free.max() >= layout.n_params:
        raise InputError(
            f"free_indices must be indices 0..{layout.n_params - 1}, got {np.asarray(free_indices).tolist()}"
        )
    return free


def _initial_poses(n, position0, rotation0, home):
    """The poses to start from and whether the caller gave them (a warm start)."""
    if position0 is not None and rotation0 is not None:
        position0 = np.asarray(position0, dtype=float)
        rotation0 = np.asarray(rotation0, dtype=float)
        if position0.shape not in ((3,), (n, 3)) or rotation0.shape not in ((3, 3), (n, 3, 3)):
            raise InputError(
                f"initial poses must have shapes ({n}, 3) and ({n}, 3, 3), got {position0.shape} and {rotation0.shape}"
            )
        return position0, rotation0, True
    if home is None:
        raise InputError("identify needs initial poses (position0, rotation0) or a home pose")
    return home[0], home[1], False


def _rows(keep: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per pose (first axis), ``a`` where ``keep`` else ``b``."""
    return np.where(keep.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)


def _starting_point(
    problem: JointProblem, theta, start: Geometry, obs: Observations, p0, r0, warm: bool, model0, solved: bool
):
    """Poses and evaluation to start the joint iteration from: the given poses as they are
    if ``solved`` (they are a solution's at ``start``), else each fitted to its observation
    with the start geometry held fixed (:func:`refine_poses`, loosely). That fit is plain
    least squares: under a robust loss it moves a pose off the robust optimum that a
    previous solution found for it, and the joint iteration would then spend iterations
    bringing it back. So on a warm start a given pose is kept wherever it scores lower under
    the robust cost at ``loss_scale``; ``model0``, if not None, is the measurement model at
    the given poses (not evaluated again).
    """
    n = len(obs)
    if solved:
        p0, r0 = np.array(np.broadcast_to(p0, (n, 3))), np.array(np.broadcast_to(r0, (n, 3, 3)))  # the caller's, copied
        return p0, r0, problem.evaluate(theta, p0, r0) if model0 is None else problem.evaluation_of(theta, model0)
    position, rotation, _ = refine_poses(
        start, obs, p0, r0, rtol=START_POSE_RTOL, max_iterations=START_POSE_ITERATIONS, model0=model0
    )
    evaluation = problem.evaluate(theta, position, rotation)
    if warm and problem.options.loss != "linear":
        p0 = np.broadcast_to(p0, (n, 3))
        r0 = np.broadcast_to(r0, (n, 3, 3))
        given = problem.evaluate(theta, p0, r0) if model0 is None else problem.evaluation_of(theta, model0)
        keep = np.sum(problem.robust_cost(given.residuals), axis=1) < np.sum(
            problem.robust_cost(evaluation.residuals), axis=1
        )
        if np.any(keep):
            position, rotation = _rows(keep, p0, position), _rows(keep, r0, rotation)
            a, b = given.model, evaluation.model
            model = ModelPoint(*(_rows(keep, x, y) for x, y in zip(a, b)))
            r = _rows(keep, given.residuals, evaluation.residuals)
            evaluation = Evaluation(problem.cost(theta, r), r, model)
    return position, rotation, evaluation


class _Accepted(NamedTuple):
    """A step that lowered the cost, and the point it leads to."""

    step: Step
    theta: np.ndarray
    position: np.ndarray
    rotation: np.ndarray
    evaluation: Evaluation


def _lower_the_cost(
    problem: JointProblem,
    theta,
    position,
    rotation,
    here: Evaluation,
    normal: NormalEquations,
    damping: float,
    may_stop: bool,
):
    """Damped steps from ``here`` until one lowers the cost, the damping multiplied by
    :data:`lm.DAMPING_INCREASE` after each that does not (singular, out of the model's
    domain, or uphill). Returns (the accepted step or None, the damping, a final status or
    None, its message). After a failed first try, if ``may_stop``, the run ends as converged
    when even the Gauss-Newton step promises less than ``ftol`` (:func:`lm.check_predicted_decrease`);
    after :data:`lm.MAX_TRIES` failures, :func:`lm.judge_no_descent` decides."""
    for attempt in range(MAX_TRIES):
        step = None
        try:
            step = damped_step(normal, damping)
            trial_position, trial_rotation = apply_pose_increment(position, rotation, step.d_pose)
            trial = problem.evaluate(theta + step.d_theta, trial_position, trial_rotation)
            if np.isfinite(trial.cost) and trial.cost < here.cost:
                return _Accepted(step, theta + step.d_theta, trial_position, trial_rotation, trial), damping, None, ""
        except (np.linalg.LinAlgError, ValueError):  # singular blocks, or a step out of the model's domain
            pass
        if attempt == 0 and step is not None and may_stop:
            # At a minimum no step can pay: damping it MAX_TRIES times would only prove it at length.
            status, message = check_predicted_decrease(normal, step, here.cost, problem.options.ftol)
            if status is not None:
                return None, damping, status, message
        damping *= DAMPING_INCREASE
    return (None, damping) + judge_no_descent(normal, here.cost)


@on_one_thread  # small problems: a threaded BLAS costs many times the work (.blas_threads)
def identify(
    obs: Observations,
    start: Geometry,
    *,
    convention: FrameConvention = FrameConvention(),
    free_indices=None,
    position0: np.ndarray | None = None,
    rotation0: np.ndarray | None = None,
    home: tuple[np.ndarray, np.ndarray] | None = None,
    options: IdentificationOptions = IdentificationOptions(),
    model0: ModelPoint | None = None,
    damping0: float = INITIAL_DAMPING,
    poses_solved: bool = False,
) -> IdentificationResult:
    """Maximum-likelihood geometry from rest-pose observations (see the module docstring).

    ``start``: the geometry to start from (nominal, or the current estimate for a warm
    start); parameters not free keep its values. ``convention`` gives the free set
    (:meth:`FrameConvention.free` of ``start``'s layout: 40 parameters for six cables) unless
    ``free_indices`` names another (e.g. without the inclinometer biases and scales, to hold
    them at ``start``'s values). Poses start from ``position0`` and ``rotation0`` (one per
    observation, e.g. a previous solution; metres, B to A) or from the ``home`` pose (p (3,),
    R (3, 3)); they are first fitted to the observations with ``start`` held fixed. From
    ``home`` under a robust loss, a pose the fit left in a wrong minimum of its own residuals
    is brought in and the fit done again (:func:`_untrapped`).
    ``model0``: the measurement model at ``start`` and the given poses, if at hand (a fit's
    :attr:`~IdentificationResult.model` when refitting it from its own solution, e.g. with
    rescaled noise: the observations' values and stretch the same); it saves one evaluation.
    ``damping0``: the Levenberg-Marquardt damping to start from, at most
    :data:`~.lm.INITIAL_DAMPING` (a larger one starts there); a refit from a fit's own
    solution passes the fit's :attr:`~IdentificationResult.damping`, so that it does not
    spend its first iterations as damped as a start far from the solution needs (each
    accepted step divides the damping by only :data:`~.lm.DAMPING_DECREASE`).
    ``poses_solved``: the given poses are already solved for ``start`` (a fit's own, or
    fitted with ``start`` held fixed): the joint iteration starts from them as they are,
    without fitting each again first.

    Raises :class:`InputError` for malformed arguments and :class:`InsufficientDataError`
    when there are too few poses. A numerical failure does not raise: the result's
    ``status`` and ``message`` say what happened.
    """
    free = _checked(obs, start, convention, free_indices, options)
    p0, r0, warm = _initial_poses(len(obs), position0, rotation0, home)
    if model0 is not None and (not warm or model0.values.shape != obs.values.shape):
        raise InputError("model0 is the model at the given initial poses, one row of readings per observation")
    if poses_solved and not warm:
        raise InputError("poses_solved needs the solved poses as position0 and rotation0")
    if not (np.isfinite(damping0) and damping0 > 0.0):
        raise InputError(f"damping0 must be a positive finite number, got {damping0!r}")
    problem = JointProblem(obs, start, free, options)
    theta = start.to_vector()[free]
    position, rotation, here = _starting_point(problem, theta, start, obs, p0, r0, warm, model0, poses_solved)
    # A fit's final damping may hold the raises of its last rejected steps: a refit starts no
    # more damped than a cold start (a step from a minimum that damped is barely a step, and
    # the refit would stop at once, "converged", short of its own minimum).
    result = _finish(problem, *_iterate(problem, theta, position, rotation, here, min(damping0, INITIAL_DAMPING)))
    if warm or options.loss == "linear" or result.status not in (Status.CONVERGED, Status.POOR_FIT):
        return result  # (a fit that did not converge has large residuals everywhere: nothing to tell apart)
    return _untrapped(result, obs, options)


def _untrapped(result: IdentificationResult, obs: Observations, options) -> IdentificationResult:
    """A cold fit (every pose started at one home pose) under a robust loss, fitted again
    where it left poses in a wrong minimum of their own residuals (:mod:`.trapped_poses`),
    if that lowers the cost. The two fits share ``options.max_iterations`` (none again
    where the first used it up), and the iterations reported are both fits', whichever is
    kept."""
    budget = options.max_iterations - result.iterations
    freed = freed_poses(result, obs, options) if budget >= 1 else None
    if freed is None:
        return result
    again = identify(
        obs,
        result.geometry,
        free_indices=result.free_indices,
        position0=freed[0],
        rotation0=freed[1],
        options=replace(options, max_iterations=budget),
    )
    kept = again if again.cost < result.cost else result
    return replace(kept, iterations=result.iterations + again.iterations)


def _checked(obs: Observations, start: Geometry, convention: FrameConvention, free_indices, options) -> np.ndarray:
    """The free parameters, once the arguments of :func:`identify` are checked (raises
    :class:`InputError` or :class:`InsufficientDataError`)."""
    if not isinstance(obs, Observations):
        raise InputError(f"obs must be an Observations, got {type(obs).__name__}")
    if not isinstance(start, Geometry):
        raise InputError(f"start must be a Geometry, got {type(start).__name__}")
    if obs.n_cables != start.n_cables:
        raise InputError(f"the observations have {obs.n_cables} cables, the geometry {start.n_cables}")
    if obs.sensors.readings_structure != start.sensors.readings_structure:
        raise InputError(
            f"the observations are of {obs.sensors.describe()}, the geometry's sensors {start.sensors.describe()}"
        )
    free = _free_indices(convention, free_indices, start.layout)
    n_params = start.layout.n_params
    if options.prior is not None and options.prior.sigma.shape != (n_params,):
        raise InputError(f"the prior has {options.prior.sigma.size} sigmas, the geometry {n_params} parameters")
    _validate(obs, free, options)
    return free


def _iterate(problem: JointProblem, theta, position, rotation, here: Evaluation, damping: float):
    """The Levenberg-Marquardt iteration from (theta, poses) whose evaluation is ``here``,
    starting at ``damping``, until a termination test (:mod:`.lm`) gives a status. Returns
    the last accepted point, its evaluation, the normal equations there if computed (else
    None), the iterations run, the status and its message, and the damping reached (the
    arguments of :func:`_finish`)."""
    options = problem.options
    normal = None  # the normal equations at ``here``, once computed
    status, message = None, ""
    iterations = 0
    previous_cost = here.cost
    if not np.isfinite(here.cost):
        status, message = Status.NUMERICAL_ERROR, "the cost at the start is not finite"
    while status is None:
        if iterations >= options.max_iterations:
            status = Status.MAX_ITERATIONS
            falling = f"{previous_cost:.6g} -> {here.cost:.6g}"
            message = f"no convergence in {iterations} iterations (cost still falling: {falling})"
            break
        iterations += 1
        here = problem.anneal(theta, here)
        normal = problem.normal_equations(theta, position, rotation, here)
        if not normal.is_finite():
            status, message = Status.NUMERICAL_ERROR, "the Jacobian holds NaN or infinite values"
            break
        status, message = check_gradient(normal, here.cost, options.gtol)
        if status is not None:
            break
        annealing = problem.annealing  # the threshold only moves at the start of an iteration
        accepted, damping, status, message = _lower_the_cost(
            problem, theta, position, rotation, here, normal, damping, not annealing
        )
        if status is not None:
            break
        gain = (here.cost - accepted.evaluation.cost) / here.cost
        previous_cost = here.cost
        theta, position, rotation, here = accepted.theta, accepted.position, accepted.rotation, accepted.evaluation
        normal = None
        damping = max(damping / DAMPING_DECREASE, MIN_DAMPING)
        if annealing:
            continue  # still annealing the robust threshold: not at the final problem yet
        status, message = check_termination(gain, step_in_sigmas(accepted.step), options.ftol, options.xtol_sigma)
    return theta, position, rotation, here, normal, iterations, status, message, damping


def _finish(
    problem: JointProblem, theta, position, rotation, here: Evaluation, normal, iterations, status, message, damping
) -> IdentificationResult:
    """The result at the last accepted point: covariance, degrees of freedom, final status."""
    options, free = problem.options, problem.free
    r = here.residuals
    n = r.shape[0]
    std = np.zeros(problem.template.size)
    condition = np.inf
    n_eff = float(len(free))
    if np.all(np.isfinite(r)) and normal is None:
        normal = problem.normal_equations(theta, position, rotation, here)
    if np.all(np.isfinite(r)) and normal.is_finite():
        info = reduced_information(normal.u, normal.v, normal.w)  # includes the prior
        uncertainty = covariance_at_solution(info, problem.prior_information(), options.singular_condition)
        condition, n_eff = uncertainty.condition, uncertainty.n_eff
        std[free] = uncertainty.std
        if not uncertainty.identifiable and status is Status.CONVERGED:
            status = Status.NOT_IDENTIFIABLE
            message = (
                "the identification Jacobian is rank deficient for these poses (condition "
                f"{uncertainty.total_condition:.3g} > "
                f"{options.singular_condition:.3g}): some free parameters are not identifiable from them"
            )
    elif status is not Status.NUMERICAL_ERROR:
        status, message = Status.NUMERICAL_ERROR, "residuals are not finite at the end"
    dof = degrees_of_freedom(n, n_eff, r.shape[1] - 6)
    chi2_dof = float(np.sum(problem.robust_cost(r)) / dof) if dof > 0.5 else float("nan")
    if status is Status.CONVERGED and np.isfinite(chi2_dof) and chi2_dof > options.max_chi2_dof:
        status = Status.POOR_FIT
        message = (
            f"converged to chi-square per degree of freedom {chi2_dof:.3g} > {options.max_chi2_dof:g}: a wrong "
            "minimum (poor start), a wrong model, or noise set too low"
        )
    return IdentificationResult(
        geometry=problem.geometry(theta),
        std=std,
        free_indices=free,
        cost=float(here.cost),
        chi2_dof=chi2_dof,
        dof=dof,
        residuals=r,
        measured_residuals=r * problem.sigmas,
        position=position,
        rotation=rotation,
        iterations=iterations,
        status=status,
        message=message,
        condition_number=condition,
        model=here.model,
        damping=damping,
    )
