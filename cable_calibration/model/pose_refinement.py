"""Poses that explain rest-pose observations (encoder readings and tilts) for a fixed
geometry: the pose half of the identification, and what the on-line loop and the residuals
of a fixed geometry solve for each new pose.

Each pose is solved on its own by damped Gauss-Newton (:func:`.pose_solver.solve_poses`) on
its normalized residuals, with the sparse measurement model (:mod:`.sparse_model`).
"""

from __future__ import annotations

import numpy as np

from .geometry import Geometry
from .measurement import Observations
from .pose_solver import solve_poses
from .sparse_model import ModelPoint, model_point


def refine_poses(
    geometry: Geometry,
    obs: Observations,
    position0: np.ndarray,
    rotation0: np.ndarray,
    *,
    max_iterations: int = 100,
    rtol: float = 1e-12,
    model0: ModelPoint | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses that best explain every observation (readings and tilts) for a fixed geometry,
    by plain least squares on the normalized residuals (with the pose-only model: no geometry
    Jacobian formed).

    Starts from ``position0``/``rotation0`` ((3,) and (3, 3), or one per pose; metres, B to
    A). ``model0``: the measurement model at the starting poses, if at hand (one per pose; not
    evaluated again). Returns the poses ((N, 3), (N, 3, 3)) and each pose's chi-square (sum
    of squared normalized residuals).
    """
    n = len(obs)
    values, sigmas = obs.values, obs.sigmas
    inv_stretch = obs.inv_stretch

    def weighted(index, model: ModelPoint):
        sig = sigmas[index]
        return geometry.sensors.difference(model.values, values[index]) / sig, model.pose / sig[..., None]

    def residuals(index, pos, rot):  # the pose-only model: its geometry Jacobian is not needed here
        stretched = None if inv_stretch is None else inv_stretch[index]
        return weighted(index, model_point(geometry, pos, rot, stretched, geometry_jacobian=False))

    position = np.broadcast_to(np.asarray(position0, dtype=float), (n, 3))
    rotation = np.broadcast_to(np.asarray(rotation0, dtype=float), (n, 3, 3))
    start = None if model0 is None else weighted(np.arange(n), model0)
    position, rotation, cost, _ = solve_poses(
        residuals, position, rotation, rtol=rtol, max_iterations=max_iterations, start=start
    )
    return position, rotation, cost
