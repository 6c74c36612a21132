"""The loop closed over real DDS: the simulated robot and the calibration node in processes of
their own, the reference controller, the evaluator and a client helper in this one (a context
of this module's own), on the paper's robot at 10x real time. Every wait is on a condition
with a deadline."""

import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import Pose, PoseArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from scipy.spatial.transform import Rotation
from trajectory_msgs.msg import JointTrajectory

from cable_calibration.io.published import GEOMETRY_NAMES
from cable_calibration.io.task_file import read_task
from cable_calibration.model.inverse_kinematics import encoder_commands
from cable_calibration.model.robot import Physics
from cable_calibration.ros.geometry_client import GeometryClient
from cable_calibration.ros.ik_controller import IKController
from cable_calibration.ros.loop_evaluator import LoopEvaluator
from ros_helpers import CONFIG, ROOT, NodeProcess

TASK = ROOT / "config" / "tasks" / "paper_robot.yaml"
TRUTH = ROOT / "bags" / "paper_robot_truth.yaml"
COMMANDS = "joint_trajectory_controller/joint_trajectory"
RATE = 10.0
DEADLINE_S = 240.0  # s of wall time for each stage


def _sim_robot(tmp: Path) -> subprocess.Popen:
    args = ["-p", f"robot_params_file:={CONFIG}", "-p", f"truth_file:={TRUTH}", "-p", f"rate:={RATE}"]
    args += ["-p", "sensors.cable_rate:=50.0", "-p", "sensors.tilt_rate:=50.0"]  # half the messages: a shared CI
    log = open(tmp / "cable_robot_sim.log", "w")
    return subprocess.Popen(
        [sys.executable, "-m", "cable_calibration.ros.sim_robot", "--ros-args", *args], stdout=log, stderr=log
    )


class Loop:
    """The three nodes and what the test sees of them."""

    def __init__(self, ros, tmp: Path):
        self.ros = ros
        # The node's own guidance off: test_idle_the_controller_visits_the_next_poses publishes ~/next_poses itself
        # (the guidance's tests are its own), and the CI machine is spared its process.
        self.node = NodeProcess(tmp, "cable_calibration", params=("use_sim_time:=true", "guidance.enabled:=false"))
        self.sim = _sim_robot(tmp)
        self.switches: list = []  # (version, the controller's PublishedGeometry in use)
        self.updates: list = []  # the client helper's on_update calls
        ctx = ros.ctx
        self.evaluator = LoopEvaluator(COMMANDS, context=ctx)
        overrides = [Parameter("use_sim_time", value=True), Parameter("task_file", value=str(TASK))]
        self.controller = IKController(
            on_reached=self.evaluator.reached,
            on_switch=lambda version, _stamp: self.switches.append((version, self.controller.in_use)),
            context=ctx,
            parameter_overrides=overrides,
        )
        self.helper_node = rclpy.create_node("cc_test_client_helper", context=ctx)
        self.helper = GeometryClient(self.helper_node, "cable_calibration", on_update=self.updates.append)
        self.executor = SingleThreadedExecutor(context=ctx)
        for n in (self.controller, self.evaluator, self.helper_node):
            self.executor.add_node(n)
        self.stopping = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()
        self.client = ros.client("cable_calibration")

    def _spin(self) -> None:
        # Until close() asks: the thread ends before the executor is shut down (shutting an
        # executor down while its thread is in a callback's handler destroys the guard
        # condition that handler triggers: rclpy's InvalidHandle in the thread).
        while not self.stopping.is_set():
            self.executor.spin_once(timeout_sec=0.1)

    def wait(self, condition, what: str, timeout: float = DEADLINE_S) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.sim.poll() is not None or self.node.proc.poll() is not None:
                pytest.fail(f"a node ended while waiting for {what}:\n{self.node.text()}")
            if condition():
                return
            time.sleep(0.2)
        pytest.fail(f"no {what} within {timeout} s; node log:\n{self.node.text()[-3000:]}")

    def targets(self, since_version: int = 1):
        return [t for t in self.evaluator.targets if t.geometry_version >= since_version]

    def close(self) -> None:
        self.stopping.set()
        self.thread.join(timeout=10)
        self.executor.shutdown()
        for n in (self.controller, self.evaluator, self.helper_node):
            n.destroy_node()
        if self.sim.poll() is None:
            self.sim.send_signal(2)
        self.sim.wait(timeout=30)
        self.node.stop()


@pytest.fixture(scope="module")
def loop(ros, tmp_path_factory):
    run = Loop(ros, tmp_path_factory.mktemp("closed_loop"))
    run.node.wait_up(run.client)
    yield run
    run.close()


def _calibrated_targets(loop, n=12):
    loop.wait(lambda: len(loop.targets(1)) >= n, f"{n} targets reached with a calibrated geometry")
    return loop.targets(1)


def test_the_error_at_the_targets_falls_below_half_a_millimetre(loop):
    targets = _calibrated_targets(loop)
    before = [t.error_m for t in loop.evaluator.targets if t.geometry_version == 0]
    assert len(before) >= 5 and np.median(before) > 0.01  # centimetres at first: the nominal geometry
    late = [t.error_m for t in targets[-8:]]
    assert np.median(late) < 0.5e-3, [round(e * 1e3, 4) for e in late]
    assert loop.evaluator.switches_in_moves() == 0


def test_the_controller_uses_the_published_geometry_whole(loop):
    _calibrated_targets(loop)
    compared = 0
    for version, in_use in list(loop.switches):
        published = loop.client.get(list(GEOMETRY_NAMES) + ["calibration.updates"])
        if published["calibration.updates"] != version:
            continue  # the node has moved on since: this switch cannot be compared any more
        for name in GEOMETRY_NAMES:
            assert np.array_equal(in_use.values[name], published[name]), name
        compared += 1
    assert compared >= 1 and loop.switches[0][0] == 0  # the nominal first
    versions = [v for v, _ in loop.switches]
    assert versions == sorted(versions)  # each update once, in order
    assert loop.evaluator.switches_in_moves() == 0  # taken into use at rest only


def test_the_sim_robots_streams_are_accepted_with_nothing_rejected(loop):
    _calibrated_targets(loop)
    loop.wait(lambda: loop.evaluator.intake("cable_calibration")["received"] > 0, "the node's diagnostics")
    intake = loop.evaluator.intake("cable_calibration")
    assert intake["rejected"] == 0 and intake["published"] > 0
    assert intake["dwells_kept"] >= 0.7 * intake["dwells_found"]


def test_the_client_helper_follows_the_real_node(loop):
    _calibrated_targets(loop)
    published = loop.client.get(list(GEOMETRY_NAMES) + ["calibration.updates", "calibration.std.cable_offsets"])
    latest = published["calibration.updates"]
    loop.wait(lambda: loop.helper.current is not None and loop.helper.current.version >= latest, "the helper's version")
    current = loop.helper.current
    for name in GEOMETRY_NAMES:
        assert np.array_equal(current.values[name], published[name]), name
    assert np.allclose(current.std[current.geometry.layout.offsets], published["calibration.std.cable_offsets"])
    versions = [u.version for u in loop.updates]
    assert versions[0] == 0 and versions == sorted(set(versions)) and loop.helper.events_applied >= len(versions) - 1


def test_a_change_injected_is_found_and_followed(loop):
    targets = _calibrated_targets(loop, 20)
    steady = float(np.median([t.error_m for t in targets[-10:]]))
    sim = loop.ros.client("cable_robot_sim")
    assert sim.set([Parameter("changes", value=["base_shift=5:0.004,0,0"])]).results[0].successful
    version = loop.controller.in_use.version
    loop.wait(
        lambda: loop.client.get(["calibration.changes_detected"])["calibration.changes_detected"] >= 1, "a change"
    )
    loop.wait(lambda: "resolved" in loop.client.get(["calibration.last_change"])["calibration.last_change"], "resolved")
    text = loop.client.get(["calibration.last_change"])["calibration.last_change"]
    assert re.search(r"base anchor 5 moved \((3\.9|4\.0)\d", text), text  # named, 4 mm along x
    after = loop.client.get(["calibration.updates"])["calibration.updates"]
    assert after > version
    loop.wait(lambda: len(loop.targets(after)) >= 6, "targets reached with the recovered geometry")
    recovered = [t.error_m for t in loop.targets(after)]
    jumped = [t.error_m for t in loop.evaluator.targets if version <= t.geometry_version < after]
    assert max(jumped) > 2 * steady  # the slip showed at the targets ...
    assert np.median(recovered) < 0.5e-3  # ... and the calibrated accuracy came back
    assert loop.evaluator.switches_in_moves() == 0


def test_idle_the_controller_visits_the_next_poses(loop):
    _calibrated_targets(loop, 1)
    ctx = loop.ros.ctx
    commands: list = []
    listener = rclpy.create_node("cc_test_next_poses", context=ctx)
    listener.create_subscription(JointTrajectory, "/cc_idle/joint_trajectory", commands.append, 10)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    # The node publishes ~/next_poses (docs/guidance.md; off in this loop); here the test does, by that contract.
    publisher = listener.create_publisher(PoseArray, "/cable_calibration/next_poses", latched)
    task = read_task(TASK)
    msg = PoseArray()
    msg.header.frame_id = "cable_base"
    for k in (3, 7):
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = (float(v) for v in task.position[k])
        q = Rotation.from_matrix(task.rotation[k]).as_quat()
        pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = (float(v) for v in q)
        msg.poses.append(pose)
    publisher.publish(msg)
    overrides = [Parameter("use_sim_time", value=True), Parameter("command_topic", value="/cc_idle/joint_trajectory")]
    switches: list = []  # (stamp, the geometry taken into use)
    idle = IKController(
        on_switch=lambda _version, stamp: switches.append((stamp, idle.in_use)),
        context=ctx,
        parameter_overrides=overrides,
        cli_args=["--ros-args", "-r", "__node:=cc_idle"],
    )
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(idle)
    executor.add_node(listener)
    try:
        deadline = time.monotonic() + DEADLINE_S
        while len(commands) < 2 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert len(commands) == 2, "the controller did not visit both next poses"
        s = idle.client.settings
        physics = Physics(
            s["robot.mass"], tuple(s["robot.center_of_mass"]), s["robot.tension_min"], s["robot.tension_max"]
        )
        for command, k in zip(commands, (3, 7)):
            stamp = command.header.stamp.sec + command.header.stamp.nanosec * 1e-9
            # The geometry in use when it moved (the stamp went through integer nanoseconds: 1 ns of slack).
            in_use = [g for t, g in switches if t <= stamp + 1e-9][-1]
            geometry = in_use.at(stamp)
            expected = encoder_commands(geometry, task.position[k][None], task.rotation[k][None], physics).readings[0]
            assert np.allclose(command.points[-1].positions, expected, atol=1e-12)
        end = time.monotonic() + 3.0  # each once: nothing more to visit
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
        assert len(commands) == 2
    finally:
        executor.shutdown()
        idle.destroy_node()
        listener.destroy_node()


def test_last_the_counts_compare_once_the_sensors_stop(loop):
    # Last in the module: it stops the simulated robot's sensors. While messages flow, each side's
    # count is taken at its own diagnostics, a second of wall time apart: the node could show more
    # received than the robot had published.
    _calibrated_targets(loop, 1)
    future = loop.evaluator.stop_sensors()
    assert future is not None
    loop.wait(lambda: future.done() and loop.evaluator.intake_settled("cable_calibration"), "final counts")
    assert future.result().success and "sensors stopped" in future.result().message
    final = loop.evaluator.intake("cable_calibration")
    assert 0.9 * final["published"] <= final["received"] <= final["published"], final
    time.sleep(2.5)  # two more diagnostics of each: nothing more published or received
    later = loop.evaluator.intake("cable_calibration")
    assert (later["published"], later["received"]) == (final["published"], final["received"])
