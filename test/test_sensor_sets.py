"""The sensor sets a robot may carry: cables alone (m >= 7), one inclinometer, two. Each sensor
module's Jacobians against finite differences, the gauge the information matrix shows for each
set, the refusal of a set that cannot calibrate the robot (settings, replay, node), and the
eight-cable robot calibrated from its cables alone (``config/eight_cable_cables_only.yaml``)
from the simulator's world, through replay and through a real node over DDS."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import central_differences, pose_differences
from ros_helpers import NodeProcess, run_cli

from cable_calibration.cli.main import main
from cable_calibration.cli.simulate_bag import read_truth, truth_path
from cable_calibration.errors import ConfigError
from cable_calibration.estimation.identifiability import analyze
from cable_calibration.estimation.observability import information_factors
from cable_calibration.intake.replay import replay
from cable_calibration.io.params_files import read_params_file
from cable_calibration.io.published import geometry_from_values, geometry_names
from cable_calibration.io.settings import Settings
from cable_calibration.model import eight_cable_robot, paper_robot
from cable_calibration.model.geometry import FrameConvention
from cable_calibration.model.sensors import SensorSet, default_sensors
from cable_calibration.model.sensors.inclinometers import Inclinometers
from cable_calibration.model.sparse_model import jacobian_params, model_point
from cable_calibration.sim.simulation import sample_poses

ROOT = Path(__file__).resolve().parents[1]
CABLES_ONLY = ROOT / "config" / "eight_cable_cables_only.yaml"
NO_INCLINOMETERS = {"topics.inclinometer_1": "", "topics.inclinometer_2": ""}
NO_INCLINOMETER_TOPICS = {"inclinometer_1": "", "inclinometer_2": ""}  # as a params file writes them


def _sets(n_cables: int, pulleys: bool) -> dict[str, SensorSet]:
    two = default_sensors(n_cables, pulleys)
    sets = {
        "inclinometer 1": SensorSet(two.cables, (Inclinometers(present=(0,)),)),
        "inclinometer 2": SensorSet(two.cables, (Inclinometers(present=(1,)),)),
        "two inclinometers": two,
    }
    return {"cables alone": SensorSet(two.cables, ()), **sets} if n_cables >= 7 else sets


def _robot(robot: str, sensors: SensorSet):
    """(truth, workspace, physics) of ``robot`` ("paper", "eight": over pulleys, "eight rigid":
    the same points as point anchors) measured by ``sensors``."""
    if robot == "paper":
        from cable_calibration.model.robot import Physics, Workspace

        return paper_robot.true_geometry(FrameConvention(), sensors), Workspace(), Physics()
    truth = eight_cable_robot.true_geometry(FrameConvention(), sensors)
    if robot == "eight rigid":
        truth = truth.replace(pulley_radii=None, pulley_axes=None).with_sensors(sensors)
    return truth, eight_cable_robot.workspace(), eight_cable_robot.physics()


CASES = [("paper", s) for s in _sets(6, False)] + [("eight rigid", s) for s in _sets(8, False)]
CASES += [("eight", s) for s in _sets(8, True)]


def _set_of(robot: str, label: str) -> SensorSet:
    return _sets(6 if robot == "paper" else 8, robot == "eight")[label]


# --- each sensor module's reading model against finite differences -----------------------
@pytest.mark.parametrize("robot, label", CASES)
def test_each_sensor_modules_jacobians_match_finite_differences(robot, label):
    """Every sensor's rows (its :meth:`evaluate`, as the solver calls it): by the pose increment
    and, scattered from the sparse per-row layout, by every entry of the packed vector (the
    cables' stretched lengths too: ``inv_stretch`` given)."""
    sensors = _set_of(robot, label)
    truth, workspace, physics = _robot(robot, sensors)
    position, rotation = sample_poses(truth, 5, np.random.default_rng(3), workspace, physics)
    inv_stretch = 1.0 - np.random.default_rng(4).uniform(0, 1e-3, (5, truth.n_cables))
    point = model_point(truth, position, rotation, inv_stretch)
    fd_pose = pose_differences(lambda p, r: model_point(truth, p, r, inv_stretch).values, position, rotation, 1e-6)
    np.testing.assert_allclose(fd_pose, point.pose, rtol=0, atol=1e-7)
    vector = truth.to_vector()
    fd = central_differences(
        lambda v: model_point(truth.with_vector(v), position, rotation, inv_stretch).values, vector, 1e-7
    )
    table = jacobian_params(truth.layout)
    dense = np.zeros_like(fd)
    rows, cols = np.nonzero(table >= 0)
    np.add.at(dense, (slice(None), rows, table[rows, cols]), point.geometry[:, rows, cols])
    np.testing.assert_allclose(dense, fd, rtol=0, atol=1e-6)
    for sensor, rows in zip(sensors.all, sensors.row_slices):  # each module's own rows, named
        assert np.abs(dense[:, rows] - fd[:, rows]).max() < 1e-6, sensor.kind


# --- the gauge of each set ------------------------------------------------------------------
GAUGE = {"cables alone": 12, "inclinometer 1": 8, "inclinometer 2": 8, "two inclinometers": 7}


@pytest.mark.parametrize("robot, label", [c for c in CASES if c[0] != "eight"])
def test_the_information_matrix_shows_each_sets_gauge(robot, label):
    """Over point anchors the unidentifiable directions are exactly the frame changes the
    sensors leave free: 12 for cables alone (A's 6, B's 6), 8 with one inclinometer (B's turn
    about its sensitive axis is free), 7 with two; the convention's free set is full rank."""
    sensors = _set_of(robot, label)
    truth, workspace, physics = _robot(robot, sensors)
    position, rotation = sample_poses(truth, 150, np.random.default_rng(1), workspace, physics)
    noise = np.array([group.configured for group, _ in sensors.noise_groups])[sensors.group_of_row]
    report = analyze(truth, information_factors(truth, position, rotation, noise), convention=FrameConvention())
    assert report.gauge_dimension == GAUGE[label] == report.n_unidentifiable == len(sensors.free_gauge)
    assert report.gauge_match < 1e-6
    assert len(report.fixed_set.fixed) == GAUGE[label] and np.all(np.isfinite(report.std))


def test_over_pulleys_their_axes_pin_the_tilt_of_a_only_weakly():
    """Swivelling pulleys whose axes are given in A see A's tilt: cables alone leave 10 exact
    null directions, the gauge (the cables pin A's tilt), the 2 of A's tilt 4 to 15 times
    weaker than the weakest geometry direction; the convention fixes those 10, A's tilt
    left to the axes (A's z along them, as the nominal gives them)."""
    sensors = _set_of("eight", "cables alone")
    truth, workspace, physics = _robot("eight", sensors)
    position, rotation = sample_poses(truth, 150, np.random.default_rng(1), workspace, physics)
    noise = np.array([group.configured for group, _ in sensors.noise_groups])[sensors.group_of_row]
    report = analyze(truth, information_factors(truth, position, rotation, noise), convention=FrameConvention())
    sv = report.singular_values / report.singular_values[0]
    assert report.n_unidentifiable == 10 and report.gauge_dimension == 10 and report.gauge_match < 1e-6
    assert np.all(sv[-12:-10] < 1e-4) and np.all(sv[-12:-10] > 1e-6) and sv[-13] > 3 * sv[-12]
    assert len(report.fixed_set.fixed) == 10 and np.all(np.isfinite(report.std))


# --- refusal at configure -------------------------------------------------------------------
def _six_cables_alone(tmp_path: Path) -> Path:
    path = tmp_path / "six_alone.yaml"
    path.write_text(yaml.safe_dump({"cable_calibration": {"ros__parameters": {"topics": NO_INCLINOMETER_TOPICS}}}))
    return path


SAYS = "6 cables alone give each rest pose 6 readings for its 6 pose unknowns"


def test_six_cables_alone_are_refused_at_configure_saying_why(tmp_path, capsys):
    with pytest.raises(ConfigError, match=SAYS):
        Settings({**Settings().values, **NO_INCLINOMETERS})
    bag = ROOT / "bags" / "paper_robot"
    assert main(["replay", str(bag), "--params-file", str(_six_cables_alone(tmp_path)), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "these sensors cannot calibrate the robot" in err and SAYS in err


def test_six_cables_with_one_inclinometer_are_accepted():
    """One net equation per rest pose, and the free set full rank (measured above): accepted."""
    for topic in NO_INCLINOMETERS:
        settings = Settings({**Settings().values, topic: ""})
        assert settings.sensors().rows == 7


def test_the_node_refuses_six_cables_alone_at_start(tmp_path):
    params = tmp_path / "p.yaml"
    tree = yaml.safe_load((ROOT / "config" / "paper_robot.yaml").read_text())["cable_calibration"]
    tree["ros__parameters"]["topics"].update(NO_INCLINOMETER_TOPICS)
    params.write_text(yaml.safe_dump({"/**": tree}))
    cmd = [sys.executable, "-m", "cable_calibration.ros.node", "--ros-args", "-r", "__node:=cc_six_alone"]
    cmd += ["--params-file", str(params), "-p", f"state.file:={tmp_path / 's.json'}"]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert run.returncode == 2, run.stderr
    assert SAYS in run.stderr and "Traceback" not in run.stderr, run.stderr


# --- the eight-cable robot from its cables alone ----------------------------------------------
@pytest.fixture(scope="module")
def cables_only_bag(tmp_path_factory):
    """``simulate --robot eight_cable --no-inclinometers`` with the cables-only params file."""
    bag = tmp_path_factory.mktemp("cables_only") / "bag"
    args = ["simulate", "--robot", "eight_cable", "--params-file", str(CABLES_ONLY), "--no-inclinometers"]
    args += ["--poses", "45", "--candidates", "200", "--length-rate", "50", "--seed", "3", "--out", str(bag)]
    assert main(args) == 0
    return bag


@pytest.fixture(scope="module")
def cables_only(cables_only_bag):
    return replay(cables_only_bag, Settings.from_file(CABLES_ONLY))


def test_the_cables_only_params_file_configures_cables_alone():
    settings = Settings(read_params_file(CABLES_ONLY), strict=True)
    assert settings.sensors().describe() == "8 cables over pulleys alone"
    assert (
        len(settings.sensors().free_gauge) == 10 and len(settings.convention().fixed(settings.nominal().layout)) == 10
    )
    assert "z along the swivel axes" in settings.convention().describe(settings.nominal().layout)


def test_simulate_no_inclinometers_records_the_cables_alone(cables_only_bag):
    topics = yaml.safe_load((cables_only_bag / "metadata.yaml").read_text())
    text = yaml.safe_dump(topics)
    assert "/joint_states" in text and "sensor_msgs/msg/Imu" not in text


def test_replay_recovers_the_truth_from_the_cables_alone_with_honest_sd(cables_only, cables_only_bag):
    state = cables_only.calibrator.state
    counts = cables_only.calibrator.extractor.summary()
    assert counts["dwells_kept"] >= 40  # no dwell waited for, or was refused for, an inclinometer
    assert not any("silent" in key for key in counts), counts
    assert state.status == "calibrated" and 0.6 < state.chi2_dof < 1.5
    truth = read_truth(truth_path(cables_only_bag))
    free = cables_only.calibrator.convention.free(truth.layout)
    assert len(free) == truth.layout.n_params - 10
    z = (state.geometry.to_vector() - truth.to_vector())[free] / state.std[free]
    # The truth within its sd: over pulleys the swivel axes fix A's tilt (docs/model.md; measured
    # 1.07 RMS, 2.0 at most; 1.5-1.75 RMS when A's plane was that of a1, a3 and a5, 8 mrad off the axes).
    assert 0.6 < np.sqrt(np.mean(z**2)) < 1.4 and np.max(np.abs(z)) < 5.0


def test_one_inclinometer_through_simulate_and_replay(tmp_path):
    """``simulate --inclinometers 1`` of the paper robot writes one Imu topic, and replay with
    inclinometer 2's topic "" (one bias, one scale, no gamma) keeps every dwell, waiting for
    that inclinometer alone. (Six cables and one inclinometer give one net equation per rest
    pose: calibrating takes about 100 of them, docs/model.md.)"""
    params = tmp_path / "one.yaml"
    params.write_text(yaml.safe_dump({"cable_calibration": {"ros__parameters": {"topics": {"inclinometer_2": ""}}}}))
    bag = tmp_path / "one"
    args = ["simulate", "--params-file", str(params), "--inclinometers", "1", "--poses", "10", "--candidates", "40"]
    assert main([*args, "--length-rate", "50", "--tilt-rate", "50", "--out", str(bag)]) == 0
    text = (bag / "metadata.yaml").read_text()
    assert text.count("sensor_msgs/msg/Imu") == 1 and "/inclinometer_1/imu" in text
    settings = Settings.from_file(params)
    assert settings.nominal().layout.names[-2:] == ("bias1", "scale1")
    counts = replay(bag, settings).calibrator.extractor.summary()
    assert counts["dwells_found"] == counts["dwells_kept"] == 10, counts


def test_a_node_calibrates_the_eight_cable_robot_from_its_cables_alone(ros, tmp_path, cables_only_bag):
    """The cables-only params file in a real node over DDS: it subscribes to the cable lengths
    alone, finds the dwells as replay does, and calibrates (a short run: the bag played fast)."""
    tree = yaml.safe_load(CABLES_ONLY.read_text())["cable_calibration"]
    del tree["ros__parameters"]["state"]  # the node's own state file in tmp_path (NodeProcess)
    params = tmp_path / "cables_only.yaml"
    params.write_text(yaml.safe_dump({"/**": tree}))
    name = "cc_cables_only"
    node = NodeProcess(tmp_path, name, params_files=(params,))
    client = ros.client(name)
    try:
        node.wait_up(client)
        player = subprocess.run(
            run_cli("play", str(cables_only_bag), "--rate", "5", "--wait", "20"),
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert player.returncode == 0, player.stderr
        ros.diagnostics.wait(name, lambda s, _v: "no data for a while" in s.message, 30, "saying the sensors are quiet")
        client.trigger("calibrate_now")  # (refused when the last dwells add too few held-out poses)
        values = client.get(["calibration.status", "calibration.poses_used", "calibration.chi2_dof"])
        assert values["calibration.status"] == "calibrated" and values["calibration.poses_used"] >= 35
        names = geometry_names(Settings.from_file(CABLES_ONLY).sensors())
        assert not any("inclinometer" in n for n in names)
        geometry = geometry_from_values(client.get(list(names)))
        assert geometry.n_cables == 8 and geometry.sensors.others == ()
    finally:
        assert node.stop() == 0
    assert "Traceback" not in node.text()
