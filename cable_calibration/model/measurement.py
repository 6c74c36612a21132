"""The two-inclinometer measurement model.

Inclinometer 1's sensitive axis is x of frame B; inclinometer 2's is ``(-sin g, cos g, 0)``
in B, g being the non-perpendicularity angle. Each reads the angle (radians) between its axis
and the horizontal plane of A, positive when the axis points up:

    alpha1 = asin(R[2,0])
    alpha2 = asin(R[2,1] cos g - R[2,0] sin g)          (exact)
    alpha2 = asin(R[2,1] - R[2,0] sin g)                (the paper's first-order form)

Jacobians are with respect to the rotation increment dw of :mod:`kinematics` (frame A) and g.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .geometry import GAMMA_INDEX, N_PARAMS, Geometry
from .kinematics import cable_jacobians


def _sines(rotation: np.ndarray, gamma: float, first_order: bool) -> tuple[np.ndarray, np.ndarray]:
    r20, r21 = rotation[:, 2, 0], rotation[:, 2, 1]
    cos_g = 1.0 if first_order else np.cos(gamma)
    return r20, r21 * cos_g - r20 * np.sin(gamma)


def tilts(rotation: np.ndarray, gamma: float, first_order: bool = False) -> np.ndarray:
    """Inclinometer angles (N, 2), radians, at rotations (N, 3, 3)."""
    s1, s2 = _sines(np.asarray(rotation, dtype=float), gamma, first_order)
    return np.arcsin(np.clip(np.stack([s1, s2], axis=-1), -1.0, 1.0))


def tilt_jacobians(rotation: np.ndarray, gamma: float, first_order: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Angles (N, 2), their Jacobian with respect to the pose increment (N, 2, 6; zero
    for dp) and with respect to gamma (N, 2)."""
    rotation = np.asarray(rotation, dtype=float)
    s1, s2 = _sines(rotation, gamma, first_order)
    n = rotation.shape[0]
    # Under R <- (I + [dw]x) R the bottom row changes by d R[2,j] = R[1,j] dw_x - R[0,j] dw_y
    # (and not with dw_z); the entries are written in place (np.stack is slow on small arrays).
    cos_g, sin_g = (1.0 if first_order else np.cos(gamma)), np.sin(gamma)
    inv1 = 1.0 / np.sqrt(np.maximum(1.0 - s1**2, 1e-12))
    inv2 = 1.0 / np.sqrt(np.maximum(1.0 - s2**2, 1e-12))
    pose = np.zeros((n, 2, 6))
    pose[:, 0, 3] = rotation[:, 1, 0] * inv1  # d R[2,0] / dw_x
    pose[:, 0, 4] = -rotation[:, 0, 0] * inv1  # d R[2,0] / dw_y
    pose[:, 1, 3] = (cos_g * rotation[:, 1, 1] - sin_g * rotation[:, 1, 0]) * inv2
    pose[:, 1, 4] = (sin_g * rotation[:, 0, 0] - cos_g * rotation[:, 0, 1]) * inv2
    d_s2_d_gamma = -rotation[:, 2, 0] * np.cos(gamma)
    if not first_order:
        d_s2_d_gamma = d_s2_d_gamma - rotation[:, 2, 1] * sin_g
    d_gamma = np.zeros((n, 2))
    d_gamma[:, 1] = d_s2_d_gamma * inv2
    angles = np.empty((n, 2))
    angles[:, 0], angles[:, 1] = s1, s2
    angles = np.arcsin(np.clip(angles, -1.0, 1.0, out=angles), out=angles)
    return angles, pose, d_gamma


# --- The full measurement of one rest pose: six encoder readings and two tilts -------------

N_MEASUREMENTS = 8  # per pose: q_1..q_6 (metres), alpha_1, alpha_2 (radians)


@dataclass(frozen=True)
class Observations:
    """Rest-pose measurements with their standard deviations.

    ``readings`` (N, 6): encoder cable lengths, metres. ``tilts`` (N, 2): inclinometer
    angles, radians. ``sigma_readings`` (N, 6) and ``sigma_tilts`` (N, 2): the standard
    deviation of each value (scalars are broadcast), e.g. a sensor's noise divided by the
    square root of the samples averaged over a dwell.
    """

    readings: np.ndarray
    tilts: np.ndarray
    sigma_readings: np.ndarray
    sigma_tilts: np.ndarray

    def __post_init__(self) -> None:
        readings = np.array(self.readings, dtype=float)
        tilts_ = np.array(self.tilts, dtype=float)
        if readings.ndim != 2 or readings.shape[1] != 6:
            raise InputError(f"readings must have shape (N, 6), got {readings.shape}")
        n = readings.shape[0]
        if tilts_.shape != (n, 2):
            raise InputError(f"tilts must have shape ({n}, 2) to match the readings, got {tilts_.shape}")
        sig_r = np.broadcast_to(np.asarray(self.sigma_readings, dtype=float), (n, 6)).copy()
        sig_t = np.broadcast_to(np.asarray(self.sigma_tilts, dtype=float), (n, 2)).copy()
        for name, arr in (("readings", readings), ("tilts", tilts_), ("sigma_readings", sig_r), ("sigma_tilts", sig_t)):
            if not np.all(np.isfinite(arr)):
                bad = np.flatnonzero(~np.all(np.isfinite(arr.reshape(n, -1)), axis=1))
                raise InputError(f"{name} hold NaN or infinite values (poses {bad[:10].tolist()})")
        if np.any(sig_r <= 0) or np.any(sig_t <= 0):
            raise InputError("standard deviations must be positive")
        if np.any(np.abs(tilts_) >= np.pi / 2):
            raise InputError("tilts must lie strictly between -pi/2 and pi/2 rad")
        for name, arr in (("readings", readings), ("tilts", tilts_), ("sigma_readings", sig_r), ("sigma_tilts", sig_t)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return self.readings.shape[0]

    @property
    def values(self) -> np.ndarray:
        """(N, 8): readings then tilts."""
        return np.concatenate([self.readings, self.tilts], axis=1)

    @property
    def sigmas(self) -> np.ndarray:
        """(N, 8): standard deviations matching :attr:`values`."""
        return np.concatenate([self.sigma_readings, self.sigma_tilts], axis=1)

    def subset(self, index) -> "Observations":
        return Observations(self.readings[index], self.tilts[index], self.sigma_readings[index], self.sigma_tilts[index])


@dataclass(frozen=True)
class Prediction:
    """Predicted measurements (N, 8) and their Jacobians: ``pose`` (N, 8, 6) with respect to
    the pose increments, ``geometry`` (N, 8, 43) with respect to the packed geometry."""

    values: np.ndarray
    pose: np.ndarray
    geometry: np.ndarray


def predict(geometry: Geometry, position: np.ndarray, rotation: np.ndarray, first_order: bool = False) -> Prediction:
    """Encoder readings and tilts the model predicts at these poses, with Jacobians."""
    cab = cable_jacobians(geometry, position, rotation)
    angles, tilt_pose, tilt_gamma = tilt_jacobians(rotation, geometry.gamma, first_order)
    n = cab.lengths.shape[0]
    values = np.concatenate([cab.lengths - geometry.offsets, angles], axis=1)
    pose = np.concatenate([cab.pose, tilt_pose], axis=1)
    jac = np.zeros((n, N_MEASUREMENTS, N_PARAMS))
    cables = np.arange(6)
    for k in range(3):
        jac[:, cables, 3 * cables + k] = cab.base[:, :, k]  # d q_i / d a_i
        jac[:, cables, 18 + 3 * cables + k] = cab.platform[:, :, k]  # d q_i / d b_i
    jac[:, cables, 36 + cables] = -1.0  # q_i = l_i - rho_i
    jac[:, 6:, GAMMA_INDEX] = tilt_gamma
    return Prediction(values=values, pose=pose, geometry=jac)
