"""Robot geometry: named parameters, packing, and the frame convention.

Units are metres and radians throughout. ``base`` holds the base attachment points a_i in
the base frame A (z up, against gravity); ``platform`` holds the platform attachment points
b_i in the platform frame B, which is the inclinometer frame (x along inclinometer 1's
sensitive axis). ``offsets`` are the encoder offsets rho_i (true length = reading + rho_i)
and ``gamma`` is the inclinometers' non-perpendicularity angle.

The packed parameter vector has 43 entries, in this order: a1.x a1.y a1.z ... a6.z (0-17),
b1.x ... b6.z (18-35), rho1 ... rho6 (36-41), gamma (42).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import GeometryError
from .rotations import rot_z

N_CABLES = 6
N_PARAMS = 43
AXES = ("x", "y", "z")
PARAM_NAMES: tuple[str, ...] = (
    tuple(f"a{i + 1}.{ax}" for i in range(N_CABLES) for ax in AXES)
    + tuple(f"b{i + 1}.{ax}" for i in range(N_CABLES) for ax in AXES)
    + tuple(f"rho{i + 1}" for i in range(N_CABLES))
    + ("gamma",)
)
BASE_SLICE = slice(0, 18)
PLATFORM_SLICE = slice(18, 36)
OFFSET_SLICE = slice(36, 42)
GAMMA_INDEX = 42


@dataclass(frozen=True)
class Geometry:
    """The 43 geometric quantities of a 6-cable robot (metres, radians)."""

    base: np.ndarray  # (6, 3) a_i in frame A
    platform: np.ndarray  # (6, 3) b_i in frame B
    offsets: np.ndarray = field(default_factory=lambda: np.zeros(N_CABLES))  # (6,) rho_i
    gamma: float = 0.0

    def __post_init__(self) -> None:
        base = np.array(self.base, dtype=float)
        platform = np.array(self.platform, dtype=float)
        offsets = np.array(self.offsets, dtype=float)
        for name, arr, shape in (("base", base, (6, 3)), ("platform", platform, (6, 3)), ("offsets", offsets, (6,))):
            if arr.shape != shape:
                raise GeometryError(f"{name} must have shape {shape}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise GeometryError(f"{name} holds NaN or infinite values")
            arr.setflags(write=False)
        gamma = float(self.gamma)
        if not np.isfinite(gamma) or abs(gamma) >= np.pi / 4:
            raise GeometryError(f"gamma must be a finite angle under pi/4 rad, got {gamma}")
        object.__setattr__(self, "base", base)
        object.__setattr__(self, "platform", platform)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "gamma", gamma)

    def to_vector(self) -> np.ndarray:
        """Pack into the 43-vector of :data:`PARAM_NAMES`."""
        return np.concatenate([self.base.ravel(), self.platform.ravel(), self.offsets, [self.gamma]])

    @classmethod
    def from_vector(cls, vec: np.ndarray) -> "Geometry":
        """Unpack a 43-vector (see :data:`PARAM_NAMES`)."""
        vec = np.asarray(vec, dtype=float)
        if vec.shape != (N_PARAMS,):
            raise GeometryError(f"a geometry vector has {N_PARAMS} entries, got shape {vec.shape}")
        return cls(vec[BASE_SLICE].reshape(6, 3), vec[PLATFORM_SLICE].reshape(6, 3), vec[OFFSET_SLICE], vec[GAMMA_INDEX])

    def replace(self, **changes) -> "Geometry":
        """A copy with some fields changed."""
        fields = {"base": self.base, "platform": self.platform, "offsets": self.offsets, "gamma": self.gamma}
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
        """Indices (into the 43-vector) of the 7 parameters this convention holds fixed."""
        o, x, b = self.base_origin, self.base_x_axis, self.platform_origin
        return np.array([3 * o, 3 * o + 1, 3 * o + 2, 3 * x + 1, 18 + 3 * b, 18 + 3 * b + 1, 18 + 3 * b + 2])

    @property
    def free_indices(self) -> np.ndarray:
        """Indices of the 36 parameters identified under this convention."""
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
