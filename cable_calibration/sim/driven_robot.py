"""Where the real robot's platform comes to rest for the encoder readings its motors hold:
the physics of a simulated robot driven by a controller, on the world model
(:mod:`.world`: pulley wraps, pull directions, stretch), never on the estimator's formulas.

The motors hold encoder readings q (m,, metres); the true unstretched length of cable i is
``L0_i = q_i + rho_i`` (``rho``: the true encoder offsets). The platform pose (position p of
B's origin in A, rotation R from B to A) is then:

- six rigid cables: the pose whose true cable lengths are ``L0`` (the direct kinematics on
  the true geometry), with the tensions the statics give the platform's weight there;
- elastic cables (every EA_i > 0): the static equilibrium under gravity, each cable
  pulling along its true direction ``u_i`` with ``T_i = EA_i (l_i / L0_i - 1)`` (its
  stretch), ``l_i`` the true length over the pulley at the pose: the net wrench
  ``sum_i T_i (u_i, (R b_i) x u_i) + (w, (R c) x w)`` (``w = -m g e_z`` acting at the
  centre of mass ``R c``) solved to zero.

A cable never pushes, and the winches do not let one fall slack: where the commanded
reading would leave cable i pulling less than ``min_tension`` (the drives' slack
prevention), the winch reels it in until it pulls that much, and its encoder reads what it
reeled in. Such a cable is force-held (``T_i = min_tension``; its length is what the pose
gives it); the others are position-held. With rigid cables the position-held ones keep
their lengths and share the weight as the statics say, the force-held ones pull
``min_tension``: the pose meets the lengths and the wrench balance together. Which cables
are force-held is found by an active set: a position-held cable pulling less than the
floor is let go, one at a time, and a force-held one that would have to be longer than
commanded is held again, until neither happens. (A rigid robot of more than six cables is
statically indeterminate: it is simulated only with its cables' stiffness.)

Each problem is a Newton iteration on a 6-vector pose increment ``(dp, dw)`` (``p + dp``,
``exp([dw]_x) R``, the turn taken in frame A), a step halved until it does not raise the
residual. The residuals are the world's (:func:`.world.cable_paths`); the Jacobian, only
the direction of the search, is the central differences of the same residuals with the
cable lengths and pull directions of the model's closed forms
(:mod:`~cable_calibration.model.kinematics`, which agree with the world's to 1e-9 m and
cost a hundredth of its tangent search): the answer is where the world's residuals
vanish, whatever the Jacobian. :class:`PlatformRest` reports what is left (the length error, the
force and moment residuals) and which cables the winches reeled in, so a caller can check
the answer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.geometry import Geometry
from ..model.kinematics import GRAVITY, cable_lengths, wrench_matrix
from ..model.rotations import exp_so3
from .world import World, cable_paths

LENGTH_WEIGHT = 1e3  # N/m: a rigid cable's length error weighed against the wrench (N) in a step's line search
STEP = 1e-7  # m and rad: the central differences' step
MAX_ITERATIONS = 80
TOLERANCE = 1e-13  # m and rad: a Newton step this small ends the iteration
HALVINGS = 30  # a step is halved at most this often while it raises the residual
SOLVED_LENGTH = 1e-10  # m: rigid cables within this of their lengths ...
SOLVED_WRENCH = 1e-6  # N and N m: ... and a net wrench under this: solved
ROUNDING = 0.2  # the winches' floor is reached smoothly over this fraction of it (see DrivenRobot._pulling)


@dataclass(frozen=True)
class PlatformRest:
    """The platform at rest: ``position`` (3,) m and ``rotation`` (3, 3; B to A) of frame B
    in frame A, cable ``tensions`` (m,) N, the encoder ``readings`` (m,) m the winches hold
    (the commanded ones, but for the cables ``reeled`` in: see the module docstring), and
    what the solution leaves: ``length_error`` (m: six rigid cables' largest |l_i - L0_i|;
    0 in an equilibrium), ``force_residual`` (N) and ``moment_residual`` (N m) of the net
    wrench on the platform, ``converged``."""

    position: np.ndarray
    rotation: np.ndarray
    tensions: np.ndarray
    readings: np.ndarray
    reeled: np.ndarray
    length_error: float
    force_residual: float
    moment_residual: float
    converged: bool


def _perturbed(position: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pose and its 12 central-difference neighbours (13, 3) and (13, 3, 3): +-STEP along
    each of dp (3) and dw (3)."""
    steps = np.vstack([np.zeros(6), STEP * np.eye(6), -STEP * np.eye(6)])
    return position + steps[:, :3], exp_so3(steps[:, 3:]) @ rotation


def model_paths(geometry: Geometry, position: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cable lengths (K, m) and unit pull directions (K, m, 3) by the model's closed forms,
    in the layout of :func:`.world.cable_paths` (for the Newton iteration's Jacobian only)."""
    return cable_lengths(geometry, position, rotation), wrench_matrix(geometry, position, rotation)[:, :3].transpose(
        0, 2, 1
    )


def _newton(residuals, position: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pose (from ``position``, ``rotation``) where ``residuals(positions (K, 3),
    rotations (K, 3, 3), paths) -> (K, n)`` vanish (least squares for n > 6) with the
    world's ``paths``: Newton steps, the Jacobian from the central differences of the
    residuals with the model's paths, each step halved until it does not raise the norm."""
    p, r = np.array(position, dtype=float), np.array(rotation, dtype=float)
    value = residuals(p[None], r[None], cable_paths)[0]
    for _ in range(MAX_ITERATIONS):
        around = residuals(*_perturbed(p, r), model_paths)
        jac = (around[1:7] - around[7:13]).T / (2.0 * STEP)  # (equations, 6)
        step = -np.linalg.lstsq(jac, value, rcond=None)[0]
        norm, size = float(np.linalg.norm(value)), 1.0
        for _ in range(HALVINGS):
            tp, tr = p + size * step[:3], exp_so3(size * step[3:]) @ r
            trial = residuals(tp[None], tr[None], cable_paths)[0]
            if float(np.linalg.norm(trial)) <= norm:
                break
            size *= 0.5
        else:
            return p, r  # no step lowers the residual: as close as it gets
        p, r, value = tp, tr, trial
        if size * float(np.linalg.norm(step)) < TOLERANCE:
            break
    return p, r


class DrivenRobot:
    """The real robot (``world``: its true geometry, the cables' stiffness, the platform's
    weight) under motors holding encoder readings: :meth:`rest` says where the platform is.
    ``min_tension`` (N): the winches' slack prevention (see the module docstring)."""

    def __init__(self, world: World, min_tension: float = 0.0):
        m = world.truth.n_cables
        if world.elastic and not np.all(world.stiffness > 0):
            raise InputError("a simulated robot's cables are all elastic or all rigid (robot.cable_stiffness)")
        if not world.elastic and m != 6:
            raise InputError(f"a rigid robot of {m} cables is statically indeterminate: give its cables' stiffness")
        self.world = world
        self.min_tension = float(min_tension)

    @property
    def truth(self):
        return self.world.truth

    def unstretched(self, readings: np.ndarray) -> np.ndarray:
        """True unstretched cable lengths (m,), m, for encoder ``readings``: q + rho."""
        return np.asarray(readings, dtype=float) + self.world.truth.offsets

    def _wrench(self, rotation: np.ndarray, pulls: np.ndarray, tensions: np.ndarray) -> np.ndarray:
        """Net wrench (K, 6) on the platform about B's origin, frame A: cables and weight."""
        rb = np.einsum("kij,nj->kni", rotation, self.world.truth.platform)  # (K, m, 3)
        force = tensions[..., None] * pulls
        weight = np.array([0.0, 0.0, -self.world.physics.mass * GRAVITY])
        rc = rotation @ np.asarray(self.world.physics.center_of_mass, dtype=float)
        return np.concatenate(
            [force.sum(axis=1) + weight, np.cross(rb, force).sum(axis=1) + np.cross(rc, weight)], axis=-1
        )

    def _pulling(self, lengths: np.ndarray, rest: np.ndarray) -> np.ndarray:
        """Elastic cables' tensions (K, m) at true ``lengths`` (K, m), unstretched ``rest``
        (m,): their stretch ``s = EA (l / L0 - 1)``, never less than the winches' floor f:
        ``f + w log(1 + exp((s - f) / w))``, the floor's kink rounded over :data:`ROUNDING`
        of it (``w``), which leaves a cable pulling 20 w above the floor at its stretch to
        1e-9 of it."""
        stretch = self.world.stiffness * (lengths / rest - 1.0)
        width = max(ROUNDING * self.min_tension, 1e-3)
        return self.min_tension + width * np.logaddexp(0.0, (stretch - self.min_tension) / width)

    def _rigid_tensions(self, rotation, pulls, held) -> np.ndarray:
        """Rigid cables' tensions (K, m) at K poses: the force-held ones pull the floor, the
        position-held ones what balances the rest of the wrench (least squares over them)."""
        tensions = np.where(held, 0.0, self.min_tension) * np.ones(pulls.shape[:2])
        rb = np.einsum("kij,nj->kni", rotation, self.world.truth.platform)
        structure = np.concatenate([pulls, np.cross(rb, pulls)], axis=-1)[:, held].transpose(0, 2, 1)  # (K, 6, k)
        rest_wrench = self._wrench(rotation, pulls, tensions)  # weight and force-held cables
        tensions[:, held] = (np.linalg.pinv(structure) @ -rest_wrench[..., None])[..., 0]
        return tensions

    def _elastic_rest(self, readings, rest, p, r) -> PlatformRest:
        """The equilibrium of elastic cables (see :meth:`_pulling`)."""

        def net_wrench(pp, rr, paths):
            lengths, pulls = paths(self.world.truth, pp, rr)
            return self._wrench(rr, pulls, self._pulling(lengths, rest))

        # Started where the unstretched lengths would be met (least squares: a smooth problem
        # that lands near the equilibrium even where the floor holds some cables).
        p, r = _newton(lambda pp, rr, paths: paths(self.world.truth, pp, rr)[0] - rest, p, r)
        p, r = _newton(net_wrench, p, r)
        lengths, pulls = cable_paths(self.world.truth, p[None], r[None])
        tensions = self._pulling(lengths, rest)
        wrench = self._wrench(r[None], pulls, tensions)[0]
        # The encoders read what the winches hold: the unstretched length of the tension each
        # cable pulls (the command, but where the winch reeled a cable in to pull the floor).
        held = lengths[0] / (1.0 + tensions[0] / self.world.stiffness) - self.world.truth.offsets
        reeled = held < readings - SOLVED_LENGTH
        return self._state(p, r, tensions[0], held, ~reeled, wrench, 0.0)

    def _let_go_or_hold(self, tensions, lengths, rest, held) -> np.ndarray | None:
        """The next active set of rigid cables (see the module docstring), or None when it is right."""
        low = np.where(held, tensions, np.inf)
        if np.min(low) < self.min_tension - SOLVED_WRENCH:
            out = held.copy()
            out[int(np.argmin(low))] = False
            return out
        longer = ~held & (lengths > rest + SOLVED_LENGTH)  # a force-held cable cannot be longer than commanded
        return held | longer if np.any(longer) else None

    def _rigid_rest(self, readings, rest, p, r) -> PlatformRest:
        """Six rigid cables: the direct kinematics, the winches' floor by an active set."""

        def equations(pp, rr, paths, held):
            lengths, pulls = paths(self.world.truth, pp, rr)
            wrench = self._wrench(rr, pulls, self._rigid_tensions(rr, pulls, held))
            return np.concatenate([LENGTH_WEIGHT * (lengths - rest)[:, held], wrench], axis=1)

        held = np.ones(len(rest), dtype=bool)
        for _ in range(2 * len(rest)):
            p, r = _newton(lambda pp, rr, paths, held=held: equations(pp, rr, paths, held), p, r)
            lengths, pulls = cable_paths(self.world.truth, p[None], r[None])
            tensions = self._rigid_tensions(r[None], pulls, held)
            following = self._let_go_or_hold(tensions[0], lengths[0], rest, held)
            if following is None:
                break
            held = following
        wrench = self._wrench(r[None], pulls, tensions)[0]
        error = float(np.max(np.abs(lengths[0] - rest)[held], initial=0.0))
        # The sensors agree with the pose: a force-held cable's encoder reads the length it has.
        actual = np.where(held, readings, lengths[0] - self.world.truth.offsets)
        return self._state(p, r, tensions[0], actual, held, wrench, error)

    def _state(self, p, r, tensions, readings, held, wrench, error) -> PlatformRest:
        return PlatformRest(
            position=p,
            rotation=r,
            tensions=tensions,
            readings=np.asarray(readings, dtype=float),
            reeled=~held,
            length_error=error,
            force_residual=float(np.linalg.norm(wrench[:3])),
            moment_residual=float(np.linalg.norm(wrench[3:])),
            converged=bool(error <= SOLVED_LENGTH and np.max(np.abs(wrench)) <= SOLVED_WRENCH),
        )

    def rest(self, readings: np.ndarray, position: np.ndarray, rotation: np.ndarray) -> PlatformRest:
        """Where the platform rests with the motors holding ``readings`` (m,), m, solved from
        the pose (``position`` (3,), ``rotation`` (3, 3)) it starts from (see the module
        docstring). Whether solved or not, the readings and tensions returned are those of
        the pose returned (``converged`` says whether it is at rest to tolerance)."""
        readings = np.asarray(readings, dtype=float)
        p, r = np.asarray(position, dtype=float), np.asarray(rotation, dtype=float)
        solve = self._elastic_rest if self.world.elastic else self._rigid_rest
        return solve(readings, self.unstretched(readings), p, r)

    def rest_path(self, readings: np.ndarray, position: np.ndarray, rotation: np.ndarray) -> list[PlatformRest]:
        """The rests along a sequence of readings (K, m), each solved from the one before
        (the first from ``position``, ``rotation``): a move's poses, the platform quasi-static."""
        out = []
        p, r = position, rotation
        for q in np.atleast_2d(readings):
            state = self.rest(q, p, r)
            out.append(state)
            p, r = state.position, state.rotation
        return out
