"""The node: its parts on constructed inputs (diagnostic levels, descriptors, the guard of the
published parameters, the worker's lifeline), and integration tests over real DDS between
processes: the node in one process, the player and callers in others, this test process
reading parameters and /diagnostics.

Every wait is on a condition with a deadline. Each node a test starts has a name of its own,
so that no other node of the session answers in its place."""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from helpers import wait_until
from ros_helpers import BAG, CONFIG, NodeProcess, params_file, run_cli
from rcl_interfaces.msg import ParameterEvent
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

from cable_calibration.io.published import GEOMETRY_NAMES, geometry_from_values
from cable_calibration.intake.replay import replay
from cable_calibration.io.settings import Settings
from cable_calibration.io.settings_table import SCHEMA
from cable_calibration.ros.diagnostics import (
    DiagnosticInputs,
    collect,
    diagnostic_status,
    level_and_message,
    status_values,
)
from cable_calibration.ros.parameters import INT64_MAX, INT64_MIN, PublishedParameters, setting_descriptor
from cable_calibration.ros.worker import IdentificationProcess
from cable_calibration.online.acceptance import Decision, HoldoutScore
from cable_calibration.setting import Setting
from msg_adapters import lengths_to_joint_state, tilt_state_to_imu

JOINTS = [f"cable_{i}" for i in range(1, 7)]
TOPICS = ["/joint_states", "/inclinometer_1/imu", "/inclinometer_2/imu"]
MAIN = "cc_main"  # the module's calibrated node
CHILD_DEADLINE_S = 10.0


# --- the parts, on constructed inputs ---------------------------------------------------
ACCEPTED = Decision(True, ("all checks passed",), HoldoutScore.none())


def _inputs(**kw) -> DiagnosticInputs:
    fresh = {t: 0.1 for t in TOPICS}
    base = dict(
        ages=fresh,
        silent_after=2.0,
        window_poses=40,
        min_poses=30,
        waiting_for="waiting for the schedule",
        status="calibrated",
        condition=1e3,
        max_condition=1e5,
        last_decision=ACCEPTED,
    )
    base.update(kw)
    return DiagnosticInputs(**base)


def test_diagnostics_error_without_data():
    level, message = level_and_message(
        _inputs(ages={t: None for t in TOPICS}, window_poses=0, status="nominal", last_decision=None)
    )
    assert level == DiagnosticStatus.ERROR and message == "no data on " + ", ".join(TOPICS)


def test_diagnostics_error_for_a_silent_sensor():
    ages = {TOPICS[0]: 0.1, TOPICS[1]: 0.2, TOPICS[2]: 5.0}
    level, message = level_and_message(_inputs(ages=ages))
    assert level == DiagnosticStatus.ERROR and message == f"sensor silent: {TOPICS[2]}"
    level, message = level_and_message(_inputs(ages={TOPICS[0]: 0.1, TOPICS[1]: None, TOPICS[2]: 0.1}))
    assert level == DiagnosticStatus.ERROR and message == f"sensor silent: {TOPICS[1]}"
    # Every sensor quiet is the robot off or a bag ended: a warning, not an error.
    level, message = level_and_message(_inputs(ages={t: 9.0 for t in TOPICS}))
    assert level == DiagnosticStatus.WARN and "no data for a while" in message


def test_diagnostics_warn_for_too_few_poses_and_bad_estimates():
    level, message = level_and_message(_inputs(window_poses=3, waiting_for="not enough poses: 3 of 30 in the window"))
    assert level == DiagnosticStatus.WARN and message == "not enough poses: 3 of 30 in the window"
    level, message = level_and_message(_inputs(condition=1e7))
    assert level == DiagnosticStatus.WARN and "ill-conditioned" in message
    rejected = Decision(False, ("identification poor_fit: chi2/dof 40 above 10",), HoldoutScore.none())
    level, message = level_and_message(_inputs(last_decision=rejected))
    assert (
        level == DiagnosticStatus.WARN
        and message == "estimate rejected: rejected: identification poor_fit: chi2/dof 40 above 10"
    )
    warned = Decision(
        True, ("all checks passed",), HoldoutScore.none(), ("residuals above the noise, most on cable 3",)
    )
    level, message = level_and_message(_inputs(last_decision=warned))
    assert (
        level == DiagnosticStatus.WARN
        and message == "estimate installed with a warning: residuals above the noise, most on cable 3"
    )


def test_diagnostics_ok_after_calibration():
    level, message = level_and_message(_inputs(rejected_messages={(TOPICS[0], "non_finite"): 3}))
    assert level == DiagnosticStatus.OK and message == "calibrated; accepted: all checks passed; 3 messages rejected"
    status = diagnostic_status(_inputs(pending=2), "cc: calibration", "paper_robot")
    values = {kv.key: kv.value for kv in status.values}
    assert (
        status.level == DiagnosticStatus.OK and status.name == "cc: calibration" and status.hardware_id == "paper_robot"
    )
    assert values["identification_running"] == "True" and values["identifications_pending"] == "2"
    assert status_values(_inputs(pending=0))["identification_running"] == "False"


@pytest.fixture(scope="module")
def offline():
    """The bundled bag replayed offline (no DDS)."""
    return replay(BAG, Settings.from_file(CONFIG))


def test_diagnostics_of_a_replayed_calibrator(offline):
    """collect() on the real engine objects: OK once the bag has calibrated it, and the
    figures of the window and of every topic."""
    cal, router = offline.calibrator, offline.router
    now = 100.0
    inputs = collect(cal, router, {t: now - 0.5 for t in TOPICS}, {t: 7 for t in TOPICS}, now, 2.0, 0)
    level, message = level_and_message(inputs)
    assert level == DiagnosticStatus.OK, message
    assert message.startswith("calibrated; accepted")
    values = status_values(inputs)
    assert int(values["window_poses"]) == len(cal.window) >= cal.min_poses
    assert values["received /joint_states"] == "7" and values["identification_running"] == "False"
    # The same calibrator with one sensor quiet for longer than silent_after: an error.
    inputs = collect(cal, router, {TOPICS[0]: now - 0.1, TOPICS[1]: now - 0.1, TOPICS[2]: now - 3.0}, {}, now, 2.0, 0)
    assert level_and_message(inputs) == (DiagnosticStatus.ERROR, f"sensor silent: {TOPICS[2]}")


def test_descriptors_from_the_settings_table():
    d = setting_descriptor(Setting("noise.cable", 1e-5, "m", "Noise.", low=0.0, low_open=True))
    assert d.read_only and d.description == "Noise. [m]" and d.additional_constraints == "> 0"
    (r,) = d.floating_point_range
    assert (r.from_value, r.to_value, r.step) == (0.0, sys.float_info.max, 0.0) and not d.integer_range
    d = setting_descriptor(Setting("acceptance.holdout_fraction", 0.2, "", "Share.", low=0.0, high=0.5, high_open=True))
    (r,) = d.floating_point_range
    assert (r.from_value, r.to_value) == (0.0, 0.5) and d.additional_constraints == "[0, 0.5)"
    d = setting_descriptor(Setting("robot.home_yaw", -1.0, "rad", "Yaw.", high=0.0))
    assert d.floating_point_range[0].from_value == -sys.float_info.max and d.additional_constraints == "<= 0"
    d = setting_descriptor(Setting("window.size", 100, "", "Size.", low=2))
    (r,) = d.integer_range
    assert (r.from_value, r.to_value, r.step) == (2, INT64_MAX, 1) and not d.floating_point_range
    d = setting_descriptor(
        Setting("x.count", 5, "", "Open ends are exact for integers.", low=1, high=10, low_open=True, high_open=True)
    )
    assert (d.integer_range[0].from_value, d.integer_range[0].to_value) == (2, 9)
    d = setting_descriptor(Setting("x.upper", 5, "", "Only an upper end.", high=10))
    assert (d.integer_range[0].from_value, d.integer_range[0].to_value) == (INT64_MIN, 10)
    d = setting_descriptor(Setting("identification.loss", "cauchy", "", "Loss.", choices=("linear", "huber", "cauchy")))
    assert (
        d.additional_constraints == "one of: linear, huber, cauchy"
        and not d.floating_point_range
        and not d.integer_range
    )
    d = setting_descriptor(Setting("robot.center_of_mass", [0.1, 0.0, 0.0], "m", "A list: no ROS range.", low=-1.0))
    assert d.additional_constraints == "each element >= -1" and not d.floating_point_range
    d = setting_descriptor(Setting("identification.first_order_model", False, "", "A flag."))
    assert d.additional_constraints == "" and not d.floating_point_range and not d.integer_range
    for s in SCHEMA:  # every setting of the table makes a descriptor that admits its default
        d = setting_descriptor(s)
        for r in list(d.floating_point_range) + list(d.integer_range):
            assert r.from_value <= s.default <= r.to_value, s.name


@pytest.fixture
def context():
    ctx = Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.shutdown(context=ctx)


def test_published_parameters_refuse_outside_sets_on_the_same_thread(context):
    """The guard tells the node's own update from another set_parameters call by the flag
    around its own call, not by the thread (here both come from this one)."""
    node = rclpy.create_node("cc_guard_test", context=context)
    try:
        published = PublishedParameters(node, {"geometry.inclinometer_gamma": 0.0, "calibration.status": "nominal"})
        (result,) = node.set_parameters([Parameter("geometry.inclinometer_gamma", value=0.5)])
        assert not result.successful and "cannot be set from outside" in result.reason
        assert node.get_parameter("geometry.inclinometer_gamma").value == 0.0
        assert published.publish({"geometry.inclinometer_gamma": 0.25, "calibration.status": "calibrated"}) is None
        assert node.get_parameter("geometry.inclinometer_gamma").value == 0.25
        assert node.get_parameter("calibration.status").value == "calibrated"
        (result,) = node.set_parameters([Parameter("calibration.status", value="hacked")])  # the flag is down again
        assert not result.successful and node.get_parameter("calibration.status").value == "calibrated"
    finally:
        node.destroy_node()


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")  # a zombie has ended; its reaper may just be slow


def test_worker_ends_when_its_lifeline_closes():
    """The portable half of the watchdog: the child ends at the lifeline's end-of-file,
    whatever it is doing (here: waiting for a job; the kernel's parent-death signal is not
    involved, the parent lives on)."""
    results = []
    worker = IdentificationProcess(lambda *r: results.append(r))
    worker.start()
    pid = worker.pid
    try:
        assert wait_until(lambda: worker.ready, 30), "the identification process did not come up"
        t0 = time.monotonic()
        worker._child.close_lifeline()
        assert wait_until(lambda: not _alive(pid), 5, step=0.02), "the child outlived its lifeline"
        print(f"identification process ended {time.monotonic() - t0:.2f} s after its lifeline closed")
        assert results == []  # nothing was in flight
    finally:
        worker.close()


# --- over DDS -------------------------------------------------------------------------------
def _geometry(client):
    return geometry_from_values(client.get(list(GEOMETRY_NAMES)))


def _std(client):
    names = [
        "calibration.std.base_attachments",
        "calibration.std.platform_attachments",
        "calibration.std.cable_offsets",
        "calibration.std.inclinometer_gamma",
        "calibration.std.inclinometer_bias",
        "calibration.std.inclinometer_scale",
    ]
    v = client.get(names)
    return np.concatenate([np.atleast_1d(v[name]) for name in names])


def _count(values: dict, key: str) -> int:
    return int(values.get(key, 0))


@pytest.fixture(scope="module")
def calibrated(ros, tmp_path_factory):
    """A node that has calibrated from the bundled bag played into it over DDS."""
    tmp = tmp_path_factory.mktemp("node")
    node = NodeProcess(tmp, MAIN)
    client = ros.client(MAIN)
    node.wait_up(client)
    nominal = _geometry(client)
    player = subprocess.run(
        run_cli("play", str(BAG), "--rate", "5", "--wait", "20"), capture_output=True, text=True, timeout=300
    )
    assert player.returncode == 0, player.stderr
    # Once every sensor has been quiet for silent_after_s the node finishes the last dwell
    # (in the same timer callback that then says so on /diagnostics).
    ros.diagnostics.wait(MAIN, lambda s, _v: "no data for a while" in s.message, 30, "saying the sensors are quiet")
    ok, message = client.trigger("calibrate_now")
    assert ok, message
    running = {
        "node": node,
        "client": client,
        "tmp": tmp,
        "nominal": nominal,
        "geometry": _geometry(client),
        "std": _std(client),
        "state": tmp / f"{MAIN}.state.json",
    }
    yield running
    for n in running.get("others", []) + [node]:
        if n.proc.poll() is None:
            n.stop()


def _state_copy(calibrated, tmp: Path) -> Path:
    """A copy of the calibrated node's state file (written by its writer thread)."""
    source = calibrated["state"]
    assert wait_until(source.exists, 10), f"{source} was not written"
    copy = tmp / "copy.state.json"
    shutil.copyfile(source, copy)
    return copy


def test_starts_nominal_and_matches_replay(calibrated, offline):
    settings = Settings.from_file(CONFIG)
    assert np.allclose(calibrated["nominal"].to_vector(), settings.nominal().to_vector())
    offline = offline.calibrator.state
    free = settings.convention().free_indices
    diff = (calibrated["geometry"].to_vector() - offline.geometry.to_vector())[free] / offline.std[free]
    # Same bag, same engine: the same estimate, to a fraction of a standard deviation (a
    # best-effort sample lost on a loaded machine moves a dwell's average a little).
    assert np.max(np.abs(diff)) < 0.3, diff
    # The published standard deviations are the estimate's, in the 47-value layout.
    std = calibrated["std"]
    assert std.shape == offline.std.shape and np.all(std[free] > 0)
    np.testing.assert_allclose(std[free], offline.std[free], rtol=0.2)
    noise = calibrated["client"].get(
        ["calibration.noise.cable", "calibration.noise.inclinometer_1", "calibration.noise.inclinometer_2"]
    )
    np.testing.assert_allclose(list(noise.values()), offline.noise, rtol=0.3)
    figures = calibrated["client"].get(["calibration.status", "calibration.poses_used", "calibration.chi2_dof"])
    assert (
        figures["calibration.status"] == "calibrated"
        and abs(figures["calibration.poses_used"] - offline.poses_used) <= 1
    )


def test_outside_sets_are_refused(calibrated):
    client = calibrated["client"]
    result = client.set([Parameter("geometry.cable_offsets", value=[0.0] * 6)])
    assert not result.results[0].successful and "cannot be set from outside" in result.results[0].reason
    result = client.set([Parameter("calibration.status", value="hacked")])
    assert not result.results[0].successful
    result = client.set([Parameter("noise.cable", value=1.0)])  # settings are read-only
    assert not result.results[0].successful
    assert np.allclose(_geometry(client).to_vector(), calibrated["geometry"].to_vector(), rtol=0, atol=1e-12)
    assert client.get(["calibration.status"])["calibration.status"] == "calibrated"


def test_descriptors_carry_the_settings_bounds(calibrated):
    client = calibrated["client"]
    names = [
        "noise.cable",
        "window.size",
        "identification.loss",
        "acceptance.holdout_fraction",
        "geometry.base_attachments",
    ]
    d = dict(zip(names, client.describe(names)))
    assert d["noise.cable"].read_only and d["noise.cable"].additional_constraints == "> 0"
    assert (d["noise.cable"].floating_point_range[0].from_value, d["noise.cable"].floating_point_range[0].to_value) == (
        0.0,
        sys.float_info.max,
    )
    assert (d["window.size"].integer_range[0].from_value, d["window.size"].integer_range[0].to_value) == (2, INT64_MAX)
    assert d["identification.loss"].additional_constraints == "one of: linear, huber, cauchy"
    assert d["acceptance.holdout_fraction"].floating_point_range[0].to_value == 0.5
    assert (
        not d["geometry.base_attachments"].read_only
        and "set from outside is refused" in d["geometry.base_attachments"].additional_constraints
    )


def test_parameter_queries_answer_while_identifying(ros, calibrated):
    """Parameter queries are answered while another process has identifications run one
    after the other (the latency figures are bench/node.py's)."""
    client = calibrated["client"]
    _, values = ros.diagnostics.wait(MAIN, lambda _s, v: v["identification_running"] == "False", 15, "idle")
    before = int(values["identifications"])
    caller = subprocess.Popen(
        run_cli("call", "calibrate_now", "--repeat", "8", "--node", MAIN), stdout=subprocess.PIPE, text=True
    )
    first = caller.stdout.readline()  # the first answer: the caller is up
    queries = 0
    while caller.poll() is None:
        client.get(["geometry.base_attachments", "calibration.status"])  # fails after 5 s without an answer
        queries += 1
    out = first + caller.stdout.read()
    assert caller.returncode == 0 and out.count("calibrate_now:") == 8, out
    assert queries > 20, f"only {queries} queries answered while 7 identifications ran"
    # Each call ran an identification of its own, and nothing else ran (no new data).
    ros.diagnostics.wait(
        MAIN,
        lambda _s, v: int(v["identifications"]) == before + 8 and v["identification_running"] == "False",
        15,
        f"counting {before + 8} identifications",
    )


def _publisher(node, msg_type, topic):
    return node.create_publisher(msg_type, topic, QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))


def test_bad_live_input_is_counted_and_changes_nothing(ros, calibrated):
    client, diagnostics = calibrated["client"], ros.diagnostics
    geometry = _geometry(client).to_vector()
    node = rclpy.create_node("cc_bad_input", context=ros.ctx)
    try:
        js = _publisher(node, JointState, "/joint_states")
        imu1 = _publisher(node, Imu, "/inclinometer_1/imu")
        imu2 = _publisher(node, Imu, "/inclinometer_2/imu")
        assert wait_until(
            lambda: js.get_subscription_count() and imu1.get_subscription_count() and imu2.get_subscription_count(), 10
        )
        stamp = 1_800_000_000.0
        lengths = np.full(6, 0.9)
        level = np.eye(3)

        def wrong_joints(t):
            return lengths_to_joint_state(lengths, ["j1", "j2", "j3", "j4", "j5", "j6"], t)

        def zero_quaternion(t):
            msg = tilt_state_to_imu(level, t, "imu")
            msg.orientation.w = 0.0
            return msg

        def no_tilt():
            msg = Imu()
            msg.orientation_covariance[0] = -1.0
            msg.linear_acceleration_covariance[0] = -1.0
            return msg

        # Matched on this side is not yet matched on the node's: send one rejected message
        # per topic until the node has counted one on each, so that none of the counted
        # ones below is lost to discovery.
        _, values = diagnostics.wait(MAIN, timeout=15)
        received = {t: _count(values, f"received {t}") for t in TOPICS}

        def heard_all(_status, v):
            if all(_count(v, f"received {t}") > received[t] for t in TOPICS):
                return True
            js.publish(wrong_joints(stamp))
            imu1.publish(zero_quaternion(stamp))
            imu2.publish(no_tilt())
            return False

        _, before = diagnostics.wait(MAIN, heard_all, 20, "hearing this test's publishers")
        expected = {
            "rejected /joint_states non_finite": 20,
            "rejected /joint_states missing_joint": 20,
            "rejected /inclinometer_1/imu bad_quaternion": 20,
            "rejected /inclinometer_2/imu no_tilt_source": 20,
            "rejected /inclinometer_2/imu non_finite": 20,
        }
        # Each stage waits until the node has taken it in: a best-effort subscription drops
        # the oldest of its 100 queued messages when the node falls behind (a loaded
        # machine), and every message below is counted.
        for i in range(20):
            t = stamp + i * 0.01
            bad = lengths_to_joint_state(lengths, JOINTS, t)
            bad.position[2] = math.nan
            js.publish(bad)
            js.publish(wrong_joints(t))
            imu1.publish(zero_quaternion(t))
            imu2.publish(no_tilt())
            nan_accel = Imu()
            nan_accel.orientation_covariance[0] = -1.0
            nan_accel.linear_acceleration.x = math.nan
            imu2.publish(nan_accel)
            time.sleep(0.002)  # the pace of a sensor stream (not a wait)
        _, values = diagnostics.wait(
            MAIN,
            lambda _s, v: all(_count(v, k) - _count(before, k) >= n for k, n in expected.items()),
            15,
            "counting the bad messages",
        )
        for k, n in expected.items():
            assert _count(values, k) - _count(before, k) == n, k
        # Out-of-order and repeated stamps ...
        for t in (stamp + 5.0, stamp + 4.0, stamp + 4.0, stamp + 3.0):
            js.publish(lengths_to_joint_state(lengths, JOINTS, t))
        diagnostics.wait(
            MAIN,
            lambda _s, v: _count(v, "received /joint_states") >= _count(before, "received /joint_states") + 44,
            15,
            "receiving the out-of-order stamps",
        )
        # ... then a dwell with inclinometer 2 silent.
        for i in range(300):
            t = stamp + 10.0 + i * 0.01
            js.publish(lengths_to_joint_state(lengths, JOINTS, t))
            imu1.publish(tilt_state_to_imu(level, t + 0.002, "imu"))
            time.sleep(0.003)  # the pace of a sensor stream (not a wait)
    finally:
        node.destroy_node()
    # The dwell ends once the sensors have been quiet for silent_after_s.
    key = "rest rejected_inclinometer_2_silent"
    _, values = diagnostics.wait(
        MAIN, lambda _s, v: _count(v, key) == _count(before, key) + 1, 20, "refusing the dwell without inclinometer 2"
    )

    def delta(k):
        return _count(values, f"rest {k}") - _count(before, f"rest {k}")

    # The two steps back (5 -> 4, 4 -> 3) are counted as time jumps, or as stamps out of line
    # with their stream (a jump counts once later samples confirm it); the repeat as such.
    assert delta("time_jump") + delta("sample_stamp_outlier") >= 2, values
    assert delta("sample_duplicate_stamp") >= 1, values
    assert np.allclose(_geometry(client).to_vector(), geometry, rtol=0, atol=1e-12)
    ok, _ = client.trigger("save")  # alive and answering
    assert ok


def test_a_bag_played_in_a_loop_changes_nothing(ros, calibrated):
    client = calibrated["client"]
    geometry = _geometry(client).to_vector()
    _, before = ros.diagnostics.wait(MAIN, timeout=15)
    player = subprocess.Popen(
        run_cli("play", str(BAG), "--rate", "20", "--loop", "--wait", "10"), stdout=subprocess.DEVNULL
    )
    try:
        # One whole pass: a jump back to the bag's start, then another at its end, each seen
        # on the three streams.
        _, values = ros.diagnostics.wait(
            MAIN,
            lambda _s, v: _count(v, "rest time_jump") >= _count(before, "rest time_jump") + 6,
            90,
            "seeing the bag start over twice",
        )
    finally:
        player.send_signal(signal.SIGINT)
        player.wait(timeout=30)
    assert _count(values, "window duplicate") > _count(before, "window duplicate")
    _, values = ros.diagnostics.wait(
        MAIN, lambda s, v: "no data for a while" in s.message and v["identification_running"] == "False", 30, "quiet"
    )
    assert np.allclose(_geometry(client).to_vector(), geometry, rtol=0, atol=1e-12)
    assert values["status"] == "calibrated"


def _parameter_events(ros, name: str):
    """A /parameter_events listener that has heard ``name`` once (so it is matched both
    ways): (node, executor, events)."""
    listener = rclpy.create_node("cc_event_listener", context=ros.ctx)
    events: list = []
    listener.create_subscription(ParameterEvent, "/parameter_events", events.append, 1000)
    executor = SingleThreadedExecutor(context=ros.ctx)
    executor.add_node(listener)
    client = ros.client(name)

    def heard():
        client.set([Parameter("use_sim_time", value=False)])  # a successful set: an event
        executor.spin_once(timeout_sec=0.2)
        return any(e.node == f"/{name}" for e in events)

    assert wait_until(heard, 20, step=0.0), f"no /parameter_events from {name}"
    return listener, executor, events


def test_reset_and_save(ros, calibrated, tmp_path):
    name = "cc_reset"
    node = NodeProcess(tmp_path, name, _state_copy(calibrated, tmp_path))
    calibrated.setdefault("others", []).append(node)
    client = ros.client(name)
    node.wait_up(client)
    assert wait_until(lambda: client.get(["calibration.status"])["calibration.status"] == "restored", 10)
    ok, path = client.trigger("save")
    assert ok and Path(path).is_file()
    saved = yaml.safe_load(Path(path).read_text())[f"/{name}"]["ros__parameters"]
    assert len(saved["geometry"]["base_attachments"]) == 18
    assert np.allclose(saved["geometry"]["base_attachments"], calibrated["geometry"].base.ravel())
    # A controller follows the geometry on /parameter_events: one event carries all of it.
    listener, executor, events = _parameter_events(ros, name)
    try:
        events.clear()
        ok, message = client.trigger("reset")
        assert ok, message
        ours = []

        def got_it():
            executor.spin_once(timeout_sec=0.1)
            ours[:] = [
                e
                for e in events
                if e.node == f"/{name}" and any(p.name == "geometry.base_attachments" for p in e.changed_parameters)
            ]
            return bool(ours)

        assert wait_until(got_it, 10, step=0.0), "no /parameter_events message with the geometry"
    finally:
        executor.shutdown()
        listener.destroy_node()
    changed = {p.name for p in ours[0].changed_parameters}
    # A point-anchor robot's pulley parameters (radii 0, default axes) never change: not in the event.
    moving = set(GEOMETRY_NAMES) - {"geometry.pulley_radii", "geometry.pulley_axes"}
    assert moving <= changed and "calibration.status" in changed
    assert np.allclose(_geometry(client).to_vector(), calibrated["nominal"].to_vector())
    ok, message = client.trigger("calibrate_now")
    assert not ok and "not enough poses" in message
    assert node.stop() == 0


def _processes() -> dict[int, tuple[int, str]]:
    """pid -> (parent pid, start time) of every process."""
    out = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        out[int(stat.parent.name)] = (int(fields[1]), fields[19])
    return out


def _descendants(pid: int) -> dict[int, str]:
    """pid -> start time of every descendant of ``pid``."""
    procs = _processes()
    found: dict[int, str] = {}
    parents = {pid}
    while parents:
        kids = {p for p, (ppid, _) in procs.items() if ppid in parents and p not in found}
        found.update({p: procs[p][1] for p in kids})
        parents = kids
    return found


def _still_running(pid: int, start: str) -> bool:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return False
    return fields[0] not in ("Z", "X") and fields[19] == start  # a new process of the same pid is not it


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_sigkill_of_the_node_ends_its_children(ros, calibrated, tmp_path):
    """However the node dies, its identification process ends with it: SIGKILL the node
    while an identification runs, and every process it started is gone within seconds."""
    name = "cc_kill"
    node = NodeProcess(tmp_path, name, _state_copy(calibrated, tmp_path))
    calibrated.setdefault("others", []).append(node)
    node.wait_up(ros.client(name))
    caller = subprocess.Popen(
        run_cli("call", "calibrate_now", "--repeat", "100", "--node", name), stdout=subprocess.DEVNULL
    )
    try:
        ros.diagnostics.wait(name, lambda _s, v: v["identification_running"] == "True", 30, "identifying")
        children = _descendants(node.proc.pid)
        commands = [Path(f"/proc/{p}/cmdline").read_bytes().replace(b"\0", b" ").decode() for p in children]
        assert any("cable_calibration.ros.worker" in c for c in commands), commands
        node.proc.kill()
        t0 = time.monotonic()
        node.proc.wait(timeout=10)
        ok = wait_until(lambda: not any(_still_running(p, s) for p, s in children.items()), CHILD_DEADLINE_S, step=0.02)
        elapsed = time.monotonic() - t0
        left = [p for p, s in children.items() if _still_running(p, s)]
        print(
            f"SIGKILL of the node: its {len(children)} child process(es) {sorted(children)} gone {elapsed:.2f} s later"
        )
        assert ok, f"still running {CHILD_DEADLINE_S} s after the node's SIGKILL: {left}"
    finally:
        caller.kill()
        caller.wait(timeout=30)
        node.log.close()


def test_restart_restores_geometry_and_window(ros, calibrated, tmp_path):
    """The calibrated node stops (SIGTERM) and a new one, of another name, starts on its
    state file. (Last of the tests of the calibrated node: it does not come back.)"""
    node, client = calibrated["node"], calibrated["client"]
    geometry = _geometry(client).to_vector()
    _, values = ros.diagnostics.wait(MAIN, timeout=15)
    poses = int(values["window_poses"])
    assert node.stop(signal.SIGTERM) == 0
    assert "shut down" in node.text()
    name = "cc_restart"
    again = NodeProcess(tmp_path, name, calibrated["state"])
    calibrated.setdefault("others", []).append(again)
    client = ros.client(name)
    again.wait_up(client)
    assert np.array_equal(_geometry(client).to_vector(), geometry)
    _, values = ros.diagnostics.wait(name, timeout=15)
    assert int(values["window_poses"]) == poses
    assert client.get(["calibration.status"])["calibration.status"] == "restored"
    assert wait_until(lambda: "restored the calibrated geometry" in again.text(), 10)
    assert again.stop(signal.SIGTERM) == 0


def test_calibrate_now_calls_queue(ros, tmp_path):
    """Two ~/calibrate_now calls at once, from two processes, while scheduled
    identifications come due all the time: both get answers, and no identification starts
    while another is pending (the worker refuses a second job, and the node would log it)."""
    name = "cc_queue"
    node = NodeProcess(tmp_path, name, params=("window.min_poses:=8", "identification.period_s:=1.0"))
    try:
        node.wait_up(ros.client(name))
        player = subprocess.Popen(run_cli("play", str(BAG), "--rate", "20", "--wait", "20"), stdout=subprocess.DEVNULL)
        try:
            ros.diagnostics.wait(
                name,
                lambda _s, v: int(v["window_poses"]) >= 8 and v["identification_running"] == "True",
                60,
                "identifying on 8 poses",
            )
            callers = [
                subprocess.Popen(
                    run_cli("call", "calibrate_now", "--node", name),
                    stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE,
                    text=True,
                )
                for _ in range(2)
            ]
            answers = [c.communicate(timeout=120) for c in callers]
        finally:
            player.wait(timeout=120)
        for (out, err), caller in zip(answers, callers):
            assert out.startswith("calibrate_now: ") and "Traceback" not in err, (out, err)
            assert caller.returncode == (0 if out.startswith("calibrate_now: accepted") else 1)
        _, values = ros.diagnostics.wait(
            name, lambda s, v: v["identification_running"] == "False" and "no data for a while" in s.message, 30, "idle"
        )
    finally:
        assert node.stop() == 0
    log = node.text()
    assert "identification not started" not in log and "after it was given up" not in log, log
    assert log.count("]: identification on ") == int(values["identifications"]) >= 3, log


def test_sigterm_while_data_flows_is_a_clean_shutdown(ros, tmp_path):
    """SIGTERM shuts rclpy's context down from its signal thread while the executor is busy
    with messages: the node still ends cleanly (it once ended with a traceback and status 1
    about one time in three)."""
    player = subprocess.Popen(run_cli("play", str(BAG), "--rate", "10", "--loop"), stdout=subprocess.DEVNULL)
    try:
        for k in range(4):
            node = NodeProcess(tmp_path, f"cc_term_{k}")
            node.wait_up(ros.client(node.name))
            ros.diagnostics.wait(
                node.name, lambda _s, v: _count(v, "received /joint_states") > 0, 20, "receiving the bag"
            )
            code = node.stop(signal.SIGTERM)
            assert code == 0 and "Traceback" not in node.text(), node.text()
    finally:
        player.send_signal(signal.SIGINT)
        player.wait(timeout=30)


@pytest.mark.parametrize(
    "content",
    [
        "{{{ not json",
        '{"format": 1, "robot": "other_robot"}',
        '{"format": 1, "robot": "paper_robot", "fingerprint": "x"}',
        "[1, 2]",
    ],
)
def test_bad_state_files_are_refused(ros, tmp_path, content):
    name = f"cc_bad_state_{abs(hash(content)) % 10**6}"
    state = tmp_path / "state.json"
    state.write_text(content)
    node = NodeProcess(tmp_path, name, state)
    try:
        client = ros.client(name)
        node.wait_up(client)
        assert client.get(["calibration.status"])["calibration.status"] == "nominal"
        assert wait_until(lambda: "starting from the nominal geometry" in node.text(), 10)
    finally:
        assert node.stop() == 0


@pytest.mark.parametrize(
    "override, says",
    [
        ("noise.cable:=-1.0", "noise.cable must be > 0"),  # below a ROS range
        ("noise.cable:=0.0", "noise.cable must be > 0"),  # an open bound: the settings' check
        ("noise.cable:=1", "noise.cable must be a double"),  # a YAML integer
        ("window.size:=1", "window.size must be >= 2"),
        ("identification.loss:=quadratic", "identification.loss must be one of linear, huber, cauchy"),
    ],
)
def test_bad_settings_end_the_node_with_a_clear_error(tmp_path, override, says):
    params = params_file(tmp_path)
    cmd = [
        sys.executable,
        "-m",
        "cable_calibration.ros.node",
        "--ros-args",
        "-r",
        "__node:=cc_bad_settings",
        "--params-file",
        str(params),
        "-p",
        f"state.file:={tmp_path / 's.json'}",
        "-p",
        override,
    ]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=60, env=dict(os.environ))
    assert run.returncode == 2, run.stderr
    assert says in run.stderr and "Traceback" not in run.stderr, run.stderr


@pytest.mark.parametrize(
    "entry, says",
    [
        ("noise: {cabel: 2.0e-5}", "unknown setting 'noise.cabel' (did you mean 'noise.cable'?)"),
        ("windw: {size: 40}", "unknown setting 'windw.size' (did you mean 'window.size'?)"),
        ("zebra_count: 3", "unknown setting 'zebra_count' (no known name is near it"),
    ],
    ids=["noise.cabel", "windw.size", "far"],
)
def test_a_misspelt_setting_ends_the_node_naming_the_nearest(tmp_path, entry, says):
    """A params file's name no one knows ends the node at start (rclpy would ignore it, and
    the default run in its place), as replay refuses it."""
    typo = tmp_path / "typo.yaml"
    typo.write_text(f"/**:\n  ros__parameters:\n    {entry}\n")
    cmd = [
        sys.executable,
        "-m",
        "cable_calibration.ros.node",
        "--ros-args",
        "-r",
        "__node:=cc_misspelt",
        "--params-file",
        str(params_file(tmp_path)),
        "--params-file",
        str(typo),
        "-p",
        f"state.file:={tmp_path / 's.json'}",
    ]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=60, env=dict(os.environ))
    assert run.returncode == 2, run.stderr
    assert f"calibration_node: bad settings: {says}" in run.stderr and "Traceback" not in run.stderr, run.stderr


def test_a_result_file_serves_as_the_nodes_params_file(ros, tmp_path, offline):
    """The published names of a result file (replay --output, ~/save) and rclpy's own
    (use_sim_time) are no settings, and are not refused: the node comes up and, as before,
    publishes its own estimate over the file's (a fresh state: the nominal)."""
    from cable_calibration.io.params_files import write_params_file
    from cable_calibration.io.published import published_values

    values = dict(published_values(offline.calibrator.state), **{"robot.name": "paper_robot", "use_sim_time": False})
    assert values["calibration.status"] == "calibrated"
    result = tmp_path / "result.yaml"
    write_params_file(result, values, node_name="**")
    name = "cc_result_params"
    node = NodeProcess(tmp_path, name, params_files=(result,))
    try:
        client = ros.client(name)
        node.wait_up(client)
        published = client.get(["calibration.status", *GEOMETRY_NAMES])
        assert published["calibration.status"] == "nominal"
        nominal = Settings.from_file(CONFIG).nominal()
        np.testing.assert_allclose(geometry_from_values(published).to_vector(), nominal.to_vector(), rtol=0, atol=1e-12)
    finally:
        assert node.stop() == 0
