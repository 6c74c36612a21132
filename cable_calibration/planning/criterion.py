"""The criterion plans and guidance choose poses by: the platform pose error a calibrated
geometry leaves over the workspace (I-optimality), or the information's log-determinant
(D-optimality).

How a geometry error moves the platform. A controller commands encoder readings from the
estimated geometry, ``q = l(x, theta_hat) - rho_hat``; the robot, whose geometry is
``theta``, reaches the pose ``x + dx`` at which its cables have the commanded lengths. To
first order, with the cable rows of the readings' Jacobians (:func:`reading_jacobians`:
``Q_x = dq/dx``, m x 6, and ``Q_theta = dq/dtheta``, m x P, from :mod:`..model.kinematics`)::

    Q_x dx + Q_theta (theta - theta_hat) = 0   ->   dx = -Q_x^+ Q_theta (theta - theta_hat)

(the least-squares pose for m > 6 redundant cables; the controller's direct kinematics from
measured lengths errs by the same, with the other sign). ``dx = (dp, dw)``: the position of
B's origin (metres, frame A) and the rotation increment (radians, frame A). With ``Sigma``
the covariance of the free parameters (their information plus the prior; the gauge fixed by
the frame convention, as the published geometry is), the pose error at ``x`` has covariance
``A Sigma A^T``, ``A = Q_x^+ Q_theta`` (6 x P). Averaged over workspace samples ``x_s``::

    position variance  V_p = mean_s tr(A_p Sigma A_p^T) = tr(M_p Sigma),   M_p = mean_s A_p^T A_p   (m^2)
    rotation variance  V_r = tr(M_r Sigma)                                                        (rad^2)

and they combine as ``V = V_p + L^2 V_r`` (m^2), ``L`` the platform's radius (the RMS
distance of its attachment points from their centroid, :func:`platform_radius`): a rotation
error counts as the displacement it gives a point at the platform's edge. ``V`` is the
I-optimal criterion (lower is better); its square roots are the predicted RMS pose errors
(:class:`PredictedError`). The D-optimal criterion is the log-determinant of the information
(higher is better). Both are reported for every design.

Everything here works on the information a pose set gives (:mod:`.selection` and the
information factors of :mod:`..estimation.observability`, whatever sensors they stack) and
on the cable rows alone for the pose error: the sensor set may change without touching it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.geometry import Geometry
from ..model.kinematics import cable_jacobians


def reading_jacobians(geometry: Geometry, position: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The encoder readings' Jacobians at N poses (rigid cables, ``q = l - rho``): with respect
    to the pose increment (N, m, 6) and to the geometry's vector (N, m, P; its layout:
    base and platform points, offsets and, with pulleys, radii)."""
    cab = cable_jacobians(geometry, position, rotation)
    lay = geometry.layout
    n, m = cab.lengths.shape
    jac = np.zeros((n, m, lay.n_params))
    cables = np.arange(m)
    for k in range(3):
        jac[:, cables, lay.base.start + 3 * cables + k] = cab.base[:, :, k]
        jac[:, cables, lay.platform.start + 3 * cables + k] = cab.platform[:, :, k]
    jac[:, cables, lay.offsets.start + cables] = -1.0
    if lay.radii is not None:
        jac[:, cables, lay.radii.start + cables] = cab.radius
    return cab.pose, jac


def pose_sensitivities(geometry: Geometry, position: np.ndarray, rotation: np.ndarray, free: np.ndarray) -> np.ndarray:
    """``A = Q_x^+ Q_theta`` (N, 6, P) over the parameters ``free``: how an error of the
    geometry moves the platform at each pose (position metres, rotation radians, per unit of
    each parameter; the sign is immaterial to the variance)."""
    pose, geometry_jacobian = reading_jacobians(geometry, position, rotation)
    return np.linalg.pinv(pose) @ geometry_jacobian[:, :, free]


def platform_radius(geometry: Geometry) -> float:
    """RMS distance (m) of the platform points from their centroid: the length ``L`` that
    turns a rotation variance into a displacement variance."""
    points = geometry.platform - geometry.platform.mean(axis=0)
    return float(np.sqrt(np.mean(np.sum(points**2, axis=1))))


@dataclass(frozen=True)
class PoseErrorModel:
    """How the geometry's covariance becomes the mean platform-pose variance over workspace
    samples: ``position`` M_p and ``rotation`` M_r (P, P; the variance is ``tr(M Sigma)``, m^2
    and rad^2) and the platform's radius ``length`` (m) that combines them."""

    position: np.ndarray
    rotation: np.ndarray
    length: float

    @property
    def combined(self) -> np.ndarray:
        """M_p + L^2 M_r: the combined variance is ``tr(combined Sigma)`` (m^2)."""
        return self.position + self.length**2 * self.rotation


def pose_error_model(
    geometry: Geometry, position: np.ndarray, rotation: np.ndarray, free: np.ndarray
) -> PoseErrorModel:
    """The :class:`PoseErrorModel` of ``geometry`` over the workspace samples (``position``
    (S, 3), ``rotation`` (S, 3, 3)) for the parameters ``free``."""
    a = pose_sensitivities(geometry, position, rotation, free)
    samples = len(a)
    m_position = np.einsum("ski,skj->ij", a[:, :3], a[:, :3]) / samples
    m_rotation = np.einsum("ski,skj->ij", a[:, 3:], a[:, 3:]) / samples
    return PoseErrorModel(m_position, m_rotation, platform_radius(geometry))


def prior_information(prior_sigma: np.ndarray) -> np.ndarray:
    """The prior's information (P, P) from its standard deviations over the free parameters
    (inf: no prior on that one)."""
    return np.diag(1.0 / np.asarray(prior_sigma, dtype=float) ** 2)


@dataclass(frozen=True)
class PredictedError:
    """What a pose set leaves, predicted: the RMS platform ``position`` error (m) and
    ``rotation`` error (rad) over the workspace samples, their ``combined`` RMS (m, the square
    root of the I-optimal criterion), the information's ``log_det`` (D-optimality) and the
    free parameters' standard deviations ``std`` (P,)."""

    position: float
    rotation: float
    combined: float
    log_det: float
    std: np.ndarray


def predicted_error(model: PoseErrorModel, information: np.ndarray) -> PredictedError:
    """The :class:`PredictedError` of a pose set whose information (prior included) is
    ``information`` (P, P)."""
    covariance = np.linalg.inv(information)
    variance_p = float(np.trace(model.position @ covariance))
    variance_r = float(np.trace(model.rotation @ covariance))
    return PredictedError(
        position=float(np.sqrt(max(variance_p, 0.0))),
        rotation=float(np.sqrt(max(variance_r, 0.0))),
        combined=float(np.sqrt(max(variance_p + model.length**2 * variance_r, 0.0))),
        log_det=float(np.linalg.slogdet(information)[1]),
        std=np.sqrt(np.maximum(np.diag(covariance), 0.0)),
    )
