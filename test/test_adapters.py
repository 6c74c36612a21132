import math

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu, JointState

from rosbags.typesys import Stores, get_typestore

from cable_calibration.model.kinematics import GRAVITY
from cable_calibration.model.rotations import from_euler_zyx, rot_z
from msg_adapters import (
    Rejected,
    imu_tilt,
    joint_state_lengths,
    lengths_to_joint_state,
    stamp_seconds,
    tilt_state_to_imu,
)
from msg_adapters.adapters import STANDARD_GRAVITY, axis_tilts, coordinate_tilt, one_axis_tilt
from msg_adapters.cdr import decode_imu, decode_joint_state

JOINTS = [f"cable_{i}" for i in range(1, 7)]


def _js(names, positions):
    msg = JointState()
    msg.name = names
    msg.position = positions
    return msg


def test_lengths_round_trip_and_bag_decoded_messages():
    lengths = np.array([0.91, 0.92, 0.93, 0.94, 0.95, 0.96])
    msg = lengths_to_joint_state(lengths, JOINTS, 1234.5)
    assert stamp_seconds(msg) == pytest.approx(1234.5)
    assert np.array_equal(joint_state_lengths(msg, JOINTS), lengths)
    decoded = decode_joint_state(serialize_message(msg))
    assert np.array_equal(joint_state_lengths(decoded, JOINTS), lengths)
    assert stamp_seconds(decoded) == pytest.approx(1234.5)


def test_builders_make_the_same_message_of_rosbags_classes():
    """With ``types`` the builders make rosbags messages (what the bag writer takes) that hold
    what the rclpy ones hold, and read back through the adapters alike."""
    types = get_typestore(Stores.ROS2_JAZZY).types
    lengths = np.array([0.91, 0.92, 0.93, 0.94, 0.95, 0.96])
    ours = lengths_to_joint_state(lengths, JOINTS, 7.25, "base", types=types)
    ref = lengths_to_joint_state(lengths, JOINTS, 7.25, "base")
    assert type(ours) is types["sensor_msgs/msg/JointState"]
    assert (ours.header.stamp.sec, ours.header.stamp.nanosec, ours.header.frame_id) == (7, 250_000_000, "base")
    assert (
        ours.name == list(ref.name)
        and np.array_equal(ours.position, ref.position)
        and len(ours.velocity) == len(ours.effort) == 0
    )
    assert np.array_equal(joint_state_lengths(ours, JOINTS), lengths)
    rot = from_euler_zyx(0.4, -0.2, 0.1)
    imu = tilt_state_to_imu(rot, 3.0, "imu", orientation_variance=1e-6, types=types)
    ref = tilt_state_to_imu(rot, 3.0, "imu", orientation_variance=1e-6)
    assert type(imu) is types["sensor_msgs/msg/Imu"]
    for field in ("orientation", "angular_velocity", "linear_acceleration"):
        assert [getattr(getattr(imu, field), a) for a in "xyz"] == [getattr(getattr(ref, field), a) for a in "xyz"]
        assert np.array_equal(getattr(imu, f"{field}_covariance"), getattr(ref, f"{field}_covariance"))
    assert imu.orientation.w == ref.orientation.w > 0 and imu.angular_velocity_covariance[0] == -1.0
    assert imu_tilt(imu, "x") == pytest.approx(math.asin(rot[2, 0]), abs=1e-12)


def test_stamp_rounding_stays_under_a_second():
    msg = lengths_to_joint_state([1.0], ["j"], 5.9999999999)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (5, 999_999_999)
    msg = lengths_to_joint_state([1.0], ["j"], -0.25)  # before the epoch: sec floors, nanosec positive
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (-1, 750_000_000)


def test_gravity_is_the_engines():
    # msg_adapters and the engine may not import each other: two names, one value.
    assert STANDARD_GRAVITY == GRAVITY == 9.80665


def test_joints_matched_by_name_in_any_order_with_others():
    names = ["gripper", "cable_6", "cable_2", "cable_1", "cable_4", "cable_3", "cable_5"]
    msg = _js(names, [9.0, 6.0, 2.0, 1.0, 4.0, 3.0, 5.0])
    assert joint_state_lengths(msg, JOINTS).tolist() == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    assert len(msg.velocity) == 0 and len(msg.effort) == 0  # empty arrays are normal


@pytest.mark.parametrize(
    "names, positions, reason",
    [
        (["j1", "j2"], [1.0, 2.0], "missing_joint"),
        (JOINTS[:5], [1.0] * 5, "missing_joint"),
        (JOINTS + ["cable_1"], [1.0] * 7, "duplicate_joint"),
        (JOINTS, [1.0] * 5, "length_mismatch"),
        (JOINTS, [], "length_mismatch"),
        (JOINTS, [1.0, float("nan"), 1.0, 1.0, 1.0, 1.0], "non_finite"),
        (JOINTS, [1.0, 1.0, float("inf"), 1.0, 1.0, 1.0], "non_finite"),
    ],
)
def test_bad_joint_states(names, positions, reason):
    with pytest.raises(Rejected) as err:
        joint_state_lengths(_js(names, positions), JOINTS)
    assert err.value.reason == reason
    assert str(err.value)


def test_missing_joint_message_names_what_came():
    with pytest.raises(Rejected, match=r"expected joints \['cable_1'.*got \['j1', 'j2'\]"):
        joint_state_lengths(_js(["j1", "j2"], [1.0, 2.0]), JOINTS)


@pytest.mark.parametrize("yaw, pitch, roll", [(0.3, 0.2, -0.1), (-2.0, -0.35, 0.3), (1.0, 0.0, 0.0)])
def test_tilt_from_orientation_and_acceleration_agree(yaw, pitch, roll):
    rot = from_euler_zyx(yaw, pitch, roll)
    msg = tilt_state_to_imu(rot, 10.0, "imu")
    expected_x = math.asin(rot[2, 0])
    expected_y = math.asin(rot[2, 1])
    assert imu_tilt(msg, "x") == pytest.approx(expected_x, abs=1e-12)
    assert imu_tilt(msg, "y") == pytest.approx(expected_y, abs=1e-12)
    msg.orientation_covariance[0] = -1.0  # orientation absent: read the specific force
    assert imu_tilt(msg, "x") == pytest.approx(expected_x, abs=1e-12)
    decoded = decode_imu(serialize_message(msg))
    assert imu_tilt(decoded, "y") == pytest.approx(expected_y, abs=1e-12)


def test_second_inclinometer_frame_reads_its_axis():
    gamma = 0.01
    platform = from_euler_zyx(0.5, 0.1, 0.2)
    sensor = platform @ rot_z(np.pi / 2 + gamma)  # x axis = (-sin g, cos g, 0) in B
    msg = tilt_state_to_imu(sensor, 0.0, "inclinometer_2")
    expected = math.asin(platform[2, 1] * math.cos(gamma) - platform[2, 0] * math.sin(gamma))
    assert imu_tilt(msg, "x") == pytest.approx(expected, abs=1e-12)


def _imu(q=(0.0, 0.0, 0.0, 1.0), accel=(0.0, 0.0, 9.81), orientation=True, acceleration=True):
    msg = Imu()
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = q
    msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = accel
    msg.orientation_covariance[0] = 0.0 if orientation else -1.0
    msg.linear_acceleration_covariance[0] = 0.0 if acceleration else -1.0
    return msg


@pytest.mark.parametrize(
    "kwargs, reason",
    [
        (dict(q=(0.0, 0.0, 0.0, 0.0)), "bad_quaternion"),
        (dict(q=(0.0, 0.0, 0.0, 0.9)), "bad_quaternion"),
        (dict(q=(float("nan"), 0.0, 0.0, 1.0)), "non_finite"),
        (dict(orientation=False, accel=(0.0, 0.0, 0.0)), "no_gravity"),
        (dict(orientation=False, accel=(0.01, 0.0, 0.3)), "no_gravity"),
        (dict(orientation=False, accel=(float("inf"), 0.0, 9.8)), "non_finite"),
        (dict(orientation=False, acceleration=False), "no_tilt_source"),
    ],
)
def test_bad_imu_messages(kwargs, reason):
    with pytest.raises(Rejected) as err:
        imu_tilt(_imu(**kwargs), "x")
    assert err.value.reason == reason


def _readings(rng, n: int) -> list[tuple]:
    """Imu readings (as axis_tilts takes them) of random orientations and specific forces,
    some with a component of the bottom row or of the force exactly zero, some beyond the
    asin's range by round-off, from either source."""
    out = []
    for k in range(n):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        force = rng.choice([-1.0, 1.0], 3) * rng.uniform(2.0, 6.0, 3)  # (m/s^2: at least the least gravity)
        if k % 5 == 0:
            q = np.array([0.0, 0.0, q[2], q[3]]) / np.hypot(q[2], q[3])  # level: x and y components 0
        if k % 7 == 0:
            force[k % 3] = 0.0
        if k % 11 == 0:
            q = np.array([0.0, np.sqrt(0.5), 0.0, np.sqrt(0.5)])  # x axis straight down
        source = -1.0 if k % 2 else 0.0  # odd: the orientation flagged absent, the force read
        out.append((*q.tolist(), source, *force.tolist(), 0.0))
    return out


def test_a_coordinate_axis_tilt_is_the_general_ones_to_the_last_bit():
    rng = np.random.default_rng(7)
    axes = [tuple(sign * e for e in row) for sign in (1.0, -1.0) for row in np.eye(3).tolist()]
    axes += [(-0.0, 1.0, 0.0), (1.0, -0.0, -0.0), (0.0, -0.0, -1.0)]  # zeros of either sign too
    zeros = 0
    for reading in _readings(rng, 400):
        for axis in axes:
            want = axis_tilts((axis,), reading, 1e-3, 0.98)[0]
            got = one_axis_tilt(axis)(reading, 1e-3, 0.98)
            assert np.float64(got).tobytes() == np.float64(want).tobytes(), (reading, axis)
            zeros += want == 0.0
    assert zeros > 20  # the zero components (where the sign of a zero sum differs) were met
    assert all(one_axis_tilt(axis).func is coordinate_tilt for axis in axes)
    for tilted in [(0.0, 0.6, 0.8), (-0.0, 0.6, 0.8), (0.6, -0.0, -0.8)]:  # the general way, zeros' signs kept
        assert one_axis_tilt(tilted).func is not coordinate_tilt
        for reading in _readings(rng, 60):
            got, want = one_axis_tilt(tilted)(reading, 1e-3, 0.98), axis_tilts((tilted,), reading, 1e-3, 0.98)[0]
            assert np.float64(got).tobytes() == np.float64(want).tobytes()


@pytest.mark.parametrize("coordinate, sign", [(0, 1.0), (1, -1.0), (2, 1.0)])
def test_a_coordinate_axis_tilt_rejects_what_the_general_one_rejects(coordinate, sign):
    bad = [
        (0.0, 0.0, 0.0, 0.9, 0.0, 0.0, 0.0, 9.8, 0.0),
        (float("nan"), 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 9.8, 0.0),
        (0.0, 0.0, 0.0, 1.0, -1.0, 0.0, 0.01, 0.3, 0.0),
        (0.0, 0.0, 0.0, 1.0, -1.0, float("inf"), 0.0, 9.8, 0.0),
        (0.0, 0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 9.8, -1.0),
    ]
    axis = [0.0, 0.0, 0.0]
    axis[coordinate] = sign
    for reading in bad:
        with pytest.raises(Rejected) as general:
            axis_tilts((tuple(axis),), reading, 1e-3, 0.98)
        with pytest.raises(Rejected) as one:
            coordinate_tilt(tuple(axis), coordinate, reading, 1e-3, 0.98)
        assert one.value.reason == general.value.reason and str(one.value) == str(general.value)


def test_bad_stamp_and_axis():
    msg = _imu()
    msg_js = _js(JOINTS, [1.0] * 6)
    assert stamp_seconds(msg_js) == 0.0
    decoded = decode_imu(serialize_message(msg))
    decoded.header.stamp.nanosec = 2_000_000_000
    with pytest.raises(Rejected) as err:
        stamp_seconds(decoded)
    assert err.value.reason == "bad_stamp"
    with pytest.raises(ValueError):
        imu_tilt(msg, "w")
