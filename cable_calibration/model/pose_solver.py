"""Damped Gauss-Newton (Levenberg-Marquardt) on many independent poses at once.

Each pose n has its own residual vector r_n (m entries) and 6 unknowns, the pose increment (dp,
dw): ``p <- p + dp``, ``R <- exp([dw]_x) R``, dw in the reference frame. Poses are solved
independently, but their steps are computed together with batched linear algebra. A step is
taken only where it lowers that pose's cost, so no pose can run away from its start.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
from scipy.linalg import lapack

from .rotations import exp_so3

ResidualFunction = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def apply_pose_increment(
    position: np.ndarray, rotation: np.ndarray, delta: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Poses moved by increments ``delta`` (N, 6): ``p + dp`` and ``exp([dw]_x) R``."""
    return position + delta[:, :3], exp_so3(delta[:, 3:]) @ rotation


AT_MINIMUM = 1e-13  # a Gauss-Newton step promising less than this fraction of a pose's cost: at its minimum
RIDGE = 1e-15  # added to the diagonal of each pose's J^T J
_EYE6 = np.eye(6)
_EYE6.setflags(write=False)


def _at_minimum(jtj: np.ndarray, grad: np.ndarray, cost: np.ndarray, tolerance: float) -> np.ndarray:
    """(K,) whether poses whose damped step failed are at their minimum to round-off: the
    undamped (Gauss-Newton) step of ``J^T J`` (K, 6, 6) and gradient ``J^T r`` (K, 6)
    promises to lower the cost ``|r|^2`` by no more than ``tolerance`` of it. Damping such a
    pose further (by 5 a try, to 1e10) could only find a step lowering it by less than the
    stopping gain, so it stops now rather than after some twenty tries."""
    try:
        step = np.linalg.solve(jtj + RIDGE * _EYE6, grad[..., None])[..., 0]
    except np.linalg.LinAlgError:  # a singular block: let the damping decide
        return np.zeros(len(cost), dtype=bool)
    predicted = np.sum(grad * step, axis=1)  # the decrease of |r + J d|^2 at d = -(J^T J)^-1 J^T r
    return ~(predicted > tolerance * cost)


def _damped_step(jtj: np.ndarray, grad: np.ndarray, damping: np.ndarray) -> np.ndarray:
    """The Levenberg-Marquardt steps (K, 6) of poses with ``J^T J`` (K, 6, 6), gradient ``J^T
    r`` (K, 6) and ``damping`` (K,, or one float for one pose): ``(J^T J + damping diag(J^T J)
    + RIDGE) d = -J^T r``, zero where the solve gives no finite step."""
    if not isinstance(damping, np.ndarray):  # one pose: its diagonal added alone
        step = -_solve_one_system(_damped_system(jtj[0], damping), grad[0])[None]
        # (a NaN or infinite entry makes the floats' sum so; one that only overflows takes the general way)
        return step if math.isfinite(sum(step[0].tolist())) else np.where(np.isfinite(step), step, 0.0)
    lhs = jtj + (damping[:, None] * jtj.diagonal(axis1=1, axis2=2) + RIDGE)[..., None] * _EYE6
    step = -(
        _solve_one_system(lhs[0], grad[0])[None] if len(lhs) == 1 else np.linalg.solve(lhs, grad[..., None])[..., 0]
    )
    return step if np.isfinite(step).all() else np.where(np.isfinite(step), step, 0.0)


def _damped_system(jtj: np.ndarray, damping: float) -> np.ndarray:
    """``J^T J + diag(damping diag(J^T J) + RIDGE)`` of one pose (6, 6): as adding that diagonal
    matrix, to the bit (off the diagonal ``+ 0.0``, which turns a -0.0 into 0.0 as adding its
    zeros does), without forming it."""
    diagonal = jtj.diagonal()
    lhs = jtj + 0.0
    lhs.flat[::7] = diagonal + (damping * diagonal + RIDGE)
    return lhs


def _solve_one_system(lhs: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``lhs^-1 rhs`` for one 6 x 6 system by LAPACK's ``gesv`` called directly, the routine
    ``np.linalg.solve`` runs (LU with partial pivoting; the same bits here), without its
    stacked-array wrapping (a third of its cost for one system). Raises
    :class:`numpy.linalg.LinAlgError` for a singular one, as ``np.linalg.solve`` does."""
    _, _, x, info = lapack.dgesv(lhs, rhs[:, None])
    if info > 0:
        raise np.linalg.LinAlgError("Singular matrix")
    if info < 0:  # (an argument LAPACK refuses: not met with a 6 x 6 system and its right-hand side)
        raise np.linalg.LinAlgError(f"gesv refused argument {-info}")
    return x[:, 0]


def _promised_decrease(jtj: np.ndarray, grad: np.ndarray, step: np.ndarray) -> np.ndarray:
    """(K,) how much the linearized model promises ``step`` (K, 6) lowers each pose's cost:
    ``|r|^2 - |r + J d|^2 = -(2 g + J^T J d).d``, gradient g = ``grad`` (K, 6)."""
    return -((2.0 * grad + (jtj @ step[..., None])[..., 0]) * step).sum(axis=1)


def solve_poses(
    fun: ResidualFunction,
    position: np.ndarray,
    rotation: np.ndarray,
    *,
    cost_tol: float = 0.0,
    rtol: float = 1e-14,
    max_iterations: int = 100,
    start: tuple[np.ndarray, np.ndarray] | None = None,
    skip_small_steps: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Minimize ``sum(r_n**2)`` for every pose n.

    ``fun(index (K,), position (K, 3), rotation (K, 3, 3))`` returns the residuals (K, m) and
    Jacobians (K, m, 6) of poses ``index`` at the given poses, as new arrays (the solver keeps
    them and updates them in place). A pose stops when its cost falls to ``cost_tol``, when a
    step lowers it by less than ``rtol`` relative, or when no step lowers it any more: a step
    failed and even the Gauss-Newton step promises less than ``min(rtol, AT_MINIMUM)`` of its
    cost (:func:`_at_minimum`), or the damping passed 1e10. With ``skip_small_steps`` a step
    whose linearized model promises to lower the cost by no more than ``rtol`` of it is not
    tried: the pose stops where it is (the evaluation that would only confirm a gain below
    the tolerance is saved; the pose stays as far from its minimum as that gain says).
    ``start``: what ``fun`` gives at the starting poses, if at hand (it is then not called there).
    Returns the poses, their costs (N,) and the number of iterations run.
    """
    position = np.array(position, dtype=float)
    rotation = np.array(rotation, dtype=float)
    n = position.shape[0]
    if start is None:
        res, jac = fun(np.arange(n), position, rotation)
    else:
        res, jac = _held(start[0], n), _held(start[1], n)
    solve = _solve_one if n == 1 else _solve_many
    return solve(fun, position, rotation, res, jac, cost_tol, rtol, max_iterations, skip_small_steps)


def _held(given, n: int) -> np.ndarray:
    """A start's residuals or Jacobian as the solve keeps them: a copy (``np.array``), which a
    many-pose solve writes into; for one pose, which never writes into them, a C-ordered array
    itself (a copy would have its layout: the same products and sums)."""
    if n == 1 and isinstance(given, np.ndarray) and given.flags.c_contiguous:
        return given
    return np.array(given)


def _solve_many(fun, position, rotation, res, jac, cost_tol, rtol, max_iterations, skip_small_steps):
    """:func:`solve_poses` of N poses at once (their residuals ``res`` and Jacobians ``jac``
    at the start given)."""
    n = position.shape[0]
    cost = (res**2).sum(axis=1)
    damping = np.full(n, 1e-3)
    active = cost > cost_tol
    iterations = 0
    while active.any() and iterations < max_iterations:
        iterations += 1
        idx = np.flatnonzero(active)
        # Every pose still active: the arrays themselves, not copies.
        every = len(idx) == n
        j, r = (jac, res) if every else (jac[idx], res[idx])
        j_t = j.transpose(0, 2, 1)
        jtj = j_t @ j
        grad = (j_t @ r[..., None])[..., 0]
        step = _damped_step(jtj, grad, damping[idx])
        if skip_small_steps:
            worth = _promised_decrease(jtj, grad, step) > rtol * cost[idx]
            if not worth.all():
                active[idx[~worth]] = False
                idx, jtj, grad, step, every = idx[worth], jtj[worth], grad[worth], step[worth], False
                if not len(idx):
                    continue  # no step worth taking: those poses are done (the loop ends)
        pos_now, rot_now = (position, rotation) if every else (position[idx], rotation[idx])
        cost_now = cost[idx]
        new_pos, new_rot = apply_pose_increment(pos_now, rot_now, step)
        new_res, new_jac = fun(idx, new_pos, new_rot)
        new_cost = (new_res**2).sum(axis=1)
        better = np.isfinite(new_cost) & (new_cost < cost_now)
        small_gain = better & (cost_now - new_cost <= rtol * cost_now)
        take = idx[better]
        if every and len(take) == n:  # every pose improved: the new arrays
            position, rotation, res, jac, cost = new_pos, new_rot, new_res, new_jac, new_cost
        else:
            position[take], rotation[take] = new_pos[better], new_rot[better]
            res[take], jac[take], cost[take] = new_res[better], new_jac[better], new_cost[better]
        damping[take] = np.maximum(damping[take] / 3.0, 1e-12)
        active[idx[small_gain]] = False
        if not better.all():  # (the Gauss-Newton test of the poses whose step failed)
            failed = idx[~better]
            damping[failed] *= 5.0
            worse = ~better
            active[failed[_at_minimum(jtj[worse], grad[worse], cost[failed], min(rtol, AT_MINIMUM))]] = False
        active &= (cost > cost_tol) & (damping < 1e10)
    return position, rotation, cost, iterations


_FIRST = np.zeros(1, dtype=int)  # the index of the one pose of a one-pose solve
_FIRST.setflags(write=False)


def _solve_one(
    fun: ResidualFunction,
    position: np.ndarray,
    rotation: np.ndarray,
    res: np.ndarray,
    jac: np.ndarray,
    cost_tol: float,
    rtol: float,
    max_iterations: int,
    skip_small_steps: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """:func:`solve_poses` for one pose (arrays (1, ...)), its cost and damping kept as Python
    floats, its 6x6 systems solved by LAPACK's gesv (:func:`_solve_one_system`: the bits of
    numpy's stacked solve), without the bookkeeping of which poses are still active. It
    never updates its arrays in place: the position it returns is the very array ``fun``
    was last given at an accepted step, or :func:`solve_poses`' copy of the start if none
    was (:func:`~.pose_refinement.refine_with_model` finds the model it keeps by that)."""
    cost = float((res**2).sum(axis=1)[0])
    damping = 1e-3
    iterations = 0
    active = cost > cost_tol
    while active and iterations < max_iterations:
        iterations += 1
        j_t = jac.transpose(0, 2, 1)
        jtj = j_t @ jac
        grad = (j_t @ res[..., None])[..., 0]
        step = _damped_step(jtj, grad, damping)
        if skip_small_steps and not _promised_decrease(jtj, grad, step)[0] > rtol * cost:
            break
        new_pos, new_rot = apply_pose_increment(position, rotation, step)
        new_res, new_jac = fun(_FIRST, new_pos, new_rot)
        new_cost = float((new_res**2).sum(axis=1)[0])
        if new_cost < cost:  # (False for NaN)
            active = cost - new_cost > rtol * cost
            position, rotation, res, jac, cost = new_pos, new_rot, new_res, new_jac, new_cost
            damping = max(damping / 3.0, 1e-12)
        else:
            damping *= 5.0
            active = not _at_minimum(jtj, grad, np.array([cost]), min(rtol, AT_MINIMUM))[0]
        active = active and cost > cost_tol and damping < 1e10
    return position, rotation, np.array([cost]), iterations
