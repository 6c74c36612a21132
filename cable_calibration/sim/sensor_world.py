"""How the simulated robot's sensors other than the cables read at rest, each from the
sensor's own physics (not with the estimator's measurement model): one entry per kind in
:data:`WORLDS`, the simulator's side of a sensor kind (``docs/sensors.md``). The
sample-level streams of a recording are :mod:`.recording`'s.

An inclinometer reads the angle of its sensitive axis above the horizontal, its axis turned
into A by the platform's rotation and its mount on the platform (the first one's axis is B's
x axis, the second's turned by 90 deg + gamma about B's z), with its own scale and bias.

A laser tracker and a motion-capture system see the platform from their own frame W: the
reflector's position, or the body's origin and axes, composed as rigid transforms (scipy's
:class:`~scipy.spatial.transform.Rotation`): W from A (the registration), A from B (the
pose), B from the body. The simulated laboratory places them at :data:`LAB` (the truth of
their parameters when a bundled robot is simulated, :func:`lab_values`); their noise is
their own ``noise.*`` setting, on each coordinate (and, for the mocap's axes, a small
rotation about each axis).

A swivel encoder reads the angle its pulley has swivelled to from its housing's zero
(:func:`.world.swivel_angles`, the pulley's own state in the world) plus its offset."""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

from ..model.robot import Noise
from ..model.rotations import rot_z
from ..model.sensors import Sensor
from .world import swivel_angles


def inclinometer_tilts(
    rotation: np.ndarray, mount: np.ndarray, gamma: float, bias, scale, present=(0, 1)
) -> np.ndarray:
    """Tilt readings (N, k; rad) of the inclinometers ``present`` (0: the first, 1: the
    second) on a platform at ``rotation`` (N, 3, 3; body to A): sensor 1's sensitive axis is
    the block's x axis, sensor 2's the block's x axis turned by 90 deg + ``gamma`` about its
    z; the block sits on the body turned by ``mount`` (3, 3). Each reads ``scale * alpha +
    bias`` (``bias`` and ``scale`` one per inclinometer present), alpha the angle of its
    axis above the horizontal."""
    out = np.empty((rotation.shape[0], len(present)))
    for r, k in enumerate(present):
        own = np.eye(3) if k == 0 else rot_z(np.pi / 2 + gamma)
        axis = rotation @ mount @ own[:, 0]
        out[:, r] = scale[r] * np.arcsin(np.clip(axis[:, 2], -1.0, 1.0)) + bias[r]
    return out


class SensorWorld(NamedTuple):
    """A kind's world model at rest: ``readings(sensor, values, position, rotation)``, the
    noise-free readings (N, rows) of the configured ``sensor`` whose own parameters are the
    truth's ``values``, at poses (N, 3) m and (N, 3, 3) B to A; ``noise(sensor, noise)``, one
    sample's standard deviation (the :class:`~..model.robot.Noise` given, or the sensor's
    own setting); ``of_robot``: ``readings`` takes the truth geometry too, as a fifth
    argument (a sensor on the robot's own parts: the pulleys); ``turned``: the rows of a
    rotation vector (the mocap's axes), whose noise turns the axes rather than shifting the
    vector (:func:`noisy_readings`)."""

    readings: Callable
    noise: Callable
    of_robot: bool = False
    turned: slice | None = None


def _tilts(sensor, values, _position, rotation) -> np.ndarray:
    """(An inclinometer reads the rotation alone.)"""
    gamma, bias, scale = sensor.errors(values)
    present = sensor.present if sensor.two else (0,)  # a lone inclinometer is B's first axis, whichever it is
    return inclinometer_tilts(rotation, np.eye(3), gamma, bias, scale, present)


def _swivels(_sensor, values, position, rotation, truth) -> np.ndarray:
    """(Each encoder's zero sits ``-offset`` from its housing's x axis.)"""
    return swivel_angles(truth, position, rotation) + values


def seen_from_outside(frame: np.ndarray, position, rotation, body: np.ndarray):
    """The body fixed in B at ``body`` (its origin, then a rotation vector: 6) as W sees it,
    A being at ``frame`` in W (6): its origin (N, 3) and axes (a Rotation of N)."""
    frame, body = np.array(frame, dtype=float), np.array(body, dtype=float)  # (scipy refuses read-only arrays)
    w_from_a = Rotation.from_rotvec(frame[3:6])
    a_from_b = Rotation.from_matrix(rotation)
    origin = w_from_a.apply(position + a_from_b.apply(body[:3])) + frame[:3]
    return origin, w_from_a * a_from_b * Rotation.from_rotvec(body[3:6])


def _tracker(_sensor, values, position, rotation) -> np.ndarray:
    """(The reflector: a body without axes.)"""
    origin, _ = seen_from_outside(values[3:], position, rotation, np.concatenate([values[:3], np.zeros(3)]))
    return origin


def _mocap(_sensor, values, position, rotation) -> np.ndarray:
    """(The body's axes as a rotation vector, as the adapter reads a PoseStamped.)"""
    origin, axes = seen_from_outside(values[6:], position, rotation, values[:6])
    return np.concatenate([origin, axes.as_rotvec()], axis=1)


WORLDS: dict[str, SensorWorld] = {
    "inclinometers": SensorWorld(_tilts, lambda _sensor, noise: noise.tilt),
    "tracker": SensorWorld(_tracker, lambda sensor, _noise: sensor.noise),
    "mocap": SensorWorld(
        _mocap, lambda s, _noise: np.repeat([s.noise_position, s.noise_rotation], 3), turned=slice(3, 6)
    ),
    "swivels": SensorWorld(_swivels, lambda _sensor, noise: noise.swivel, of_robot=True),
}

# The simulated laboratory: where the outside sensors stand (A's frame in theirs: x y z m,
# then a rotation vector, rad) and what they see on the platform (the reflector in B, m; the
# mocap body's frame in B). A mocap world whose y axis is up (turned 90 deg about A's x, and
# 30 deg about its up axis), a tracker 2 m off, turned about the vertical.
LAB = {
    "tracker": np.array([0.012, -0.021, 0.035, 1.9, -0.6, 0.4, 0.0, 0.0, 0.6]),
    "mocap": np.concatenate(
        [[0.02, -0.015, 0.04], Rotation.from_euler("z", 10, degrees=True).as_rotvec(), [0.8, 0.3, -1.1]]
        + [(Rotation.from_euler("y", 30, degrees=True) * Rotation.from_euler("x", -90, degrees=True)).as_rotvec()]
    ),
}


def lab_values(sensor: Sensor) -> np.ndarray | None:
    """The true parameters of ``sensor`` in the simulated laboratory, or None for a kind
    whose truth is the robot's own (the inclinometers')."""
    return LAB.get(sensor.kind)


def dwell_readings(
    sensor: Sensor, values: np.ndarray, position, rotation, noise: Noise, truth=None
) -> tuple[np.ndarray, float]:
    """The noise-free readings (N, rows) of ``sensor`` (parameters ``values``, the truth's)
    at these poses of the robot ``truth`` (its geometry), and the standard deviation of one
    of its samples."""
    world = WORLDS[sensor.kind]
    robot = (truth,) if world.of_robot else ()
    return world.readings(sensor, values, position, np.asarray(rotation, dtype=float), *robot), world.noise(
        sensor, noise
    )


def sample_noise(sensor: Sensor, noise: Noise) -> float:
    """One sample's standard deviation of ``sensor``'s readings in the simulated world."""
    return noise.cable if sensor.kind == "cables" else WORLDS[sensor.kind].noise(sensor, noise)


def noisy_readings(sensor: Sensor, clean: np.ndarray, sd, rng: np.random.Generator) -> np.ndarray:
    """Readings (N, rows) of ``sensor`` with normal noise of ``sd`` (a float or (rows,)) on
    each row, drawn from ``rng``: added, except to a rotation vector's rows (``turned``), whose
    axes are turned by the noise, a small rotation about each axis of W (the reading's vector
    may jump between +pi and -pi times its axis near a half turn, as a real one does)."""
    draw = rng.normal(0.0, sd, clean.shape)
    out = clean + draw
    turned = WORLDS[sensor.kind].turned if sensor.kind in WORLDS else None
    if turned is not None:
        axes = Rotation.from_rotvec(draw[:, turned]) * Rotation.from_rotvec(np.array(clean[:, turned]))
        out[:, turned] = axes.as_rotvec()
    return out
