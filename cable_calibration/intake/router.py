"""Messages into the calibrator: the one path the node and replay share.

Routes each message by topic: JointState to cable lengths (and the cables' tensions where
the driver fills ``effort``), and every other configured sensor's stream to its adapter of
``msg_adapters`` (:attr:`~..model.sensors.Stream.adapter`: an Imu to the tilt of each
inclinometer configured on that topic, a dual-axis device being one topic, two axes; the
JointState's swivel angles, a stream of topic "", after its lengths). A message the
adapters reject is counted by topic and reason and goes no further (a JointState whose
lengths were taken but whose swivel angles were not: the angles alone).
"""

from __future__ import annotations

from collections import Counter
from typing import Callable, Sequence

import msg_adapters
import numpy as np
from msg_adapters import Rejected, joint_state_efforts, joint_state_lengths, stamp_seconds

from ..io.settings import Settings
from ..online.calibrator import Calibrator
from ..online.rest_poses import RestPose

JOINT_STATE = "sensor_msgs/msg/JointState"
IMU = "sensor_msgs/msg/Imu"  # (the inclinometers' stream message: model/sensors/inclinometers.py)


def root_topic(name: str) -> str:
    """What a configured topic name means in the root namespace, where bags keep their
    topics: a relative name (``joint_states``) gets a leading slash, an absolute one stays.
    (The node resolves names in its own namespace instead, with ROS's rules.)"""
    return name if name.startswith("/") else "/" + name


class MessageRouter:
    """Routes decoded messages of the configured topics into one :class:`Calibrator`:
    cable lengths (metres, matched by joint name) and each stream of the calibrator's other
    sensors (tilts in radians, per inclinometer); stamps in seconds. Counts what it accepted
    by topic and rejected by (topic, reason). Topics are the configured names resolved by
    ``resolve`` (the node's namespace and remappings; :func:`root_topic` for bags)."""

    def __init__(self, calibrator: Calibrator, settings: Settings, resolve: Callable[[str], str] = root_topic):
        self.calibrator = calibrator
        self.joints = list(settings["robot.cable_joints"])
        self.wants_efforts = calibrator.stretch.elastic  # tensions matter only for elastic cables
        self.length_topic = resolve(settings["topics.joint_states"])
        # topic -> (message type, [(stream index, adapter, its options)]): the streams on it
        self.stream_topics: dict[str, tuple[str, list]] = {}
        for k, (stream, _) in enumerate(calibrator.sensors.streams):
            adapter = getattr(msg_adapters, stream.adapter)
            topic = resolve(stream.topic) if stream.topic else self.length_topic  # "": the cables' JointState
            entry = self.stream_topics.setdefault(topic, (stream.message, []))
            entry[1].append((k, adapter, dict(stream.options)))
        self.on_lengths = self.stream_topics.pop(self.length_topic, (None, []))[1]
        self.rejected: Counter = Counter()  # (topic, reason) -> count
        self.accepted: Counter = Counter()  # topic -> count

    def tilt_topics(self) -> dict[str, tuple[list[int], list]]:
        """The topics whose streams are all Imu tilts (:func:`msg_adapters.imu_tilt`, options
        at most an axis), which the array and known-layout readers read: topic -> (stream
        indices, their axes)."""
        out = {}
        for topic, (message, streams) in self.stream_topics.items():
            plain = all(
                adapter is msg_adapters.imu_tilt and set(options) <= {"axis"} for _, adapter, options in streams
            )
            if message == IMU and streams and plain:
                out[topic] = ([k for k, _, _ in streams], [options.get("axis", "x") for _, _, options in streams])
        return out

    def topics(self) -> dict[str, str]:
        """Topic -> message type this router reads."""
        out = {self.length_topic: JOINT_STATE}
        out.update({t: message for t, (message, _) in self.stream_topics.items()})
        return out

    def reject(self, topic: str, reason: str) -> None:
        self.rejected[(topic, reason)] += 1

    def sample(self, topic: str, msg) -> tuple:
        """A decoded message of ``topic`` adapted into what :meth:`take` takes: (stamp s,
        lengths m, tensions N or None) on the length topic, (stamp s, [(stream index,
        value)]) on another (the streams riding on the JointState are not in it:
        :meth:`handle` reads them after the lengths). Raises
        :class:`~msg_adapters.Rejected` for a message the adapters reject."""
        stamp = stamp_seconds(msg)
        if topic == self.length_topic:
            lengths = joint_state_lengths(msg, self.joints)
            efforts = joint_state_efforts(msg, self.joints) if self.wants_efforts else None
            return stamp, lengths, efforts
        streams = self.stream_topics.get(topic, (None, ()))[1]
        return stamp, [(k, adapter(msg, **options)) for k, adapter, options in streams]

    def handle(self, topic: str, msg) -> list[RestPose]:
        """Feed one message; returns the rest poses it completed."""
        try:
            sample = self.sample(topic, msg)
        except Rejected as err:
            self.reject(topic, err.reason)
            return []
        done = self.take(topic, sample)  # the lengths first, then the streams riding on their JointState
        return done + self._riding(topic, sample[0], msg) if topic == self.length_topic else done

    def take(self, topic: str, sample: tuple) -> list[RestPose]:
        """An accepted message's values decoded elsewhere (:mod:`.batch_decode`): (stamp,
        lengths, efforts) on the length topic, (stamp, readings) on another."""
        if topic == self.length_topic:
            return self.take_lengths(*sample)
        return self.take_readings(topic, *sample)

    def take_lengths(
        self, stamp: float, lengths: np.ndarray | Sequence[float], efforts: np.ndarray | None
    ) -> list[RestPose]:
        """An accepted cable-length message's values (stamp s, lengths m: an array or floats,
        tensions N or None)."""
        self.accepted[self.length_topic] += 1
        return self.calibrator.add_lengths(stamp, lengths, efforts)

    def take_quiet_lengths(self, stamps: np.ndarray, lengths: np.ndarray, efforts: np.ndarray | None) -> int:
        """Accepted cable-length messages' values as arrays (stamps (N,) s, lengths (N, m) m,
        tensions (N, m) N or None), taken at once as far as the calibrator can
        (:meth:`~..online.calibrator.Calibrator.add_quiet_lengths`: none completes a pose);
        how many were taken."""
        n = self.calibrator.add_quiet_lengths(stamps, lengths, efforts)
        self.accepted[self.length_topic] += n
        return n

    def take_quiet_tilts(self, topic: str, stamps: np.ndarray, tilts: np.ndarray, streams: list[int]) -> int:
        """Accepted messages of ``topic`` as arrays (stamps (N,) s, tilts (N, c) rad, column j
        of the stream ``streams[j]``), taken at once as far as the dwell extractor only stores
        them (:meth:`~..online.calibrator.Calibrator.add_quiet_samples`: none completes a
        pose); how many were taken."""
        n = self.calibrator.add_quiet_samples(streams, stamps, tilts)
        self.accepted[topic] += n
        return n

    def take_readings(self, topic: str, stamp: float, readings: list[tuple[int, object]]) -> list[RestPose]:
        """An accepted message's readings of the streams on ``topic``: (stream index, value)."""
        if not readings:
            return []
        streams, values = zip(*readings)
        return self.take_values(topic, streams, stamp, values)

    def take_values(self, topic: str, streams: Sequence[int], stamp: float, values: Sequence) -> list[RestPose]:
        """An accepted message's values on ``topic``, one per stream of ``streams`` (stream
        indices, in that order; :mod:`.known_layouts` binds them per topic of several), stamp in s."""
        if len(streams) == 1:  # (one stream a topic, the usual case: no list to gather into)
            return self.take_value(topic, streams[0], stamp, values[0])
        self.accepted[topic] += 1
        done: list[RestPose] = []
        for k, value in zip(streams, values):
            done += self.calibrator.add_sample(k, stamp, value)
        return done

    def take_value(self, topic: str, stream: int, stamp: float, value) -> list[RestPose]:
        """An accepted message's value of the one stream ``stream`` on ``topic`` (stamp s):
        :meth:`take_values` of one stream, without the lists (:mod:`.known_layouts` binds it
        for a topic of one stream, the usual case, and :meth:`take_values` passes such a
        topic's value on to it)."""
        self.accepted[topic] += 1
        return self.calibrator.add_sample(stream, stamp, value)

    def _riding(self, topic: str, stamp: float, msg) -> list[RestPose]:
        """The streams on the lengths' JointState (swivel angles): each its own sample, a
        rejected one counted alone (the lengths were taken)."""
        done: list[RestPose] = []
        for k, adapter, options in self.on_lengths:
            try:
                value = adapter(msg, **options)
            except Rejected as err:
                self.reject(topic, err.reason)
                continue
            done += self.calibrator.add_sample(k, stamp, value)
        return done

    def rejected_by_reason(self) -> dict[str, int]:
        out: Counter = Counter()
        for (_, reason), n in self.rejected.items():
            out[reason] += n
        return dict(out)
