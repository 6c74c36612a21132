"""A second reference robot: an eight-cable suspended robot with swivelling pulleys and
elastic cables, of the class of the published eight-cable research robots (a frame of
4 x 3 x 3 m, two pulleys at each top corner, the cables crossing to the neighbouring
corners of a box platform for rotational stiffness). The numbers are this project's, not a published
robot's.

The geometry is given in the default frame convention
by :func:`nominal_geometry` and :func:`true_geometry` (origin at a1, x toward a3, z up).
Each cable comes up from its winch along the corner post and reaches its pulley running
upward, so every swivel axis is +z; the pulleys have radius :data:`PULLEY_RADIUS`.
Cables are polymer (EA :data:`STIFFNESS`), the platform :data:`MASS` kg.
"""

from __future__ import annotations

import numpy as np

from .geometry import FrameConvention, Geometry, to_convention
from .sensors import SensorSet
from .sensors.inclinometers import with_errors
from .robot import Physics, Workspace

WIDTH, DEPTH, HEIGHT = 4.0, 3.0, 3.0  # frame, metres
PULLEY_SPREAD = 0.12  # the two pulleys of a corner this far apart, metres
PULLEY_RADIUS = 0.04  # metres
STIFFNESS = 200e3  # EA, newtons
MASS = 20.0  # kg
PLATFORM = (0.4, 0.3, 0.25)  # box, metres

_CORNERS = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)


def _nominal_raw() -> Geometry:
    base, platform = [], []
    for sx, sy in _CORNERS:
        corner = np.array([sx * WIDTH / 2, sy * DEPTH / 2, HEIGHT])
        # Two pulleys per corner, one along each frame edge. Their cables cross to the
        # neighbouring corners of the platform on that side: the one along x to a bottom
        # corner across in y, the one along y to a top corner across in x (the crossing gives
        # the platform its stiffness in yaw and tilt; without it a few degrees of yaw slacken
        # cables).
        base.append(corner - [sx * PULLEY_SPREAD, 0.0, 0.0])
        base.append(corner - [0.0, sy * PULLEY_SPREAD, 0.0])
        px, py, pz = (v / 2 for v in PLATFORM)
        platform.append([sx * px, -sy * py, -pz])
        platform.append([-sx * px, sy * py, pz])
    m = len(base)
    return Geometry(
        np.array(base),
        np.array(platform),
        pulley_radii=np.full(m, PULLEY_RADIUS),
        pulley_axes=np.tile([0.0, 0.0, 1.0], (m, 1)),
    )


# The simulated real robot's deviations from the nominal (deterministic): millimetres on the
# points, encoder offsets of a few millimetres, pulley radii within a millimetre, 0.3 deg gamma.
_RNG = np.random.default_rng(8)
BASE_ERROR = np.round(_RNG.normal(0.0, 0.01, (8, 3)), 4)
PLATFORM_ERROR = np.round(_RNG.normal(0.0, 0.005, (8, 3)), 4)
REAL_OFFSETS = np.round(_RNG.normal(0.0, 0.008, 8), 4)
RADIUS_TOLERANCE = 0.0005  # m: the sd its pulleys' radii are drawn with (its params files' prior.pulley_radius_sigma)
RADIUS_ERROR = np.round(_RNG.normal(0.0, RADIUS_TOLERANCE, 8), 5)
REAL_GAMMA = float(np.deg2rad(0.3))
REAL_SWIVEL_OFFSETS = np.round(_RNG.normal(0.0, 0.05, 8), 4)  # rad: each swivel encoder's zero (with them)


def nominal_geometry(convention: FrameConvention = FrameConvention(), sensors: SensorSet | None = None) -> Geometry:
    """The design: zero offsets, gamma 0, radii :data:`PULLEY_RADIUS`, axes +z; in ``convention``
    for ``sensors`` (default: the cables and two inclinometers)."""
    raw = _nominal_raw()
    return to_convention(raw if sensors is None else raw.with_sensors(sensors), convention)


def true_geometry(convention: FrameConvention = FrameConvention(), sensors: SensorSet | None = None) -> Geometry:
    """The simulated real robot: the design with the deviations above, in ``convention`` for
    ``sensors`` (default: the cables and two inclinometers)."""
    raw = _nominal_raw()
    real = raw.replace(
        base=raw.base + BASE_ERROR,
        platform=raw.platform + PLATFORM_ERROR,
        offsets=REAL_OFFSETS,
        pulley_radii=raw.pulley_radii + RADIUS_ERROR,
    )
    real = with_errors(real, gamma=REAL_GAMMA)
    if sensors is not None:
        real = real.with_sensors(sensors)
        if sensors.get("swivels") is not None:
            real = real.with_sensor_values("swivels", REAL_SWIVEL_OFFSETS)
    return to_convention(real, convention)


TENSION_MIN, TENSION_MAX = 5.0, 1500.0  # newtons
HOME_DEPTH = 1.8  # metres of the platform centroid under the pulleys' centroid


CENTER_OF_MASS = tuple(
    float(x) for x in nominal_geometry().platform.mean(axis=0) + [0.0, 0.0, -0.1]
)  # frame B, metres: 0.1 m under the box centre


def physics() -> Physics:
    """The platform's weight and the cables' tension limits."""
    return Physics(mass=MASS, center_of_mass=CENTER_OF_MASS, tension_min=TENSION_MIN, tension_max=TENSION_MAX)


def workspace() -> Workspace:
    """Where rest poses are drawn: what the frame holds around home (``bench/workspace_extent.py``,
    docs/model.md), +-0.8 m across, +-0.7 m up and down, +-10 deg of tilt and of yaw. Every corner of that box
    is held with the tensions 1 N inside their limits, at the nominal and the real robot. At the nominal
    geometry only, and with no margin: the platform stays 0.49 m off the frame's walls, 0.3 m off the floor
    and 0.9 m under the pulleys, and no cable runs into the box of the platform's attachment points (at
    +-0.82 m across one does, by 0.3 mm at a corner; at +-10.5 deg by 2 mm). That box is a proxy for the
    platform, and at the real robot (its points up to 40 mm off) cables run up to 12 mm into it at 39 of
    the 64 corners (8 mm at 24 in the earlier +-0.5 m / +-0.3 m box). +-0.8 m up and down would pass every
    check (0.2 m off the floor); +-0.7 m keeps the platform 0.3 m off it."""
    return Workspace(
        home_depth=HOME_DEPTH,
        home_yaw=0.0,
        horizontal=0.8,
        vertical=0.7,
        tilt=float(np.deg2rad(10.0)),
        yaw=float(np.deg2rad(10.0)),
    )
