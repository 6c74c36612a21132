"""Pose accuracy a geometry gives: what the controller's direct kinematics gets wrong.

For test poses of the real robot, the encoders read the true lengths; a model geometry turns
those readings into poses through the direct kinematics. The error of those poses against
the true ones is the accuracy a user gains from calibration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.geometry import Geometry
from ..model.kinematics import direct_kinematics, encoder_readings
from ..model.rotations import log_so3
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
    if world is None:
        readings = encoder_readings(truth, position, rotation)
    else:
        readings, tension = measured if measured is not None else world.measure(position, rotation)
        if stiffness is not None:  # the stretched lengths, as readings of the model's offsets
            readings = (readings + model.offsets) * stretch_factors(tension, stiffness) - model.offsets
    dk = direct_kinematics(model, readings, position, rotation)
    ok = dk.converged
    dp = np.linalg.norm(dk.position[ok] - position[ok], axis=1)
    dr = np.linalg.norm(log_so3(np.einsum("nji,njk->nik", rotation[ok], dk.rotation[ok])), axis=1)
    if not ok.any():
        return PoseAccuracy(np.inf, np.inf, np.inf, np.inf, int(len(ok)))
    return PoseAccuracy(
        float(np.sqrt(np.mean(dp**2))),
        float(dp.max()),
        float(np.sqrt(np.mean(dr**2))),
        float(dr.max()),
        int((~ok).sum()),
    )
