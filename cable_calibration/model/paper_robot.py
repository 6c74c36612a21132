"""The reference robot of the seed paper (Joshi and Surianarayan), Tables 1 to 4.

Tables 1 and 3 are the nominal geometry, Tables 2 and 4 the real one (metres). The paper
gives no encoder offsets and sets gamma to 0; :func:`true_geometry` adds small offsets and a
small gamma, as a real robot would have, so that every identified quantity is exercised.
"""

from __future__ import annotations

import numpy as np

from .geometry import FrameConvention, Geometry, to_convention
from .sensors import SensorSet
from .sensors.inclinometers import with_errors

NOMINAL_BASE = np.array(  # Table 1
    [[0, 0, 0], [0, 0, 0], [0.8189, 0, 0], [0.8189, 0, 0], [0.4095, 0.7092, 0], [0.4095, 0.7092, 0]], dtype=float
)
REAL_BASE = np.array(  # Table 2
    [
        [0, 0, 0],
        [0.01, 0, -0.009],
        [0.8312, -0.01, 0.0043],
        [0.7989, 0.03, 0.0147],
        [0.4275, 0.6792, 0.004],
        [0.3858, 0.7302, -0.03],
    ]
)
NOMINAL_PLATFORM = np.array(  # Table 3
    [[0, 0, 0], [0.2572, 0, 0], [0.2572, 0, 0], [0.1286, 0.2228, 0], [0.1286, 0.2228, 0], [0, 0, 0]], dtype=float
)
REAL_PLATFORM = np.array(  # Table 4
    [
        [0, 0, 0],
        [0.2770, 0, -0.052],
        [0.2472, 0.05, 0.02],
        [0.1716, 0.2028, 0.1],
        [0.1076, 0.2398, -0.03],
        [0.04, -0.03, -0.05],
    ]
)
# Offsets and gamma of the simulated real robot (not in the paper): a few millimetres and 0.5 deg.
REAL_OFFSETS = np.array([0.012, -0.008, 0.005, -0.015, 0.009, -0.004])
REAL_GAMMA = np.deg2rad(0.5)


def nominal_geometry(sensors: SensorSet | None = None, convention: FrameConvention = FrameConvention()) -> Geometry:
    """Tables 1 and 3, zero offsets, gamma 0; already in the default frame convention.
    ``sensors``: what measures it (default: the cables and two inclinometers; other sensors
    move it into ``convention`` for them)."""
    nominal = Geometry(NOMINAL_BASE, NOMINAL_PLATFORM)
    return nominal if sensors is None else to_convention(nominal.with_sensors(sensors), convention)


def true_geometry(convention: FrameConvention = FrameConvention(), sensors: SensorSet | None = None) -> Geometry:
    """Tables 2 and 4 with :data:`REAL_OFFSETS` and :data:`REAL_GAMMA`, moved into ``convention``
    for ``sensors`` (default: the cables and two inclinometers)."""
    real = with_errors(Geometry(REAL_BASE, REAL_PLATFORM, REAL_OFFSETS), gamma=REAL_GAMMA)
    return to_convention(real if sensors is None else real.with_sensors(sensors), convention)
