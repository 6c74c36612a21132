"""A stream of rest poses of a (possibly changing) robot, without the samples between them.

What a dwell detector would hand the calibration loop: per rest pose the mean encoder
readings and tilts (of the two inclinometers) of ``samples`` sensor samples, with their
standard deviations. It is the
quick way to drive :class:`~cable_calibration.online.calibrator.Calibrator` over hundreds of
poses (benchmarks, tests of change detection); :mod:`.recording` makes the full sample-level
recording that bags and the node need.

The world's side is computed here from the sensors' physics, not with the estimator's
measurement model: each inclinometer reads the tilt of its own sensitive axis (turned by
the inclinometer block's mount, see :mod:`.changes`) against the horizontal, with the truth's
scale and bias.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.kinematics import encoder_readings
from ..model.robot import Noise, Physics, Workspace
from ..model.sensors.inclinometers import errors_of
from .changes import World
from .sensor_world import inclinometer_tilts
from .simulation import sample_poses


@dataclass(frozen=True)
class RestStream:
    """The rest poses of a recording and the truth behind each: ``dwells``, one dict per
    rest pose with the fields of the loop's
    :class:`~cable_calibration.online.rest_poses.RestPose` (``RestPose(**d)``; the simulator
    does not import the loop), ``position`` (N, 3) and ``rotation`` (N, 3, 3) of the
    platform's body (B as it was before any remount) in A."""

    dwells: list
    position: np.ndarray
    rotation: np.ndarray


def rest_stream(
    world: World,
    n_poses: int,
    rng: np.random.Generator,
    *,
    samples: int = 200,
    dwell: float = 2.0,
    spacing: float = 6.0,
    start_time: float = 1_700_000_000.0,
    first: int = 0,
    workspace: Workspace = Workspace(),
    physics: Physics = Physics(),
    noise: Noise = Noise(),
) -> RestStream:
    """Rest poses ``first`` .. ``first + n_poses - 1`` of ``world``: random feasible poses of
    the robot as it is at each, every dwell the mean of ``samples`` white-noise samples
    (standard deviations ``noise`` over sqrt(samples)). Dwell k spans
    ``start_time + k * spacing`` .. ``+ dwell`` seconds."""
    poses, positions, rotations = [], [], []
    root = np.sqrt(samples)
    for k in range(first, first + n_poses):
        geometry, mount = world.at(k)
        m = geometry.n_cables
        p, r = sample_poses(geometry, 1, rng, workspace, physics)
        readings = encoder_readings(geometry, p, r)[0] + rng.normal(0.0, noise.cable / root, m)
        tilts = inclinometer_tilts(r, mount, *errors_of(geometry))[0]
        tilts = tilts + rng.normal(0.0, noise.tilt / root, 2)
        t0 = start_time + k * spacing
        poses.append(
            dict(
                start=t0,
                end=t0 + dwell,
                values=np.concatenate([readings, tilts]),
                sigmas=np.concatenate([np.full(m, noise.cable / root), np.full(2, noise.tilt / root)]),
                counts=np.full(m + 2, samples),
                n_cables=m,
            )
        )
        positions.append(p[0]), rotations.append(r[0])
    return RestStream(poses, np.array(positions).reshape(-1, 3), np.array(rotations).reshape(-1, 3, 3))
