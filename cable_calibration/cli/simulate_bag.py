"""A simulated recording written as a rosbag2 MCAP bag, with its truth beside it.

Besides the recording's own sensor errors (:class:`cable_calibration.sim.recording.RecordingPlan`)
the bag can carry what drivers and links do to messages: header stamps whose seconds jump to
2^31 - 1 (a driver's clock glitch) and messages replaced by random or truncated bytes
(:func:`write_bag`'s ``wild_stamp_rate`` and ``garbage_rate``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from msg_adapters import lengths_to_joint_state, point_stamped, pose_stamped, tilt_state_to_imu

from ..io.bag_writer import BagWriter
from ..io.settings import Settings
from ..intake.router import IMU, JOINT_STATE, root_topic
from ..io.atomic import atomic_write
from ..io.published import geometry_from_values, geometry_values
from ..sim.recording import Recording


def truth_path(bag: str | Path) -> Path:
    """Where the truth of a simulated bag is written: ``<bag>_truth.yaml`` beside it."""
    bag = Path(bag)
    return bag.with_name(f"{bag.name}_truth.yaml")


WILD_STAMP_SEC = 2**31 - 1  # s: the header stamp seconds of a glitched message (int32's largest)


def write_bag(
    recording: Recording,
    path: str | Path,
    settings: Settings,
    info: dict | None = None,
    *,
    wild_stamp_rate: float = 0.0,
    garbage_rate: float = 0.0,
    rng: np.random.Generator | None = None,
) -> Path:
    """Write ``recording`` as a bag at ``path`` on the configured topics, and its truth file
    (:func:`truth_path`); returns the truth file's path.

    ``wild_stamp_rate``: the fraction of messages of each topic (each message independently)
    whose header stamp seconds field is :data:`WILD_STAMP_SEC`, nanoseconds and log time
    left right. ``garbage_rate``: the fraction of messages (each independently) written
    instead as random bytes (half of them, of a random length up to twice the message's) or
    as the message truncated to a random shorter length (the other half), on the same
    channel at the same log time. Both draw from ``rng`` (needed when a rate is above 0);
    at 0, the default, nothing is drawn and the bag is what it was without them."""
    _check_glitch_rates(wild_stamp_rate, garbage_rate, rng)
    joints, topics, messages = _joints_and_topics(recording, settings)
    events = _events(recording)
    wild = _draw_glitches(len(events), wild_stamp_rate, rng)
    garbage = _draw_glitches(len(events), garbage_rate, rng)
    counts = {topic: {"messages": 0, "wild_stamps": 0, "garbage": 0} for topic in topics}
    with BagWriter(path) as bag:
        for topic, message in zip(topics, messages):
            bag.add_topic(topic, message)
        for (t, sensor, i), is_wild, is_garbage in zip(events, wild, garbage):
            topic = topics[sensor]
            msg = _message(recording, sensor, i, t, joints, float(settings["noise.tilt"]), bag.types)
            log_time = int(round(t * 1e9))
            counts[topic]["messages"] += 1
            if is_garbage:
                counts[topic]["garbage"] += 1
                bag.write_serialized(topic, _garbage(bag.serialize(topic, msg), rng), log_time)
                continue
            if is_wild:
                counts[topic]["wild_stamps"] += 1
                msg.header.stamp.sec = WILD_STAMP_SEC
            bag.write(topic, msg, log_time)
    glitches = {"wild_stamp_rate": float(wild_stamp_rate), "garbage_rate": float(garbage_rate), "messages": counts}
    out = truth_path(path)
    truth = _truth(recording, settings, glitches, info)
    atomic_write(out, yaml.safe_dump(truth, sort_keys=False, default_flow_style=None, width=120))
    return out


def _check_glitch_rates(wild_stamp_rate: float, garbage_rate: float, rng: np.random.Generator | None) -> None:
    """ValueError unless both rates lie in [0, 1] and ``rng`` is given where one is above 0."""
    for name, rate in (("wild_stamp_rate", wild_stamp_rate), ("garbage_rate", garbage_rate)):
        if not 0.0 <= rate <= 1.0:
            raise ValueError(f"{name} must be in [0, 1], got {rate!r}")
    if (wild_stamp_rate > 0 or garbage_rate > 0) and rng is None:
        raise ValueError("write_bag needs rng for wild_stamp_rate or garbage_rate above 0")


def _joints_and_topics(recording: Recording, settings: Settings) -> tuple[list[str], list[str], list[str]]:
    """The JointState's names (the cable joints', then any swivel encoders'), the topics by
    sensor (the JointState topic, one Imu topic per inclinometer, then the outside sensors'
    topics) and their message types, checked against what the simulator writes."""
    joints = list(settings["robot.cable_joints"])
    if len(joints) != recording.lengths.shape[1]:
        raise ValueError(
            f"the recording has {recording.lengths.shape[1]} cables, robot.cable_joints names {len(joints)}"
        )
    swivels = settings.sensors().get("swivels")
    if (recording.swivels is None) != (swivels is None):
        raise ValueError("the recording's swivel encoders and the settings' (robot.swivel_joints) differ")
    joints += list(swivels.joints) if swivels is not None else []
    streams = [stream for stream, _ in settings.sensors().streams if stream.message == IMU]
    if len(streams) != len(recording.tilt_times):
        raise ValueError(f"the recording has {len(recording.tilt_times)} inclinometers, the settings {len(streams)}")
    tilt_topics = [root_topic(stream.topic) for stream in streams]
    if any(dict(s.options).get("axis") != "x" for s in streams) or len(set(tilt_topics)) != len(tilt_topics):
        raise ValueError("the simulator writes one Imu topic per inclinometer, sensitive axis x")
    outside = [root_topic(s.topic) for s in recording.outside]
    messages = [JOINT_STATE] + [IMU] * len(tilt_topics) + [OUTSIDE_MESSAGES[s.kind] for s in recording.outside]
    return joints, [root_topic(settings["topics.joint_states"]), *tilt_topics, *outside], messages


OUTSIDE_MESSAGES = {"tracker": "geometry_msgs/msg/PointStamped", "mocap": "geometry_msgs/msg/PoseStamped"}


def _events(recording: Recording) -> list[tuple[float, int, int]]:
    """Every sample as (stamp, sensor, index), in time order (sensor 0: cables, then the
    inclinometers, then the outside sensors; index: the sample's within its sensor)."""
    events = [(t, 0, i) for i, t in enumerate(recording.length_times)]
    streams = recording.tilt_times + [s.times for s in recording.outside]
    for k, times in enumerate(streams):
        events += [(t, k + 1, i) for i, t in enumerate(times)]
    events.sort()
    return events


def _draw_glitches(n: int, rate: float, rng: np.random.Generator | None) -> np.ndarray:
    """Which of ``n`` messages (n,, bool) a glitch of this ``rate`` hits; nothing drawn at 0."""
    return rng.random(n) < rate if rate > 0 else np.zeros(n, bool)


def _message(recording: Recording, sensor: int, i: int, stamp: float, joints: list[str], noise_tilt: float, types):
    """Sample ``i`` of ``sensor`` (0: a JointState of the cables, then an inclinometer's Imu,
    whose orientation variance is ``noise_tilt`` (rad) squared, then a tracker's PointStamped
    or a mocap body's PoseStamped), stamped ``stamp`` (s)."""
    if sensor == 0:  # (the swivel encoders' angles after the lengths; no effort of theirs: NaN)
        positions, efforts = recording.lengths[i], recording.efforts[i] if recording.efforts is not None else None
        if recording.swivels is not None:
            positions = np.concatenate([positions, recording.swivels[i]])
            efforts = None if efforts is None else np.concatenate([efforts, np.full(len(recording.swivels[i]), np.nan)])
        return lengths_to_joint_state(positions, joints, stamp, types=types, efforts=efforts)
    k = sensor - 1
    if k >= len(recording.tilt_times):
        outside = recording.outside[k - len(recording.tilt_times)]
        if outside.quaternions is None:
            return point_stamped(outside.positions[i], stamp, outside.kind, types=types)
        return pose_stamped(outside.positions[i], outside.quaternions[i], stamp, outside.kind, types=types)
    return tilt_state_to_imu(
        recording.tilt_rotations[k][i],
        stamp,
        f"inclinometer_{recording.inclinometers[k] + 1}",
        specific_force=recording.tilt_force[k][i],
        orientation_variance=noise_tilt**2,
        types=types,
    )


def _truth(recording: Recording, settings: Settings, glitches: dict, info: dict | None) -> dict:
    """The truth file's content: the true geometry, the dwells held, the dropouts, the sensor
    model and the bag's ``glitches`` (rates and counts), and ``info`` on the simulation."""
    dwells = [
        {
            "start": float(a),
            "end": float(b),
            "position": p.tolist(),
            "orientation_xyzw": Rotation.from_matrix(r).as_quat(canonical=True).tolist(),  # (x, y, z, w), w >= 0
        }
        for (a, b), p, r in zip(recording.dwells, recording.position, recording.rotation)
    ]
    return {
        "truth": geometry_values(recording.truth),
        "truth_named": recording.truth.as_dict(),
        "frame_convention": settings.convention().describe(),
        "dwells": dwells,
        "dropouts": [{"sensor": _sensor_name(recording, s), "start": a, "end": b} for s, a, b in recording.dropouts],
        # Sensor model (m, rad, s; scale dimensionless) and the bag's glitches, as drawn.
        "sensors": {**recording.sensors, **glitches},
        "simulation": info or {},
    }


def _sensor_name(recording: Recording, sensor: int) -> str:
    """The name of a recorded sensor by index (0: the cables, then the inclinometers recorded)."""
    return "cables" if sensor == 0 else f"inclinometer_{recording.inclinometers[sensor - 1] + 1}"


def _garbage(data: bytes, rng: np.random.Generator) -> bytes:
    """Random bytes (up to twice as many as ``data``) or ``data`` truncated, at random."""
    if rng.random() < 0.5:
        return rng.bytes(int(rng.integers(0, 2 * len(data) + 1)))
    return data[: int(rng.integers(0, len(data)))]


def read_truth(path: str | Path):
    """The true geometry from a truth file."""
    data = yaml.safe_load(Path(path).read_text())
    return geometry_from_values(data["truth"])


def read_sensors(path: str | Path) -> dict:
    """The sensor model and glitches a truth file records (``sensors``: ``noise_cable`` m,
    ``noise_tilt`` rad, ``tilt_noise_tau`` s, ``cable_resolution`` m, ``tilt_bias`` rad and
    ``tilt_scale`` per inclinometer, ``wild_stamp_rate``, ``garbage_rate``, and ``messages``:
    per topic the counts of messages, wild stamps and garbage written); empty for truth files
    written before it was recorded."""
    data = yaml.safe_load(Path(path).read_text())
    return data.get("sensors") or {}


__all__ = ["WILD_STAMP_SEC", "read_sensors", "read_truth", "truth_path", "write_bag"]
