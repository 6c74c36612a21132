"""A simulated cable robot as a ROS 2 node (``cable_robot_sim``): it takes cable-length
commands as ros2_control's joint trajectory controller does, moves the platform where the
robot's true geometry puts it, and publishes what a driver publishes, in simulated time.

- Commands: ``trajectory_msgs/JointTrajectory`` on ``command_topic`` (default
  ``joint_trajectory_controller/joint_trajectory``, relative): joint names
  ``robot.cable_joints`` (every one, any order), positions the encoder readings to reach
  (m), each point reached ``time_from_start`` after the header stamp (zero: on arrival),
  rest to rest (:mod:`~cable_calibration.sim.robot_run`), from where the motors are when it
  arrives (a point already due is skipped, but the last); a new trajectory replaces the
  one in course. The last point is held: a dwell.
- The platform: :mod:`~cable_calibration.sim.driven_robot` on the true geometry
  (``truth_file``: a params file with ``geometry.*``, or a simulated bag's truth file):
  direct kinematics for six rigid cables, the static equilibrium for elastic ones, and the
  winches' slack prevention at ``min_tension``.
- Sensors: every kind of :data:`~.sim_sensors.SENSOR_KINDS` on the topics of the robot's
  params file (``robot_params_file``), header-stamped in simulated time, with the noise of
  its settings and the sensor errors of the parameters.
- Time: simulated, ``rate`` times real time, from ``start_stamp``, published on ``/clock``
  (nodes with ``use_sim_time`` follow it; the calibration node uses header stamps).
- Changes while it runs: parameter ``changes`` (strings ``KIND=VALUES[@T]``,
  :mod:`~cable_calibration.sim.change_spec`), each made once when its time comes, at the
  platform's next rest, and logged.
- ``/diagnostics``: ``cable_robot_sim: sensors`` at 1 Hz of wall time, the messages
  published per topic, the simulated time, the changes made, ``sensors_stopped``.
- ``~/stop_sensors`` (``std_srvs/Trigger``, for the end of an evaluation): from then on no
  sensor message is published (time, commands and the true pose go on), so that the messages
  published, in its answer and in every later ``/diagnostics``, are final and can be compared
  with what a node received once its own count stops moving.
- For evaluation only: ``~/true_pose`` (``geometry_msgs/PoseStamped``, frame
  ``markers.frame_id``, ``true_pose_rate`` Hz of simulated time): the platform body's pose.

Run: ``cable_robot_sim --ros-args -p robot_params_file:=config/paper_robot.yaml -p
truth_file:=bags/paper_robot_truth.yaml -p rate:=10.0``.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from scipy.spatial.transform import Rotation
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ..errors import CalibrationError, ConfigError
from ..io.geometry_file import read_geometry
from ..io.settings import Settings
from ..model.inverse_kinematics import held_command
from ..sim.change_spec import ChangeSpec, parse_change
from ..sim.driven_robot import DrivenRobot
from ..sim.robot_run import RobotRun
from ..sim.world import World
from .sim_sensors import SensorErrors, robot_sensors
from .node_main import spin_node

NODE_NAME = "cable_robot_sim"
TICK_S = 0.01  # s of wall time between ticks
MAX_TICK_SIM = 0.25  # s of simulated time a tick may advance at most (a late tick does not burst)
LATE_S = 0.1  # s of simulated time: a trajectory whose last point is due sooner reaches it this late
PARAMETERS = {  # name: (default, description)
    "robot_params_file": ("", "The robot's params file (settings: joints, topics, noise, physics, stiffness)."),
    "truth_file": ("", "The true geometry: a params file with geometry.* or a simulated bag's truth file."),
    "rate": (1.0, "Simulated time runs this many times faster than real time."),
    "start_stamp": (0.0, "Simulated time at the start, s."),
    "seed": (1, "Seed of the sensors' noise."),
    "min_tension": (-1.0, "N: a winch reels in a cable pulling less (slack prevention); -1: robot.tension_min."),
    "command_topic": ("joint_trajectory_controller/joint_trajectory", "Where JointTrajectory commands come."),
    "true_pose_rate": (20.0, "Hz of simulated time of ~/true_pose (evaluation only)."),
    "changes": ([""], "Changes of the robot, KIND=VALUES[@T] (see docs/closed_loop.md); only added to."),
    "sensors.cable_rate": (100.0, "Hz, JointState samples."),
    "sensors.tilt_rate": (100.0, "Hz, samples of each inclinometer."),
    "sensors.tilt_noise_tau": (0.0, "s, correlation time of the inclinometers' noise (0: white)."),
    "sensors.cable_resolution": (0.0, "m, encoder count (0: none)."),
    "sensors.tension_noise": (0.5, "N, force sensors' noise on the efforts."),
}


def _stamp(seconds: float) -> Time:
    sec = int(np.floor(seconds))
    return Time(sec=sec, nanosec=min(int(round((seconds - sec) * 1e9)), 999_999_999))


class SimRobotNode(Node):
    """See the module docstring. Raises :class:`ConfigError` for missing or bad files."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        values = {
            name: self.declare_parameter(name, default, ParameterDescriptor(description=text)).value
            for name, (default, text) in PARAMETERS.items()
        }
        if not values["robot_params_file"] or not values["truth_file"]:
            raise ConfigError("cable_robot_sim needs robot_params_file and truth_file")
        self.settings = Settings.from_file(values["robot_params_file"])
        self.rate = float(values["rate"])
        if not self.rate > 0:
            raise ConfigError(f"rate must be positive, got {self.rate}")
        self.start = self.now = float(values["start_stamp"])
        self.rng = np.random.default_rng(int(values["seed"]))
        self._make_robot(read_geometry(values["truth_file"]), float(values["min_tension"]))
        errors = SensorErrors(
            values["sensors.cable_rate"],
            values["sensors.tilt_rate"],
            tilt_noise_tau=values["sensors.tilt_noise_tau"],
            cable_resolution=values["sensors.cable_resolution"],
            tension_noise=values["sensors.tension_noise"],
        )
        self.sensors = robot_sensors(self.settings, errors, self.start)
        qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
        self._sensor_pubs = [self.create_publisher(s.type, s.topic, qos) for s in self.sensors]
        self._clock_pub = self.create_publisher(ClockMsg, "/clock", 10)
        self._true_pose = self.create_publisher(PoseStamped, "~/true_pose", 10)
        self._pose_period, self._next_pose = 1.0 / float(values["true_pose_rate"]), self.start
        self.create_subscription(JointTrajectory, values["command_topic"], self._on_command, 10)
        self.changes: list[ChangeSpec] = []
        self._due: list[ChangeSpec] = []
        self._asked = [c for c in values["changes"] if c]
        self._schedule(self._asked)
        self.add_on_set_parameters_callback(self._on_set)
        self.published = {self.resolve_topic_name(s.topic): 0 for s in self.sensors}
        self._diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.sensors_stopped = False
        self.create_service(Trigger, "~/stop_sensors", self._stop_sensors)
        self._wall = time.monotonic()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(TICK_S, self._tick, clock=steady)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self.get_logger().info(
            f"simulating {self.settings['robot.name']} at {self.rate:g}x real time from {self.start:g} s; "
            f"commands on {self.resolve_topic_name(values['command_topic'])}; "
            f"sensors on {', '.join(self.resolve_topic_name(s.topic) for s in self.sensors)}"
        )

    def _make_robot(self, truth, min_tension: float) -> None:
        """The true robot, resting where the motors hold the nominal geometry's readings of home."""
        m = len(self.settings["robot.cable_joints"])
        if truth.n_cables != m:
            raise ConfigError(f"the true geometry has {truth.n_cables} cables, robot.cable_joints names {m}")
        physics = self.settings.physics()
        self.min_tension = physics.tension_min if min_tension < 0 else min_tension
        self.stiffness = self.settings.stiffness()
        robot = DrivenRobot(World(truth, self.stiffness, physics), self.min_tension)
        nominal = self.settings.nominal()
        home_p, home_r = self.settings.workspace().home(nominal)
        held = held_command(nominal, home_p, home_r, physics, self.stiffness)
        if held is None:
            raise ConfigError("no tensions within the limits hold the platform at home on the nominal geometry")
        self.run = RobotRun(robot, robot.rest(held, home_p, home_r))

    # --- time ------------------------------------------------------------------------------
    def _tick(self) -> None:
        wall = time.monotonic()
        stop = self.now + min((wall - self._wall) * self.rate, MAX_TICK_SIM)
        self._wall = wall
        self._clock_pub.publish(ClockMsg(clock=_stamp(stop)))
        messages = []
        pairs = () if self.sensors_stopped else zip(self.sensors, self._sensor_pubs)
        for sensor, publisher in pairs:
            taken = sensor.take(self.run, stop, self.rng)
            messages += [(t, i, publisher, msg) for i, (t, msg) in enumerate(taken)]
            self.published[publisher.topic_name] += len(taken)
        for _, _, publisher, msg in sorted(messages, key=lambda m: m[:2]):
            publisher.publish(msg)
        self._publish_true_poses(stop)
        self.now = stop
        self._make_due_changes()
        note = self.run.advance(stop)
        if note:
            self.get_logger().info(f"change made at {stop - self.start:.1f} s: {note}")

    def _publish_true_poses(self, stop: float) -> None:
        """``~/true_pose`` at its rate up to ``stop`` (s)."""
        times = np.arange(self._next_pose, stop + 1e-12, self._pose_period)
        if not len(times):
            return
        self._next_pose = times[-1] + self._pose_period
        state = self.run.at(times)
        quaternions = Rotation.from_matrix(state.rotation).as_quat(canonical=True)
        for t, p, q in zip(times, state.position, quaternions):
            msg = PoseStamped()
            msg.header.stamp, msg.header.frame_id = _stamp(t), self.settings["markers.frame_id"]
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in p)
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = (float(v) for v in q)
            self._true_pose.publish(msg)

    def _publish_diagnostics(self) -> None:
        values = {f"published {topic}": str(n) for topic, n in self.published.items()}
        values["simulated_time_s"] = f"{self.now - self.start:.3f}"
        values["changes_made"] = "; ".join(c.text for c in self.changes)
        values["sensors_stopped"] = str(self.sensors_stopped).lower()
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK,
            name=f"{self.get_fully_qualified_name().lstrip('/')}: sensors",
            message=f"simulating at {self.rate:g}x real time",
            values=[KeyValue(key=k, value=v) for k, v in values.items()],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = _stamp(self.now)
        self._diagnostics.publish(array)

    def _stop_sensors(self, _request, response):
        self.sensors_stopped = True
        self._publish_diagnostics()
        counts = ", ".join(f"{topic} {n}" for topic, n in self.published.items())
        response.success, response.message = True, f"sensors stopped; messages published: {counts}"
        return response

    # --- commands --------------------------------------------------------------------------
    def _points(self, msg: JointTrajectory) -> list[tuple[float, np.ndarray]]:
        """The trajectory's points as (simulated time, readings in cable order); ValueError
        saying what is wrong."""
        joints = list(self.settings["robot.cable_joints"])
        names = list(msg.joint_names)
        if sorted(names) != sorted(joints):
            raise ValueError(f"joint_names must be {joints} (any order), got {names}")
        order = [names.index(j) for j in joints]
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        begin = stamp if stamp > 0 else self.now
        points, last = [], begin
        for point in msg.points:
            at = begin + point.time_from_start.sec + point.time_from_start.nanosec * 1e-9
            if len(point.positions) != len(names) or not at > last or not np.all(np.isfinite(point.positions)):
                raise ValueError("each point needs one finite position per joint and a later time_from_start")
            points.append((at, np.asarray(point.positions, dtype=float)[order]))
            last = at
        if not points:
            raise ValueError("a trajectory without points")
        # Points are due at stamp + time_from_start, as the trajectory controller has them: one
        # that came late (its time passed) is skipped, but the last, which is reached soon.
        due = [(at, q) for at, q in points if at > self.now + LATE_S]
        return due or [(self.now + LATE_S, points[-1][1])]

    def _on_command(self, msg: JointTrajectory) -> None:
        try:
            points = self._points(msg)
        except ValueError as err:
            self.get_logger().warning(f"trajectory refused: {err}")
            return
        ends = self.run.command(self.now, points)
        last = ends[-1]
        if not last.converged:
            self.get_logger().warning("the platform's rest at the end of the trajectory was not solved to tolerance")
        if np.any(last.reeled):
            cables = ", ".join(str(i + 1) for i in np.flatnonzero(last.reeled))
            self.get_logger().warning(
                f"cable(s) {cables} would pull under {self.min_tension:g} N there: reeled in (slack prevention)",
                throttle_duration_sec=10.0,
            )

    # --- changes ---------------------------------------------------------------------------
    def _schedule(self, texts: list[str]) -> None:
        """Parse and queue changes (ConfigError for one that is malformed)."""
        m = len(self.settings["robot.cable_joints"])
        try:
            specs = [parse_change(t) for t in texts]
        except CalibrationError as err:
            raise ConfigError(str(err)) from err
        for spec in specs:
            if spec.cable is not None and spec.cable >= m:
                raise ConfigError(f"change {spec.text!r}: the robot has {m} cables")
        for spec in specs:
            self._due.append(spec)
            when = "now" if spec.at is None else f"at {spec.at:g} s"
            self.get_logger().info(f"change {spec.text!r} scheduled {when}")

    def _on_set(self, params) -> SetParametersResult:
        for p in params:
            if p.name in PARAMETERS and p.name != "changes":
                return SetParametersResult(successful=False, reason=f"{p.name} is read at start only")
            if p.name == "changes":
                asked = [c for c in p.value if c]
                if asked[: len(self._asked)] != self._asked:
                    return SetParametersResult(
                        successful=False, reason="changes are only added to: begin with the changes already asked for"
                    )
                try:
                    self._schedule(asked[len(self._asked) :])
                except ConfigError as err:
                    return SetParametersResult(successful=False, reason=str(err))
                self._asked = asked
        return SetParametersResult(successful=True)

    def _make_due_changes(self) -> None:
        """The changes whose time has come, handed to the robot (made at its next rest)."""
        elapsed = self.now - self.start
        due = [c for c in self._due if c.at is None or c.at <= elapsed]
        if not due:
            return
        self._due = [c for c in self._due if c not in due]
        robot = self.run.pending[0] if self.run.pending else self.run.robot
        geometry, mount = robot.truth, (self.run.pending[1] if self.run.pending else self.run.mount)
        for spec in due:
            geometry, mount = spec.apply(geometry, mount)
            self.changes.append(spec)
            self.get_logger().info(f"change {spec.text!r} at {elapsed:.1f} s: made at the platform's next rest")
        world = World(geometry, self.stiffness, self.settings.physics())
        self.run.change(DrivenRobot(world, self.min_tension), mount)


def main(args: list[str] | None = None) -> int:
    return spin_node(NODE_NAME, SimRobotNode, args)


if __name__ == "__main__":
    sys.exit(main())
