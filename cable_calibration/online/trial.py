"""One identification's trial, pure: it touches no shared state, so the node runs it off its
subscription thread (:mod:`.calibrator` prepares the :class:`~.loop_types.Job` and installs
the :class:`~.loop_types.Outcome`).

:func:`run_job` is a sequence of named steps: choose the held-out poses (:func:`_holdout`),
start the trial (from the geometry in use, or in a recovery from the geometry before the
change as a prior: :func:`~.recovery.trial_start`), fit the other poses (:func:`_fit`),
score the held-out poses under the new and the current geometry (:func:`_score_held_out`),
the information and covariance of the fit (:func:`information_at`, the one function for
both the trial and the refit), apply the acceptance rules, and refit on every pose when the
validation covers it (:func:`_refit`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.stats import chi2 as chi2_distribution

from ..estimation.blas_threads import on_one_thread
from ..estimation.identification import IdentificationOptions, IdentificationResult, Prior, identify
from ..estimation.lm import loss_function
from ..estimation.noise_components import USABLE, NoiseScales, describe_misfit, identify_with_noise_scales, scaled
from ..estimation.observability import information, information_factors
from ..estimation.residuals import explain
from ..model.geometry import Geometry
from ..model.measurement import Observations
from ..model.pose_refinement import refine_poses
from ..model.rotations import log_so3
from ..model.sparse_model import ModelPoint, model_point
from .acceptance import Decision, HoldoutScore, judge
from .drift import corrected, estimate_rates
from .loop_types import Job, Outcome, TrialStart
from .recovery import trial_start

RATE_ROUNDS = 3  # refits at most while the creep estimate settles (it is linear: one usually does)
REFIT_P = 1e-3  # a refit on every pose is covered by the trial's validation unless it moves this improbably far


@on_one_thread  # every step's linear algebra is small (estimation.blas_threads)
def run_job(job: Job) -> Outcome:
    """Identify on the window less its held-out poses, judge the held-out poses under the new
    and the current geometry, and apply the acceptance rules. What is installed is the fit
    the held-out poses judged, refitted on every pose when the validation covers the refit
    (:func:`_refit`: it stays within the validated fit's uncertainty); else the validated
    fit itself, whose held-out poses then stay unseen and validate the next estimate.

    In a recovery with a prior, :func:`~.recovery.trial_start` first picks the parameters
    the change freed. Where the creep of offsets is followed, the readings are corrected to
    the job's stamp with the rates, and the rates are refitted with the geometry
    (:mod:`.drift`)."""
    n = len(job.observations)
    if job.stamps is None:
        job = replace(job, stamps=np.full(n, job.stamp))
    hold = _holdout(job.unseen, job.rules.holdout_fraction, job.rules.min_holdout)
    train = np.setdiff1d(np.arange(n), hold)
    obs = corrected(job.observations, job.stamps, job.stamp, job.rates.rates)
    start = _starting_point(job, obs, train)
    if start.refusal:
        decision = Decision(False, (start.refusal,), HoldoutScore.none())
        return Outcome(
            job,
            None,
            decision,
            release=start.release,
            train=train[:0] if start.misplaced else None,
            misplaced=start.misplaced,
        )
    obs, trial, scales, rates = _fit(job, train, start)
    if trial.status not in USABLE:  # a poor fit is still a geometry to validate
        decision = Decision(False, (f"identification {trial.status.value}: {trial.message}",), HoldoutScore.none())
        return Outcome(job, trial, decision, scales=scales, rates=rates, release=start.release)
    position, rotation = start.position.copy(), start.rotation.copy()
    position[train], rotation[train] = trial.position, trial.rotation
    score, position, rotation, held_model = _score_held_out(job, obs, trial, scales, hold, position, rotation)
    free = job.convention.free(trial.geometry.layout)
    prior = start.options.prior
    model = _window_model(n, ((train, trial.model), (hold, held_model)))
    factors, covariance = information_at(trial.geometry, obs, scales, position, rotation, free, prior, train, model)
    score = _with_expected(score, obs, factors[hold], covariance)
    misfit = _misfit(job, trial, obs.subset(train), scales, start.options)
    decision = judge(trial, job.nominal, start.rules, score, misfit)
    result = trial
    if decision.accepted and len(hold):
        refit = _refit(job, obs, trial, scales, position, rotation, start.options, covariance, model)
        if refit is not None:  # the validation covers it: install the estimate on every pose
            result, scales, position, rotation = refit
            train = np.arange(n)
            factors, covariance = information_at(
                result.geometry, obs, scales, position, rotation, free, prior, model=result.model
            )
    nominal = explain(job.nominal, obs, position, rotation) if decision.accepted else None
    return Outcome(
        job, result, decision, factors, nominal, scales, rates, start.release, train, position, rotation, covariance
    )


def for_parent(outcome: Outcome) -> Outcome:
    """``outcome`` as the node's identification process sends it back: without its job (the
    node holds it and gives it back) and without the fit's measurement model
    (:attr:`~.identification.IdentificationResult.model`, the values and Jacobians at every
    pose, 90-120 KB: what this job's warm refits start from; the loop installs the geometry,
    its std, residuals and the outcome's factors, never the model)."""
    result = None if outcome.result is None else replace(outcome.result, model=None)
    return replace(outcome, job=None, result=result)


def _holdout(unseen: np.ndarray, fraction: float, minimum: int = 1) -> np.ndarray:
    """Indices held out of the trial fit: ``fraction`` of the window, at least ``minimum``,
    spread evenly over the poses the current geometry was not fitted on (a pose it was
    fitted on would favour it unfairly), and at most half of them: the other half goes into
    the trial, so that what the held-out poses judge is what the new poses did to the
    estimate (holding out all of them would leave the trial the current geometry again)."""
    candidates = np.flatnonzero(unseen)
    if fraction <= 0 or len(unseen) < 5 or len(candidates) == 0:
        return np.arange(0)
    k = min(max(minimum, int(round(fraction * len(unseen)))), len(candidates) // 2)
    if k == 0:
        return np.arange(0)
    return np.unique(candidates[np.round(np.linspace(0, len(candidates) - 1, k)).astype(int)])


def _starting_point(job: Job, obs: Observations, train: np.ndarray) -> TrialStart:
    """From the geometry in use and the window's poses, or in a recovery as it says."""
    if job.recovery is None:
        return TrialStart(job.options, job.rules, job.current, job.position, job.rotation)
    return trial_start(job, obs, train)


def _fit(job: Job, train: np.ndarray, start: TrialStart):
    """The fit of the ``train`` poses from ``start``: first under the noise of the current
    geometry's fit, with the creep of the offsets refitted where it is followed (before the
    noise factors are, which would otherwise take a creep for noise), then under the noise
    its residuals show. Returns the observations corrected for the creep found, the fit,
    its noise scales and the creep. It fits the convention's free parameters (with pulleys, the
    radii under their prior)."""
    kw = dict(convention=job.convention, options=start.options)
    raw, stamps, rates = job.observations, job.stamps, job.rates
    obs = corrected(raw, stamps, job.stamp, rates.rates)
    p0, r0 = start.position[train], start.rotation[train]
    first = identify(
        scaled(obs.subset(train), job.noise_factors),
        start.geometry,
        position0=p0,
        rotation0=r0,
        **kw,
    )
    for _ in range(RATE_ROUNDS if job.track_drift else 0):
        if first.status not in USABLE:
            break
        est = estimate_rates(
            first.geometry,
            scaled(obs.subset(train), job.noise_factors),
            first.position,
            first.rotation,
            stamps[train],
            job.stamp,
            job.convention,
            rates.rates,
            rates.tracked,
        )
        std = np.where(np.isfinite(est.std), est.std, np.inf)
        settled = np.array_equal(est.tracked, rates.tracked) and np.all(np.abs(est.rates - rates.rates) <= 0.1 * std)
        rates = est
        if settled:
            break
        obs = corrected(raw, stamps, job.stamp, rates.rates)
        first = identify(
            scaled(obs.subset(train), job.noise_factors),
            first.geometry,
            position0=first.position,
            rotation0=first.rotation,
            free_indices=first.free_indices,
            **kw,
        )
    fit, scales = identify_with_noise_scales(obs.subset(train), first, factors0=job.noise_factors, **kw)
    return obs, fit, scales, rates


def _score_held_out(
    job: Job,
    obs: Observations,
    trial: IdentificationResult,
    scales: NoiseScales,
    hold: np.ndarray,
    position: np.ndarray,
    rotation: np.ndarray,
) -> tuple[HoldoutScore, np.ndarray, np.ndarray, ModelPoint | None]:
    """The held-out poses ``hold`` judged under the trial's geometry and the current one,
    both under the noise the trial's residuals show, each with its own creep (``obs``: the
    window corrected for the trial's). Returns the score, the window's poses with the
    held-out ones those the trial's geometry gives them, and the trial geometry's
    measurement model at those held-out poses (None without any)."""
    if not len(hold):
        return HoldoutScore.none(), position, rotation, None
    mine = scaled(obs.subset(hold), scales.factors)
    theirs = scaled(corrected(job.observations, job.stamps, job.stamp, job.rates.rates).subset(hold), scales.factors)
    new, current = (trial.geometry, mine), (job.current, theirs)
    score, p_hold, r_hold, model = _holdout_score(new, current, position[hold], rotation[hold], job.options)
    position[hold], rotation[hold] = p_hold, r_hold
    return score, position, rotation, model


def _holdout_score(new, current, position, rotation, options):
    """The paired comparison of two models on the held-out poses: ``new`` and ``current`` are
    (geometry, observations corrected for that model's creep), ``position``/``rotation`` the
    poses to start from. Returns the score, the poses the new geometry gives them and its
    measurement model there."""
    s_new, p_new, r_new, model = _pose_scores(new[0], new[1], position, rotation, options)
    s_cur, p_cur, r_cur, _ = _pose_scores(current[0], current[1], position, rotation, options, full=False)
    shift = float(np.sqrt(np.mean(np.sum((p_new - p_cur) ** 2, axis=1))))
    turn = float(np.sqrt(np.mean(np.sum(log_so3(np.einsum("nij,nkj->nik", r_new, r_cur)) ** 2, axis=1))))
    return HoldoutScore.of(s_new, s_cur, shift, turn), p_new, r_new, model


def _pose_scores(
    geometry: Geometry, obs: Observations, position, rotation, options: IdentificationOptions, full: bool = True
):
    """Each held-out pose fitted with ``geometry`` fixed: its score (the sum over its
    residuals of the fit's loss, in standard deviations: unbounded, so no cap makes two
    wrong geometries alike), the pose found and the measurement model there (``full``: with
    its geometry Jacobian; else the values and the pose's Jacobian only, the same numbers)."""
    position, rotation, _ = refine_poses(geometry, obs, position, rotation)
    inv_stretch = obs.inv_stretch
    model = model_point(geometry, position, rotation, inv_stretch, geometry_jacobian=full)
    r = obs.sensors.difference(model.values, obs.values) / obs.sigmas
    score = np.sum(loss_function(options.loss, options.loss_scale, r)[0], axis=1)
    return score, position, rotation, model


def _window_model(n: int, parts) -> ModelPoint | None:
    """The measurement model at the ``n`` window poses put together from models at parts of
    it: ``parts`` pairs (pose indices, the model at those poses, or None: then None; an
    empty part needs none)."""
    parts = [(index, model) for index, model in parts if len(index)]
    if not parts or any(model is None for _, model in parts):
        return None
    first = parts[0][1]
    stacked = ModelPoint(*(np.empty((n,) + a.shape[1:]) for a in first))
    for index, model in parts:
        for whole, part in zip(stacked, model):
            whole[index] = part
    return stacked


def information_at(
    geometry: Geometry,
    obs: Observations,
    scales: NoiseScales,
    position: np.ndarray,
    rotation: np.ndarray,
    free: np.ndarray,
    prior: Prior | None,
    used: np.ndarray | None = None,
    model: ModelPoint | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Every window pose's information factors (N, R - 6, P) over the parameters ``free`` at
    ``geometry`` and the poses found for it (``position`` (N, 3) m, ``rotation`` (N, 3, 3) B
    to A), under the noise ``scales`` found and with the cables' stretch, and the covariance
    (P, P) of those parameters from the poses ``used`` (default: all) and the ``prior``.
    ``model``: the measurement model there, if at hand (not evaluated again)."""
    sigmas = scaled(obs, scales.factors).sigmas
    factors = information_factors(geometry, position, rotation, sigmas, obs.stretch, model)[:, :, free]
    return factors, covariance_of(factors if used is None else factors[used], prior, free)


def covariance_of(factors: np.ndarray, prior: Prior | None = None, free: np.ndarray | None = None) -> np.ndarray:
    """The covariance (P, P) that poses of information factors ``factors`` (N, R - 6, P) and
    the ``prior`` on the parameters ``free`` give (a pseudo-inverse: the window need not
    determine every parameter)."""
    info = information(factors)
    if prior is not None:
        info = info + np.diag(1.0 / prior.sigma[free] ** 2)
    return np.linalg.pinv(info)


def _with_expected(score: HoldoutScore, obs: Observations, held_out: np.ndarray, covariance: np.ndarray):
    """The score with the chi-square a held-out pose is expected to show: its R - 6 net
    equations, and the fit's uncertainty (``held_out``: their factors)."""
    if not len(held_out):
        return score
    expected = float(obs.sensors.net_equations) + np.einsum("nki,ij,nkj->n", held_out, covariance, held_out)
    return replace(score, expected=float(np.mean(expected)))


def _misfit(job: Job, trial: IdentificationResult, obs: Observations, scales: NoiseScales, options) -> str | None:
    """The model error the trial's fit of ``obs`` shows, in words, when its noise scales
    exceed the rules' ``misfit_factor``; else None."""
    if np.max(scales.factors) > job.rules.misfit_factor:
        return describe_misfit(trial, obs, convention=job.convention, options=options)
    return None


def _refit(
    job: Job,
    obs: Observations,
    trial: IdentificationResult,
    scales: NoiseScales,
    position,
    rotation,
    options,
    covariance,
    model=None,
):
    """The validated trial refitted on every window pose (held-out ones included), if the
    validation covers it: if it moves from the trial by no more than the trial's own
    uncertainty allows (the chi-square of the move in the trial's covariance below its 1 -
    :data:`REFIT_P` quantile; adding a fifth more poses moves an estimate by about half its
    standard deviation). Otherwise None, and the trial itself is installed. Returns (fit,
    noise scales, poses, rotations). ``model``: the trial geometry's measurement model at
    ``position``/``rotation``, if at hand (:func:`_window_model`)."""
    kw = dict(convention=job.convention, options=options)
    first = identify(
        scaled(obs, scales.factors),
        trial.geometry,
        position0=position,
        rotation0=rotation,
        free_indices=trial.free_indices,
        model0=model,
        damping0=trial.damping,
        poses_solved=True,
        **kw,
    )
    if first.status not in USABLE:
        return None
    refit, refit_scales = identify_with_noise_scales(obs, first, factors0=scales.factors, **kw)
    if not refit.success:
        return None
    free = job.convention.free(trial.geometry.layout)  # the covariance's parameters
    move = (refit.geometry.to_vector() - trial.geometry.to_vector())[free]
    distance = float(move @ np.linalg.lstsq(covariance, move, rcond=None)[0])
    if not distance <= chi2_distribution.isf(REFIT_P, len(free)):
        return None
    return refit, refit_scales, refit.position, refit.rotation
