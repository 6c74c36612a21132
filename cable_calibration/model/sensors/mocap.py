"""Motion capture: a rigid body on the platform whose pose a motion-capture system reports in
its own world frame W (``geometry_msgs/PoseStamped``).

The body's frame is fixed in B at ``mocap_body`` (its origin ``c`` and rotation ``R_b``), and
frame A sits in W at ``mocap_frame`` (``t``, ``R_W``: the registration users want, the
robot's base frame in the mocap world); both are frames of :mod:`.registration` (6 in the
packed vector, published as 7: x y z, quaternion x y z w). At a pose (p, R) of B in A the
system reads the body's origin and the rotation vector of its axes in W:

    position = t + R_W (p + R c)            (3 rows, metres)
    rotation = log(R_W R R_b)               (3 rows, radians; |rotation| <= pi)

The rotation rows are compared as rotations, a dwell's samples averaged as turns from its
first (:mod:`.registration`): the body's orientation in W may be anywhere, a half turn too
(a mocap world whose x and y point opposite A's), where the vector jumps between +pi and -pi
times its axis. Motion capture pins no gauge direction: A and B stay the
frames the convention chooses, the registration moves with A and the body with B
(:meth:`Mocap.gauge_motion`). The body on the platform has a prior on its origin
(``prior.mocap_body_sigma``, as the platform points); the registration has none.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...setting import setting
from .contract import NoiseGroup, ParameterBlock, PosesAt, Stream
from .registration import (
    FRAME_UNITS,
    IDENTITY,
    Registered,
    around_first_rotation,
    body_motion,
    check_frame,
    frame_change_group,
    frame_from_published,
    frame_labels,
    orientation_in_world,
    point_in_world,
    reframed_body,
    reframed_registration,
    rotation_difference,
    registration_motion,
)

POSE = "geometry_msgs/msg/PoseStamped"


@dataclass(frozen=True)
class Mocap(Registered):
    """The motion-capture body as configured (no structure: one body, six rows). The fields
    are its settings."""

    kind = "mocap"
    title = "Motion capture"
    reading_shown = (1e3, "mm, mrad")
    rms_name = "mocap"
    record_fields = ("mocap", "sigma_mocap", "n_mocap")
    plain_difference = False  # the orientation's rows compared as rotations (:meth:`difference`)

    topic: str = setting(
        "",
        "",
        "geometry_msgs/PoseStamped topic of the motion-capture rigid body on the platform (its pose in the mocap "
        "world); empty: none.",
        name="topics.mocap",
    )
    noise_position: float = setting(
        0.2e-3,
        "m",
        "Standard deviation of one motion-capture position sample.",
        low=0.0,
        low_open=True,
        name="noise.mocap_position",
    )
    noise_rotation: float = setting(
        float(np.deg2rad(0.1)),
        "rad",
        "Standard deviation of one motion-capture rotation sample, about each axis (0.1 deg).",
        low=0.0,
        low_open=True,
        name="noise.mocap_rotation",
    )
    body: tuple[float, ...] = setting(
        IDENTITY,
        "",
        "Nominal frame of the motion-capture body in B: x y z (m), then the quaternion x y z w of its axes.",
        name="nominal.mocap_body",
    )
    frame: tuple[float, ...] = setting(
        IDENTITY,
        "",
        "Nominal frame A in the mocap world (the solver's start): x y z (m) of A's origin, then the quaternion x y z "
        "w of A's axes.",
        name="nominal.mocap_frame",
    )
    body_sigma: float = setting(
        0.05,
        "m",
        "Prior standard deviation of each coordinate of the motion-capture body's origin in B (0 = no prior).",
        low=0.0,
        name="prior.mocap_body_sigma",
    )
    min_samples: int = setting(
        10,
        "",
        "Fewer motion-capture samples than this in a dwell: the body was lost.",
        low=1,
        name="rest.min_mocap_samples",
    )
    max_spread: float = setting(
        1e-3,
        "m",
        "Robust spread of the motion-capture position over a dwell above which the platform is not at rest.",
        low=0.0,
        low_open=True,
        name="rest.max_mocap_spread",
    )
    max_rotation_spread: float = setting(
        float(np.deg2rad(0.5)),
        "rad",
        "Robust spread of the motion-capture rotation over a dwell above which the platform is not at rest.",
        low=0.0,
        low_open=True,
        name="rest.max_mocap_rotation_spread",
    )

    # --- configuration ----------------------------------------------------------------
    def row_labels(self) -> tuple[str, ...]:
        return ("mocap x", "mocap y", "mocap z", "mocap rx", "mocap ry", "mocap rz")

    def noise_groups(self) -> tuple[NoiseGroup, ...]:
        return (
            NoiseGroup("mocap_position", "mocap position", (0, 1, 2), "m", self.noise_position),
            NoiseGroup("mocap_rotation", "mocap rotation", (3, 4, 5), "rad", self.noise_rotation),
        )

    # --- parameters ---------------------------------------------------------------------
    def blocks(self) -> tuple[ParameterBlock, ...]:
        return (
            ParameterBlock(
                "mocap_body",
                frame_labels("mocap_body"),
                FRAME_UNITS,
                description="Frame of the motion-capture body in B: x y z (m), then the quaternion x y z w of its axes "
                "(calibration.std in the same layout, the quaternion sd to first order).",
            ),
            ParameterBlock(
                "mocap_frame",
                frame_labels("mocap_frame"),
                FRAME_UNITS,
                registration=True,
                description="Frame A in the mocap world: x y z (m) of A's origin, then the quaternion x y z w of A's "
                "axes (calibration.std in the same layout, the quaternion sd to first order).",
            ),
        )

    def nominal_values(self) -> np.ndarray:
        return np.concatenate(
            [
                frame_from_published(self.body, "nominal.mocap_body"),
                frame_from_published(self.frame, "nominal.mocap_frame"),
            ]
        )

    @classmethod
    def found_in(cls, values, prefix: str) -> "Mocap | None":
        return cls() if prefix + "mocap_frame" in values else None

    def check_values(self, values: np.ndarray) -> None:
        check_frame(values[:6], "mocap_body")
        check_frame(values[6:], "mocap_frame")

    def prior_sigmas(self) -> np.ndarray:
        return np.array([self.body_sigma] * 3 + [0.0] * 9)

    # --- gauge --------------------------------------------------------------------------
    def gauge_motion(self, _geometry, values: np.ndarray, direction: str) -> np.ndarray:
        """The body moves with B, the registration with A (:mod:`.registration`)."""
        return np.concatenate(
            [body_motion(values[:3], direction, values[3:6]), registration_motion(values[6:], direction)]
        )

    def reframed(
        self, _geometry, values: np.ndarray, base_shift, base_turn, platform_shift, platform_turn
    ) -> np.ndarray:
        return np.concatenate(
            [
                reframed_body(values[:6], platform_shift, platform_turn),
                reframed_registration(values[6:], base_shift, base_turn),
            ]
        )

    # --- the reading model --------------------------------------------------------------
    def jacobian_table(self, layout) -> np.ndarray:
        body, frame = layout.slice("mocap_body"), layout.slice("mocap_frame")
        own = np.concatenate([np.arange(body.start, body.stop), np.arange(frame.start, frame.stop)])
        return np.tile(own, (6, 1))

    def evaluate(self, _geometry, values: np.ndarray, poses: PosesAt, out_values, out_pose, out_geometry) -> None:
        body, frame = values[:6], values[6:]
        full = out_geometry is not None
        position, by_pose, by_frame, by_point = point_in_world(frame, poses.position, poses.rotation, body[:3], full)
        rotation, by_dw, by_frame_rotation, by_body_rotation = orientation_in_world(frame, poses.rotation, body, full)
        out_values[:, :3], out_values[:, 3:] = position, rotation
        out_pose[:, :3] = by_pose
        out_pose[:, 3:, :3] = 0.0
        out_pose[:, 3:, 3:] = by_dw
        if not full:  # the pose's Jacobian alone
            return
        out_geometry[:, :3, 0:3] = by_point  # the body's origin
        out_geometry[:, :3, 6:12] = by_frame
        out_geometry[:, 3:, 3:6] = by_body_rotation
        out_geometry[:, 3:, 9:12] = by_frame_rotation

    def difference(self, model: np.ndarray, measured: np.ndarray) -> np.ndarray:
        """The position's rows as ``model - measured`` (m), the orientation's as the rotation
        from the reading to the model (:func:`.registration.rotation_difference`, rad about the
        mocap world's axes: the same for either vector of a half turn)."""
        out = model - measured
        out[..., 3:] = rotation_difference(model[..., 3:], measured[..., 3:])
        return out

    def change_groups(self, _geometry, layout):
        return (
            frame_change_group("mocap body moved on the platform", layout, "mocap_body"),
            frame_change_group("mocap frame moved", layout, "mocap_frame"),
        )

    # --- messages and dwells ------------------------------------------------------------
    def streams(self) -> tuple[Stream, ...]:
        return (
            Stream(
                "mocap_position",
                (0, 1, 2),
                self.topic,
                POSE,
                "pose_position",
                (),
                self.noise_position,
                self.min_samples,
                self.max_spread,
                "mocap_unsteady",
            ),
            Stream(
                "mocap_rotation",
                (3, 4, 5),
                self.topic,
                POSE,
                "pose_rotation_vector",
                (),
                self.noise_rotation,
                self.min_samples,
                self.max_rotation_spread,
                "mocap_unsteady",
                chart=around_first_rotation,
            ),
        )
