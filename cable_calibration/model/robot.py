"""What a robot is beside its geometry: the physics that decides which poses it can hold,
where its workspace lies, and how noisy its sensors are. Units: kg, metres, newtons,
radians; positions in frame A (z up), the centre of mass in frame B."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import Geometry
from .kinematics import cable_tensions, home_pose, tensions_feasible


@dataclass(frozen=True)
class Physics:
    """What decides whether a pose can be held: platform ``mass`` (kg), ``center_of_mass``
    (frame B, metres) and the allowed cable tensions (newtons)."""

    mass: float = 5.0
    center_of_mass: tuple[float, float, float] = (0.1286, 0.0743, -0.05)
    tension_min: float = 1.0
    tension_max: float = 500.0

    def feasible(self, geometry: Geometry, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """True where the pose is held with every tension within limits."""
        t = cable_tensions(geometry, position, rotation, mass=self.mass, center_of_mass=np.asarray(self.center_of_mass))
        return tensions_feasible(t, self.tension_min, self.tension_max)


@dataclass(frozen=True)
class Workspace:
    """Where poses are drawn: around the home pose (``home_depth`` metres of the platform
    centroid under the base centroid, ``home_yaw`` radians about the vertical), within
    ``+-horizontal`` and ``+-vertical`` metres, ``+-tilt`` radians of roll and pitch and
    ``+-yaw`` radians about the vertical."""

    home_depth: float = 0.8
    home_yaw: float = float(np.deg2rad(-60.0))
    horizontal: float = 0.15
    vertical: float = 0.15
    tilt: float = float(np.deg2rad(20.0))
    yaw: float = float(np.deg2rad(30.0))

    def home(self, geometry: Geometry) -> tuple[np.ndarray, np.ndarray]:
        return home_pose(geometry, self.home_depth, self.home_yaw)


@dataclass(frozen=True)
class Noise:
    """Standard deviations of one sensor sample: encoder (metres) and inclinometer (radians)."""

    cable: float = 10e-6
    tilt: float = float(np.deg2rad(0.001))
