"""A geometry read from a file: a params file holding ``geometry.*`` (what ``replay
--output`` and the node's ``~/save`` write, for node ``cable_calibration`` or ``/**``) or
the truth file beside a simulated bag (``truth:`` with the same names, as
``cable-calibration simulate`` writes it). Used for a simulated robot's true geometry."""

from __future__ import annotations

from pathlib import Path

import yaml

from ..errors import ConfigError, GeometryError
from ..model.geometry import Geometry
from .params_files import read_params_file
from .published import geometry_from_values

REQUIRED = ("geometry.base_attachments", "geometry.platform_attachments", "geometry.cable_offsets")


def read_geometry(path: str | Path) -> Geometry:
    """The geometry ``geometry.*`` of a params file or a simulated bag's truth file
    (:class:`ConfigError` saying what is missing)."""
    path = Path(path)
    try:
        tree = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise ConfigError(f"cannot read geometry file {path}: {err}") from err
    values = tree.get("truth") if isinstance(tree, dict) and isinstance(tree.get("truth"), dict) else None
    if values is None:
        values = read_params_file(path)
    missing = [name for name in REQUIRED if name not in values]  # before the sensors see a partial geometry
    if missing:
        raise ConfigError(f"geometry file {path} has no {missing[0]} (a params file with geometry.*)")
    try:
        return geometry_from_values(values)
    except KeyError as err:
        raise ConfigError(f"geometry file {path} has no {err.args[0]} (a params file with geometry.*)") from err
    except (GeometryError, ValueError) as err:
        raise ConfigError(f"geometry file {path}: {err}") from err
