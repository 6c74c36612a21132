"""PLAN.yaml: a planned calibration campaign as a file a controller can read.

Layout (metres, radians; frame A, the base frame, named by ``frame``)::

    robot: paper_robot
    frame: cable_base
    planned_at: nominal                      # or the result file the plan was made at
    criterion: i_optimal
    poses:                                   # in the order of the tour
      - {position: [x, y, z], orientation: [x, y, z, w]}
    predicted:                               # what the plan leaves, at the planning geometry
      position_error: ...                    # m, RMS platform position error over the workspace
      rotation_error: ...                    # rad, RMS platform rotation error
      combined_error: ...                    # m, sqrt(position^2 + (L rotation)^2), L the platform's radius
      log_det: ...                           # of the information (D-optimality)
      std: {a2.x: ..., ...}                  # predicted standard deviations of the free parameters
    compared:                                # the same figures of the other designs of N
      - {design: random, position_error: ..., rotation_error: ..., combined_error: ..., log_det: ...,
         worst_position_error: ...}
    ensemble: {geometries: 4, spread: 0.4, candidates: 2000}

Each pose is the pose of frame B in frame A: ``position`` the position of B's origin,
``orientation`` the rotation from B to A as a unit quaternion (x, y, z, w; w >= 0).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from ..errors import ConfigError
from .atomic import atomic_write


def _figures(error) -> dict[str, float]:
    return {
        "position_error": float(error.position),
        "rotation_error": float(error.rotation),
        "combined_error": float(error.combined),
        "log_det": float(error.log_det),
    }


def plan_tree(campaign, names: tuple[str, ...], about: dict[str, Any]) -> dict[str, Any]:
    """The file's content of ``campaign`` (a :class:`~cable_calibration.planning.campaign.Campaign`),
    the free parameters named from ``names`` (the geometry's layout), ``about`` the plan's
    context (``robot``, ``frame``, ``planned_at``, ``criterion``, ``ensemble``)."""
    quaternions = Rotation.from_matrix(campaign.rotation).as_quat(canonical=True)
    poses = [
        {"position": [float(v) for v in p], "orientation": [float(v) for v in q]}
        for p, q in zip(campaign.position, quaternions)
    ]
    predicted = campaign.predicted
    std = {names[i]: float(s) for i, s in zip(campaign.free, predicted.std)}
    compared = [
        {"design": d.name, **_figures(d.at_geometry), "worst_position_error": float(d.worst.position)}
        for d in campaign.designs[1:]
    ]
    tree = {key: about[key] for key in ("robot", "frame", "planned_at", "criterion")}
    tree.update(
        poses=poses,
        predicted={**_figures(predicted), "std": std},
        compared=compared,
        ensemble=about["ensemble"],
        travel=float(campaign.travel),
    )
    return tree


def write_plan(path: str | Path, tree: dict[str, Any]) -> None:
    """Write a plan's content (:func:`plan_tree`) as YAML, atomically."""
    header = (
        "# A planned calibration campaign (cable-calibration plan): rest poses of frame B in frame A\n"
        "# (position of B's origin, m; orientation B -> A as a quaternion x y z w), in the order of the\n"
        "# tour, and what they are predicted to leave (m, rad). See docs/guidance.md.\n"
    )
    atomic_write(path, header + yaml.safe_dump(tree, sort_keys=False, default_flow_style=None, width=110))


def read_plan(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """The poses of a plan file: positions (N, 3), metres, and rotations (N, 3, 3), B to A.
    Raises :class:`ConfigError` for a file that is no plan."""
    path = Path(path)
    try:
        tree = yaml.safe_load(path.read_text())
        poses = tree["poses"]
        position = np.array([p["position"] for p in poses], dtype=float).reshape(-1, 3)
        quaternion = np.array([p["orientation"] for p in poses], dtype=float).reshape(-1, 4)
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as err:
        raise ConfigError(f"{path} is not a plan file: {err}") from err
    return position, Rotation.from_quat(quaternion).as_matrix()
