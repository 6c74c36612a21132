"""A synthetic recording of the robot: dwells at feasible poses and smooth moves between them,
sampled by unsynchronized sensors with noise, the acceleration motion adds to the
inclinometers, and optional outliers and dropouts. No ROS here: the ``simulate`` command
turns these samples into messages and a bag.

Time is in seconds from ``start_time``. The inclinometers sit at the platform's origin; each
reads the tilt of the specific force ``f = g e_z + a`` (a: the platform's acceleration), so
during motion, and while the platform still swings at the start of a dwell, its readings are
wrong in the way a real accelerometer-based inclinometer's are.

Optional sensor errors (:class:`RecordingPlan`, all off by default: a plan without them
records exactly what it recorded before they existed, for the same seed; none of them draws
random numbers of its own, so turning one on changes nothing else of the recording):
correlated (AR(1)) inclinometer noise (``tilt_noise_tau``), encoder counts
(``cable_resolution``), an inclinometer zero bias and scale error (``tilt_bias``,
``tilt_scale``). Stamp glitches and corrupt messages are written at the bag level
(:func:`cable_calibration.cli.simulate_bag.write_bag`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..model.geometry import Geometry
from ..model.kinematics import GRAVITY, encoder_readings
from ..model.rotations import exp_so3, log_so3, rot_z
from ..model.robot import Noise, Physics, Workspace
from ..model.sensors.inclinometers import errors_of
from .changes import RobotChange
from .changes import World as ChangingRobot
from .outside_streams import OutsideSamples, record_outside
from .simulation import select_feasible_poses
from .world import World as RealWorld
from .world import swivel_angles


@dataclass(frozen=True)
class RecordingPlan:
    """What to record. Rates in Hz, durations in seconds, ``speed`` in m/s (and rad/s) of the
    moves. ``swing``: tilt amplitude (radians) of the platform's swing at the start of a
    dwell, decaying with ``swing_decay`` seconds. ``outlier_rate``: fraction of samples of
    each sensor replaced by a spike (``outlier_size_cable`` metres, ``outlier_size_tilt``
    radians). ``dropouts``: number of spans of ``dropout_duration`` seconds during which one
    sensor, drawn at random, publishes nothing.

    Sensor errors (0 = none, the default), the world's and not the estimator's: they are
    independent of what the estimator assumes (``Noise`` only gives the white noise's
    standard deviations here):

    - ``tilt_noise_tau`` (s): correlation time of each inclinometer's noise, AR(1) over the
      actual (jittered) sample spacing dt: ``x_k = phi x_(k-1) + sqrt(1 - phi^2) e_k``,
      ``phi = exp(-dt / tau)``, stationary standard deviation ``noise.tilt`` (0: white).
    - ``cable_resolution`` (m): encoder count; each reading is
      ``res * round((true reading + noise) / res)`` (spikes included before rounding).
    - ``tilt_bias`` (rad) and ``tilt_scale`` (dimensionless), one per inclinometer: the
      sensor reports ``(1 + scale) * alpha + bias`` for a true tilt alpha of its sensitive
      axis (before its noise is added); see :func:`apply_tilt_error`.

    ``changes``: the robot changes while it works (:class:`~.changes.RobotChange`, by rest
    pose index): the cables read the changed geometry, the inclinometers sit on the turned
    block, from the move into that rest pose on."""

    n_poses: int = 60
    candidates: int = 300
    dwell: float = 2.0
    speed: float = 0.15
    min_move: float = 1.0
    length_rate: float = 100.0
    tilt_rate: float = 100.0
    jitter: float = 0.0005
    swing: float = float(np.deg2rad(0.05))
    swing_decay: float = 0.08
    outlier_rate: float = 0.0
    outlier_size_cable: float = 1e-3
    outlier_size_tilt: float = float(np.deg2rad(0.2))
    dropouts: int = 0
    dropout_duration: float = 3.0
    start_time: float = 1_700_000_000.0
    outside_rate: float = 100.0  # Hz: a laser tracker's or a motion-capture system's samples
    tilt_noise_tau: float = 0.0
    cable_resolution: float = 0.0
    tilt_bias: tuple[float, float] = (0.0, 0.0)
    tilt_scale: tuple[float, float] = (0.0, 0.0)
    changes: tuple = ()  # RobotChange: the robot changing while it works (sim.changes), by rest pose index

    def __post_init__(self):
        for name in ("tilt_noise_tau", "cable_resolution"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        for name in ("tilt_bias", "tilt_scale"):
            value = tuple(float(v) for v in getattr(self, name))
            if len(value) != 2 or not np.all(np.isfinite(value)):
                raise ValueError(f"{name} takes two finite values (inclinometers 1 and 2), got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)
        if min(self.tilt_scale) <= -1:
            raise ValueError(f"tilt_scale must be > -1, got {self.tilt_scale!r}")
        if not all(isinstance(c, RobotChange) for c in self.changes):
            raise ValueError("changes must be RobotChange objects")
        object.__setattr__(self, "changes", tuple(self.changes))

    def sensor_errors(self) -> dict:
        """The sensor errors of this plan, by field name (s, m, rad, dimensionless), as plain
        numbers and lists: what the truth file of a simulated bag records."""
        out = {
            "tilt_noise_tau": float(self.tilt_noise_tau),
            "cable_resolution": float(self.cable_resolution),
            "tilt_bias": list(self.tilt_bias),
            "tilt_scale": list(self.tilt_scale),
        }
        if self.changes:
            out["changes"] = [c.as_dict() for c in self.changes]
        return out


@dataclass(frozen=True)
class Recording:
    """Samples of the three sensors: ``length_times`` (N,) and ``lengths`` (N, m) encoder
    readings (metres), and ``efforts`` (N, m; newtons) the force sensors' tensions when the
    robot measures them; per inclinometer recorded (``inclinometers``: which, 0 for the first,
    1 for the second), ``tilt_times[k]`` (M_k,), the sensor frame's apparent rotation
    ``tilt_rotations[k]`` (M_k, 3, 3) (sensor to A: its x axis is the sensitive axis) and the
    specific force magnitude ``tilt_force[k]`` (M_k,, m/s^2). The
    truth: ``dwells`` (start, end) and the poses held (``position``, ``rotation``);
    ``sensors``: the sensor model recorded with, ``noise_cable`` (m), ``noise_tilt`` (rad)
    and :meth:`RecordingPlan.sensor_errors`; ``outside``: the samples of a laser tracker or
    motion capture (:mod:`.outside_streams`)."""

    truth: Geometry
    length_times: np.ndarray
    lengths: np.ndarray
    tilt_times: list[np.ndarray]
    tilt_rotations: list[np.ndarray]
    tilt_force: list[np.ndarray]
    dwells: np.ndarray
    position: np.ndarray
    rotation: np.ndarray
    dropouts: list[tuple[int, float, float]] = field(default_factory=list)
    sensors: dict = field(default_factory=dict)
    efforts: np.ndarray | None = None  # (N, m) newtons: the cables' measured tensions, with the lengths
    inclinometers: tuple[int, ...] = (0, 1)  # which inclinometers the tilt lists hold (0: the first)
    outside: list[OutsideSamples] = field(default_factory=list)  # a tracker's, a motion-capture system's
    swivels: np.ndarray | None = None  # (N, m) radians: the swivel encoders' readings, with the lengths

    @property
    def duration(self) -> float:
        return float(self.length_times[-1] - self.length_times[0])


def min_jerk(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-jerk profile on [0, 1]: position and second derivative (per unit time^2)."""
    return 10 * s**3 - 15 * s**4 + 6 * s**5, 60 * s - 180 * s**2 + 120 * s**3


class _Trajectory:
    """Piecewise motion: dwells (constant pose) and minimum-jerk moves between poses."""

    def __init__(self, position: np.ndarray, rotation: np.ndarray, plan: RecordingPlan, home):
        starts, ends, p0, p1, r0, r1 = [], [], [], [], [], []
        t = 0.0
        cur_p, cur_r = home
        dwells = []
        for p, r in zip(position, rotation):
            dist = max(np.linalg.norm(p - cur_p), np.linalg.norm(log_so3(r @ cur_r.T)) * 0.3)
            move = max(plan.min_move, dist / plan.speed)
            starts.append(t), ends.append(t + move), p0.append(cur_p), p1.append(p), r0.append(cur_r), r1.append(r)
            t += move
            dwells.append((t, t + plan.dwell))
            starts.append(t), ends.append(t + plan.dwell), p0.append(p), p1.append(p), r0.append(r), r1.append(r)
            t += plan.dwell
            cur_p, cur_r = p, r
        self.starts, self.ends = np.array(starts), np.array(ends)
        self.p0, self.p1 = np.array(p0), np.array(p1)
        self.r0 = np.array(r0)
        self.rot_step = log_so3(np.einsum("nij,nkj->nik", np.array(r1), self.r0))  # R1 R0^T as a rotation vector
        self.dwells = np.array(dwells)
        self.duration = t

    def dwell_index(self, times: np.ndarray) -> np.ndarray:
        """The rest pose each time belongs to: its dwell, or the move into it."""
        seg = np.clip(np.searchsorted(self.starts, times, side="right") - 1, 0, len(self.starts) - 1)
        return seg // 2

    def evaluate(self, times: np.ndarray):
        """Pose, linear acceleration (frame A) and time since the segment began, at ``times``."""
        seg = np.clip(np.searchsorted(self.starts, times, side="right") - 1, 0, len(self.starts) - 1)
        length = self.ends[seg] - self.starts[seg]
        since = times - self.starts[seg]
        s, s_dd = min_jerk(np.clip(since / length, 0.0, 1.0))
        position = self.p0[seg] + (self.p1[seg] - self.p0[seg]) * s[:, None]
        accel = (self.p1[seg] - self.p0[seg]) * (s_dd / length**2)[:, None]
        rotation = exp_so3(self.rot_step[seg] * s[:, None]) @ self.r0[seg]
        moving = np.any(self.p1[seg] != self.p0[seg], axis=1) | np.any(self.rot_step[seg] != 0, axis=1)
        return position, rotation, accel, since, moving


def _sample_times(duration: float, rate: float, phase: float, jitter: float, rng) -> np.ndarray:
    """A sensor's sample times (s), sorted, within [0, ``duration``): every 1 / ``rate`` from
    ``phase`` on, each shifted by normal ``jitter`` (s) clipped to 0.4 of the spacing."""
    n = int(duration * rate)
    times = np.arange(n) / rate + phase + rng.normal(0.0, jitter, n).clip(-0.4 / rate, 0.4 / rate)
    return np.sort(times[(times >= 0) & (times < duration)])


def _up_to_ez(up: np.ndarray) -> np.ndarray:
    """Rotations (N, 3, 3) taking unit vectors ``up`` to e_z by the shortest arc."""
    axis = np.cross(up, [0.0, 0.0, 1.0])
    sin = np.linalg.norm(axis, axis=1)
    angle = np.arctan2(sin, up[:, 2])
    unit = axis / np.maximum(sin, 1e-300)[:, None]
    return exp_so3(unit * angle[:, None])


def ar1_noise(white: np.ndarray, times: np.ndarray, tau: float) -> np.ndarray:
    """Correlated noise from white noise: ``white`` (N, ...) independent draws of standard
    deviation sigma at the increasing sample ``times`` (N,, s) become the AR(1) process
    ``x_0 = white_0``, ``x_k = phi_k x_(k-1) + sqrt(1 - phi_k^2) white_k`` with
    ``phi_k = exp(-(t_k - t_(k-1)) / tau)`` (tau in s): stationary, of the same marginal
    (normal, sigma), correlation ``exp(-|t_j - t_k| / tau)`` between any two samples.
    ``tau = 0`` returns ``white`` itself."""
    white = np.asarray(white, dtype=float)
    if tau == 0 or len(white) == 0:
        return white
    dt = np.diff(np.asarray(times, dtype=float))
    phi = np.exp(-dt / tau)
    gain = np.sqrt(-np.expm1(-2.0 * dt / tau))  # sqrt(1 - phi^2), without cancellation for small dt
    out = np.empty_like(white)
    out[0] = white[0]
    prev = out[0]
    for k in range(1, len(white)):
        prev = phi[k - 1] * prev + gain[k - 1] * white[k]
        out[k] = prev
    return out


def apply_tilt_error(rotations: np.ndarray, bias: float, scale: float) -> np.ndarray:
    """Sensor frames (N, 3, 3; sensor to A, z up, sensitive axis x) turned so that the tilt
    of their sensitive axis reads ``(1 + scale) * alpha + bias`` (radians; alpha the tilt of
    the axis against the horizontal, ``asin`` of its z component in A, as
    ``msg_adapters.imu_tilt`` reads it from an orientation or the specific force).

    Each frame is rotated (in A) about the horizontal axis perpendicular to its sensitive
    axis by the difference, so the axis stays in its vertical plane and makes exactly the
    reported angle with the horizontal; the frame's other axes follow (a rigid turn), so an
    orientation and the specific force made from the result agree. The reported angle is
    clipped to [-pi/2, pi/2]; a vertical sensitive axis (no horizontal direction) is left
    as it is."""
    rotations = np.asarray(rotations, dtype=float)
    u = rotations[:, :, 0]  # the sensitive axis in A
    horizontal = np.hypot(u[:, 0], u[:, 1])
    alpha = np.arctan2(u[:, 2], horizontal)
    reported = np.clip((1.0 + scale) * alpha + bias, -np.pi / 2, np.pi / 2)
    # Turning u about u x e_z / |u x e_z| by theta raises its tilt by theta.
    axis = np.cross(u, [0.0, 0.0, 1.0])
    unit = axis / np.maximum(horizontal, 1e-300)[:, None]
    return exp_so3(unit * (reported - alpha)[:, None]) @ rotations


@dataclass(frozen=True)
class _CableSamples:
    """The encoders' samples: ``times`` (N,, s from the recording's start), ``lengths`` (N, m;
    metres) and the force sensors' ``efforts`` (N, m; newtons, or None)."""

    times: np.ndarray
    lengths: np.ndarray
    efforts: np.ndarray | None

    def without(self, start: float, end: float) -> _CableSamples:
        """These samples less those in [start, end) (a dropout)."""
        keep = (self.times < start) | (self.times >= end)
        efforts = self.efforts[keep] if self.efforts is not None else None
        return _CableSamples(self.times[keep], self.lengths[keep], efforts)


@dataclass(frozen=True)
class _TiltSamples:
    """One inclinometer's samples: ``times`` (M,, s from the recording's start), apparent
    sensor frames ``rotations`` (M, 3, 3; sensor to A) and specific force ``force`` (M,, m/s^2)."""

    times: np.ndarray
    rotations: np.ndarray
    force: np.ndarray

    def without(self, start: float, end: float) -> _TiltSamples:
        """These samples less those in [start, end) (a dropout)."""
        keep = (self.times < start) | (self.times >= end)
        return _TiltSamples(self.times[keep], self.rotations[keep], self.force[keep])


def _true_readings(
    robot: ChangingRobot, traj: _Trajectory, times: np.ndarray, world: RealWorld | None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Noise-free encoder readings (N, m; metres) at ``times`` and, with a ``world``, the true
    tensions (N, m; newtons, else None). A changing robot is read as it is at each sample's
    rest pose."""
    position, rotation, _, _, _ = traj.evaluate(times)
    if not robot.changing:
        if world is None:
            return encoder_readings(robot.truth, position, rotation), None
        return world.measure(position, rotation)
    readings = np.empty((len(times), robot.truth.n_cables))
    index = traj.dwell_index(times)
    for k in np.unique(index):
        at = index == k
        readings[at] = encoder_readings(robot.at(int(k))[0], position[at], rotation[at])
    return readings, None


def _record_cables(
    robot: ChangingRobot,
    traj: _Trajectory,
    plan: RecordingPlan,
    noise: Noise,
    world: RealWorld | None,
    tension_noise: float,
    rng,
) -> _CableSamples:
    """The encoders (with their noise, spikes and counts) and, with a ``world``, the force
    sensors, sampled along ``traj``."""
    times = _sample_times(traj.duration, plan.length_rate, 0.0, plan.jitter, rng)
    clean, tension = _true_readings(robot, traj, times, world)
    m = robot.truth.n_cables
    lengths = clean + rng.normal(0.0, noise.cable, (len(times), m))
    spikes = rng.random(lengths.shape) < plan.outlier_rate / m
    lengths[spikes] += rng.choice([-1.0, 1.0], spikes.sum()) * plan.outlier_size_cable
    if plan.cable_resolution > 0:  # encoder counts
        lengths = plan.cable_resolution * np.round(lengths / plan.cable_resolution)
    efforts = None
    if world is not None:  # drawn after everything else: a world changes nothing of the rest
        efforts = tension + (rng.normal(0.0, tension_noise, tension.shape) if tension_noise > 0 else 0.0)
    return _CableSamples(times, lengths, efforts)


def _apparent_frames(
    robot: ChangingRobot, traj: _Trajectory, plan: RecordingPlan, times: np.ndarray, mount: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free apparent frames (M, 3, 3; sensor to A) of the inclinometer mounted at
    ``mount`` (sensor to B) and the specific force's magnitude (M,, m/s^2), at ``times``."""
    _, rotation, accel, since, moving = traj.evaluate(times)
    # Swing at the start of a dwell: a decaying rocking of the platform.
    swing = np.where(moving, 0.0, plan.swing * np.exp(-since / plan.swing_decay) * np.cos(2 * np.pi * 2.0 * since))
    rock = exp_so3(np.stack([swing, 0.7 * swing, np.zeros_like(swing)], axis=1))
    force = GRAVITY * np.array([0.0, 0.0, 1.0]) + accel
    magnitude = np.linalg.norm(force, axis=1)
    # Apparent orientation: the true one, turned so that its "up" is the specific force.
    body = rock @ rotation
    if robot.changing:  # the inclinometer block as mounted at each sample's rest pose
        index = traj.dwell_index(times)
        body = np.einsum("nij,njk->nik", body, np.array([robot.at(int(k))[1] for k in index]))
    return np.einsum("nij,njk->nik", _up_to_ez(force / magnitude[:, None]), body) @ mount, magnitude


def _tilt_noise(times: np.ndarray, plan: RecordingPlan, noise: Noise, rng) -> np.ndarray:
    """Rotation vectors (M, 3; frame A) of an inclinometer's noise: a small rotation about A's
    horizontal axes (sd ``noise.tilt`` at any tilt; AR(1) with ``plan.tilt_noise_tau``), and
    its spikes."""
    w = np.zeros((len(times), 3))
    w[:, :2] = rng.normal(0.0, noise.tilt, (len(times), 2))
    if plan.tilt_noise_tau > 0:
        w[:, :2] = ar1_noise(w[:, :2], times, plan.tilt_noise_tau)
    spike = rng.random(len(times)) < plan.outlier_rate
    w[spike, :2] += rng.choice([-1.0, 1.0], (spike.sum(), 2)) * plan.outlier_size_tilt
    return w


def _record_inclinometer(
    k: int, robot: ChangingRobot, traj: _Trajectory, plan: RecordingPlan, noise: Noise, rng
) -> _TiltSamples:
    """Inclinometer ``k`` (0 or 1) sampled along ``traj``, with its errors and noise. Sensor
    frames are B (inclinometer 1) and B turned by 90 deg + gamma about B's z (inclinometer 2),
    so each sensor's x axis is its sensitive axis."""
    mount = np.eye(3) if k == 0 else rot_z(np.pi / 2 + errors_of(robot.truth).gamma)
    times = _sample_times(traj.duration, plan.tilt_rate, (k + 1) * 0.37 / plan.tilt_rate, plan.jitter, rng)
    apparent, magnitude = _apparent_frames(robot, traj, plan, times, mount)
    if plan.tilt_bias[k] != 0 or plan.tilt_scale[k] != 0:
        apparent = apply_tilt_error(apparent, plan.tilt_bias[k], plan.tilt_scale[k])
    return _TiltSamples(times, exp_so3(_tilt_noise(times, plan, noise, rng)) @ apparent, magnitude)


def _draw_dropouts(plan: RecordingPlan, duration: float, rng, streams: int = 3) -> list[tuple[int, float, float]]:
    """``plan.dropouts`` spans (sensor, start, end; s from the recording's start) where one
    of the ``streams`` sensors recorded (0: cables, 1, 2: the inclinometers recorded) is silent."""
    drops = []
    for _ in range(plan.dropouts):
        sensor = int(rng.integers(0, streams))
        start = float(rng.uniform(0.0, max(duration - plan.dropout_duration, 0.0)))
        drops.append((sensor, start, start + plan.dropout_duration))
    return drops


def _silenced(
    cables: _CableSamples, tilts: list[_TiltSamples], drops: list[tuple[int, float, float]]
) -> tuple[_CableSamples, list[_TiltSamples]]:
    """The samples less those of each dropout's sensor within its span (see :func:`_draw_dropouts`)."""
    tilts = list(tilts)
    for sensor, start, end in drops:
        if sensor == 0:
            cables = cables.without(start, end)
        else:
            tilts[sensor - 1] = tilts[sensor - 1].without(start, end)
    return cables, tilts


def _record_outside(truth: Geometry, model: Geometry, traj: _Trajectory, plan: RecordingPlan, rng):
    """The outside sensors the ``model`` has, seeing ``truth``'s values of their parameters."""
    seen = truth.with_sensors(model.sensors).sensor_values
    clock = lambda rate, phase: _sample_times(traj.duration, rate, phase, plan.jitter, rng)  # noqa: E731
    return record_outside(model.sensors.others, seen, traj, clock, plan.outside_rate, rng)


def _record_swivels(
    truth: Geometry, model: Geometry, traj: _Trajectory, times: np.ndarray, noise: Noise, rng
) -> np.ndarray | None:
    """The swivel encoders at the cables' sample ``times`` (they share the JointState), where
    the ``model``'s sensors have them (else None): the angle each pulley of ``truth`` has
    swivelled to (:func:`.world.swivel_angles`) plus its offset, with white noise of
    ``noise.swivel``."""
    if model.sensors.get("swivels") is None:
        return None
    position, rotation, _, _, _ = traj.evaluate(times)
    offsets = truth.sensor_and_values("swivels")[1]
    clean = swivel_angles(truth, position, rotation) + offsets
    return clean + rng.normal(0.0, noise.swivel, clean.shape)


def record(
    truth: Geometry,
    model: Geometry,
    rng: np.random.Generator,
    plan: RecordingPlan = RecordingPlan(),
    *,
    workspace: Workspace = Workspace(),
    physics: Physics = Physics(),
    noise: Noise = Noise(),
    world: RealWorld | None = None,
    tension_noise: float = 0.0,
) -> Recording:
    """Simulate a recording of ``truth``: ``plan.n_poses`` dwell poses chosen D-optimally (with
    the ``model`` geometry the user knows) among ``plan.candidates`` feasible ones, visited in
    the order they were chosen, with the sensor errors the plan asks for.

    ``world``: the real robot measured (pulleys, elastic cables: :mod:`.world`) instead of
    ``truth``'s rigid point-anchor model; with it the recording carries the cables' tensions
    as force sensors measure them (``tension_noise`` newtons of white noise per sample;
    the statics of each sampled pose, motion's dynamics left out).

    The inclinometers recorded are those the ``model``'s sensors have (none, one or two), the
    swivel encoders where it has them, and so are a laser tracker and motion capture (their
    truth: ``truth``'s values of their parameters). The draws from ``rng`` come in a fixed
    order (poses, cables, inclinometer 1, inclinometer 2, dropouts, the outside sensors,
    swivels), so that a recording is reproduced from its seed."""
    robot = ChangingRobot(truth, plan.changes)
    if robot.changing and world is not None:
        raise ValueError("a changing robot is recorded with point anchors and rigid cables (no world)")
    position, rotation = select_feasible_poses(
        truth, model, plan.candidates, plan.n_poses, rng, workspace=workspace, physics=physics, noise=noise
    )
    traj = _Trajectory(position, rotation, plan, workspace.home(truth))
    cables = _record_cables(robot, traj, plan, noise, world, tension_noise, rng)
    inclinometers = model.sensors.get("inclinometers")
    present = inclinometers.present if inclinometers is not None else ()
    tilts = [_record_inclinometer(k, robot, traj, plan, noise, rng) for k in present]
    drops = _draw_dropouts(plan, traj.duration, rng, 1 + len(present))
    cables, tilts = _silenced(cables, tilts, drops)
    outside = _record_outside(truth, model, traj, plan, rng)
    swivels = _record_swivels(truth, model, traj, cables.times, noise, rng)
    t0 = plan.start_time
    sensors = {"noise_cable": float(noise.cable), "noise_tilt": float(noise.tilt), **plan.sensor_errors()}
    sensors.update({} if swivels is None else {"noise_swivel": float(noise.swivel)})
    if world is not None:
        sensors["tension_noise"] = float(tension_noise)
    return Recording(
        truth=truth,
        length_times=cables.times + t0,
        lengths=cables.lengths,
        tilt_times=[s.times + t0 for s in tilts],
        tilt_rotations=[s.rotations for s in tilts],
        tilt_force=[s.force for s in tilts],
        dwells=traj.dwells + t0,
        position=position,
        rotation=rotation,
        dropouts=[(s, a + t0, b + t0) for s, a, b in drops],
        sensors=sensors,
        efforts=cables.efforts,
        inclinometers=tuple(present),
        outside=[replace(s, times=s.times + t0) for s in outside],
        swivels=swivels,
    )
