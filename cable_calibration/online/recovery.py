"""Recovery from a change: its start, its trials and its end.

After a change (:mod:`.change_detection`) the loop identifies again on the poses of the
changed robot alone, started from the geometry before the change. The loop's memory of it
is a :class:`~.loop_types.Recovery`; the functions here are the steps of its course, which
the calibrator calls:

- :func:`begin`: the window's poses before the change point leave for an archive (kept for
  diagnostics and the state file until the change is confirmed), and the recovery starts
  from the geometry in use with its standard deviations. Until an estimate of the changed
  robot is accepted the change detector waits (:func:`holds_detector`).
- :func:`trial_start`: while the poses since the change are too few to determine every
  parameter, the geometry before it is a prior on the parameters the change did not touch;
  which it touched is chosen again on each trial (:func:`~.release.choose_release`) until
  the change is resolved and the window holds ``window.min_poses``. A trial whose first
  poses the changed robot's fit cannot explain says the change began later.
- its end: an accepted estimate of the changed robot resolves it (:func:`resolve`: what
  changed, in words; the archive is forgotten; the prior stays until the window is full of
  the changed robot's poses). A rejected trial may say more (:func:`after_rejection`): the
  change began later (:func:`move_change_point`), the geometry before it explains the poses
  since (:func:`false_alarm`: the archive comes back), or, once it is resolved, the window
  is full of the changed robot's poses or the refused fit pulls what the prior holds away
  from it (:func:`contradicts_prior`: the groups it was resolved with no longer fit): the
  prior is dropped. Any other refusal keeps it.
"""

from __future__ import annotations

from dataclasses import replace
from enum import Enum
from typing import Callable

import numpy as np
from scipy.stats import chi2 as chi2_distribution

from ..model.geometry import FrameConvention, Geometry
from ..model.measurement import Observations
from .change_detection import NAMING_P, Change
from .drift import advanced
from .loop_types import Event, Job, Outcome, Recovery, TrialStart
from .release import choose_release, name_change, recovery_prior
from .rest_poses import RestPose
from .window import PoseWindow

MISPLACED = 25.0  # chi-square per pose (2 dof) above which a pose at the start of a recovery is not the changed robot's


# --- its start ------------------------------------------------------------------------
def begin(change: Change, window: PoseWindow, geometry: Geometry, std: np.ndarray) -> tuple[Recovery, Event]:
    """A change found: the window's poses before it leave for the archive (identification
    restarts on the poses since), and the recovery begins from ``geometry``, the one in use,
    with its standard deviations ``std``. Returns the recovery and its event."""
    text = f"change found since stamp {change.since:.3f} ({change.poses} poses show it): probably {change.describe()}"
    archived = tuple(e.pose for e in window.entries if e.pose.start < change.since)
    window.retain(lambda e: e.pose.start >= change.since)
    return Recovery(change, geometry, std.copy(), archived, text), Event("change_found", change.found_at, text)


def holds_detector(recovery: Recovery | None) -> bool:
    """Whether the change detector waits: a change was found and no estimate of the changed
    robot accepted yet (the geometry in use is not the changed robot's)."""
    return recovery is not None and not recovery.resolved


def rechooses(recovery: Recovery | None, poses: int, min_poses: int) -> bool:
    """Whether a trial on ``poses`` window poses in ``recovery`` chooses again which groups
    the change moved: until the change is resolved, and while the poses since it are fewer
    than ``min_poses``."""
    return recovery is not None and (not recovery.resolved or poses < min_poses)


# --- its trials -----------------------------------------------------------------------
def trial_start(job: Job, obs: Observations, train: np.ndarray) -> TrialStart:
    """How the trial of ``job`` (in a recovery) starts, fitting the poses ``train`` of the
    window's observations ``obs`` (corrected for the creep followed): with the geometry
    before the change as a prior on what the change did not move, and, when the groups are
    chosen again, from the fit of the groups chosen. The data alone are ill-conditioned by
    design (the poses since the change determine the freed groups, the prior the rest), so
    the rules' condition limit is lifted (the solver still refuses a singular whole)."""
    rec = job.recovery
    rules = replace(job.rules, max_condition=np.inf)
    mean = rec.prior_mean if rec.prior_mean is not None else rec.before
    geometry, position, rotation, release = job.current, job.position, job.rotation, None
    if rec.resolved and not job.rechoose:  # what the change moved is known: the prior holds the rest
        indices = rec.release
    else:
        # From the geometry before the change, which the poses since are judged against.
        before = advanced(rec.before, job.rates.rates, job.stamp - rec.change.since)
        release = choose_release(
            obs.subset(train), position[train], rotation[train], before, rec.before_std, job.convention, job.options
        )
        if release.fit is None:
            refusal = f"no parameter group explains the change (fits tried: {release.costs()})"
            return TrialStart(job.options, rules, release=release, refusal=refusal)
        # Poses at the start that the changed robot's fit cannot explain were the robot
        # before the change (the change point came one pose early): they go to the archive.
        late = _before_the_change(release.fit, job.stamps[train])
        if late:
            refusal = f"the change began {late} poses later than found: they join the poses before it"
            return TrialStart(job.options, rules, release=release, refusal=refusal, misplaced=late)
        indices, mean = release.indices, release.mean
        geometry = release.fit.geometry
        position, rotation = position.copy(), rotation.copy()
        position[train], rotation[train] = release.fit.position, release.fit.rotation
    options = replace(job.options, prior=recovery_prior(mean, rec.before_std, indices))
    return TrialStart(options, rules, geometry, position, rotation, release)


def _before_the_change(fit, stamps: np.ndarray) -> int:
    """How many of the earliest poses of ``fit`` (in the order of their ``stamps``) the
    changed robot's fit leaves far above the noise (:data:`MISPLACED`), counted from the
    first pose on until one fits; 0 if that is half of them or more."""
    chi2 = np.sum(fit.residuals**2, axis=1)
    count = 0
    for i in np.argsort(stamps):
        if chi2[i] <= MISPLACED:
            break
        count += 1
    return count if count < len(stamps) // 2 else 0


# --- its end --------------------------------------------------------------------------
def resolve(
    recovery: Recovery, outcome: Outcome, convention: FrameConvention, window_full: bool
) -> tuple[Recovery | None, Event | None]:
    """An accepted estimate of the changed robot, installed. The first says what changed and
    forgets the archive (the change is confirmed); a later one that names the change
    otherwise (more poses tell an anchor from an offset, a remount from a zero shift) says so
    again. Returns the recovery as it goes on (None once the window is full of poses of the
    changed robot: the prior is no longer needed) and the event, if one is said."""
    rec, release, event = recovery, outcome.release, None
    if release is not None and (not rec.resolved or release.words != rec.named):
        result = outcome.result
        named = name_change(rec.before, rec.before_std, result.geometry, result.std, convention, release.sets)
        words = "; ".join(g.describe() for g in named) if named else "no parameter moved significantly"
        revised = " (revised)" if rec.resolved else ""
        text = f"change since stamp {rec.change.since:.3f} resolved{revised}: {words}"
        event = Event("change_resolved", outcome.job.stamp, text)
        freed = tuple(release.indices)
        rec = replace(rec, archived=(), resolved=True, release=freed, prior_mean=release.mean, named=release.words)
    elif not rec.resolved:  # resolved on the poses since the change alone
        rec = replace(rec, archived=(), resolved=True)
    # The prior stays until the window is full of the changed robot's poses (or the
    # release it was resolved with stops fitting: see after_rejection).
    return (None if window_full else rec), event


class Turn(Enum):
    """What a rejected trial says of the recovery it ran in."""

    NOTHING = "nothing"
    BEGAN_LATER = "the change began later"  # its first poses were the robot before it: the change point moves on
    FALSE_ALARM = "false alarm"  # the geometry before the change explains the poses since
    PRIOR_DROPPED = "prior dropped"  # the window is full, or the prior is contradicted: identify on the data alone


def after_rejection(recovery: Recovery | None, outcome: Outcome, current: bool, window_full: bool) -> Turn:
    """What a rejected ``outcome`` says of ``recovery``, the one in course (``current``: the
    outcome was prepared from this window and geometry, not stale; ``window_full``: the
    window holds ``window.size`` poses, all of the changed robot since :func:`begin` archived
    the others). Once the change is resolved the prior stays, whatever a refusal's reason (no
    practical gain, too few held-out poses...), until the window is full or the refused fit
    shows the prior wrong (:func:`contradicts_prior`)."""
    if recovery is None or outcome.job.recovery is not recovery:
        return Turn.NOTHING
    release = outcome.release
    if current and outcome.misplaced:
        return Turn.BEGAN_LATER
    if (
        current
        and not recovery.resolved
        and release is not None
        and release.fit is None
        and not release.sets
        and np.isfinite(release.tried.get("none", np.nan))
    ):
        return Turn.FALSE_ALARM
    if recovery.resolved and (
        window_full or (current and not outcome.job.rechoose and contradicts_prior(recovery, outcome))
    ):
        return Turn.PRIOR_DROPPED
    return Turn.NOTHING


def contradicts_prior(recovery: Recovery, outcome: Outcome) -> bool:
    """Whether the fit of ``outcome`` (made, once the change is resolved, with the geometry
    before it as a prior on what the change did not move) moved the parameters the prior
    holds further from its mean than the prior allows: their chi-square in prior standard
    deviations above its 1 - NAMING_P quantile. Where the prior is right the fit's departure
    from its mean has a variance below the prior's (the prior's less the fit's), so the test
    is conservative; where the change moved a group the resolution did not free, the poses
    pull that group away."""
    result = outcome.result
    prior = recovery_prior(
        recovery.prior_mean if recovery.prior_mean is not None else recovery.before,
        recovery.before_std,
        recovery.release,
    )
    if result is None or prior is None:
        return False
    held = np.isfinite(prior.sigma)
    z = (result.geometry.to_vector() - prior.mean.to_vector())[held] / prior.sigma[held]
    moved = int(np.count_nonzero(z))  # parameters the convention fixes stay at the mean: no degree of freedom
    return moved > 0 and float(z @ z) > chi2_distribution.isf(NAMING_P, moved)


def move_change_point(recovery: Recovery, window: PoseWindow, count: int) -> Recovery:
    """The first ``count`` window poses since the change were the robot before it: they join
    the archive, and the change begins at the next one."""
    entries = sorted(window.entries, key=lambda e: e.pose.start)
    moved, kept = entries[:count], entries[count:]
    since = kept[0].pose.start if kept else recovery.change.since
    window.retain(lambda e: e in kept)
    change = replace(recovery.change, since=since, poses=max(recovery.change.poses - count, 1))
    return replace(recovery, change=change, archived=recovery.archived + tuple(e.pose for e in moved))


def false_alarm(
    recovery: Recovery, offer: Callable[[RestPose], None], window: PoseWindow, stamp: float
) -> tuple[set[tuple[float, float]], Event]:
    """The poses since a 'change' are explained by the geometry before it: the archived
    poses go back (through ``offer``, the loop's intake). Returns the keys of the window
    poses the geometry in use was fitted on (those before the change) and the event (at
    ``stamp``, s)."""
    since = recovery.change.since
    explained = "the geometry before it explains the poses since; window restored"
    text = f"change since stamp {since:.3f} not confirmed: {explained}"
    for pose in recovery.archived:
        offer(pose)
    return {e.pose.key for e in window.entries if e.pose.end <= since}, Event("false_alarm", stamp, text)
