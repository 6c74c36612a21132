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

import functools
from dataclasses import dataclass, field

import numpy as np

from ..errors import GeometryError
from .rotations import rot_z

N_CABLES = 6  # the paper's robot; a geometry may have any number m >= 6 (:class:`Layout`)
MIN_CABLES = 6  # six cables pin the six pose variables
N_INCLINOMETERS = 2
AXES = ("x", "y", "z")
# The model's domain (a wider one than plausible: the solver must be free to try steps; the
# acceptance rules judge plausibility). A bias is an angle under pi/2, a scale positive.
MAX_BIAS = np.pi / 2  # rad
DEFAULT_PULLEY_AXIS = (0.0, 0.0, 1.0)  # frame A; irrelevant for a point anchor (radius 0)


@dataclass(frozen=True)
class Layout:
    """Where each quantity sits in the packed vector of an m-cable geometry.

    In order: a1.x a1.y a1.z ... am.z (:attr:`base`, 3m), b1.x ... bm.z (:attr:`platform`,
    3m), rho1 ... rhom (:attr:`offsets`, m), gamma (:attr:`gamma`), bias1 bias2
    (:attr:`bias`), scale1 scale2 (:attr:`scale`), and, for a robot with swivelling
    pulleys, r1 ... rm (:attr:`radii`, m, metres). The pulley axes are not in the vector:
    they are held at their nominal directions (see :mod:`cable_calibration.estimation.identifiability`).
    With m = 6 and no pulleys this is the 47-vector of :data:`PARAM_NAMES`.
    """

    n_cables: int = N_CABLES
    pulleys: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.n_cables, (int, np.integer)) or self.n_cables < MIN_CABLES:
            raise GeometryError(f"a robot needs at least {MIN_CABLES} cables, got {self.n_cables!r}")

    @property
    def base(self) -> slice:  # a_i, metres, frame A
        return slice(0, 3 * self.n_cables)

    @property
    def platform(self) -> slice:  # b_i, metres, frame B
        return slice(3 * self.n_cables, 6 * self.n_cables)

    @property
    def offsets(self) -> slice:  # rho_i, metres
        return slice(6 * self.n_cables, 7 * self.n_cables)

    @property
    def lengths(self) -> slice:  # coordinates and offsets (metres)
        return slice(0, 7 * self.n_cables)

    @property
    def gamma(self) -> int:  # rad
        return 7 * self.n_cables

    @property
    def bias(self) -> slice:  # inclinometer zero bias, rad
        return slice(self.gamma + 1, self.gamma + 1 + N_INCLINOMETERS)

    @property
    def scale(self) -> slice:  # inclinometer scale factor (1 = none)
        return slice(self.bias.stop, self.bias.stop + N_INCLINOMETERS)

    @property
    def radii(self) -> slice | None:  # pulley radii, metres (None: point anchors)
        return slice(self.scale.stop, self.scale.stop + self.n_cables) if self.pulleys else None

    @property
    def n_params(self) -> int:
        return self.scale.stop + (self.n_cables if self.pulleys else 0)

    @property
    def length_indices(self) -> np.ndarray:
        """Every parameter that is a length (metres): coordinates, offsets, pulley radii."""
        idx = np.arange(self.lengths.stop)
        return idx if self.radii is None else np.concatenate([idx, np.arange(self.radii.start, self.radii.stop)])

    @property
    def names(self) -> tuple[str, ...]:
        m = range(self.n_cables)
        return (
            tuple(f"a{i + 1}.{ax}" for i in m for ax in AXES)
            + tuple(f"b{i + 1}.{ax}" for i in m for ax in AXES)
            + tuple(f"rho{i + 1}" for i in m)
            + ("gamma",)
            + tuple(f"bias{k + 1}" for k in range(N_INCLINOMETERS))
            + tuple(f"scale{k + 1}" for k in range(N_INCLINOMETERS))
            + (tuple(f"r{i + 1}" for i in m) if self.pulleys else ())
        )


SIX_CABLES = Layout()
PARAM_NAMES: tuple[str, ...] = SIX_CABLES.names
N_PARAMS = SIX_CABLES.n_params  # 47
BASE_SLICE = SIX_CABLES.base  # a_i, metres, frame A
PLATFORM_SLICE = SIX_CABLES.platform  # b_i, metres, frame B
OFFSET_SLICE = SIX_CABLES.offsets  # rho_i, metres
LENGTH_SLICE = SIX_CABLES.lengths  # every parameter that is a length (metres)
GAMMA_INDEX = SIX_CABLES.gamma  # gamma, rad
BIAS_SLICE = SIX_CABLES.bias  # inclinometer zero bias, rad
SCALE_SLICE = SIX_CABLES.scale  # inclinometer scale factor (1 = none)
INCLINOMETER_ERROR_SLICE = slice(BIAS_SLICE.start, SCALE_SLICE.stop)  # bias1 bias2 scale1 scale2
N_PARAMS_V1 = GAMMA_INDEX + 1  # 43: the vector before the inclinometer errors (old state files)
assert N_PARAMS == 47 and N_PARAMS == SCALE_SLICE.stop


@dataclass(frozen=True)
class Geometry:
    """The quantities of an m-cable robot with two inclinometers (metres, radians): the
    attachment points, the encoder offsets, gamma, the inclinometers' zero bias (rad) and
    scale factor (1 = none), and optionally swivelling pulleys.

    ``pulley_radii`` (m,) metres (0: a point anchor) and ``pulley_axes`` (m, 3) unit vectors
    in frame A (the direction in which cable i runs along its swivel axis as it reaches the
    pulley; :mod:`.kinematics` gives the length model). ``None`` for both: every cable
    leaves a point anchor a_i, the paper's model (and the 6-cable 47-vector).
    """

    base: np.ndarray  # (m, 3) a_i in frame A
    platform: np.ndarray  # (m, 3) b_i in frame B
    offsets: np.ndarray | None = None  # (m,) rho_i; None: zeros
    gamma: float = 0.0
    inclinometer_bias: np.ndarray = field(default_factory=lambda: np.zeros(N_INCLINOMETERS))  # (2,) rad
    inclinometer_scale: np.ndarray = field(default_factory=lambda: np.ones(N_INCLINOMETERS))  # (2,) factor
    pulley_radii: np.ndarray | None = None  # (m,) metres
    pulley_axes: np.ndarray | None = None  # (m, 3) unit, frame A

    def __post_init__(self) -> None:
        base = np.array(self.base, dtype=float)
        if base.ndim != 2 or base.shape[1] != 3 or base.shape[0] < MIN_CABLES:
            raise GeometryError(f"base must have shape (m, 3) with m >= {MIN_CABLES} cables, got {base.shape}")
        m = base.shape[0]
        platform = np.array(self.platform, dtype=float)
        offsets = np.zeros(m) if self.offsets is None else np.array(self.offsets, dtype=float)
        bias = np.array(self.inclinometer_bias, dtype=float)
        scale = np.array(self.inclinometer_scale, dtype=float)
        arrays = [
            ("base", base, (m, 3)),
            ("platform", platform, (m, 3)),
            ("offsets", offsets, (m,)),
            ("inclinometer_bias", bias, (2,)),
            ("inclinometer_scale", scale, (2,)),
        ]
        radii = axes = None
        if self.pulley_radii is not None or self.pulley_axes is not None:
            radii = np.zeros(m) if self.pulley_radii is None else np.array(self.pulley_radii, dtype=float)
            axes = (
                np.tile(DEFAULT_PULLEY_AXIS, (m, 1))
                if self.pulley_axes is None
                else np.array(self.pulley_axes, dtype=float)
            )
            arrays += [("pulley_radii", radii, (m,)), ("pulley_axes", axes, (m, 3))]
        for name, arr, shape in arrays:
            if arr.shape != shape:
                raise GeometryError(f"{name} must have shape {shape} for {m} cables, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise GeometryError(f"{name} holds NaN or infinite values")
            arr.setflags(write=False)
        gamma = float(self.gamma)
        if not np.isfinite(gamma) or abs(gamma) >= np.pi / 4:
            raise GeometryError(f"gamma must be a finite angle under pi/4 rad, got {gamma}")
        if np.any(np.abs(bias) >= MAX_BIAS):
            raise GeometryError(f"inclinometer_bias must be angles under pi/2 rad, got {bias.tolist()}")
        if np.any(scale <= 0):
            raise GeometryError(
                f"inclinometer_scale must be positive factors (1 = no scale error), got {scale.tolist()}"
            )
        if radii is not None:
            if np.any(radii < 0):
                raise GeometryError(f"pulley_radii must be >= 0 m (0 = a point anchor), got {radii.tolist()}")
            norms = np.linalg.norm(axes, axis=1)
            if np.any(np.abs(norms - 1.0) > 1e-6):
                bad = np.flatnonzero(np.abs(norms - 1.0) > 1e-6) + 1
                raise GeometryError(
                    f"pulley_axes must be unit vectors: cables {bad.tolist()} have norms "
                    f"{norms[bad - 1].round(6).tolist()}"
                )
        object.__setattr__(self, "base", base)
        object.__setattr__(self, "platform", platform)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "gamma", gamma)
        object.__setattr__(self, "inclinometer_bias", bias)
        object.__setattr__(self, "inclinometer_scale", scale)
        object.__setattr__(self, "pulley_radii", radii)
        object.__setattr__(self, "pulley_axes", axes)

    @property
    def n_cables(self) -> int:
        return self.base.shape[0]

    @property
    def has_pulleys(self) -> bool:
        """Whether the model has swivelling pulleys (radii in the vector), even of radius 0."""
        return self.pulley_radii is not None

    @property
    def layout(self) -> Layout:
        return layout_of(self.n_cables, self.has_pulleys)

    def to_vector(self) -> np.ndarray:
        """Pack into the vector of :attr:`layout` (47 entries for 6 cables without pulleys)."""
        parts = [
            self.base.ravel(),
            self.platform.ravel(),
            self.offsets,
            [self.gamma],
            self.inclinometer_bias,
            self.inclinometer_scale,
        ]
        if self.pulley_radii is not None:
            parts.append(self.pulley_radii)
        return np.concatenate(parts)

    def with_vector(self, vec: np.ndarray) -> "Geometry":
        """This geometry with the values of ``vec`` (in :attr:`layout`); the pulley axes
        (not in the vector) are kept."""
        return Geometry.from_vector(vec, self.layout, self.pulley_axes)

    @classmethod
    def from_vector(
        cls, vec: np.ndarray, layout: Layout = SIX_CABLES, pulley_axes: np.ndarray | None = None
    ) -> "Geometry":
        """Unpack a vector in ``layout`` (default: the 6-cable 47-vector, :data:`PARAM_NAMES`);
        with pulleys, their axes are ``pulley_axes`` (default :data:`DEFAULT_PULLEY_AXIS`;
        :meth:`with_vector` keeps a geometry's own)."""
        vec = np.asarray(vec, dtype=float)
        if vec.shape != (layout.n_params,):
            raise GeometryError(
                f"a geometry vector of {layout.n_cables} cables has {layout.n_params} entries, got shape {vec.shape}"
            )
        m = layout.n_cables
        return cls(
            vec[layout.base].reshape(m, 3),
            vec[layout.platform].reshape(m, 3),
            vec[layout.offsets],
            vec[layout.gamma],
            vec[layout.bias],
            vec[layout.scale],
            None if layout.radii is None else vec[layout.radii],
            None if layout.radii is None else pulley_axes,
        )

    def replace(self, **changes) -> "Geometry":
        """A copy with some fields changed."""
        fields = {
            "base": self.base,
            "platform": self.platform,
            "offsets": self.offsets,
            "gamma": self.gamma,
            "inclinometer_bias": self.inclinometer_bias,
            "inclinometer_scale": self.inclinometer_scale,
            "pulley_radii": self.pulley_radii,
            "pulley_axes": self.pulley_axes,
        }
        fields.update(changes)
        return Geometry(**fields)

    def as_dict(self) -> dict[str, float]:
        """Named values, for printing and files."""
        return dict(zip(self.layout.names, self.to_vector().tolist()))


@functools.lru_cache(maxsize=16)
def layout_of(n_cables: int, pulleys: bool = False) -> Layout:
    """The (shared) :class:`Layout` of a geometry of ``n_cables`` cables."""
    return Layout(int(n_cables), bool(pulleys))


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
            if not isinstance(value, (int, np.integer)) or value < 0:
                raise GeometryError(f"{name} must be a cable index 0..m-1, got {value!r}")
        if self.base_origin == self.base_x_axis:
            raise GeometryError("base_origin and base_x_axis must be different base points")

    def check(self, n_cables: int) -> None:
        """Raise :class:`GeometryError` unless the convention's points exist on an ``n_cables`` robot."""
        for name in ("base_origin", "base_x_axis", "platform_origin"):
            if getattr(self, name) >= n_cables:
                raise GeometryError(f"{name} must be a cable index 0..{n_cables - 1}, got {getattr(self, name)}")

    def fixed(self, layout: Layout = SIX_CABLES) -> np.ndarray:
        """Indices (into ``layout``'s vector) of the 7 parameters this convention holds fixed."""
        self.check(layout.n_cables)
        o, x, b = self.base_origin, self.base_x_axis, self.platform_origin
        p0 = layout.platform.start
        return np.array([3 * o, 3 * o + 1, 3 * o + 2, 3 * x + 1, p0 + 3 * b, p0 + 3 * b + 1, p0 + 3 * b + 2])

    def free(self, layout: Layout = SIX_CABLES) -> np.ndarray:
        """Indices of the parameters identified under this convention: every one but the 7
        (40 for the 6-cable layout: 36 geometric quantities and bias1 bias2 scale1 scale2)."""
        return np.setdiff1d(np.arange(layout.n_params), self.fixed(layout))

    @property
    def fixed_indices(self) -> np.ndarray:
        """:meth:`fixed` of the 6-cable 47-vector."""
        return self.fixed(SIX_CABLES)

    @property
    def free_indices(self) -> np.ndarray:
        """:meth:`free` of the 6-cable 47-vector (40)."""
        return self.free(SIX_CABLES)

    @property
    def fixed_names(self) -> list[str]:
        o, x, b = self.base_origin + 1, self.base_x_axis + 1, self.platform_origin + 1
        return [f"a{o}.x", f"a{o}.y", f"a{o}.z", f"a{x}.y", f"b{b}.x", f"b{b}.y", f"b{b}.z"]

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
    ``b' = b - platform_shift`` (pulley axes ``e' = yaw^T e``), and a pose (p, R) becomes
    ``p' = yaw^T (p + R platform_shift - shift)``, ``R' = yaw^T R``.
    """
    convention.check(geometry.n_cables)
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
    axes = None if geometry.pulley_axes is None else geometry.pulley_axes @ yaw
    return geometry.replace(base=base, platform=platform, pulley_axes=axes)
