"""The two inclinometers' reading model and its Jacobians, the arithmetic the
:class:`~.inclinometers.Inclinometers` kind evaluates (radians; rotations B to A, (N, 3, 3)).

Axis 1 is B's x axis, axis 2 is ``(-sin g, cos g, 0)`` in B (g the non-perpendicularity
angle); the angle of axis k above the horizontal plane of A is ``alpha1 = asin(R[2,0])``,
``alpha2 = asin(R[2,1] cos g - R[2,0] sin g)``, and inclinometer k reads ``scale_k * alpha_k
+ bias_k``. Jacobians are with respect to the rotation increment dw of
:mod:`~cable_calibration.model.kinematics` (frame A), g and the scales. Many rotations on
arrays (:func:`tilt_jacobians`); one on Python floats (:func:`tilts_of_one`: the same bits,
a pose solve's step).
"""

from __future__ import annotations

import functools
import math

import numpy as np


def _sines(rotation: np.ndarray, cos_gamma, sin_gamma) -> tuple[np.ndarray, np.ndarray]:
    """The sines (N,) of the two axes' angles above the horizontal, gamma given by its cosine and sine."""
    r20, r21 = rotation[:, 2, 0], rotation[:, 2, 1]
    return r20, r21 * cos_gamma - r20 * sin_gamma


def angles_to_axes(rotation: np.ndarray, gamma: float) -> np.ndarray:
    """The true angles alpha (N, 2), radians, of the two sensitive axes above the horizontal
    at rotations (N, 3, 3) (B to A), without bias and scale."""
    s1, s2 = _sines(np.asarray(rotation, dtype=float), np.cos(gamma), np.sin(gamma))
    return np.arcsin(np.clip(np.stack([s1, s2], axis=-1), -1.0, 1.0))


_ONE = np.ones(2)  # no scale error
_ZERO = np.zeros(2)  # no bias
_ONE.setflags(write=False)
_ZERO.setflags(write=False)


def tilts(rotation: np.ndarray, gamma: float, bias=_ZERO, scale=_ONE) -> np.ndarray:
    """Readings (N, 2), radians, of two inclinometers at rotations (N, 3, 3): ``scale * alpha
    + bias`` (``bias`` (2,) rad, ``scale`` (2,) factor; none by default)."""
    return angles_to_axes(rotation, gamma) * np.asarray(scale, dtype=float) + np.asarray(bias, dtype=float)


def tilt_jacobians(
    rotation: np.ndarray, gamma: float, bias=_ZERO, scale=_ONE
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Readings of two inclinometers (N, 2, radians), their Jacobian with respect to the pose
    increment (N, 2, 6; zero for dp), with respect to gamma (N, 2), and with respect to the
    scale factors (N, 2: reading k's derivative by scale_k, which is alpha_k; the derivative
    by bias_k is 1)."""
    rotation = np.asarray(rotation, dtype=float)
    n = rotation.shape[0]
    if n == 1:
        return _tilt_jacobians_of_one(rotation[0], gamma, bias, scale)
    # Both axes' sines in one (N, 2) array, then scale_k d asin(s) / ds, the angles and the
    # readings for both at once (the same arithmetic per entry as one axis at a time).
    cos_g, sin_g = np.cos(gamma), np.sin(gamma)
    sines = np.empty((n, 2))
    sines[:, 0], sines[:, 1] = _sines(rotation, cos_g, sin_g)
    k = np.array((scale[0], scale[1]), dtype=float)
    inv = k / np.sqrt(np.maximum(1.0 - sines**2, 1e-12))
    inv1, inv2 = inv[:, 0], inv[:, 1]
    # Under R <- (I + [dw]x) R the bottom row changes by d R[2,j] = R[1,j] dw_x - R[0,j] dw_y
    # (and not with dw_z); the entries are written in place (np.stack is slow on small arrays).
    pose = np.zeros((n, 2, 6))
    pose[:, 0, 3] = rotation[:, 1, 0] * inv1  # d R[2,0] / dw_x
    pose[:, 0, 4] = -rotation[:, 0, 0] * inv1  # d R[2,0] / dw_y
    pose[:, 1, 3] = (cos_g * rotation[:, 1, 1] - sin_g * rotation[:, 1, 0]) * inv2
    pose[:, 1, 4] = (sin_g * rotation[:, 0, 0] - cos_g * rotation[:, 0, 1]) * inv2
    d_gamma = np.zeros((n, 2))
    d_gamma[:, 1] = -(rotation[:, 2, 0] * cos_g + rotation[:, 2, 1] * sin_g) * inv2
    alpha = np.arcsin(np.clip(sines, -1.0, 1.0, out=sines), out=sines)
    readings = k * alpha + np.array((bias[0], bias[1]), dtype=float)
    return readings, pose, d_gamma, alpha


def _tilt_jacobians_of_one(rotation: np.ndarray, gamma: float, bias, scale):
    """:func:`tilt_jacobians` at one rotation (3, 3), from :func:`tilts_of_one`."""
    readings, slopes, d_gamma, alpha = tilts_of_one(rotation, gamma, bias, scale)
    pose = np.zeros((1, 2, 6))
    pose[0, :, 3:5] = slopes
    return np.array([readings]), pose, np.array([[0.0, d_gamma]]), np.array([alpha])


def tilts_of_one(rotation: np.ndarray, gamma: float, bias, scale):
    """The arithmetic of :func:`tilt_jacobians` at one rotation (3, 3), entry by entry on
    Python floats (the sines and angles by numpy's own functions), so the same bits at a
    fifth of the small arrays' cost: the two readings, their slopes by (dw_x, dw_y) (2 x 2),
    the second reading's derivative by gamma and the two angles."""
    (r00, r01, _), (r10, r11, _), (r20, r21, _) = rotation.tolist()
    if type(gamma) is float:  # (kept per value and sign; another type, numpy's scalars, reckoned each time)
        cos_g, sin_g = _cos_sin(gamma, math.copysign(1.0, gamma))
    else:
        cos_g, sin_g = float(np.cos(gamma)), float(np.sin(gamma))
    k1, k2 = float(scale[0]), float(scale[1])
    s2 = r21 * cos_g - r20 * sin_g
    inv1 = k1 / math.sqrt(max(1.0 - r20 * r20, 1e-12))
    inv2 = k2 / math.sqrt(max(1.0 - s2 * s2, 1e-12))
    alpha1, alpha2 = np.arcsin((min(max(r20, -1.0), 1.0), min(max(s2, -1.0), 1.0))).tolist()
    slopes = [
        [r10 * inv1, -r00 * inv1],
        [(cos_g * r11 - sin_g * r10) * inv2, (sin_g * r00 - cos_g * r01) * inv2],
    ]
    readings = [k1 * alpha1 + float(bias[0]), k2 * alpha2 + float(bias[1])]
    return readings, slopes, -(r20 * cos_g + r21 * sin_g) * inv2, [alpha1, alpha2]


@functools.lru_cache(maxsize=64)
def _cos_sin(gamma: float, _sign: float) -> tuple[float, float]:
    """``cos`` and ``sin`` of ``gamma`` (a Python float) by numpy's functions (those of the
    many-pose model), as floats, kept: every one-pose evaluation of a geometry asks for its
    gamma's. (Keyed by the sign too: 0.0 and -0.0 are one key alone, and their sines differ in
    sign; floats only: numpy's scalars of other precisions are equal keys with other sines.)"""
    return float(np.cos(gamma)), float(np.sin(gamma))
