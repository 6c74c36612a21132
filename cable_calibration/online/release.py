"""After a change: which parameters it freed, and what changed, in words.

While the poses of the changed robot are too few to determine every parameter, the
geometry before the change is a prior on the parameters the change did not touch
(:mod:`.recovery`). Which did it touch? A few poses after a change, the linear test at
detection (:mod:`.change_detection`) often cannot tell an anchor from the platform point and
the offset of the same cable; nonlinear fits on the poses since the change can.
:func:`choose_release` tries the groups greedily (each anchor, platform point and offset,
the inclinometer block turned, the inclinometers' zero), each freeing its parameters and
holding the rest to their prior, and keeps a group while it explains the poses
significantly better; each round fits only the :data:`FITTED_PER_ROUND` sets whose linear
score (:func:`linear_scores`, at the round's fit) is the best, not every group.
:func:`name_change` says, once a geometry of the changed robot is
accepted, which groups moved and by how much, with their uncertainty.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.stats import chi2 as chi2_distribution

from ..errors import InsufficientDataError
from ..estimation.identification import IdentificationOptions, IdentificationResult, Prior, identify
from ..estimation.observability import projected_residuals
from ..model.geometry import FrameConvention, Geometry
from ..model.measurement import Observations
from ..model.pose_refinement import refine_poses
from ..model.rotations import exp_so3
from .change_detection import MAX_NAMED, NAMING_P, GroupChange, ParameterGroup, parameter_groups

PRIOR_INFLATION = 1.0  # the geometry before a change is a prior at this many times its standard deviations (its own)
FITTED_PER_ROUND = 4  # release sets fitted in each round of choose_release: the best by their linear score


@dataclass(frozen=True)
class ReleaseSet:
    """Parameters a change may have moved: ``name`` in words, ``indices`` into the geometry's
    parameter vector, and the ``groups`` it covers (for the words once it is resolved)."""

    name: str
    indices: tuple[int, ...]
    groups: tuple[ParameterGroup, ...]
    turn: bool = False  # the inclinometer block turned: frees nothing, moves the prior's mean (see choose_release)


def release_sets(convention: FrameConvention, geometry: Geometry) -> tuple[ReleaseSet, ...]:
    """One set per group of :func:`~.change_detection.parameter_groups`: each base anchor,
    platform point and offset, the inclinometer block turned (every platform point), the
    inclinometers' zero."""
    free = convention.free(geometry.layout)
    out = []
    for g in parameter_groups(convention, geometry):
        if g.kind == "mounting":
            out.append(ReleaseSet(g.name, (), (g,), turn=True))
        else:
            out.append(ReleaseSet(g.name, tuple(int(free[j]) for j in g.released()), (g,)))
    return tuple(out)


def turned(geometry: Geometry, rotation_vector: np.ndarray) -> Geometry:
    """``geometry`` with the inclinometer block turned on the platform by ``rotation_vector``
    (rad, in B): the platform points in the block's new frame, ``M^T b`` with ``M =
    exp(w)``."""
    return geometry.replace(platform=geometry.platform @ exp_so3(np.asarray(rotation_vector, dtype=float)))


def estimate_turn(
    geometry: Geometry, obs: Observations, position, rotation, convention: FrameConvention, rounds: int = 3
) -> Geometry:
    """The geometry with the inclinometer block turned as far as the poses ``obs`` say:
    Gauss-Newton on the turn alone (the other parameters held), on the poses' projected
    residuals."""
    free = convention.free(geometry.layout)
    turn = np.zeros(3)
    current = geometry
    for _ in range(rounds):
        p, r, _ = refine_poses(current, obs, position, rotation)
        z, f = projected_residuals(current, p, r, obs.values, obs.sigmas, obs.stretch)
        basis = next(g.basis for g in parameter_groups(convention, current) if g.kind == "mounting")
        x = f[:, :, free] @ basis  # (N, R - 6, 3)
        step = np.linalg.lstsq(x.reshape(-1, 3), z.reshape(-1), rcond=None)[0]
        turn = turn + step
        current = turned(geometry, turn)
        position, rotation = p, r
    return current


def recovery_prior(before: Geometry, before_std: np.ndarray, released) -> Prior | None:
    """The geometry before the change as a prior (at :data:`PRIOR_INFLATION` times its
    standard deviations) on every parameter outside ``released``; None if its standard
    deviations are not known."""
    std = np.asarray(before_std, dtype=float)
    if std.shape != (before.layout.n_params,) or not np.any(np.isfinite(std) & (std > 0)):
        return None
    sigma = np.where(np.isfinite(std) & (std > 0), std * PRIOR_INFLATION, np.inf)
    sigma[list(released)] = np.inf
    return Prior(before, sigma)


@dataclass(frozen=True)
class Release:
    """What :func:`choose_release` chose: the sets, the indices freed, the fit with them, and
    the cost of every fit tried (for the log)."""

    sets: tuple[ReleaseSet, ...]
    indices: tuple[int, ...]
    fit: IdentificationResult | None
    tried: dict = field(default_factory=dict)
    mean: Geometry | None = None  # the prior's mean: the geometry before the change, its block turned if so chosen

    @property
    def words(self) -> str:
        return ", ".join(s.name for s in self.sets) if self.sets else "nothing"

    def costs(self) -> str:
        """The cost of every fit tried, in words (for a refusal)."""
        return ", ".join(f"{k} {v:.3g}" for k, v in self.tried.items())


def _fit(obs, mean, before_std, released, position, rotation, convention, options) -> IdentificationResult | None:
    prior = recovery_prior(mean, before_std, released)
    if prior is None:
        return None
    try:
        options = replace(options, prior=prior)
        result = identify(obs, mean, convention=convention, position0=position, rotation0=rotation, options=options)
    except InsufficientDataError:
        return None
    return result if np.isfinite(result.cost) else None


def linear_scores(sets, chosen, fit: IdentificationResult, prior: Prior, obs: Observations, convention) -> np.ndarray:
    """For each of ``sets``, to first order at ``fit`` (its geometry and poses, fitted with
    ``prior`` on what the ``chosen`` sets do not free), how much freeing it too would lower
    the chi-square, less the 1 - NAMING_P quantile for the coordinates it frees (the margin
    :func:`choose_release` tests). The linear problem: the poses' projected residuals and the
    prior's (its mean less the fit, in its standard deviations) against a step of the
    convention's free parameters, the step held by the prior, plus the set's coordinates
    (its groups' bases) free of it. A set already chosen scores -inf."""
    free = convention.free(fit.geometry.layout)
    z, f = projected_residuals(fit.geometry, fit.position, fit.rotation, obs.values, obs.sigmas, obs.stretch)
    data = f[:, :, free].reshape(-1, len(free))
    sigma = prior.sigma[free]
    held = np.isfinite(sigma)
    pull = ((prior.mean.to_vector() - fit.geometry.to_vector())[free] / sigma)[held]
    rows = np.concatenate([z.reshape(-1), pull])
    step = np.vstack([data, np.eye(len(free))[held] / sigma[held, None]])

    def left(extra: np.ndarray) -> float:  # the chi-square left with ``extra`` (P, d) directions free of the prior
        columns = np.hstack([step, np.vstack([data @ extra, np.zeros((len(pull), extra.shape[1]))])])
        solution = np.linalg.lstsq(columns, rows, rcond=None)[0]
        return float(np.sum((rows - columns @ solution) ** 2))

    base = left(np.zeros((len(free), 0)))
    scores = np.full(len(sets), -np.inf)
    for k, s in enumerate(sets):
        if s not in chosen:
            basis = np.hstack([g.basis for g in s.groups])
            scores[k] = base - left(basis) - chi2_distribution.isf(NAMING_P, max(basis.shape[1], 1))
    return scores


def choose_release(
    obs: Observations,
    position: np.ndarray,
    rotation: np.ndarray,
    before: Geometry,
    before_std: np.ndarray,
    convention: FrameConvention,
    options: IdentificationOptions,
) -> Release:
    """Greedy choice of up to :data:`~.change_detection.MAX_NAMED` release sets for the poses
    ``obs`` of the changed robot (poses to start from: ``position``/``rotation``): start
    with none (the geometry before the change, held to its prior), add the set whose fit
    lowers the chi-square most beyond the 1 - NAMING_P quantile for the parameters it frees
    (fewer parameters win a near tie: an anchor's three would soak up an offset's jump on a
    few poses), and keep adding while one does so, and by more than 10 %. Each round fits
    the :data:`FITTED_PER_ROUND` sets of the best :func:`linear_scores` only."""
    sets = release_sets(convention, before)
    chosen: list[ReleaseSet] = []
    indices: set[int] = set()
    mean = before
    current = _fit(obs, before, before_std, (), position, rotation, convention, options)
    tried = {"none": current.cost if current is not None else float("nan")}
    if current is None:
        return Release((), (), None, tried, before)
    turn_mean = None
    while len(chosen) < MAX_NAMED:
        best = None
        prior = recovery_prior(mean, before_std, sorted(indices))
        scores = linear_scores(sets, chosen, current, prior, obs, convention)
        for k in np.argsort(-scores)[:FITTED_PER_ROUND]:
            s = sets[k]
            if not np.isfinite(scores[k]):
                continue
            if s.turn and turn_mean is None:
                turn_mean = estimate_turn(before, obs, current.position, current.rotation, convention)
            trial_mean = turn_mean if s.turn else mean
            released = sorted(indices | set(s.indices))
            fit = _fit(obs, trial_mean, before_std, released, current.position, current.rotation, convention, options)
            tried[" + ".join(c.name for c in chosen + [s])] = fit.cost if fit is not None else float("nan")
            if fit is None:
                continue
            # The likelihood-ratio test of freeing it: the drop of the chi-square above its
            # 1 - NAMING_P quantile for the parameters it frees (a near tie goes to fewer
            # parameters: an offset before the anchor that can also soak up its jump).
            freed = 3 if s.turn else len(set(s.indices) - indices)
            drop = 2.0 * (current.cost - fit.cost)  # the cost is half the chi-square
            margin = drop - chi2_distribution.isf(NAMING_P, max(freed, 1))
            if best is None or margin > best[2]:
                best = (s, fit, margin, drop)
        if best is None:
            break
        s, fit, margin, drop = best
        if not (margin > 0 and drop > 0.1 * 2.0 * current.cost):
            break
        chosen.append(s)
        indices |= set(s.indices)
        mean = turn_mean if s.turn else mean
        current = fit
    return Release(tuple(chosen), tuple(sorted(indices)), current if chosen else None, tried, mean)


def name_change(
    before: Geometry,
    before_std: np.ndarray,
    after: Geometry,
    after_std: np.ndarray,
    convention: FrameConvention,
    sets=None,
) -> tuple[GroupChange, ...]:
    """Which groups moved from ``before`` to ``after`` (both with their standard deviations,
    one per parameter of the layout), and by how much: each group (of ``sets``, default
    every group) whose change is significant (its chi-square above the 1 - NAMING_P / groups
    quantile), most significant first. The uncertainty of a difference is that of both
    geometries together."""
    free = convention.free(before.layout)
    delta = (after.to_vector() - before.to_vector())[free]
    std_before = np.nan_to_num(np.asarray(before_std, dtype=float), nan=0.0)
    std_after = np.nan_to_num(np.asarray(after_std, dtype=float), nan=0.0)
    var = np.maximum((std_before**2 + std_after**2)[free], 1e-30)
    groups = parameter_groups(convention, before) if sets is None else tuple(g for s in sets for g in s.groups)
    if sets is not None and any(g.kind == "mounting" for g in groups):
        groups = tuple(g for g in groups if g.kind == "mounting")  # the block turned: not each point on its own
    found = []
    for g in groups:
        b = g.basis
        w = b / var[:, None]
        normal = b.T @ w
        cov = np.linalg.inv(normal)
        x = cov @ (w.T @ delta)
        score = float(x @ normal @ x)
        if score > chi2_distribution.isf(NAMING_P / len(groups), g.size):
            found.append((score / g.size, GroupChange(g, x, np.sqrt(np.diag(cov)))))
    found.sort(key=lambda item: -item[0])
    return tuple(gc for _, gc in found)
