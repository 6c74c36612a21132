"""Fast encoding of the sensor messages a simulated robot publishes, the inverse of
:mod:`.cdr`: ``sensor_msgs/JointState`` and ``sensor_msgs/Imu`` as little-endian CDR bytes,
bytes that rclpy's ``deserialize_message`` turns into the very messages
:func:`.lengths_to_joint_state` and :func:`.tilt_state_to_imu` build (the tests compare them;
rclpy's own serializer leaves its padding bytes as they were in memory, so the bytes
themselves differ there, and it may add a few at the end). A publisher sends
bytes as they are (``Publisher.publish(data)``), so a simulated robot publishing hundreds of
samples a second skips building each message in Python (about a tenth of the cost).

Layout: see :mod:`.cdr` (after the 4-byte encapsulation header, each primitive aligned to
its size from the end of that header; strings a uint32 length with the NUL and the bytes;
sequences a uint32 count and the elements).
"""

from __future__ import annotations

import struct
from typing import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from .adapters import STANDARD_GRAVITY

_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian
_STAMP = struct.Struct("<iI")


def _pad(buf: bytearray, size: int) -> None:
    """Align ``buf``'s end to ``size`` bytes, counted after the encapsulation header."""
    buf += b"\x00" * (-(len(buf) - 4) % size)


def _string(buf: bytearray, text: str) -> None:
    data = text.encode("utf-8") + b"\x00"
    _pad(buf, 4)
    buf += struct.pack("<I", len(data)) + data


def _doubles(buf: bytearray, values: np.ndarray) -> None:
    _pad(buf, 4)
    buf += struct.pack("<I", len(values))
    if len(values):
        _pad(buf, 8)
        buf += np.asarray(values, dtype="<f8").tobytes()


def _stamp(stamp: float) -> tuple[int, int]:
    """A stamp (s) as (sec, nanosec), nanoseconds rounded and kept under 1e9 (as the builders)."""
    sec = int(np.floor(stamp))
    return sec, min(int(round((stamp - sec) * 1e9)), 999_999_999)


def _after_frame(frame_id: str) -> bytearray:
    """The bytes of a header after its stamp: the frame id (its offset is fixed, 8)."""
    buf = bytearray(_ENCAPSULATION + bytes(8))
    _string(buf, frame_id)
    return buf[12:]


def joint_states_cdr(
    lengths: np.ndarray,
    joint_names: Sequence[str],
    stamps: Sequence[float],
    efforts: np.ndarray | None = None,
    frame_id: str = "",
) -> list[bytes]:
    """JointStates of N samples (``lengths`` (N, m) m under ``joint_names``, ``efforts`` (N,
    m) N or None, ``stamps`` (N,) s) as CDR bytes."""
    head = bytearray(_ENCAPSULATION + bytes(8)) + _after_frame(frame_id)
    _pad(head, 4)
    head += struct.pack("<I", len(joint_names))
    for name in joint_names:
        _string(head, name)
    out = []
    for k, stamp in enumerate(stamps):
        buf = bytearray(head)
        _STAMP.pack_into(buf, 4, *_stamp(stamp))
        _doubles(buf, lengths[k])
        _doubles(buf, np.zeros(0))
        _doubles(buf, np.zeros(0) if efforts is None else efforts[k])
        out.append(bytes(buf))
    return out


def imus_cdr(
    rotations: np.ndarray,
    stamps: Sequence[float],
    frame_id: str,
    *,
    specific_force: Sequence[float] | None = None,
    orientation_variance: float = 0.0,
) -> list[bytes]:
    """The Imu messages of :func:`.tilt_state_to_imu` (orientation ``rotations`` (N, 3, 3),
    specific force along the up direction, angular velocity absent) as CDR bytes."""
    rotations = np.asarray(rotations, dtype=float).reshape(-1, 3, 3)
    if not len(rotations):
        return []
    force = np.full(len(rotations), STANDARD_GRAVITY) if specific_force is None else np.asarray(specific_force, float)
    values = np.zeros((len(rotations), 37))
    values[:, 0:4] = Rotation.from_matrix(rotations).as_quat(canonical=True)  # (x, y, z, w), w >= 0
    values[:, 4] = values[:, 8] = float(orientation_variance)  # orientation covariance: x and y
    values[:, 16] = -1.0  # angular velocity absent
    values[:, 25:28] = force[:, None] * rotations[:, 2]  # R^T e_z: the up direction in the sensor frame
    head = bytearray(_ENCAPSULATION + bytes(8)) + _after_frame(frame_id)
    _pad(head, 8)
    out = []
    for stamp, row in zip(stamps, values):
        buf = bytearray(head)
        _STAMP.pack_into(buf, 4, *_stamp(stamp))
        out.append(bytes(buf) + row.astype("<f8").tobytes())
    return out
