"""Random feasible poses of a robot's workspace: what the simulator measures, and what plans
and on-line guidance choose from.

Poses are drawn uniformly in the workspace's box around the home pose (the platform
centroid's offset along x, y and z of A, yaw about the vertical around the home yaw, pitch
and roll; :class:`~.robot.Workspace`) and kept where the platform can be held: every cable
tension within the limits (for m > 6 cables some distribution of them, the linear program
of :mod:`.statics`; :class:`~.robot.Physics`). Positions are of B's origin in A (metres),
rotations B to A.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .geometry import Geometry
from .robot import Physics, Workspace


def sample_poses(
    geometry: Geometry,
    n: int,
    rng: np.random.Generator,
    workspace: Workspace = Workspace(),
    physics: Physics = Physics(),
    max_draws: int = 100,
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` random feasible poses (positions (n, 3), rotations (n, 3, 3)) of ``geometry``."""
    if n < 1:
        raise InputError(f"n must be >= 1, got {n}")
    positions, rotations, have = [], [], 0
    for _ in range(max_draws):
        pos, rot = workspace.draw(geometry, 2 * (n - have) + 16, rng)
        ok = physics.feasible(geometry, pos, rot)
        positions.append(pos[ok])
        rotations.append(rot[ok])
        have += int(ok.sum())
        if have >= n:
            break
    if have < n:
        raise InputError(f"only {have} of {n} feasible poses found in the workspace: widen it or check the physics")
    return np.concatenate(positions)[:n], np.concatenate(rotations)[:n]
