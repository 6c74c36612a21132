"""Robot geometry: the packed parameter vector of the configured sensors, and the geometry's
named quantities.

Units are metres and radians throughout. ``base`` holds the base attachment points a_i in
the base frame A; ``platform`` holds the platform attachment points b_i in the platform frame
B; ``offsets`` are the encoder offsets rho_i (true length = reading + rho_i); with swivelling
pulleys ``pulley_radii`` and ``pulley_axes``. Those are the cables' parameters. Every other
sensor's own parameters (the inclinometers' gamma, zero biases and scale factors, ...) are
held per sensor, in the order of the geometry's :class:`~.sensors.SensorSet`, and read and
written through the sensor's module (:func:`.sensors.inclinometers.errors_of`).

The packed vector (:class:`Layout`) is the parameter blocks of the sensors
(:class:`~.sensors.ParameterBlock`): the cables' points and offsets first, then each other
sensor's in the table's order, then the cables' pulley radii. For the paper's robot (six
cables, two inclinometers) it is the 47-vector it always was: a1.x a1.y a1.z ... a6.z (0-17,
:data:`BASE_SLICE`), b1.x ... b6.z (18-35, :data:`PLATFORM_SLICE`), rho1 ... rho6 (36-41,
:data:`OFFSET_SLICE`), gamma (42, :data:`GAMMA_INDEX`), bias1 bias2 (43-44,
:data:`BIAS_SLICE`), scale1 scale2 (45-46, :data:`SCALE_SLICE`). The first 43 are the
vector of the earlier format (:data:`N_PARAMS_V1`, without the inclinometer errors).

The frame convention (:class:`FrameConvention`, :func:`to_convention`) is in :mod:`.convention`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..errors import GeometryError
from .sensors import ParameterBlock, Sensor, SensorSet, default_sensors, sensors_of_structure
from .sensors.cables import MIN_CABLES

N_CABLES = 6  # the paper's robot; a geometry may have any number m >= 6 (:class:`Layout`)
AXES = ("x", "y", "z")
DEFAULT_PULLEY_AXIS = (0.0, 0.0, 1.0)  # frame A; irrelevant for a point anchor (radius 0)


@dataclass(frozen=True)
class Layout:
    """Where each quantity sits in the packed vector of a sensor set's geometry: the blocks
    of its sensors (see the module docstring), for the set's ``structure``
    (:attr:`~.sensors.SensorSet.structure`: the settings do not enter). The pulley axes are
    not in the vector: they are held at their nominal directions (see
    :mod:`cable_calibration.estimation.identifiability`)."""

    structure: tuple

    @cached_property
    def sensors(self) -> SensorSet:
        """The sensors of this structure (default settings): what the blocks come from."""
        return sensors_of_structure(self.structure)

    @cached_property
    def blocks(self) -> tuple[ParameterBlock, ...]:
        """The blocks in the vector's order: the cables' leading blocks, every other sensor's,
        then the cables' tail (the pulley radii)."""
        cables = self.sensors.cables.blocks()
        others = tuple(b for s in self.sensors.others for b in s.blocks())
        return tuple(b for b in cables if not b.tail) + others + tuple(b for b in cables if b.tail)

    @cached_property
    def _slices(self) -> dict[str, slice]:
        out, at = {}, 0
        for b in self.blocks:
            out[b.name] = slice(at, at + b.size)
            at += b.size
        return out

    def slice(self, name: str) -> slice | None:
        """The entries of block ``name`` (None if the layout has no such block)."""
        return self._slices.get(name)

    @cached_property
    def sensor_spans(self) -> tuple[slice, ...]:
        """Each non-cable sensor's own parameters (its blocks, contiguous), in set order."""
        out = []
        for s in self.sensors.others:
            names = [b.name for b in s.blocks()]
            out.append(slice(self._slices[names[0]].start, self._slices[names[-1]].stop))
        return tuple(out)

    @property
    def n_cables(self) -> int:
        return self.sensors.cables.n_cables

    @property
    def pulleys(self) -> bool:
        return self.sensors.cables.pulleys

    @property
    def base(self) -> slice:  # a_i, metres, frame A
        return self._slices["base_attachments"]

    @property
    def platform(self) -> slice:  # b_i, metres, frame B
        return self._slices["platform_attachments"]

    @property
    def offsets(self) -> slice:  # rho_i, metres
        return self._slices["cable_offsets"]

    @property
    def lengths(self) -> slice:  # coordinates and offsets (metres)
        return slice(0, 7 * self.n_cables)

    @property
    def radii(self) -> slice | None:  # pulley radii, metres (None: point anchors)
        return self._slices.get("pulley_radii")

    @cached_property
    def n_params(self) -> int:
        return sum(b.size for b in self.blocks)

    @cached_property
    def names(self) -> tuple[str, ...]:
        return tuple(label for b in self.blocks for label in b.labels)

    @cached_property
    def units(self) -> tuple[str, ...]:
        """Each entry's unit (``m``, ``rad``, ``""``)."""
        return tuple(u for b in self.blocks for u in b.units)

    @cached_property
    def shown(self) -> tuple[tuple[float, str], ...]:
        """How each entry is shown to a person: (factor, unit)."""
        return tuple(b.shown for b in self.blocks for _ in b.labels)

    @cached_property
    def length_indices(self) -> np.ndarray:
        """Every parameter that is a length (metres): coordinates, offsets, pulley radii."""
        return np.flatnonzero(np.array(self.units) == "m")

    @cached_property
    def deviation_indices(self) -> np.ndarray:
        """The lengths judged against the nominal (``acceptance.max_deviation``): every one but
        a registration's (:attr:`~.sensors.ParameterBlock.registration`)."""
        judged = [u == "m" and not b.registration for b in self.blocks for u in b.units]
        return np.flatnonzero(judged)

    @property
    def free_gauge(self) -> tuple[str, ...]:
        """The gauge directions no sensor of the set pins (see :mod:`.convention`)."""
        return self.sensors.free_gauge


@functools.lru_cache(maxsize=32)
def _layout(structure: tuple) -> Layout:
    return Layout(structure)


def layout_of(sensors: SensorSet | int = N_CABLES, pulleys: bool = False) -> Layout:
    """The (shared) :class:`Layout` of a geometry measured by ``sensors``, or, given a number
    of cables, of that many cables (``pulleys``: with radii) and two inclinometers."""
    if not isinstance(sensors, SensorSet):
        sensors = default_sensors(int(sensors), bool(pulleys))
    return _layout(sensors.structure)


SIX_CABLES = layout_of()
PARAM_NAMES: tuple[str, ...] = SIX_CABLES.names
N_PARAMS = SIX_CABLES.n_params  # 47
BASE_SLICE = SIX_CABLES.base  # a_i, metres, frame A
PLATFORM_SLICE = SIX_CABLES.platform  # b_i, metres, frame B
OFFSET_SLICE = SIX_CABLES.offsets  # rho_i, metres
LENGTH_SLICE = SIX_CABLES.lengths  # every parameter that is a length (metres)
GAMMA_INDEX = SIX_CABLES.slice("inclinometer_gamma").start  # gamma, rad
BIAS_SLICE = SIX_CABLES.slice("inclinometer_bias")  # inclinometer zero bias, rad
SCALE_SLICE = SIX_CABLES.slice("inclinometer_scale")  # inclinometer scale factor (1 = none)
INCLINOMETER_ERROR_SLICE = slice(BIAS_SLICE.start, SCALE_SLICE.stop)  # bias1 bias2 scale1 scale2
N_PARAMS_V1 = GAMMA_INDEX + 1  # 43: the vector before the inclinometer errors (old state files)
assert N_PARAMS == 47 and N_PARAMS == SCALE_SLICE.stop


def _checked_array(name: str, value, shape: tuple, m: int) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape != shape:
        raise GeometryError(f"{name} must have shape {shape} for {m} cables, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise GeometryError(f"{name} holds NaN or infinite values")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Geometry:
    """The quantities of an m-cable robot and of the sensors it is measured by (metres,
    radians), optionally with swivelling pulleys.

    ``pulley_radii`` (m,) metres (0: a point anchor) and ``pulley_axes`` (m, 3) unit vectors
    in frame A (the direction in which cable i runs along its swivel axis as it reaches the
    pulley; :mod:`.kinematics` gives the length model). ``None`` for both: every cable
    leaves a point anchor a_i, the paper's model. ``sensors``: the configured sensors (None:
    the cables and two inclinometers, :func:`~.sensors.default_sensors`; the cables'
    structure follows the points and radii given); ``sensor_values``: each non-cable
    sensor's own parameters, in the set's order (None: their nominal values, from their
    settings: no inclinometer error).
    """

    base: np.ndarray  # (m, 3) a_i in frame A
    platform: np.ndarray  # (m, 3) b_i in frame B
    offsets: np.ndarray | None = None  # (m,) rho_i; None: zeros
    pulley_radii: np.ndarray | None = None  # (m,) metres
    pulley_axes: np.ndarray | None = None  # (m, 3) unit, frame A
    sensors: SensorSet | None = None
    sensor_values: tuple[np.ndarray, ...] | None = None

    def __post_init__(self) -> None:
        base = np.array(self.base, dtype=float)
        if base.ndim != 2 or base.shape[1] != 3 or base.shape[0] < MIN_CABLES:
            raise GeometryError(f"base must have shape (m, 3) with m >= {MIN_CABLES} cables, got {base.shape}")
        m = base.shape[0]
        base = _checked_array("base", base, (m, 3), m)
        platform = _checked_array("platform", self.platform, (m, 3), m)
        offsets = _checked_array("offsets", np.zeros(m) if self.offsets is None else self.offsets, (m,), m)
        radii = axes = None
        if self.pulley_radii is not None or self.pulley_axes is not None:
            radii = _checked_array(
                "pulley_radii", np.zeros(m) if self.pulley_radii is None else self.pulley_radii, (m,), m
            )
            axes = np.tile(DEFAULT_PULLEY_AXIS, (m, 1)) if self.pulley_axes is None else self.pulley_axes
            axes = _checked_array("pulley_axes", axes, (m, 3), m)
            _check_pulleys(radii, axes)
        sensors = default_sensors(m, radii is not None) if self.sensors is None else self.sensors
        sensors = sensors.with_cables(m, radii is not None)
        values = self._checked_sensor_values(sensors)
        object.__setattr__(self, "base", base)
        object.__setattr__(self, "platform", platform)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "pulley_radii", radii)
        object.__setattr__(self, "pulley_axes", axes)
        object.__setattr__(self, "sensors", sensors)
        object.__setattr__(self, "sensor_values", values)

    def _checked_sensor_values(self, sensors: SensorSet) -> tuple[np.ndarray, ...]:
        given = self.sensor_values
        if given is None:
            given = tuple(s.nominal_values() for s in sensors.others)
        if len(given) != len(sensors.others):
            raise GeometryError(f"{len(sensors.others)} sensors' parameters expected, got {len(given)}")
        out = []
        for sensor, value, span in zip(sensors.others, given, layout_of(sensors).sensor_spans):
            arr = np.array(value, dtype=float)
            size = span.stop - span.start
            if arr.shape != (size,):
                raise GeometryError(f"the {sensor.kind}' parameters must have shape ({size},), got {arr.shape}")
            if not all(map(math.isfinite, arr.tolist())):  # (a few entries: Python is faster than numpy)
                names = ", ".join(b.name for b in sensor.blocks())
                raise GeometryError(f"the {sensor.kind}' parameters ({names}) hold NaN or infinite values")
            sensor.check_values(arr)
            arr.setflags(write=False)
            out.append(arr)
        return tuple(out)

    @property
    def n_cables(self) -> int:
        return self.base.shape[0]

    @property
    def has_pulleys(self) -> bool:
        """Whether the model has swivelling pulleys (radii in the vector), even of radius 0."""
        return self.pulley_radii is not None

    @property
    def layout(self) -> Layout:
        return layout_of(self.sensors)

    def to_vector(self) -> np.ndarray:
        """Pack into the vector of :attr:`layout` (47 entries for the paper's robot)."""
        parts = [self.base.ravel(), self.platform.ravel(), self.offsets, *self.sensor_values]
        if self.pulley_radii is not None:
            parts.append(self.pulley_radii)
        return np.concatenate(parts)

    def with_vector(self, vec: np.ndarray) -> "Geometry":
        """This geometry with the values of ``vec`` (in :attr:`layout`); the pulley axes
        (not in the vector) and the sensors' settings are kept."""
        return Geometry.from_vector(vec, self.layout, self.pulley_axes, self.sensors)

    @classmethod
    def from_vector(
        cls,
        vec: np.ndarray,
        layout: Layout = SIX_CABLES,
        pulley_axes: np.ndarray | None = None,
        sensors: SensorSet | None = None,
    ) -> "Geometry":
        """Unpack a vector in ``layout`` (default: the paper's 47-vector, :data:`PARAM_NAMES`);
        with pulleys, their axes are ``pulley_axes`` (default :data:`DEFAULT_PULLEY_AXIS`;
        :meth:`with_vector` keeps a geometry's own). ``sensors``: the configured sensors of
        that layout (default: its structure with the default settings)."""
        vec = np.asarray(vec, dtype=float)
        if vec.shape != (layout.n_params,):
            raise GeometryError(
                f"a geometry vector of {layout.n_cables} cables has {layout.n_params} entries, got shape {vec.shape}"
            )
        m = layout.n_cables
        radii = layout.radii
        return cls(
            vec[layout.base].reshape(m, 3),
            vec[layout.platform].reshape(m, 3),
            vec[layout.offsets],
            None if radii is None else vec[radii],
            None if radii is None else pulley_axes,
            layout.sensors if sensors is None else sensors,
            tuple(vec[span] for span in layout.sensor_spans),
        )

    def replace(self, **changes) -> "Geometry":
        """A copy with some fields changed."""
        fields = {
            "base": self.base,
            "platform": self.platform,
            "offsets": self.offsets,
            "pulley_radii": self.pulley_radii,
            "pulley_axes": self.pulley_axes,
            "sensors": self.sensors,
            "sensor_values": self.sensor_values,
        }
        fields.update(changes)
        return Geometry(**fields)

    def as_dict(self) -> dict[str, float]:
        """Named values, for printing and files."""
        return dict(zip(self.layout.names, self.to_vector().tolist()))

    # --- the sensors' own parameters ---------------------------------------------------
    def sensor_and_values(self, kind: str) -> tuple[Sensor, np.ndarray]:
        """The sensor of ``kind`` and its own parameters; :class:`GeometryError` without one."""
        for sensor, values in zip(self.sensors.others, self.sensor_values):
            if sensor.kind == kind:
                return sensor, values
        raise GeometryError(f"this geometry has no {kind} (its sensors: {self.sensors.describe()})")

    def with_sensor_values(self, kind: str, values: np.ndarray) -> "Geometry":
        """This geometry with the own parameters of its sensor of ``kind`` replaced."""
        self.sensor_and_values(kind)
        new = tuple(values if s.kind == kind else v for s, v in zip(self.sensors.others, self.sensor_values))
        return self.replace(sensor_values=new)

    def with_sensors(self, sensors: SensorSet) -> "Geometry":
        """This geometry measured by other ``sensors`` (of the same cables): each parameter
        the two sets share (by name) keeps its value, the others take the new sensors'
        nominal values."""
        mine = dict(zip(self.layout.names, self.to_vector()))
        values = []
        for sensor in sensors.others:
            nominal = sensor.nominal_values()
            labels = [label for b in sensor.blocks() for label in b.labels]
            values.append(np.array([mine.get(label, v) for label, v in zip(labels, nominal)]))
        return self.replace(sensors=sensors, sensor_values=tuple(values))


def _check_pulleys(radii: np.ndarray, axes: np.ndarray) -> None:
    if np.any(radii < 0):
        raise GeometryError(f"pulley_radii must be >= 0 m (0 = a point anchor), got {radii.tolist()}")
    norms = np.linalg.norm(axes, axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-6):
        bad = np.flatnonzero(np.abs(norms - 1.0) > 1e-6) + 1
        raise GeometryError(
            f"pulley_axes must be unit vectors: cables {bad.tolist()} have norms {norms[bad - 1].round(6).tolist()}"
        )


from .convention import FrameConvention, to_convention  # noqa: E402  (the convention works on geometries)

__all__ = [
    "AXES",
    "DEFAULT_PULLEY_AXIS",
    "FrameConvention",
    "Geometry",
    "Layout",
    "N_CABLES",
    "N_PARAMS",
    "PARAM_NAMES",
    "SIX_CABLES",
    "layout_of",
    "to_convention",
]
