"""The frame convention: which coordinates fix the gauge, and a geometry moved into it.

Some frame changes leave every reading unchanged (the gauge, :data:`~.sensors.GAUGE_DIRECTIONS`):
frames A and B may always be moved, and A turned about the vertical; which rotations the
readings pin depends on the sensors (:meth:`~.sensors.Sensor.fixes`): inclinometers pin A's
tilt (their z is up) and B's rotation (B is theirs), but for a lone inclinometer's own axis;
cables over point anchors pin neither, cables over swivelling pulleys A's tilt (the axes are
given in A: A's z is the one the nominal's axes are given in). The convention fixes one
coordinate per free direction, each at 0:

    translation of A          a_o = 0                  (base_origin)
    rotation of A about z     a_x.y = 0                (base_x_axis)
    translation of B          b_o = 0                  (platform_origin)
    tilt of A about y, x      a_x.z = 0, a_p.z = 0     (base_x_axis, base_plane)
    rotation of B about x     b_p.z = 0                (platform_plane)
    rotation of B about y, z  b_x.z = 0, b_x.y = 0     (platform_x_axis)

so that with two inclinometers frame A has its origin at a1, its x axis toward a3 and z up,
and b1 is B's origin (the project's convention); with cables alone over point anchors A's xy
plane is the plane of a1, a3 and a5, and B's that of b1, b3 and b5 (x toward b3).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..errors import GeometryError
from .geometry import SIX_CABLES, Geometry, Layout
from .rotations import rot_x, rot_z
from .sensors import GAUGE_DIRECTIONS
from .sensors.contract import A_TILT

_FIELDS = ("base_origin", "base_x_axis", "platform_origin", "base_plane", "platform_x_axis", "platform_plane")


@dataclass(frozen=True)
class FrameConvention:
    """Which attachment points fix the gauge (see the module docstring); indices are 0-based
    cable indices. ``base_origin``: the base point at A's origin; ``base_x_axis``: the base
    point toward which A's x axis points (horizontally, when A's z is up); ``platform_origin``:
    the platform point at B's origin; ``base_plane``, ``platform_x_axis``, ``platform_plane``:
    the points that fix A's tilt and B's rotation where no sensor does. The default is the
    project's convention (a1, a3, b1; then a5, b3, b5). Every other parameter is free
    (:meth:`free`: 40 for the paper's robot, its 36 identifiable geometric quantities and the
    inclinometers' biases and scales, which the data identify too)."""

    base_origin: int = 0
    base_x_axis: int = 2
    platform_origin: int = 0
    base_plane: int = 4
    platform_x_axis: int = 2
    platform_plane: int = 4

    def __post_init__(self) -> None:
        for name in _FIELDS:
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 0:
                raise GeometryError(f"{name} must be a cable index 0..m-1, got {value!r}")
        if self.base_origin == self.base_x_axis:
            raise GeometryError("base_origin and base_x_axis must be different base points")

    def check(self, n_cables: int, layout: Layout | None = None) -> None:
        """Raise :class:`GeometryError` unless the convention's points exist on an ``n_cables``
        robot and, for ``layout``'s free gauge, define the frames (distinct points)."""
        for name in _FIELDS:
            if getattr(self, name) >= n_cables:
                raise GeometryError(f"{name} must be a cable index 0..{n_cables - 1}, got {getattr(self, name)}")
        free = () if layout is None else layout.free_gauge
        if set(free) & set(GAUGE_DIRECTIONS[7:9]) and self.base_plane in (self.base_origin, self.base_x_axis):
            raise GeometryError("base_plane must be a third base point (not base_origin or base_x_axis)")
        if GAUGE_DIRECTIONS[10] in free and self.platform_x_axis == self.platform_origin:
            raise GeometryError("platform_x_axis and platform_origin must be different platform points")
        if GAUGE_DIRECTIONS[9] in free and self.platform_plane in (self.platform_origin, self.platform_x_axis):
            raise GeometryError(
                "platform_plane must be a third platform point (not platform_origin or platform_x_axis)"
            )

    def _coordinates(self, direction: str) -> tuple[str, int, int]:
        """The coordinate (frame 'a' or 'b', point, axis) that fixes a gauge direction."""
        k = GAUGE_DIRECTIONS.index(direction)
        return (
            ("a", self.base_origin, 0),
            ("a", self.base_origin, 1),
            ("a", self.base_origin, 2),
            ("a", self.base_x_axis, 1),
            ("b", self.platform_origin, 0),
            ("b", self.platform_origin, 1),
            ("b", self.platform_origin, 2),
            ("a", self.base_plane, 2),  # A tilted about x moves a_p's z
            ("a", self.base_x_axis, 2),  # ... about y, a_x's z
            ("b", self.platform_plane, 2),  # B turned about x moves b_p's z
            ("b", self.platform_x_axis, 2),  # ... about y, b_x's z
            ("b", self.platform_x_axis, 1),  # ... about z, b_x's y
        )[k]

    def fixed(self, layout: Layout = SIX_CABLES) -> np.ndarray:
        """Indices (into ``layout``'s vector) of the parameters this convention holds fixed:
        one per free gauge direction of ``layout``'s sensors (7 with two inclinometers).
        Computed once per convention and layout (both frozen): a read-only array."""
        return _indices(self, layout)[0]

    def free(self, layout: Layout = SIX_CABLES) -> np.ndarray:
        """Indices of the parameters identified under this convention: every one but the
        fixed (40 for the paper's robot: 36 geometric quantities and bias1 bias2 scale1 scale2).
        Computed once per convention and layout (the loop asks at every rest pose): a
        read-only array."""
        return _indices(self, layout)[1]

    @property
    def fixed_indices(self) -> np.ndarray:
        """:meth:`fixed` of the paper's 47-vector."""
        return self.fixed(SIX_CABLES)

    @property
    def free_indices(self) -> np.ndarray:
        """:meth:`free` of the paper's 47-vector (40)."""
        return self.free(SIX_CABLES)

    def fixed_names_of(self, layout: Layout) -> list[str]:
        return [layout.names[i] for i in self.fixed(layout)]

    @property
    def fixed_names(self) -> list[str]:
        """:meth:`fixed_names_of` the paper's 47-vector."""
        return self.fixed_names_of(SIX_CABLES)

    def describe(self, layout: Layout = SIX_CABLES) -> str:
        """The convention in words, for ``layout``'s sensors."""
        o, x, b = self.base_origin + 1, self.base_x_axis + 1, self.platform_origin + 1
        free = set(layout.free_gauge)
        if free & set(GAUGE_DIRECTIONS[7:9]):
            p = self.base_plane + 1
            base = f"origin at a{o}, x axis toward a{x}, a{p} in the xy plane"
        else:
            up = "z along the swivel axes" if _axes_level(layout) else "z up"
            base = f"origin at a{o}, x axis toward a{x} (a{x}.y = 0), {up}"
        platform = f"b{b} at the origin of B"
        if GAUGE_DIRECTIONS[10] in free:
            platform += f", x axis toward b{self.platform_x_axis + 1}, b{self.platform_plane + 1} in the xy plane"
        elif GAUGE_DIRECTIONS[9] in free:
            platform += f", b{self.platform_plane + 1} in the xy plane"
        return f"{base}; {platform}"


def _axes_level(layout: Layout) -> bool:
    """Whether the swivel axes alone fix A's tilt (pulleys, no other sensor pinning it)."""
    return layout.pulleys and not any(set(A_TILT) <= s.fixes() for s in layout.sensors.others)


def _frame(x_toward: np.ndarray, in_plane: np.ndarray, what: str) -> np.ndarray:
    """The rotation (3, 3; its columns the new axes) whose x axis points along ``x_toward``
    and whose xy plane holds ``in_plane``, its z axis the normal nearer the old z (a frame
    near the one given: the platform stays right side up)."""
    norm = np.linalg.norm(x_toward)
    if norm < 1e-6:
        raise GeometryError(f"{what}: the x axis point is {norm:.2e} m from the origin point")
    x = x_toward / norm
    z = np.cross(x, in_plane)
    if np.linalg.norm(z) < 1e-6:
        raise GeometryError(f"{what}: the plane point lies on the x axis")
    z *= np.sign(z[2]) if z[2] != 0 else 1.0
    z /= np.linalg.norm(z)
    return np.column_stack([x, np.cross(z, x), z])


def _base_rotation(geometry: Geometry, convention: FrameConvention, free: set) -> np.ndarray:
    shift = geometry.base[convention.base_origin]
    toward = geometry.base[convention.base_x_axis] - shift
    if free & set(GAUGE_DIRECTIONS[7:9]):  # A's tilt is free: the plane of three points
        plane = geometry.base[convention.base_plane] - shift
        return _frame(toward, plane, f"base points a{convention.base_origin + 1}, a{convention.base_x_axis + 1}")
    horizontal = np.hypot(toward[0], toward[1])
    if horizontal < 1e-6:
        raise GeometryError(
            f"base points a{convention.base_origin + 1} and a{convention.base_x_axis + 1} are "
            f"{horizontal:.2e} m apart horizontally: they cannot define the x axis"
        )
    return rot_z(np.arctan2(toward[1], toward[0]))


def _platform_rotation(geometry: Geometry, convention: FrameConvention, free: set) -> np.ndarray | None:
    shift = geometry.platform[convention.platform_origin]
    plane = geometry.platform[convention.platform_plane] - shift
    if GAUGE_DIRECTIONS[10] in free:  # B's rotation is free: the plane of three points
        toward = geometry.platform[convention.platform_x_axis] - shift
        return _frame(toward, plane, f"platform points b{convention.platform_origin + 1}")
    if GAUGE_DIRECTIONS[9] in free:  # turned about its x axis only: b_p into the xy plane (the nearer turn)
        angle = np.arctan2(plane[2], plane[1])
        return rot_x(angle if abs(angle) <= np.pi / 2 else angle - np.copysign(np.pi, angle))
    return None


def to_convention(geometry: Geometry, convention: FrameConvention = FrameConvention()) -> Geometry:
    """Express ``geometry`` in ``convention``.

    Only the frame changes of the free gauge are used, which are exactly those that leave
    every reading unchanged: with ``shift`` = the origin point a_o, ``R_A`` the rotation of A
    (about the vertical, putting the x point on +x; or, with A's tilt free, onto the plane of
    the three points), ``platform_shift`` = b_o and ``R_B`` B's rotation where free, the new
    points are ``a' = R_A^T (a - shift)``, ``b' = R_B^T (b - platform_shift)`` (pulley axes
    ``e' = R_A^T e``), and a pose (p, R) becomes ``p' = R_A^T (p + R platform_shift - shift)``,
    ``R' = R_A^T R R_B``; each sensor's own parameters as it says
    (:meth:`~.sensors.Sensor.reframed`: a registration moves with A, a swivel encoder's
    reference turns with A's x axis).
    """
    layout = geometry.layout
    convention.check(geometry.n_cables, layout)
    free = set(layout.free_gauge)
    shift = geometry.base[convention.base_origin].copy()
    rotation = _base_rotation(geometry, convention, free)
    base = (geometry.base - shift) @ rotation  # row-vector form of R_A^T (a - shift)
    base[convention.base_origin] = 0.0
    base[convention.base_x_axis, 1] = 0.0
    if free & set(GAUGE_DIRECTIONS[7:9]):
        base[convention.base_x_axis, 2] = base[convention.base_plane, 2] = 0.0
    platform_shift = geometry.platform[convention.platform_origin].copy()
    platform = geometry.platform - platform_shift
    turn = _platform_rotation(geometry, convention, free)
    if turn is not None:
        platform = platform @ turn
        platform[convention.platform_plane, 2] = 0.0
        if GAUGE_DIRECTIONS[10] in free:
            platform[convention.platform_x_axis, 1:] = 0.0
    platform[convention.platform_origin] = 0.0
    axes = None if geometry.pulley_axes is None else geometry.pulley_axes @ rotation
    own = tuple(
        sensor.reframed(geometry, values, shift, rotation, platform_shift, turn)
        for sensor, values in zip(geometry.sensors.others, geometry.sensor_values)
    )
    return geometry.replace(base=base, platform=platform, pulley_axes=axes, sensor_values=own)


@lru_cache(maxsize=64)
def _indices(convention: FrameConvention, layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """The fixed and free indices of ``convention`` on ``layout`` (see :meth:`FrameConvention.fixed`
    and :meth:`FrameConvention.free`), read-only so that no caller can change the cached copies."""
    convention.check(layout.n_cables, layout)
    start = {"a": layout.base.start, "b": layout.platform.start}
    coords = [convention._coordinates(d) for d in layout.free_gauge]
    fixed = np.array([start[frame] + 3 * point + axis for frame, point, axis in coords], dtype=int)
    free = np.setdiff1d(np.arange(layout.n_params), fixed)
    fixed.flags.writeable = free.flags.writeable = False
    return fixed, free
