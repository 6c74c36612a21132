"""A calibration result as the report reads it: the published parameters of one run
(``geometry.*`` and ``calibration.*``, :mod:`cable_calibration.io.published`), from the params
file ``cable-calibration replay --output`` or the node's ``~/save`` writes, or straight from
the values the node publishes."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..errors import GeometryError, ReportError
from ..io.params_files import flatten
from ..io.published import geometry_from_values, geometry_names, std_from_values, std_names
from ..model.geometry import Geometry
from ..model.sensors import SensorSet
from ..model.sensors.cables import Cables

HOW_TO_WRITE = "write one with `cable-calibration replay BAG --output RESULT.yaml` or the node's ~/save"
# What every result holds, whichever sensors measured it: the cables' geometry (base, platform, offsets).
CABLE_NAMES = geometry_names(SensorSet(Cables(), ()))[:-2]  # less the pulley radii and axes (absent from older files)


@dataclass(frozen=True)
class CalibrationResult:
    """``geometry``: the result's geometry (metres, radians; frames of the convention);
    ``std``: its standard deviations in the order of :meth:`Geometry.to_vector`, NaN where not
    available (the nominal's, a parameter the convention fixes is 0); ``values``: every
    published value by its flat name (``calibration.chi2_dof`` ...); ``robot``: the
    ``robot.name`` the file names, if it names one; ``source``: where it came from, for the
    page."""

    geometry: Geometry
    std: np.ndarray
    values: dict[str, Any]
    robot: str | None = None
    source: str = ""

    @property
    def status(self) -> str:
        return str(self.values.get("calibration.status", "unknown"))

    def figure(self, name: str) -> float:
        """A published non-negative figure (``calibration.<name>``), NaN where the file says
        "not available" (-1) or lacks it."""
        value = self.values.get(f"calibration.{name}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0:
            return float("nan")
        return float(value)

    @classmethod
    def from_values(cls, values: dict[str, Any], source: str = "") -> "CalibrationResult":
        """From flat published values (:func:`cable_calibration.io.published.published_values`
        and, optionally, ``robot.name``); :class:`ReportError` if they are not a result."""
        where = source or "the values"
        missing = [n for n in (*CABLE_NAMES, "calibration.status") if n not in values]
        if missing:
            raise ReportError(f"{where} is not a calibration result (no {', '.join(missing)}): {HOW_TO_WRITE}")
        try:
            geometry = geometry_from_values(values)
            needed = [  # of the sensors the values show; the radii: robots with pulleys
                n for n in std_names(geometry.sensors) if n != "calibration.std.pulley_radii" or geometry.has_pulleys
            ]
            std = (
                std_from_values(values, geometry)
                if all(n in values for n in needed)
                else np.full(geometry.to_vector().size, np.nan)
            )
        except (GeometryError, ValueError, TypeError) as err:
            raise ReportError(f"{where} holds a malformed geometry: {err}") from err
        if std.shape != geometry.to_vector().shape:
            raise ReportError(
                f"{where}: calibration.std.* hold {std.size} values for a geometry of {geometry.to_vector().size}"
            )
        robot = values.get("robot.name")
        return cls(geometry, std, dict(values), str(robot) if robot is not None else None, source)


def read_result(path: str | Path) -> CalibrationResult:
    """The result in the ROS params file ``path`` (any one node's entry: ``/cable_calibration``
    from replay, ``/robot7/cable_calibration`` from a namespaced node's ``~/save``).
    :class:`ReportError` for a missing or unreadable file, malformed YAML, or a file that holds
    no calibration result."""
    path = Path(path)
    try:
        tree = yaml.safe_load(path.read_text())
    except OSError as err:
        raise ReportError(f"cannot read the result file {path}: {err.strerror or err}") from err
    except UnicodeDecodeError as err:
        raise ReportError(f"the result file {path} is not text: {err}") from err
    except yaml.YAMLError as err:
        raise ReportError(f"the result file {path} is not valid YAML: {err}") from err
    entries = tree if isinstance(tree, dict) else {}
    found = [
        flatten(entry["ros__parameters"])
        for entry in entries.values()
        if isinstance(entry, dict) and isinstance(entry.get("ros__parameters"), dict)
    ]
    found = [flat for flat in found if "geometry.base_attachments" in flat]
    if len(found) != 1:
        what = (
            "no node entry with geometry.* parameters"
            if not found
            else f"{len(found)} node entries with geometry.* parameters"
        )
        raise ReportError(f"{path} is not a calibration result ({what}): {HOW_TO_WRITE}")
    return CalibrationResult.from_values(found[0], source=str(path))
