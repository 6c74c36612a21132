"""Robot geometry: named parameters, packing, and the frame convention.

Units are metres and radians throughout. ``base`` holds the base attachment points a_i in
the base frame A (z up, against gravity); ``platform`` holds the platform attachment points
b_i in the platform frame B, which is the inclinometer frame (x along inclinometer 1's
sensitive axis). ``offsets`` are the encoder offsets rho_i (true length = reading + rho_i)
and ``gamma`` is the inclinometers' non-perpendicularity angle. ``inclinometer_bias`` (rad)
and ``inclinometer_scale`` (dimensionless factor, 1 = none) are the inclinometers' zero bias
and scale: inclinometer k reads ``scale_k * alpha_k + bias_k`` (:mod:`.measurement`).

The packed parameter vector has 47 entries, in this order: a1.x a1.y a1.z ... a6.z (0-17,
:data:`BASE_SLICE`), b1.x ... b6.z (18-35, :data:`PLATFORM_SLICE`), rho1 ... rho6 (36-41,
:data:`OFFSET_SLICE`), gamma (42, :data:`GAMMA_INDEX`), bias1 bias2 (43-44,
:data:`BIAS_SLICE`), scale1 scale2 (45-46, :data:`SCALE_SLICE`). The first 43 are the
vector of the earlier format (:data:`N_PARAMS_V1`, without the inclinometer errors).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import GeometryError
from .rotations import rot_z

N_CABLES = 6
N_INCLINOMETERS = 2
AXES = ("x", "y", "z")
PARAM_NAMES: tuple[str, ...] = (
    tuple(f"a{i + 1}.{ax}" for i in range(N_CABLES) for ax in AXES)
    + tuple(f"b{i + 1}.{ax}" for i in range(N_CABLES) for ax in AXES)
    + tuple(f"rho{i + 1}" for i in range(N_CABLES))
    + ("gamma",)
    + tuple(f"bias{k + 1}" for k in range(N_INCLINOMETERS))
    + tuple(f"scale{k + 1}" for k in range(N_INCLINOMETERS))
)
N_PARAMS = len(PARAM_NAMES)  # 47
BASE_SLICE = slice(0, 3 * N_CABLES)  # a_i, metres, frame A
PLATFORM_SLICE = slice(BASE_SLICE.stop, BASE_SLICE.stop + 3 * N_CABLES)  # b_i, metres, frame B
OFFSET_SLICE = slice(PLATFORM_SLICE.stop, PLATFORM_SLICE.stop + N_CABLES)  # rho_i, metres
LENGTH_SLICE = slice(0, OFFSET_SLICE.stop)  # every parameter that is a length (metres)
GAMMA_INDEX = OFFSET_SLICE.stop  # gamma, rad
BIAS_SLICE = slice(GAMMA_INDEX + 1, GAMMA_INDEX + 1 + N_INCLINOMETERS)  # inclinometer zero bias, rad
SCALE_SLICE = slice(BIAS_SLICE.stop, BIAS_SLICE.stop + N_INCLINOMETERS)  # inclinometer scale factor (1 = none)
INCLINOMETER_ERROR_SLICE = slice(BIAS_SLICE.start, SCALE_SLICE.stop)  # bias1 bias2 scale1 scale2
N_PARAMS_V1 = GAMMA_INDEX + 1  # 43: the vector before the inclinometer errors (old state files)
assert N_PARAMS == SCALE_SLICE.stop
# The model's domain (a wider one than plausible: the solver must be free to try steps; the
# acceptance rules judge plausibility). A bias is an angle under pi/2, a scale positive.
MAX_BIAS = np.pi / 2  # rad


@dataclass(frozen=True)
class Geometry:
    """The 47 quantities of a 6-cable robot with two inclinometers (metres, radians): the
    attachment points, the encoder offsets, gamma, and the inclinometers' zero bias (rad) and
    scale factor (1 = none)."""

    base: np.ndarray  # (6, 3) a_i in frame A
    platform: np.ndarray  # (6, 3) b_i in frame B
    offsets: np.ndarray = field(default_factory=lambda: np.zeros(N_CABLES))  # (6,) rho_i
    gamma: float = 0.0
    inclinometer_bias: np.ndarray = field(default_factory=lambda: np.zeros(N_INCLINOMETERS))  # (2,) rad
    inclinometer_scale: np.ndarray = field(default_factory=lambda: np.ones(N_INCLINOMETERS))  # (2,) factor

    def __post_init__(self) -> None:
        base = np.array(self.base, dtype=float)
        platform = np.array(self.platform, dtype=float)
        offsets = np.array(self.offsets, dtype=float)
        bias = np.array(self.inclinometer_bias, dtype=float)
        scale = np.array(self.inclinometer_scale, dtype=float)
        arrays = (("base", base, (6, 3)), ("platform", platform, (6, 3)), ("offsets", offsets, (6,)),
                  ("inclinometer_bias", bias, (2,)), ("inclinometer_scale", scale, (2,)))  # fmt: skip
        for name, arr, shape in arrays:
            if arr.shape != shape:
                raise GeometryError(f"{name} must have shape {shape}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise GeometryError(f"{name} holds NaN or infinite values")
            arr.setflags(write=False)
        gamma = float(self.gamma)
        if not np.isfinite(gamma) or abs(gamma) >= np.pi / 4:
            raise GeometryError(f"gamma must be a finite angle under pi/4 rad, got {gamma}")
        if np.any(np.abs(bias) >= MAX_BIAS):
            raise GeometryError(f"inclinometer_bias must be angles under pi/2 rad, got {bias.tolist()}")
        if np.any(scale <= 0):
            raise GeometryError(f"inclinometer_scale must be positive factors (1 = no scale error), got {scale.tolist()}")
        object.__setattr__(self, "base", base)
        object.__setattr__(self, "platform", platform)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "gamma", gamma)
        object.__setattr__(self, "inclinometer_bias", bias)
        object.__setattr__(self, "inclinometer_scale", scale)

    def to_vector(self) -> np.ndarray:
        """Pack into the 47-vector of :data:`PARAM_NAMES`."""
        return np.concatenate(
            [self.base.ravel(), self.platform.ravel(), self.offsets, [self.gamma], self.inclinometer_bias, self.inclinometer_scale]
        )

    @classmethod
    def from_vector(cls, vec: np.ndarray) -> "Geometry":
        """Unpack a 47-vector (see :data:`PARAM_NAMES`)."""
        vec = np.asarray(vec, dtype=float)
        if vec.shape != (N_PARAMS,):
            raise GeometryError(f"a geometry vector has {N_PARAMS} entries, got shape {vec.shape}")
        return cls(
            vec[BASE_SLICE].reshape(6, 3), vec[PLATFORM_SLICE].reshape(6, 3), vec[OFFSET_SLICE], vec[GAMMA_INDEX],
            vec[BIAS_SLICE], vec[SCALE_SLICE],
        )  # fmt: skip

    def replace(self, **changes) -> "Geometry":
        """A copy with some fields changed."""
        fields = {"base": self.base, "platform": self.platform, "offsets": self.offsets, "gamma": self.gamma,
                  "inclinometer_bias": self.inclinometer_bias, "inclinometer_scale": self.inclinometer_scale}  # fmt: skip
        fields.update(changes)
        return Geometry(**fields)

    def as_dict(self) -> dict[str, float]:
        """Named values, for printing and files."""
        return dict(zip(PARAM_NAMES, self.to_vector().tolist()))


@dataclass(frozen=True)
class FrameConvention:
    """Which attachment points fix the gauge (the 7 unidentifiable quantities).

    Frame A has its origin at base point ``base_origin`` and its x axis pointing
    horizontally toward base point ``base_x_axis`` (that point's y is 0); z stays up.
    Frame B has its origin at platform point ``platform_origin``; its orientation is the
    inclinometers' and is not a free choice. Indices are 0-based cable indices.
    The default is the project's convention: origin at a1, x toward a3, b1 at B's origin.
    Every other parameter is free (:attr:`free_indices`, 40): the 36 identifiable geometric
    quantities and the inclinometers' biases and scales, which the data identify too
    (:mod:`cable_calibration.estimation.identifiability`).
    """

    base_origin: int = 0
    base_x_axis: int = 2
    platform_origin: int = 0

    def __post_init__(self) -> None:
        for name in ("base_origin", "base_x_axis", "platform_origin"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or not 0 <= value < N_CABLES:
                raise GeometryError(f"{name} must be a cable index 0..5, got {value!r}")
        if self.base_origin == self.base_x_axis:
            raise GeometryError("base_origin and base_x_axis must be different base points")

    @property
    def fixed_indices(self) -> np.ndarray:
        """Indices (into the 47-vector) of the 7 parameters this convention holds fixed."""
        o, x, b = self.base_origin, self.base_x_axis, self.platform_origin
        return np.array([3 * o, 3 * o + 1, 3 * o + 2, 3 * x + 1, 18 + 3 * b, 18 + 3 * b + 1, 18 + 3 * b + 2])

    @property
    def free_indices(self) -> np.ndarray:
        """Indices of the 40 parameters identified under this convention: the 36 geometric
        quantities the gauge leaves and bias1 bias2 scale1 scale2."""
        return np.setdiff1d(np.arange(N_PARAMS), self.fixed_indices)

    @property
    def fixed_names(self) -> list[str]:
        return [PARAM_NAMES[i] for i in self.fixed_indices]

    def describe(self) -> str:
        return (
            f"origin at a{self.base_origin + 1}, x axis toward a{self.base_x_axis + 1} "
            f"(a{self.base_x_axis + 1}.y = 0), z up; b{self.platform_origin + 1} at the origin of B"
        )


def to_convention(geometry: Geometry, convention: FrameConvention = FrameConvention()) -> Geometry:
    """Express ``geometry`` in ``convention``.

    Only a translation of A, a rotation of A about the vertical and a translation of B are
    used, which are exactly the changes that leave every cable length and tilt unchanged:
    with ``shift`` = the origin point a_o, ``yaw`` = the rotation about z putting the x point
    on +x, and ``platform_shift`` = b_o, the new points are ``a' = yaw^T (a - shift)`` and
    ``b' = b - platform_shift``, and a pose (p, R) becomes
    ``p' = yaw^T (p + R platform_shift - shift)``, ``R' = yaw^T R``.
    """
    shift = geometry.base[convention.base_origin].copy()
    toward = geometry.base[convention.base_x_axis] - shift
    horizontal = np.hypot(toward[0], toward[1])
    if horizontal < 1e-6:
        raise GeometryError(
            f"base points a{convention.base_origin + 1} and a{convention.base_x_axis + 1} are "
            f"{horizontal:.2e} m apart horizontally: they cannot define the x axis"
        )
    yaw = rot_z(np.arctan2(toward[1], toward[0]))
    base = (geometry.base - shift) @ yaw  # row-vector form of yaw^T (a - shift)
    base[convention.base_origin] = 0.0
    base[convention.base_x_axis, 1] = 0.0
    platform_shift = geometry.platform[convention.platform_origin].copy()
    platform = geometry.platform - platform_shift
    return geometry.replace(base=base, platform=platform)
