"""Adapters between ``sensor_msgs`` messages and numpy (metres, radians, seconds).

Frames: an Imu's orientation is that of the sensor frame in a world frame whose z axis is up
(REP 145: roll and pitch gravity-aligned, yaw arbitrary); its linear acceleration is the
specific force in the sensor frame, which at rest is +g along the up direction. The tilt of
a sensor axis e (a unit vector in the sensor frame) is the angle between e and the
horizontal plane, positive up: ``asin(z component of R e)`` from the orientation, or
``asin(e . f / |f|)`` from the specific force f.
"""
from __future__ import annotations

import functools
import math
from typing import Sequence

import numpy as np

REJECT_REASONS = (
    "missing_joint",
    "duplicate_joint",
    "length_mismatch",
    "non_finite",
    "bad_quaternion",
    "no_gravity",
    "no_tilt_source",
    "bad_stamp",
)
AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
STANDARD_GRAVITY = 9.80665


class Rejected(ValueError):
    """A message the calibration cannot use. ``reason`` is one of :data:`REJECT_REASONS`."""

    def __init__(self, reason: str, text: str):
        super().__init__(text)
        self.reason = reason


def stamp_seconds(msg) -> float:
    """The header stamp of ``msg`` in seconds."""
    stamp = msg.header.stamp
    sec, nanosec = int(stamp.sec), int(stamp.nanosec)
    if nanosec < 0 or nanosec >= 1_000_000_000:
        raise Rejected("bad_stamp", f"header stamp nanosec {nanosec} is out of range")
    return sec + nanosec * 1e-9


def joint_state_lengths(msg, joint_names: Sequence[str]) -> np.ndarray:
    """The positions (metres) of ``joint_names``, in that order, from a JointState.

    Joints are matched by name; other joints are ignored, in any order. Empty ``velocity``
    and ``effort`` are normal and not looked at.
    """
    names = msg.name
    position = msg.position
    if len(names) != len(position):
        raise Rejected("length_mismatch", f"JointState has {len(names)} names but {len(position)} positions")
    order = _joint_order(tuple(names), tuple(joint_names))
    lengths = np.array([position[i] for i in order], dtype=float)
    if not np.all(np.isfinite(lengths)):
        raise Rejected("non_finite", f"JointState positions are not finite: {lengths.tolist()}")
    return lengths


@functools.lru_cache(maxsize=64)
def _joint_order(names: tuple[str, ...], joint_names: tuple[str, ...]) -> tuple[int, ...]:
    """Where each of ``joint_names`` sits in ``names`` (cached: a stream repeats its names)."""
    index: dict[str, int] = {}
    for i, name in enumerate(names):
        if name in index:
            raise Rejected("duplicate_joint", f"JointState names joint {name!r} twice")
        index[name] = i
    missing = [j for j in joint_names if j not in index]
    if missing:
        raise Rejected("missing_joint", f"expected joints {list(joint_names)}, got {list(names)} (missing {missing})")
    return tuple(index[j] for j in joint_names)


def _axis(axis) -> tuple[float, float, float]:
    if isinstance(axis, str):
        try:
            return AXES[axis]
        except KeyError:
            raise ValueError(f"axis must be 'x', 'y', 'z' or a unit 3-vector, got {axis!r}") from None
    vec = np.asarray(axis, dtype=float)
    if vec.shape != (3,) or not np.isclose(np.linalg.norm(vec), 1.0):
        raise ValueError(f"axis must be 'x', 'y', 'z' or a unit 3-vector, got {axis!r}")
    return float(vec[0]), float(vec[1]), float(vec[2])


def imu_tilt(msg, axis="x", *, quaternion_tolerance: float = 1e-3, min_gravity: float = 0.1 * STANDARD_GRAVITY) -> float:
    """Tilt (radians) of the sensor axis ``axis`` from an Imu message.

    From the orientation where ``orientation_covariance[0] != -1``; else from the linear
    acceleration, unless that too is flagged absent (``linear_acceleration_covariance[0] == -1``).
    Scalar arithmetic on purpose: this runs once per message.
    """
    ex, ey, ez = _axis(axis)
    if msg.orientation_covariance[0] != -1.0:
        o = msg.orientation
        x, y, z, w = float(o.x), float(o.y), float(o.z), float(o.w)
        norm = math.sqrt(x * x + y * y + z * z + w * w)
        if not math.isfinite(norm):
            raise Rejected("non_finite", f"Imu orientation is not finite: {[x, y, z, w]}")
        if abs(norm - 1.0) > quaternion_tolerance:
            raise Rejected("bad_quaternion", f"Imu orientation quaternion has norm {norm:.6g}, expected 1")
        x, y, z, w = x / norm, y / norm, z / norm, w / norm
        # Bottom row of the rotation matrix: the z components of the sensor axes in the world.
        up = ex * 2 * (x * z - y * w) + ey * 2 * (y * z + x * w) + ez * (1 - 2 * (x * x + y * y))
        return math.asin(max(-1.0, min(1.0, up)))
    if msg.linear_acceleration_covariance[0] == -1.0:
        raise Rejected("no_tilt_source", "Imu has neither orientation nor linear acceleration (both flagged -1)")
    a = msg.linear_acceleration
    fx, fy, fz = float(a.x), float(a.y), float(a.z)
    norm = math.sqrt(fx * fx + fy * fy + fz * fz)
    if not math.isfinite(norm):
        raise Rejected("non_finite", f"Imu linear acceleration is not finite: {[fx, fy, fz]}")
    if norm < min_gravity:
        raise Rejected("no_gravity", f"Imu linear acceleration {norm:.3g} m/s^2 is too small to give a tilt (free fall or no data)")
    return math.asin(max(-1.0, min(1.0, (ex * fx + ey * fy + ez * fz) / norm)))


def _set_stamp(header, stamp: float) -> None:
    sec = int(np.floor(stamp))
    header.stamp.sec = sec
    header.stamp.nanosec = min(int(round((stamp - sec) * 1e9)), 999_999_999)


def lengths_to_joint_state(lengths: Sequence[float], joint_names: Sequence[str], stamp: float, frame_id: str = ""):
    """A ``sensor_msgs/JointState`` holding cable lengths (metres) under ``joint_names``."""
    from sensor_msgs.msg import JointState

    msg = JointState()
    _set_stamp(msg.header, stamp)
    msg.header.frame_id = frame_id
    msg.name = list(joint_names)
    msg.position = [float(v) for v in lengths]
    return msg


def tilt_state_to_imu(
    rotation: np.ndarray,
    stamp: float,
    frame_id: str,
    *,
    specific_force: float = STANDARD_GRAVITY,
    orientation_variance: float = 0.0,
):
    """A ``sensor_msgs/Imu`` whose orientation is ``rotation`` (sensor frame to an up-z world
    frame) and whose linear acceleration agrees with it: the specific force of magnitude
    ``specific_force`` (m/s^2) along the world's up direction, in the sensor frame. Angular
    velocity is flagged absent."""
    from scipy.spatial.transform import Rotation
    from sensor_msgs.msg import Imu

    rotation = np.asarray(rotation, dtype=float)
    msg = Imu()
    _set_stamp(msg.header, stamp)
    msg.header.frame_id = frame_id
    q = Rotation.from_matrix(rotation).as_quat(canonical=True)  # (x, y, z, w), w >= 0
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = (float(v) for v in q)
    msg.orientation_covariance = [orientation_variance, 0.0, 0.0, 0.0, orientation_variance, 0.0, 0.0, 0.0, 0.0]
    f = specific_force * rotation[2]  # R^T e_z: the up direction in the sensor frame
    msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = (float(v) for v in f)
    msg.angular_velocity_covariance[0] = -1.0
    return msg
