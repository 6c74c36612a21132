"""How well a fixed geometry explains observations: each pose fitted on its own, residuals
in physical units (metres for cables, radians for tilts) and chi-square per pose."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.geometry import Geometry
from ..model.measurement import predict
from ..model.pose_refinement import refine_poses


@dataclass(frozen=True)
class Explained:
    """How well a geometry explains observations, each pose fitted on its own: RMS of the
    cable residuals (metres) and tilt residuals (radians), median chi-square per pose, the
    per-pose chi-square (N,), the residuals (N, m + 2: model minus measurement, the m cables
    in metres, then the two inclinometers in radians) and the fitted poses (positions (N, 3),
    metres in A; rotations (N, 3, 3), B to A)."""

    rms_cable: float
    rms_tilt: float
    median_chi2: float
    chi2: np.ndarray
    residuals: np.ndarray
    position: np.ndarray
    rotation: np.ndarray


def explain(geometry: Geometry, obs, position0, rotation0) -> Explained:
    """Fit each pose to its observation with ``geometry`` fixed, and report the residuals."""
    position, rotation, chi2 = refine_poses(geometry, obs, position0, rotation0)
    resid = predict(geometry, position, rotation, obs.stretch).values - obs.values
    m = obs.n_cables
    return Explained(
        float(np.sqrt(np.mean(resid[:, :m] ** 2))),
        float(np.sqrt(np.mean(resid[:, m:] ** 2))),
        float(np.median(chi2)),
        chi2,
        resid,
        position,
        rotation,
    )
