"""The reference controller (``cable_ik_controller``): a task of target poses, worked by
inverse kinematics on the geometry the calibration node publishes, picked up only at rest.

- Geometry: :class:`~.geometry_client.GeometryClient` on the calibration node
  (``calibration_node``): its ``geometry.*`` and the robot's settings (``robot.*``) read
  once, then every update from ``/parameter_events``, whole. A new geometry is taken into
  use only while the platform rests (dwelling or idle), never during a move: each move is
  computed on one geometry (its version, ``calibration.updates``, is the parameter
  ``geometry_version`` of this node).
- Commands: for a target pose the encoder readings the model predicts there
  (:func:`~cable_calibration.model.inverse_kinematics.encoder_commands`: offsets, pulleys,
  the stretch of the statics' tensions; offsets moved on by the creep the node follows), as
  a ``trajectory_msgs/JointTrajectory`` on ``command_topic`` (ros2_control's joint
  trajectory controller's input): one point, zero velocities and accelerations (rest to
  rest), reached ``time_from_start`` later; its duration keeps the fastest cable under
  ``cable_speed`` (a minimum-jerk profile peaks at 1.875 times its mean speed), at least
  ``min_move_s``. Then the target is held ``dwell_s``.
- Task: ``task_file`` (:mod:`~cable_calibration.io.task_file`; its ``loop``) or a
  ``geometry_msgs/PoseArray`` on ``~/task`` (replaces the task; ``loop`` parameter; dwells
  ``dwell_s``). When the task is done (or there is none) and ``visit_next_poses``, it visits
  the calibration node's ``~/next_poses`` (PoseArray, latched: poses the calibration would
  learn most from, best first), each once, and waits for the next list.
- Reports: ``~/reached`` (``geometry_msgs/PoseStamped``: each target reached, stamped at
  the start of its dwell); embedded in a process (the closed-loop command), ``on_reached``
  and ``on_switch`` callbacks.

Run with ``use_sim_time`` when the robot is simulated (``cable_robot_sim`` publishes
``/clock``): ``cable_ik_controller --ros-args -p use_sim_time:=true -p task_file:=TASK.yaml``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Callable

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import PoseArray, PoseStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.time import Time
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from msg_adapters import Rejected, joint_state_lengths

from ..io.params_files import NODE_NAME as CALIBRATION_NODE
from ..io.task_file import Task, read_task
from ..model.inverse_kinematics import held_command
from ..model.robot import Physics
from .geometry_client import GeometryClient, PublishedGeometry
from .node_main import spin_node

NODE_NAME = "cable_ik_controller"
PEAK_SPEED = 1.875  # a minimum-jerk profile's peak speed over its mean
SETTINGS = (  # the robot's settings the controller reads from the calibration node
    "robot.cable_joints",
    "robot.mass",
    "robot.center_of_mass",
    "robot.tension_min",
    "robot.tension_max",
    "robot.cable_stiffness",
    "topics.joint_states",
    "markers.frame_id",
)
PARAMETERS = {  # name: (default, description)
    "calibration_node": (CALIBRATION_NODE, "The calibration node, with its namespace if any."),
    "task_file": ("", "Task file of target poses (see docs/closed_loop.md); '': none (~/task or next poses)."),
    "loop": (True, "Start a task from ~/task over after its last target."),
    "dwell_s": (2.0, "s, the dwell at a target of ~/task or ~/next_poses."),
    "cable_speed": (0.2, "m/s, the fastest cable's peak speed in a move."),
    "min_move_s": (1.0, "s, the shortest move."),
    "command_topic": ("joint_trajectory_controller/joint_trajectory", "Where JointTrajectory commands go."),
    "visit_next_poses": (True, "When the task is done, visit the calibration node's ~/next_poses."),
    "tick_hz": (20.0, "Hz of the node's clock (simulated with use_sim_time) at which it steps."),
}


@dataclass(frozen=True)
class Reached:
    """A target reached: ``position`` (3,) m and ``rotation`` (3, 3) of the target, its
    dwell from ``start`` to ``end`` (s, the node's clock), the ``version`` of the geometry
    its move was computed on, and where it came from (``source``: task or next_poses,
    ``index`` in it)."""

    position: np.ndarray
    rotation: np.ndarray
    start: float
    end: float
    version: int
    source: str
    index: int


@dataclass(frozen=True)
class _Target:
    position: np.ndarray
    rotation: np.ndarray
    dwell: float
    source: str
    index: int


class _Targets:
    """What to visit next: the task in order (over again if it loops), then, if asked, the
    calibration node's next poses, each once."""

    def __init__(self):
        self.task: Task | None = None
        self.done = 0  # targets of the task handed out
        self.next_poses: list[_Target] = []

    def set_task(self, task: Task) -> None:
        self.task, self.done = task, 0

    def next(self, visit_next_poses: bool) -> _Target | None:
        task = self.task
        if task is not None and (task.loop or self.done < len(task)):
            k = self.done % len(task)
            self.done += 1
            return _Target(task.position[k], task.rotation[k], float(task.dwell[k]), "task", k)
        if visit_next_poses and self.next_poses:
            return self.next_poses.pop(0)
        return None


def _poses(msg: PoseArray) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N, 3) and rotations (N, 3, 3) of a PoseArray."""
    position = np.array([[p.position.x, p.position.y, p.position.z] for p in msg.poses]).reshape(-1, 3)
    quaternions = np.array([[p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w] for p in msg.poses])
    rotation = Rotation.from_quat(quaternions).as_matrix() if len(quaternions) else np.zeros((0, 3, 3))
    return position, rotation


class IKController(Node):
    """See the module docstring. ``on_reached(Reached)`` and ``on_switch(version, stamp)``:
    called on the executor for each target reached and each geometry taken into use."""

    def __init__(
        self,
        on_reached: Callable[[Reached], None] | None = None,
        on_switch: Callable[[int, float], None] | None = None,
        **kwargs,
    ):
        super().__init__(NODE_NAME, **kwargs)
        self.options = {
            n: self.declare_parameter(n, d, ParameterDescriptor(description=t)).value
            for n, (d, t) in PARAMETERS.items()
        }
        self._own = False
        self.declare_parameter("geometry_version", -1, ParameterDescriptor(description="calibration.updates in use"))
        self.add_on_set_parameters_callback(self._on_set)
        self.on_reached, self.on_switch = on_reached, on_switch
        self.client = GeometryClient(self, self.options["calibration_node"], settings=SETTINGS)
        self.in_use: PublishedGeometry | None = None
        self.targets = _Targets()
        if self.options["task_file"]:
            self.targets.set_task(read_task(self.options["task_file"]))
        self.readings: np.ndarray | None = None
        self.phase, self.target, self.version_moved = "waiting", None, -1
        self.move_end = self.dwell_end = 0.0
        self.switches = 0
        self._commands = self.create_publisher(JointTrajectory, self.options["command_topic"], 10)
        self._reached = self.create_publisher(PoseStamped, "~/reached", 10)
        self.create_subscription(PoseArray, "~/task", self._on_task, 10)
        latched = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        next_topic = f"/{self.options['calibration_node'].strip('/')}/next_poses"
        self.create_subscription(PoseArray, next_topic, self._on_next_poses, latched)
        self._joint_states = None
        self.create_timer(1.0 / self.options["tick_hz"], self._tick)

    # --- inputs ----------------------------------------------------------------------------
    def _on_set(self, params) -> SetParametersResult:
        if not self._own and any(p.name == "geometry_version" for p in params):
            return SetParametersResult(successful=False, reason="geometry_version is the controller's to set")
        return SetParametersResult(successful=True)

    def _on_task(self, msg: PoseArray) -> None:
        position, rotation = _poses(msg)
        if not len(position):
            return
        dwell = np.full(len(position), float(self.options["dwell_s"]))
        self.targets.set_task(
            Task(position, rotation, dwell, msg.header.frame_id or "cable_base", self.options["loop"])
        )
        self.get_logger().info(f"a new task of {len(position)} targets from ~/task")

    def _on_next_poses(self, msg: PoseArray) -> None:
        position, rotation = _poses(msg)
        dwell = float(self.options["dwell_s"])
        self.targets.next_poses = [
            _Target(p, r, dwell, "next_poses", k) for k, (p, r) in enumerate(zip(position, rotation))
        ]

    def _on_joint_state(self, msg) -> None:
        try:
            self.readings = joint_state_lengths(msg, self.client.settings["robot.cable_joints"])
        except Rejected:
            pass

    # --- stepping --------------------------------------------------------------------------
    def _tick(self) -> None:
        if self.client.current is None:
            return
        if self._joint_states is None:  # the robot's encoders, on the calibration node's topic
            topic = self.client.settings["topics.joint_states"]
            self._joint_states = self.create_subscription(
                JointState, topic, self._on_joint_state, qos_profile_sensor_data
            )
        now = self.get_clock().now().nanoseconds * 1e-9
        if self.readings is None:
            return
        if self.phase == "moving" and now >= self.move_end:
            self.phase = "dwelling"
        if self.phase != "moving" and not self.client.current.same_as(self.in_use):
            self._switch(now)  # at rest only
        if self.phase == "dwelling" and now >= self.dwell_end:
            self._report(self.target)
            self.phase = "idle"
        if self.phase in ("idle", "waiting"):
            self._go(now)

    def _switch(self, now: float) -> None:
        before = self.in_use.version if self.in_use is not None else None
        self.in_use = self.client.current
        self._own = True
        try:
            self.set_parameters([Parameter("geometry_version", value=self.in_use.version)])
        finally:
            self._own = False
        self.switches += 1
        self.get_logger().info(
            f"geometry {self.in_use.version} ({self.in_use.status}) in use from {now:.2f} s, at rest (was {before})"
        )
        if self.on_switch is not None:
            self.on_switch(self.in_use.version, now)

    def _go(self, now: float) -> None:
        """Command the move to the next target, if any (a target the model cannot hold is skipped)."""
        target = self.targets.next(self.options["visit_next_poses"])
        if target is None:
            self.phase = "idle"
            return
        s = self.client.settings
        physics = Physics(
            s["robot.mass"], tuple(s["robot.center_of_mass"]), s["robot.tension_min"], s["robot.tension_max"]
        )
        stiffness = np.asarray(s["robot.cable_stiffness"], dtype=float)
        geometry = self.in_use.at(now)
        command = held_command(geometry, target.position, target.rotation, physics, stiffness)
        if command is None:
            self.get_logger().warning(
                f"target {target.index} of {target.source}: no tensions within the limits hold it; skipped"
            )
            return
        duration = max(
            self.options["min_move_s"],
            PEAK_SPEED * float(np.max(np.abs(command - self.readings))) / self.options["cable_speed"],
        )
        self._commands.publish(self._trajectory(command, now, duration))
        self.phase, self.target, self.version_moved = "moving", target, self.in_use.version
        self.move_end, self.dwell_end = now + duration, now + duration + target.dwell

    def _trajectory(self, command: np.ndarray, now: float, duration: float) -> JointTrajectory:
        msg = JointTrajectory()
        msg.header.stamp = Time(nanoseconds=round(now * 1e9)).to_msg()
        msg.joint_names = list(self.client.settings["robot.cable_joints"])
        point = JointTrajectoryPoint()
        point.positions = [float(v) for v in command]
        point.velocities = point.accelerations = [0.0] * len(command)
        point.time_from_start = Duration(sec=int(duration), nanosec=int((duration % 1.0) * 1e9))
        msg.points = [point]
        return msg

    def _report(self, target: _Target) -> None:
        reached = Reached(
            target.position,
            target.rotation,
            self.move_end,
            self.dwell_end,
            self.version_moved,
            target.source,
            target.index,
        )
        msg = PoseStamped()
        msg.header.stamp = Time(nanoseconds=round(self.move_end * 1e9)).to_msg()
        msg.header.frame_id = self.client.settings["markers.frame_id"]
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in target.position)
        q = Rotation.from_matrix(target.rotation).as_quat(canonical=True)
        msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z, msg.pose.orientation.w = (
            float(v) for v in q
        )
        self._reached.publish(msg)
        if self.on_reached is not None:
            self.on_reached(reached)


def main(args: list[str] | None = None) -> int:
    return spin_node(NODE_NAME, IKController, args)


if __name__ == "__main__":
    sys.exit(main())
