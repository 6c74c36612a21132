"""Poses a cold robust fit left in a wrong minimum of their own residuals, brought in.

From one home pose (the offline commands start every pose there; the on-line loop starts
each pose from its own solve), a pose far from home can start near a wrong minimum of its
own residuals; a robust loss then caps its residuals (thousands of sd) and leaves it there
while the rest converges. Each pose with a residual beyond :data:`TRAPPED_SIGMA` is solved
again (plain least squares at the fit's geometry) from the pose of its nearest neighbour in
readings among the others; where that leaves it less than :data:`TRAPPED_GAIN` of its robust
cost it was trapped. An outlier of the data keeps its cost from any start: it is left as it
is. Measured on the eight-cable robot with motion capture, 150 poses over its +-0.8 m box
(seed 2 of test_outside_sensors): one pose left 31 mm off and chi2/dof 2.70; fitted again
from the poses brought in, chi2/dof 0.94.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..model.measurement import Observations
from ..model.pose_refinement import refine_poses
from .joint_problem import JointProblem

if TYPE_CHECKING:  # (identification imports this module)
    from .identification import IdentificationOptions, IdentificationResult

TRAPPED_SIGMA = 10.0  # a cold fit's pose with a residual beyond this many sd is solved again from its neighbour's
TRAPPED_GAIN = 0.5  # ... and taken where that solve leaves it less than this share of its robust cost


def freed_poses(
    result: IdentificationResult, obs: Observations, options: IdentificationOptions
) -> tuple[np.ndarray, np.ndarray] | None:
    """The poses of ``result`` (a fit of ``obs`` under ``options``' robust loss), positions
    (N, 3) m and rotations (N, 3, 3) B to A, with those it left trapped brought in (see the
    module docstring); None where none was trapped."""
    suspect = np.flatnonzero(np.max(np.abs(result.residuals), axis=1) > TRAPPED_SIGMA)
    others = np.setdiff1d(np.arange(len(obs)), suspect)
    if suspect.size == 0 or others.size == 0 or not np.all(np.isfinite(result.residuals[suspect])):
        return None
    scaled = obs.values / obs.sigmas
    distance = np.linalg.norm(scaled[suspect, None, :] - scaled[None, others, :], axis=2)
    nearest = others[np.argmin(distance, axis=1)]
    subset = obs.subset(suspect)
    position, rotation, _ = refine_poses(result.geometry, subset, result.position[nearest], result.rotation[nearest])
    problem = JointProblem(subset, result.geometry, result.free_indices, options)
    residuals = problem.evaluate(result.geometry.to_vector()[result.free_indices], position, rotation).residuals
    trapped = problem.robust_cost(residuals).sum(axis=1) < TRAPPED_GAIN * problem.robust_cost(
        result.residuals[suspect]
    ).sum(axis=1)  # (a new problem's threshold is options.loss_scale)
    if not trapped.any():
        return None
    start_position, start_rotation = result.position.copy(), result.rotation.copy()
    start_position[suspect[trapped]], start_rotation[suspect[trapped]] = position[trapped], rotation[trapped]
    return start_position, start_rotation
