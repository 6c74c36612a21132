"""The one table of sensor kinds: every kind the engine knows, in the order their readings
and parameters come in a rest pose and in the packed vector (after the cables', which frame
them: their points and offsets first, their pulley radii last). A new kind is one module of
this package and one entry here (``docs/sensors.md``)."""

from __future__ import annotations

from .cables import Cables
from .contract import Sensor
from .inclinometers import Inclinometers
from .mocap import Mocap
from .sensor_set import SensorSet
from .swivels import SwivelEncoders
from .tracker import Tracker

KINDS: tuple[type[Sensor], ...] = (Cables, Inclinometers, SwivelEncoders, Tracker, Mocap)
BY_KIND: dict[str, type[Sensor]] = {k.kind: k for k in KINDS}


def default_sensors(n_cables: int = 6, pulleys: bool = False) -> SensorSet:
    """The sensors of a geometry built without any: its cables and two inclinometers, every
    setting at its default (the paper's sensor set)."""
    return _DEFAULTS.with_cables(n_cables, pulleys)


def sensors_of_structure(structure: tuple) -> SensorSet:
    """The sensor set of that structure (:attr:`SensorSet.structure`), default settings."""
    sensors = [BY_KIND[kind].of_structure(s) for kind, s in structure]
    return SensorSet(sensors[0], tuple(sensors[1:]))


def ordered(others) -> tuple[Sensor, ...]:
    """Sensors of kinds other than the cables, in the table's order."""
    rank = {k.kind: i for i, k in enumerate(KINDS)}
    return tuple(sorted(others, key=lambda s: rank[s.kind]))


_DEFAULTS = SensorSet(Cables(), (Inclinometers(),))
