"""The sensors: one module per kind (:mod:`.cables`, :mod:`.inclinometers`), the contract they
fulfil (:mod:`.contract`), the set a robot is configured with (:mod:`.sensor_set`) and the
one table of kinds (:mod:`.table`). See ``docs/sensors.md``."""

from .contract import GAUGE_DIRECTIONS, ChangeGroup, NoiseGroup, ParameterBlock, PosesAt, Sensor, Stream
from .sensor_set import SensorSet
from .table import KINDS, default_sensors, sensors_of_structure

__all__ = [
    "GAUGE_DIRECTIONS",
    "KINDS",
    "ChangeGroup",
    "NoiseGroup",
    "ParameterBlock",
    "PosesAt",
    "Sensor",
    "SensorSet",
    "Stream",
    "default_sensors",
    "sensors_of_structure",
]
