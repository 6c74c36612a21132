"""The prior on the geometry as the user sets it: one standard deviation per kind of
parameter around the nominal geometry (a manufacturing tolerance, a datasheet's accuracy),
each declared by the sensor whose parameter it is (``prior.*``:
:meth:`~cable_calibration.model.sensors.Sensor.prior_sigmas`), 0 for no prior."""

from __future__ import annotations

import numpy as np

from ..model.geometry import Geometry
from .identification import Prior


def prior_sigmas(nominal: Geometry) -> np.ndarray:
    """Each parameter's prior standard deviation (0: none), in ``nominal``'s layout, from
    the settings of its sensors."""
    layout = nominal.layout
    sigma = np.zeros(layout.n_params)
    for sensor in nominal.sensors.all:
        own, at = sensor.prior_sigmas(), 0
        for block in sensor.blocks():
            sigma[layout.slice(block.name)] = own[at : at + block.size]
            at += block.size
    return sigma


def prior_of(nominal: Geometry) -> Prior | None:
    """The Gaussian prior around ``nominal`` (None when every sigma is 0), in its layout."""
    sigma = prior_sigmas(nominal)
    if not np.any(sigma > 0):
        return None
    return Prior(nominal, np.where(sigma > 0, sigma, np.inf))
