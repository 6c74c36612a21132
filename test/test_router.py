"""Messages into the calibrator (the path the node and replay share): JointState by joint
name, Imu to the inclinometers configured on its topic, rejections counted by topic and
reason. Messages are light objects shaped as :mod:`msg_adapters.cdr` decodes them, and once
the rclpy messages the node receives."""

import math
from types import SimpleNamespace

import msg_adapters
import numpy as np
from helpers import tilts_of, n_tilts_of
import pytest
from scipy.spatial.transform import Rotation

from cable_calibration.model.sensors.inclinometers import errors_of
from cable_calibration.intake.router import IMU, JOINT_STATE, MessageRouter
from cable_calibration.io.settings import Settings
from cable_calibration.model.kinematics import encoder_readings
from cable_calibration.model.sensors.tilt_model import tilts
from cable_calibration.online.calibrator import Calibrator
from cable_calibration.sim.simulation import sample_poses

JOINTS = [f"cable_{i}" for i in range(1, 7)]
LENGTHS, TILT_1, TILT_2 = "/joint_states", "/inclinometer_1/imu", "/inclinometer_2/imu"
G = 9.80665
ABSENT = (-1.0,) + (0.0,) * 8
T0 = 100.0


def _header(t):
    sec = int(math.floor(t))
    return SimpleNamespace(
        stamp=SimpleNamespace(sec=sec, nanosec=min(int(round((t - sec) * 1e9)), 999_999_999)), frame_id=""
    )


def _joint_state(t, names, positions):
    return SimpleNamespace(header=_header(t), name=list(names), position=list(positions), velocity=[], effort=[])


def _imu(t, rotation, *, orientation=True, acceleration=True, quaternion=None):
    """An Imu whose orientation is ``rotation`` (sensor to an up-z world) and whose specific
    force agrees with it; either may be flagged absent (covariance[0] = -1)."""
    x, y, z, w = Rotation.from_matrix(rotation).as_quat() if quaternion is None else quaternion
    f = G * np.asarray(rotation)[2]
    return SimpleNamespace(
        header=_header(t),
        orientation=SimpleNamespace(x=x, y=y, z=z, w=w),
        orientation_covariance=(1e-10,) + (0.0,) * 8 if orientation else ABSENT,
        angular_velocity=SimpleNamespace(x=0.0, y=0.0, z=0.0),
        angular_velocity_covariance=ABSENT,
        linear_acceleration=SimpleNamespace(x=f[0], y=f[1], z=f[2]),
        linear_acceleration_covariance=(0.0,) * 9 if acceleration else ABSENT,
    )


def _router(**settings):
    s = Settings(settings)
    return MessageRouter(Calibrator(s.calibrator_config()), s)


@pytest.fixture(scope="module")
def pose(truth):
    """A feasible pose of the real robot: its encoder readings (6,), rotation (3, 3) and tilts (2,)."""
    position, rotation = sample_poses(truth, 1, np.random.default_rng(8))
    return encoder_readings(truth, position, rotation)[0], rotation[0], tilts(rotation, errors_of(truth).gamma)[0]


def _sensor_rotations(rotation, gamma):
    """Orientations of the two single-axis inclinometers (each one's x axis is its sensitive
    axis): B itself, and B turned by 90 deg + gamma about its z."""
    return rotation, rotation @ Rotation.from_euler("z", np.pi / 2 + gamma).as_matrix()


def _dwell(router, readings, imus, names=None, seconds=2.0, rate=20.0, rng=None):
    """Messages of a 2 s dwell: JointStates (names in the order ``names(k)`` gives for the
    k-th message) and, 10 ms later each, the Imus ``imus`` ({topic: rotation}). Returns the
    rest poses completed (after a flush)."""
    rng = rng or np.random.default_rng(0)
    done = []
    for k in range(int(seconds * rate) + 1):
        t = T0 + k / rate
        order = names(k) if names else JOINTS
        q = readings + rng.normal(0.0, 1e-6, 6)
        done += router.handle(
            LENGTHS, _joint_state(t, order, [q[JOINTS.index(n)] if n in JOINTS else 9.9 for n in order])
        )
        for topic, rotation in imus.items():
            done += router.handle(topic, _imu(t + 0.01, rotation))
    return done + router.calibrator.flush()


def _at_rest(router, joint_state, imu_1, imu_2):
    """A 2 s dwell, noise-free: 41 JointStates ``joint_state(t)`` 50 ms apart from T0, each
    followed 10 ms later by the Imus ``imu_1(t + 0.01)`` and ``imu_2(t + 0.01)``. Returns the
    rest poses completed (after a flush)."""
    done = []
    for k in range(41):
        t = T0 + k / 20.0
        done += router.handle(LENGTHS, joint_state(t))
        done += router.handle(TILT_1, imu_1(t + 0.01))
        done += router.handle(TILT_2, imu_2(t + 0.01))
    return done + router.calibrator.flush()


def test_topics():
    assert _router().topics() == {LENGTHS: JOINT_STATE, TILT_1: IMU, TILT_2: IMU}
    dual = _router(
        **{"topics.inclinometer_1": "/tilt", "topics.inclinometer_2": "/tilt", "topics.inclinometer_2_axis": "y"}
    )
    assert dual.topics() == {LENGTHS: JOINT_STATE, "/tilt": IMU}
    streams = dual.stream_topics["/tilt"][1]  # (stream, adapter, its options): both inclinometers on the one topic
    assert [(k, options["axis"]) for k, _, options in streams] == [(0, "x"), (1, "y")]


def test_joints_are_matched_by_name_and_each_imu_feeds_its_inclinometer(truth, pose):
    readings, rotation, expected_tilts = pose
    router = _router()
    rng = np.random.default_rng(1)
    shuffles = [list(rng.permutation(JOINTS + ["gripper"])) for _ in range(7)]  # other joints are ignored
    first, second = _sensor_rotations(rotation, errors_of(truth).gamma)
    poses = _dwell(router, readings, {TILT_1: first, TILT_2: second}, names=lambda k: shuffles[k % 7])
    assert len(poses) == 1
    np.testing.assert_allclose(poses[0].readings, readings, atol=2e-6)  # in cable order
    np.testing.assert_allclose(tilts_of(poses[0]), expected_tilts, atol=1e-9)  # inclinometer 1, then 2
    assert router.accepted == {LENGTHS: 41, TILT_1: 41, TILT_2: 41} and not router.rejected


def test_the_configured_topic_decides_the_inclinometer(truth, pose):
    readings, rotation, expected_tilts = pose
    first, second = _sensor_rotations(rotation, errors_of(truth).gamma)
    # Inclinometer 1 on the topic named for inclinometer 2, and the other way round.
    router = _router(**{"topics.inclinometer_1": TILT_2, "topics.inclinometer_2": TILT_1})
    (got,) = _dwell(router, readings, {TILT_2: first, TILT_1: second})
    np.testing.assert_allclose(tilts_of(got), expected_tilts, atol=1e-9)
    # A silent inclinometer 2: the dwell is refused for it (its topic carried nothing).
    router = _router()
    assert _dwell(router, readings, {TILT_1: first}) == []
    assert router.calibrator.extractor.summary()["rejected_inclinometer_2_silent"] == 1


def test_a_dual_axis_inclinometer_feeds_both_tilts_from_one_message(pose):
    # One device, frame B, axes x and y: inclinometer 2's axis is B's y (gamma = 0).
    readings, rotation, _ = pose
    router = _router(
        **{"topics.inclinometer_1": "/tilt", "topics.inclinometer_2": "/tilt", "topics.inclinometer_2_axis": "y"}
    )
    (got,) = _dwell(router, readings, {"/tilt": rotation})
    np.testing.assert_allclose(tilts_of(got), tilts(rotation[None], 0.0)[0], atol=1e-9)
    assert tilts_of(got)[0] != pytest.approx(tilts_of(got)[1], abs=1e-3)  # two different axes
    assert n_tilts_of(got)[0] == n_tilts_of(got)[1] > 20  # every message fed both
    assert router.accepted["/tilt"] == 41  # counted once per message


def test_tilt_from_the_acceleration_when_the_orientation_is_absent(truth, pose):
    readings, rotation, expected_tilts = pose
    first, second = _sensor_rotations(rotation, errors_of(truth).gamma)
    router = _router()
    (got,) = _at_rest(
        router,
        lambda t: _joint_state(t, JOINTS, readings),
        lambda t: _imu(t, first, orientation=False),
        lambda t: _imu(t, second, orientation=False),
    )
    np.testing.assert_allclose(tilts_of(got), expected_tilts, atol=1e-9)


def _bad_stamp(msg):
    msg.header.stamp.nanosec = 1_000_000_000
    return msg


@pytest.mark.parametrize(
    "topic, make, reason",
    [
        (LENGTHS, lambda r: _joint_state(T0, JOINTS[:5], r[:5]), "missing_joint"),
        (LENGTHS, lambda r: _joint_state(T0, [f"joint_{i}" for i in range(6)], r), "missing_joint"),  # unknown joints
        (LENGTHS, lambda r: _joint_state(T0, JOINTS[:5] + ["cable_1"], r), "duplicate_joint"),
        (LENGTHS, lambda r: _joint_state(T0, JOINTS, r[:5]), "length_mismatch"),
        (LENGTHS, lambda r: _joint_state(T0, JOINTS, [*r[:3], float("nan"), *r[4:]]), "non_finite"),
        (LENGTHS, lambda r: _joint_state(T0, JOINTS, [*r[:5], float("inf")]), "non_finite"),
        (LENGTHS, lambda r: _bad_stamp(_joint_state(T0, JOINTS, r)), "bad_stamp"),
        (TILT_1, lambda _r: _bad_stamp(_imu(T0, np.eye(3))), "bad_stamp"),
        (TILT_1, lambda _r: _imu(T0, np.eye(3), orientation=False, acceleration=False), "no_tilt_source"),
        (TILT_2, lambda _r: _imu(T0, np.eye(3), quaternion=(0.0, 0.0, 0.0, 0.9)), "bad_quaternion"),
        (TILT_2, lambda _r: _imu(T0, np.eye(3), quaternion=(0.0, float("nan"), 0.0, 1.0)), "non_finite"),
        (TILT_1, lambda _r: _imu(T0, 0.001 * np.eye(3), orientation=False), "no_gravity"),
    ],
)
def test_unusable_messages_are_rejected_and_counted_by_topic_and_reason(pose, topic, make, reason):
    readings = list(pose[0])
    router = _router()
    for _ in range(3):
        assert router.handle(topic, make(readings)) == []
    assert router.rejected == {(topic, reason): 3}
    assert router.rejected_by_reason() == {reason: 3}
    assert not router.accepted
    assert router.calibrator.now is None  # nothing reached the calibrator
    assert router.calibrator.extractor.stream_stamps == (None, None)


def test_rejections_are_counted_per_topic(pose):
    router = _router()
    for topic in (TILT_1, TILT_2, TILT_2):
        router.handle(topic, _imu(T0, np.eye(3), orientation=False, acceleration=False))
    router.handle(LENGTHS, _joint_state(T0, JOINTS[:5], pose[0][:5]))
    for k in range(1, 5):  # good ones (a stream's first stamps count once later ones confirm them)
        router.handle(LENGTHS, _joint_state(T0 + 0.05 * k, JOINTS, pose[0]))
    assert router.rejected == {
        (TILT_1, "no_tilt_source"): 1,
        (TILT_2, "no_tilt_source"): 2,
        (LENGTHS, "missing_joint"): 1,
    }
    assert router.rejected_by_reason() == {"no_tilt_source": 3, "missing_joint": 1}
    assert router.accepted == {LENGTHS: 4} and router.calibrator.now == pytest.approx(T0 + 0.2)


def test_sample_is_what_handle_takes(pose):
    """``sample`` adapts a message into what ``take`` takes, with nothing counted; ``handle``
    is ``sample`` then ``take``, and a rejection raises from ``sample``."""
    readings, rotation, _ = pose
    router = _router()
    stamp, lengths, efforts = router.sample(LENGTHS, _joint_state(T0, JOINTS[::-1], readings[::-1]))
    assert stamp == pytest.approx(T0) and efforts is None
    np.testing.assert_array_equal(lengths, readings)
    stamp, tilt_readings = router.sample(TILT_2, _imu(T0, rotation))
    assert stamp == pytest.approx(T0) and [k for k, _ in tilt_readings] == [1]
    assert tilt_readings[0][1] == msg_adapters.imu_tilt(_imu(T0, rotation))
    assert not router.accepted and not router.rejected and router.calibrator.now is None
    with pytest.raises(msg_adapters.Rejected, match="missing"):
        router.sample(LENGTHS, _joint_state(T0, JOINTS[:5], readings[:5]))
    assert not router.rejected
    handled, taken = _router(), _router()
    for topic, msg in ((LENGTHS, _joint_state(T0, JOINTS, readings)), (TILT_2, _imu(T0 + 0.01, rotation))):
        assert handled.handle(topic, msg) == taken.take(topic, taken.sample(topic, msg))
    assert handled.accepted == taken.accepted and handled.calibrator.now == taken.calibrator.now
    assert handled.calibrator.extractor.summary() == taken.calibrator.extractor.summary()


def test_other_topics_are_ignored():
    router = _router()
    assert router.handle("/camera/imu", _imu(T0, np.eye(3))) == []
    assert not router.accepted and not router.rejected
    assert router.calibrator.extractor.stream_stamps == (None, None)


def test_rclpy_messages_give_the_same_pose(truth, pose):
    pytest.importorskip("sensor_msgs.msg")
    from msg_adapters import lengths_to_joint_state, tilt_state_to_imu

    readings, rotation, expected_tilts = pose
    first, second = _sensor_rotations(rotation, errors_of(truth).gamma)
    router = _router()
    (got,) = _at_rest(
        router,
        lambda t: lengths_to_joint_state(readings[::-1], JOINTS[::-1], t),
        lambda t: tilt_state_to_imu(first, t, "inclinometer_1"),
        lambda t: tilt_state_to_imu(second, t, "inclinometer_2"),
    )
    np.testing.assert_allclose(got.readings, readings, atol=1e-12)
    np.testing.assert_allclose(tilts_of(got), expected_tilts, atol=1e-9)
    assert got.start == pytest.approx(T0 + 0.5) and got.end == pytest.approx(T0 + 1.9)
