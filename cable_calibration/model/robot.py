"""What a robot is beside its geometry: the physics that decides which poses it can hold,
where its workspace lies, and how noisy its sensors are. Units: kg, metres, newtons,
radians; positions in frame A (z up), the centre of mass in frame B."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..setting import setting
from .geometry import Geometry
from .kinematics import home_pose
from .rotations import from_euler_zyx
from .sensors import SensorSet
from .sensors.cables import Cables
from .sensors.inclinometers import Inclinometers
from .sensors.swivels import SwivelEncoders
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
    the vertical. The home pose is set under ``robot.*``, the extents under ``workspace.*``.
    Planned and suggested poses also keep their static tensions ``tension_margin`` standard
    deviations, and at least ``min_tension_margin`` newtons, inside the limits
    (:mod:`cable_calibration.planning.candidates`)."""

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
        name="workspace.horizontal",
    )
    vertical: float = setting(
        0.15, "m", "... and within +- this of it along z (up).", low=0.0, name="workspace.vertical"
    )
    tilt: float = setting(
        float(np.deg2rad(20.0)),
        "rad",
        "... with roll and pitch within +- this (20 deg; at least 1 deg: tilted poses are what show the "
        "inclinometers and the base points' heights).",
        low=float(np.deg2rad(1.0)),
        high=float(np.pi / 2),
        high_open=True,
        name="workspace.tilt",
    )
    yaw: float = setting(
        float(np.deg2rad(30.0)),
        "rad",
        "... and the rotation about the vertical within +- this of robot.home_yaw (30 deg).",
        low=0.0,
        high=float(np.pi),
        name="workspace.yaw",
    )
    tension_margin: float = setting(
        1.5,
        "sd",
        "Planned and suggested poses keep every static tension this many standard deviations inside "
        "robot.tension_min..tension_max, the deviations those of the tensions when the geometry is off by its "
        "uncertainty (the prior's before calibration; first order; 6 cables: more have no single tensions). 0: the "
        "limits alone.",
        low=0.0,
        name="workspace.tension_margin",
    )
    min_tension_margin: float = setting(
        1.0,
        "N",
        "... and at least this many newtons inside them (6 cables), however small those deviations: once "
        "calibrated they are millinewtons, and the real robot's tensions differ from the model's statics by more "
        "(its mass, centre of mass, the geometry's own error). 1 N: the bundled paper robot's tension_min, about "
        "5 % of its largest static tensions. 0: the deviations alone.",
        low=0.0,
        name="workspace.min_tension_margin",
    )

    def home(self, geometry: Geometry) -> tuple[np.ndarray, np.ndarray]:
        return home_pose(geometry, self.home_depth, self.home_yaw)

    def draw(self, geometry: Geometry, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """``n`` poses (positions (n, 3), rotations (n, 3, 3)) drawn uniformly within the
        workspace: the platform centroid around its home position, the rotation around the
        home yaw (feasible or not: :func:`~.workspace_poses.sample_poses`
        keeps the feasible ones)."""
        offset = rng.uniform(-1, 1, (n, 3))
        yaw = rng.uniform(-1, 1, n)
        pitch, roll = rng.uniform(-1, 1, (2, n))
        return self.at(geometry, np.column_stack([offset, yaw, pitch, roll]))

    def at(self, geometry: Geometry, unit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The poses (positions (n, 3), rotations (n, 3, 3)) at ``unit`` (n, 6): the centroid's
        x, y, z offsets, the yaw, pitch and roll, each as a share of its extent in -1..1 (the
        box's corners are the rows of +-1); one row (6,) is one pose. InputError for another shape."""
        unit = np.asarray(unit, dtype=float)
        if unit.ndim not in (1, 2) or unit.shape[-1] != 6:
            raise InputError(f"workspace coordinates must be (n, 6) or (6,), got shape {unit.shape}")
        unit = unit.reshape(-1, 6)
        home_p, home_r = self.home(geometry)
        offset = unit[:, :3] * [self.horizontal, self.horizontal, self.vertical]
        rotation = from_euler_zyx(self.home_yaw + unit[:, 3] * self.yaw, unit[:, 4] * self.tilt, unit[:, 5] * self.tilt)
        centroid = geometry.platform.mean(axis=0)  # the centroid is drawn, not the origin of B
        return home_p + home_r @ centroid + offset - rotation @ centroid, rotation


@dataclass(frozen=True)
class Noise:
    """Standard deviations of one sample of the simulated robot's sensors: encoder (metres)
    and inclinometer (radians); ``cable_resolution``: the encoder's count (metres, 0 for
    none), whose rounding a dwell's averaging does not remove at rest. The defaults are the
    sensors' settings' (``noise.cable``, ``noise.tilt``, ``noise.cable_resolution``, declared
    with them: :mod:`.sensors`); :meth:`of` reads them off a configured sensor set."""

    cable: float = Cables.noise
    tilt: float = Inclinometers.noise
    cable_resolution: float = Cables.resolution
    swivel: float = SwivelEncoders.noise  # radians, a swivel encoder's

    @classmethod
    def of(cls, sensors: SensorSet) -> "Noise":
        """The per-sample noise the configured ``sensors`` are set to (a sensor the set lacks:
        its default)."""
        inclinometers = sensors.get(Inclinometers.kind) or Inclinometers()
        swivels = sensors.get(SwivelEncoders.kind) or SwivelEncoders()
        return cls(sensors.cables.noise, inclinometers.noise, sensors.cables.resolution, swivels.noise)
