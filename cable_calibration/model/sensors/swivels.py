"""Swivel encoders: the angle each swivelling pulley has turned about its axis (an IRMA8-class
robot's), read from the same ``JointState`` as the cable lengths.

Pulley i swivels about its unit axis ``e_i`` (frame A, held at the nominal like the cables'
model does) so that its plane holds the platform point: with ``v = p + R b_i - a_i`` and its
part normal to the axis ``w = v - (v . e) e`` (length h), the plane's in-plane direction is
``u = w / h`` (:func:`~cable_calibration.model.kinematics.pulley_lengths`). The swivel angle is
the right-handed angle about ``e_i`` from a reference direction ``r_i`` to ``u_i``,

    theta_i = atan2((e_i x r_i) . v, r_i . v)

``r_i`` being frame A's x axis projected on the plane normal to ``e_i`` and normalized (A's y
axis where ``|e_i . x| >= 0.9``), and encoder i reads ``theta_i + o_i``: one offset o_i
(radians) per pulley, the only parameters the kind adds. Its derivatives: with the in-plane
tangent ``t_i = e_i x u_i``, ``d theta / d v = t / h``, so by the pose increment ``(t / h,
R b x t / h)``, by a_i ``-t / h``, by b_i ``R^T t / h`` and by o_i 1. Angles are periodic: a
reading and a prediction are compared modulo 2 pi (:meth:`SwivelEncoders.difference`,
residuals in (-pi, pi]).

Gauge: the readings are unchanged by moving A or B (the points and poses moved with them),
but a turn of A about the vertical by w turns every u_i by w about a vertical axis while the
r_i (made from the axes' coordinates) stay: theta_i grows by ``w (e_i . z)`` and the offsets
absorb it (``o_i -> o_i - w (e_i . z)``, exact for vertical axes). So the rotation of A about
the vertical stays free (a turn about the axes' common direction, when they are not
vertical in A: of the vertical and of A's tilt), and the swivels pin no gauge direction; A's
tilt they see only through the axes held at the nominal, as the cables over pulleys do (the
convention fixes it).
Only meaningful with swivelling pulleys: on point anchors there is no pulley to turn.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ...errors import ConfigError, GeometryError
from ...setting import setting
from .contract import GAUGE_DIRECTIONS, ChangeGroup, NoiseGroup, ParameterBlock, PosesAt, Sensor, Stream

JOINT_STATE = "sensor_msgs/msg/JointState"
MAX_OFFSET = 4.0 * np.pi  # rad: the model's domain (an offset is an angle, any turn of it the same)
MIN_SAMPLES = 10  # fewer swivel samples in a dwell: the encoders were silent
SPREAD_FACTOR = 10.0  # a robust spread of the swivel angles above this many samples' noise: not at rest
NEAR_X = 0.9  # |e . x| at or above this: the reference is A's y axis projected
_DEG = float(np.rad2deg(1.0))


def references(axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The reference directions r_i (m, 3) of unit swivel axes ``axes`` (m, 3, frame A) and
    ``e_i x r_i`` (m, 3): A's x axis (its y axis where ``|e . x| >= 0.9``) projected on the
    plane normal to e_i, normalized."""
    axes = np.asarray(axes, dtype=float)
    ref = np.where(np.abs(axes[:, :1]) < NEAR_X, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    r = ref - np.sum(ref * axes, axis=1, keepdims=True) * axes
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    return r, np.cross(axes, r)


def wrap(angles: np.ndarray) -> np.ndarray:
    """Angles (radians) wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(angles, dtype=float), 2.0 * np.pi)


def around_first_angle(values: np.ndarray):
    """A dwell's angle samples (N, channels; rad) each taken within half a turn of the first,
    whichever turn it was read in (a pulley resting at +-pi keeps its dwell), and the map of
    their mean back to a reading (the identity: the mean is an angle as read)."""
    return values[0] + np.mod(values - values[0] + np.pi, 2.0 * np.pi) - np.pi, _same


def swivel_jacobians(geometry, position: np.ndarray, rotation: np.ndarray, by_geometry: bool = True):
    """The swivel angles theta_i (N, m; radians, no offsets) of ``geometry``'s pulleys at N
    poses and their derivatives: by the pose increment (N, m, 6), by a_i (N, m, 3) and by b_i
    (N, m, 3) (see the module docstring; the last two None without ``by_geometry``)."""
    axes = geometry.pulley_axes
    r, s = references(axes)
    rb = np.einsum("njk,ik->nij", rotation, geometry.platform)  # R b_i, (N, m, 3)
    vec = position[:, None, :] + rb - geometry.base[None]
    x, y = np.einsum("nij,ij->ni", vec, r), np.einsum("nij,ij->ni", vec, s)  # h cos theta, h sin theta
    h2 = np.maximum(x * x + y * y, 1e-300)
    # d theta = (x dy - y dx) / h^2 = ((x s - y r) / h^2) . dv: the tangent over h.
    grad = (x[..., None] * s[None] - y[..., None] * r[None]) / h2[..., None]
    pose = np.empty(grad.shape[:-1] + (6,))
    pose[..., :3] = grad
    pose[..., 3:] = np.cross(rb, grad)  # d v = dp + dw x R b: (R b x grad) . dw
    if not by_geometry:
        return np.arctan2(y, x), pose, None, None
    return np.arctan2(y, x), pose, -grad, grad @ rotation


@dataclass(frozen=True)
class SwivelEncoders(Sensor):
    """The swivel encoders as configured. Structure: ``n_pulleys`` (one encoder per cable,
    on a robot with swivelling pulleys). The rest are their settings."""

    kind = "swivels"
    title = "Swivel encoders"
    reading_shown = (1e3, "mrad")
    rms_name = "swivel"
    record_fields = ("swivels", "sigma_swivels", "n_swivels")

    n_pulleys: int = 6
    joints: tuple[str, ...] = setting(
        ("",),
        "",
        "JointState names of the swivel encoders of pulleys 1..m, in cable order, in the cables' JointState "
        '(topics.joint_states); [""] (ROS parameters cannot be empty lists): none. Needs swivelling pulleys.',
        name="robot.swivel_joints",
    )
    noise: float = setting(
        1e-3, "rad", "Standard deviation of one swivel encoder sample.", low=0.0, low_open=True, name="noise.swivel"
    )
    offset_sigma: float = setting(
        0.1,
        "rad",
        "Prior standard deviation of each swivel encoder's offset around 0 (its zero mounted within about 6 deg of "
        "the reference direction; 0 = no prior).",
        low=0.0,
        name="prior.swivel_offset_sigma",
    )
    max_offset_deviation: float = setting(
        0.5,
        "rad",
        "Largest change of a swivel encoder's offset from the nominal accepted.",
        low=0.0,
        low_open=True,
        name="acceptance.max_swivel_offset_deviation",
    )

    def __post_init__(self) -> None:
        if not isinstance(self.n_pulleys, (int, np.integer)) or self.n_pulleys < 1:
            raise GeometryError(f"swivel encoders need at least one pulley, got {self.n_pulleys!r}")

    # --- configuration ----------------------------------------------------------------
    def configured(self) -> "SwivelEncoders | None":
        """One encoder per joint name given; None for none (no names, or the one empty name).
        Raises :class:`ConfigError` for an empty or repeated name among several."""
        names = tuple(self.joints)
        if not names or names == ("",):
            return None
        if any(not n for n in names) or len(set(names)) != len(names):
            raise ConfigError(f"robot.swivel_joints must be distinct non-empty names, got {list(names)}")
        return replace(self, n_pulleys=len(names), joints=names)

    def mismatch(self, cables) -> str | None:
        if not cables.pulleys:
            return (
                "swivel encoders (robot.swivel_joints) measure swivelling pulleys, and this robot has none "
                '(nominal.pulley_radii all 0): set the pulleys\' radii or robot.swivel_joints to [""]'
            )
        if self.n_pulleys != cables.n_cables:
            return f"robot.swivel_joints names {self.n_pulleys} swivel encoders for {cables.n_cables} cables"
        return None

    def structure(self) -> int:
        return int(self.n_pulleys)

    @classmethod
    def of_structure(cls, structure) -> "SwivelEncoders":
        return cls(n_pulleys=int(structure))

    def row_labels(self) -> tuple[str, ...]:
        return tuple(f"swivel {i + 1}" for i in range(self.n_pulleys))

    def noise_groups(self) -> tuple[NoiseGroup, ...]:
        return (NoiseGroup("swivel", "swivel encoder", tuple(range(self.n_pulleys)), "rad", self.noise),)

    # --- parameters ---------------------------------------------------------------------
    def blocks(self) -> tuple[ParameterBlock, ...]:
        return (
            ParameterBlock(
                "swivel_offsets",
                tuple(f"swivel{i + 1}" for i in range(self.n_pulleys)),
                ("rad",) * self.n_pulleys,
                shown=(_DEG, "deg"),
                description="Swivel encoder offsets o_i, radians (reading = swivel angle from the reference "
                "direction + o_i).",
            ),
        )

    def nominal_values(self) -> np.ndarray:
        return np.zeros(self.n_pulleys)

    def check_values(self, values: np.ndarray) -> None:
        if not all(abs(v) < MAX_OFFSET for v in values.tolist()):
            raise GeometryError(f"swivel_offsets must be angles under 4 pi rad, got {values.tolist()}")

    def prior_sigmas(self) -> np.ndarray:
        return np.full(self.n_pulleys, self.offset_sigma)

    def deviation_bounds(self) -> tuple[tuple[str, float, str], ...]:
        return (("swivel_offsets", self.max_offset_deviation, "swivel encoder offset"),)

    @classmethod
    def found_in(cls, values, prefix: str) -> "SwivelEncoders | None":
        offsets = values.get(prefix + "swivel_offsets")
        return None if offsets is None else cls(n_pulleys=len(offsets))

    # --- periodic readings --------------------------------------------------------------
    plain_difference = False

    def difference(self, model: np.ndarray, measured: np.ndarray) -> np.ndarray:
        """Differences of the angles (radians) wrapped to (-pi, pi]."""
        return wrap(model - measured)

    # --- gauge --------------------------------------------------------------------------
    def gauge_motion(self, geometry, values: np.ndarray, direction: str) -> np.ndarray:
        """A turn of A about its axis n (the vertical, or x or y for its tilt) moves each offset
        by ``-(e_i . n)`` (see the module docstring): exact for a turn about the axes' common
        direction, which the turns' columns combine to; no other frame change moves them."""
        turns = {GAUGE_DIRECTIONS[3]: 2, GAUGE_DIRECTIONS[7]: 0, GAUGE_DIRECTIONS[8]: 1}
        if direction not in turns:
            return np.zeros(len(values))
        return -np.asarray(geometry.pulley_axes, dtype=float)[:, turns[direction]]

    def reframed(
        self, geometry, values: np.ndarray, _base_shift, rotation, _platform_shift, _platform_turn
    ) -> np.ndarray:
        """A turned frame A turns the references: each offset grows by the angle about e_i
        from the old reference to the new one (both in the old frame)."""
        old, normal = references(geometry.pulley_axes)
        new = references(geometry.pulley_axes @ rotation)[0] @ rotation.T  # new references, old frame
        return values + np.arctan2(np.sum(normal * new, axis=1), np.sum(old * new, axis=1))

    # --- the reading model --------------------------------------------------------------
    def jacobian_table(self, layout) -> np.ndarray:
        table = np.full((self.n_pulleys, 7), -1)
        offsets = layout.slice("swivel_offsets")
        for i in range(self.n_pulleys):
            table[i, :3] = layout.base.start + 3 * i + np.arange(3)
            table[i, 3:6] = layout.platform.start + 3 * i + np.arange(3)
            table[i, 6] = offsets.start + i
        return table

    def evaluate(self, geometry, values: np.ndarray, poses: PosesAt, out_values, out_pose, out_geometry) -> None:
        theta, pose, d_base, d_platform = swivel_jacobians(
            geometry, poses.position, poses.rotation, out_geometry is not None
        )
        out_values[:] = theta + values
        out_pose[:] = pose
        if out_geometry is None:  # the pose's Jacobian alone
            return
        out_geometry[:, :, :3] = d_base
        out_geometry[:, :, 3:6] = d_platform
        out_geometry[:, :, 6] = 1.0

    def change_groups(self, _geometry, layout) -> tuple[ChangeGroup, ...]:
        """Each encoder's zero: "swivel encoder i slipped"."""
        offsets = layout.slice("swivel_offsets")
        groups = []
        for i in range(self.n_pulleys):
            basis = np.zeros((layout.n_params, 1))
            basis[offsets.start + i, 0] = 1.0
            groups.append(ChangeGroup(f"swivel encoder {i + 1} slipped", "slip", i, (f"swivel{i + 1}",), basis))
        return tuple(groups)

    # --- messages and dwells ------------------------------------------------------------
    def streams(self) -> tuple[Stream, ...]:
        """One stream of m channels from the cables' JointState (topic "": that of the
        lengths), the positions of the swivel joints by name."""
        return (
            Stream(
                "swivel",
                tuple(range(self.n_pulleys)),
                "",
                JOINT_STATE,
                "joint_state_angles",
                (("joint_names", tuple(self.joints)),),
                self.noise,
                MIN_SAMPLES,
                SPREAD_FACTOR * self.noise,
                "swivel_unsteady",
                chart=around_first_angle,
            ),
        )


def _same(mean: np.ndarray) -> np.ndarray:
    return mean


def offsets_of(geometry) -> np.ndarray:
    """The swivel encoders' offsets (m,) of ``geometry``; :class:`GeometryError` without them."""
    return geometry.sensor_and_values(SwivelEncoders.kind)[1]
