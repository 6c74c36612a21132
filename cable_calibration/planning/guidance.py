"""The next poses on-line: where the robot should rest next, given the poses it has.

A :class:`GuidanceJob` is a snapshot of what the loop knows (the geometry in use, its
window's information factors, the prior, a rest pose's measurement noise) and
:func:`suggest` is pure, so the node runs it off its executor. The candidates are random
poses of the workspace feasible at the geometry in use and at :data:`ENSEMBLE` - 1
geometries drawn from its covariance (the window's and the prior's information), with
every static tension ``workspace.tension_margin`` standard deviations of the geometry in
use's uncertainty inside the limits (the plan's rule), and at least
``workspace.min_tension_margin`` newtons. That uncertainty is the window's covariance once
the geometry in use was fitted on the window (``fitted``), and the prior's before (the
nominal among a first calibration's poses: centimetres, however many poses the window
holds), so that the suggestions keep away from the limits the real robot may reach first;
once calibrated, the draws are micrometres and the margin is the floor (:mod:`.candidates`).
They are also the workspace samples the criterion averages the pose error over
(:mod:`.criterion`). The suggestions are the greedy design of ``guidance.count`` poses on the window's information
(:mod:`.selection`): the first is the single pose that would most lower the criterion, the
next the best given the first, and so on. With them come the predicted error now and the
share of the predicted pose variance the first would remove (``gain``).

Change-aware: after a change is found, the loop passes the parameters of the groups it
names (as columns of ``emphasis``: a column picks a parameter, in metres, an angle times a
length). The I-criterion's weights then become ``M / tr(M C) + w E / tr(E C)``, ``E = emphasis emphasis^T``: the
variance of the suspected groups counts ``guidance.change_weight`` times the pose variance,
both as they are now, so that the suggestions are the poses that best resolve them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..estimation.observability import information, information_factors
from ..model.geometry import Geometry
from ..model.robot import Physics, Workspace
from ..setting import setting
from .candidates import Uncertainty, candidate_poses, ensemble
from .criterion import PredictedError, pose_error_model, predicted_error, prior_information
from .selection import CRITERIA, Scenario, greedy, with_ridge

ENSEMBLE = 4  # the geometry in use and 3 drawn from its covariance: the candidates are feasible at all


@dataclass(frozen=True)
class GuidanceSettings:
    """How the node suggests its next poses (see the module docstring)."""

    enabled: bool = setting(
        True,
        "",
        "Publish ~/next_poses, the poses that would most improve the calibration given the window, refreshed after "
        "each identification and each new rest pose (off the executor, in a process of its own).",
    )
    count: int = setting(5, "poses", "Poses suggested on ~/next_poses, best first.", low=1)
    candidates: int = setting(
        400,
        "poses",
        "Random feasible poses of the workspace the suggestions are chosen from (and the predicted pose error is "
        "averaged over).",
        low=10,
    )
    criterion: str = setting(
        "i_optimal",
        "",
        "What the suggestions improve: i_optimal, the predicted mean platform-pose variance over the workspace, or "
        "d_optimal, the information's log-determinant.",
        choices=CRITERIA,
    )
    change_weight: float = setting(
        3.0,
        "",
        "After a change is found, the variance of the parameter groups it names counts this many times the predicted "
        "pose variance in what the suggestions improve (0: no emphasis).",
        low=0.0,
    )


@dataclass(frozen=True)
class GuidanceJob:
    """What :func:`suggest` needs: the ``geometry`` in use and its ``free`` parameters (indices
    into its vector); the window's information factors over them (``factors`` (N, r, P),
    weighted by the noise the loop uses); the prior's standard deviations on them
    (``prior_sigma`` (P,), inf: none); one rest pose's measurement standard deviations
    (``sigmas``, in the order of the observations' values); where poses may go
    (``workspace``, ``physics``); the ``settings``; the ``seed`` of the candidates' draw;
    the suspected groups' coordinates (``emphasis`` (P, d), or None); a ``generation``
    the caller tells results apart by; and whether the geometry was ``fitted`` on the
    window (else it is off by the prior's uncertainty, not the window's: see :func:`suggest`)."""

    geometry: Geometry
    free: np.ndarray
    factors: np.ndarray
    prior_sigma: np.ndarray
    sigmas: np.ndarray
    workspace: Workspace
    physics: Physics
    settings: GuidanceSettings = GuidanceSettings()
    seed: int = 0
    emphasis: np.ndarray | None = None
    generation: int = 0
    fitted: bool = True


@dataclass(frozen=True)
class Suggestions:
    """The next poses, best first (``position`` (K, 3) of B's origin in A, metres; ``rotation``
    (K, 3, 3) B to A), the ``predicted`` error of the window now, the share (0..1) of the
    predicted pose variance the first suggestion removes (``gain``), and the job's
    ``generation``."""

    position: np.ndarray
    rotation: np.ndarray
    predicted: PredictedError
    gain: float
    generation: int


def _weights(combined: np.ndarray, covariance: np.ndarray, emphasis: np.ndarray | None, weight: float) -> np.ndarray:
    """The I-criterion's weights, with the suspected groups' variance emphasized (see the
    module docstring)."""
    if emphasis is None or weight <= 0:
        return combined
    suspect = emphasis @ emphasis.T
    return combined / np.trace(combined @ covariance) + weight * suspect / np.trace(suspect @ covariance)


def suggest(job: GuidanceJob) -> Suggestions:
    """The suggestions of ``job`` (see the module docstring)."""
    rng = np.random.default_rng(job.seed)
    settings, geometry, free = job.settings, job.geometry, job.free
    prior = prior_information(job.prior_sigma)
    window = prior + information(job.factors)
    # Feasible also at geometries the window cannot yet tell from the one in use, and with
    # the tension margin of the uncertainty of the geometry in use: the window's once it was
    # fitted on it; before that (the nominal among a first calibration's poses, the geometry
    # before a change among the poses since) the prior's, however many poses the window holds.
    spread = np.linalg.pinv(window, hermitian=True)
    uncertainty = Uncertainty(free, spread if job.fitted else np.linalg.pinv(prior, hermitian=True))
    drawn = ensemble(geometry, free, spread, ENSEMBLE, rng)
    position, rotation = candidate_poses(drawn, settings.candidates, rng, job.workspace, job.physics, uncertainty)
    factors = information_factors(geometry, position, rotation, job.sigmas)[:, :, free]
    model = pose_error_model(geometry, position, rotation, free)
    known = with_ridge(window, factors)
    covariance = np.linalg.inv(known)
    weights = _weights(model.combined, covariance, job.emphasis, settings.change_weight)
    scenario = Scenario(factors, weights, known, model, len(job.factors))
    chosen = greedy([scenario], min(settings.count, len(factors)), settings.criterion)
    now = predicted_error(model, known)
    first = factors[chosen[0]]
    after = predicted_error(model, known + first.T @ first)
    gain = 1.0 - (after.combined / now.combined) ** 2 if now.combined > 0 else 0.0
    return Suggestions(position[chosen], rotation[chosen], now, float(gain), job.generation)
