"""The cables' encoders: the one sensor every robot has.

Cable i runs from base point ``a_i`` (frame A) to platform point ``b_i`` (frame B), or over a
swivelling pulley of radius ``r_i`` (:func:`~cable_calibration.model.kinematics.pulley_lengths`);
its encoder reads ``q_i = l_i / stretch_i - rho_i`` (``stretch_i = 1 + T_i / EA_i`` for
elastic cables, 1 for rigid ones). Their parameters are the robot's geometry itself, the
named fields of :class:`~cable_calibration.model.geometry.Geometry`: the base points, the
platform points, the offsets and, with pulleys, the radii (the swivel axes are held at the
nominal: not in the vector). Reading i depends on a_i, b_i, rho_i (and r_i) alone, which is
the sparsity the solver keeps. Lengths over point anchors pin no direction of the frames:
moving or turning A or B (the points with it) changes no length. Over swivelling pulleys they
pin A's tilt: the swivel axes are given in A (held at the nominal), so tilting A's points
under fixed axes changes the lengths, weakly (:meth:`Cables.fixes`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import GeometryError
from ...setting import setting
from ..kinematics import cable_jacobians, point_anchor_directions
from .contract import A_TILT, GAUGE_DIRECTIONS, ChangeGroup, NoiseGroup, ParameterBlock, PosesAt, Sensor

MIN_CABLES = 6  # six cables pin the six pose variables
AXES = ("x", "y", "z")
_E = np.eye(3)


@dataclass(frozen=True)
class Cables(Sensor):
    """The cables as configured. Structure: ``n_cables`` (m >= 6) and ``pulleys`` (whether
    the model has swivelling pulleys, radii in the vector). The rest are their settings."""

    kind = "cables"
    title = "Cables"
    reading_shown = (1e6, "um")
    rms_name = "cable"
    record_fields = ("readings", "sigma_readings", "n_lengths")

    n_cables: int = 6
    pulleys: bool = False
    noise: float = setting(
        10e-6, "m", "Standard deviation of one encoder sample.", low=0.0, low_open=True, name="noise.cable"
    )
    resolution: float = setting(
        0.0,
        "m",
        "Encoder count (quantization step) of the cable lengths; 0: none. Its rounding error at rest is a floor of a "
        "dwell mean's standard deviation.",
        low=0.0,
        name="noise.cable_resolution",
    )
    base_sigma: float = setting(
        0.05,
        "m",
        "Prior standard deviation of each base coordinate around the nominal (0 = no prior).",
        low=0.0,
        name="prior.base_sigma",
    )
    platform_sigma: float = setting(
        0.05,
        "m",
        "Prior standard deviation of each platform coordinate (0 = no prior).",
        low=0.0,
        name="prior.platform_sigma",
    )
    offset_sigma: float = setting(
        0.05, "m", "Prior standard deviation of each encoder offset (0 = no prior).", low=0.0, name="prior.offset_sigma"
    )
    radius_sigma: float = setting(
        1e-4,
        "m",
        "Prior standard deviation of each pulley radius around the nominal (robots with pulleys; 0 = no prior): how "
        "well the effective radius is known (0.1 mm: a machined pulley). It alone decides how far the data move a "
        "radius.",
        low=0.0,
        name="prior.pulley_radius_sigma",
    )

    def __post_init__(self) -> None:
        if not isinstance(self.n_cables, (int, np.integer)) or self.n_cables < MIN_CABLES:
            raise GeometryError(f"a robot needs at least {MIN_CABLES} cables, got {self.n_cables!r}")

    def structure(self) -> tuple[int, bool]:
        return (int(self.n_cables), bool(self.pulleys))

    @classmethod
    def of_structure(cls, structure) -> "Cables":
        return cls(n_cables=int(structure[0]), pulleys=bool(structure[1]))

    def row_labels(self) -> tuple[str, ...]:
        return tuple(f"cable {i + 1}" for i in range(self.n_cables))

    def noise_groups(self) -> tuple[NoiseGroup, ...]:
        return (NoiseGroup("cable", "cable", tuple(range(self.n_cables)), "m", self.noise),)

    # --- parameters ---------------------------------------------------------------------
    def blocks(self) -> tuple[ParameterBlock, ...]:
        m = range(self.n_cables)
        points = lambda letter: tuple(f"{letter}{i + 1}.{ax}" for i in m for ax in AXES)  # noqa: E731
        blocks = (
            ParameterBlock(
                "base_attachments",
                points("a"),
                ("m",) * (3 * self.n_cables),
                description="Base attachment points a_i, x1 y1 z1 ... xm ym zm, metres, base frame A (with a pulley: "
                "where the cable meets it).",
            ),
            ParameterBlock(
                "platform_attachments",
                points("b"),
                ("m",) * (3 * self.n_cables),
                description="Platform attachment points b_i, metres, platform frame B.",
            ),
            ParameterBlock(
                "cable_offsets",
                tuple(f"rho{i + 1}" for i in m),
                ("m",) * self.n_cables,
                description="Encoder offsets rho_i, metres (true length = reading + offset).",
            ),
        )
        if not self.pulleys:
            return blocks
        radii = ParameterBlock(
            "pulley_radii",
            tuple(f"r{i + 1}" for i in m),
            ("m",) * self.n_cables,
            tail=True,
            description="Swivelling-pulley radius of each cable, metres (0 = a point anchor).",
        )
        return blocks + (radii,)

    def nominal_values(self) -> np.ndarray:
        return np.zeros(0)  # its parameters are the geometry's own fields

    def prior_sigmas(self) -> np.ndarray:
        m = self.n_cables
        sigmas = [np.full(3 * m, self.base_sigma), np.full(3 * m, self.platform_sigma), np.full(m, self.offset_sigma)]
        if self.pulleys:
            sigmas.append(np.full(m, self.radius_sigma))
        return np.concatenate(sigmas)

    # --- gauge --------------------------------------------------------------------------
    def fixes(self) -> frozenset[str]:
        """Over swivelling pulleys, A's tilt: A's z is the direction the nominal's swivel axes
        are given in. Fixing A's tilt by three base points instead (as over point anchors)
        tilted A off those axes by the points' height errors (8 mrad on the simulated
        eight-cable robot; from the nominal, 80 rest poses: error / sd 6.2 RMS and 0.55 mm
        platform-point error with the radii held; with the axes fixing it 0.97 and 0.097 mm,
        ``bench/sensor_sets.py --start nominal``). The base points' heights are then
        estimated under their prior (``prior.base_sigma``), the data pinning the tilt of their
        plane weakly (a3.z, a5.z: 3-5 mm at 80 rest poses, radii held; 12-15 mm at 45, radii
        estimated)."""
        return frozenset(A_TILT) if self.pulleys else frozenset()

    def gauge_motion(self, geometry, _values: np.ndarray, direction: str) -> np.ndarray:
        """Every base point moves with A (a turn of A by w moves a_i by ``w x a_i``), every
        platform point with B; the offsets and radii stay."""
        m = self.n_cables
        base, platform = np.zeros((m, 3)), np.zeros((m, 3))
        k = GAUGE_DIRECTIONS.index(direction)
        if k < 3:
            base[:] = _E[k]
        elif k == 3:
            base[:] = np.cross(_E[2], geometry.base)
        elif k < 7:
            platform[:] = _E[k - 4]
        elif k < 9:
            base[:] = np.cross(_E[k - 7], geometry.base)
        else:
            platform[:] = np.cross(_E[k - 9], geometry.platform)
        rest = np.zeros(m * (2 if self.pulleys else 1))
        return np.concatenate([base.ravel(), platform.ravel(), rest])

    # --- the reading model --------------------------------------------------------------
    def jacobian_table(self, layout) -> np.ndarray:
        table = np.full((self.n_cables, 8 if self.pulleys else 7), -1)
        for i in range(self.n_cables):
            table[i, :3] = layout.base.start + 3 * i + np.arange(3)
            table[i, 3:6] = layout.platform.start + 3 * i + np.arange(3)
            table[i, 6] = layout.offsets.start + i
            if self.pulleys:
                table[i, 7] = layout.radii.start + i
        return table

    def evaluate(self, geometry, _values: np.ndarray, poses: PosesAt, out_values, out_pose, out_geometry) -> None:
        inv = poses.inv_stretch
        # (rigid cables: the pose Jacobian written into the model's rows, as the readings are)
        cab = cable_jacobians(
            geometry, poses.position, poses.rotation, out_geometry is not None, out_pose if inv is None else None
        )
        if inv is None:
            np.subtract(cab.lengths, geometry.offsets, out=out_values)
        else:  # q_i = l_i / stretch_i - rho_i
            out_values[:] = cab.lengths * inv - geometry.offsets
            out_pose[:] = cab.pose * inv[..., None]
        if out_geometry is not None:
            _write_geometry(cab.base, cab.platform, cab.radius, inv, out_geometry)

    def evaluate_geometry(self, geometry, values: np.ndarray, poses: PosesAt, pose_jacobian, out_geometry) -> None:
        """Over point anchors from the cables' directions alone: those of rigid cables are their
        pose Jacobian's first three columns (d l_i / d p = u_i), stretched ones' are formed again
        (:func:`point_anchor_directions`; the lengths and pose Jacobian not); over pulleys by
        :meth:`evaluate`."""
        if self.pulleys:
            super().evaluate_geometry(geometry, values, poses, pose_jacobian, out_geometry)
            return
        if poses.inv_stretch is None:
            unit = pose_jacobian[..., :3]
        else:
            unit = point_anchor_directions(geometry, poses.position, poses.rotation)
        _write_geometry(-unit, unit @ poses.rotation, None, poses.inv_stretch, out_geometry)

    def change_groups(self, _geometry, layout) -> tuple[ChangeGroup, ...]:
        """Each base anchor, each platform point, each encoder offset."""
        m, p = self.n_cables, layout.n_params

        def select(start: int, count: int) -> np.ndarray:
            basis = np.zeros((p, count))
            basis[np.arange(start, start + count), np.arange(count)] = 1.0
            return basis

        groups = [
            ChangeGroup(f"base anchor {i + 1}", "point", i, AXES, select(layout.base.start + 3 * i, 3))
            for i in range(m)
        ]
        groups += [
            ChangeGroup(f"platform point {i + 1}", "point", i, AXES, select(layout.platform.start + 3 * i, 3))
            for i in range(m)
        ]
        groups += [
            ChangeGroup(f"cable {i + 1} offset", "offset", i, ("rho",), select(layout.offsets.start + i, 1))
            for i in range(m)
        ]
        return tuple(groups)


def _write_geometry(base, platform, radius, inv, out_geometry) -> None:
    """The cables' geometry Jacobian entries (N, m, width) from the true lengths' derivatives by
    the base points ``base`` (N, m, 3), the platform points ``platform`` (N, m, 3) and the
    pulley radii ``radius`` (N, m; None: point anchors), the readings being the lengths times
    ``inv`` (N, m; one over the stretch factors, None: rigid) less the offsets."""
    if inv is not None:
        base, platform = base * inv[..., None], platform * inv[..., None]
        radius = None if radius is None else radius * inv
    out_geometry[:, :, :3] = base  # d q_i / d a_i
    out_geometry[:, :, 3:6] = platform  # d q_i / d b_i
    if radius is not None:
        out_geometry[:, :, 7] = radius  # d q_i / d r_i
    out_geometry[:, :, 6] = -1.0  # q_i = l_i - rho_i
