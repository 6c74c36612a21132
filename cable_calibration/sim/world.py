"""The real robot the simulator measures: cables over swivelling pulleys, elastic cables and
the tensions that hold the platform, computed here on their own terms -- not by the
estimator's closed forms (:mod:`cable_calibration.model.kinematics`), so that a test that
recovers the truth from simulated data checks those forms against the geometry itself.

Pulley of cable i (radius r, swivel axis e, frame A): the cable reaches the point a_i
running along e; the pulley turns about e until its plane holds the platform point P. Here
the plane is built explicitly -- its in-plane direction ``n`` perpendicular to e toward P
(the direction of P - a_i once its part along e is removed, found by turning a reference
direction about e by the angle of P's projection), the circle's centre ``c = a_i + r n``
and the circle's points ``T(s) = c - r cos(s) n + r sin(s) e``, s the angle wrapped from
a_i (at s = 0 the cable runs along e, as it arrives). The cable leaves the circle at the
first s > 0 where the segment T(s) -> P is tangent, ``(P - T(s)) . (T(s) - c) = 0``, with
``(P - T(s)) . T'(s) > 0``; it is found by scanning s over (0, 2 pi) and refining the
crossing with bisection. The length is ``r s + |P - T(s)|``.

Elastic cables (stiffness EA_i, newtons; 0 = rigid): a cable of unstretched length L_0
under tension T is ``L_0 (1 + T / EA)`` long, and the encoder counts the unstretched
cable: it reads ``l_i / (1 + T_i / EA_i) - rho_i``.

Tensions: for six cables the statics fix them, from each cable's pull direction (toward the
point where it leaves its pulley, from the construction above); for more, the robot's
controller chooses, as a closed-form force distribution does (Pott's method): the
least-squares distribution nearest to mid-range, ``t = t_mid + W^+ (-w - W t_mid)``; while
some tension leaves the limits, the worst one is set to the limit it crossed and the rest
distributed again among the others. Where that leaves a cable pushing (a negative tension:
no state of a cable, the closed form having run out of free tensions), the controller takes
the most central distribution within the limits instead (:func:`..model.statics.feasible_tensions`,
a linear program over the world's own pull directions), as one that can hold the pose does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.geometry import Geometry
from ..model.kinematics import GRAVITY
from ..model.robot import Physics
from ..model.statics import feasible_tensions
from ..model.stretch import check_stiffness, is_elastic

SCAN = 180  # angles scanned for the tangent's bracket (2 deg: the two tangent points lie 2 arccos(r / rho) apart)
BISECTIONS = 50  # halvings of the bracket (2 deg / 2^50: far below round-off)
CHUNK = 2000  # cables solved at once (memory: CHUNK x SCAN x 3 doubles)


def _circle(c, n, e, r, s):
    """Points T(s) of the pulley circles and their derivatives T'(s) (see the module
    docstring); ``c``, ``n``, ``e`` (K, 3), ``r`` (K,), ``s`` (K, S)."""
    cos, sin = np.cos(s)[..., None], np.sin(s)[..., None]
    n, e, r = n[:, None], e[:, None], r[:, None, None]
    return c[:, None] - r * cos * n + r * sin * e, r * sin * n + r * cos * e


def _leave_angles(p, c, n, e, r):
    """The wrap angle s (K,) at which each cable leaves its circle toward ``p`` (K, 3): the
    first root of the tangency ``(P - T(s)) . (T(s) - c)`` on a scan of (0, 2 pi) with P
    ahead, ``(P - T(s)) . T'(s) > 0``, refined by bisection."""
    k = len(p)
    grid = np.broadcast_to(np.linspace(0.0, 2.0 * np.pi, SCAN + 1), (k, SCAN + 1))

    def tangency(s):
        t, _ = _circle(c, n, e, r, s)
        return np.sum((p[:, None] - t) * (t - c[:, None]), axis=-1)

    f = tangency(grid)
    t, d = _circle(c, n, e, r, grid)
    ahead = np.sum((p[:, None] - t) * d, axis=-1) > 0
    crossing = (np.sign(f[:, :-1]) != np.sign(f[:, 1:])) & (ahead[:, :-1] | ahead[:, 1:])
    if not np.all(crossing.any(axis=1)):
        raise InputError("no tangent from the platform point to its pulley (the point lies inside the pulley's circle)")
    first = np.argmax(crossing, axis=1)
    lo, hi = grid[np.arange(k), first], grid[np.arange(k), first + 1]
    f_lo = tangency(lo[:, None])[:, 0]
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        f_mid = tangency(mid[:, None])[:, 0]
        same = np.sign(f_mid) == np.sign(f_lo)
        lo, f_lo = np.where(same, mid, lo), np.where(same, f_mid, f_lo)
        hi = np.where(same, hi, mid)
    return 0.5 * (lo + hi)


def _housing_axes(e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each pulley housing's in-plane axes (K, 3) x and y = e x x, perpendicular to ``e``:
    x is A's x axis (its y axis where ``|e . x| >= 0.9``) with its part along e removed. A
    swivel encoder's zero is the housing's x."""
    ref = np.where(np.abs(e[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    x = ref - np.sum(ref * e, axis=1, keepdims=True) * e
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return x, np.cross(e, x)


def _in_plane_directions(v: np.ndarray, e: np.ndarray) -> np.ndarray:
    """The unit directions (K, 3), perpendicular to ``e``, toward which the pulleys' planes
    swivel to hold the points at ``v`` (K, 3) from a_i: the housing's x axis turned about e
    by the angle of v's projection."""
    x, y = _housing_axes(e)
    angle = np.arctan2(np.sum(v * y, axis=1), np.sum(v * x, axis=1))[:, None]
    return np.cos(angle) * x + np.sin(angle) * y


def swivel_angles(truth: Geometry, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """The angle (N, m; radians, in (-pi, pi]) each pulley of ``truth`` has swivelled to at
    these poses: the direction of its plane (where it turned to hold the platform point)
    from its housing's x axis, right-handed about its axis."""
    position = np.asarray(position, dtype=float).reshape(-1, 3)
    rotation = np.asarray(rotation, dtype=float).reshape(-1, 3, 3)
    points = position[:, None, :] + np.einsum("njk,ik->nij", rotation, truth.platform)  # (N, m, 3)
    e = np.broadcast_to(truth.pulley_axes, points.shape).reshape(-1, 3)
    plane = _in_plane_directions((points - truth.base[None]).reshape(-1, 3), e)
    x, y = _housing_axes(e)
    angles = np.arctan2(np.sum(plane * y, axis=1), np.sum(plane * x, axis=1))
    return angles.reshape(points.shape[:2])


def cable_paths(truth: Geometry, position: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """True cable lengths (N, m), metres, and each cable's unit pull direction on the
    platform (N, m, 3, frame A: from the platform point toward where the cable leaves its
    pulley, or toward a_i)."""
    position = np.asarray(position, dtype=float).reshape(-1, 3)
    rotation = np.asarray(rotation, dtype=float).reshape(-1, 3, 3)
    points = position[:, None, :] + np.einsum("njk,ik->nij", rotation, truth.platform)  # (N, m, 3)
    shape = points.shape[:2]
    radii = np.zeros(shape[1]) if truth.pulley_radii is None else truth.pulley_radii
    p = points.reshape(-1, 3)
    a = np.broadcast_to(truth.base, points.shape).reshape(-1, 3)
    r = np.broadcast_to(radii, shape).ravel()
    to_anchor = a - p
    lengths = np.linalg.norm(to_anchor, axis=1)
    pulls = to_anchor / lengths[:, None]
    wrapped = r > 0
    if np.any(wrapped):
        e = np.broadcast_to(truth.pulley_axes, points.shape).reshape(-1, 3)[wrapped]
        pw, aw, rw = p[wrapped], a[wrapped], r[wrapped]
        n = _in_plane_directions(pw - aw, e)
        c = aw + rw[:, None] * n
        # In chunks: the scan holds SCAN points per cable and pose.
        s = np.concatenate(
            [
                _leave_angles(
                    pw[k : k + CHUNK], c[k : k + CHUNK], n[k : k + CHUNK], e[k : k + CHUNK], rw[k : k + CHUNK]
                )
                for k in range(0, len(pw), CHUNK)
            ]
        )
        leave, _ = _circle(c, n, e, rw, s[:, None])
        span = np.linalg.norm(pw - leave[:, 0], axis=1)
        lengths[wrapped] = rw * s + span
        pulls[wrapped] = (leave[:, 0] - pw) / span[:, None]
    return lengths.reshape(shape), pulls.reshape(shape + (3,))


@dataclass(frozen=True)
class World:
    """The real robot: its ``truth`` geometry (pulleys included), the cables' stiffness
    ``stiffness`` (m,, newtons: EA; 0 = rigid; None: all rigid) and the ``physics`` whose
    weight the cables hold."""

    truth: Geometry
    stiffness: np.ndarray | None = None
    physics: Physics = Physics()

    def __post_init__(self) -> None:
        if self.stiffness is not None:
            object.__setattr__(self, "stiffness", check_stiffness(self.stiffness, self.truth.n_cables))

    @property
    def elastic(self) -> bool:
        return is_elastic(self.stiffness)

    def tensions(self, rotation: np.ndarray, pulls: np.ndarray) -> np.ndarray:
        """Cable tensions (N, m), newtons, holding the platform at rest at rotations ``rotation``
        (N, 3, 3; B to A) with the cables pulling along ``pulls`` (N, m, 3; unit, in A; see the
        module docstring): the platform's position does not enter, only the directions."""
        rotation = np.asarray(rotation, dtype=float).reshape(-1, 3, 3)
        rb = np.einsum("njk,ik->nij", rotation, self.truth.platform)
        structure = np.concatenate([pulls, np.cross(rb, pulls)], axis=-1).transpose(0, 2, 1)  # (N, 6, m)
        weight = np.array([0.0, 0.0, -self.physics.mass * GRAVITY])
        rc = rotation @ np.asarray(self.physics.center_of_mass, dtype=float)
        load = np.concatenate([np.broadcast_to(weight, rc.shape), np.cross(rc, weight)], axis=-1)  # (N, 6)
        out = np.empty(pulls.shape[:2])
        for k in range(len(out)):
            w = structure[k]
            out[k] = np.linalg.solve(w, -load[k]) if w.shape[1] == 6 else self._distribute(w, load[k])
        return out

    def _distribute(self, w: np.ndarray, load: np.ndarray) -> np.ndarray:
        """Tensions (m,) of a redundant robot balancing ``load`` (see the module docstring): the
        closed form's, or where it leaves a cable pushing, the most central within the limits
        (the closed form's still if there are none)."""
        t = self._closed_form(w, load)
        if np.all(t >= 0.0):
            return t
        central = feasible_tensions(w, load, self.physics.tension_min, self.physics.tension_max)
        return t if central is None else central

    def _closed_form(self, w: np.ndarray, load: np.ndarray) -> np.ndarray:
        """The closed-form distribution (m,) of the module docstring, its limits clamped in turn."""
        low, high = self.physics.tension_min, self.physics.tension_max
        t = np.full(w.shape[1], 0.5 * (low + high))
        free = np.ones(w.shape[1], dtype=bool)
        while True:
            rest = -load - w[:, ~free] @ t[~free]
            t[free] = 0.5 * (low + high) + np.linalg.pinv(w[:, free]) @ (
                rest - w[:, free] @ np.full(free.sum(), 0.5 * (low + high))
            )
            excess = np.where(free, np.maximum(low - t, t - high), -np.inf)
            worst = int(np.argmax(excess))
            if excess[worst] <= 1e-9 or free.sum() <= 6:
                return t
            t[worst] = low if t[worst] < low else high
            free[worst] = False

    def measure(self, position: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What the encoders read at these poses (N, m, metres, noise-free) and the true
        tensions (N, m, newtons)."""
        lengths, pulls = cable_paths(self.truth, position, rotation)
        tension = self.tensions(rotation, pulls)
        if self.elastic:  # the encoder counts the unstretched cable: L_0 = l / (1 + T / EA)
            for i, ea in enumerate(self.stiffness):
                if ea > 0:
                    lengths[:, i] = lengths[:, i] / (1.0 + tension[:, i] / ea)
        return lengths - self.truth.offsets, tension
