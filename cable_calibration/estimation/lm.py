"""The pieces of the Levenberg-Marquardt iteration of :func:`identification.identify`.

Unknowns: the free geometry parameters theta (n_f of them, metres and radians) and one pose
increment per observation, ``(dp, dw)``: dp in metres and dw a rotation vector in radians,
both in frame A (:func:`model.pose_solver.apply_pose_increment`). Residuals are
dimensionless: prediction minus measurement over its standard deviation, optionally
reweighted for a robust loss. The Gauss-Newton normal matrix of that joint problem has the
block-arrow form

    J^T J = [ U    W ]      U (n_f, n_f);  W = [W_1 ... W_N], W_n = Jg_n^T Jp_n (n_f, 6);
            [ W^T  V ]      V = diag(V_1 ... V_N), V_n = Jp_n^T Jp_n (6, 6),

with the gradient J^T r = (g, g_1 ... g_N). Each piece here is a function of such arrays,
tested on its own; :func:`identification.identify` only strings them together:

- the damped step through the Schur complement over the pose blocks (:func:`damped_step`,
  :func:`step_in_sigmas`), and the information of theta with the poses marginalized
  (:func:`reduced_information`);
- the termination tests (:func:`check_gradient`, :func:`check_predicted_decrease`,
  :func:`check_termination`, :func:`judge_no_descent`);
- the robust loss: cost and weights (:func:`loss_function`), the row scaling that turns
  least squares into iteratively reweighted least squares (:func:`scale_for_robust_loss`)
  and the annealed threshold (:func:`robust_threshold`);
- the covariance at the solution and the degrees of freedom (:func:`covariance_at_solution`,
  :func:`degrees_of_freedom`).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.linalg import lapack

from .observability import scaled_condition

# --- Levenberg-Marquardt damping -----------------------------------------------------------
INITIAL_DAMPING = 1e-3  # Marquardt's lambda at the start, relative to the diagonal of J^T J
DAMPING_INCREASE = 4.0  # lambda is multiplied by this after a trial step that does not lower the cost
DAMPING_DECREASE = 3.0  # ... and divided by this after an accepted step
MIN_DAMPING = 1e-9  # floor of lambda after accepted steps
MAX_TRIES = 40  # trial steps per iteration before concluding that no step lowers the cost (lambda grows by 4^40 ~ 1e24)
POSE_RIDGE = 1e-12  # added to the diagonal of each damped 6 x 6 pose block: a pose the data do not pin stays solvable
GEOMETRY_RIDGE = 1e-12  # added to the diagonal of U, relative to (1 + U_ii): keeps the reduced system solvable
MARGINAL_RIDGE = 1e-14  # added to the diagonal of each pose block when marginalizing the poses at the solution

# --- termination ----------------------------------------------------------------------------
# When no trial step lowers the cost, a Gauss-Newton decrease predicted below this fraction of
# the cost means a minimum (to round-off), a larger one a stall.
AT_MINIMUM = 1e-9

# --- robust loss ----------------------------------------------------------------------------
MAD_TO_SIGMA = 1.4826  # median absolute deviation to standard deviation, for normally distributed values
ANNEAL_SIGMAS = (
    3.0  # the annealed robust threshold is at least this many robust standard deviations of the current residuals
)
TINY = 1e-300  # floor under divisors and square roots of quantities that may be exactly zero

LOSSES = ("linear", "huber", "cauchy")


class Status(str, enum.Enum):
    """How an identification ended. Only ``CONVERGED`` is a usable estimate."""

    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"  # still improving when the iteration budget ran out
    STALLED = "stalled"  # no step lowers the cost, yet the gradient is not small
    POOR_FIT = "poor_fit"  # converged, but the residuals are far above the noise: a wrong minimum or a wrong model
    NOT_IDENTIFIABLE = "not_identifiable"  # the reduced normal matrix is singular for these poses
    NUMERICAL_ERROR = "numerical_error"  # NaN or infinite values appeared


class NormalEquations(NamedTuple):
    """Blocks of J^T J and J^T r of the joint problem (see the module docstring): ``u``
    (n_f, n_f), ``g`` (n_f,), ``v`` (N, 6, 6), ``w`` (N, n_f, 6), ``gp`` (N, 6)."""

    u: np.ndarray
    g: np.ndarray
    v: np.ndarray
    w: np.ndarray
    gp: np.ndarray

    def is_finite(self) -> bool:
        """Whether every block is finite. A NaN or infinity anywhere in J or r reaches the
        sums U, V or the gradient (each Jacobian entry enters a diagonal squared), so
        their totals tell (an overflow to inf of a finite total is out of reach)."""
        return bool(np.isfinite(np.sum(self.u) + np.sum(self.v) + np.sum(self.g) + np.sum(self.gp)))


class Step(NamedTuple):
    """A solution of the damped normal equations ``(J^T J + D) d = -J^T r``.

    ``d_theta`` (n_f,) in the units of theta; ``d_pose`` (N, 6), the pose increments
    ``(dp, dw)`` (metres, radians, frame A). ``predicted``: the decrease of the linearized
    cost ``|r + J d|^2 / 2`` the step promises (>= 0). ``schur``: the damped reduced matrix
    ``U + D_U - sum_n W_n (V_n + D_n)^-1 W_n^T`` it was solved with, and ``factor`` its lower
    Cholesky factor (None if it was not positive definite to round-off and an LU solve was
    used)."""

    d_theta: np.ndarray
    d_pose: np.ndarray
    predicted: float
    schur: np.ndarray
    factor: np.ndarray | None


# --- linear algebra over the 6 x 6 pose blocks ---------------------------------------------


def _lower_inverse(lower: np.ndarray) -> np.ndarray:
    """Inverses of lower-triangular matrices (..., k, k), row by row (forward substitution on
    the identity). For 6 x 6 blocks this batched loop beats ``np.linalg.solve`` or ``inv``
    several-fold."""
    k = lower.shape[-1]
    inv = np.zeros_like(lower)
    d = 1.0 / np.diagonal(lower, axis1=-2, axis2=-1)
    for i in range(k):
        inv[..., i, i] = d[..., i]
        if i:
            # Row i of L^-1: -(L[i, :i] @ L^-1[:i, :i]) / L[i, i].
            inv[..., i, :i] = -(lower[..., i, None, :i] @ inv[..., :i, :i])[..., 0, :] * d[..., i, None]
    return inv


def _eliminate_poses(u: np.ndarray, v: np.ndarray, w: np.ndarray, gp: np.ndarray | None, pose_diag: np.ndarray):
    """Schur complement over the pose blocks: ``U - sum_n W_n V~_n^-1 W_n^T`` with
    ``V~_n = V_n + diag(pose_diag_n)``, and the pieces to solve with it.

    With V~_n = L_n L_n^T (Cholesky) and Y_n = L_n^-1 [W_n^T, g_n], the complement is
    ``U - sum_n Yw_n^T Yw_n`` (one symmetric product over all poses) and the reduced
    right-hand side ``g - sum_n Yw_n^T Yg_n``. Returns (complement, reduced gradient or None,
    L^-1 (N, 6, 6), Yw stacked (6N, n_f), Yg (N, 6) or None). Raises ``LinAlgError`` if a
    damped block is not positive definite."""
    n, nf = w.shape[0], w.shape[1]
    vd = v.copy()
    vd.reshape(n, 36)[:, ::7] += pose_diag  # the diagonals, through a strided view
    linv = _lower_inverse(np.linalg.cholesky(vd))
    # (The identification builds W as a view of a contiguous W^T: this product is then fastest.)
    flat = (linv @ w.transpose(0, 2, 1)).reshape(6 * n, nf)  # Yw, (6N, n_f)
    complement = u - flat.T @ flat
    if gp is None:
        return complement, None, linv, flat, None
    y_g = (linv @ gp[..., None])[..., 0]
    return complement, flat.T @ y_g.ravel(), linv, flat, y_g


def damped_step(ne: NormalEquations, damping: float) -> Step:
    """The Levenberg-Marquardt step for Marquardt damping ``damping`` (relative to the
    diagonal of J^T J), solved through the Schur complement over the pose blocks:

        (U + D_U - sum_n W_n V~_n^-1 W_n^T) d_theta = -(g - sum_n W_n V~_n^-1 g_n),
        d_n = -V~_n^-1 (g_n + W_n^T d_theta),          V~_n = V_n + D_n,

    D = damping * diag(J^T J) plus the ridges :data:`POSE_RIDGE` and :data:`GEOMETRY_RIDGE`.
    This solves the full damped system exactly (to round-off) at a cost linear in N.
    Raises ``LinAlgError`` if a damped block or the reduced matrix is singular."""
    u, g, v, w, gp = ne
    dv = np.einsum("nii->ni", v)
    du = np.diag(u)
    pose_diag = damping * dv + POSE_RIDGE
    theta_diag = damping * du + GEOMETRY_RIDGE * (1.0 + du)
    complement, g_poses, linv, flat_y_w, y_g = _eliminate_poses(u, v, w, gp, pose_diag)
    schur = complement + np.diag(theta_diag)
    rhs = -(g - g_poses)
    factor, info = lapack.dpotrf(schur, lower=1, clean=1)
    if info == 0:
        d_theta, _ = lapack.dpotrs(factor, rhs, lower=1)
    else:  # not positive definite to round-off (a parameter the data barely determine)
        factor = None
        d_theta = np.linalg.solve(schur, rhs)
    # d_n = -L_n^-T (Yg_n + Yw_n d_theta), since V~_n^-1 = L_n^-T L_n^-1.
    z = y_g + (flat_y_w @ d_theta).reshape(y_g.shape)
    d_pose = -(linv.transpose(0, 2, 1) @ z[..., None])[..., 0]
    # Decrease of the linearized cost: with (H + D) d = -g, -g.d - d.H.d / 2 = (-g.d + d.D.d) / 2.
    g_dot_d = g @ d_theta + np.vdot(gp, d_pose)
    damped = theta_diag @ d_theta**2 + np.vdot(pose_diag, d_pose**2)
    return Step(d_theta, d_pose, float(0.5 * (damped - g_dot_d)), schur, factor)


def step_in_sigmas(step: Step) -> float:
    """The largest move of a parameter in ``step``, in its standard deviations taken from the
    damped reduced matrix (slightly smaller than the true ones, so a conservative test)."""
    if step.factor is not None:
        inverse, info = lapack.dpotri(step.factor, lower=1)
        variance = np.diag(inverse) if info == 0 else None
    else:
        try:
            variance = np.diag(np.linalg.inv(step.schur))
        except np.linalg.LinAlgError:
            variance = None
    if variance is None:
        return 0.0 if not np.any(step.d_theta) else float("inf")
    return float(np.max(np.abs(step.d_theta) / np.sqrt(np.maximum(variance, TINY))))


def reduced_information(u: np.ndarray, v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Information matrix of theta with the poses marginalized: ``U - sum_n W_n V_n^-1
    W_n^T`` (each V_n with the ridge :data:`MARGINAL_RIDGE`). In the units of theta^-2."""
    complement, *_ = _eliminate_poses(u, v, w, None, np.full(6, MARGINAL_RIDGE))
    return 0.5 * (complement + complement.T)


# --- termination tests ---------------------------------------------------------------------


def scaled_gradient(ne: NormalEquations, cost: float) -> float:
    """Largest cosine between a column of J and the residual vector (MINPACK's gtol test):
    ``max_j |J_j . r| / (|J_j| |r|)``, with ``|r| = sqrt(2 cost)``."""
    r_norm = np.sqrt(2.0 * cost)
    if r_norm == 0.0:
        return 0.0
    col_theta = np.sqrt(np.maximum(np.diag(ne.u), TINY))
    col_pose = np.sqrt(np.maximum(np.einsum("nii->ni", ne.v), TINY))
    return float(max(np.max(np.abs(ne.g) / col_theta), np.max(np.abs(ne.gp) / col_pose)) / r_norm)


def check_gradient(ne: NormalEquations, cost: float, gtol: float) -> tuple[Status | None, str]:
    """``CONVERGED`` when the scaled gradient is below ``gtol``, else None."""
    if scaled_gradient(ne, cost) < gtol:
        return Status.CONVERGED, "gradient below gtol"
    return None, ""


def check_predicted_decrease(ne: NormalEquations, step: Step, cost: float, ftol: float) -> tuple[Status | None, str]:
    """After a trial ``step`` failed to lower the cost: ``CONVERGED`` when even the undamped
    (Gauss-Newton) step promises to lower it by less than ``ftol`` of it, so that damping
    and trying again cannot pay; else None. The damped step's promise is never larger than
    the Gauss-Newton one, so the Gauss-Newton step is solved only when the damped step
    promises that little."""
    if step.predicted > ftol * cost:
        return None, ""
    try:
        predicted = damped_step(ne, 0.0).predicted
    except np.linalg.LinAlgError:
        return None, ""
    if predicted <= ftol * cost:
        return Status.CONVERGED, f"predicted cost reduction {predicted / max(cost, TINY):.2e} below ftol"
    return None, ""


def check_termination(gain: float, step_sigma: float, ftol: float, xtol_sigma: float) -> tuple[Status | None, str]:
    """After an accepted step: ``CONVERGED`` when it lowered the cost by less than ``ftol`` of
    it (``gain`` is the relative reduction) or moved no parameter by ``xtol_sigma`` of its
    standard deviations (``step_sigma``, :func:`step_in_sigmas`); else None."""
    if gain < ftol:
        return Status.CONVERGED, f"relative cost reduction {gain:.2e} below ftol"
    if step_sigma < xtol_sigma:
        return Status.CONVERGED, f"last step {step_sigma:.2e} standard deviations, below xtol_sigma"
    return None, ""


def judge_no_descent(ne: NormalEquations, cost: float) -> tuple[Status, str]:
    """When :data:`MAX_TRIES` trial steps all failed to lower the cost. At a minimum that is
    expected: the Gauss-Newton step's predicted decrease is then at round-off level (below
    :data:`AT_MINIMUM` of the cost), and the result is ``CONVERGED``; otherwise ``STALLED``."""
    try:
        predicted = damped_step(ne, 0.0).predicted
    except np.linalg.LinAlgError:
        predicted = float("inf")
    if predicted <= AT_MINIMUM * cost:
        return Status.CONVERGED, f"at a minimum (predicted decrease {predicted:.2e})"
    return Status.STALLED, f"no step lowers the cost {cost:.6g} though a decrease of {predicted:.3g} is predicted"


# --- robust loss ----------------------------------------------------------------------------


def loss_function(loss: str, threshold: float, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-residual robust cost rho(s), s = r^2 (so that rho = s for 'linear'), and its
    derivative rho'(s), the iteratively-reweighted-least-squares weight. ``r`` and
    ``threshold`` are in standard deviations; the cost of the problem is sum(rho) / 2."""
    s = r**2
    if loss == "linear":
        return s, np.ones_like(r)
    k2 = threshold**2
    if loss == "huber":
        inside = s <= k2
        absr = np.sqrt(s)
        rho = np.where(inside, s, 2.0 * threshold * absr - k2)
        weight = np.where(inside, 1.0, threshold / np.maximum(absr, TINY))
        return rho, weight
    if loss == "cauchy":
        return k2 * np.log1p(s / k2), 1.0 / (1.0 + s / k2)
    raise ValueError(f"loss must be one of {LOSSES}, got {loss!r}")


def scale_for_robust_loss(loss: str, threshold: float, r: np.ndarray) -> np.ndarray:
    """Row scale sqrt(rho'(r^2)) (same shape as ``r``) for the residuals and the Jacobian:
    with J and r so scaled, J^T r is the gradient of the robust cost sum(rho) / 2 and J^T J
    its iteratively-reweighted Gauss-Newton matrix."""
    return np.sqrt(loss_function(loss, threshold, r)[1])


def robust_threshold(loss: str, loss_scale: float, r: np.ndarray) -> float:
    """The annealed robust threshold, in standard deviations: never below ``loss_scale``,
    but at least :data:`ANNEAL_SIGMAS` robust standard deviations (median absolute residual
    times :data:`MAD_TO_SIGMA`) of the current residuals ``r``. Far from the solution (a
    nominal start) every residual is large and none should count as an outlier; near it the
    threshold settles at ``loss_scale``. ``loss_scale`` itself for 'linear'."""
    if loss == "linear" or r.size == 0:
        return loss_scale
    robust_sigma = MAD_TO_SIGMA * float(np.median(np.abs(r)))
    return max(loss_scale, ANNEAL_SIGMAS * robust_sigma)


# --- the covariance at the solution ---------------------------------------------------------


@dataclass(frozen=True)
class Uncertainty:
    """The covariance of theta at the solution. ``covariance`` (n_f, n_f; None when the
    information is singular) and ``std`` (n_f,; inf when singular), in the units of theta.
    ``condition``: :func:`observability.scaled_condition` of the information of the data
    alone; ``total_condition`` with the prior. ``n_eff``: the number of parameters the data
    determine (n_f without a prior, fewer with one)."""

    covariance: np.ndarray | None
    std: np.ndarray
    condition: float
    total_condition: float
    n_eff: float

    @property
    def identifiable(self) -> bool:
        return self.covariance is not None


def covariance_at_solution(info: np.ndarray, prior_info: np.ndarray, singular_condition: float) -> Uncertainty:
    """The inverse of the reduced information ``info`` (n_f, n_f: data and prior, from
    :func:`reduced_information`), computed with unit-diagonal scaling. ``prior_info``
    (n_f,): the diagonal prior information (0 where there is no prior). The information is
    judged singular when the scaled condition of the whole exceeds ``singular_condition``.

    With a prior, the data determine n_eff = n_f - trace(P C) parameters (P the prior
    information, C the covariance): the linear-Gaussian count, equal to trace(C I_data)."""
    nf = info.shape[0]
    condition = scaled_condition(info - np.diag(prior_info))
    total_condition = scaled_condition(info) if np.any(prior_info) else condition
    if not total_condition <= singular_condition:
        return Uncertainty(None, np.full(nf, np.inf), condition, total_condition, float(nf))
    scale = np.sqrt(np.diag(info))
    cov = np.linalg.inv(info / np.outer(scale, scale)) / np.outer(scale, scale)
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    n_eff = float(nf) - float(np.sum(prior_info * np.diag(cov)))
    return Uncertainty(cov, std, condition, total_condition, n_eff)


def degrees_of_freedom(n_poses: int, n_eff: float, per_pose: int = 2) -> float:
    """Degrees of freedom of the measurement chi-square: each pose brings R measurements and
    6 unknowns, ``per_pose`` = R - 6 net equations (2 for six cables and two inclinometers), less the n_eff
    parameters the data determine."""
    return float(per_pose) * n_poses - n_eff
