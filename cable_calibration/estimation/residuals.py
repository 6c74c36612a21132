"""How well a fixed geometry explains observations: each pose fitted on its own, residuals
in the readings' units (metres for cables, radians for tilts) and chi-square per pose."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.geometry import Geometry
from ..model.measurement import Observations
from ..model.pose_refinement import refine_poses
from ..model.sparse_model import model_point


@dataclass(frozen=True)
class Explained:
    """How well a geometry explains observations, each pose fitted on its own: the RMS of
    each sensor's residuals in its readings' units (``rms``, by the sensor's ``rms_name``:
    ``cable`` metres, ``tilt`` radians), median chi-square per pose, the per-pose chi-square
    (N,), the residuals (N, R: model minus measurement, the m cables in metres, then each
    other sensor's rows) and the fitted poses (positions (N, 3), metres in A; rotations
    (N, 3, 3), B to A)."""

    rms: dict[str, float]
    median_chi2: float
    chi2: np.ndarray
    residuals: np.ndarray
    position: np.ndarray
    rotation: np.ndarray

    @property
    def rms_cable(self) -> float:
        return self.rms["cable"]

    @property
    def rms_tilt(self) -> float:
        """The inclinometers' RMS residual (rad; NaN without inclinometers)."""
        return self.rms.get("tilt", float("nan"))


def explain(geometry: Geometry, obs: Observations, position0, rotation0) -> Explained:
    """Fit each pose to its observation with ``geometry`` fixed, and report the residuals
    (the model's values at the poses found: its pose-only evaluation, no geometry Jacobian)."""
    position, rotation, chi2 = refine_poses(geometry, obs, position0, rotation0)
    inv_stretch = obs.inv_stretch
    values = model_point(geometry, position, rotation, inv_stretch, geometry_jacobian=False).values
    resid = obs.sensors.difference(values, obs.values)
    sensors = obs.sensors
    rms = {s.rms_name: float(np.sqrt(np.mean(resid[:, rows] ** 2))) for s, rows in zip(sensors.all, sensors.row_slices)}
    return Explained(rms, float(np.median(chi2)), chi2, resid, position, rotation)
