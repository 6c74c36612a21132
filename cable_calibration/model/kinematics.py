"""Kinematics of the 6-cable robot, vectorized over poses.

A pose is a position ``p`` (origin of B in A, metres, shape (N, 3)) and a rotation ``R``
(B to A, shape (N, 3, 3)). Cable i runs from the platform point ``p + R b_i`` to the base
point ``a_i``; its true length is ``l_i = ||p + R b_i - a_i||`` and the encoder reads
``q_i = l_i - rho_i``.

Pose increments are 6-vectors ``(dp, dw)``: ``p <- p + dp`` and ``R <- exp([dw]_x) R``, the
rotation increment taken in frame A. Every Jacobian here is with respect to that increment.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .geometry import Geometry
from .pose_solver import solve_poses
from .rotations import from_euler_zyx

GRAVITY = 9.80665  # m/s^2, along -z of frame A


def _as_poses(position: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    position = np.asarray(position, dtype=float)
    rotation = np.asarray(rotation, dtype=float)
    if position.ndim == 1:
        position = position[None]
    if rotation.ndim == 2:
        rotation = rotation[None]
    if position.ndim != 2 or position.shape[1] != 3:
        raise InputError(f"positions must have shape (N, 3), got {position.shape}")
    if rotation.shape != (position.shape[0], 3, 3):
        raise InputError(f"rotations must have shape ({position.shape[0]}, 3, 3), got {rotation.shape}")
    return position, rotation


def cable_vectors(geometry: Geometry, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Vectors from base point to platform point, ``p + R b_i - a_i``, shape (N, 6, 3), frame A."""
    position, rotation = _as_poses(position, rotation)
    return position[:, None, :] + np.einsum("njk,ik->nij", rotation, geometry.platform) - geometry.base[None]


def cable_lengths(geometry: Geometry, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """True cable lengths (N, 6), metres (inverse kinematics)."""
    return np.linalg.norm(cable_vectors(geometry, position, rotation), axis=-1)


def encoder_readings(geometry: Geometry, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """What the encoders read at these poses: ``l_i - rho_i`` (N, 6), metres."""
    return cable_lengths(geometry, position, rotation) - geometry.offsets


@dataclass(frozen=True)
class CableJacobians:
    """Derivatives of the true cable lengths at N poses.

    ``pose``: (N, 6, 6), d l_i / d(dp, dw). ``base``: (N, 6, 3), d l_i / d a_i.
    ``platform``: (N, 6, 3), d l_i / d b_i. Cable i depends only on a_i, b_i (and rho_i).
    """

    lengths: np.ndarray
    pose: np.ndarray
    base: np.ndarray
    platform: np.ndarray


def cable_jacobians(geometry: Geometry, position: np.ndarray, rotation: np.ndarray) -> CableJacobians:
    """Lengths and analytic Jacobians (see :class:`CableJacobians`)."""
    position, rotation = _as_poses(position, rotation)
    rb = geometry.platform @ rotation.transpose(0, 2, 1)  # R b_i, (N, 6, 3)
    vec = position[:, None, :] + rb - geometry.base[None]
    lengths = np.sqrt(np.einsum("nij,nij->ni", vec, vec))
    unit = vec / lengths[..., None]  # u_i, from a_i toward the platform point
    # dl = u . (dp + dw x R b) = u . dp + (R b x u) . dw; the cross product written out in
    # place (np.cross and np.concatenate are several times slower on arrays this small).
    pose = np.empty(unit.shape[:-1] + (6,))
    pose[..., :3] = unit
    pose[..., 3] = rb[..., 1] * unit[..., 2] - rb[..., 2] * unit[..., 1]
    pose[..., 4] = rb[..., 2] * unit[..., 0] - rb[..., 0] * unit[..., 2]
    pose[..., 5] = rb[..., 0] * unit[..., 1] - rb[..., 1] * unit[..., 0]
    platform = unit @ rotation  # R^T u_i, (N, 6, 3)
    return CableJacobians(lengths=lengths, pose=pose, base=-unit, platform=platform)


def home_pose(geometry: Geometry, depth: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """A level pose with the platform centroid ``depth`` metres under the base centroid,
    rotated by ``yaw`` (radians) about the vertical. Returns p (3,) and R (3, 3)."""
    rotation = from_euler_zyx(yaw, 0.0, 0.0)
    position = geometry.base.mean(axis=0) - np.array([0.0, 0.0, depth]) - rotation @ geometry.platform.mean(axis=0)
    return position, rotation


@dataclass(frozen=True)
class DirectKinematicsResult:
    """Poses found from encoder readings. ``converged[n]`` is False where pose n was not
    found to tolerance (``residual[n]`` is the largest cable-length error left, metres)."""

    position: np.ndarray
    rotation: np.ndarray
    converged: np.ndarray
    residual: np.ndarray
    iterations: int


def direct_kinematics(
    geometry: Geometry,
    readings: np.ndarray,
    position0: np.ndarray,
    rotation0: np.ndarray,
    *,
    tol: float = 1e-9,
    max_iterations: int = 100,
) -> DirectKinematicsResult:
    """Poses whose cable lengths match encoder ``readings`` (N, 6), metres.

    Levenberg-Marquardt on the six length equations of each pose, independently per pose,
    started from ``position0``/``rotation0`` ((3,) and (3, 3) for one start shared by all,
    or (N, 3) and (N, 3, 3)). A step is only taken where it lowers that pose's error, so the
    iteration cannot run away from a poor start; poses that do not reach ``tol`` are
    flagged, never returned as if solved. Which assembly mode is found depends on the start:
    check the tensions of the answer (:func:`cable_tensions`).
    """
    readings = np.asarray(readings, dtype=float)
    if readings.ndim != 2 or readings.shape[1] != 6:
        raise InputError(f"readings must have shape (N, 6), got {readings.shape}")
    if not np.all(np.isfinite(readings)):
        raise InputError("readings hold NaN or infinite values")
    n = readings.shape[0]
    position = np.broadcast_to(np.asarray(position0, dtype=float), (n, 3))
    rotation = np.broadcast_to(np.asarray(rotation0, dtype=float), (n, 3, 3))
    target = readings + geometry.offsets

    def residuals(index, pos, rot):
        jac = cable_jacobians(geometry, pos, rot)
        return jac.lengths - target[index], jac.pose

    position, rotation, _, iterations = solve_poses(
        residuals, position, rotation, cost_tol=tol**2, max_iterations=max_iterations
    )
    err = np.max(np.abs(cable_lengths(geometry, position, rotation) - target), axis=1)
    return DirectKinematicsResult(position, rotation, err <= tol, err, iterations)


def cable_tensions(
    geometry: Geometry,
    position: np.ndarray,
    rotation: np.ndarray,
    *,
    mass: float,
    center_of_mass: np.ndarray,
) -> np.ndarray:
    """Static cable tensions (N, 6), newtons, holding the platform against gravity.

    Solves ``sum_i t_i w_i = -w_gravity`` where ``w_i = (u_i, (R b_i) x u_i)`` is the wrench,
    about the origin of B, of a unit pull along cable i toward its base point, and gravity
    ``m g (0, 0, -1)`` acts at ``R c`` (``center_of_mass`` c in frame B). Poses whose
    structure matrix is singular get NaN.
    """
    position, rotation = _as_poses(position, rotation)
    rb = np.einsum("njk,ik->nij", rotation, geometry.platform)
    vec = geometry.base[None] - (position[:, None, :] + rb)  # from platform point to base point
    unit = vec / np.linalg.norm(vec, axis=-1, keepdims=True)
    structure = np.concatenate([unit, np.cross(rb, unit)], axis=-1).transpose(0, 2, 1)  # (N, 6 wrench, 6 cables)
    weight = np.array([0.0, 0.0, -mass * GRAVITY])
    rc = rotation @ np.asarray(center_of_mass, dtype=float)
    gravity_wrench = np.concatenate([np.broadcast_to(weight, rc.shape), np.cross(rc, weight)], axis=-1)
    tensions = np.full((position.shape[0], 6), np.nan)
    cond = np.linalg.cond(structure)
    ok = np.isfinite(cond) & (cond < 1e8)
    if np.any(ok):
        tensions[ok] = np.linalg.solve(structure[ok], -gravity_wrench[ok][..., None])[..., 0]
    return tensions


def hangs_below_base(geometry: Geometry, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """True where every platform point lies below every base point (N,): the assembly mode a
    hanging cable robot can be in. The mirror image through the base plane, which has nearly
    the same cable lengths, fails this test."""
    position, rotation = _as_poses(position, rotation)
    z = position[:, None, 2] + np.einsum("nk,ik->ni", rotation[:, 2, :], geometry.platform)
    return np.all(z < geometry.base[:, 2].min(), axis=1)


def tensions_feasible(tensions: np.ndarray, minimum: float, maximum: float) -> np.ndarray:
    """True where every cable pulls with at least ``minimum`` and at most ``maximum`` newtons."""
    return np.all(np.isfinite(tensions), axis=1) & np.all(tensions >= minimum, axis=1) & np.all(tensions <= maximum, axis=1)
