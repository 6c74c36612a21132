"""The poses plans and guidance choose from: random poses of the workspace, feasible at
every geometry of an ensemble.

A pose is feasible when the platform can be held there (every cable tension within
``robot.tension_min``..``robot.tension_max``; for m > 6 cables some distribution of them,
the linear program of :mod:`~cable_calibration.model.statics`) and hangs in the robot's
assembly mode (every platform point below every base point). A plan made at the nominal
geometry is visited by the real robot, centimetres off: candidates feasible at every
geometry drawn around the nominal keep their margin (:mod:`.campaign`).

A few drawn geometries do not cover the geometry's uncertainty: the designs favour poses
near the limits (a nearly slack cable is what shows a far anchor), and the real robot's
geometry is off in directions the draws missed. So candidates of a 6-cable robot also keep
every static tension ``workspace.tension_margin`` standard deviations inside the limits,
the standard deviations of the tensions when the geometry's free parameters are off by their
covariance (:class:`Uncertainty`), to first order (:func:`tension_sd`), and at least
``workspace.min_tension_margin`` newtons: once calibrated, the deviations are millinewtons,
and a pose that close to a limit is not held by a real robot whose statics differ from the
model's by more (its mass and centre of mass, the geometry's own error). With more cables the
tensions are not determined by statics (the feasibility is some distribution existing), and
the draws alone decide.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.geometry import Geometry
from ..model.kinematics import cable_tensions, hangs_below_base, wrench_matrix
from ..model.robot import Physics, Workspace
from ..model.workspace_poses import sample_poses

MAX_ROUNDS = 20  # draws of the workspace before giving up on an ensemble that leaves too few feasible poses
MIN_RATE = 0.02  # the share of the draws feasible at every geometry that each round's draw is sized for, at least
STEP = 1e-6  # finite-difference step of the geometry's parameters (metres, radians), for the tensions' sensitivity


@dataclass(frozen=True)
class Uncertainty:
    """How far the geometry may be off: the ``covariance`` (P, P) of its ``free`` parameters
    (indices into its vector)."""

    free: np.ndarray
    covariance: np.ndarray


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


def tension_sd(
    geometry: Geometry, uncertainty: Uncertainty, physics: Physics, position: np.ndarray, rotation: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The static tensions of a 6-cable robot at each pose (N, 6, newtons; NaN where the
    structure is singular) and their standard deviations when the free parameters are off by
    ``uncertainty`` (N, 6; NaN there too), to first order: ``sd_i^2 = J_i C J_i^T``, ``J``
    the tensions' derivatives by the free parameters."""
    com = np.asarray(physics.center_of_mass)
    tensions = cable_tensions(geometry, position, rotation, mass=physics.mass, center_of_mass=com)
    sd = np.full_like(tensions, np.nan)
    held = np.all(np.isfinite(tensions), axis=1)
    position, rotation, t = position[held], rotation[held], tensions[held]
    # W t = -g with the weight g fixed: dt/dtheta_k = -W^-1 (dW/dtheta_k) t, dW by forward differences.
    structure = wrench_matrix(geometry, position, rotation)
    vector = geometry.to_vector()
    moved_wrench = np.empty(t.shape + (len(uncertainty.free),))
    for k, index in enumerate(uncertainty.free):
        moved = vector.copy()
        moved[index] += STEP
        change = wrench_matrix(geometry.with_vector(moved), position, rotation) - structure
        moved_wrench[..., k] = np.einsum("nij,nj->ni", change, t) / STEP
    slopes = -np.linalg.solve(structure, moved_wrench)  # (N, 6, P)
    variance = np.einsum("nip,pq,niq->ni", slopes, uncertainty.covariance, slopes)
    sd[held] = np.sqrt(np.maximum(variance, 0.0))
    return tensions, sd


def within_margin(
    geometry: Geometry,
    uncertainty: Uncertainty | None,
    workspace: Workspace,
    physics: Physics,
    position: np.ndarray,
    rotation: np.ndarray,
) -> np.ndarray:
    """True where every static tension is ``workspace.tension_margin`` of its standard
    deviations, and at least ``workspace.min_tension_margin`` newtons, inside the limits (N,);
    everywhere for robots of more than 6 cables or with neither margin (with no
    ``uncertainty`` the floor alone)."""
    floor, scale = workspace.min_tension_margin, workspace.tension_margin
    by_sd = scale > 0 and uncertainty is not None
    if not (by_sd or floor > 0) or geometry.n_cables != 6 or len(position) == 0:
        return np.ones(len(position), dtype=bool)
    if not by_sd:
        com = np.asarray(physics.center_of_mass)
        tensions = cable_tensions(geometry, position, rotation, mass=physics.mass, center_of_mass=com)
        margin = floor
    else:
        tensions, sd = tension_sd(geometry, uncertainty, physics, position, rotation)
        margin = np.maximum(scale * sd, floor)
    inside = (tensions - margin >= physics.tension_min) & (tensions + margin <= physics.tension_max)
    return np.all(inside, axis=1)  # NaN tensions compare False


def candidate_poses(
    geometries: list[Geometry],
    n: int,
    rng: np.random.Generator,
    workspace: Workspace,
    physics: Physics,
    uncertainty: Uncertainty | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` random poses of the workspace around the first geometry's home (positions
    (n, 3) of B in A, metres; rotations (n, 3, 3) B to A) feasible at every one of
    ``geometries``, and at the first with the tension margin for its ``uncertainty``
    (:func:`within_margin`). Raises :class:`InputError` if the workspace holds too few."""
    positions, rotations, have, drawn = [], [], 0, 0
    for _ in range(MAX_ROUNDS):
        # Each round draws enough for what is missing at the share the ensemble kept so far.
        rate = max(have / drawn if drawn else 1.0, MIN_RATE)
        count = int(np.ceil((n - have) / rate))
        p, r = sample_poses(geometries[0], count, rng, workspace, physics)
        ok = feasible_everywhere(geometries[1:], physics, p, r) & hangs_below_base(geometries[0], p, r)
        ok[ok] &= within_margin(geometries[0], uncertainty, workspace, physics, p[ok], r[ok])
        positions.append(p[ok])
        rotations.append(r[ok])
        have, drawn = have + int(ok.sum()), drawn + count
        if have >= n:
            return np.concatenate(positions)[:n], np.concatenate(rotations)[:n]
    raise InputError(
        f"only {have} of {n} poses of the workspace are feasible at every geometry: narrow the spread or the tension "
        "margins (workspace.tension_margin, workspace.min_tension_margin), or widen the workspace"
    )
