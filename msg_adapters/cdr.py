"""Fast decoding of the message types the calibration reads from bags.

rosbag2 stores messages as CDR (XCDR1, the ROS 2 default). These decoders read the bytes with
precompiled ``struct`` formats and return light objects with the messages' field names
(``msg.header.stamp.sec``, ``msg.position``, ``msg.orientation.w`` ...), so the adapters take
them exactly as they take rclpy messages. Tests compare them with rclpy on many messages.

Kept because the libraries are slower where replay spends its time: ``python bench/replay.py``
decodes the bag's messages with each in the same run; one run (2-minute bag, 13k JointState
and 26k Imu, two shared cores), per message: these 5.4 us (JointState) and 6.7 us (Imu),
rosbags' ``typestore.deserialize_cdr`` 14.6 and 13.3 us (2.7 and 2.0 times), rclpy's
``deserialize_message`` 27.0 and 38.5 us (5.0 and 5.7 times).

CDR layout: after the 4-byte encapsulation header (``00 01`` little endian, ``00 00`` big
endian), each primitive is aligned to its size, counted from the end of that header; strings
are a uint32 length (with the terminating NUL) and the bytes; sequences a uint32 count and the
elements.
"""

from __future__ import annotations

import struct
from types import SimpleNamespace


class CdrError(ValueError):
    """Bytes that are not a CDR message of the expected type."""


class _Formats:
    def __init__(self, order: str):
        self.u32 = struct.Struct(order + "I")
        self.stamp = struct.Struct(order + "iI")
        self.imu = struct.Struct(order + "37d")
        self.point = struct.Struct(order + "3d")
        self.pose = struct.Struct(order + "7d")
        self.order = order


_FORMATS = {b"\x00\x00": _Formats(">"), b"\x00\x01": _Formats("<")}


def _open(data) -> tuple[memoryview, _Formats]:
    if len(data) < 4:
        raise CdrError(f"{len(data)} bytes: too short for a CDR message")
    fmt = _FORMATS.get(bytes(data[:2]))
    if fmt is None:
        raise CdrError(f"unsupported CDR encapsulation {bytes(data[:2]).hex()} (expected 0000 or 0001)")
    return memoryview(data)[4:], fmt


def _header(buf: memoryview, fmt: _Formats) -> tuple[SimpleNamespace, int]:
    """The std_msgs/Header at offset 0; returns it and the offset after it."""
    sec, nanosec = fmt.stamp.unpack_from(buf, 0)
    frame, pos = _string(buf, fmt, 8)
    return SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nanosec), frame_id=frame), pos


def _string(buf: memoryview, fmt: _Formats, pos: int) -> tuple[str, int]:
    pos += -pos & 3
    (n,) = fmt.u32.unpack_from(buf, pos)
    pos += 4
    if n == 0 or pos + n > len(buf):
        raise CdrError("bad string length (truncated or of another type)")
    return bytes(buf[pos : pos + n - 1]).decode("utf-8", errors="replace"), pos + n


def _doubles(buf: memoryview, fmt: _Formats, pos: int) -> tuple[tuple[float, ...], int]:
    pos += -pos & 3
    (n,) = fmt.u32.unpack_from(buf, pos)
    pos += 4
    if n == 0:
        return (), pos
    pos += -pos & 7
    if pos + 8 * n > len(buf):
        raise CdrError("sequence longer than the message (truncated or of another type)")
    return struct.unpack_from(f"{fmt.order}{n}d", buf, pos), pos + 8 * n


# A joint-state stream sends the same names in every message: the last names block seen is
# kept, and a message whose bytes there are the same reuses its parsed list (same object).
_last_names: tuple[bytes, list[str]] = (b"", [])


def _joint_state(buf: memoryview, fmt: _Formats) -> tuple[SimpleNamespace, int]:
    global _last_names
    try:
        header, pos = _header(buf, fmt)
        pos += -pos & 3
        block, names = _last_names
        if block and buf[pos : pos + len(block)] == block:
            pos += len(block)
        else:
            start = pos
            (count,) = fmt.u32.unpack_from(buf, pos)
            pos += 4
            if count > len(buf):
                raise CdrError("name sequence longer than the message (truncated or of another type)")
            names = []
            for _ in range(count):
                name, pos = _string(buf, fmt, pos)
                names.append(name)
            _last_names = (bytes(buf[start:pos]), names)
        position, pos = _doubles(buf, fmt, pos)
        velocity, pos = _doubles(buf, fmt, pos)
        effort, pos = _doubles(buf, fmt, pos)
    except struct.error as err:
        raise CdrError(f"message ends early (truncated or of another type): {err}") from None
    return SimpleNamespace(header=header, name=names, position=position, velocity=velocity, effort=effort), pos


def _imu(buf: memoryview, fmt: _Formats) -> tuple[SimpleNamespace, int]:
    try:
        header, pos = _header(buf, fmt)
        pos += -pos & 7
        # orientation (4), its covariance (9), angular velocity (3) and covariance (9),
        # linear acceleration (3) and covariance (9): 37 doubles in a row.
        v = fmt.imu.unpack_from(buf, pos)
    except struct.error as err:
        raise CdrError(f"message ends early (truncated or of another type): {err}") from None
    msg = SimpleNamespace(
        header=header,
        orientation=SimpleNamespace(x=v[0], y=v[1], z=v[2], w=v[3]),
        orientation_covariance=v[4:13],
        angular_velocity=SimpleNamespace(x=v[13], y=v[14], z=v[15]),
        angular_velocity_covariance=v[16:25],
        linear_acceleration=SimpleNamespace(x=v[25], y=v[26], z=v[27]),
        linear_acceleration_covariance=v[28:37],
    )
    return msg, pos + 8 * 37


def _fixed(buf: memoryview, fmt: _Formats, layout: struct.Struct) -> tuple[SimpleNamespace, tuple[float, ...]]:
    """A header, then doubles of a fixed ``layout`` (aligned to 8)."""
    try:
        header, pos = _header(buf, fmt)
        return header, layout.unpack_from(buf, pos + (-pos & 7))
    except struct.error as err:
        raise CdrError(f"message ends early (truncated or of another type): {err}") from None


def decode_point_stamped(data: bytes) -> SimpleNamespace:
    """``geometry_msgs/msg/PointStamped`` from CDR bytes."""
    buf, fmt = _open(data)
    header, v = _fixed(buf, fmt, fmt.point)
    return SimpleNamespace(header=header, point=SimpleNamespace(x=v[0], y=v[1], z=v[2]))


def decode_pose_stamped(data: bytes) -> SimpleNamespace:
    """``geometry_msgs/msg/PoseStamped`` from CDR bytes (position, then orientation x y z w)."""
    buf, fmt = _open(data)
    header, v = _fixed(buf, fmt, fmt.pose)
    pose = SimpleNamespace(
        position=SimpleNamespace(x=v[0], y=v[1], z=v[2]), orientation=SimpleNamespace(x=v[3], y=v[4], z=v[5], w=v[6])
    )
    return SimpleNamespace(header=header, pose=pose)


def decode_joint_state(data: bytes) -> SimpleNamespace:
    """``sensor_msgs/msg/JointState`` from CDR bytes."""
    return _joint_state(*_open(data))[0]


def decode_imu(data: bytes) -> SimpleNamespace:
    """``sensor_msgs/msg/Imu`` from CDR bytes."""
    return _imu(*_open(data))[0]


DECODERS = {
    "sensor_msgs/msg/JointState": decode_joint_state,
    "sensor_msgs/msg/Imu": decode_imu,
    "geometry_msgs/msg/PointStamped": decode_point_stamped,
    "geometry_msgs/msg/PoseStamped": decode_pose_stamped,
}
