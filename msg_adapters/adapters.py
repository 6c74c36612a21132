"""Adapters between ``sensor_msgs`` and ``geometry_msgs`` messages and numpy (metres, radians, seconds).

Frames: an Imu's orientation is that of the sensor frame in a world frame whose z axis is up
(REP 145: roll and pitch gravity-aligned, yaw arbitrary); its linear acceleration is the
specific force in the sensor frame, which at rest is +g along the up direction. The tilt of
a sensor axis e (a unit vector in the sensor frame) is the angle between e and the
horizontal plane, positive up: ``asin(z component of R e)`` from the orientation, or
``asin(e . f / |f|)`` from the specific force f.

The builders (:func:`lengths_to_joint_state`, :func:`tilt_state_to_imu`) make rclpy messages,
or, given ``types`` (a mapping from type name to message class, such as a rosbags typestore's
``types``), messages of those classes: what a bag writer serializes without rclpy.
"""

from __future__ import annotations

import importlib
import math
from functools import partial
from typing import Callable, Mapping, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
# m/s^2, the standard gravity (CGPM 1901). The same value as the engine's
# cable_calibration.model.kinematics.GRAVITY, which is the source: neither package may import
# the other (see .importlinter), and test/test_adapters.py checks that they agree.
STANDARD_GRAVITY = 9.80665


class Rejected(ValueError):
    """A message the calibration cannot use. ``reason`` is a short code for counting:
    ``missing_joint``, ``duplicate_joint``, ``length_mismatch``, ``non_finite``,
    ``bad_quaternion``, ``no_gravity``, ``no_tilt_source``, ``bad_stamp``, ``missing_swivel_joint`` or
    ``non_finite_swivel``."""

    def __init__(self, reason: str, text: str):
        super().__init__(text)
        self.reason = reason


NANOSEC_LIMIT = 1_000_000_000  # a stamp's nanosec must be below this (one second)


def stamp_seconds(msg) -> float:
    """The header stamp of ``msg`` in seconds (sec + nanosec * 1e-9)."""
    stamp = msg.header.stamp
    sec, nanosec = int(stamp.sec), int(stamp.nanosec)
    if nanosec < 0 or nanosec >= NANOSEC_LIMIT:
        raise Rejected("bad_stamp", f"header stamp nanosec {nanosec} is out of range")
    return sec + nanosec * 1e-9


def joint_state_lengths(msg, joint_names: Sequence[str]) -> np.ndarray:
    """The positions (metres) of ``joint_names``, in that order, from a JointState.

    Joints are matched by name; other joints are ignored, in any order. Empty ``velocity``
    and ``effort`` are normal and not looked at. Not cached: for six cables looking the names
    up costs about a microsecond (the decoder of :mod:`msg_adapters.cdr` keeps the one names
    cache, of the parsed names, which costs more).
    """
    names = msg.name
    position = msg.position
    if len(names) != len(position):
        raise Rejected("length_mismatch", f"JointState has {len(names)} names but {len(position)} positions")
    if len(set(names)) != len(names):
        twice = next(name for i, name in enumerate(names) if name in names[:i])
        raise Rejected("duplicate_joint", f"JointState names joint {twice!r} twice")
    try:
        lengths = np.array([position[names.index(j)] for j in joint_names], dtype=float)
    except ValueError:
        missing = [j for j in joint_names if j not in names]
        raise Rejected(
            "missing_joint", f"expected joints {list(joint_names)}, got {list(names)} (missing {missing})"
        ) from None
    if not np.isfinite(lengths).all():
        raise Rejected("non_finite", f"JointState positions are not finite: {lengths.tolist()}")
    return lengths


def joint_state_angles(msg, joint_names: Sequence[str]) -> np.ndarray:
    """The positions (radians) of the angle joints ``joint_names`` (a robot's swivel
    encoders), in that order, from the cables' JointState, read after
    :func:`joint_state_lengths` accepted the message (names checked there). A name missing is
    ``missing_swivel_joint``, a position not finite ``non_finite_swivel``: rejected as a
    sample of these joints alone."""
    names, position = msg.name, msg.position
    try:
        angles = np.array([position[names.index(j)] for j in joint_names], dtype=float)
    except ValueError:
        missing = [j for j in joint_names if j not in names]
        raise Rejected("missing_swivel_joint", f"JointState lacks the angle joints {missing}") from None
    if not np.isfinite(angles).all():
        raise Rejected("non_finite_swivel", f"JointState angle positions are not finite: {angles.tolist()}")
    return angles


def joint_state_efforts(msg, joint_names: Sequence[str]) -> np.ndarray | None:
    """The efforts (for cable robots the cables' tensions, newtons) of ``joint_names``, in
    that order, or None when the JointState carries none (empty ``effort``: a driver
    without force sensors) or not for every one of these joints (a NaN). Call after
    :func:`joint_state_lengths` accepted the message (the names are checked there); an
    ``effort`` that is neither empty nor one per name is rejected as ``effort_mismatch``."""
    effort = msg.effort
    if len(effort) == 0:
        return None
    names = msg.name
    if len(effort) != len(names):
        raise Rejected("effort_mismatch", f"JointState has {len(names)} names but {len(effort)} efforts")
    values = np.array([effort[names.index(j)] for j in joint_names], dtype=float)
    return values if np.isfinite(values).all() else None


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


def imu_tilt(
    msg, axis="x", *, quaternion_tolerance: float = 1e-3, min_gravity: float = 0.1 * STANDARD_GRAVITY
) -> float:
    """Tilt (radians) of the sensor axis ``axis`` from an Imu message.

    From the orientation where ``orientation_covariance[0] != -1``; else from the linear
    acceleration, unless that too is flagged absent (``linear_acceleration_covariance[0] == -1``).
    """
    o, a = msg.orientation, msg.linear_acceleration
    reading = (
        float(o.x),
        float(o.y),
        float(o.z),
        float(o.w),
        msg.orientation_covariance[0],
        float(a.x),
        float(a.y),
        float(a.z),
        msg.linear_acceleration_covariance[0],
    )
    return axis_tilts((_axis(axis),), reading, quaternion_tolerance, min_gravity)[0]


def one_axis_tilt(axis: tuple[float, float, float]) -> Callable[[tuple, float, float], float]:
    """The tilt (radians) of the one unit sensor axis ``axis`` (3 floats) as a function of an
    Imu's reading, the quaternion tolerance and the least gravity (as :func:`axis_tilts`
    takes them), bound once by a reader: :func:`coordinate_tilt` for a coordinate axis (the
    usual case, 'x', 'y' or 'z', either way, its zeros of either sign), else
    :func:`axis_tilts` of that axis alone. The same float either way."""
    nonzero = [k for k, e in enumerate(axis) if e != 0.0]
    if len(nonzero) == 1 and abs(axis[nonzero[0]]) == 1.0:
        return partial(coordinate_tilt, tuple(axis), nonzero[0])
    return partial(_one_of_axis_tilts, (tuple(axis),))


def _one_of_axis_tilts(axes, reading: tuple, quaternion_tolerance: float, min_gravity: float) -> float:
    """:func:`axis_tilts` of one axis (``axes``: that axis alone), its one tilt."""
    return axis_tilts(axes, reading, quaternion_tolerance, min_gravity)[0]


def _orientation_norm(x: float, y: float, z: float, w: float, quaternion_tolerance: float) -> float:
    """The norm of an orientation quaternion, which must be finite and within
    ``quaternion_tolerance`` of 1."""
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm):
        raise Rejected("non_finite", f"Imu orientation is not finite: {[x, y, z, w]}")
    if abs(norm - 1.0) > quaternion_tolerance:
        raise Rejected("bad_quaternion", f"Imu orientation quaternion has norm {norm:.6g}, expected 1")
    return norm


def _gravity_norm(fx: float, fy: float, fz: float, acceleration_flag: float, min_gravity: float) -> float:
    """The norm (m/s^2) of a specific force, which must be there (its covariance's first
    element not -1), finite and at least ``min_gravity``."""
    if acceleration_flag == -1.0:
        raise Rejected("no_tilt_source", "Imu has neither orientation nor linear acceleration (both flagged -1)")
    norm = math.sqrt(fx * fx + fy * fy + fz * fz)
    if not math.isfinite(norm):
        raise Rejected("non_finite", f"Imu linear acceleration is not finite: {[fx, fy, fz]}")
    if norm < min_gravity:
        raise Rejected(
            "no_gravity",
            f"Imu linear acceleration {norm:.3g} m/s^2 is too small to give a tilt (free fall or no data)",
        )
    return norm


def axis_tilts(axes, reading: tuple, quaternion_tolerance: float, min_gravity: float) -> list[float]:
    """The tilt (radians) of each unit sensor axis of ``axes`` (3 floats each) as
    :func:`imu_tilt` says, from an Imu's ``reading``: the orientation (x, y, z, w), the first
    element of its covariance (-1: absent), the linear acceleration (x, y, z; m/s^2) and the
    first element of its covariance, Python floats in the order of the message's bytes.
    Scalar arithmetic on purpose, and the checks once for all axes: this runs once per
    message (the one-message path and :mod:`.known_layout` alike)."""
    x, y, z, w, orientation_flag, fx, fy, fz, acceleration_flag = reading
    if orientation_flag != -1.0:
        norm = _orientation_norm(x, y, z, w, quaternion_tolerance)
        x = x / norm  # (one statement each: no tuple built and taken apart)
        y = y / norm
        z = z / norm
        w = w / norm
        # Bottom row of the rotation matrix: the z components of the sensor axes in the world
        # (divided by 1 below: exact, so the one loop serves both sources).
        ux = 2 * (x * z - y * w)
        uy = 2 * (y * z + x * w)
        uz = 1 - 2 * (x * x + y * y)
        scale = 1.0
    else:
        scale = _gravity_norm(fx, fy, fz, acceleration_flag, min_gravity)
        ux, uy, uz = fx, fy, fz  # the specific force's direction: up
    tilts = []
    for ex, ey, ez in axes:  # (a loop and comparisons: a comprehension and min/max cost three times as much)
        up = (ex * ux + ey * uy + ez * uz) / scale  # finite: the checks above
        tilts.append(math.asin(-1.0 if up < -1.0 else 1.0 if up > 1.0 else up))
    return tilts


def coordinate_tilt(
    axis: tuple[float, float, float], coordinate: int, reading: tuple, quaternion_tolerance: float, min_gravity: float
) -> float:
    """The tilt (radians) of the sensor axis ``axis``, the coordinate axis ``coordinate`` (0, 1,
    2: x, y, z) either way (``axis[coordinate]`` 1.0 or -1.0, the others zeros of either sign),
    from an Imu's ``reading``, as :func:`axis_tilts` gives it for that axis, to the last bit, in
    about half its time: only the one component of the bottom row (or of the specific force)
    is reckoned. :func:`axis_tilts`' dot product with the axis adds the zeros' products with
    the other two components to ``axis[coordinate] *`` this one: exact, but for the sign of a
    zero sum, so a zero component goes :func:`axis_tilts` itself."""
    x, y, z, w, orientation_flag, fx, fy, fz, acceleration_flag = reading
    sign = axis[coordinate]
    if orientation_flag != -1.0:
        norm = _orientation_norm(x, y, z, w, quaternion_tolerance)
        x = x / norm
        y = y / norm
        z = z / norm
        w = w / norm
        # the bottom row's component, as axis_tilts reckons it (divided by 1 there: exact)
        if coordinate == 0:
            component = 2 * (x * z - y * w)
        elif coordinate == 1:
            component = 2 * (y * z + x * w)
        else:
            component = 1 - 2 * (x * x + y * y)
        up = sign * component
    else:
        component = (fx, fy, fz)[coordinate]
        up = sign * component / _gravity_norm(fx, fy, fz, acceleration_flag, min_gravity)
    if component == 0.0:
        return axis_tilts((axis,), reading, quaternion_tolerance, min_gravity)[0]
    return math.asin(-1.0 if up < -1.0 else 1.0 if up > 1.0 else up)


def _finite_vector(values: tuple[float, ...], what: str) -> tuple[float, ...]:
    if not all(map(math.isfinite, values)):
        raise Rejected("non_finite", f"{what} is not finite: {list(values)}")
    return values


def point_position(msg) -> tuple[float, float, float]:
    """The point (metres) of a ``geometry_msgs/PointStamped`` (a laser tracker's reflector in
    its frame)."""
    p = msg.point
    return _finite_vector((float(p.x), float(p.y), float(p.z)), "PointStamped point")


def pose_position(msg) -> tuple[float, float, float]:
    """The position (metres) of a ``geometry_msgs/PoseStamped`` (a motion-capture body's
    origin in the mocap world); its orientation is checked too (:func:`pose_rotation_vector`),
    so that a message is accepted or rejected whole."""
    pose_rotation_vector(msg)
    p = msg.pose.position
    return _finite_vector((float(p.x), float(p.y), float(p.z)), "PoseStamped position")


def pose_rotation_vector(msg, *, quaternion_tolerance: float = 1e-3) -> tuple[float, float, float]:
    """The rotation vector (radians, length <= pi) of a ``geometry_msgs/PoseStamped``'s
    orientation: its axis times its angle, of the normalised quaternion (either sign).
    Rejected: NaN (``non_finite``), a quaternion far from unit norm or zero (``bad_quaternion``)."""
    o = msg.pose.orientation
    x, y, z, w = _finite_vector((float(o.x), float(o.y), float(o.z), float(o.w)), "PoseStamped orientation")
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if abs(norm - 1.0) > quaternion_tolerance:
        raise Rejected("bad_quaternion", f"PoseStamped orientation quaternion has norm {norm:.6g}, expected 1")
    if w < 0:  # the same rotation: the angle taken in [0, pi]
        x, y, z, w = -x, -y, -z, -w
    sine = math.sqrt(x * x + y * y + z * z)
    angle = 2.0 * math.atan2(sine, w)
    factor = angle / sine if sine > 1e-12 else 2.0 / max(w, 1e-12)  # near 0: 2 (x, y, z) / w
    return x * factor, y * factor, z * factor


def _classes(types: Mapping | None, *names: str) -> list:
    """Message classes of type names ``pkg/msg/Type``: ``types[name]``, or the rclpy classes
    when ``types`` is None (imported on first use: this package needs no ROS otherwise)."""
    if types is not None:
        return [types[n] for n in names]
    return [getattr(importlib.import_module(f"{pkg}.{kind}"), cls) for pkg, kind, cls in (n.split("/") for n in names)]


def _header(header_class, time_class, stamp: float, frame_id: str):
    """A std_msgs/Header at ``stamp`` (seconds), nanoseconds rounded and kept under 1e9."""
    sec = int(np.floor(stamp))
    nanosec = min(int(round((stamp - sec) * 1e9)), 999_999_999)
    return header_class(stamp=time_class(sec=sec, nanosec=nanosec), frame_id=frame_id)


def lengths_to_joint_state(
    lengths: Sequence[float],
    joint_names: Sequence[str],
    stamp: float,
    frame_id: str = "",
    *,
    types: Mapping | None = None,
    efforts: Sequence[float] | None = None,
):
    """A ``sensor_msgs/JointState`` stamped ``stamp`` (seconds) holding cable lengths (metres)
    under ``joint_names``, and their ``efforts`` (tensions, newtons) if given; of ``types``'
    classes if given (see the module docstring)."""
    joint_state, header, time = _classes(
        types, "sensor_msgs/msg/JointState", "std_msgs/msg/Header", "builtin_interfaces/msg/Time"
    )
    return joint_state(
        header=_header(header, time, stamp, frame_id),
        name=list(joint_names),
        position=np.array(lengths, dtype=float),
        velocity=np.zeros(0),
        effort=np.zeros(0) if efforts is None else np.array(efforts, dtype=float),
    )


def tilt_state_to_imu(
    rotation: np.ndarray,
    stamp: float,
    frame_id: str,
    *,
    specific_force: float = STANDARD_GRAVITY,
    orientation_variance: float = 0.0,
    types: Mapping | None = None,
):
    """A ``sensor_msgs/Imu`` stamped ``stamp`` (seconds) whose orientation is ``rotation``
    (sensor frame to an up-z world frame) and whose linear acceleration agrees with it: the
    specific force of magnitude ``specific_force`` (m/s^2) along the world's up direction, in
    the sensor frame. Orientation variance in rad^2; angular velocity is flagged absent
    (covariance[0] = -1). Of ``types``' classes if given (see the module docstring)."""
    imu, header, time, quaternion, vector3 = _classes(
        types,
        "sensor_msgs/msg/Imu",
        "std_msgs/msg/Header",
        "builtin_interfaces/msg/Time",
        "geometry_msgs/msg/Quaternion",
        "geometry_msgs/msg/Vector3",
    )
    rotation = np.asarray(rotation, dtype=float)
    x, y, z, w = (float(v) for v in Rotation.from_matrix(rotation).as_quat(canonical=True))  # w >= 0
    fx, fy, fz = (float(v) for v in specific_force * rotation[2])  # R^T e_z: the up direction in the sensor frame
    v = float(orientation_variance)
    absent = np.zeros(9)
    absent[0] = -1.0
    return imu(
        header=_header(header, time, stamp, frame_id),
        orientation=quaternion(x=x, y=y, z=z, w=w),
        orientation_covariance=np.array([v, 0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0, 0.0]),
        angular_velocity=vector3(x=0.0, y=0.0, z=0.0),
        angular_velocity_covariance=absent,
        linear_acceleration=vector3(x=fx, y=fy, z=fz),
        linear_acceleration_covariance=np.zeros(9),
    )


def point_stamped(position: Sequence[float], stamp: float, frame_id: str, *, types: Mapping | None = None):
    """A ``geometry_msgs/PointStamped`` at ``position`` (metres), stamped ``stamp`` (seconds);
    of ``types``' classes if given (see the module docstring)."""
    point_msg, point, header, time = _classes(
        types,
        "geometry_msgs/msg/PointStamped",
        "geometry_msgs/msg/Point",
        "std_msgs/msg/Header",
        "builtin_interfaces/msg/Time",
    )
    x, y, z = (float(v) for v in position)
    return point_msg(header=_header(header, time, stamp, frame_id), point=point(x=x, y=y, z=z))


def pose_stamped(
    position: Sequence[float], quaternion: Sequence[float], stamp: float, frame_id: str, *, types: Mapping | None = None
):
    """A ``geometry_msgs/PoseStamped`` at ``position`` (metres) with orientation ``quaternion``
    (x y z w), stamped ``stamp`` (seconds); of ``types``' classes if given."""
    pose_msg, pose, point, orientation, header, time = _classes(
        types,
        "geometry_msgs/msg/PoseStamped",
        "geometry_msgs/msg/Pose",
        "geometry_msgs/msg/Point",
        "geometry_msgs/msg/Quaternion",
        "std_msgs/msg/Header",
        "builtin_interfaces/msg/Time",
    )
    x, y, z = (float(v) for v in position)
    qx, qy, qz, qw = (float(v) for v in quaternion)
    return pose_msg(
        header=_header(header, time, stamp, frame_id),
        pose=pose(position=point(x=x, y=y, z=z), orientation=orientation(x=qx, y=qy, z=qz, w=qw)),
    )
