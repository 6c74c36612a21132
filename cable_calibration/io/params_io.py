"""The published geometry as ROS parameters, and params files in ``ros2 param dump``'s layout.

Names and layouts (metres, radians; frames of the convention):
``geometry.base_attachments`` (18: x1 y1 z1 ... x6 y6 z6, frame A),
``geometry.platform_attachments`` (18, frame B), ``geometry.cable_offsets`` (6),
``geometry.inclinometer_gamma``; and ``calibration.*``: status, residual RMS, chi-square per
degree of freedom, poses used, condition number, last update stamp, and the standard
deviations of every geometry value under ``calibration.std.*`` in the same layouts.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .settings import NODE_NAME
from ..model.geometry import Geometry

GEOMETRY_NAMES = (
    "geometry.base_attachments",
    "geometry.platform_attachments",
    "geometry.cable_offsets",
    "geometry.inclinometer_gamma",
)


def geometry_values(geometry: Geometry, prefix: str = "geometry.") -> dict[str, Any]:
    return {
        f"{prefix}base_attachments": geometry.base.ravel().tolist(),
        f"{prefix}platform_attachments": geometry.platform.ravel().tolist(),
        f"{prefix}cable_offsets": geometry.offsets.tolist(),
        f"{prefix}inclinometer_gamma": float(geometry.gamma),
    }


def geometry_from_values(values: dict[str, Any], prefix: str = "geometry.") -> Geometry:
    return Geometry(
        np.reshape(values[f"{prefix}base_attachments"], (6, 3)),
        np.reshape(values[f"{prefix}platform_attachments"], (6, 3)),
        values[f"{prefix}cable_offsets"],
        values[f"{prefix}inclinometer_gamma"],
    )


def _finite(x: float) -> float:
    """ROS parameters carry NaN, but YAML readers and controllers prefer a plain number:
    -1.0 means "not available" for these non-negative figures."""
    return float(x) if np.isfinite(x) else -1.0


def published_values(state, message: str = "") -> dict[str, Any]:
    """Every published parameter for a :class:`calibrator.CalibrationState`."""
    std = np.where(np.isfinite(state.std), state.std, -1.0)
    values = geometry_values(state.geometry)
    values.update(
        {
            "calibration.status": state.status,
            "calibration.message": message,
            "calibration.residual_rms_cable": _finite(state.residual_rms_cable),
            "calibration.residual_rms_tilt": _finite(state.residual_rms_tilt),
            "calibration.nominal_residual_rms_cable": _finite(state.nominal_rms_cable),
            "calibration.nominal_residual_rms_tilt": _finite(state.nominal_rms_tilt),
            "calibration.chi2_dof": _finite(state.chi2_dof),
            "calibration.poses_used": int(state.poses_used),
            "calibration.condition_number": _finite(state.condition_number),
            "calibration.last_update_stamp": float(state.updated_at),
            "calibration.updates": int(state.updates),
            "calibration.std.base_attachments": std[0:18].tolist(),
            "calibration.std.platform_attachments": std[18:36].tolist(),
            "calibration.std.cable_offsets": std[36:42].tolist(),
            "calibration.std.inclinometer_gamma": float(std[42]),
        }
    )
    return values


def nest(flat: dict[str, Any]) -> dict[str, Any]:
    """Dotted names back to nested maps, as ``ros2 param dump`` prints them."""
    tree: dict[str, Any] = {}
    for name, value in sorted(flat.items()):
        node = tree
        *parents, leaf = name.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return tree


def atomic_write(path: str | Path, text: str) -> None:
    """Write a file so that readers see the old or the new content, never a part."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_params_file(path: str | Path, flat: dict[str, Any], node_name: str = NODE_NAME, header: str = "") -> None:
    """A ROS params file for ``node_name`` holding ``flat`` (dotted names)."""
    text = yaml.safe_dump({f"/{node_name}": {"ros__parameters": nest(flat)}}, sort_keys=False, default_flow_style=None, width=100)
    comment = "".join(f"# {line}\n" for line in header.splitlines())
    atomic_write(path, comment + text)
