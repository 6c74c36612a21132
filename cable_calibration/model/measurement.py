"""The two-inclinometer measurement model.

Inclinometer 1's sensitive axis is x of frame B; inclinometer 2's is ``(-sin g, cos g, 0)``
in B, g being the non-perpendicularity angle. The angle (radians) between axis k and the
horizontal plane of A, positive when the axis points up, is

    alpha1 = asin(R[2,0])
    alpha2 = asin(R[2,1] cos g - R[2,0] sin g)

and inclinometer k reads ``scale_k * alpha_k + bias_k`` (zero bias ``bias_k`` in radians,
scale factor ``scale_k`` dimensionless, 1 = none; :class:`Geometry` ``inclinometer_bias``,
``inclinometer_scale``).

Jacobians are with respect to the rotation increment dw of :mod:`kinematics` (frame A), g,
the biases and the scales.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .geometry import N_CABLES, Geometry
from .kinematics import cable_jacobians

_ONE = np.ones(2)  # no scale error
_ZERO = np.zeros(2)  # no bias
_ONE.setflags(write=False)
_ZERO.setflags(write=False)


def _sines(rotation: np.ndarray, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    r20, r21 = rotation[:, 2, 0], rotation[:, 2, 1]
    return r20, r21 * np.cos(gamma) - r20 * np.sin(gamma)


def angles_to_axes(rotation: np.ndarray, gamma: float) -> np.ndarray:
    """The true angles alpha (N, 2), radians, of the two sensitive axes above the horizontal
    at rotations (N, 3, 3) (B to A), without bias and scale."""
    s1, s2 = _sines(np.asarray(rotation, dtype=float), gamma)
    return np.arcsin(np.clip(np.stack([s1, s2], axis=-1), -1.0, 1.0))


def tilts(rotation: np.ndarray, gamma: float, bias=_ZERO, scale=_ONE) -> np.ndarray:
    """Inclinometer readings (N, 2), radians, at rotations (N, 3, 3): ``scale * alpha + bias``
    (``bias`` (2,) rad, ``scale`` (2,) factor; none by default)."""
    return angles_to_axes(rotation, gamma) * np.asarray(scale, dtype=float) + np.asarray(bias, dtype=float)


def tilt_jacobians(
    rotation: np.ndarray, gamma: float, bias=_ZERO, scale=_ONE
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Readings (N, 2, radians), their Jacobian with respect to the pose increment (N, 2, 6;
    zero for dp), with respect to gamma (N, 2), and with respect to the scale factors
    (N, 2: reading k's derivative by scale_k, which is alpha_k; the derivative by bias_k is 1)."""
    rotation = np.asarray(rotation, dtype=float)
    s1, s2 = _sines(rotation, gamma)
    n = rotation.shape[0]
    k1, k2 = float(scale[0]), float(scale[1])
    # Under R <- (I + [dw]x) R the bottom row changes by d R[2,j] = R[1,j] dw_x - R[0,j] dw_y
    # (and not with dw_z); the entries are written in place (np.stack is slow on small arrays).
    cos_g, sin_g = np.cos(gamma), np.sin(gamma)
    inv1 = k1 / np.sqrt(np.maximum(1.0 - s1**2, 1e-12))  # scale_k d asin(s) / ds
    inv2 = k2 / np.sqrt(np.maximum(1.0 - s2**2, 1e-12))
    pose = np.zeros((n, 2, 6))
    pose[:, 0, 3] = rotation[:, 1, 0] * inv1  # d R[2,0] / dw_x
    pose[:, 0, 4] = -rotation[:, 0, 0] * inv1  # d R[2,0] / dw_y
    pose[:, 1, 3] = (cos_g * rotation[:, 1, 1] - sin_g * rotation[:, 1, 0]) * inv2
    pose[:, 1, 4] = (sin_g * rotation[:, 0, 0] - cos_g * rotation[:, 0, 1]) * inv2
    d_gamma = np.zeros((n, 2))
    d_gamma[:, 1] = -(rotation[:, 2, 0] * cos_g + rotation[:, 2, 1] * sin_g) * inv2
    alpha = np.empty((n, 2))
    alpha[:, 0], alpha[:, 1] = s1, s2
    alpha = np.arcsin(np.clip(alpha, -1.0, 1.0, out=alpha), out=alpha)
    readings = np.empty((n, 2))
    readings[:, 0] = k1 * alpha[:, 0] + float(bias[0])
    readings[:, 1] = k2 * alpha[:, 1] + float(bias[1])
    return readings, pose, d_gamma, alpha


# --- The full measurement of one rest pose: m encoder readings and two tilts -------------

N_TILTS = 2
N_MEASUREMENTS = N_CABLES + N_TILTS  # per pose of the 6-cable robot: q_1..q_6 (metres), alpha_1, alpha_2 (radians)


@dataclass(frozen=True)
class Observations:
    """Rest-pose measurements with their standard deviations.

    ``readings`` (N, m): encoder cable lengths, metres. ``tilts`` (N, 2): inclinometer
    angles, radians. ``sigma_readings`` (N, m) and ``sigma_tilts`` (N, 2): the standard
    deviation of each value (scalars are broadcast), e.g. a sensor's noise divided by the
    square root of the samples averaged over a dwell. ``stretch`` (N, m), optional: each
    cable's elastic stretch factor ``1 + T_i / EA_i`` at that pose (:mod:`.stretch`; None:
    rigid cables), so that the encoder reads ``l_i / stretch_i - rho_i``.
    """

    readings: np.ndarray
    tilts: np.ndarray
    sigma_readings: np.ndarray
    sigma_tilts: np.ndarray
    stretch: np.ndarray | None = None

    def __post_init__(self) -> None:
        readings = np.array(self.readings, dtype=float)
        tilts_ = np.array(self.tilts, dtype=float)
        if readings.ndim != 2 or readings.shape[1] < 6:
            raise InputError(f"readings must have shape (N, m) with m >= 6 cables, got {readings.shape}")
        n, m = readings.shape
        if tilts_.shape != (n, 2):
            raise InputError(f"tilts must have shape ({n}, 2) to match the readings, got {tilts_.shape}")
        sig_r = np.broadcast_to(np.asarray(self.sigma_readings, dtype=float), (n, m)).copy()
        sig_t = np.broadcast_to(np.asarray(self.sigma_tilts, dtype=float), (n, 2)).copy()
        arrays = [("readings", readings), ("tilts", tilts_), ("sigma_readings", sig_r), ("sigma_tilts", sig_t)]
        stretch = None
        if self.stretch is not None:
            stretch = np.array(self.stretch, dtype=float)
            if stretch.shape != (n, m):
                raise InputError(f"stretch must have shape ({n}, {m}) to match the readings, got {stretch.shape}")
            arrays.append(("stretch", stretch))
        for name, arr in arrays:
            if not np.all(np.isfinite(arr)):
                bad = np.flatnonzero(~np.all(np.isfinite(arr.reshape(n, -1)), axis=1))
                raise InputError(f"{name} hold NaN or infinite values (poses {bad[:10].tolist()})")
        if np.any(sig_r <= 0) or np.any(sig_t <= 0):
            raise InputError("standard deviations must be positive")
        if stretch is not None and np.any(stretch < 1.0):
            raise InputError("stretch factors 1 + T/EA must be >= 1 (a cable does not push)")
        if np.any(np.abs(tilts_) >= np.pi / 2):
            raise InputError("tilts must lie strictly between -pi/2 and pi/2 rad")
        for name, arr in arrays:
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return self.readings.shape[0]

    @property
    def n_cables(self) -> int:
        return self.readings.shape[1]

    @property
    def values(self) -> np.ndarray:
        """(N, m + 2): readings then tilts."""
        return np.concatenate([self.readings, self.tilts], axis=1)

    @property
    def sigmas(self) -> np.ndarray:
        """(N, m + 2): standard deviations matching :attr:`values`."""
        return np.concatenate([self.sigma_readings, self.sigma_tilts], axis=1)

    def subset(self, index) -> "Observations":
        stretch = None if self.stretch is None else self.stretch[index]
        return Observations(
            self.readings[index], self.tilts[index], self.sigma_readings[index], self.sigma_tilts[index], stretch
        )

    def rescaled(self, cable_factor, tilt_factors) -> "Observations":
        """The same measurements with their sigmas multiplied (cables by ``cable_factor``,
        scalar or (m,); tilts by ``tilt_factors`` (2,))."""
        return Observations(
            self.readings, self.tilts, self.sigma_readings * cable_factor, self.sigma_tilts * tilt_factors, self.stretch
        )


@dataclass(frozen=True)
class Prediction:
    """Predicted measurements (N, m + 2) and their Jacobians: ``pose`` (N, m + 2, 6) with
    respect to the pose increments, ``geometry`` (N, m + 2, P) with respect to the packed
    geometry (its :attr:`Geometry.layout`; P = 47 for the 6-cable robot)."""

    values: np.ndarray
    pose: np.ndarray
    geometry: np.ndarray


def predict(
    geometry: Geometry, position: np.ndarray, rotation: np.ndarray, stretch: np.ndarray | None = None
) -> Prediction:
    """Encoder readings and tilts the model predicts at these poses, with Jacobians;
    ``stretch`` (N, m): the cables' stretch factors (None: rigid)."""
    cab = cable_jacobians(geometry, position, rotation)
    angles, tilt_pose, tilt_gamma, tilt_scale = tilt_jacobians(
        rotation, geometry.gamma, geometry.inclinometer_bias, geometry.inclinometer_scale
    )
    lay = geometry.layout
    m = lay.n_cables
    n = cab.lengths.shape[0]
    inv = np.ones((n, m)) if stretch is None else 1.0 / np.asarray(stretch, dtype=float)
    values = np.concatenate([cab.lengths * inv - geometry.offsets, angles], axis=1)
    pose = np.concatenate([cab.pose * inv[..., None], tilt_pose], axis=1)
    jac = np.zeros((n, m + N_TILTS, lay.n_params))
    cables = np.arange(m)
    for k in range(3):
        jac[:, cables, lay.base.start + 3 * cables + k] = cab.base[:, :, k] * inv  # d q_i / d a_i
        jac[:, cables, lay.platform.start + 3 * cables + k] = cab.platform[:, :, k] * inv  # d q_i / d b_i
    jac[:, cables, lay.offsets.start + cables] = -1.0  # q_i = l_i / stretch_i - rho_i
    if lay.radii is not None:
        jac[:, cables, lay.radii.start + cables] = cab.radius * inv
    jac[:, m:, lay.gamma] = tilt_gamma
    tilt_rows = np.arange(2)
    jac[:, m + tilt_rows, lay.bias.start + tilt_rows] = 1.0  # reading_k = scale_k alpha_k + bias_k
    jac[:, m + tilt_rows, lay.scale.start + tilt_rows] = tilt_scale
    return Prediction(values=values, pose=pose, geometry=jac)
