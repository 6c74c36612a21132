import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu, JointState

from msg_adapters.cdr import CdrError, decode_imu, decode_joint_state


def _joint_state(rng, n_names, frame):
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(rng.integers(0, 2**31)), int(rng.integers(0, 10**9))
    msg.header.frame_id = frame
    msg.name = [f"j{'x' * int(k)}" for k in rng.integers(0, 9, n_names)]
    msg.position = rng.normal(size=n_names).tolist()
    msg.velocity = rng.normal(size=int(rng.integers(0, 3))).tolist()
    msg.effort = []
    return msg


@pytest.mark.parametrize("frame", ["", "a", "ab", "abc", "base_link_long_name"])
def test_joint_state_decoder_matches_rclpy(rng, frame):
    for n in range(0, 9):
        msg = _joint_state(rng, n, frame)
        got = decode_joint_state(serialize_message(msg))
        assert got.header.stamp.sec == msg.header.stamp.sec and got.header.stamp.nanosec == msg.header.stamp.nanosec
        assert got.header.frame_id == frame
        assert list(got.name) == list(msg.name)
        assert np.array_equal(got.position, msg.position) and np.array_equal(got.velocity, msg.velocity)
        assert len(got.effort) == 0


@pytest.mark.parametrize("frame", ["", "imu", "inclinometer_2", "x" * 13])
def test_imu_decoder_matches_rclpy(rng, frame):
    msg = Imu()
    msg.header.frame_id = frame
    msg.header.stamp.sec = 12
    q = rng.normal(size=4)
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = (q / np.linalg.norm(q)).tolist()
    msg.orientation_covariance = rng.normal(size=9).tolist()
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = rng.normal(size=3).tolist()
    msg.angular_velocity_covariance = rng.normal(size=9).tolist()
    msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = rng.normal(size=3).tolist()
    msg.linear_acceleration_covariance = rng.normal(size=9).tolist()
    got = decode_imu(serialize_message(msg))
    assert got.header.frame_id == frame and got.header.stamp.sec == 12
    for field in ("orientation", "angular_velocity", "linear_acceleration"):
        for axis in ("x", "y", "z") + (("w",) if field == "orientation" else ()):
            assert getattr(getattr(got, field), axis) == getattr(getattr(msg, field), axis)
        assert np.array_equal(getattr(got, f"{field}_covariance"), getattr(msg, f"{field}_covariance"))


def test_big_endian_is_read():
    msg = JointState()
    msg.name = ["a"]
    msg.position = [1.5]
    le = serialize_message(msg)
    # Build the same message in big-endian CDR by hand: header, 1 name, 1 position, 2 empty.
    import struct

    body = struct.pack(">iI", 0, 0) + struct.pack(">I", 1) + b"\0" + b"\0" * 3
    body += struct.pack(">I", 1) + struct.pack(">I", 2) + b"a\0" + b"\0" * 2
    body += struct.pack(">I", 1) + struct.pack(">d", 1.5) + struct.pack(">II", 0, 0)  # offset 32: aligned
    got = decode_joint_state(b"\x00\x00\x00\x00" + body)
    assert got.name == ["a"] and got.position == (1.5,)
    assert decode_joint_state(le).position == (1.5,)


@pytest.mark.parametrize("cut", [0, 3, 10, 30])
def test_truncated_bytes_are_refused(cut):
    msg = JointState()
    msg.name = ["cable_1", "cable_2"]
    msg.position = [1.0, 2.0]
    data = serialize_message(msg)
    with pytest.raises(CdrError):
        decode_joint_state(data[:cut] if cut else b"")
    with pytest.raises(CdrError):
        decode_imu(serialize_message(msg))  # a JointState is too short to be an Imu


def test_unknown_encapsulation_is_refused():
    with pytest.raises(CdrError, match="encapsulation"):
        decode_imu(b"\x00\x07\x00\x00" + b"\0" * 400)
