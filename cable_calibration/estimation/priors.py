"""The prior on the geometry as the user sets it: one standard deviation per kind of
parameter around the nominal geometry (manufacturing tolerance), 0 for no prior."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.geometry import Geometry
from ..setting import setting
from .identification import Prior


@dataclass(frozen=True)
class PriorSettings:
    """Prior standard deviations around the nominal: base and platform coordinates and
    encoder offsets (metres), gamma (radians), the inclinometers' zero bias (radians) and
    scale factor (dimensionless); 0 = no prior on that kind.

    The inclinometer defaults are what a datasheet of a precision inclinometer gives: a zero
    offset within about 0.05 deg and a sensitivity error within about 0.1 %. Either is far
    wider than what 100 rest poses determine (about 0.003 deg and 6e-5 at dwell-level noise,
    :mod:`cable_calibration.estimation.identifiability`), so the prior matters only for small
    windows.
    """

    base_sigma: float = setting(
        0.05, "m", "Prior standard deviation of each base coordinate around the nominal (0 = no prior).", low=0.0
    )
    platform_sigma: float = setting(
        0.05, "m", "Prior standard deviation of each platform coordinate (0 = no prior).", low=0.0
    )
    offset_sigma: float = setting(0.05, "m", "Prior standard deviation of each encoder offset (0 = no prior).", low=0.0)
    gamma_sigma: float = setting(0.05, "rad", "Prior standard deviation of gamma (0 = no prior).", low=0.0)
    inclinometer_bias_sigma: float = setting(
        float(np.deg2rad(0.05)),
        "rad",
        "Prior standard deviation of each inclinometer's zero bias (0.05 deg, a datasheet's zero offset; 0 = no "
        "prior).",
        low=0.0,
    )
    inclinometer_scale_sigma: float = setting(
        1e-3,
        "",
        "Prior standard deviation of each inclinometer's scale factor (0.1 %, a datasheet's sensitivity error; 0 = no "
        "prior).",
        low=0.0,
    )
    pulley_radius_sigma: float = setting(
        0.005,
        "m",
        "Prior standard deviation of each pulley radius around the nominal (robots with pulleys; 0 = no prior).",
        low=0.0,
    )

    def prior(self, nominal: Geometry) -> Prior | None:
        """The Gaussian prior around ``nominal`` (None when every sigma is 0), in its layout."""
        lay = nominal.layout
        sigma = np.empty(lay.n_params)
        sigma[lay.base], sigma[lay.platform] = self.base_sigma, self.platform_sigma
        sigma[lay.offsets], sigma[lay.gamma] = self.offset_sigma, self.gamma_sigma
        sigma[lay.bias], sigma[lay.scale] = self.inclinometer_bias_sigma, self.inclinometer_scale_sigma
        if lay.radii is not None:
            sigma[lay.radii] = self.pulley_radius_sigma
        if not np.any(sigma > 0):
            return None
        return Prior(nominal, np.where(sigma > 0, sigma, np.inf))
