"""Rotation helpers, batched over leading axes.

All rotation matrices map vectors from a body frame to a reference frame. Angles are
radians. Perturbations used by the solvers are taken on the left, in the reference frame:
``R_new = exp([w]_x) @ R``.

The maths is :class:`scipy.spatial.transform.Rotation`'s; only the logarithm is written out,
because it is 2 to 18 times faster than scipy's for 1 to 10,000 matrices (scipy goes through
a quaternion and orthonormalizes every matrix first), and the exponential of one vector (each
step of a one-pose solve) is scipy's arithmetic written out on Python floats, its bits at 2.5
against 15 us a call (scipy's array-API layer costs more than the arithmetic for one).
``python bench/rotations.py`` prints the figures; one run on two shared cores, per call:
N=1: exp 10.6 us (scipy) / 21.5 (Rodrigues written out); log 20.7 (ours) / 46.1 (scipy);
N=100: exp 12.1 / 31.1; log 24.5 / 124.0. scipy's Euler angles are slower than writing the
product out for batches (about 4x at N=100) but run once per batch of drawn poses in the
simulator, not in a solver loop. Functions take any leading shape; scipy before 1.17 only
takes (N, 3) and (N, 3, 3), so the batch is flattened for it.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation


def exp_so3(w: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) (axis times angle, radians) to rotation matrices (..., 3, 3)."""
    w = np.asarray(w, dtype=float)
    if w.size == 3:  # one vector (a pose solve's step): scipy's arithmetic on Python floats
        entries = _exp_one(*w.ravel().tolist())
        if entries is not None:
            return np.array(entries).reshape(w.shape[:-1] + (3, 3))
    return Rotation.from_rotvec(w.reshape(-1, 3)).as_matrix().reshape(w.shape[:-1] + (3, 3))


def _exp_one(wx: float, wy: float, wz: float) -> list[list[float]] | None:
    """The rows of the rotation matrix of one rotation vector by scipy's own arithmetic
    (``Rotation.from_rotvec`` then ``as_matrix``: the unit quaternion, its half-angle sine by a
    series below 1 mrad, then the matrix of the quaternion), operation for operation, so that
    it gives scipy's bits (``test_rotations`` compares them) at a sixth of its call's cost.
    None for a vector that is not finite (left to scipy)."""
    angle = math.sqrt(wx * wx + wy * wy + wz * wz)
    if not math.isfinite(angle):
        return None
    if angle <= 1e-3:
        angle2 = angle * angle
        scale = 0.5 - angle2 / 48 + angle2 * angle2 / 3840
    else:
        scale = math.sin(angle / 2) / angle
    x, y, z, w = wx * scale, wy * scale, wz * scale, math.cos(angle / 2)
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    return [
        [x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw)],
        [2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw)],
        [2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2],
    ]


def log_so3(rot: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) to rotation vectors (..., 3), angle in [0, pi].

    Written out rather than ``Rotation.from_matrix(rot).as_rotvec()``: see the module
    docstring for the figures. ``rot`` must be a rotation matrix (it is not orthonormalized).
    """
    rot = np.asarray(rot, dtype=float)
    # angle from the trace, axis times 2 sin(angle) from the antisymmetric part
    cos = np.clip((np.trace(rot, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    vee = np.stack(
        [rot[..., 2, 1] - rot[..., 1, 2], rot[..., 0, 2] - rot[..., 2, 0], rot[..., 1, 0] - rot[..., 0, 1]],
        axis=-1,
    )
    sin = np.sin(theta)
    small = theta < 1e-6
    near_pi = theta > np.pi - 1e-6
    # theta / (2 sin theta), by its series near 0 (where the antisymmetric part carries the angle)
    scale = np.where(small, 0.5 + theta**2 / 12.0, theta / (2.0 * np.where(small, 1.0, sin)))
    out = scale[..., None] * vee
    if np.any(near_pi):
        # Near pi the antisymmetric part vanishes: read the axis off the symmetric part,
        # (R + I) / 2 = u u^T at pi, whose largest diagonal entry picks a well-scaled column.
        sym = (rot[near_pi] + np.eye(3)) / 2.0
        idx = np.argmax(np.diagonal(sym, axis1=-2, axis2=-1), axis=-1)
        axis = sym[np.arange(len(idx)), :, idx]
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        out[near_pi] = axis * theta[near_pi][..., None]
    return out


def from_euler_zyx(yaw, pitch, roll) -> np.ndarray:
    """Rotation ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (radians; intrinsic z-y'-x'') for arrays
    of angles broadcast together; shape (..., 3, 3)."""
    angles = np.stack(np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (yaw, pitch, roll))), axis=-1)
    return Rotation.from_euler("ZYX", angles.reshape(-1, 3)).as_matrix().reshape(angles.shape[:-1] + (3, 3))


def rot_z(angle: float | np.ndarray) -> np.ndarray:
    """Rotation about the z axis by ``angle`` (radians); shape (..., 3, 3)."""
    return from_euler_zyx(angle, 0.0, 0.0)


def rot_x(angle: float | np.ndarray) -> np.ndarray:
    """Rotation about the x axis by ``angle`` (radians); shape (..., 3, 3)."""
    return from_euler_zyx(0.0, 0.0, angle)


def roll_pitch_yaw(rotation: np.ndarray) -> np.ndarray:
    """The ZYX angles (N, 3; roll, pitch, yaw, radians) of rotations (N, 3, 3) (B to A):
    ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    rotation = np.asarray(rotation, dtype=float)
    roll = np.arctan2(rotation[:, 2, 1], rotation[:, 2, 2])
    pitch = -np.arcsin(np.clip(rotation[:, 2, 0], -1.0, 1.0))
    yaw = np.arctan2(rotation[:, 1, 0], rotation[:, 0, 0])
    return np.column_stack([roll, pitch, yaw])
