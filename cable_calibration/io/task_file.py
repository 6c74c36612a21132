"""A controller's task as a YAML file: target poses of the platform, each held for a dwell.

Layout (metres, seconds; poses of frame B in frame A, as ``geometry_msgs/Pose``: the
position of B's origin, the orientation the rotation from B to A as a quaternion x y z w)::

    task:
      frame_id: cable_base      # frame A's TF name (markers.frame_id)
      dwell_s: 2.0              # the default dwell at each target
      loop: true                # start over after the last target
      targets:
        - {position: [0.42, 0.35, -0.80], orientation_xyzw: [0.0, 0.0, -0.5, 0.866]}
        - {position: [0.30, 0.41, -0.75], orientation_xyzw: [0.1, 0.0, -0.5, 0.86], dwell_s: 3.0}
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from ..errors import ConfigError
from .atomic import atomic_write


@dataclass(frozen=True)
class Task:
    """Target ``position`` (N, 3) m and ``rotation`` (N, 3, 3; B to A), ``dwell`` (N,) s,
    in frame ``frame_id``; ``loop``: start over after the last one."""

    position: np.ndarray
    rotation: np.ndarray
    dwell: np.ndarray
    frame_id: str = "cable_base"
    loop: bool = True

    def __len__(self) -> int:
        return len(self.position)


def _target(entry, default_dwell: float, where: str) -> tuple[np.ndarray, np.ndarray, float]:
    """One target of a task file (position, rotation, dwell), checked."""
    try:
        position = np.asarray(entry["position"], dtype=float)
        quaternion = np.asarray(entry["orientation_xyzw"], dtype=float)
        dwell = float(entry.get("dwell_s", default_dwell))
    except (KeyError, TypeError, ValueError) as err:
        raise ConfigError(f"{where}: a target has position [x, y, z] and orientation_xyzw [x, y, z, w] ({err})")
    norm = np.linalg.norm(quaternion) if quaternion.shape == (4,) else 0.0
    if position.shape != (3,) or not np.all(np.isfinite(position)) or not abs(norm - 1.0) < 1e-3:
        raise ConfigError(f"{where}: a position of 3 numbers and a unit quaternion x y z w, got {entry!r}")
    if not dwell > 0:
        raise ConfigError(f"{where}: dwell_s must be positive, got {dwell}")
    return position, Rotation.from_quat(quaternion / norm).as_matrix(), dwell


def read_task(path: str | Path) -> Task:
    """The task of a task file (see the module docstring); :class:`ConfigError` naming what is wrong."""
    path = Path(path)
    try:
        tree = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise ConfigError(f"cannot read task file {path}: {err}") from err
    task = tree.get("task") if isinstance(tree, dict) else None
    if not isinstance(task, dict) or not isinstance(task.get("targets"), list):
        raise ConfigError(f"task file {path}: expected task: {{targets: [...], dwell_s: ..., loop: ...}}")
    dwell = float(task.get("dwell_s", 2.0))
    targets = [_target(t, dwell, f"task file {path}, target {i + 1}") for i, t in enumerate(task["targets"])]
    if not targets:
        raise ConfigError(f"task file {path} has no targets")
    return Task(
        np.array([t[0] for t in targets]),
        np.array([t[1] for t in targets]),
        np.array([t[2] for t in targets]),
        str(task.get("frame_id", "cable_base")),
        bool(task.get("loop", True)),
    )


def write_task(path: str | Path, task: Task, header: str = "") -> None:
    """``task`` as a task file at ``path`` (atomically); ``header`` lines become comments. A
    target's dwell is written only where it differs from the first one's (the default)."""
    quaternions = Rotation.from_matrix(task.rotation).as_quat(canonical=True)
    default = float(task.dwell[0])
    targets = []
    for p, q, d in zip(task.position, quaternions, task.dwell):
        target = {"position": [round(float(v), 6) for v in p], "orientation_xyzw": [round(float(v), 8) for v in q]}
        if d != default:
            target["dwell_s"] = float(d)
        targets.append(target)
    tree = {"task": {"frame_id": task.frame_id, "dwell_s": default, "loop": task.loop, "targets": targets}}
    comment = "".join(f"# {line}\n" for line in header.splitlines())
    atomic_write(path, comment + yaml.safe_dump(tree, sort_keys=False, default_flow_style=None, width=120))
