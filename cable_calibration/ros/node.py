"""The on-line calibration node (ROS 2 Jazzy, rclpy): a managed (lifecycle) node, the wiring,
and ``main``.

Subscribes to the cable lengths and the streams of the other sensors configured (the
inclinometers) with sensor-data QoS (relative names, resolved in the node's namespace), feeds the
:class:`~cable_calibration.online.calibrator.Calibrator` through the same
:class:`~cable_calibration.intake.router.MessageRouter` replay uses, runs identifications in a
worker process (:mod:`.worker`, so that subscriptions and the parameter services keep
answering; queued by :mod:`.identification_queue`), and publishes the accepted geometry as parameters (``geometry.*``,
``calibration.*``; :mod:`.parameters`), or with ``acceptance.auto_apply`` false as
``candidate.*`` until ``~/apply`` (:mod:`~cable_calibration.online.candidate`); diagnostics on
``/diagnostics`` (:mod:`.diagnostics`), the geometry on ``~/markers`` (:mod:`.markers`),
and services ``~/calibrate_now``, ``~/reset``, ``~/save``, ``~/apply`` and ``~/reject``
(:mod:`.services`). The next poses that would most improve the calibration are suggested on
``~/next_poses`` (refreshed in a process of their own after each new rest pose and each
published state: :mod:`.guidance_queue`) and drawn on the markers. When every sensor falls
quiet, the open dwell is finished (:mod:`~cable_calibration.online.quiet_flush`, asked on
the diagnostics timer).
The accepted geometry and the window are saved to a state file after each update and
restored at configure (:mod:`.persistence`).

Lifecycle: *configure* reads the settings, restores the state, starts the worker and
publishes the geometry; *activate* subscribes to the sensors and lets identifications run;
*deactivate* unsubscribes, stops identifying (a running identification's result is
discarded, queued ``~/calibrate_now`` calls are answered) and holds the geometry;
*cleanup* and *shutdown* save the state and end the worker. ``lifecycle.autostart`` (default
true) configures and activates at start. Services answer in every state, with a refusal
that says why where the state does not allow them; a transition the state does not allow is
refused (ChangeState answers false) and logged.

Threads: every callback runs on the executor's one thread (``main`` spins a
SingleThreadedExecutor), so the node's state needs no lock. The only other threads are the
workers' readers (identification, guidance), each handing a finished job's result over
through a queue and a guard condition (:class:`Handover`) and touching nothing else, and
the state file's writer.

Run: ``ros2 run cable_calibration calibration_node --ros-args --params-file config/paper_robot.yaml``
(or the console script ``calibration_node`` of a pip install).
"""

from __future__ import annotations

import importlib
import sys
import time
from collections import Counter
from functools import partial
from typing import Callable

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from visualization_msgs.msg import MarkerArray

from msg_adapters.cdr import DECODERS, CdrError

from ..errors import ConfigError
from ..intake.known_layouts import KnownLayouts
from ..intake.router import MessageRouter
from ..io.published import guidance_values, held_candidate_values, published_values
from ..io.settings import NODE_NAME, Settings
from ..io.settings_table import SCHEMA
from ..online.calibrator import Calibrator
from ..online.loop_types import Outcome
from ..online.candidate import CandidateHolder
from ..online.quiet_flush import QuietFlush
from .diagnostics import collect, diagnostic_status
from .guidance_queue import GuidanceQueue, pose_array
from .identification_queue import IdentificationQueue
from .markers import geometry_markers, suggestion_markers
from .parameters import PublishedParameters, declare_settings, refuse_unknown_overrides
from .persistence import StateStore
from .services import NodeServices

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE


def message_class(type_name: str):
    """The rclpy message class of a type name (``sensor_msgs/msg/Imu``): what a sensor's
    stream says it reads (:attr:`~cable_calibration.model.sensors.Stream.message`)."""
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


SENSOR_QUEUE_DEPTH = 100
# The calibrator's events after which a running identification may be stale, and why in words.
ABANDONS = {"change_found": "change found", "change_resolved": "change resolved", "false_alarm": "change not confirmed"}


class CalibrationNode(LifecycleNode):
    """See the module docstring. Raises :class:`ConfigError` for a setting of the wrong type
    or out of its ROS range, or a name no one knows (at construction); other bad settings fail
    *configure* (:attr:`config_error` says why)."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self._values = declare_settings(self, SCHEMA)
        refuse_unknown_overrides(self)
        self.autostart = bool(self._values["lifecycle.autostart"])
        self.config_error: ConfigError | None = None
        self.settings: Settings | None = None
        self.calibrator: Calibrator | None = None
        self.router: MessageRouter | None = None
        self.candidates: CandidateHolder | None = None
        self.store: StateStore | None = None
        self.quiet: QuietFlush | None = None
        self.published: PublishedParameters | None = None  # declared at the first configure
        self.active = False
        self.received: Counter = Counter()
        self._last_arrival: dict[str, float] = {}
        self._stretch_warned = False  # the stretch warning (elastic cables without tensions) is logged once
        self._marked = None  # what the markers last drew (geometry, last pose key)
        self._sensor_subscriptions: list = []
        self.identifications = IdentificationQueue(self, lambda: self.active, self._install)
        self.guidance = GuidanceQueue(self, self._publish_suggestions)
        self._trigger_services = NodeServices(self)  # (rclpy's Node keeps its own list in _services)
        self._diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        latched = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        self._markers = self.create_publisher(MarkerArray, "~/markers", latched)
        self._next_poses = self.create_publisher(PoseArray, "~/next_poses", latched)
        self.create_timer(1.0, self._publish_diagnostics)
        self._guard_transitions()

    # --- lifecycle -------------------------------------------------------------------------
    def _guard_transitions(self) -> None:
        """Refuse (and log) a ChangeState request the current state does not allow: rclpy's
        own callback raises out of the executor for one, which would end the node."""
        service = self._service_change_state  # rclpy.lifecycle's ChangeState service
        inner = service.callback

        def guarded(request, response):
            # (id, label, start id, start label, goal id, goal label) of each transition
            available = self._state_machine.available_transitions
            wanted = request.transition
            if not any(wanted.label == t[1] if wanted.label else wanted.id == t[0] for t in available):
                state = self._state_machine.current_state[1]
                allowed = ", ".join(t[1] for t in available) or "none"
                self.get_logger().warning(
                    f"transition {wanted.label or wanted.id} refused in state {state} (allowed: {allowed})"
                )
                response.success = False
                return response
            return inner(request, response)

        service.callback = guarded

    def _transition(self, name: str, step: Callable[[], None]) -> TransitionCallbackReturn:
        """Run one transition's ``step``; an exception fails it, logged (rclpy would turn
        it into an ERROR without a word)."""
        try:
            step()
        except ConfigError as err:
            self.config_error = err
            self.get_logger().error(f"{name} failed: bad settings: {err}")
            self._teardown(save=False)
            return FAILURE
        except Exception as err:
            self.get_logger().error(f"{name} failed: {type(err).__name__}: {err}")
            self._teardown(save=False)
            return FAILURE
        self.get_logger().info(f"{name}: done")
        return SUCCESS

    # rclpy calls each transition callback with the state it leaves, which these do not need
    # (named _state for the linter).
    def on_configure(self, _state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("configure", self._configure)

    def on_activate(self, _state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("activate", self._activate)

    def on_deactivate(self, _state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("deactivate", self._deactivate)

    def on_cleanup(self, _state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("cleanup", self._teardown)

    def on_shutdown(self, _state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("shutdown", self._teardown)

    def on_error(self, _state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("error processing", self._teardown)  # success: back to unconfigured

    def _configure(self) -> None:
        self.config_error = None
        self.settings = Settings(self._values)
        self.calibrator = Calibrator(self.settings.calibrator_config())
        # Relative topic names resolve in the node's namespace, with its remappings
        # (``__ns:=/robot7``: /robot7/joint_states); /diagnostics is absolute.
        self.router = MessageRouter(self.calibrator, self.settings, resolve=self.resolve_topic_name)
        self.candidates = None if self.settings["acceptance.auto_apply"] else CandidateHolder(self.calibrator)
        self.received.clear()
        self._last_arrival.clear()
        self.quiet = QuietFlush(self.calibrator, self.settings["diagnostics.silent_after_s"])
        self.store = StateStore(self.settings.state_file(), self.settings, self.get_logger())
        self.store.restore(self.calibrator)
        self.guidance.open(self.calibrator, self.settings)
        if self.published is None:
            self.published = PublishedParameters(self, self.current_parameters(), self.calibrator.sensors)
        self.publish_state()
        self.identifications.open(self.calibrator)
        mode = "auto_apply" if self.candidates is None else "candidates wait for ~/apply"
        self.get_logger().info(
            f"configured: topics {', '.join(self.router.topics())}; window {len(self.calibrator.window)} poses; "
            f"state file {self.store.path}; identification process {self.identifications.pid}; {mode}"
        )

    def _activate(self) -> None:
        # Sensor-data QoS (best effort, volatile: it matches drivers and ros2 bag play alike),
        # with a deeper queue so that bursts are not dropped. Messages arrive serialized: read
        # straight from their bytes where a stream keeps its layout (intake/known_layouts), else
        # decoded by the same fast decoders as bags (rclpy's own decoding costs 20-30 us each).
        qos = QoSProfile(
            depth=SENSOR_QUEUE_DEPTH,
            reliability=qos_profile_sensor_data.reliability,
            durability=qos_profile_sensor_data.durability,
            history=qos_profile_sensor_data.history,
        )
        known = KnownLayouts(self.router)  # the sensor messages read from their bytes
        for topic, type_name in self.router.topics().items():
            msg_type = message_class(type_name)
            decode = DECODERS[type_name]
            # called with the message's bytes; the topic's reader and router step bound once
            on_raw = partial(self._on_raw, topic, decode, *known.intake(topic))
            self._sensor_subscriptions.append(self.create_subscription(msg_type, topic, on_raw, qos, raw=True))
        self.active = True
        self.get_logger().info(f"active: listening on {', '.join(self.router.topics())}")

    def _deactivate(self) -> None:
        self.active = False
        for sub in self._sensor_subscriptions:
            self.destroy_subscription(sub)
        self._sensor_subscriptions.clear()
        self.identifications.stop()
        if self.context.ok():  # (not at the end of main: rosout is gone)
            self.get_logger().info("inactive: not listening, not identifying; the geometry is held")

    def _teardown(self, save: bool = True) -> None:
        """Back to unconfigured from any state: stop listening, save the state (``save``),
        end the worker (a running identification is abandoned)."""
        if self.active:
            self._deactivate()
        self.identifications.close()
        self.guidance.close()
        if self.store is not None:
            if save and self.calibrator is not None:
                self.store.save(self.calibrator)
            self.store.close()
            self.store = None
        self.calibrator = self.router = self.candidates = self.quiet = None

    def shutdown(self) -> None:
        """The end of ``main``: whatever the lifecycle state, save the state file's last
        snapshot and end the identification process (as the shutdown transition does)."""
        self._teardown()

    def lifecycle_label(self) -> str:
        """The lifecycle state now: 'unconfigured', 'inactive', 'active', ..."""
        return self._state_machine.current_state[1]

    # --- parameters ----------------------------------------------------------------------
    def current_parameters(self) -> dict:
        """Every published parameter of the state now (``candidate.*`` too without auto_apply)."""
        values = published_values(self.calibrator.state, self.calibrator.counters.last_summary)
        if self.candidates is not None:
            values.update(held_candidate_values(self.candidates))
        values.update(guidance_values(self.guidance.latest))
        return values

    def publish_state(self) -> None:
        """The parameters (one atomic set) and the markers of the state now; the suggestions
        are refreshed for it."""
        self._publish_parameters()
        self._publish_markers()
        self.guidance.refresh()

    def _publish_parameters(self) -> None:
        why = self.published.publish(self.current_parameters())
        if why is not None:
            self.get_logger().error(f"could not publish the geometry parameters: {why}")

    def _publish_suggestions(self, suggestions) -> None:
        """A refresh of the suggestions (None: cleared): ``~/next_poses``, the guidance's
        parameters and the markers."""
        self._next_poses.publish(pose_array(suggestions, self.settings["markers.frame_id"], self._now()))
        self._publish_parameters()
        self._publish_markers()

    def _now(self):
        return self.get_clock().now().to_msg()

    def _publish_markers(self, force: bool = True) -> None:
        """Markers of the geometry in use at the last rest pose (the newest window member;
        home without one). Unless ``force``, only when the geometry or that pose changed."""
        cal = self.calibrator
        entries = cal.window.entries
        last = max(entries, key=lambda e: e.pose.end) if entries else None
        key = (cal.state.geometry, last.pose.key if last is not None else None)
        if not force and self._marked is not None and self._marked[0] is key[0] and self._marked[1] == key[1]:
            return
        self._marked = key
        position, rotation = (last.position, last.rotation) if last is not None else cal.home
        try:
            markers = geometry_markers(
                cal.state.geometry,
                cal.state.std,
                np.asarray(position),
                np.asarray(rotation),
                frame_id=self.settings["markers.frame_id"],
                scale=self.settings["markers.ellipsoid_scale"],
                stamp=self._now(),
                label=f"{self.settings['robot.name']}: {cal.state.status}",
            )
            shown = self.guidance.latest
            if shown is not None:
                markers.markers += suggestion_markers(
                    cal.state.geometry.platform,
                    shown.position,
                    shown.rotation,
                    frame_id=self.settings["markers.frame_id"],
                    stamp=self._now(),
                )
        except Exception as err:  # a drawing must never stop the node
            self.get_logger().error(f"markers not published: {type(err).__name__}: {err}", throttle_duration_sec=10.0)
            return
        self._markers.publish(markers)

    # --- data ----------------------------------------------------------------------------
    def _on_raw(self, topic: str, decode, read: Callable, take: Callable | None, data: bytes) -> None:
        """A message's bytes: ``read`` (:meth:`KnownLayouts.intake`) reads the stream's usual
        layout and ``take`` routes what it read; any other message is decoded and handled."""
        if not self.active:  # taken before deactivate destroyed the subscription
            return
        sample = read(data)
        if sample is not None:
            self._on_message(topic, take, *sample)
            return
        try:
            msg = decode(data)
        except CdrError:
            self.received[topic] += 1
            self.router.reject(topic, "decode_error")
            return
        self._on_message(topic, self.router.handle, topic, msg)

    def _on_message(self, topic: str, route: Callable, *args) -> None:
        """A message into the router: ``route(*args)`` (``handle`` of the decoded message, or
        the topic's ``take`` of what was read from its bytes) returns the rest poses it completed."""
        self.received[topic] += 1
        self._last_arrival[topic] = time.monotonic()
        try:
            done = route(*args)
        except Exception as err:  # bad input must never stop the node
            self.router.reject(topic, "internal_error")
            self.get_logger().error(
                f"message on {topic} could not be processed: {type(err).__name__}: {err}", throttle_duration_sec=5.0
            )
            return
        if self.calibrator.events:
            self.announce_events()
        if done:
            stretch = self.calibrator.stretch
            if stretch.warning and not self._stretch_warned:  # once: elastic cables without tensions
                self._stretch_warned = True
                self.get_logger().warning(stretch.warning)
            self.guidance.refresh()
        if topic == self.router.length_topic:
            self.identifications.start_if_due()

    def announce_events(self) -> None:
        """Log the calibrator's change events (a change found or not confirmed: WARN), give up
        an identification such an event made stale (:meth:`IdentificationQueue.abandon_stale`),
        save the state (a change's archive survives a restart) and republish the parameters."""
        events = self.calibrator.take_events()
        for event in events:
            if event.kind in ("change_found", "false_alarm"):
                self.get_logger().warning(event.text)
            else:
                self.get_logger().info(event.text)
            if event.kind in ABANDONS:
                self.identifications.abandon_stale(ABANDONS[event.kind])
        if events:
            self.store.save(self.calibrator)
            self.publish_state()

    # --- identification ------------------------------------------------------------------
    def _install(self, outcome: Outcome, started: float) -> tuple[bool, str]:
        """A finished identification's outcome (:class:`IdentificationQueue` hands it over;
        ``started``: monotonic seconds): installed, or held as the candidate without
        auto_apply; logged and published. Returns (accepted, the decision's summary)."""
        if self.candidates is None:
            decision = self.calibrator.apply(outcome)
            if decision.accepted:
                self.store.save(self.calibrator)
        else:  # held as the candidate: the published geometry stays until ~/apply
            decision = self.candidates.offer(outcome)
        if self.calibrator.events:
            self.announce_events()
        seconds = time.monotonic() - started
        text = f"identification on {len(outcome.job.observations)} poses ({seconds:.2f} s): {decision.summary}"
        if decision.accepted and self.candidates is not None:
            text += " (held as the candidate: ~/apply installs it)"
        # (rclpy refuses one logging call site used at two severities)
        if decision.accepted:
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)
        self.publish_state()
        return bool(decision.accepted), decision.summary

    # --- diagnostics ---------------------------------------------------------------------
    def _finish_if_quiet(self, now: float) -> None:
        """The open dwell finished when every sensor has gone quiet (:class:`QuietFlush`)."""
        try:
            done = self.quiet.check([self._last_arrival.get(t) for t in self.router.topics()], now)
        except Exception as err:  # bad data must never stop the node (as in _on_message)
            self.get_logger().error(f"finishing the open dwells failed: {type(err).__name__}: {err}")
            return
        if done:
            self.get_logger().info(f"sensors quiet: finished {len(done)} open dwell(s)")
            self.guidance.refresh()

    def _publish_diagnostics(self) -> None:
        if self.calibrator is None:  # unconfigured: nothing to say yet
            return
        now = time.monotonic()
        if self.active:
            self._finish_if_quiet(now)
        self._publish_markers(force=False)  # a new rest pose moves the platform
        inputs = collect(
            self.calibrator,
            self.router,
            self._last_arrival,
            self.received,
            now,
            self.settings["diagnostics.silent_after_s"],
            self.identifications.pending(),
            self.active,
        )
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        # "node: task", the node named with its namespace: two robots on one graph stay apart.
        task = f"{self.get_fully_qualified_name().lstrip('/')}: calibration"
        array.status = [diagnostic_status(inputs, task, self.settings["robot.name"])]
        self._diagnostics.publish(array)


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = CalibrationNode()
        if node.autostart:  # as an unmanaged node: configured and active at once
            if node.trigger_configure() != SUCCESS:
                raise node.config_error or ConfigError("configure failed (see the log)")
            if node.trigger_activate() != SUCCESS:
                raise RuntimeError("activate failed (see the log)")
        else:
            node.get_logger().info("lifecycle.autostart is false: unconfigured, waiting for a lifecycle manager")
        # One executor thread serves the sensors, the services and the parameter services;
        # identification runs in the node's worker process, so none of them waits for it.
        # (rclpy's MultiThreadedExecutor costs several times more per message.)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigError as err:
        print(f"calibration_node: bad settings: {err}", file=sys.stderr)
        code = 2
    except RuntimeError:
        # SIGTERM shuts the context down from rclpy's signal thread, and the executor can be
        # caught between its check of the context and its next wait set ("failed to
        # initialize wait set: the given context is not valid", an RCLError, or an
        # InvalidHandle): that is the same clean shutdown. Any other error is one.
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            node.shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
        print("calibration_node: shut down", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
