"""The poses plans and guidance choose from: random poses of the workspace, feasible at
every geometry of an ensemble.

A pose is feasible when the platform can be held there (every cable tension within
``robot.tension_min``..``robot.tension_max``; for m > 6 cables some distribution of them,
the linear program of :mod:`~cable_calibration.model.statics`) and hangs in the robot's
assembly mode (every platform point below every base point). A plan made at the nominal
geometry is visited by the real robot, centimetres off: candidates feasible at every
geometry drawn around the nominal keep their margin (:mod:`.campaign`).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..model.geometry import Geometry
from ..model.kinematics import hangs_below_base
from ..model.robot import Physics, Workspace
from ..model.workspace_poses import sample_poses

MAX_ROUNDS = 20  # draws of the workspace before giving up on an ensemble that leaves too few feasible poses
MIN_RATE = 0.02  # the share of the draws feasible at every geometry that each round's draw is sized for, at least


def ensemble(
    geometry: Geometry, free: np.ndarray, covariance: np.ndarray, count: int, rng: np.random.Generator
) -> list[Geometry]:
    """``geometry`` and ``count - 1`` geometries drawn around it: its free parameters (indices
    ``free`` into its vector) moved by normal draws of ``covariance`` (P, P over them)."""
    values, vectors = np.linalg.eigh(covariance)
    root = vectors * np.sqrt(np.maximum(values, 0.0))  # root @ root.T = covariance
    out = [geometry]
    for _ in range(count - 1):
        vector = geometry.to_vector().copy()
        vector[free] += root @ rng.normal(0.0, 1.0, len(free))
        out.append(geometry.with_vector(vector))
    return out


def feasible_everywhere(
    geometries: list[Geometry], physics: Physics, position: np.ndarray, rotation: np.ndarray
) -> np.ndarray:
    """True where each pose (N,) is held within the tension limits and hangs below the base at
    every geometry."""
    ok = np.ones(len(position), dtype=bool)
    for geometry in geometries:
        ok &= hangs_below_base(geometry, position, rotation)
        ok[ok] &= physics.feasible(geometry, position[ok], rotation[ok])
    return ok


def candidate_poses(
    geometries: list[Geometry], n: int, rng: np.random.Generator, workspace: Workspace, physics: Physics
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` random poses of the workspace around the first geometry's home (positions
    (n, 3) of B in A, metres; rotations (n, 3, 3) B to A) feasible at every one of
    ``geometries``. Raises :class:`InputError` if the workspace holds too few."""
    positions, rotations, have, drawn = [], [], 0, 0
    for _ in range(MAX_ROUNDS):
        # Each round draws enough for what is missing at the share the ensemble kept so far.
        rate = max(have / drawn if drawn else 1.0, MIN_RATE)
        count = int(np.ceil((n - have) / rate))
        p, r = sample_poses(geometries[0], count, rng, workspace, physics)
        ok = feasible_everywhere(geometries[1:], physics, p, r) & hangs_below_base(geometries[0], p, r)
        positions.append(p[ok])
        rotations.append(r[ok])
        have, drawn = have + int(ok.sum()), drawn + count
        if have >= n:
            return np.concatenate(positions)[:n], np.concatenate(rotations)[:n]
    raise InputError(
        f"only {have} of {n} poses of the workspace are feasible at every geometry: narrow the spread or widen the "
        "workspace"
    )
