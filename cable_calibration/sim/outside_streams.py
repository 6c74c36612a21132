"""The sample streams of the sensors that see the platform from outside (a laser tracker, a
motion-capture system) in a recording (:mod:`.recording`): each samples the platform's pose
along the trajectory at its own rate and reports, in its own frame W, the reflector's
position, or the body's origin and axes, from the laboratory's world model
(:mod:`.sensor_world`), with its noise: normal on each coordinate (``noise.tracker``,
``noise.mocap_position``, m) and a small rotation about each axis of W
(``noise.mocap_rotation``, rad)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from .sensor_world import seen_from_outside

OUTSIDE_KINDS = ("tracker", "mocap")


@dataclass(frozen=True)
class OutsideSamples:
    """One outside sensor's samples: its ``kind`` and ``topic``, ``times`` (M,, s),
    ``positions`` (M, 3; m, in its frame) and, for motion capture, ``quaternions`` (M, 4;
    x y z w of the body's axes in its frame; None for a tracker)."""

    kind: str
    topic: str
    times: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray | None


def record_outside(sensors, values, traj, clock, rate: float, rng) -> list[OutsideSamples]:
    """The samples of every outside sensor among ``sensors`` (configured sensors, each with
    its true parameters in ``values``) along ``traj`` (its ``evaluate``) at ``rate`` Hz, their
    stamps from ``clock(rate, phase)`` (s from the recording's start)."""
    out = []
    for k, (sensor, own) in enumerate(zip(sensors, values)):
        if sensor.kind not in OUTSIDE_KINDS:
            continue
        times = clock(rate, (k + 1) * 0.23 / rate)
        position, rotation, _, _, _ = traj.evaluate(times)
        if sensor.kind == "tracker":
            body, frame, sd_position = np.concatenate([own[:3], np.zeros(3)]), own[3:], sensor.noise
        else:
            body, frame, sd_position = own[:6], own[6:], sensor.noise_position
        origin, axes = seen_from_outside(frame, position, rotation, body)
        origin = origin + rng.normal(0.0, sd_position, origin.shape)
        quaternions = None
        if sensor.kind == "mocap":
            turn = Rotation.from_rotvec(rng.normal(0.0, sensor.noise_rotation, (len(times), 3)))
            quaternions = (turn * axes).as_quat(canonical=True)
        out.append(OutsideSamples(sensor.kind, sensor.topic, times, origin, quaternions))
    return out
