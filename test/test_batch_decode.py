"""A chunk's messages decoded at once (intake/batch_decode, msg_adapters.batch) give the
one-message path's samples to the last bit, and leave to it every message it would reject
or cannot read in bulk."""

from pathlib import Path

import numpy as np
import pytest

from cable_calibration.intake.batch_decode import BatchDecoder
from cable_calibration.intake.router import MessageRouter
from cable_calibration.io.bag_reader import read_batches
from cable_calibration.io.settings import Settings
from cable_calibration.online.calibrator import Calibrator
from msg_adapters import Rejected, imu_tilt, joint_state_efforts, joint_state_lengths, stamp_seconds
from msg_adapters.cdr import DECODERS

ROOT = Path(__file__).resolve().parents[1]


def _router(robot: str) -> MessageRouter:
    settings = Settings.from_file(ROOT / "config" / f"{robot}_robot.yaml")
    return MessageRouter(Calibrator(settings.calibrator_config()), settings)


def _one_message(router: MessageRouter, topic: str, data):
    """What the one-message path makes of a message: its sample, or None if rejected."""
    msg = DECODERS[router.topics()[topic]](data)
    try:
        stamp = stamp_seconds(msg)
        if topic == router.length_topic:
            efforts = joint_state_efforts(msg, router.joints) if router.wants_efforts else None
            return stamp, joint_state_lengths(msg, router.joints), efforts
        return stamp, [(k, imu_tilt(msg, **options)) for k, _, options in router.stream_topics[topic][1]]
    except Rejected:
        return None


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.tobytes() == b.tobytes()
    if isinstance(a, (tuple, list)):
        return type(a) is type(b) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and (a == b or (a != a and b != b))


@pytest.mark.parametrize("robot", ["paper", "eight_cable"])
def test_the_bundled_bags_decode_in_bulk_as_one_by_one(robot):
    router = _router(robot)
    batches = BatchDecoder(router)
    n = bulk = 0
    for batch in read_batches(ROOT / "bags" / f"{robot}_robot", router.topics()):
        for (topic, _, data), sample in zip(batch, batches.samples(batch)):
            n += 1
            if sample is not None:
                bulk += 1
                assert _same(sample, _one_message(router, topic, data))
    assert bulk == n > 0  # every message of a clean recording is read in bulk


def damaged_joint_states(rng, joints, stamps, first: int) -> list[bytearray]:
    """JointState messages (CDR) of ``joints`` at ``stamps`` (s), lengths about 0.9 m drawn from
    ``rng``; the five from index ``first`` on damaged one way each: a NaN length, a nanosec out
    of range, truncated, big endian, other joint names."""
    from msg_adapters.cdr_encode import joint_states_cdr

    m = len(joints)
    js = [bytearray(d) for d in joint_states_cdr(0.9 + rng.normal(0, 0.01, (len(stamps), m)), joints, stamps)]
    js[first][-8 * m - 8 : -8 * m] = np.float64(np.nan).tobytes()  # the first length (m doubles, two empty sequences)
    js[first + 1][8:12] = (2_000_000_000).to_bytes(4, "little")  # nanosec out of range
    js[first + 2] = js[first + 2][:-3]  # truncated
    js[first + 3][1] = 0  # big endian
    js[first + 4] = bytearray(joint_states_cdr(np.full((1, m), 0.9), [*joints[1:], "cable_x"], stamps[:1])[0])
    return js


def test_messages_to_judge_or_of_another_layout_are_left_to_the_one_message_path():
    from msg_adapters.batch import imu_tilt_arrays, joint_state_arrays
    from msg_adapters.cdr_encode import imus_cdr

    rng = np.random.default_rng(0)
    joints = [f"cable_{i}" for i in range(1, 7)]
    stamps = 100.0 + 0.01 * np.arange(8)
    js = damaged_joint_states(rng, joints, stamps, 1)
    ok, got_stamps, lengths, _ = joint_state_arrays([bytes(d) for d in js], joints, False)
    assert ok.tolist() == [True, False, False, False, False, False, True, True]
    for i in (0, 6, 7):
        msg = DECODERS["sensor_msgs/msg/JointState"](bytes(js[i]))
        assert (
            got_stamps[i] == stamp_seconds(msg) and lengths[i].tobytes() == joint_state_lengths(msg, joints).tobytes()
        )

    turns = np.array([np.eye(3)] * 6)
    imu = [bytearray(d) for d in imus_cdr(turns, stamps[:6], "imu")]
    imu[1][-37 * 8 : -36 * 8] = np.float64(1.5).tobytes()  # quaternion x: off norm
    imu[2] = bytearray(imus_cdr(turns[:1], stamps[:1], "another_frame")[0])
    ok, _, tilts = imu_tilt_arrays([bytes(d) for d in imu], ["x"])
    assert ok.tolist() == [True, False, False, True, True, True]
    assert tilts[0, 0] == imu_tilt(DECODERS["sensor_msgs/msg/Imu"](bytes(imu[0])), axis="x")


def test_messages_sliced_from_one_buffer_decode_as_a_list_of_them():
    from msg_adapters.batch import Slices, imu_tilt_arrays, joint_state_arrays
    from msg_adapters.cdr_encode import imus_cdr

    def sliced(messages: list[bytes]) -> Slices:  # each after 5 bytes of something else
        starts = 5 + np.cumsum([0] + [len(d) + 5 for d in messages[:-1]])
        buffer = b"".join(b"\x07" * 5 + d for d in messages)
        return Slices(buffer, starts, starts + np.array([len(d) for d in messages]))

    rng = np.random.default_rng(1)
    joints = [f"cable_{i}" for i in range(1, 7)]
    js = [bytes(d) for d in damaged_joint_states(rng, joints, 100.0 + 0.01 * np.arange(8), 2)]
    assert [bytes(d) for d in sliced(js)] == js
    for a, b in zip(joint_state_arrays(sliced(js), joints, False)[:3], joint_state_arrays(js, joints, False)[:3]):
        assert a.tobytes() == b.tobytes()
    imu = [bytes(d) for d in imus_cdr(np.array([np.eye(3)] * 4), 100.0 + 0.01 * np.arange(4), "imu")]
    imu[1] = imu[1][:-3]
    for a, b in zip(imu_tilt_arrays(sliced(imu), ["x", "y"]), imu_tilt_arrays(imu, ["x", "y"])):
        assert a.tobytes() == b.tobytes()
