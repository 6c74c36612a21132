"""Integration tests over real DDS between processes: the node in one process, the player in
another, this test process reading parameters through AsyncParameterClient."""
import gc
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

from cable_calibration.io.settings import Settings
from cable_calibration.io.published import GEOMETRY_NAMES, geometry_from_values
from cable_calibration.io.replay import replay
from cable_calibration.ros.client import NodeClient, wait_until
from msg_adapters import lengths_to_joint_state, tilt_state_to_imu

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config" / "paper_robot.yaml"
BAG = ROOT / "bags" / "paper_robot"
JOINTS = [f"cable_{i}" for i in range(1, 7)]


class NodeProcess:
    def __init__(self, state: Path, log: Path):
        self.log_path = log
        self.log = open(log, "a")
        cmd = [sys.executable, "-m", "cable_calibration.ros.node", "--ros-args", "--params-file", str(CONFIG), "-p", f"state.file:={state}",
               "-p", "diagnostics.silent_after_s:=1.5"]  # fmt: skip
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT)

    def stop(self, sig=signal.SIGINT) -> int:
        self.proc.send_signal(sig)
        code = self.proc.wait(timeout=30)
        self.log.close()
        return code

    def text(self) -> str:
        if not self.log.closed:
            self.log.flush()
        return self.log_path.read_text()


@pytest.fixture(scope="module")
def ros():
    ctx = Context()
    rclpy.init(context=ctx)
    client = NodeClient(context=ctx)
    yield ctx, client
    client.close()
    rclpy.shutdown(context=ctx)


def _geometry(client):
    return geometry_from_values(client.get(list(GEOMETRY_NAMES)))


def _std(client):
    v = client.get(["calibration.std.base_attachments", "calibration.std.platform_attachments", "calibration.std.cable_offsets", "calibration.std.inclinometer_gamma"])
    return np.concatenate([v["calibration.std.base_attachments"], v["calibration.std.platform_attachments"], v["calibration.std.cable_offsets"], [v["calibration.std.inclinometer_gamma"]]])


def _diagnostics(ctx, seconds=2.5):
    node = rclpy.create_node("diag_listener", context=ctx)
    got = []
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: got.append(m), 10)
    executor = rclpy.executors.SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.1)
    executor.shutdown()
    node.destroy_node()
    assert got, "no /diagnostics message"
    status = got[-1].status[0]
    return status, {kv.key: kv.value for kv in status.values}


@pytest.fixture(scope="module")
def calibrated(ros, tmp_path_factory):
    """A node that has calibrated from the bundled bag played into it over DDS."""
    ctx, client = ros
    tmp = tmp_path_factory.mktemp("node")
    node = NodeProcess(tmp / "state.json", tmp / "node.log")
    client.wait_for_node(timeout=60)
    nominal = _geometry(client)
    player = subprocess.run([sys.executable, "-m", "cable_calibration.cli.main", "play", str(BAG), "--rate", "5", "--wait", "20"], capture_output=True, text=True, timeout=300)
    assert player.returncode == 0, player.stderr
    time.sleep(3.0)  # quiet: the node finishes the last dwell
    ok, message = client.trigger("calibrate_now")
    assert ok, message
    running = {"node": node, "client": client, "ctx": ctx, "tmp": tmp, "nominal": nominal, "geometry": _geometry(client), "std": _std(client)}
    yield running
    if running["node"].proc.poll() is None:  # the node now running (a test restarts it)
        running["node"].stop()


def test_starts_nominal_and_matches_replay(calibrated):
    settings = Settings.from_file(CONFIG)
    assert np.allclose(calibrated["nominal"].to_vector(), settings.nominal().to_vector())
    offline = replay(BAG, settings).calibrator.state
    free = settings.convention().free_indices
    diff = (calibrated["geometry"].to_vector() - offline.geometry.to_vector())[free] / offline.std[free]
    # Same bag, same engine: the same estimate, to a fraction of a standard deviation (a
    # best-effort sample lost on a loaded machine moves a dwell's average a little).
    assert np.max(np.abs(diff)) < 0.3, diff
    figures = calibrated["client"].get(["calibration.status", "calibration.poses_used", "calibration.chi2_dof"])
    assert figures["calibration.status"] == "calibrated" and abs(figures["calibration.poses_used"] - offline.poses_used) <= 1


def test_outside_sets_are_refused(calibrated):
    client = calibrated["client"]
    result = client.set([Parameter("geometry.cable_offsets", value=[0.0] * 6)])
    assert not result.results[0].successful and "cannot be set from outside" in result.results[0].reason
    result = client.set([Parameter("calibration.status", value="hacked")])
    assert not result.results[0].successful
    result = client.set([Parameter("noise.cable", value=1.0)])  # settings are read-only
    assert not result.results[0].successful
    assert np.allclose(_geometry(client).to_vector(), calibrated["geometry"].to_vector(), rtol=0, atol=1e-12)


def test_parameter_queries_answer_while_identifying(calibrated):
    client = calibrated["client"]
    before = int(client.get(["calibration.updates"])["calibration.updates"])
    # Another process asks for identifications, one after the other, while this one queries.
    caller = subprocess.Popen([sys.executable, "-m", "cable_calibration.cli.main", "call", "calibrate_now", "--repeat", "8"],
                              stdout=subprocess.PIPE, text=True)  # fmt: skip
    # Measure once the caller is up and its first identification is through: its start-up
    # and discovery load the machine, not the node's identification.
    first = caller.stdout.readline()  # the first answer
    latencies = []
    # This process's garbage collector must not pause the measurement: it is the node's
    # answers that are timed, not this test's housekeeping.
    gc.collect()
    gc.disable()
    try:
        while caller.poll() is None:
            t0 = time.perf_counter()
            client.get(["geometry.base_attachments", "calibration.status"])
            latencies.append(time.perf_counter() - t0)
    finally:
        gc.enable()
    out = first + caller.stdout.read()
    print(f"parameter queries during identifications: {len(latencies)}, median {np.median(latencies) * 1e3:.1f} ms, max {max(latencies) * 1e3:.1f} ms")
    assert caller.returncode == 0 and out.count("calibrate_now:") == 8, out
    assert len(latencies) > 20
    assert max(latencies) < 0.1, f"slowest parameter query {max(latencies) * 1e3:.0f} ms"
    assert int(client.get(["calibration.updates"])["calibration.updates"]) >= before  # the node kept working


def _publisher(node, msg_type, topic):
    return node.create_publisher(msg_type, topic, QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))


def test_bad_live_input_is_counted_and_changes_nothing(calibrated):
    ctx, client = calibrated["ctx"], calibrated["client"]
    geometry = _geometry(client).to_vector()
    node = rclpy.create_node("bad_input", context=ctx)
    js = _publisher(node, JointState, "/joint_states")
    imu1 = _publisher(node, Imu, "/inclinometer_1/imu")
    imu2 = _publisher(node, Imu, "/inclinometer_2/imu")
    assert wait_until(lambda: js.get_subscription_count() and imu1.get_subscription_count() and imu2.get_subscription_count(), 10)
    stamp = 1_800_000_000.0
    lengths = np.full(6, 0.9)
    level = np.eye(3)
    for i in range(20):
        bad = lengths_to_joint_state(lengths, JOINTS, stamp + i * 0.01)
        bad.position[2] = math.nan
        js.publish(bad)
        js.publish(lengths_to_joint_state(lengths, ["j1", "j2", "j3", "j4", "j5", "j6"], stamp + i * 0.01))
        garbage = tilt_state_to_imu(level, stamp + i * 0.01, "imu")
        garbage.orientation.w = 0.0  # zero quaternion
        imu1.publish(garbage)
        absent = Imu()
        absent.orientation_covariance[0] = -1.0
        absent.linear_acceleration_covariance[0] = -1.0
        imu2.publish(absent)
        nan_accel = Imu()
        nan_accel.orientation_covariance[0] = -1.0
        nan_accel.linear_acceleration.x = math.nan
        imu2.publish(nan_accel)
    # Out-of-order and repeated stamps, then a dwell with inclinometer 2 silent.
    for t in (stamp + 5.0, stamp + 4.0, stamp + 4.0, stamp + 3.0):
        js.publish(lengths_to_joint_state(lengths, JOINTS, t))
    for i in range(300):
        t = stamp + 10.0 + i * 0.01
        js.publish(lengths_to_joint_state(lengths, JOINTS, t))
        imu1.publish(tilt_state_to_imu(level, t + 0.002, "imu"))
        time.sleep(0.001)
    time.sleep(0.5)
    status, values = _diagnostics(ctx, 3.0)
    node.destroy_node()
    assert int(values["rejected /joint_states non_finite"]) == 20
    assert int(values["rejected /joint_states missing_joint"]) == 20
    assert int(values["rejected /inclinometer_1/imu bad_quaternion"]) == 20
    assert int(values["rejected /inclinometer_2/imu no_tilt_source"]) == 20
    assert int(values["rejected /inclinometer_2/imu non_finite"]) == 20
    assert int(values["rest time_jump"]) >= 1 and int(values["rest sample_duplicate_stamp"]) >= 1
    assert int(values.get("rest rejected_inclinometer_2_silent", 0)) >= 1
    assert np.allclose(_geometry(client).to_vector(), geometry, rtol=0, atol=1e-12)
    ok, _ = client.trigger("save")  # alive and answering
    assert ok


def test_a_bag_played_in_a_loop_changes_nothing(calibrated):
    client = calibrated["client"]
    geometry = _geometry(client).to_vector()
    player = subprocess.Popen([sys.executable, "-m", "cable_calibration.cli.main", "play", str(BAG), "--rate", "20", "--loop", "--wait", "10"])
    time.sleep(18.0)  # more than one pass at 20x (11.5 s)
    player.send_signal(signal.SIGINT)
    player.wait(timeout=30)
    time.sleep(2.5)
    _, values = _diagnostics(calibrated["ctx"], 2.0)
    assert int(values["rest time_jump"]) >= 2
    assert int(values.get("window duplicate", 0)) > 0
    assert np.allclose(_geometry(client).to_vector(), geometry, rtol=0, atol=1e-12)


def test_restart_restores_geometry_and_window(calibrated):
    node, client = calibrated["node"], calibrated["client"]
    geometry = _geometry(client).to_vector()
    _, values = _diagnostics(calibrated["ctx"], 1.5)
    poses = int(values["window_poses"])
    assert node.stop(signal.SIGTERM) == 0
    assert "shut down" in node.text()
    again = NodeProcess(calibrated["tmp"] / "state.json", calibrated["tmp"] / "node2.log")
    calibrated["node"] = again
    client.wait_for_node(timeout=60)
    assert wait_until(lambda: np.array_equal(_geometry(client).to_vector(), geometry), 10)
    _, values = _diagnostics(calibrated["ctx"], 1.5)
    assert int(values["window_poses"]) == poses
    assert client.get(["calibration.status"])["calibration.status"] == "restored"
    assert "restored the calibrated geometry" in again.text()


def test_reset_and_save(calibrated):
    from rcl_interfaces.msg import ParameterEvent

    client, ctx = calibrated["client"], calibrated["ctx"]
    ok, path = client.trigger("save")
    assert ok and Path(path).is_file()
    saved = yaml.safe_load(Path(path).read_text())["/cable_calibration"]["ros__parameters"]
    assert len(saved["geometry"]["base_attachments"]) == 18
    # A controller follows the geometry on /parameter_events: one event carries all of it.
    listener = rclpy.create_node("event_listener", context=ctx)
    events = []
    listener.create_subscription(ParameterEvent, "/parameter_events", lambda m: events.append(m), 100)
    executor = rclpy.executors.SingleThreadedExecutor(context=ctx)
    executor.add_node(listener)
    executor.spin_once(timeout_sec=0.5)
    ok, message = client.trigger("reset")
    deadline = time.monotonic() + 5
    ours = []
    while time.monotonic() < deadline and not ours:
        executor.spin_once(timeout_sec=0.1)
        ours = [e for e in events if e.node == "/cable_calibration" and any(p.name == "geometry.base_attachments" for p in e.changed_parameters)]
    executor.shutdown()
    listener.destroy_node()
    assert ours, "no /parameter_events message from the node"
    changed = {p.name for p in ours[0].changed_parameters}
    assert set(GEOMETRY_NAMES) <= changed and "calibration.status" in changed
    assert ok
    assert np.allclose(_geometry(client).to_vector(), calibrated["nominal"].to_vector())
    ok, message = client.trigger("calibrate_now")
    assert not ok and "not enough poses" in message


@pytest.mark.parametrize(
    "content",
    ["{{{ not json", '{"format": 1, "robot": "other_robot"}', '{"format": 1, "robot": "paper_robot", "fingerprint": "x"}', "[1, 2]"],
)
def test_bad_state_files_are_refused(ros, tmp_path, content):
    ctx, client = ros
    state = tmp_path / "state.json"
    state.write_text(content)
    node = NodeProcess(state, tmp_path / "node.log")
    try:
        client.wait_for_node(timeout=60)
        assert client.get(["calibration.status"])["calibration.status"] == "nominal"
        assert wait_until(lambda: "starting from the nominal geometry" in node.text(), 5)
    finally:
        assert node.stop() == 0
