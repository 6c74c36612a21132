"""The sensors that see the platform from outside: a laser tracker (a reflector in B, frame A in
the tracker's frame) and motion capture (a rigid body's frame in B, frame A in the mocap
world). Each module's Jacobians against finite differences and against the simulator's own
world model, the gauge the information matrix shows for each set with them, the frame
convention moving their registration with A, recover-the-truth with honest sd and the
registration's error, and their messages (NaN, zero quaternions, stamps, a body lost, a beam
break) counted and rejected."""

from types import SimpleNamespace

import numpy as np
import pytest
from helpers import assert_model_jacobians

from cable_calibration.errors import ConfigError
from cable_calibration.estimation.identifiability import analyze
from cable_calibration.estimation.identification import identify
from cable_calibration.estimation.observability import information_factors
from cable_calibration.io.published import geometry_from_values, geometry_values
from cable_calibration.io.settings import Settings
from cable_calibration.model import eight_cable_robot, paper_robot
from cable_calibration.model.geometry import FrameConvention, to_convention
from cable_calibration.model.robot import Noise, Physics, Workspace
from cable_calibration.model.sensors import SensorSet, default_sensors
from cable_calibration.model.sensors.inclinometers import Inclinometers
from cable_calibration.model.sensors.mocap import Mocap
from cable_calibration.model.sensors.registration import frame_from_published, published_frame
from cable_calibration.model.sensors.tracker import Tracker
from cable_calibration.model.sparse_model import model_point
from cable_calibration.sim.accuracy import registration_error
from cable_calibration.sim.sensor_world import LAB, dwell_readings
from cable_calibration.sim.simulation import sample_poses, simulate_calibration

SETS = {
    "mocap": (Mocap(),),
    "tracker": (Tracker(),),
    "inclinometers + mocap": (Inclinometers(), Mocap()),
    "all": (Inclinometers(), Tracker(), Mocap()),
}


def _robot(robot: str, others, truth_values: bool = True):
    """(truth, workspace, physics) of ``robot`` ("paper", "eight": over pulleys, "eight rigid")
    measured by the cables and ``others``, the outside sensors where the lab has them."""
    n = 6 if robot == "paper" else 8
    sensors = SensorSet(default_sensors(n, robot == "eight").cables, others)
    if robot == "paper":
        truth, workspace, physics = paper_robot.true_geometry(FrameConvention(), sensors), Workspace(), Physics()
    else:
        truth = eight_cable_robot.true_geometry(FrameConvention(), sensors)
        workspace, physics = eight_cable_robot.workspace(), eight_cable_robot.physics()
        if robot == "eight rigid":
            # point anchors: the truth in their convention (A's plane through a1, a3, a5),
            # not the pulleys' (A's z along the swivel axes)
            rigid = truth.replace(pulley_radii=None, pulley_axes=None)
            truth = to_convention(rigid.with_sensors(SensorSet(default_sensors(8, False).cables, others)))
    for s in others if truth_values else ():
        if s.kind in LAB:
            truth = truth.with_sensor_values(s.kind, LAB[s.kind])
    return truth, workspace, physics


CASES = [(robot, label) for robot in ("paper", "eight rigid", "eight") for label in SETS]


@pytest.mark.parametrize("robot, label", CASES)
def test_jacobians_match_finite_differences_and_the_world_model(robot, label):
    """By the pose increment and by every entry of the packed vector (the sensors' own
    parameters, the geometry), of the residual against readings the model explains (a
    rotation's: its turn, :func:`~cable_calibration.model.sensors.registration.rotation_difference`);
    and the readings are the simulator's world model's."""
    truth, workspace, physics = _robot(robot, SETS[label])
    position, rotation = sample_poses(truth, 5, np.random.default_rng(3), workspace, physics)
    point = model_point(truth, position, rotation)
    assert_model_jacobians(truth, position, rotation, lambda values: truth.sensors.difference(values, point.values))
    sensors = truth.sensors
    for sensor, values, rows in zip(sensors.others, truth.sensor_values, sensors.row_slices[1:]):
        clean, _ = dwell_readings(sensor, values, position, rotation, Noise())
        np.testing.assert_allclose(clean, point.values[:, rows], rtol=0, atol=1e-12)


# --- the gauge --------------------------------------------------------------------------------
GAUGE = [
    ("eight rigid", "mocap", 12),
    ("eight rigid", "tracker", 12),
    ("paper", "mocap", 12),
    ("paper", "inclinometers + mocap", 7),
    ("eight rigid", "all", 7),
]


@pytest.mark.parametrize("robot, label, dimension", GAUGE)
def test_the_information_matrix_shows_the_gauge_with_outside_sensors(robot, label, dimension):
    """An outside sensor pins no frame: the null space is A's and B's free motions, with the
    registration moving with A and the marker with B (their gauge_motion), and the
    convention's free set is full rank."""
    truth, workspace, physics = _robot(robot, SETS[label])
    sensors = truth.sensors
    position, rotation = sample_poses(truth, 150, np.random.default_rng(1), workspace, physics)
    noise = sensors.sample_sigmas
    report = analyze(truth, information_factors(truth, position, rotation, noise), convention=FrameConvention())
    assert report.gauge_dimension == dimension == report.n_unidentifiable == len(sensors.free_gauge)
    assert report.gauge_match < 1e-6
    assert len(report.fixed_set.fixed) == dimension and np.all(np.isfinite(report.std))


def test_six_cables_with_motion_capture_alone_are_accepted():
    with pytest.raises(ConfigError):
        Settings({**Settings().values, "topics.inclinometer_1": "", "topics.inclinometer_2": ""})
    ok = Settings({**Settings().values, "topics.inclinometer_1": "", "topics.inclinometer_2": "", "topics.mocap": "m"})
    assert ok.sensors().rows == 12 and ok.sensors().describe().startswith("6 cables")


# --- the convention moves the registration with A ---------------------------------------------
def _kabsch(old: np.ndarray, new: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(shift, turn) with ``new = turn^T (old - shift)`` (rows of points)."""
    mean_old, mean_new = old.mean(0), new.mean(0)
    u, _, vt = np.linalg.svd((new - mean_new).T @ (old - mean_old))
    turn = (u @ vt).T  # old-frame axes of the new frame
    return mean_old - turn @ mean_new, turn


@pytest.mark.parametrize("label", ["mocap", "tracker", "all"])
def test_the_frame_convention_moves_the_registration_with_a_and_the_marker_with_b(label):
    """Re-expressed in another convention (other anchors fix A and B), every reading at the
    same physical poses is unchanged: the outside sensors' parameters moved with the frames."""
    truth, workspace, physics = _robot("eight rigid", SETS[label])
    position, rotation = sample_poses(truth, 4, np.random.default_rng(5), workspace, physics)
    other = to_convention(truth, FrameConvention(base_origin=1, base_x_axis=5, platform_origin=2, platform_x_axis=6))
    shift, turn = _kabsch(truth.base, other.base)
    platform_shift, platform_turn = _kabsch(truth.platform, other.platform)
    moved_rotation = turn.T @ rotation @ platform_turn
    moved_position = (position + rotation @ platform_shift - shift) @ turn
    before = model_point(truth, position, rotation).values
    after = model_point(other, moved_position, moved_rotation).values
    np.testing.assert_allclose(after, before, rtol=0, atol=1e-9)
    assert not np.allclose(other.to_vector(), truth.to_vector())


# --- the published form -------------------------------------------------------------------------
def test_a_frame_is_published_as_seven_and_read_back_whatever_the_quaternions_sign_and_norm():
    frame = LAB["mocap"][6:]
    seven = published_frame(frame)
    assert len(seven) == 7 and seven[6] >= 0
    np.testing.assert_allclose(frame_from_published(seven, "f"), frame, atol=1e-12)
    flipped = seven[:3] + [-2.0 * q for q in seven[3:]]
    np.testing.assert_allclose(frame_from_published(flipped, "f"), frame, atol=1e-12)
    for bad in ([0.0] * 7, [1.0, 2.0, 3.0, np.nan, 0.0, 0.0, 1.0], [0.0] * 6):
        with pytest.raises(Exception, match="mocap_frame|f"):
            frame_from_published(bad, "f")
    truth, _, _ = _robot("eight", SETS["all"])
    values = geometry_values(truth)
    assert len(values["geometry.mocap_frame"]) == 7 and len(values["geometry.tracker_frame"]) == 7
    np.testing.assert_allclose(geometry_from_values(values).to_vector(), truth.to_vector(), atol=1e-12)


def test_a_nominal_frame_that_is_no_frame_is_refused_at_configure():
    with pytest.raises(ConfigError, match="quaternion is zero"):
        Settings({"topics.mocap": "m", "nominal.mocap_frame": [0.0] * 7}).sensors()
    with pytest.raises(ConfigError, match="7 values"):
        Settings({"topics.tracker": "t", "nominal.tracker_frame": [0.0] * 4}).sensors()


# --- recover the truth ----------------------------------------------------------------------------
def _start(truth, others):
    """The user's start: the nominal robot, the registration a few cm and degrees off."""
    nominal = eight_cable_robot.nominal_geometry(FrameConvention())
    nominal = nominal.replace(pulley_radii=None, pulley_axes=None).with_sensors(truth.sensors)
    for sensor in others:
        values = truth.sensor_and_values(sensor.kind)[1].copy()
        values[-6:-3] += [0.03, -0.04, 0.02]
        values[-3:] += [0.02, -0.03, 0.04]
        nominal = nominal.with_sensor_values(sensor.kind, values)
    return nominal


@pytest.mark.parametrize("label", ["mocap", "tracker"])
def test_recovers_the_truth_and_the_registration_with_honest_sd(label):
    """The eight-cable robot (point anchors) without inclinometers, with the outside sensor
    alone: the geometry within honest sd (error / sd 0.7-1.4 RMS) in the convention's frames,
    and the registration's error: the anchors expressed in the registered frame against the
    truth."""
    others = SETS[label]
    truth, workspace, physics = _robot("eight rigid", others)
    # Every pose starts at home, over the robot's whole +-0.8 m box: robust from home, one pose of seed 2's
    # (mocap, 0.64 m above home) stayed 31 mm off, chi2/dof 2.7 (estimation.trapped_poses is why not now).
    start = _start(truth, others)
    noise = Noise(cable=10e-6)
    rms = []
    for seed in (1, 2, 3):
        data = simulate_calibration(
            truth,
            start,
            150,
            60,
            np.random.default_rng(seed),
            workspace=workspace,
            physics=physics,
            noise=noise,
            samples=100,
        )
        result = identify(data.observations, start, home=workspace.home(truth))
        free = result.free_indices
        z = (result.geometry.to_vector() - truth.to_vector())[free] / result.std[free]
        assert 0.7 < result.chi2_dof < 1.4 and np.max(np.abs(z)) < 5.0
        rms.append(np.sqrt(np.mean(z**2)))
        kind = others[0].kind
        registration = registration_error(result.geometry, truth, kind)
        print(
            f"{label} seed {seed}: error / sd RMS {rms[-1]:.2f}, chi2/dof {result.chi2_dof:.2f}, "
            f"registration {registration * 1e6:.1f} um"
        )
        assert registration < 0.5e-3
    assert 0.7 < np.mean(rms) < 1.4, rms


# --- messages -----------------------------------------------------------------------------
def _pose(x=0.1, y=0.2, z=0.3, q=(0.0, 0.0, 0.0, 1.0), sec=10, nanosec=0):
    header = SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nanosec), frame_id="mocap")
    orientation = SimpleNamespace(x=q[0], y=q[1], z=q[2], w=q[3])
    return SimpleNamespace(
        header=header, pose=SimpleNamespace(position=SimpleNamespace(x=x, y=y, z=z), orientation=orientation)
    )


def _point(x, y, z, sec=10, nanosec=0):
    header = SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nanosec), frame_id="tracker")
    return SimpleNamespace(header=header, point=SimpleNamespace(x=x, y=y, z=z))


JOINTS = [f"cable_{i}" for i in range(1, 7)]
OUTSIDE = {"topics.inclinometer_1": "", "topics.inclinometer_2": "", "topics.mocap": "/mocap", "topics.tracker": "/t"}


def _dwell(router, lengths, mocap=None, tracker=None, seconds=2.0, rate=20.0):
    """A dwell of JointStates at ``lengths`` (50 ms apart from t = 100 s), each followed 10 ms
    later by ``mocap(k, t)`` (a PoseStamped or None: nothing sent) and ``tracker(k, t)``.
    Returns the rest poses completed (after a flush)."""
    rng, done = np.random.default_rng(0), []
    for k in range(int(seconds * rate) + 1):
        t = 100.0 + k / rate
        header = SimpleNamespace(stamp=SimpleNamespace(sec=int(t), nanosec=int(round((t % 1) * 1e9))), frame_id="")
        q = lengths + rng.normal(0.0, 1e-6, len(lengths))
        msg = SimpleNamespace(header=header, name=JOINTS, position=list(q), velocity=[], effort=[])
        done += router.handle("/joint_states", msg)
        for topic, make in (("/mocap", mocap), ("/t", tracker)):
            sent = None if make is None else make(k, t + 0.01)
            if sent is not None:
                done += router.handle(topic, sent)
    return done + router.calibrator.flush()


def _stamp(t):
    return {"sec": int(t), "nanosec": int(round((t % 1) * 1e9))}


@pytest.fixture(scope="module")
def at_rest():
    """A pose of the paper's robot: its encoder readings, and what motion capture and a
    tracker in the lab see there (their own world model)."""
    from cable_calibration.model.kinematics import encoder_readings

    truth, workspace, physics = _robot("paper", SETS["all"])
    position, rotation = sample_poses(truth, 1, np.random.default_rng(8), workspace, physics)
    seen = {}
    for sensor, values in zip(truth.sensors.others, truth.sensor_values):
        seen[sensor.kind] = dwell_readings(sensor, values, position, rotation, Noise())[0][0]
    return encoder_readings(truth, position, rotation)[0], seen


def _router(**settings):
    from cable_calibration.intake.router import MessageRouter
    from cable_calibration.online.calibrator import Calibrator

    s = Settings({**OUTSIDE, **settings})
    return MessageRouter(Calibrator(s.calibrator_config()), s)


def _quaternion(rotation_vector):
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rotation_vector).as_quat()


def test_bad_outside_messages_are_counted_and_rejected_and_the_dwell_kept(at_rest):
    """NaN, a zero or far from unit quaternion, a bad stamp: each message counted by topic and
    reason and dropped; the dwell averages the rest (its readings are what the sensors saw;
    a quaternion of either sign is the same rotation)."""
    lengths, seen = at_rest
    mocap, tracker = seen["mocap"], seen["tracker"]
    q = _quaternion(mocap[3:])
    bad_mocap = {
        3: dict(x=np.nan),
        5: dict(q=(0.0, 0.0, 0.0, 0.0)),
        7: dict(q=tuple(2 * q)),
        9: dict(nanosec=2_000_000_000),
    }

    def mocap_message(k, t):
        sign = -1.0 if k % 2 else 1.0  # either sign of the quaternion
        fields = {
            "x": mocap[0],
            "y": mocap[1],
            "z": mocap[2],
            "q": tuple(sign * q),
            **_stamp(t),
            **bad_mocap.get(k, {}),
        }
        return _pose(**fields)

    def tracker_message(k, t):
        return _point(np.inf if k == 4 else tracker[0], tracker[1], tracker[2], **_stamp(t))

    router = _router()
    (pose,) = _dwell(router, lengths, mocap_message, tracker_message)
    sensors = router.calibrator.sensors
    np.testing.assert_allclose(pose.values[sensors.rows_of("mocap")], mocap, atol=1e-9)
    np.testing.assert_allclose(pose.values[sensors.rows_of("tracker")], tracker, atol=1e-12)
    assert router.rejected == {
        ("/mocap", "non_finite"): 1,
        ("/mocap", "bad_quaternion"): 2,
        ("/mocap", "bad_stamp"): 1,
        ("/t", "non_finite"): 1,
    }


def test_a_body_lost_or_a_beam_broken_flags_the_dwell_never_a_worse_geometry(at_rest):
    """The mocap body lost for most of a dwell (no messages): the dwell waits for it, then is
    refused as silent. A tracker beam break that re-locks on another spot (a 5 mm jump for
    half the dwell): refused (too many outliers). A lone jumped sample: an outlier, dropped."""
    lengths, seen = at_rest
    mocap, tracker = seen["mocap"], seen["tracker"]
    q = _quaternion(mocap[3:])

    noise = np.random.default_rng(2).normal(0.0, 15e-6, 100)  # the tracker's, per sample (m)

    def mocap_message(_k, t):
        return _pose(*mocap[:3], q=q, **_stamp(t))

    def lost(k, t):
        return mocap_message(k, t) if k < 5 else None

    def tracker_message(k, t, jump=lambda _k: 0.0):
        return _point(tracker[0] + noise[k] + jump(k), tracker[1], tracker[2], **_stamp(t))

    router = _router()
    assert _dwell(router, lengths, lost, tracker_message) == []
    assert router.calibrator.extractor.summary()["rejected_mocap_position_silent"] == 1
    router = _router()
    assert _dwell(router, lengths, mocap_message, lambda k, t: tracker_message(k, t, lambda k: 5e-3 * (k > 20))) == []
    summary = router.calibrator.extractor.summary()  # (most samples one side: the others outliers)
    assert summary["rejected_too_many_outliers"] == 1 and summary["dwells_found"] == 1, summary
    router = _router()
    (pose,) = _dwell(router, lengths, mocap_message, lambda k, t: tracker_message(k, t, lambda k: 5e-3 * (k == 20)))
    np.testing.assert_allclose(pose.values[router.calibrator.sensors.rows_of("tracker")], tracker, atol=2e-5)


def test_the_cdr_decoders_read_what_rclpy_writes():
    from rclpy.serialization import serialize_message

    from msg_adapters import point_stamped, pose_stamped
    from msg_adapters.cdr import DECODERS

    pose = pose_stamped((0.1, -0.2, 0.3), (0.0, 0.6, 0.0, 0.8), 12.25, "mocap")
    got = DECODERS["geometry_msgs/msg/PoseStamped"](serialize_message(pose))
    assert (got.header.stamp.sec, got.header.stamp.nanosec, got.header.frame_id) == (12, 250_000_000, "mocap")
    assert (got.pose.position.x, got.pose.position.y, got.pose.orientation.y, got.pose.orientation.w) == (
        0.1,
        -0.2,
        0.6,
        0.8,
    )
    point = DECODERS["geometry_msgs/msg/PointStamped"](serialize_message(point_stamped((1.0, 2.0, 3.0), 5.5, "t")))
    assert (point.point.x, point.point.y, point.point.z, point.header.frame_id) == (1.0, 2.0, 3.0, "t")


def test_change_detection_names_the_outside_sensors_groups():
    """The body moved on the platform, the mocap frame moved, the tracker moved: groups of the
    free parameters, said in millimetres and degrees."""
    from cable_calibration.online.change_detection import GroupChange, parameter_groups

    truth, _, _ = _robot("eight rigid", SETS["all"])
    groups = {g.name: g for g in parameter_groups(FrameConvention(), truth)}
    for name in ("mocap body moved on the platform", "mocap frame moved", "tracker moved"):
        assert groups[name].size == 6
    assert groups["tracker reflector moved on the platform"].size == 3
    words = GroupChange(groups["mocap frame moved"], np.array([1e-3, 0, 0, 0, 0, np.deg2rad(1.0)]), np.full(6, 1e-4))
    assert words.describe() == "mocap frame moved: (1.00, 0.00, 0.00) mm, turned (0.000, 0.000, 1.000) deg"


def test_simulate_records_a_tracker_and_motion_capture_that_replay_reads(tmp_path):
    """``simulate --tracker SD --mocap SD_M SD_RAD`` writes a PointStamped and a PoseStamped
    topic beside the others; replay with those topics configured keeps every dwell, waiting
    for each; the truth file holds where the laboratory has them."""
    import yaml

    from cable_calibration.cli.main import main
    from cable_calibration.cli.simulate_bag import read_truth, truth_path
    from cable_calibration.intake.replay import replay

    bag = tmp_path / "outside"
    args = ["simulate", "--tracker", "15e-6", "--mocap", "2e-4", "0.0017", "--poses", "8", "--candidates", "30"]
    assert main([*args, "--length-rate", "50", "--tilt-rate", "50", "--outside-rate", "50", "--out", str(bag)]) == 0
    text = (bag / "metadata.yaml").read_text()
    assert "geometry_msgs/msg/PointStamped" in text and "geometry_msgs/msg/PoseStamped" in text
    params = tmp_path / "outside.yaml"
    topics = {"tracker": "/tracker/point", "mocap": "/mocap/pose"}
    params.write_text(yaml.safe_dump({"cable_calibration": {"ros__parameters": {"topics": topics}}}))
    result = replay(bag, Settings.from_file(params))
    counts = result.calibrator.extractor.summary()
    assert counts["dwells_found"] == counts["dwells_kept"] == 8, counts
    truth = read_truth(truth_path(bag))
    assert truth.sensors.get("tracker") is not None and truth.sensors.get("mocap") is not None
    np.testing.assert_allclose(truth.sensor_and_values("mocap")[1], LAB["mocap"], atol=1e-12)
