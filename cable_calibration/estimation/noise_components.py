"""Noise scales from the residuals: one variance component per sensor group.

The standard deviations a fit weights its residuals with (each dwell's, from the samples'
own spread and correlation) can still be wrong: a sensor noisier than configured, an
effect the model lacks. A variance component per sensor group (each sensor's
:meth:`~cable_calibration.model.sensors.Sensor.noise_groups`: the cables, inclinometer 1,
inclinometer 2, ...) estimates by how much, from the fit's own residuals (Helmert /
Foerstner variance component estimation): for group g, with normalized residuals r_i and
redundancy numbers r_ii = 1 - h_ii (h the hat matrix of the joint problem, poses and
geometry),

    s_g^2 = sum_{i in g} w_i r_i^2 / sum_{i in g} w_i r_ii,

w the robust loss's weights. The group's standard deviations are multiplied by s_g and the
problem solved again, until the factors settle (each round by the step Helmert's equations
give, which also count the redundancy groups share: :func:`variance_estimate`). The covariance of the last fit is then
honest when the configured noise was not, and the factors themselves say where residuals
exceed the noise the dwells show (a sign of model error).

The hat diagonal of the joint problem follows from the block structure: with V_n, W_n the
pose blocks of the normal matrix and S the reduced information of the geometry (prior
included), h_i = j_p V_n^-1 j_p^T + g S^-1 g^T, g = j_g - j_p V_n^-1 W_n^T, for measurement
row i of pose n (whitened Jacobian rows j_g over the free parameters, j_p over the pose).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..model.geometry import FrameConvention
from ..model.measurement import Observations, predict
from ..model.rotations import roll_pitch_yaw
from ..model.sparse_model import model_point, sparsity
from .identification import IdentificationOptions, IdentificationResult, Prior, identify
from .lm import MARGINAL_RIDGE, Status, loss_function


MAX_ROUNDS = 6  # refits with rescaled noise at most
SETTLED = 0.02  # the factors have settled when none changes by more than this fraction
FACTOR_RANGE = (0.05, 1000.0)  # a factor is kept within this range (beyond it the data say nothing useful)
USABLE = (
    Status.CONVERGED,
    Status.POOR_FIT,
    Status.MAX_ITERATIONS,
)  # fits whose residuals say something about the noise
MIN_REDUNDANCY = 3.0  # a group with less redundancy (or own redundancy) keeps its factor: nothing to estimate it from
ACCELERATION = 5.0  # a coupled step larger than this many times the plain one is not taken (the plain one is)


@dataclass(frozen=True)
class NoiseScales:
    """By how much each sensor group's standard deviations were multiplied: ``factors``
    (G,), one per noise group of the sensors, in their order (cables, inclinometer 1,
    inclinometer 2 with two inclinometers; 1 = as the dwells said). ``redundancy`` (G,):
    the equations each group contributed beyond what the fit consumed (the denominators of
    the estimates). ``rounds``: estimates made (at most :data:`MAX_ROUNDS`)."""

    factors: np.ndarray
    redundancy: np.ndarray
    rounds: int


class _WeightedRows(NamedTuple):
    """A fit's measurement rows at its solution: normalized residuals ``r`` (N, R), the
    robust loss's weights ``weight`` (N, R) at ``loss_scale``, and the whitened, robustly
    weighted Jacobian rows over the free parameters ``jg`` (N, R, n_f) and the pose ``jp``
    (N, R, 6)."""

    r: np.ndarray
    weight: np.ndarray
    jg: np.ndarray
    jp: np.ndarray


def _weighted_rows(result: IdentificationResult, obs: Observations, options: IdentificationOptions) -> _WeightedRows:
    """:class:`_WeightedRows` of ``result`` on ``obs`` (the observations it was fitted to,
    their standard deviations perhaps rescaled), from the sparse measurement model at the
    fit (its geometry Jacobian laid out over the free parameters only): the fit's own
    :attr:`~.identification.IdentificationResult.model`, else evaluated here."""
    free = np.asarray(result.free_indices)
    model = result.model
    if model is None:
        inv_stretch = obs.inv_stretch
        model = model_point(result.geometry, result.position, result.rotation, inv_stretch)
    r = obs.sensors.difference(model.values, obs.values) / obs.sigmas
    _, weight = loss_function(options.loss, options.loss_scale, r)
    row = np.sqrt(weight) / obs.sigmas  # (N, R): whitening and robust weight of each row
    sp = sparsity(tuple(int(i) for i in free), result.geometry.layout)
    jg = np.zeros((r.shape[0], sp.n_rows, sp.n_free))
    jg[:, sp.row, sp.free] = model.geometry[:, sp.row, sp.col] * row[:, sp.row]
    return _WeightedRows(r, weight, jg, model.pose * row[..., None])


class _HatParts(NamedTuple):
    """The pieces of the hat matrix of the module docstring: ``v_inv`` (N, 6, 6) the pose
    blocks V_n^-1, ``g`` (N, R, n_f) the rows with the poses eliminated, ``s_inv``
    (n_f, n_f) the inverse reduced information S^-1 of the geometry (prior included), and
    the products both the hat diagonal and Helmert's matrix take, formed once: ``jp_v``
    (N, R, 6) the rows j_p V_n^-1, ``g_s`` (N, R, n_f) the rows g S^-1."""

    v_inv: np.ndarray
    g: np.ndarray
    s_inv: np.ndarray
    jp_v: np.ndarray
    g_s: np.ndarray


def _hat_parts(rows: _WeightedRows, prior: Prior | None, free: np.ndarray) -> _HatParts:
    """:class:`_HatParts` from the weighted rows, batched over the poses: V_n^-1 on the
    stacked (N, 6, 6) blocks, the sums over poses as one product of the rows stacked
    (N R, n_f)."""
    jg, jp = rows.jg, rows.jp
    n, nr, nf = jg.shape
    jp_t = jp.transpose(0, 2, 1)
    v_inv = np.linalg.inv(jp_t @ jp + MARGINAL_RIDGE * np.eye(6))  # (N, 6, 6)
    w_t = jp_t @ jg  # W_n^T, (N, 6, nf)
    y = v_inv @ w_t  # V_n^-1 W_n^T
    stacked = jg.reshape(n * nr, nf)
    info = stacked.T @ stacked - w_t.reshape(6 * n, nf).T @ y.reshape(6 * n, nf)
    if prior is not None:
        sigma = prior.sigma[free]
        info[np.diag_indices_from(info)] += np.where(np.isfinite(sigma), 1.0 / sigma**2, 0.0)
    g, s_inv = jg - jp @ y, np.linalg.pinv(info, hermitian=True)
    return _HatParts(v_inv, g, s_inv, jp @ v_inv, (g.reshape(n * nr, nf) @ s_inv).reshape(g.shape))


def _hat_of(rows: _WeightedRows, parts: _HatParts) -> np.ndarray:
    """The hat diagonal (N, R) of the module docstring."""
    pose_part = np.sum(parts.jp_v * rows.jp, axis=2)
    geometry_part = np.sum(parts.g_s * parts.g, axis=2)
    return np.clip(pose_part + geometry_part, 0.0, 1.0)


def _redundancy_matrix(rows: _WeightedRows, parts: _HatParts, groups) -> np.ndarray:
    """Helmert's matrix (G, G) of the groups ``groups`` (each group's columns): entry (a, b)
    the sum over rows i of group a and j of group b (all poses) of (I - H)_ij^2, the squared
    block of the redundancy matrix I - H (weighted, like the other redundancy numbers). Its
    diagonal is what a group keeps to itself: its redundancy sum (1 - h_ii) counts equations
    whose residuals it may share with other groups (a pose's 6 unknowns take what cables and
    tilts disagree on, and either may be the noisy one); the diagonal counts only what tells
    its own noise apart: 2 / it is the variance of its variance component's estimate were
    the other groups' known. The off-diagonal entries are what two groups share. Without a
    prior and over every group's rows, I - H (on the weighted rows) is a projection and each
    row sums to the group's unweighted sum of 1 - h_ii; with a prior or some groups left out
    it does not. Robust weights make that sum differ from the weighted redundancy the plain
    estimate uses (the caller rescales the rows to it, :func:`variance_estimate`)."""
    if not groups:
        return np.zeros((0, 0))
    columns = [np.arange(rows.r.shape[1])[cols] for cols in groups]
    every = np.concatenate(columns)  # the groups' columns, group after group
    member = np.zeros((len(every), len(groups)))  # which group each of those columns is in
    member[np.arange(len(every)), np.repeat(np.arange(len(groups)), [len(c) for c in columns])] = 1.0
    jp, g = rows.jp[:, every], parts.g[:, every]  # (N, c, 6), (N, c, nf)
    # H on these rows is P + G S^-1 G^T (P the pose parts, block-diagonal over the poses), so
    # ||H_ab||^2 = sum_n (||P_n,ab||^2 + 2 <P_n,ab, (G S^-1 G^T)_n,ab>) + tr(S^-1 A_a S^-1 A_b),
    # A_a = G_a^T G_a over all poses; (I - H)_aa adds its n c_a - 2 tr H_aa.
    pose = parts.jp_v[:, every] @ jp.transpose(0, 2, 1)  # (N, c, c)
    within = parts.g_s[:, every] @ g.transpose(0, 2, 1)  # blocks of G S^-1 G^T
    same_pose = member.T @ np.sum(pose * (pose + 2.0 * within), axis=0) @ member
    gram = np.stack([parts.s_inv @ (x.T @ x) for x in (parts.g[:, c].reshape(-1, g.shape[2]) for c in columns)])
    nf2 = gram.shape[1] * gram.shape[2]
    across = gram.reshape(len(groups), nf2) @ gram.transpose(0, 2, 1).reshape(len(groups), nf2).T
    pose_trace = member.T @ np.einsum("nkk->k", pose)
    counts = pose.shape[0] * member.sum(axis=0)
    own = counts - 2.0 * (pose_trace + np.trace(gram, axis1=1, axis2=2))
    return same_pose + across + np.diag(own)


def _rows_and_parts(result: IdentificationResult, obs: Observations, options: IdentificationOptions):
    """The weighted rows of ``result`` on ``obs`` and their hat matrix's parts."""
    rows = _weighted_rows(result, obs, options)
    return rows, _hat_parts(rows, options.prior, np.asarray(result.free_indices))


def hat_diagonal(result: IdentificationResult, obs: Observations, options: IdentificationOptions) -> np.ndarray:
    """Diagonal (N, R) of the hat matrix of the (robustly weighted) joint problem at
    ``result``: how much of each measurement the fit absorbs (0..1; a pose's R values
    share its 6 unknowns, so about 6/R of them go to the poses)."""
    return _hat_of(*_rows_and_parts(result, obs, options))


def _redundancy(result: IdentificationResult, obs: Observations, options: IdentificationOptions):
    """The normalized residuals (N, R), the robust weights (N, R) and each row's weighted
    redundancy ``w_i (1 - h_ii)`` (N, R) of ``result`` on ``obs``."""
    rows, parts = _rows_and_parts(result, obs, options)
    return rows.r, rows.weight, rows.weight * (1.0 - _hat_of(rows, parts))


class VarianceEstimate(NamedTuple):
    """One estimate of the groups' variance components at a fit: ``factors`` (G,) the
    plain estimates s_g of the module docstring (Foerstner's: each group's residuals over
    its own redundancy), ``redundancy`` (G,) those redundancies, and ``coupled`` (G,) the
    step that also counts what the groups share (Helmert's equations: :func:`_coupled_step`),
    the plain one where that is not usable. Both are 1 for a group not estimated."""

    factors: np.ndarray
    redundancy: np.ndarray
    coupled: np.ndarray


def variance_estimate(
    result: IdentificationResult, obs: Observations, options: IdentificationOptions
) -> VarianceEstimate:
    """:class:`VarianceEstimate` for a fit ``result`` of ``obs``. A group keeps 1 (no move)
    unless both its redundancy and its own redundancy (the diagonal of
    :func:`_redundancy_matrix`) reach :data:`MIN_REDUNDANCY`: with six cables the tilts'
    residuals are mostly shared with the cables' through the poses, and their factor,
    estimated alone, creeps along a ridge where the cables' falls as theirs rises."""
    rows, parts = _rows_and_parts(result, obs, options)
    hat = _hat_of(rows, parts)
    groups = [cols for _, cols in obs.sensors.noise_groups]
    red = np.array([float(np.sum(rows.weight[:, cols] * (1.0 - hat[:, cols]))) for cols in groups])
    spread = np.array([float(np.sum(rows.weight[:, cols] * rows.r[:, cols] ** 2)) for cols in groups])
    counted = np.flatnonzero(red >= MIN_REDUNDANCY)  # Helmert's matrix only of the groups past the first gate
    matrix = _redundancy_matrix(rows, parts, [groups[k] for k in counted])
    own = np.diag(matrix) >= MIN_REDUNDANCY
    estimated, matrix = counted[own], matrix[np.ix_(own, own)]
    factors = np.ones(len(groups))
    factors[estimated] = np.sqrt(spread[estimated] / red[estimated])
    coupled = factors.copy()
    # rows of Helmert's matrix scaled to the weighted redundancies the plain estimate uses.
    # Where I - H is a projection over these rows (no prior, every group estimated) a row sums
    # to its unweighted sum of 1 - h_ii, so after the scaling the plain step is the coupled
    # one with each row lumped onto its diagonal; otherwise only approximately
    lumped = np.array([float(np.sum(1.0 - hat[:, groups[k]])) for k in estimated])
    step = _coupled_step(matrix * (red[estimated] / lumped)[:, None], spread[estimated], red[estimated])
    plain = np.max(np.abs(np.log(factors)))
    if step is not None and np.max(np.abs(np.log(step)), initial=0.0) <= ACCELERATION * plain:
        coupled[estimated] = step
    return VarianceEstimate(factors, red, coupled)


def _coupled_step(matrix: np.ndarray, spread: np.ndarray, redundancy: np.ndarray) -> np.ndarray | None:
    """The factors (k,) that Helmert's equations ``matrix (theta - 1) = spread - redundancy``
    give the k estimated groups (theta: the variances' ratios, the factors' squares; the
    groups not estimated keep theirs), or None where they give no positive variances. Its
    fixed point is the plain estimate's (spread = redundancy); where groups share redundancy
    the plain step moves each group by only its share of the way (a slow linear iteration:
    the eight-cable robot's inclinometer 1 gained half of its remaining distance a round),
    the coupled step the whole way."""
    try:
        theta = 1.0 + np.linalg.solve(matrix, spread - redundancy)
    except np.linalg.LinAlgError:
        return None
    return np.sqrt(theta) if np.all(np.isfinite(theta)) and np.all(theta > 0.0) else None


def scaled(obs: Observations, factors: np.ndarray) -> Observations:
    """``obs`` with each group's standard deviations multiplied by its factor."""
    return obs.rescaled(obs.sensors.row_factors(factors))


def scaled_sigmas(obs: Observations, factors: np.ndarray) -> np.ndarray:
    """The standard deviations (N, R) of :func:`scaled` alone (no new observations checked:
    the pose entry's, which needs no more)."""
    return obs.sigmas * obs.sensors.row_factors(factors)


def identify_with_noise_scales(
    obs: Observations,
    first: IdentificationResult,
    *,
    convention: FrameConvention,
    options: IdentificationOptions,
    factors0: np.ndarray | None = None,
) -> tuple[IdentificationResult, NoiseScales]:
    """Starting from ``first`` (a fit of ``scaled(obs, factors0)``; ``factors0`` 1 by
    default), estimate the groups' noise factors and refit with the rescaled standard
    deviations, warm-started, until the factors settle. Returns the last accepted fit (its
    std and chi-square under the rescaled noise) and the factors it was fitted with -- the
    two always belong together. A refit is accepted if it is usable (converged, a poor fit,
    or out of iterations: a robust loss converges slowly where the noise is set far too
    low) and does not trade a converged fit for one that is not. A ``first`` that is not
    usable is returned as it is.

    The fixed point sought: factors f whose fit of ``scaled(obs, f)`` shows variance
    components of one, ``variance_estimate(fit(f), scaled(obs, f)).factors = 1`` for every group. Each
    round moves f by the coupled step (:class:`VarianceEstimate`: where groups share
    redundancy, the plain ``f * s(f)`` goes only part of the way), the plain one where that
    is not usable or once a round's plain move did not shrink; it stops at the first
    plain estimate s within :data:`SETTLED` of one (the returned f then needs no plain move
    larger than that), after :data:`MAX_ROUNDS` at most. Each refit starts from the last
    fit's poses and damping. The on-line loop starts it warm: ``factors0`` are the last
    identification's factors and ``first`` a fit under them, so when the window changed by
    a fifth or less the first estimate is settled or one or two re-weightings settle it. The test is on the
    step: a group with little redundancy may creep by less than SETTLED a round and stop
    short of the fixed point (a group whose residuals are mostly shared with another's, as
    the tilts' with the cables' on a six-cable robot, is not estimated: see
    :func:`variance_estimate`)."""
    g = len(obs.sensors.noise_groups)
    used = np.ones(g) if factors0 is None else np.asarray(factors0, dtype=float)
    if first.status not in USABLE:
        return first, NoiseScales(used, np.full(g, np.nan), 0)
    result, rounds, redundancy = first, 0, np.full(g, np.nan)
    coupling, last_move = True, np.inf
    for rounds in range(1, MAX_ROUNDS + 1):
        estimate = variance_estimate(result, scaled(obs, used), options)
        redundancy = estimate.redundancy
        move = np.max(np.abs(np.clip(used * estimate.factors, *FACTOR_RANGE) / used - 1.0))
        if move <= SETTLED:
            break
        coupling = coupling and move < last_move  # a coupled step that did not shrink the plain one: plain from now
        proposal = np.clip(used * (estimate.coupled if coupling else estimate.factors), *FACTOR_RANGE)
        last_move = move
        refit = identify(
            scaled(obs, proposal),
            result.geometry,
            convention=convention,
            free_indices=result.free_indices,
            position0=result.position,
            rotation0=result.rotation,
            options=options,
            model0=result.model,
            damping0=result.damping,
            poses_solved=True,
        )
        if refit.status not in USABLE or (result.status is Status.CONVERGED and refit.status is not Status.CONVERGED):
            break  # keep the last accepted fit, with the factors it was fitted with
        result, used = refit, proposal
    return result, NoiseScales(used, redundancy, rounds)


def per_sample_noise(poses, factors: np.ndarray, sensors) -> np.ndarray:
    """The noise (G,) of one sample the fit's weights imply, per noise group of ``sensors``
    (cables in m, inclinometers 1 and 2 in rad, ...): the factor times the median over the
    poses of a dwell mean's sigma (the median over the group's rows) times the square root
    of its sample count (the fewest over the rows; for white noise the per-sample standard
    deviation; with correlated noise or counts, the white noise that would weigh the same).
    ``poses``: the rest poses (``sigmas`` and ``counts``, one per row of ``sensors``)."""
    groups = sensors.noise_groups
    if not poses:
        return np.full(len(groups), np.nan)
    implied = [
        np.median([np.median(p.sigmas[rows]) * np.sqrt(np.min(p.counts[rows])) for p in poses]) for _, rows in groups
    ]
    return np.asarray(factors, dtype=float) * np.array(implied)


POSE_VARIABLES = ("x", "y", "z", "roll", "pitch", "yaw")
FOLLOWS = 0.5  # a residual "follows" a pose variable whose correlation with it exceeds this


def _pose_variables(position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """(N, 6): position (m, frame A) and roll, pitch, yaw (rad, ZYX angles of B in A)."""
    return np.column_stack([position, roll_pitch_yaw(rotation)])


def _column_factor_step(result: IdentificationResult, obs: Observations, options: IdentificationOptions) -> np.ndarray:
    """One variance-component estimate per measurement column (R,): cables 1-m, then each
    other sensor's rows (1 where a column has too little redundancy)."""
    r, weight, redundancy = _redundancy(result, obs, options)
    redundancy = np.sum(redundancy, axis=0)
    spread = np.sum(weight * r**2, axis=0)
    return np.where(redundancy >= MIN_REDUNDANCY, np.sqrt(spread / np.maximum(redundancy, 1e-300)), 1.0)


DIAGNOSIS_ROUNDS = 12  # refits of the per-column variance components when a misfit is described
TIED = 0.8  # a second column whose factor is within this fraction of the largest is named too


def column_factors(
    result: IdentificationResult, obs: Observations, *, convention: FrameConvention, options: IdentificationOptions
) -> np.ndarray:
    """Variance components (R,) per measurement column, iterated with refits: a model error
    on one sensor ends up on its own column, although a single fit spreads it over the others
    (the tilts are mostly spent on the poses, so they take up what a cable's error turns the
    pose by). Costs up to :data:`DIAGNOSIS_ROUNDS` warm-started fits: for diagnosis only."""
    total, fit = np.ones(obs.sensors.rows), result
    for _ in range(DIAGNOSIS_ROUNDS):
        rescaled = obs.rescaled(total)
        step = _column_factor_step(fit, rescaled, options)
        total = np.clip(total * step, *FACTOR_RANGE)
        if np.max(np.abs(step - 1.0)) <= SETTLED:
            break
        rescaled = obs.rescaled(total)
        refit = identify(
            rescaled,
            fit.geometry,
            convention=convention,
            free_indices=fit.free_indices,
            position0=fit.position,
            rotation0=fit.rotation,
            options=options,
            model0=fit.model,
            damping0=fit.damping,
            poses_solved=True,
        )
        if refit.status not in (Status.CONVERGED, Status.POOR_FIT):
            break
        fit = refit
    return total


def describe_misfit(
    result: IdentificationResult, obs: Observations, *, convention: FrameConvention, options: IdentificationOptions
) -> str:
    """Where residuals exceed the dwells' own noise (``obs``: as the dwells gave it), in
    words: the measurement column(s) with the largest factor (:func:`column_factors`), and
    the pose variable the residual follows, if any (a sign of what the model lacks: a
    pulley, a stretching cable, a bias or scale of an inclinometer)."""
    factors = column_factors(result, obs, convention=convention, options=options)
    order = np.argsort(factors)[::-1]
    column = int(order[0])
    names = obs.sensors.row_labels
    where = f"{names[column]} ({factors[column]:.2g} x the noise its dwells show)"
    if factors[order[1]] >= TIED * factors[column]:
        where += f" and {names[order[1]]} ({factors[order[1]]:.2g} x; the data hardly tell them apart)"
    pred = predict(result.geometry, result.position, result.rotation, obs.stretch)
    r = obs.sensors.difference(pred.values, obs.values) / obs.sigmas
    variables = _pose_variables(result.position, result.rotation)
    if len(r) >= 5 and np.std(r[:, column]) > 0:
        corr = np.array([abs(np.corrcoef(r[:, column], v)[0, 1]) if np.std(v) > 0 else 0.0 for v in variables.T])
        j = int(np.argmax(corr))
        if corr[j] > FOLLOWS:
            where += f", its residual following the platform's {POSE_VARIABLES[j]} (correlation {corr[j]:.2f})"
    return f"residuals above the noise, most on {where}: model error or noise set too low"
