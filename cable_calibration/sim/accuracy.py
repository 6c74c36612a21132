"""Pose accuracy a geometry gives: what the controller's direct kinematics gets wrong.

For test poses of the real robot, the encoders read the true lengths; a model geometry turns
those readings into poses through the direct kinematics. The error of those poses against
the true ones is the accuracy a user gains from calibration. Where the model's frames are
the convention's of other anchors than the truth's (cables alone: A's tilt and B's rotation
come from the points themselves), :func:`platform_point_error` compares what does not
depend on them: the platform points in A, the estimated frame A aligned to the true one by
its base points (:func:`frame_alignment`, Kabsch's least squares).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.geometry import Geometry
from ..model.kinematics import direct_kinematics, encoder_readings
from ..model.rotations import log_so3
from ..model.sensors.registration import rotation_of
from ..model.stretch import stretch_factors
from .world import World


@dataclass(frozen=True)
class PoseAccuracy:
    """Errors over the test poses: position (metres) and orientation (radians), RMS and
    largest; ``failed``: poses the direct kinematics did not solve."""

    position_rms: float
    position_max: float
    orientation_rms: float
    orientation_max: float
    failed: int


def _solved(model: Geometry, truth: Geometry, position, rotation, world, stiffness, measured=None):
    """The poses the ``model``'s direct kinematics finds from what the encoders read at the
    true poses (started there), and which it solved (``measured``: ``world.measure`` at
    these poses, if the caller has it)."""
    if world is None:
        readings = encoder_readings(truth, position, rotation)
    else:
        readings, tension = measured if measured is not None else world.measure(position, rotation)
        if stiffness is not None:  # the stretched lengths, as readings of the model's offsets
            readings = (readings + model.offsets) * stretch_factors(tension, stiffness) - model.offsets
    dk = direct_kinematics(model, readings, position, rotation)
    return dk.position, dk.rotation, dk.converged


def pose_accuracy(
    model: Geometry,
    truth: Geometry,
    position: np.ndarray,
    rotation: np.ndarray,
    *,
    world: World | None = None,
    stiffness: np.ndarray | None = None,
    measured: tuple[np.ndarray, np.ndarray] | None = None,
) -> PoseAccuracy:
    """Accuracy of ``model`` on the true poses (position (N, 3), rotation (N, 3, 3)) of
    ``truth``; both geometries in the same frame convention. ``world``: the real robot that
    the encoders read (pulleys, stretch; default: ``truth``'s rigid model). ``stiffness``
    (m,, N): what the controller takes the cables' EA to be, with the world's tensions
    (its force sensors): it solves for the stretched lengths ``(q + rho)(1 + T / EA)``
    (None: rigid cables, as the model without stretch has it). ``measured``: what
    ``world.measure`` gives at these poses, when the caller has it already (a benchmark
    judging many geometries on the same poses)."""
    dk_position, dk_rotation, ok = _solved(model, truth, position, rotation, world, stiffness, measured)
    dp = np.linalg.norm(dk_position[ok] - position[ok], axis=1)
    dr = np.linalg.norm(log_so3(np.einsum("nji,njk->nik", rotation[ok], dk_rotation[ok])), axis=1)
    if not ok.any():
        return PoseAccuracy(np.inf, np.inf, np.inf, np.inf, int(len(ok)))
    return PoseAccuracy(
        float(np.sqrt(np.mean(dp**2))),
        float(dp.max()),
        float(np.sqrt(np.mean(dr**2))),
        float(dr.max()),
        int((~ok).sum()),
    )


def frame_alignment(points: np.ndarray, onto: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rigid motion (R (3, 3), t (3,)) taking ``points`` (n, 3) nearest to ``onto``
    (n, 3) in the least-squares sense (Kabsch): ``onto ~ points @ R.T + t``."""
    mean_p, mean_q = points.mean(axis=0), onto.mean(axis=0)
    u, _, vt = np.linalg.svd((points - mean_p).T @ (onto - mean_q))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rotation, mean_q - rotation @ mean_p


def platform_point_error(
    model: Geometry,
    truth: Geometry,
    position: np.ndarray,
    rotation: np.ndarray,
    *,
    world: World | None = None,
    stiffness: np.ndarray | None = None,
) -> float:
    """The mean distance (metres) between the platform points the ``model`` puts at the true
    poses (position (N, 3), rotation (N, 3, 3)) of ``truth`` from the encoders' readings
    (as :func:`pose_accuracy` solves them) and the true ones, with the model's frame A
    aligned to the truth's by the base points (:func:`frame_alignment`): a gauge-free
    accuracy. Poses the direct kinematics does not solve are left out (NaN if none is)."""
    dk_position, dk_rotation, ok = _solved(model, truth, position, rotation, world, stiffness)
    if not ok.any():
        return float("nan")
    turn, shift = frame_alignment(model.base, truth.base)
    mine = dk_position[ok, None, :] + np.einsum("nij,kj->nki", dk_rotation[ok], model.platform)
    mine = mine @ turn.T + shift
    true = position[ok, None, :] + np.einsum("nij,kj->nki", rotation[ok], truth.platform)
    return float(np.mean(np.linalg.norm(mine - true, axis=-1)))


def registration_error(model: Geometry, truth: Geometry, kind: str) -> float:
    """The RMS distance (metres) between where the ``model``'s registration of its sensor of
    ``kind`` (a laser tracker's or motion capture's frame A in theirs: its last 6 parameters)
    puts the model's base points and where the truth's puts the true ones: each in its own
    frame A, so the comparison is gauge-free."""
    seen = []
    for geometry in (model, truth):
        frame = geometry.sensor_and_values(kind)[1][-6:]
        seen.append(geometry.base @ rotation_of(frame[3:]).T + frame[:3])
    return float(np.sqrt(np.mean(np.sum((seen[0] - seen[1]) ** 2, axis=1))))
