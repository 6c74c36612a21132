"""What the loop knows, as a guidance job: the snapshot from which the next poses are
suggested (:func:`~cable_calibration.planning.guidance.suggest`, run off the node's
executor).

The window's information factors (at the geometry in use, weighed by the noise the last
fit's residuals showed) are the information the suggestions add to; one rest pose's
measurement noise is the median of the window's; the prior is the identification's. Until
the geometry in use is fitted on the window (the nominal, or the geometry before a change
not yet resolved) the job says so (``fitted``): the candidates' tension margin is then the
prior's.

Change-aware: after a change is found and until it is resolved, the loop identifies on the
poses since the change with the geometry before it as a prior on what the change did not
move (:mod:`.recovery`). The job says the same: the parameters of the groups the detector
names (an anchor's coordinates, an offset, the platform points for the inclinometer block
turned, the zero biases) keep the configured prior, the others the standard deviations of
the geometry before the change; and those parameters are the job's ``emphasis`` (one unit
column each; a bias's radians as the displacement they give at the platform's radius), so
that the suggestions favour the poses that best resolve them. Once the change is resolved, the
parameters it freed keep the configured prior until the window is full again.
"""

from __future__ import annotations

import numpy as np

from ..estimation.noise_components import scaled
from ..model.robot import Workspace
from ..planning.criterion import platform_radius
from ..planning.guidance import GuidanceJob, GuidanceSettings
from .calibrator import Calibrator
from .loop_types import Recovery
from .recovery import holds_detector

ANGULAR_GROUP = "zero"  # the group whose parameters are angles (the inclinometers' zero biases, rad)


def guidance_job(
    calibrator: Calibrator, settings: GuidanceSettings, workspace: Workspace, seed: int, generation: int = 0
) -> GuidanceJob | None:
    """The guidance job of ``calibrator`` now (None while its window is empty: no pose says
    yet what a rest pose's noise is), its candidates drawn from ``seed``."""
    entries = calibrator.window.entries
    if not entries:
        return None
    geometry = calibrator.state.geometry
    free = calibrator.convention.free(geometry.layout)
    factors = np.array([e.factor for e in entries])
    sigmas = np.median(scaled(calibrator.window.observations(), calibrator.noise_factors).sigmas, axis=0)
    prior = calibrator.options.prior
    prior_sigma = prior.sigma[free] if prior is not None else np.full(len(free), np.inf)
    emphasis = None
    if calibrator.recovery is not None:
        prior_sigma, emphasis = _after_change(calibrator.recovery, free, prior_sigma, platform_radius(geometry))
    physics = calibrator.config.physics
    # Fitted on the window: neither the nominal nor, in a recovery not yet resolved, the geometry before the change.
    fitted = calibrator.state.status != "nominal" and not holds_detector(calibrator.recovery)
    return GuidanceJob(
        geometry, free, factors, prior_sigma, sigmas, workspace, physics, settings, seed, emphasis, generation, fitted
    )


def _after_change(
    recovery: Recovery, free: np.ndarray, prior_sigma: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray | None]:
    """The prior's standard deviations over ``free`` in a recovery, and the suspected groups'
    coordinates (P, d; None once the change is resolved)."""
    before = np.asarray(recovery.before_std, dtype=float)[free]
    sigma = np.where(np.isfinite(before) & (before > 0), before, prior_sigma)
    if recovery.resolved:
        where = {int(p): k for k, p in enumerate(free)}
        moved = [where[i] for i in recovery.release if i in where]
        sigma[moved] = prior_sigma[moved]
        return sigma, None
    scale: dict[int, float] = {}  # the suspected parameters (positions among free) and their unit's length
    for named in recovery.change.named:
        for j in named.group.released():
            scale[int(j)] = radius if named.group.kind == ANGULAR_GROUP else 1.0
    if not scale:
        return sigma, None
    suspected = np.array(sorted(scale))
    sigma[suspected] = prior_sigma[suspected]
    emphasis = np.zeros((len(free), len(suspected)))
    emphasis[suspected, np.arange(len(suspected))] = [scale[j] for j in suspected]
    return sigma, emphasis
