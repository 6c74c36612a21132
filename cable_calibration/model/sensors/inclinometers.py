"""Inclinometers on the platform: none, one or two (an AHRS's roll and pitch are two, on one
topic, axes x and y).

Frame B is the inclinometers' frame: x along the sensitive axis of the first one configured;
with two, the second's axis is ``(-sin g, cos g, 0)`` in B, g the non-perpendicularity
angle. The angle (radians) of axis k above the horizontal plane of A is

    alpha1 = asin(R[2,0])
    alpha2 = asin(R[2,1] cos g - R[2,0] sin g)

(exact; the paper's first-order form without ``cos g`` is biased at dwell-level noise and is
not offered; :mod:`.tilt_model` reckons it), and inclinometer k reads ``scale_k * alpha_k +
bias_k``: a zero bias (rad) and a scale factor (1 = none) each, with a datasheet's prior
around the nominal. Their parameters in the packed vector: gamma (two only), the biases, the
scales. They pin the tilt of frame A (z is up) and the rotation of B, but for the rotation
about a lone inclinometer's own axis.

Jacobians are with respect to the rotation increment dw of
:mod:`~cable_calibration.model.kinematics` (frame A), g, the biases and the scales.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from ...errors import ConfigError, GeometryError, InputError
from ...setting import setting
from .contract import A_TILT, B_ROTATION, ChangeGroup, NoiseGroup, ParameterBlock, PosesAt, Sensor, Stream
from .tilt_model import tilt_jacobians, tilts_of_one

MAX_GAMMA = np.pi / 4  # rad: the model's domain (the acceptance rules judge plausibility)
MAX_BIAS = np.pi / 2  # rad: a bias is an angle under pi/2
IMU = "sensor_msgs/msg/Imu"
AXES = ("x", "y", "z")
_DEG = float(np.rad2deg(1.0))


class InclinometerErrors(NamedTuple):
    """The inclinometers' parameters of a geometry: ``gamma`` (rad; 0 for one inclinometer,
    which has none), ``bias`` (k,) rad and ``scale`` (k,) factors, one per inclinometer."""

    gamma: float
    bias: np.ndarray
    scale: np.ndarray


@dataclass(frozen=True)
class Inclinometers(Sensor):
    """Inclinometers 1 and 2 as configured. Structure: ``present``, which of them the robot
    carries (0: inclinometer 1, 1: inclinometer 2; a topic set to "" is none). The rest are
    their settings."""

    kind = "inclinometers"
    title = "Inclinometers"
    reading_shown = (1e6, "urad")
    rms_name = "tilt"
    record_fields = ("tilts", "sigma_tilts", "n_tilts")

    present: tuple[int, ...] = (0, 1)
    topic_1: str = setting(
        "inclinometer_1/imu",
        "",
        "sensor_msgs/Imu topic of inclinometer 1 (its axis is x of frame B); empty: none.",
        name="topics.inclinometer_1",
    )
    axis_1: str = setting(
        "x", "", "Sensitive axis of inclinometer 1 in its Imu frame.", choices=AXES, name="topics.inclinometer_1_axis"
    )
    topic_2: str = setting(
        "inclinometer_2/imu",
        "",
        "sensor_msgs/Imu topic of inclinometer 2 (the same topic twice for a dual-axis device); empty: none (either "
        "alone is one inclinometer, whose axis is x of frame B).",
        name="topics.inclinometer_2",
    )
    axis_2: str = setting(
        "x", "", "Sensitive axis of inclinometer 2 in its Imu frame.", choices=AXES, name="topics.inclinometer_2_axis"
    )
    gamma: float = setting(
        0.0, "rad", "Nominal non-perpendicularity of the inclinometers (two only).", name="nominal.inclinometer_gamma"
    )
    bias: tuple[float, float] = setting(
        (0.0, 0.0),
        "rad",
        "Nominal zero bias of inclinometers 1 and 2 (inclinometer k reads scale_k alpha_k + bias_k).",
        name="nominal.inclinometer_bias",
    )
    scale: tuple[float, float] = setting(
        (1.0, 1.0),
        "",
        "Nominal scale factor of inclinometers 1 and 2 (positive; 1 = no scale error).",
        name="nominal.inclinometer_scale",
    )
    noise: float = setting(
        float(np.deg2rad(0.001)),
        "rad",
        "Standard deviation of one inclinometer sample (0.001 deg).",
        low=0.0,
        low_open=True,
        name="noise.tilt",
    )
    min_samples: int = setting(
        10,
        "",
        "Fewer inclinometer samples than this in a dwell: that sensor is silent.",
        low=1,
        name="rest.min_tilt_samples",
    )
    max_spread: float = setting(
        1e-4,
        "rad",
        "Robust spread of the tilt over a dwell above which the platform is not at rest.",
        low=0.0,
        low_open=True,
        name="rest.max_tilt_spread",
    )
    # A datasheet of a precision inclinometer: a zero offset within about 0.05 deg and a
    # sensitivity error within about 0.1 %. Either is far wider than what 100 rest poses
    # determine (about 0.003 deg and 6e-5 at dwell-level noise), so the prior matters only
    # for small windows.
    gamma_sigma: float = setting(
        0.05, "rad", "Prior standard deviation of gamma (0 = no prior).", low=0.0, name="prior.gamma_sigma"
    )
    bias_sigma: float = setting(
        float(np.deg2rad(0.05)),
        "rad",
        "Prior standard deviation of each inclinometer's zero bias (0.05 deg, a datasheet's zero offset; 0 = no "
        "prior).",
        low=0.0,
        name="prior.inclinometer_bias_sigma",
    )
    scale_sigma: float = setting(
        1e-3,
        "",
        "Prior standard deviation of each inclinometer's scale factor (0.1 %, a datasheet's sensitivity error; 0 = no "
        "prior).",
        low=0.0,
        name="prior.inclinometer_scale_sigma",
    )
    max_gamma_deviation: float = setting(
        0.1,
        "rad",
        "Largest change of gamma from the nominal accepted.",
        low=0.0,
        low_open=True,
        name="acceptance.max_gamma_deviation",
    )
    max_bias_deviation: float = setting(
        0.01,
        "rad",
        "Largest change of an inclinometer's zero bias from the nominal accepted (0.57 deg).",
        low=0.0,
        low_open=True,
        name="acceptance.max_bias_deviation",
    )
    max_scale_deviation: float = setting(
        0.02,
        "",
        "Largest change of an inclinometer's scale factor from the nominal accepted.",
        low=0.0,
        low_open=True,
        name="acceptance.max_scale_deviation",
    )

    def __post_init__(self) -> None:
        if (
            not self.present
            or any(k not in (0, 1) for k in self.present)
            or list(self.present) != sorted(set(self.present))
        ):
            raise GeometryError(
                f"present must name inclinometers 1 and/or 2 as (0,), (1,) or (0, 1), got {self.present}"
            )

    # --- configuration ----------------------------------------------------------------
    def configured(self) -> "Inclinometers | None":
        """The inclinometers these settings configure: those whose topic is set (None when
        neither is). Raises :class:`ConfigError` when both read the same axis of one topic."""
        present = tuple(k for k, topic in enumerate((self.topic_1, self.topic_2)) if topic)
        if not present:
            return None
        if present == (0, 1) and (self.topic_1, self.axis_1) == (self.topic_2, self.axis_2):
            raise ConfigError("both inclinometers read the same axis of the same topic")
        return replace(self, present=present)

    def structure(self) -> tuple[int, ...]:
        return self.present

    @classmethod
    def of_structure(cls, structure) -> "Inclinometers":
        return cls(present=tuple(structure))

    @property
    def two(self) -> bool:
        return len(self.present) == 2

    def row_labels(self) -> tuple[str, ...]:
        return tuple(f"inclinometer {k + 1}" for k in self.present)

    def noise_groups(self) -> tuple[NoiseGroup, ...]:
        return tuple(
            NoiseGroup(f"inclinometer_{k + 1}", f"inclinometer {k + 1}", (r,), "rad", self.noise)
            for r, k in enumerate(self.present)
        )

    # --- parameters ---------------------------------------------------------------------
    def blocks(self) -> tuple[ParameterBlock, ...]:
        n, shown = len(self.present), (_DEG, "deg")
        gamma = ParameterBlock(
            "inclinometer_gamma",
            ("gamma",),
            ("rad",),
            scalar=True,
            shown=shown,
            description="Non-perpendicularity of the inclinometers, radians.",
        )
        bias = ParameterBlock(
            "inclinometer_bias",
            tuple(f"bias{k + 1}" for k in self.present),
            ("rad",) * n,
            shown=shown,
            description=f"Zero bias of {self._which()}, radians (reading = scale * tilt + bias).",
        )
        scale = ParameterBlock(
            "inclinometer_scale",
            tuple(f"scale{k + 1}" for k in self.present),
            ("",) * n,
            shown=(1e3, "x 1000"),
            description=f"Scale factor of {self._which()} (1 = none; reading = scale * tilt + bias).",
        )
        return (gamma, bias, scale) if self.two else (bias, scale)

    def _which(self) -> str:
        return "inclinometers 1 and 2" if self.two else f"inclinometer {self.present[0] + 1}"

    def nominal_values(self) -> np.ndarray:
        bias = [self.bias[k] for k in self.present]
        scale = [self.scale[k] for k in self.present]
        return np.array(([self.gamma] if self.two else []) + bias + scale, dtype=float)

    def errors(self, values: np.ndarray) -> InclinometerErrors:
        """Its parameter vector as gamma, biases and scales."""
        n = len(self.present)
        head = 1 if self.two else 0
        gamma = float(values[0]) if self.two else 0.0
        return InclinometerErrors(gamma, values[head : head + n], values[head + n : head + 2 * n])

    def pack(self, gamma: float, bias, scale) -> np.ndarray:
        """The parameter vector of gamma (ignored for one inclinometer), biases and scales
        (one per inclinometer present); :class:`GeometryError` for a wrong shape."""
        n = len(self.present)
        bias, scale = np.array(bias, dtype=float), np.array(scale, dtype=float)
        for name, arr in (("inclinometer_bias", bias), ("inclinometer_scale", scale)):
            if arr.shape != (n,):
                raise GeometryError(f"{name} must have shape ({n},) for {self._which()}, got {arr.shape}")
        return np.concatenate([[float(gamma)] if self.two else [], bias, scale])

    @classmethod
    def found_in(cls, values, prefix: str) -> "Inclinometers | None":
        """Published biases show how many; files written before the biases had gamma alone
        (two inclinometers); neither: none."""
        bias = values.get(prefix + "inclinometer_bias")
        if bias is None:
            return cls() if prefix + "inclinometer_gamma" in values else None
        return cls(present=(0, 1) if len(bias) == 2 else (0,))

    def check_values(self, values: np.ndarray) -> None:
        # (On Python floats: a geometry is built at every step of a fit, and numpy's
        # reductions cost microseconds each on arrays this small.)
        n, head = len(self.present), 1 if self.two else 0
        entries = values.tolist()
        gamma, bias, scale = entries[0] if head else 0.0, entries[head : head + n], entries[head + n :]
        if not abs(gamma) < MAX_GAMMA:  # (NaN fails too)
            raise GeometryError(f"gamma must be a finite angle under pi/4 rad, got {gamma}")
        if not all(abs(b) < MAX_BIAS for b in bias):
            raise GeometryError(f"inclinometer_bias must be angles under pi/2 rad, got {bias}")
        if not all(k > 0 for k in scale):
            raise GeometryError(f"inclinometer_scale must be positive factors (1 = no scale error), got {scale}")

    def check_readings(self, readings: np.ndarray) -> None:
        if (np.abs(readings) >= np.pi / 2).any():
            raise InputError("tilts must lie strictly between -pi/2 and pi/2 rad")

    def prior_sigmas(self) -> np.ndarray:
        n = len(self.present)
        return np.array(([self.gamma_sigma] if self.two else []) + [self.bias_sigma] * n + [self.scale_sigma] * n)

    def deviation_bounds(self) -> tuple[tuple[str, float, str], ...]:
        return (
            ("inclinometer_gamma", self.max_gamma_deviation, "gamma"),
            ("inclinometer_bias", self.max_bias_deviation, "inclinometer bias"),
            ("inclinometer_scale", self.max_scale_deviation, "inclinometer scale"),
        )

    # --- gauge --------------------------------------------------------------------------
    def fixes(self) -> frozenset[str]:
        """Gravity pins A's tilt; the axes pin B's rotation, but for a lone axis' own."""
        return frozenset(A_TILT + (B_ROTATION if self.two else B_ROTATION[1:]))

    # --- the reading model --------------------------------------------------------------
    def jacobian_table(self, layout) -> np.ndarray:
        bias, scale = layout.slice("inclinometer_bias"), layout.slice("inclinometer_scale")
        rows = np.arange(len(self.present))
        if self.two:  # (inclinometer 1's gamma entry is zero: kept for a uniform layout)
            return np.stack(
                [np.full(2, layout.slice("inclinometer_gamma").start), bias.start + rows, scale.start + rows], 1
            )
        return np.stack([bias.start + rows, scale.start + rows], axis=1)

    def evaluate(self, _geometry, values: np.ndarray, poses: PosesAt, out_values, out_pose, out_geometry) -> None:
        gamma, bias, scale = self._model_errors(values)
        rows = len(self.present)
        if out_geometry is None and len(poses.rotation) == 1:  # a pose solve's step: written in place
            readings, slopes, _, _ = tilts_of_one(poses.rotation[0], gamma, bias, scale)
            out_values[0] = readings[:rows]
            out_pose[0] = 0.0
            out_pose[0, :, 3:5] = slopes[:rows]
            return
        readings, pose, d_gamma, alpha = tilt_jacobians(poses.rotation, gamma, bias, scale)
        if out_geometry is not None:
            self._write_geometry(d_gamma, alpha, out_geometry)
        out_values[:] = readings[:, :rows]
        out_pose[:] = pose[:, :rows]

    def evaluate_geometry(self, geometry, values: np.ndarray, poses: PosesAt, pose_jacobian, out_geometry) -> None:
        """At one pose from :func:`tilts_of_one` alone (the numbers :meth:`evaluate` writes)."""
        if len(poses.rotation) != 1:
            super().evaluate_geometry(geometry, values, poses, pose_jacobian, out_geometry)
            return
        _, _, d_gamma, alpha = tilts_of_one(poses.rotation[0], *self._model_errors(values))
        self._write_geometry([[0.0, d_gamma]], [alpha], out_geometry)

    def _model_errors(self, values: np.ndarray) -> tuple:
        """Gamma, biases and scales as the pair's model takes them (:func:`tilt_jacobians`): a
        lone first inclinometer as the first axis of a pair, alpha = asin(R[2,0])."""
        gamma, bias, scale = self.errors(values)
        if not self.two:
            return 0.0, (bias[0], 0.0), (scale[0], 1.0)
        return gamma, bias, scale

    def _write_geometry(self, d_gamma, alpha, out_geometry) -> None:
        """The geometry Jacobian's entries (N, rows, width) from the second reading's derivative
        by gamma ``d_gamma`` (N, 2; the first's is zero) and the angles ``alpha`` (N, 2)."""
        if self.two:
            out_geometry[:, :, 0] = d_gamma
            out_geometry[:, :, 1] = 1.0  # d reading_k / d bias_k
            out_geometry[:, :, 2] = alpha  # d reading_k / d scale_k = alpha_k
        else:
            out_geometry[:, :, 0] = 1.0
            out_geometry[:, :, 1] = np.asarray(alpha)[:, :1]

    def change_groups(self, geometry, layout) -> tuple[ChangeGroup, ...]:
        """Their zero (the biases) shifted, and the block of them turned on the platform by
        w (a rotation vector in B, radians): frame B is theirs, so when they turn, the
        platform points turn the other way in it, ``b_i -> b_i - w x b_i``, i.e. ``d b_i /
        d w = [b_i]_x``. A lone inclinometer's own axis is no direction of it (the gauge)."""
        bias = layout.slice("inclinometer_bias")
        zero = np.zeros((layout.n_params, bias.stop - bias.start))
        zero[np.arange(bias.start, bias.stop), np.arange(zero.shape[1])] = 1.0
        labels = tuple(f"bias{k + 1}" for k in self.present)
        turn = np.zeros((layout.n_params, 3))
        for i, b in enumerate(np.asarray(geometry.platform, dtype=float)):
            cross = np.array([[0.0, -b[2], b[1]], [b[2], 0.0, -b[0]], [-b[1], b[0], 0.0]])  # [b]_x w = b x w
            turn[layout.platform.start + 3 * i : layout.platform.start + 3 * i + 3] = cross
        axes = (0, 1, 2) if self.two else (1, 2)
        return (
            ChangeGroup("inclinometer zero", "angles", -1, labels, zero),
            ChangeGroup("inclinometers remounted", "mounting", -1, tuple(AXES[a] for a in axes), turn[:, axes]),
        )

    # --- messages and dwells ------------------------------------------------------------
    def streams(self) -> tuple[Stream, ...]:
        topics = ((self.topic_1, self.axis_1), (self.topic_2, self.axis_2))
        return tuple(
            Stream(
                f"inclinometer_{k + 1}",
                (r,),
                topics[k][0],
                IMU,
                "imu_tilt",
                (("axis", topics[k][1]),),
                self.noise,
                self.min_samples,
                self.max_spread,
                "tilt_unsteady",
            )
            for r, k in enumerate(self.present)
        )


def errors_of(geometry) -> InclinometerErrors:
    """The inclinometers' gamma, biases and scales of ``geometry`` (:class:`InclinometerErrors`);
    :class:`GeometryError` if it has none."""
    sensor, values = geometry.sensor_and_values(Inclinometers.kind)
    return sensor.errors(values)


def with_errors(geometry, *, gamma: float | None = None, bias=None, scale=None):
    """``geometry`` with some of its inclinometers' gamma (rad), biases (rad) and scales
    changed (each bias and scale one per inclinometer present)."""
    sensor, values = geometry.sensor_and_values(Inclinometers.kind)
    now = sensor.errors(values)
    packed = sensor.pack(
        now.gamma if gamma is None else gamma, now.bias if bias is None else bias, now.scale if scale is None else scale
    )
    return geometry.with_sensor_values(Inclinometers.kind, packed)
