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

from msg_adapters import lengths_to_joint_state, tilt_state_to_imu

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
    for name, rate in (("wild_stamp_rate", wild_stamp_rate), ("garbage_rate", garbage_rate)):
        if not 0.0 <= rate <= 1.0:
            raise ValueError(f"{name} must be in [0, 1], got {rate!r}")
    if (wild_stamp_rate > 0 or garbage_rate > 0) and rng is None:
        raise ValueError("write_bag needs rng for wild_stamp_rate or garbage_rate above 0")
    joints = list(settings["robot.cable_joints"])
    if len(joints) != recording.lengths.shape[1]:
        raise ValueError(f"the recording has {recording.lengths.shape[1]} cables, robot.cable_joints names {len(joints)}")
    length_topic = root_topic(settings["topics.joint_states"])
    tilt_topics = [root_topic(topic) for topic, _ in settings.inclinometers()]
    if any(axis != "x" for _, axis in settings.inclinometers()) or tilt_topics[0] == tilt_topics[1]:
        raise ValueError("the simulator writes one Imu topic per inclinometer, sensitive axis x")
    events = [(t, 0, i) for i, t in enumerate(recording.length_times)]
    for k in range(2):
        events += [(t, k + 1, i) for i, t in enumerate(recording.tilt_times[k])]
    events.sort()
    wild = rng.random(len(events)) < wild_stamp_rate if wild_stamp_rate > 0 else np.zeros(len(events), bool)
    garbage = rng.random(len(events)) < garbage_rate if garbage_rate > 0 else np.zeros(len(events), bool)
    topics = [length_topic, *tilt_topics]
    counts = {topic: {"messages": 0, "wild_stamps": 0, "garbage": 0} for topic in topics}
    with BagWriter(path) as bag:
        bag.add_topic(length_topic, JOINT_STATE)
        for topic in tilt_topics:
            bag.add_topic(topic, IMU)
        for n, (t, kind, i) in enumerate(events):
            if kind == 0:
                efforts = recording.efforts[i] if recording.efforts is not None else None
                msg = lengths_to_joint_state(recording.lengths[i], joints, t, types=bag.types, efforts=efforts)
            else:
                k = kind - 1
                msg = tilt_state_to_imu(
                    recording.tilt_rotations[k][i],
                    t,
                    f"inclinometer_{k + 1}",
                    specific_force=recording.tilt_force[k][i],
                    orientation_variance=float(settings["noise.tilt"]) ** 2,
                    types=bag.types,
                )
            topic = topics[kind]
            log_time = int(round(t * 1e9))
            counts[topic]["messages"] += 1
            if garbage[n]:
                counts[topic]["garbage"] += 1
                bag.write_serialized(topic, _garbage(bag.serialize(topic, msg), rng), log_time)
                continue
            if wild[n]:
                counts[topic]["wild_stamps"] += 1
                msg.header.stamp.sec = WILD_STAMP_SEC
            bag.write(topic, msg, log_time)
    truth = {
        "truth": geometry_values(recording.truth),
        "truth_named": recording.truth.as_dict(),
        "frame_convention": settings.convention().describe(),
        "dwells": [
            {
                "start": float(a),
                "end": float(b),
                "position": p.tolist(),
                "orientation_xyzw": Rotation.from_matrix(r).as_quat(canonical=True).tolist(),  # (x, y, z, w), w >= 0
            }
            for (a, b), p, r in zip(recording.dwells, recording.position, recording.rotation)
        ],
        "dropouts": [{"sensor": ["cables", "inclinometer_1", "inclinometer_2"][s], "start": a, "end": b} for s, a, b in recording.dropouts],
        # Sensor model (m, rad, s; scale dimensionless) and the bag's glitches, as drawn.
        "sensors": {
            **recording.sensors,
            "wild_stamp_rate": float(wild_stamp_rate),
            "garbage_rate": float(garbage_rate),
            "messages": counts,
        },
        "simulation": info or {},
    }
    out = truth_path(path)
    atomic_write(out, yaml.safe_dump(truth, sort_keys=False, default_flow_style=None, width=120))
    return out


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
