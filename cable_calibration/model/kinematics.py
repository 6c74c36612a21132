"""Kinematics of an m-cable robot, vectorized over poses.

A pose is a position ``p`` (origin of B in A, metres, shape (N, 3)) and a rotation ``R``
(B to A, shape (N, 3, 3)). Cable i runs from the platform point ``p_i = p + R b_i`` to the
base point ``a_i``; with a point anchor its true length is ``l_i = ||p_i - a_i||``; with a
swivelling pulley (:func:`pulley_lengths`) it is the wrap over the pulley plus the free
span. The encoder reads ``q_i = l_i - rho_i`` (a rigid cable; :mod:`.stretch` for elastic ones).

Pose increments are 6-vectors ``(dp, dw)``: ``p <- p + dp`` and ``R <- exp([dw]_x) R``, the
rotation increment taken in frame A. Every Jacobian here is with respect to that increment.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ..errors import InputError
from .pose_solver import solve_poses
from .rotations import from_euler_zyx

if TYPE_CHECKING:  # (the sensors' modules, which the geometry imports, use this one)
    from .geometry import Geometry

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
    """Vectors from base point to platform point, ``p + R b_i - a_i``, shape (N, m, 3), frame A."""
    position, rotation = _as_poses(position, rotation)
    return position[:, None, :] + np.einsum("njk,ik->nij", rotation, geometry.platform) - geometry.base[None]


def cable_lengths(geometry: Geometry, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """True cable lengths (N, m), metres (inverse kinematics)."""
    if geometry.has_pulleys:
        return cable_jacobians(geometry, position, rotation).lengths
    return np.linalg.norm(cable_vectors(geometry, position, rotation), axis=-1)


def encoder_readings(geometry: Geometry, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """What the encoders of rigid cables read at these poses: ``l_i - rho_i`` (N, m), metres."""
    return cable_lengths(geometry, position, rotation) - geometry.offsets


class CableJacobians(NamedTuple):  # (a named tuple: built at every model evaluation, a frozen dataclass costs more)
    """Derivatives of the true cable lengths at N poses.

    ``pose``: (N, m, 6), d l_i / d(dp, dw). ``base``: (N, m, 3), d l_i / d a_i.
    ``platform``: (N, m, 3), d l_i / d b_i (both None when only the pose's were asked for:
    :func:`cable_jacobians`). ``direction``: (N, m, 3), the unit vector along
    which cable i leaves toward the platform (frame A; from a_i, or from the point where it
    leaves its pulley): the platform point's gradient of l_i, and minus the direction of the
    cable's pull. With pulleys: ``radius`` (N, m), d l_i / d r_i, and ``axis`` (N, m, 3),
    d l_i / d e_i (e_i taken as a free 3-vector; only its part orthogonal to e_i moves a
    unit axis). Cable i depends only on a_i, b_i, rho_i (and r_i, e_i).
    """

    lengths: np.ndarray
    pose: np.ndarray
    base: np.ndarray | None
    platform: np.ndarray | None
    direction: np.ndarray
    radius: np.ndarray | None = None
    axis: np.ndarray | None = None


def pulley_lengths(vec: np.ndarray, radii: np.ndarray, axes: np.ndarray, by_pulley: bool = True):
    """Cable lengths over swivelling pulleys and their derivatives, for vectors ``vec``
    (N, m, 3) from the point a_i where each cable meets its pulley to the platform point,
    pulley radii ``radii`` (m,) metres and unit swivel axes ``axes`` (m, 3), frame A.

    The pulley turns about e_i so that its plane holds the platform point: with
    ``z = v.e`` and ``h = |v - z e|``, the plane's in-plane unit ``u = (v - z e) / h``, and the
    centre ``c = a + r u``, the platform point sits at ``P = (h - r, z)`` from ``c`` in (u, e)
    coordinates, ``rho = |P|``, ``phi = atan2(z, h - r)``. The cable wraps through
    ``beta = (pi - phi - arccos(r / rho)) mod 2 pi`` and leaves on the tangent:
    ``l = r beta + sqrt(rho^2 - r^2)`` (``|v|`` for r = 0).

    Returns ``lengths`` (N, m), ``grad`` (N, m, 3) = d l / d v (the unit tangent toward the
    platform point), ``d_radius`` (N, m) and ``d_axis`` (N, m, 3) (None without ``by_pulley``:
    only the lengths and their gradient wanted, by the same arithmetic). Raises
    :class:`~cable_calibration.errors.InputError` where the platform point lies inside a
    pulley's circle (rho <= r), where no tangent exists.
    """
    r = radii[None, :]
    z = np.einsum("nij,ij->ni", vec, axes)  # v . e
    w = vec - z[..., None] * axes[None]
    h = np.sqrt(np.einsum("nij,nij->ni", w, w))
    u = w / np.maximum(h, 1e-300)[..., None]
    x = h - r
    rho2 = x * x + z * z
    t2 = rho2 - r * r  # squared free span
    if (t2 <= 0.0).any():
        bad = np.unique(np.nonzero(t2 <= 0.0)[1]) + 1
        raise InputError(
            f"the platform point of cables {bad.tolist()} lies inside its pulley's circle (rho <= r): no tangent"
        )
    rho = np.sqrt(rho2)
    t = np.sqrt(t2)
    phi = np.arctan2(z, x)
    beta = np.mod(np.pi - phi - np.arccos(r / rho), 2.0 * np.pi)
    lengths = r * beta + t
    # dl = -r dphi + (t / rho) drho in terms of the in-plane coordinates (x, z): drho = (x dx
    # + z dz) / rho, dphi = (x dz - z dx) / rho^2, so dl/dx = (t x + r z) / rho^2 and
    # dl/dz = (t z - r x) / rho^2 (a unit vector: the tangent direction in the plane).
    l_x = (t * x + r * z) / rho2
    l_z = (t * z - r * x) / rho2
    grad = l_x[..., None] * u + l_z[..., None] * axes[None]  # dh = u.dv, dz = e.dv
    if not by_pulley:
        return lengths, grad, None, None
    # d/dr at fixed v: dx = -dr; d beta = -dphi - d arccos(r/rho), d arccos(r/rho) =
    # -(dr - r drho / rho) / t; dt = (rho drho - r dr) / t.
    drho = -x / rho
    dphi = z / rho2
    dbeta = -dphi + (1.0 - r * drho / rho) / t
    d_radius = beta + r * dbeta + (rho * drho - r) / t
    # d/de at fixed v: dz = v.de, dh = u.dw = -z u.de (u is orthogonal to e).
    d_axis = l_z[..., None] * vec - (l_x * z)[..., None] * u
    return lengths, grad, d_radius, d_axis


def _point_anchor_lengths(vec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The lengths (N, m) of vectors ``vec`` (N, m, 3) from point anchors a_i to the platform
    points, and their unit vectors u_i (N, m, 3), from a_i toward the platform point."""
    lengths = np.sqrt(np.einsum("nij,nij->ni", vec, vec))
    return lengths, vec / lengths[..., None]


def point_anchor_directions(geometry: Geometry, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """The unit vectors u_i (N, m, 3) from the point anchors a_i toward the platform points
    (frame A) by the arithmetic of :func:`cable_jacobians` (the same bits as its ``direction``),
    without the pose Jacobian: what the geometry Jacobian needs at a pose whose lengths and pose
    Jacobian are at hand. Point anchors only (no pulleys)."""
    position, rotation = _as_poses(position, rotation)
    rb = geometry.platform @ rotation.transpose(0, 2, 1)
    return _point_anchor_lengths(position[:, None, :] + rb - geometry.base[None])[1]


# The components a_{k+1}, a_{k+2} and b_{k+2}, b_{k+1} of (a x b)_k, k = 0, 1, 2 (cable_jacobians)
_CROSS_LEFT, _CROSS_RIGHT = np.array([1, 2, 0, 2, 0, 1]), np.array([2, 0, 1, 1, 2, 0])
_CROSS_LEFT.setflags(write=False)
_CROSS_RIGHT.setflags(write=False)


def cable_jacobians(
    geometry: Geometry,
    position: np.ndarray,
    rotation: np.ndarray,
    by_geometry: bool = True,
    pose_out: np.ndarray | None = None,
) -> CableJacobians:
    """Lengths and analytic Jacobians (see :class:`CableJacobians`); without ``by_geometry``
    the lengths and pose Jacobian alone (by the same arithmetic; ``base``, ``platform``,
    ``radius`` and ``axis`` None). ``pose_out``: an (N, m, 6) array the pose Jacobian is
    written into (and returned as), e.g. a model's rows (None: a new one)."""
    position, rotation = _as_poses(position, rotation)
    rb = geometry.platform @ rotation.transpose(0, 2, 1)  # R b_i, (N, m, 3)
    vec = position[:, None, :] + rb - geometry.base[None]
    radius = axis = None
    if geometry.has_pulleys:
        lengths, unit, radius, axis = pulley_lengths(vec, geometry.pulley_radii, geometry.pulley_axes, by_geometry)
    else:
        lengths, unit = _point_anchor_lengths(vec)
    # dl = u . (dp + dw x R b) = u . dp + (R b x u) . dw; the cross product written out, its
    # three components at once (np.cross is several times slower on arrays this small):
    # (a x b)_k = a_{k+1} b_{k+2} - a_{k+2} b_{k+1}, indices mod 3: both products of every
    # component in one (N, m, 6) product of a and b taken in those orders, then one difference.
    products = rb.take(_CROSS_LEFT, axis=-1) * unit.take(_CROSS_RIGHT, axis=-1)
    pose = np.empty(unit.shape[:-1] + (6,)) if pose_out is None else pose_out
    pose[..., :3] = unit
    np.subtract(products[..., :3], products[..., 3:], out=pose[..., 3:])
    if not by_geometry:
        return CableJacobians(lengths=lengths, pose=pose, base=None, platform=None, direction=unit)
    platform = unit @ rotation  # R^T u_i, (N, m, 3)
    return CableJacobians(
        lengths=lengths, pose=pose, base=-unit, platform=platform, direction=unit, radius=radius, axis=axis
    )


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
    """Poses whose cable lengths match encoder ``readings`` (N, m), metres.

    Levenberg-Marquardt on the m length equations of each pose (least squares for m > 6),
    independently per pose,
    started from ``position0``/``rotation0`` ((3,) and (3, 3) for one start shared by all,
    or (N, 3) and (N, 3, 3)). A step is only taken where it lowers that pose's error, so the
    iteration cannot run away from a poor start; poses that do not reach ``tol`` are
    flagged, never returned as if solved; with m > 6 redundant lengths a pose counts as
    solved where its first-order condition holds (the gradient of the length errors, in
    metres, below ``tol``), ``residual`` then being the largest length error left by the
    least-squares pose. Which assembly mode is found depends on the start: check the
    tensions of the answer (:func:`cable_tensions`).
    """
    readings = np.asarray(readings, dtype=float)
    m = geometry.n_cables
    if readings.ndim != 2 or readings.shape[1] != m:
        raise InputError(f"readings must have shape (N, {m}) for {m} cables, got {readings.shape}")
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
        residuals, position, rotation, cost_tol=tol**2, max_iterations=max_iterations, rtol=1e-14 if m == 6 else 1e-20
    )
    jac = cable_jacobians(geometry, position, rotation)
    err = np.max(np.abs(jac.lengths - target), axis=1)
    converged = err <= tol
    if m > 6:  # redundant: the lengths need not meet exactly; a stationary pose is the answer
        gradient = np.einsum("nij,ni->nj", jac.pose, jac.lengths - target)
        converged |= np.max(np.abs(gradient), axis=1) <= tol
    return DirectKinematicsResult(position, rotation, converged, err, iterations)


def wrench_matrix(geometry: Geometry, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Structure matrices (N, 6, m): column i is the wrench ``(d_i, (R b_i) x d_i)``, about
    the origin of B in frame A, of a unit pull of cable i, ``d_i`` the unit vector from the
    platform point along the cable (toward a_i, or toward where it leaves its pulley)."""
    position, rotation = _as_poses(position, rotation)
    rb = np.einsum("njk,ik->nij", rotation, geometry.platform)
    if geometry.has_pulleys:
        unit = -cable_jacobians(geometry, position, rotation).direction
    else:
        vec = geometry.base[None] - (position[:, None, :] + rb)  # from platform point to base point
        unit = vec / np.linalg.norm(vec, axis=-1, keepdims=True)
    return np.concatenate([unit, np.cross(rb, unit)], axis=-1).transpose(0, 2, 1)


def gravity_wrench(rotation: np.ndarray, mass: float, center_of_mass: np.ndarray) -> np.ndarray:
    """The platform's weight as a wrench (N, 6) about the origin of B, frame A: force
    ``m g (0, 0, -1)`` acting at ``R c`` (``center_of_mass`` c in frame B, metres; kg)."""
    weight = np.array([0.0, 0.0, -mass * GRAVITY])
    rc = np.asarray(rotation, dtype=float).reshape(-1, 3, 3) @ np.asarray(center_of_mass, dtype=float)
    return np.concatenate([np.broadcast_to(weight, rc.shape), np.cross(rc, weight)], axis=-1)


def cable_tensions(
    geometry: Geometry,
    position: np.ndarray,
    rotation: np.ndarray,
    *,
    mass: float,
    center_of_mass: np.ndarray,
) -> np.ndarray:
    """Static cable tensions (N, 6), newtons, holding a 6-cable platform against gravity.

    Solves ``sum_i t_i w_i = -w_gravity`` (:func:`wrench_matrix`, :func:`gravity_wrench`).
    Poses whose structure matrix is singular get NaN. With more than six cables the
    tensions are not determined by statics (:func:`.statics.tensions_within_limits` asks
    whether some distribution within limits exists); this raises :class:`InputError`.
    """
    if geometry.n_cables != 6:
        raise InputError(
            f"static tensions are determined for 6 cables only, not {geometry.n_cables}: measure them (JointState "
            "effort)"
        )
    position, rotation = _as_poses(position, rotation)
    structure = wrench_matrix(geometry, position, rotation)
    gravity = gravity_wrench(rotation, mass, center_of_mass)
    tensions = np.full((position.shape[0], 6), np.nan)
    cond = np.linalg.cond(structure)
    ok = np.isfinite(cond) & (cond < 1e8)
    if np.any(ok):
        tensions[ok] = np.linalg.solve(structure[ok], -gravity[ok][..., None])[..., 0]
    return tensions


def hangs_below_base(geometry: Geometry, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """True where every platform point lies below every base point (N,): the assembly mode a
    hanging cable robot can be in. The mirror image through the base plane, which has nearly
    the same cable lengths, fails this test."""
    position, rotation = _as_poses(position, rotation)
    z = position[:, None, 2] + np.einsum("nk,ik->ni", rotation[:, 2, :], geometry.platform)
    return (z < geometry.base[:, 2].min()).all(axis=1)


def tensions_feasible(tensions: np.ndarray, minimum: float, maximum: float) -> np.ndarray:
    """True where every cable pulls with at least ``minimum`` and at most ``maximum`` newtons."""
    return (
        np.all(np.isfinite(tensions), axis=1)
        & np.all(tensions >= minimum, axis=1)
        & np.all(tensions <= maximum, axis=1)
    )
