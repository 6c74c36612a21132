"""A simulated robot over simulated time: motors following commanded moves, the platform
where the physics puts it (:mod:`.driven_robot`), and the robot changing while it works.

A command is a list of points, each an encoder reading (m,, metres) to reach at a time
(seconds of simulated time). The motors go from where they are to each point in turn with
a minimum-jerk profile (rest to rest, as ros2_control's trajectory controller does with a
point whose velocities and accelerations are zero) and hold the last one: a dwell. The
platform is quasi-static: it is solved at rest where each move starts and at the
fractions :data:`KNOTS` of its profile, and in between its pose, tensions and readings are
interpolated along the profile (position and readings linearly, the rotation along the
geodesic). Samples are read off at any times with :meth:`RobotRun.at`.

A change of the robot (a new :class:`~.driven_robot.DrivenRobot`, e.g. an anchor moved,
and the inclinometer block's mount) waits for the platform to be at rest; then the
platform settles where the changed robot puts it, at once.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..model.rotations import exp_so3, log_so3
from .driven_robot import DrivenRobot, PlatformRest
from .recording import min_jerk

KNOTS = (0.25, 0.5, 0.75, 1.0)  # fractions of a move's profile where the platform is solved


@dataclass(frozen=True)
class Move:
    """The motors going from ``states[0]`` (the state at ``start``) to the reading
    ``target`` (m,, m) by ``end`` (s), the platform solved at the knots (``states[1:]``,
    at :data:`KNOTS`)."""

    start: float
    end: float
    target: np.ndarray
    states: tuple[PlatformRest, ...]

    def fraction(self, times: np.ndarray) -> np.ndarray:
        """How far along the profile each time is (N,), 0 at ``start`` to 1 at ``end``."""
        return min_jerk(np.clip((times - self.start) / (self.end - self.start), 0.0, 1.0))[0]


@dataclass(frozen=True)
class RobotSamples:
    """The robot at N times: encoder ``readings`` (N, m) m, cable ``tensions`` (N, m) N,
    the platform body's ``position`` (N, 3) and ``rotation`` (N, 3, 3) in A, ``moving`` (N,)
    and the inclinometer block's ``mount`` (3, 3; block to body)."""

    readings: np.ndarray
    tensions: np.ndarray
    position: np.ndarray
    rotation: np.ndarray
    moving: np.ndarray
    mount: np.ndarray


def _between(a: PlatformRest, b: PlatformRest, w: np.ndarray):
    """States at weights ``w`` (N,) between ``a`` (0) and ``b`` (1): readings, tensions,
    positions, rotations."""
    lerp = lambda x, y: x[None] + w[:, None] * (y - x)[None]  # noqa: E731
    turn = log_so3(b.rotation @ a.rotation.T)
    rotation = exp_so3(w[:, None] * turn[None]) @ a.rotation
    return lerp(a.readings, b.readings), lerp(a.tensions, b.tensions), lerp(a.position, b.position), rotation


class RobotRun:
    """The robot (``robot``) resting at ``rest`` (its commanded reading ``rest.readings``),
    inclinometer block mounted by ``mount`` (3, 3; block to body; None: as designed)."""

    def __init__(self, robot: DrivenRobot, rest: PlatformRest, mount: np.ndarray | None = None):
        self.robot = robot
        self.rest = rest  # the state before the first queued move (or now, with none)
        self.command_held = np.asarray(rest.readings, dtype=float)  # what the motors hold at the end
        self.moves: list[Move] = []
        self.mount = np.eye(3) if mount is None else np.asarray(mount, dtype=float)
        self.pending: tuple[DrivenRobot, np.ndarray] | None = None

    def moving(self, now: float) -> bool:
        return any(m.start <= now < m.end for m in self.moves) or any(m.start > now for m in self.moves)

    def _state(self, now: float) -> PlatformRest:
        """The state at ``now``: interpolated in a move, else the latest rest before it."""
        samples = self.at(np.array([now]))
        if not samples.moving[0]:
            done = [m for m in self.moves if m.end <= now]
            return done[-1].states[-1] if done else self.rest
        return replace(
            self.rest,
            readings=samples.readings[0],
            tensions=samples.tensions[0],
            position=samples.position[0],
            rotation=samples.rotation[0],
        )

    def command(self, now: float, points: list[tuple[float, np.ndarray]]) -> list[PlatformRest]:
        """Follow ``points`` ((time, reading (m,)), times increasing and after ``now``) from
        where the motors are at ``now``; a move in progress is left from where it is. Returns
        the rest at the end of each point's move (each solved: check ``converged``)."""
        start = self._state(now)
        self.moves = [m for m in self.moves if m.end <= now]
        self._drop_finished(now)
        self.rest = start
        begin, state, command = now, start, start.readings
        ends = []
        for end, target in points:
            target = np.asarray(target, dtype=float)
            readings = np.array([command + s * (target - command) for s in KNOTS])
            states = self.robot.rest_path(readings, state.position, state.rotation)
            self.moves.append(Move(begin, float(end), target, (state, *states)))
            begin, state, command = float(end), states[-1], target
            ends.append(states[-1])
        self.command_held = command
        return ends

    def _drop_finished(self, now: float) -> None:
        """Forget the moves over by ``now``; the last one's end becomes the rest."""
        done = [m for m in self.moves if m.end <= now]
        if done:
            self.rest = done[-1].states[-1]
            self.moves = [m for m in self.moves if m.end > now]

    def advance(self, now: float) -> str | None:
        """Simulated time is ``now`` (after every sample up to it was read): finished moves
        are forgotten, and a pending change is made if the platform rests. Returns a note of
        the change made, or None."""
        self._drop_finished(now)
        if self.pending is None or self.moving(now):
            return None
        robot, mount = self.pending
        self.pending = None
        before = self.rest
        self.robot, self.mount = robot, mount
        self.rest = robot.rest(self.command_held, before.position, before.rotation)
        moved = np.linalg.norm(self.rest.position - before.position)
        return f"the platform settled {moved * 1e3:.2f} mm away (converged: {self.rest.converged})"

    def change(self, robot: DrivenRobot, mount: np.ndarray) -> None:
        """The robot becomes ``robot`` with the block mounted by ``mount`` at the next rest."""
        self.pending = (robot, np.asarray(mount, dtype=float))

    def at(self, times: np.ndarray) -> RobotSamples:
        """The robot at ``times`` (N,, s; from the latest rest on: a time before it reads the rest)."""
        times = np.asarray(times, dtype=float)
        n = len(times)
        readings, tensions = np.tile(self.rest.readings, (n, 1)), np.tile(self.rest.tensions, (n, 1))
        position, rotation = np.tile(self.rest.position, (n, 1)), np.tile(self.rest.rotation, (n, 1, 1))
        moving = np.zeros(n, dtype=bool)
        for move in self.moves:
            after = times >= move.end
            last = move.states[-1]
            readings[after], tensions[after], position[after], rotation[after] = (
                last.readings,
                last.tensions,
                last.position,
                last.rotation,
            )
            inside = (times >= move.start) & ~after
            if np.any(inside):
                self._fill(move, times[inside], inside, (readings, tensions, position, rotation))
                moving |= inside
        return RobotSamples(readings, tensions, position, rotation, moving, self.mount)

    @staticmethod
    def _fill(move: Move, times: np.ndarray, where: np.ndarray, out) -> None:
        """The states of ``move`` at ``times`` into ``out`` (readings, tensions, positions,
        rotations) at ``where``, between the knots around each time."""
        s = move.fraction(times)
        knots = np.concatenate([[0.0], KNOTS])
        segment = np.clip(np.searchsorted(knots, s, side="right") - 1, 0, len(KNOTS) - 1)
        rows = np.flatnonzero(where)
        for k in np.unique(segment):
            at = segment == k
            w = (s[at] - knots[k]) / (knots[k + 1] - knots[k])
            values = _between(move.states[k], move.states[k + 1], w)
            for array, value in zip(out, values):
                array[rows[at]] = value
