"""The encoder readings a controller commands for a pose: the model's predicted readings
there, on a geometry (the one the calibration publishes).

For a pose (position p of B's origin in A, rotation R from B to A) cable i is ``l_i`` long
(:func:`~.kinematics.cable_lengths`: point anchor or over its pulley). A rigid cable's
encoder then reads ``l_i - rho_i``. An elastic one (EA_i > 0, newtons) pulling T_i is
stretched, and the encoder counts the unstretched cable: ``l_i / (1 + T_i / EA_i) - rho_i``
(:mod:`.stretch`), with the tensions the model's statics give the platform's weight there
(:meth:`.robot.Physics.tensions`: determined for six cables, the most central within the
limits for more: the tension distribution the controller chooses).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import Geometry
from .kinematics import cable_lengths
from .robot import Physics
from .stretch import is_elastic, stretch_factors


@dataclass(frozen=True)
class Commands:
    """Encoder readings to command (N, m), m; the ``tensions`` (N, m), N, the statics give
    at the poses (NaN where none hold the pose), and ``feasible`` (N,): poses held with every
    tension within the physics' limits."""

    readings: np.ndarray
    tensions: np.ndarray
    feasible: np.ndarray


def encoder_commands(
    geometry: Geometry,
    position: np.ndarray,
    rotation: np.ndarray,
    physics: Physics,
    stiffness: np.ndarray | None = None,
) -> Commands:
    """The readings that put the platform at the poses (``position`` (N, 3), ``rotation``
    (N, 3, 3)) on ``geometry``, for cables of ``stiffness`` (m,, N; None: rigid) under the
    platform of ``physics``. An elastic robot's readings are NaN where no tension holds the
    pose."""
    lengths = cable_lengths(geometry, position, rotation)
    feasible, tensions = physics.tensions(geometry, position, rotation)
    if is_elastic(stiffness):
        held = np.all(np.isfinite(tensions), axis=1)
        factors = np.ones_like(lengths)
        factors[held] = stretch_factors(tensions[held], stiffness)
        lengths = np.where(held[:, None], lengths / factors, np.nan)
    return Commands(lengths - geometry.offsets, tensions, feasible)


def held_command(
    geometry: Geometry,
    position: np.ndarray,
    rotation: np.ndarray,
    physics: Physics,
    stiffness: np.ndarray | None = None,
) -> np.ndarray | None:
    """The readings (m,) to command for one pose (``position`` (3,), ``rotation`` (3, 3)), or
    None where the model cannot hold it: no tensions, or a tension outside the physics' limits
    (six rigid cables always have tensions; the limits are what tells a slack cable)."""
    command = encoder_commands(geometry, position[None], rotation[None], physics, stiffness)
    if not (command.feasible[0] and np.all(np.isfinite(command.readings[0]))):
        return None
    return command.readings[0]
