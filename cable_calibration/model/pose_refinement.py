"""Poses that explain rest-pose observations (encoder readings and tilts) for a fixed
geometry: the pose half of the identification, and what the on-line loop and the residuals
of a fixed geometry solve for each new pose.

Each pose is solved on its own by damped Gauss-Newton (:func:`.pose_solver.solve_poses`) on
its normalized residuals, with the sparse measurement model (:mod:`.sparse_model`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .geometry import Geometry
from .measurement import Observations
from .pose_solver import solve_poses
from .sparse_model import ModelPoint, model_point


class RefinedPoses(NamedTuple):
    """Poses solved for a fixed geometry (:func:`refine_with_model`): ``position`` (N, 3, metres),
    ``rotation`` (N, 3, 3, B to A), each pose's chi-square ``cost`` (N,), and ``model``, the
    pose-only measurement model the solve evaluated at these very poses (geometry None; the
    ``model0`` given when no step was taken), or None where it is not at hand (more than one
    pose, or a solve that took no step and was given none)."""

    position: np.ndarray
    rotation: np.ndarray
    cost: np.ndarray
    model: ModelPoint | None


def refine_poses(
    geometry: Geometry, obs: Observations, position0: np.ndarray, rotation0: np.ndarray, **options
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The poses ((N, 3), (N, 3, 3)) and chi-squares (N,) of :func:`refine_with_model` (the
    same arguments and keyword ``options``), without the model it keeps."""
    refined = refine_with_model(geometry, obs, position0, rotation0, **options)
    return refined.position, refined.rotation, refined.cost


def refine_with_model(
    geometry: Geometry,
    obs: Observations,
    position0: np.ndarray,
    rotation0: np.ndarray,
    *,
    max_iterations: int = 100,
    rtol: float = 1e-12,
    model0: ModelPoint | None = None,
    skip_small_steps: bool = False,
) -> RefinedPoses:
    """Poses that best explain every observation (readings and tilts) for a fixed geometry,
    by plain least squares on the normalized residuals (with the pose-only model: no geometry
    Jacobian formed).

    Starts from ``position0``/``rotation0`` ((3,) and (3, 3), or one per pose; metres, B to
    A). ``model0``: the measurement model at the starting poses, if at hand (one per pose; not
    evaluated again). ``skip_small_steps``: no step is tried that promises less than ``rtol``
    of a pose's cost (:func:`~.pose_solver.solve_poses`). Returns the poses ((N, 3), (N, 3,
    3)), each pose's chi-square (sum of squared normalized residuals) and, for a one-pose
    solve, the pose-only model at the solved pose (what a factor at that pose starts from:
    :func:`~.sparse_model.with_geometry_jacobian`; else None).
    """
    n = len(obs)
    values, sigmas, inv_stretch = obs.values, obs.sigmas, obs.inv_stretch
    sigma_column = sigmas[..., None]
    # A one-pose solve returns the very position array of the evaluation it kept (it never
    # updates its arrays in place): the model evaluated there is found by identity.
    evaluated: list[tuple[np.ndarray, ModelPoint]] = []

    def rows_of(index):
        """The measured values, sigmas (N, R and N, R, 1) and stretch of poses ``index``: the
        arrays themselves when every pose is asked for (always so for one)."""
        if len(index) == n:
            return values, sigmas, sigma_column, inv_stretch
        sig = sigmas[index]
        return values[index], sig, sig[..., None], None if inv_stretch is None else inv_stretch[index]

    def weighted(model: ModelPoint, measured, sig, sig_column):
        return geometry.sensors.difference(model.values, measured) / sig, model.pose / sig_column

    def residuals(index, pos, rot):  # the pose-only model: its geometry Jacobian is not needed here
        measured, sig, sig_column, stretched = rows_of(index)
        model = model_point(geometry, pos, rot, stretched, geometry_jacobian=False)
        if n == 1:
            evaluated.append((pos, model))
        return weighted(model, measured, sig, sig_column)

    position = _each_pose(np.asarray(position0, dtype=float), (n, 3))
    rotation = _each_pose(np.asarray(rotation0, dtype=float), (n, 3, 3))
    start = None if model0 is None else weighted(model0, values, sigmas, sigma_column)
    position, rotation, cost, _ = solve_poses(
        residuals,
        position,
        rotation,
        rtol=rtol,
        max_iterations=max_iterations,
        start=start,
        skip_small_steps=skip_small_steps,
    )
    model = next((m for pos, m in reversed(evaluated) if pos is position), None)
    if model is None and n == 1:  # no step taken: still the start, whose model was given (or None)
        model = model0
    return RefinedPoses(position, rotation, cost, model)


def _each_pose(start: np.ndarray, shape: tuple) -> np.ndarray:
    """``start`` broadcast to one per pose (``shape``) by ``np.broadcast_to`` (a read-only
    view); one pose's start ((3,) or (3, 3)) for one pose as a view with an axis in front,
    without its wrapping (writable, but :func:`~.pose_solver.solve_poses` copies it first)."""
    return start[None] if shape[0] == 1 and start.shape == shape[1:] else np.broadcast_to(start, shape)
