"""How a geometry parameter is shown to a person: lengths in millimetres, gamma and the
inclinometer biases in degrees, the inclinometer scale factors in thousandths (1000 = no
scale error). The engine's values are metres, radians and plain factors."""

from __future__ import annotations

import numpy as np

UNITS_NOTE = "mm; gamma, bias in deg; scale x 1000"


def display_unit(name: str) -> tuple[float, str]:
    """(factor, unit) that turns the engine's value of parameter ``name`` (``a1.x``,
    ``rho3``, ``gamma``, ``bias1``, ``scale2`` ...) into the unit it is shown in."""
    if name == "gamma" or name.startswith("bias"):
        return float(np.rad2deg(1.0)), "deg"
    if name.startswith("scale"):
        return 1e3, "x 1000"
    return 1e3, "mm"
