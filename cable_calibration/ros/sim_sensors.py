"""What the simulated robot publishes, one entry per sensor kind: :data:`SENSOR_KINDS`.

Each kind turns the robot's settings into its sensors: a topic (the configured name,
relative or absolute as the calibration node reads it), a message type, and a stream of
the simulator (:mod:`~cable_calibration.sim.sensor_streams`) whose samples become messages,
serialized at once (:mod:`msg_adapters.cdr_encode`: the messages of :mod:`msg_adapters`'
builders, for a tenth of their cost) and published as bytes. Today: the cables (``sensor_msgs/
JointState`` with the encoder readings as positions, m, and the tensions as efforts, N, on
``topics.joint_states``) and the inclinometers (one ``sensor_msgs/Imu`` per inclinometer,
its sensitive axis x, on ``topics.inclinometer_1`` and ``_2``, the orientation variance
``noise.tilt`` squared). A new kind is one more function in the table.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from sensor_msgs.msg import Imu, JointState

from msg_adapters.cdr_encode import imus_cdr, joint_states_cdr

from ..errors import ConfigError
from ..io.settings import Settings
from ..sim.robot_run import RobotRun
from ..sim.sensor_streams import EncoderStream, InclinometerStream, SampleClock


@dataclass(frozen=True)
class SensorErrors:
    """The simulated sensors' rates (Hz), stamp ``jitter`` (s) and errors beyond the white
    noise of the settings (``noise.cable``, ``noise.tilt``): ``tilt_noise_tau`` (s, AR(1)
    correlation of the inclinometers' noise; 0: white), ``cable_resolution`` (m, the
    encoders' count; 0: none), ``tension_noise`` (N, the force sensors' noise)."""

    cable_rate: float = 100.0
    tilt_rate: float = 100.0
    jitter: float = 0.0005
    tilt_noise_tau: float = 0.0
    cable_resolution: float = 0.0
    tension_noise: float = 0.5


@dataclass
class SimSensor:
    """One publishing sensor: its ``topic``, message ``type``, and ``take(run, stop, rng)``:
    the messages (stamp s, CDR bytes) of its samples due by ``stop``."""

    topic: str
    type: type
    take: Callable[[RobotRun, float, np.random.Generator], list[tuple[float, object]]]


def cable_sensors(settings: Settings, errors: SensorErrors, start: float) -> list[SimSensor]:
    """The encoders and force sensors: one JointState per sample."""
    joints = list(settings["robot.cable_joints"])
    stream = EncoderStream(
        SampleClock(errors.cable_rate, start, 0.5 / errors.cable_rate, errors.jitter),
        settings["noise.cable"],
        errors.cable_resolution,
        errors.tension_noise,
    )

    def take(run: RobotRun, stop: float, rng: np.random.Generator):
        times, readings, efforts = stream.sample(run, stop, rng)
        return list(zip(times, joint_states_cdr(readings, joints, times, efforts)))

    return [SimSensor(settings["topics.joint_states"], JointState, take)]


def inclinometer_sensors(settings: Settings, errors: SensorErrors, start: float) -> list[SimSensor]:
    """The two inclinometers: one Imu topic each, sensitive axis x (none when no topic is set)."""
    sensor = settings.sensors().get("inclinometers")
    if sensor is None:
        return []
    configured = [(sensor.topic_1, sensor.axis_1), (sensor.topic_2, sensor.axis_2)]
    if sensor.present != (0, 1) or any(axis != "x" for _, axis in configured) or sensor.topic_1 == sensor.topic_2:
        raise ConfigError(
            "the simulated robot publishes none or two inclinometers, one Imu topic each, sensitive axis x"
        )
    variance = float(settings["noise.tilt"]) ** 2
    sensors = []
    for k, (topic, _) in enumerate(configured):
        phase = (k + 1) * 0.37 / errors.tilt_rate  # the sensors are not synchronized
        stream = InclinometerStream(
            k, SampleClock(errors.tilt_rate, start, phase, errors.jitter), settings["noise.tilt"], errors.tilt_noise_tau
        )
        frame = f"inclinometer_{k + 1}"

        def take(run: RobotRun, stop: float, rng: np.random.Generator, stream=stream, frame=frame):
            times, frames = stream.sample(run, stop, rng)
            return list(zip(times, imus_cdr(frames, times, frame, orientation_variance=variance)))

        sensors.append(SimSensor(topic, Imu, take))
    return sensors


# The sensor kinds the simulated robot publishes, each: (settings, errors, start stamp) -> its sensors.
SENSOR_KINDS: dict[str, Callable[[Settings, SensorErrors, float], list[SimSensor]]] = {
    "cables": cable_sensors,
    "inclinometers": inclinometer_sensors,
}


def robot_sensors(settings: Settings, errors: SensorErrors, start: float) -> list[SimSensor]:
    """Every sensor of every kind of :data:`SENSOR_KINDS`."""
    return [sensor for make in SENSOR_KINDS.values() for sensor in make(settings, errors, start)]
