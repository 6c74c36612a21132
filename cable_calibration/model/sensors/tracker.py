"""A laser tracker: one reflector on the platform whose position the tracker reports in its own
frame W (``geometry_msgs/PointStamped``).

The reflector is fixed in B at ``tracker_reflector`` (``c``, metres) and frame A sits in W at
``tracker_frame`` (``t``, ``R_W``; a frame of :mod:`.registration`: 6 in the packed vector,
published as 7, x y z then the quaternion x y z w). At a pose (p, R) of B in A the tracker
reads

    position = t + R_W (p + R c)            (3 rows, metres)

It pins no gauge direction: A and B stay the frames the convention chooses, the registration
moves with A and the reflector with B. The reflector has a prior (``prior.tracker_reflector_sigma``,
as the platform points); the registration has none. A beam break loses samples (a dwell
with too few is flagged silent) or, when the tracker re-locks on another spot, jumps: the
dwell's robust spread rejects it (``rest.max_tracker_spread``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import GeometryError
from ...setting import setting
from .contract import ChangeGroup, NoiseGroup, ParameterBlock, PosesAt, Stream
from .registration import (
    FRAME_UNITS,
    IDENTITY,
    Registered,
    body_motion,
    check_frame,
    frame_change_group,
    frame_from_published,
    frame_labels,
    point_in_world,
    reframed_body,
    reframed_registration,
    registration_motion,
)

POINT = "geometry_msgs/msg/PointStamped"


@dataclass(frozen=True)
class Tracker(Registered):
    """The laser tracker as configured (no structure: one reflector, three rows). The fields
    are its settings."""

    kind = "tracker"
    title = "Laser tracker"
    reading_shown = (1e6, "um")
    rms_name = "tracker"
    record_fields = ("tracker", "sigma_tracker", "n_tracker")

    topic: str = setting(
        "",
        "",
        "geometry_msgs/PointStamped topic of the laser tracker (the reflector's position in its frame); empty: none.",
        name="topics.tracker",
    )
    noise: float = setting(
        15e-6, "m", "Standard deviation of one laser-tracker sample.", low=0.0, low_open=True, name="noise.tracker"
    )
    reflector: tuple[float, float, float] = setting(
        (0.0, 0.0, 0.0), "m", "Nominal position of the tracker's reflector in B.", name="nominal.tracker_reflector"
    )
    frame: tuple[float, ...] = setting(
        IDENTITY,
        "",
        "Nominal frame A in the tracker's frame (the solver's start): x y z (m) of A's origin, then the quaternion x "
        "y z w of A's axes.",
        name="nominal.tracker_frame",
    )
    reflector_sigma: float = setting(
        0.05,
        "m",
        "Prior standard deviation of each coordinate of the reflector in B (0 = no prior).",
        low=0.0,
        name="prior.tracker_reflector_sigma",
    )
    min_samples: int = setting(
        10,
        "",
        "Fewer tracker samples than this in a dwell: the beam was broken.",
        low=1,
        name="rest.min_tracker_samples",
    )
    max_spread: float = setting(
        2e-4,
        "m",
        "Robust spread of the tracker's position over a dwell above which the platform is not at rest (or the "
        "tracker jumped).",
        low=0.0,
        low_open=True,
        name="rest.max_tracker_spread",
    )

    # --- configuration ----------------------------------------------------------------
    def row_labels(self) -> tuple[str, ...]:
        return ("tracker x", "tracker y", "tracker z")

    def noise_groups(self) -> tuple[NoiseGroup, ...]:
        return (NoiseGroup("tracker", "tracker", (0, 1, 2), "m", self.noise),)

    # --- parameters ---------------------------------------------------------------------
    def blocks(self) -> tuple[ParameterBlock, ...]:
        return (
            ParameterBlock(
                "tracker_reflector",
                ("reflector.x", "reflector.y", "reflector.z"),
                ("m",) * 3,
                description="The laser tracker's reflector in B, metres.",
            ),
            ParameterBlock(
                "tracker_frame",
                frame_labels("tracker_frame"),
                FRAME_UNITS,
                registration=True,
                description="Frame A in the tracker's frame: x y z (m) of A's origin, then the quaternion x y z w of "
                "A's axes (calibration.std in the same layout, the quaternion sd to first order).",
            ),
        )

    def nominal_values(self) -> np.ndarray:
        reflector = np.asarray(self.reflector, dtype=float)
        if reflector.shape != (3,) or not np.all(np.isfinite(reflector)):
            raise GeometryError(f"nominal.tracker_reflector must be 3 finite numbers, got {list(self.reflector)}")
        return np.concatenate([reflector, frame_from_published(self.frame, "nominal.tracker_frame")])

    @classmethod
    def found_in(cls, values, prefix: str) -> "Tracker | None":
        return cls() if prefix + "tracker_frame" in values else None

    def check_values(self, values: np.ndarray) -> None:
        check_frame(values[3:], "tracker_frame")

    def prior_sigmas(self) -> np.ndarray:
        return np.array([self.reflector_sigma] * 3 + [0.0] * 6)

    # --- gauge --------------------------------------------------------------------------
    def gauge_motion(self, _geometry, values: np.ndarray, direction: str) -> np.ndarray:
        """The reflector moves with B, the registration with A (:mod:`.registration`)."""
        return np.concatenate([body_motion(values[:3], direction), registration_motion(values[3:], direction)])

    def reframed(
        self, _geometry, values: np.ndarray, base_shift, base_turn, platform_shift, platform_turn
    ) -> np.ndarray:
        return np.concatenate(
            [
                reframed_body(values[:3], platform_shift, platform_turn),
                reframed_registration(values[3:], base_shift, base_turn),
            ]
        )

    # --- the reading model --------------------------------------------------------------
    def jacobian_table(self, layout) -> np.ndarray:
        reflector, frame = layout.slice("tracker_reflector"), layout.slice("tracker_frame")
        return np.tile(np.arange(reflector.start, frame.stop), (3, 1))  # (the two blocks are adjacent)

    def evaluate(self, _geometry, values: np.ndarray, poses: PosesAt, out_values, out_pose, out_geometry) -> None:
        position, by_pose, by_frame, by_point = point_in_world(
            values[3:], poses.position, poses.rotation, values[:3], out_geometry is not None
        )
        out_values[:] = position
        out_pose[:] = by_pose
        if out_geometry is None:  # the pose's Jacobian alone
            return
        out_geometry[:, :, :3] = by_point
        out_geometry[:, :, 3:9] = by_frame

    def change_groups(self, _geometry, layout) -> tuple[ChangeGroup, ...]:
        where = layout.slice("tracker_reflector")
        basis = np.zeros((layout.n_params, 3))
        basis[np.arange(where.start, where.stop), np.arange(3)] = 1.0
        return (
            ChangeGroup("tracker reflector moved on the platform", "point", -1, ("x", "y", "z"), basis),
            frame_change_group("tracker moved", layout, "tracker_frame"),
        )

    # --- messages and dwells ------------------------------------------------------------
    def streams(self) -> tuple[Stream, ...]:
        return (
            Stream(
                "tracker",
                (0, 1, 2),
                self.topic,
                POINT,
                "point_position",
                (),
                self.noise,
                self.min_samples,
                self.max_spread,
                "tracker_unsteady",
            ),
        )
