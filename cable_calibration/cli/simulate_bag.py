"""A simulated recording written as a rosbag2 MCAP bag, with its truth beside it."""
from __future__ import annotations

from pathlib import Path

import yaml
from scipy.spatial.transform import Rotation

from msg_adapters import lengths_to_joint_state, tilt_state_to_imu

from ..io.bag_writer import BagWriter
from ..io.settings import Settings
from ..model.geometry import PARAM_NAMES
from ..io.router import IMU, JOINT_STATE
from ..io.atomic import atomic_write
from ..io.published import geometry_from_values, geometry_values
from ..sim.recording import Recording


def truth_path(bag: str | Path) -> Path:
    """Where the truth of a simulated bag is written: ``<bag>_truth.yaml`` beside it."""
    bag = Path(bag)
    return bag.with_name(f"{bag.name}_truth.yaml")


def write_bag(recording: Recording, path: str | Path, settings: Settings, info: dict | None = None) -> Path:
    """Write ``recording`` as a bag at ``path`` on the configured topics, and its truth file."""
    joints = list(settings["robot.cable_joints"])
    length_topic = settings["topics.joint_states"]
    tilt_topics = [topic for topic, _ in settings.inclinometers()]
    if any(axis != "x" for _, axis in settings.inclinometers()) or tilt_topics[0] == tilt_topics[1]:
        raise ValueError("the simulator writes one Imu topic per inclinometer, sensitive axis x")
    events = [(t, 0, i) for i, t in enumerate(recording.length_times)]
    for k in range(2):
        events += [(t, k + 1, i) for i, t in enumerate(recording.tilt_times[k])]
    events.sort()
    with BagWriter(path) as bag:
        bag.add_topic(length_topic, JOINT_STATE)
        for topic in tilt_topics:
            bag.add_topic(topic, IMU)
        for t, kind, i in events:
            if kind == 0:
                msg = lengths_to_joint_state(recording.lengths[i], joints, t, types=bag.types)
                topic = length_topic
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
                topic = tilt_topics[k]
            bag.write(topic, msg, int(round(t * 1e9)))
    truth = {
        "truth": geometry_values(recording.truth),
        "truth_named": dict(zip(PARAM_NAMES, recording.truth.to_vector().tolist())),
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
        "simulation": info or {},
    }
    out = truth_path(path)
    atomic_write(out, yaml.safe_dump(truth, sort_keys=False, default_flow_style=None, width=120))
    return out


def read_truth(path: str | Path):
    """The true geometry from a truth file."""
    data = yaml.safe_load(Path(path).read_text())
    return geometry_from_values(data["truth"])


__all__ = ["read_truth", "truth_path", "write_bag"]
