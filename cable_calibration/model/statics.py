"""Tension feasibility of a redundantly actuated (m > 6) cable robot: a linear program.

With m > 6 cables the statics ``W t = -w_gravity`` (:func:`.kinematics.wrench_matrix`, 6 x m)
leave m - 6 tensions free: a pose can be held if *some* distribution of tensions within
``tension_min``..``tension_max`` (newtons) balances the platform's weight. That is the
feasibility of a linear program, solved here with scipy's HiGHS (``linprog``): minimise the
largest deviation from mid-range, ``s``, subject to ``W t = -w``, ``t_min <= t <= t_max``,
``|t - t_mid| <= s``; the pose is feasible when the program has a solution. The solution
(the most central tensions) is returned as well. Most poses of a workspace are decided
without it: where the least-squares distribution nearest to mid-range,
``t_mid + W^+ (-w - W t_mid)``, is within limits, the pose is feasible (batched, about a
hundred times faster than one program per pose); the program runs only where it is not.
Where only feasibility is asked (:func:`feasible_poses`: drawing poses), the distribution
nearest to a low reference is tried too, which decides nearly every pose of a robot whose
weight needs tensions far below mid-range.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog

from ..errors import InputError
from .geometry import Geometry
from .kinematics import cable_tensions, gravity_wrench, wrench_matrix

LOW_REFERENCE = 0.1  # share of the tension range above the minimum: the second least-squares distribution tried


def feasible_tensions(structure: np.ndarray, wrench: np.ndarray, minimum: float, maximum: float) -> np.ndarray | None:
    """The most central tensions (m,), newtons, with ``structure @ t = -wrench`` and every
    tension within ``minimum``..``maximum``, or None if there are none (``structure`` (6, m),
    ``wrench`` (6,))."""
    m = structure.shape[1]
    mid, half = 0.5 * (minimum + maximum), 0.5 * (maximum - minimum)
    # Unknowns x = (t (m), s): minimise s; t - s <= mid and -t - s <= -mid bound |t - mid| by s.
    cost = np.zeros(m + 1)
    cost[-1] = 1.0
    eye = np.eye(m)
    a_ub = np.block([[eye, -np.ones((m, 1))], [-eye, -np.ones((m, 1))]])
    b_ub = np.concatenate([np.full(m, mid), np.full(m, -mid)])
    a_eq = np.hstack([structure, np.zeros((6, 1))])
    bounds = [(minimum, maximum)] * m + [(0.0, half)]
    result = linprog(cost, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=-np.asarray(wrench), bounds=bounds, method="highs")
    return result.x[:m] if result.status == 0 else None


def tensions_within_limits(
    geometry: Geometry,
    position: np.ndarray,
    rotation: np.ndarray,
    *,
    mass: float,
    center_of_mass: np.ndarray,
    minimum: float,
    maximum: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Whether each pose can be held (N,) and tensions that hold it (N, m; NaN where none).

    For 6 cables the tensions are the static ones (:func:`.kinematics.cable_tensions`);
    for more, a distribution within limits: the least-squares one nearest to mid-range
    where that is within limits, else the most central (:func:`feasible_tensions`)."""
    if minimum > maximum:
        raise InputError(f"tension_min {minimum} N is above tension_max {maximum} N")
    if geometry.n_cables == 6:
        t = cable_tensions(geometry, position, rotation, mass=mass, center_of_mass=center_of_mass)
        ok = np.all(np.isfinite(t), axis=1) & np.all(t >= minimum, axis=1) & np.all(t <= maximum, axis=1)
        return ok, t
    structure = wrench_matrix(geometry, position, rotation)
    gravity = gravity_wrench(np.asarray(rotation).reshape(-1, 3, 3), mass, center_of_mass)
    t, inside = _nearest(structure, gravity, 0.5 * (minimum + maximum), minimum, maximum)
    t[~inside] = np.nan
    for n in np.flatnonzero(~inside):
        x = feasible_tensions(structure[n], gravity[n], minimum, maximum)
        if x is not None:
            t[n] = x
    return np.all(np.isfinite(t), axis=1), t


def _nearest(structure: np.ndarray, gravity: np.ndarray, reference: float, minimum: float, maximum: float):
    """The least-squares tensions (N, m) that balance ``gravity`` (N, 6) nearest to
    ``reference`` (newtons, every cable), and where they are within limits (N,)."""
    ref = np.full(structure.shape[2], reference)
    t = ref + (np.linalg.pinv(structure) @ (-gravity - structure @ ref)[..., None])[..., 0]
    balanced = np.max(np.abs(np.einsum("nij,nj->ni", structure, t) + gravity), axis=1) <= 1e-9 * (
        1.0 + np.abs(gravity).max(initial=0.0)  # (no poses: nothing balanced)
    )
    return t, balanced & np.all(t >= minimum, axis=1) & np.all(t <= maximum, axis=1)


def feasible_poses(
    geometry: Geometry,
    position: np.ndarray,
    rotation: np.ndarray,
    *,
    mass: float,
    center_of_mass: np.ndarray,
    minimum: float,
    maximum: float,
) -> np.ndarray:
    """Whether each pose can be held (N,), as :func:`tensions_within_limits` says, faster for
    m > 6 cables: a least-squares distribution within limits proves a pose feasible, and the
    one nearest to a tenth of the range above the minimum proves nearly every feasible pose
    of a robot whose weight needs far less than mid-range tensions; the linear program
    decides the others."""
    if geometry.n_cables == 6:
        return tensions_within_limits(
            geometry, position, rotation, mass=mass, center_of_mass=center_of_mass, minimum=minimum, maximum=maximum
        )[0]
    structure = wrench_matrix(geometry, position, rotation)
    gravity = gravity_wrench(np.asarray(rotation).reshape(-1, 3, 3), mass, center_of_mass)
    ok = np.zeros(len(structure), dtype=bool)
    for reference in (0.5 * (minimum + maximum), minimum + LOW_REFERENCE * (maximum - minimum)):
        ok |= _nearest(structure, gravity, reference, minimum, maximum)[1]
    for n in np.flatnonzero(~ok):
        ok[n] = feasible_tensions(structure[n], gravity[n], minimum, maximum) is not None
    return ok
