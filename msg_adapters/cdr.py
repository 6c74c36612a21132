"""Fast decoding of the two message types the calibration reads from bags.

rosbag2 stores messages as CDR (XCDR1, the ROS 2 default). Decoding with
``rclpy.serialization.deserialize_message`` costs 17-28 us per message here, which alone
would spend most of replay's budget; these decoders read the same bytes with ``struct`` and
return light objects with the messages' field names (``msg.header.stamp.sec``,
``msg.position``, ``msg.orientation.w`` ...), so the adapters take them exactly as they take
rclpy messages. Tests compare them with rclpy on many messages.
"""
from __future__ import annotations

import struct
from types import SimpleNamespace

_ENDIAN = {b"\x00\x00": ">", b"\x00\x01": "<"}  # CDR big endian, CDR little endian


class CdrError(ValueError):
    """Bytes that are not a CDR message of the expected type."""


class _Reader:
    __slots__ = ("buf", "pos", "end")

    def __init__(self, data: bytes):
        if len(data) < 4:
            raise CdrError(f"{len(data)} bytes: too short for a CDR message")
        try:
            self.end = _ENDIAN[bytes(data[:2])]
        except KeyError:
            raise CdrError(f"unsupported CDR encapsulation {bytes(data[:2]).hex()} (expected 0000 or 0001)") from None
        self.buf = memoryview(data)[4:]  # offsets are aligned from after the encapsulation header
        self.pos = 0

    def _align(self, n: int) -> None:
        self.pos += (-self.pos) % n

    def _take(self, fmt: str, size: int, align: int):
        self._align(align)
        if self.pos + size > len(self.buf):
            raise CdrError("message ends early (truncated or of another type)")
        out = struct.unpack_from(self.end + fmt, self.buf, self.pos)
        self.pos += size
        return out

    def uint32(self) -> int:
        return self._take("I", 4, 4)[0]

    def string(self) -> str:
        n = self.uint32()
        if n == 0 or self.pos + n > len(self.buf):
            raise CdrError("bad string length (truncated or of another type)")
        raw = bytes(self.buf[self.pos : self.pos + n - 1])  # drop the terminating NUL
        self.pos += n
        return raw.decode("utf-8", errors="replace")

    def doubles(self, n: int) -> tuple[float, ...]:
        return self._take(f"{n}d", 8 * n, 8) if n else ()

    def double_sequence(self) -> tuple[float, ...]:
        n = self.uint32()
        if n > (len(self.buf) - self.pos) // 8 + 1:
            raise CdrError("sequence longer than the message (truncated or of another type)")
        return self.doubles(n)

    def header(self) -> SimpleNamespace:
        sec, nanosec = self._take("iI", 8, 4)
        return SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nanosec), frame_id=self.string())


def decode_joint_state(data: bytes) -> SimpleNamespace:
    """``sensor_msgs/msg/JointState`` from CDR bytes."""
    return _joint_state(_Reader(data))


def _joint_state(r: _Reader) -> SimpleNamespace:
    header = r.header()
    count = r.uint32()
    if count > len(r.buf):
        raise CdrError("name sequence longer than the message (truncated or of another type)")
    names = [r.string() for _ in range(count)]
    return SimpleNamespace(
        header=header,
        name=names,
        position=r.double_sequence(),
        velocity=r.double_sequence(),
        effort=r.double_sequence(),
    )


def _vector(values) -> SimpleNamespace:
    return SimpleNamespace(x=values[0], y=values[1], z=values[2])


def decode_imu(data: bytes) -> SimpleNamespace:
    """``sensor_msgs/msg/Imu`` from CDR bytes."""
    return _imu(_Reader(data))


def _imu(r: _Reader) -> SimpleNamespace:
    header = r.header()
    # orientation (4), its covariance (9), angular velocity (3) and covariance (9), linear
    # acceleration (3) and covariance (9): 37 doubles in a row, aligned once.
    v = r.doubles(37)
    return SimpleNamespace(
        header=header,
        orientation=SimpleNamespace(x=v[0], y=v[1], z=v[2], w=v[3]),
        orientation_covariance=v[4:13],
        angular_velocity=_vector(v[13:16]),
        angular_velocity_covariance=v[16:25],
        linear_acceleration=_vector(v[25:28]),
        linear_acceleration_covariance=v[28:37],
    )


DECODERS = {"sensor_msgs/msg/JointState": decode_joint_state, "sensor_msgs/msg/Imu": decode_imu}
_PARSERS = {"sensor_msgs/msg/JointState": _joint_state, "sensor_msgs/msg/Imu": _imu}


def cdr_size(data: bytes, type_name: str) -> int:
    """Bytes the CDR message really takes (encapsulation header included).

    ``rclpy.serialization.serialize_message`` returns its buffer with bytes past the end of
    the message (8 were seen with Fast DDS); a DDS payload, and what ``ros2 bag record``
    stores, ends with the message. Readers such as rosbags refuse more than 3 trailing bytes.
    """
    reader = _Reader(data)
    _PARSERS[type_name](reader)
    return 4 + reader.pos
