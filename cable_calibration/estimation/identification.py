"""Maximum-likelihood identification of the geometry, with the poses as unknowns.

Unknowns: the free geometry parameters theta (36 under a frame convention) and one pose
per observation (6 each). Residuals per pose: the six encoder readings and the two tilts,
each divided by its standard deviation; optionally a Gaussian prior on theta around a
nominal geometry. Minimizing their sum of squares is the maximum-likelihood estimate.

Each pose couples only to theta, so the Gauss-Newton normal matrix is

    [ U    W ]      U = sum_n Jg_n^T Jg_n (36 x 36), V_n = Jp_n^T Jp_n (6 x 6),
    [ W^T  V ]      W_n = Jg_n^T Jp_n (36 x 6), V block diagonal,

and a Levenberg-Marquardt step reduces, through the Schur complement over the 6 x 6 blocks,
to the 36 x 36 system  (U - sum_n W_n V_n^-1 W_n^T) d_theta = -(g - sum_n W_n V_n^-1 g_n),
after which each pose step is d_n = -V_n^-1 (g_n + W_n^T d_theta). The cost of an
iteration grows linearly with the number of poses. The undamped Schur complement at the
solution is the information matrix of theta with the poses marginalized; its inverse is the
parameter covariance.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError, InsufficientDataError
from ..model.geometry import N_PARAMS, FrameConvention, Geometry
from ..model.measurement import Observations, predict
from .observability import scaled_condition
from ..model.pose_solver import apply_pose_increment, solve_poses
from ..setting import setting

LOSSES = ("linear", "huber", "cauchy")


class Status(str, enum.Enum):
    """How an identification ended. Only ``CONVERGED`` is a usable estimate."""

    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"  # still improving when the iteration budget ran out
    STALLED = "stalled"  # no step lowers the cost, yet the gradient is not small
    POOR_FIT = "poor_fit"  # converged, but the residuals are far above the noise: a wrong minimum or a wrong model
    NOT_IDENTIFIABLE = "not_identifiable"  # the reduced normal matrix is singular for these poses
    NUMERICAL_ERROR = "numerical_error"  # NaN or infinite values appeared


@dataclass(frozen=True)
class Prior:
    """Gaussian prior on the geometry: ``mean`` and per-parameter ``sigma`` (43, metres or
    radians; ``inf`` for no prior on that parameter)."""

    mean: Geometry
    sigma: np.ndarray

    def __post_init__(self) -> None:
        sigma = np.broadcast_to(np.asarray(self.sigma, dtype=float), (N_PARAMS,)).copy()
        if np.any(np.isnan(sigma)) or np.any(sigma <= 0):
            raise InputError("prior standard deviations must be positive (inf for none)")
        object.__setattr__(self, "sigma", sigma)


@dataclass(frozen=True)
class IdentificationOptions:
    """Settings of :func:`identify`.

    ``loss``: 'linear' (plain least squares), 'huber' or 'cauchy', on residuals normalized by
    their standard deviations, with threshold ``loss_scale`` (in standard deviations).
    ``ftol``: stop when an accepted step lowers the cost by less than this fraction.
    ``xtol_sigma``: stop when a step moves no parameter by more than this many of its
    standard deviations (further iterations could not change the estimate materially).
    ``max_chi2_dof``: a converged fit whose chi-square per degree of freedom exceeds this is
    reported as ``POOR_FIT``. ``singular_condition``: the reduced normal matrix (prior
    included) is judged singular above this condition number of the column-scaled
    Jacobian, and the result ``NOT_IDENTIFIABLE`` (a numerical limit, unlike the on-line
    loop's ``acceptance.max_condition``, which judges the data alone). ``first_order``: the
    paper's inclinometer model.
    """

    max_iterations: int = setting(100, "", "Levenberg-Marquardt iteration budget.", low=1)
    ftol: float = 1e-10
    gtol: float = 1e-10
    xtol_sigma: float = 1e-4
    loss: str = setting("cauchy", "", "Residual loss: linear, huber or cauchy.", choices=LOSSES)
    loss_scale: float = setting(3.0, "sigma", "Robust loss threshold, in standard deviations.", low=0.0, low_open=True)
    max_chi2_dof: float = setting(10.0, "", "A fit above this chi-square per degree of freedom is a poor fit.", low=0.0, low_open=True)
    singular_condition: float = 1e6
    first_order: bool = setting(False, "", "Use the paper's first-order inclinometer model.", name="first_order_model")
    prior: Prior | None = None

    def __post_init__(self) -> None:
        if self.loss not in LOSSES:
            raise InputError(f"loss must be one of {LOSSES}, got {self.loss!r}")
        if self.max_iterations < 1 or self.loss_scale <= 0:
            raise InputError("max_iterations must be >= 1 and loss_scale > 0")


@dataclass(frozen=True)
class IdentificationResult:
    """What :func:`identify` found. Arrays over the 43 parameters follow :data:`geometry.PARAM_NAMES`.

    ``std``: standard deviations (0 for fixed parameters). ``covariance``: 43 x 43 (zero rows
    and columns for fixed ones). ``cost``: half the sum of squared normalized residuals (robust
    cost if a robust loss was used). ``residuals``: (N, 8) normalized measurement residuals
    (predicted minus measured, over sigma); ``cable_residuals`` (N, 6, metres) and
    ``tilt_residuals`` (N, 2, radians) the same in physical units. ``condition_number``: of
    the column-scaled identification Jacobian (the square root of that of the reduced normal
    matrix scaled to unit diagonal), as :func:`observability.indices` reports it.
    """

    geometry: Geometry
    start: Geometry
    std: np.ndarray
    covariance: np.ndarray
    free_indices: np.ndarray
    cost: float
    chi2_dof: float
    dof: float
    residuals: np.ndarray
    cable_residuals: np.ndarray
    tilt_residuals: np.ndarray
    position: np.ndarray
    rotation: np.ndarray
    iterations: int
    status: Status
    message: str
    condition_number: float
    history: tuple[float, ...] = field(default=())

    @property
    def success(self) -> bool:
        return self.status is Status.CONVERGED

    @property
    def n_poses(self) -> int:
        return self.residuals.shape[0]


def _loss_weights(loss: str, scale: float, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-residual robust cost rho(r^2) (so that rho = r^2 for 'linear') and IRLS weight."""
    s = r**2
    if loss == "linear":
        return s, np.ones_like(r)
    k2 = scale**2
    if loss == "huber":
        inside = s <= k2
        absr = np.sqrt(s)
        rho = np.where(inside, s, 2.0 * scale * absr - k2)
        weight = np.where(inside, 1.0, scale / np.maximum(absr, 1e-300))
        return rho, weight
    rho = k2 * np.log1p(s / k2)  # cauchy
    return rho, 1.0 / (1.0 + s / k2)


class _Problem:
    """Residuals and Jacobians of the joint problem for one set of observations."""

    def __init__(self, obs: Observations, start: Geometry, free: np.ndarray, options: IdentificationOptions):
        self.values = obs.values
        self.sigmas = obs.sigmas
        self.template = start.to_vector()
        self.free = free
        self.options = options
        self.scale = options.loss_scale
        prior = options.prior
        if prior is not None:
            sig = prior.sigma[free]
            self.prior_mask = np.isfinite(sig)
            self.prior_mean = prior.mean.to_vector()[free][self.prior_mask]
            self.prior_sigma = sig[self.prior_mask]
        else:
            self.prior_mask = np.zeros(len(free), dtype=bool)
            self.prior_mean = self.prior_sigma = np.zeros(0)

    def update_scale(self, r: np.ndarray) -> None:
        """Anneal the robust threshold: never below ``loss_scale``, but at least three robust
        standard deviations of the current residuals. Far from the solution (a nominal start)
        every residual is large and none should count as an outlier; near it the threshold
        settles at ``loss_scale``."""
        if self.options.loss != "linear":
            robust_sigma = 1.4826 * float(np.median(np.abs(r)))
            self.scale = max(self.options.loss_scale, 3.0 * robust_sigma)

    def geometry(self, theta: np.ndarray) -> Geometry:
        vec = self.template.copy()
        vec[self.free] = theta
        return Geometry.from_vector(vec)

    def measurement_residuals(self, theta, position, rotation):
        pred = predict(self.geometry(theta), position, rotation, self.options.first_order)
        return (pred.values - self.values) / self.sigmas, pred

    def prior_residuals(self, theta):
        return (theta[self.prior_mask] - self.prior_mean) / self.prior_sigma

    def cost(self, theta, position, rotation):
        """Half the (robust) sum of squares, with the residuals and the prediction it came
        from (which :meth:`normal_equations` reuses at the same point)."""
        r, pred = self.measurement_residuals(theta, position, rotation)
        rho, _ = _loss_weights(self.options.loss, self.scale, r)
        return 0.5 * (float(np.sum(rho)) + float(np.sum(self.prior_residuals(theta) ** 2))), (r, pred)

    def normal_equations(self, theta, position, rotation, evaluated=None):
        """Blocks of J^T J and J^T r (IRLS-weighted): U, g, V_n, W_n, g_n. ``evaluated``:
        the (residuals, prediction) pair :meth:`cost` returned at this point, if at hand."""
        r, pred = evaluated if evaluated is not None else self.measurement_residuals(theta, position, rotation)
        _, weight = _loss_weights(self.options.loss, self.scale, r)
        sw = np.sqrt(weight) / self.sigmas  # row scale: robust weight over sigma
        jg = pred.geometry[:, :, self.free] * sw[..., None]
        jp = pred.pose * sw[..., None]
        rw = r * np.sqrt(weight)
        # Batched matrix products (BLAS) rather than einsum: this is the solver's hot path.
        flat = jg.reshape(-1, jg.shape[2])
        u = flat.T @ flat
        g = flat.T @ rw.ravel()
        jp_t = jp.transpose(0, 2, 1)
        v = jp_t @ jp
        w = jg.transpose(0, 2, 1) @ jp
        gp = (jp_t @ rw[..., None])[..., 0]
        if self.prior_mask.any():
            idx = np.flatnonzero(self.prior_mask)
            u[idx, idx] += 1.0 / self.prior_sigma**2
            g[idx] += self.prior_residuals(theta) / self.prior_sigma
        return u, g, v, w, gp


def _schur_step(u, g, v, w, gp, damping: float):
    """Solve the damped normal equations through the Schur complement over pose blocks."""
    eye6 = np.eye(6)
    dv = np.einsum("nii->ni", v)
    vd = v + (damping * dv + 1e-12)[..., None] * eye6
    du = np.diag(u)
    ud = u + np.diag(damping * du + 1e-12 * (1.0 + du))
    rhs_blocks = np.concatenate([np.transpose(w, (0, 2, 1)), gp[..., None]], axis=2)  # (N, 6, nf + 1)
    solved = np.linalg.solve(vd, rhs_blocks)  # V_n^-1 [W_n^T, g_n]
    vinv_wt, vinv_g = solved[..., :-1], solved[..., -1]
    n, nf, _ = w.shape
    w_flat = w.transpose(1, 0, 2).reshape(nf, 6 * n)  # [W_1 ... W_N], (nf, 6N)
    schur = ud - w_flat @ vinv_wt.reshape(6 * n, nf)  # U - sum_n W_n V_n^-1 W_n^T
    rhs = -(g - w_flat @ vinv_g.ravel())
    d_theta = np.linalg.solve(schur, rhs)
    d_pose = -(vinv_g + vinv_wt @ d_theta)
    return d_theta, d_pose, schur


def reduced_information(u, v, w) -> np.ndarray:
    """Information matrix of theta with the poses marginalized: U - sum W V^-1 W^T."""
    vinv_wt = np.linalg.solve(v + 1e-14 * np.eye(6), np.transpose(w, (0, 2, 1)))
    n, nf, _ = w.shape
    return u - w.transpose(1, 0, 2).reshape(nf, 6 * n) @ vinv_wt.reshape(6 * n, nf)


def _validate(obs: Observations, free: np.ndarray, options: IdentificationOptions) -> None:
    n_free = len(free)
    n_prior = 0 if options.prior is None else int(np.sum(np.isfinite(options.prior.sigma[free])))
    # Each pose brings 8 measurements and 6 unknowns: 2 net equations.
    if 2 * len(obs) + n_prior < n_free:
        raise InsufficientDataError(
            f"{len(obs)} poses give {2 * len(obs)} net equations for {n_free} free parameters: "
            f"at least {int(np.ceil((n_free - n_prior) / 2))} poses are needed (without a prior on the geometry)"
        )


def refine_poses(
    geometry: Geometry,
    obs: Observations,
    position0: np.ndarray,
    rotation0: np.ndarray,
    *,
    first_order: bool = False,
    max_iterations: int = 100,
    rtol: float = 1e-12,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses that best explain every observation (readings and tilts) for a fixed geometry.

    Starts from ``position0``/``rotation0`` ((3,) and (3, 3), or one per pose). Returns the
    poses and each pose's chi-square (sum of squared normalized residuals).
    """
    n = len(obs)
    values, sigmas = obs.values, obs.sigmas

    def residuals(index, pos, rot):
        pred = predict(geometry, pos, rot, first_order)
        sig = sigmas[index]
        return (pred.values - values[index]) / sig, pred.pose / sig[..., None]

    position = np.broadcast_to(np.asarray(position0, dtype=float), (n, 3))
    rotation = np.broadcast_to(np.asarray(rotation0, dtype=float), (n, 3, 3))
    position, rotation, cost, _ = solve_poses(residuals, position, rotation, rtol=rtol, max_iterations=max_iterations)
    return position, rotation, cost


def _scaled_gradient(u, g, v, gp, r_norm: float) -> float:
    """Largest cosine between a column of J and the residual vector (MINPACK's gtol test)."""
    if r_norm == 0.0:
        return 0.0
    col_theta = np.sqrt(np.maximum(np.diag(u), 1e-300))
    col_pose = np.sqrt(np.maximum(np.einsum("nii->ni", v), 1e-300))
    return float(max(np.max(np.abs(g) / col_theta), np.max(np.abs(gp) / col_pose)) / r_norm)


def _predicted_decrease(u, g, v, w, gp) -> float:
    try:
        d_theta, d_pose, _ = _schur_step(u, g, v, w, gp, 0.0)
    except np.linalg.LinAlgError:
        return np.inf
    return float(-0.5 * (g @ d_theta + np.sum(gp * d_pose)))


def _free_indices(convention: FrameConvention, free_indices) -> np.ndarray:
    if free_indices is None:
        return convention.free_indices
    free = np.unique(np.asarray(free_indices, dtype=int))
    if free.size == 0 or free.min() < 0 or free.max() >= N_PARAMS:
        raise InputError(f"free_indices must be indices 0..{N_PARAMS - 1}, got {np.asarray(free_indices).tolist()}")
    return free


def _initial_poses(n, position0, rotation0, home):
    if position0 is not None and rotation0 is not None:
        position0 = np.asarray(position0, dtype=float)
        rotation0 = np.asarray(rotation0, dtype=float)
        if position0.shape not in ((3,), (n, 3)) or rotation0.shape not in ((3, 3), (n, 3, 3)):
            raise InputError(f"initial poses must have shapes ({n}, 3) and ({n}, 3, 3), got {position0.shape} and {rotation0.shape}")
        return position0, rotation0
    if home is None:
        raise InputError("identify needs initial poses (position0, rotation0) or a home pose")
    return home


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
) -> IdentificationResult:
    """Maximum-likelihood geometry from rest-pose observations (see the module docstring).

    ``start``: the geometry to start from (nominal, or the current estimate for a warm
    start); parameters not free keep its values. ``convention`` gives the free set (36
    parameters) unless ``free_indices`` names another. Poses start from ``position0`` and
    ``rotation0`` (one per observation, e.g. a previous solution) or from the ``home`` pose
    (p (3,), R (3, 3)); they are first fitted to the observations with ``start`` held fixed.

    Raises :class:`InputError` for malformed arguments and :class:`InsufficientDataError`
    when there are too few poses. A numerical failure does not raise: the result's
    ``status`` and ``message`` say what happened.
    """
    if not isinstance(obs, Observations):
        raise InputError(f"obs must be an Observations, got {type(obs).__name__}")
    if not isinstance(start, Geometry):
        raise InputError(f"start must be a Geometry, got {type(start).__name__}")
    free = _free_indices(convention, free_indices)
    _validate(obs, free, options)
    n = len(obs)
    p0, r0 = _initial_poses(n, position0, rotation0, home)
    # Starting poses: the best fit of each pose for the start geometry. It need not be tight,
    # the joint iteration refines the poses with the geometry.
    position, rotation, _ = refine_poses(start, obs, p0, r0, first_order=options.first_order, rtol=1e-4, max_iterations=50)
    problem = _Problem(obs, start, free, options)
    theta = start.to_vector()[free]
    cost, evaluated = problem.cost(theta, position, rotation)
    history = [cost]
    damping = 1e-3  # Marquardt damping, relative to the diagonal
    status, message = None, ""
    iterations = 0
    if not np.isfinite(cost):
        status, message = Status.NUMERICAL_ERROR, "the cost at the start is not finite"
    while status is None:
        if iterations >= options.max_iterations:
            status = Status.MAX_ITERATIONS
            message = f"no convergence in {iterations} iterations (cost still falling: {history[-2]:.6g} -> {history[-1]:.6g})"
            break
        iterations += 1
        scale = problem.scale
        problem.update_scale(evaluated[0])
        if problem.scale != scale:  # the robust cost changed with its threshold
            cost, evaluated = problem.cost(theta, position, rotation)
        u, g, v, w, gp = problem.normal_equations(theta, position, rotation, evaluated)
        if _scaled_gradient(u, g, v, gp, np.sqrt(2.0 * cost)) < options.gtol:
            status, message = Status.CONVERGED, "gradient below gtol"
            break
        new_cost = np.inf
        for _ in range(40):
            try:
                d_theta, d_pose, schur = _schur_step(u, g, v, w, gp, damping)
                new_theta = theta + d_theta
                new_position, new_rotation = apply_pose_increment(position, rotation, d_pose)
                new_cost, new_evaluated = problem.cost(new_theta, new_position, new_rotation)
            except (np.linalg.LinAlgError, ValueError):  # singular blocks, or a step out of the model's domain
                new_cost = np.inf
            if np.isfinite(new_cost) and new_cost < cost:
                break
            damping *= 4.0
        else:
            # No step lowers the cost. At a minimum that is expected: the Gauss-Newton
            # step's predicted decrease, -g.d / 2, is then at round-off level.
            predicted = _predicted_decrease(u, g, v, w, gp)
            if predicted <= 1e-9 * cost:
                status, message = Status.CONVERGED, f"at a minimum (predicted decrease {predicted:.2e})"
            else:
                status = Status.STALLED
                message = f"no step lowers the cost {cost:.6g} though a decrease of {predicted:.3g} is predicted"
            break
        gain = (cost - new_cost) / cost
        # The step measured in standard deviations of the parameters (from the damped
        # reduced matrix, so slightly smaller than the true ones: a conservative test).
        try:
            sigma = np.sqrt(np.maximum(np.diag(np.linalg.inv(schur)), 1e-300))
        except np.linalg.LinAlgError:
            sigma = np.full(len(theta), np.inf)
        step_sigma = float(np.max(np.abs(d_theta) / sigma))
        theta, position, rotation, cost, evaluated = new_theta, new_position, new_rotation, new_cost, new_evaluated
        history.append(cost)
        damping = max(damping / 3.0, 1e-9)
        if problem.scale > options.loss_scale:
            continue  # still annealing the robust threshold: not at the final problem yet
        if gain < options.ftol:
            status, message = Status.CONVERGED, f"relative cost reduction {gain:.2e} below ftol"
        elif step_sigma < options.xtol_sigma:
            status, message = Status.CONVERGED, f"last step {step_sigma:.2e} standard deviations, below xtol_sigma"
    return _finish(problem, obs, start, free, theta, position, rotation, iterations, status, message, history)


def _finish(problem, obs, start, free, theta, position, rotation, iterations, status, message, history) -> IdentificationResult:
    options = problem.options
    geometry = problem.geometry(theta)
    r, pred = problem.measurement_residuals(theta, position, rotation)
    n = len(obs)
    std = np.zeros(N_PARAMS)
    cov = np.zeros((N_PARAMS, N_PARAMS))
    condition = np.inf
    rho, _ = _loss_weights(options.loss, problem.scale, r)
    # Degrees of freedom: 2 net equations per pose, less the parameters the data determine.
    # With a prior those are fewer than the free ones: n_eff = n_free - trace(P C), P the
    # prior information and C the covariance (the linear-Gaussian count).
    n_eff = float(len(free))
    if np.all(np.isfinite(r)):
        u, _, v, w, _ = problem.normal_equations(theta, position, rotation)
        info = reduced_information(u, v, w)  # includes the prior
        prior_info = np.zeros(len(free))
        prior_info[problem.prior_mask] = 1.0 / problem.prior_sigma**2
        condition = scaled_condition(info - np.diag(prior_info))  # of the data alone
        total_condition = scaled_condition(info) if prior_info.any() else condition
        if total_condition <= options.singular_condition:
            scale = np.sqrt(np.diag(info))
            cov_free = np.linalg.inv(info / np.outer(scale, scale)) / np.outer(scale, scale)
            cov[np.ix_(free, free)] = cov_free
            std[free] = np.sqrt(np.maximum(np.diag(cov_free), 0.0))
            n_eff -= float(np.sum(prior_info * np.diag(cov_free)))
        else:
            std[free] = np.inf
            if status is Status.CONVERGED:
                status = Status.NOT_IDENTIFIABLE
                message = (
                    f"the identification Jacobian is rank deficient for these poses (condition {total_condition:.3g} > "
                    f"{options.singular_condition:.3g}): some free parameters are not identifiable from them"
                )
    elif status is not Status.NUMERICAL_ERROR:
        status, message = Status.NUMERICAL_ERROR, "residuals are not finite at the end"
    dof = 2 * n - n_eff
    chi2_dof = float(np.sum(rho) / dof) if dof > 0.5 else float("nan")
    if status is Status.CONVERGED and np.isfinite(chi2_dof) and chi2_dof > options.max_chi2_dof:
        status = Status.POOR_FIT
        message = (
            f"converged to chi-square per degree of freedom {chi2_dof:.3g} > {options.max_chi2_dof:g}: a wrong "
            "minimum (poor start), a wrong model, or noise set too low"
        )
    sig = problem.sigmas
    return IdentificationResult(
        geometry=geometry,
        start=start,
        std=std,
        covariance=cov,
        free_indices=free,
        cost=float(history[-1]),
        chi2_dof=chi2_dof,
        dof=dof,
        residuals=r,
        cable_residuals=r[:, :6] * sig[:, :6],
        tilt_residuals=r[:, 6:] * sig[:, 6:],
        position=position,
        rotation=rotation,
        iterations=iterations,
        status=status,
        message=message,
        condition_number=condition,
        history=tuple(history),
    )
