"""What a robot is beside its geometry: the physics that decides which poses it can hold,
where its workspace lies, and how noisy its sensors are. Units: kg, metres, newtons,
radians; positions in frame A (z up), the centre of mass in frame B."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..setting import setting
from .geometry import Geometry
from .kinematics import home_pose
from .statics import feasible_poses, tensions_within_limits


@dataclass(frozen=True)
class Physics:
    """What decides whether a pose can be held: platform ``mass`` (kg), ``center_of_mass``
    (frame B, metres) and the allowed cable tensions (newtons)."""

    mass: float = setting(5.0, "kg", "Platform mass, for the static cable tensions.", low=0.0, low_open=True)
    center_of_mass: tuple[float, float, float] = setting(
        (0.1286, 0.0743, -0.05), "m", "Platform centre of mass in frame B."
    )
    tension_min: float = setting(
        1.0, "N", "A pose is feasible only if every cable pulls with at least this (below robot.tension_max).", low=0.0
    )
    tension_max: float = setting(500.0, "N", "... and at most this.", low=0.0, low_open=True)

    def feasible(self, geometry: Geometry, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """True where the pose is held with every tension within limits (for m > 6 cables: some
        distribution of tensions, :mod:`.statics`)."""
        return feasible_poses(
            geometry,
            position,
            rotation,
            mass=self.mass,
            center_of_mass=np.asarray(self.center_of_mass),
            minimum=self.tension_min,
            maximum=self.tension_max,
        )

    def tensions(self, geometry: Geometry, position: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Whether each pose can be held (N,) and tensions holding it (N, m, newtons; NaN where
        none): static for 6 cables, the most central within limits for more."""
        return tensions_within_limits(
            geometry,
            position,
            rotation,
            mass=self.mass,
            center_of_mass=np.asarray(self.center_of_mass),
            minimum=self.tension_min,
            maximum=self.tension_max,
        )


@dataclass(frozen=True)
class Workspace:
    """Where poses are drawn, planned and suggested: around the home pose (``home_depth``
    metres of the platform centroid under the base centroid, ``home_yaw`` radians about the
    vertical), the platform centroid within ``+-horizontal`` metres along x and y of A and
    ``+-vertical`` along z, ``+-tilt`` radians of roll and pitch and ``+-yaw`` radians about
    the vertical. The home pose is set under ``robot.*``, the extents under ``workspace.*``."""

    home_depth: float = setting(
        0.8,
        "m",
        "Home pose: platform centroid this far under the base centroid (seeds the first pose solve).",
        low=0.0,
        low_open=True,
    )
    home_yaw: float = setting(
        float(np.deg2rad(-60.0)), "rad", "Home pose: rotation of the platform about the vertical."
    )
    horizontal: float = setting(
        0.15,
        "m",
        "Poses are drawn, planned and suggested with the platform centroid within +- this of its home position "
        "along x and y of A.",
        low=0.0,
        section="workspace",
    )
    vertical: float = setting(0.15, "m", "... and within +- this of it along z (up).", low=0.0, section="workspace")
    tilt: float = setting(
        float(np.deg2rad(20.0)),
        "rad",
        "... with roll and pitch within +- this (20 deg).",
        low=0.0,
        high=float(np.pi / 2),
        high_open=True,
        section="workspace",
    )
    yaw: float = setting(
        float(np.deg2rad(30.0)),
        "rad",
        "... and the rotation about the vertical within +- this of robot.home_yaw (30 deg).",
        low=0.0,
        high=float(np.pi),
        section="workspace",
    )

    def home(self, geometry: Geometry) -> tuple[np.ndarray, np.ndarray]:
        return home_pose(geometry, self.home_depth, self.home_yaw)


@dataclass(frozen=True)
class Noise:
    """Standard deviations of one sensor sample: encoder (metres) and inclinometer (radians);
    ``cable_resolution``: the encoder's count (metres, 0 for none), whose rounding a dwell's
    averaging does not remove at rest."""

    cable: float = setting(10e-6, "m", "Standard deviation of one encoder sample.", low=0.0, low_open=True)
    tilt: float = setting(
        float(np.deg2rad(0.001)),
        "rad",
        "Standard deviation of one inclinometer sample (0.001 deg).",
        low=0.0,
        low_open=True,
    )
    cable_resolution: float = setting(
        0.0,
        "m",
        "Encoder count (quantization step) of the cable lengths; 0: none. Its rounding error at rest is a floor of a "
        "dwell mean's standard deviation.",
        low=0.0,
    )

    def pose_sigmas(self, n_cables: int, samples: float = 1.0) -> np.ndarray:
        """Standard deviations (m + 2,) of one rest pose's measurements, in the order of
        :attr:`~.measurement.Observations.values` (the m encoder readings, metres; the two
        tilts, radians), each the mean of ``samples`` white samples."""
        per_sample = np.concatenate([np.full(n_cables, self.cable), np.full(2, self.tilt)])
        return per_sample / np.sqrt(samples)
