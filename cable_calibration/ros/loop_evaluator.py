"""Evaluation of a closed loop, for the simulated robot only: where the platform truly was
at each target the controller reached, and whether a geometry was ever switched in the
middle of a move.

:class:`LoopEvaluator` listens to the simulated robot's ``~/true_pose`` (evaluation only:
the pose of the platform's body), to the controller's commands (``JointTrajectory``: each
move runs from its header stamp to its last point's time) and to the controller's
``geometry_version`` on ``/parameter_events`` (stamped in the controller's clock). It is
keeps the latest ``/diagnostics`` values of every status by name (what the calibration
node took in, what the simulated robot published) and, once the simulated robot's sensors are
stopped (:meth:`stop_sensors`), the values each status showed after that, so that the counts can
be compared when they are final (:meth:`intake_settled`). It is
told of each target reached (:meth:`reached`, the controller's ``on_reached``) and, once the
true poses of the target's whole dwell have come, records the distance from the target's
position to the median true position during the dwell
(:class:`~cable_calibration.report.loop_errors.TargetError`).
"""

from __future__ import annotations

from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import ParameterEvent
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_parameter_events
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ..report.loop_errors import TargetError
from .ik_controller import NODE_NAME as CONTROLLER, Reached
from .sim_robot import NODE_NAME as SIM_ROBOT

HISTORY_S = 120.0  # s of simulated time of true poses kept


def _total(values: dict[str, str], prefix: str) -> int:
    """The sum of a status's values whose keys begin with ``prefix`` (-1: the status was not heard)."""
    return sum(int(v) for k, v in values.items() if k.startswith(prefix)) if values else -1


def _seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


class LoopEvaluator(Node):
    """See the module docstring. ``command_topic``: where the controller's commands go."""

    def __init__(self, command_topic: str, sim_robot: str = SIM_ROBOT, controller: str = CONTROLLER, **kwargs):
        super().__init__("cable_loop_evaluator", **kwargs)
        self.targets: list[TargetError] = []
        self.moves: list[tuple[float, float]] = []  # (start, end), s
        self.switches: list[tuple[float, int]] = []  # (stamp, version)
        self.latest = -np.inf  # the latest true pose's stamp
        self.diagnostics: dict[str, dict[str, str]] = {}  # status name -> its latest values
        self._sim_status = f"{sim_robot.strip('/')}: sensors"
        self._stopped = False  # the simulated robot's diagnostics said its sensors are stopped
        self._received: dict[str, deque] = {}  # status name -> its last two "received" totals since then
        self._stop = self.create_client(Trigger, f"/{sim_robot.strip('/')}/stop_sensors")
        self._poses: deque = deque()
        self._pending: list[Reached] = []
        self._controller = "/" + controller.strip("/")
        reliable = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
        self.create_subscription(PoseStamped, f"/{sim_robot.strip('/')}/true_pose", self._on_pose, reliable)
        self.create_subscription(JointTrajectory, command_topic, self._on_command, 50)
        self.create_subscription(ParameterEvent, "/parameter_events", self._on_event, qos_profile_parameter_events)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 50)

    def reached(self, target: Reached) -> None:
        """A target reached: measured once the true poses of its dwell are in."""
        self._pending.append(target)
        self._measure()

    def _on_pose(self, msg: PoseStamped) -> None:
        stamp = _seconds(msg.header.stamp)
        p = msg.pose.position
        self._poses.append((stamp, np.array([p.x, p.y, p.z])))
        while self._poses and self._poses[0][0] < stamp - HISTORY_S:
            self._poses.popleft()
        self.latest = max(self.latest, stamp)
        self._measure()

    def _measure(self) -> None:
        while self._pending and self._pending[0].end <= self.latest:
            target = self._pending.pop(0)
            during = [p for t, p in self._poses if target.start <= t <= target.end]
            if not during:  # its dwell is older than the history (or had no pose): not measured
                continue
            error = float(np.linalg.norm(np.median(np.array(during), axis=0) - target.position))
            self.targets.append(TargetError(target.start, error, target.version))

    def _on_command(self, msg: JointTrajectory) -> None:
        if msg.points:
            start = _seconds(msg.header.stamp)
            self.moves.append((start, start + _seconds(msg.points[-1].time_from_start)))

    def _on_event(self, event: ParameterEvent) -> None:
        if event.node != self._controller:
            return
        for p in event.changed_parameters:
            if p.name == "geometry_version":
                self.switches.append((_seconds(event.stamp), int(p.value.integer_value)))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            self.diagnostics[status.name] = values
            if status.name == self._sim_status and values.get("sensors_stopped") == "true":
                self._stopped = True
            if self._stopped:
                self._received.setdefault(status.name, deque(maxlen=2)).append(_total(values, "received "))

    def stop_sensors(self):
        """Ask the simulated robot to publish no more sensor messages (``~/stop_sensors``); the
        call's future, or None where the service is not there."""
        if not self._stop.wait_for_service(timeout_sec=5.0):
            return None
        return self._stop.call_async(Trigger.Request())

    def intake_settled(self, calibration_node: str) -> bool:
        """True once the simulated robot's sensors are stopped and the calibration node's count
        of messages received showed the same total in two of its diagnostics since: the counts
        of :meth:`intake` are then final (nothing left in flight)."""
        heard = self._received.get(f"{calibration_node.strip('/')}: calibration", ())
        return len(heard) == 2 and heard[0] == heard[1]

    def intake(self, calibration_node: str, sim_robot: str = SIM_ROBOT) -> dict[str, int]:
        """What the simulated robot published and the calibration node took in, by the
        latest diagnostics of each: ``published``, ``received`` (messages, every topic),
        ``rejected`` (messages the node refused, any reason), ``dwells_found``,
        ``dwells_kept`` (-1 where not heard)."""
        node = self.diagnostics.get(f"{calibration_node.strip('/')}: calibration", {})
        sim = self.diagnostics.get(f"{sim_robot.strip('/')}: sensors", {})
        return {
            "published": _total(sim, "published "),
            "received": _total(node, "received "),
            "rejected": _total(node, "rejected /"),
            "dwells_found": int(node.get("rest dwells_found", -1)),
            "dwells_kept": int(node.get("rest dwells_kept", -1)),
        }

    def switches_in_moves(self) -> int:
        """Geometry switches stamped strictly inside a move (each move computed on one
        geometry: the count should be 0)."""
        return sum(any(a < t < b for a, b in self.moves) for t, _ in self.switches)
