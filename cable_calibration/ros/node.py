"""The on-line calibration node (ROS 2 Jazzy, rclpy): the wiring, and ``main``.

Subscribes to the cable lengths and the inclinometers with sensor-data QoS, feeds the
:class:`~cable_calibration.online.calibrator.Calibrator` through the same
:class:`~cable_calibration.io.router.MessageRouter` replay uses, runs identifications in a
worker process (:mod:`.worker`, so that subscriptions and the parameter services keep
answering), and publishes the accepted geometry as parameters (``geometry.*``,
``calibration.*``; :mod:`.parameters`), diagnostics on ``/diagnostics``
(:mod:`.diagnostics`), and services ``~/calibrate_now``, ``~/reset`` and ``~/save``. The
accepted geometry and the window are saved to a state file after each update and restored at
start (:mod:`.persistence`).

Threads: every callback runs on the executor's one thread (``main`` spins a
SingleThreadedExecutor), so the node's state needs no lock. The only other threads are the
worker's reader, which hands a finished job's outcome over through a queue and a guard
condition (:class:`Handover`) and touches nothing else, and the state file's writer.

Run: ``ros2 run cable_calibration calibration_node --ros-args --params-file config/paper_robot.yaml``
(or the console script ``calibration_node`` of a pip install).
"""
from __future__ import annotations

import queue
import sys
import time
from collections import Counter, deque
from dataclasses import dataclass, replace
from typing import Callable

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.exceptions import InvalidHandle
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from rclpy.task import Future
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from msg_adapters.cdr import DECODERS, CdrError

from ..errors import ConfigError
from ..io.params_files import write_params_file
from ..io.published import published_values
from ..io.router import MessageRouter
from ..io.settings import NODE_NAME, SCHEMA, Settings
from ..online.calibrator import Calibrator, Job
from .diagnostics import collect, diagnostic_status
from .parameters import PublishedParameters, declare_settings
from .persistence import StateStore
from .worker import IdentificationProcess, WorkerBusy

SENSOR_QUEUE_DEPTH = 100


class Handover:
    """Items from other threads, handed to ``deliver`` on the node's executor: :meth:`put`
    queues an item and triggers a guard condition; the guard condition's callback, which the
    executor runs like any other, takes every queued item."""

    def __init__(self, node: Node, deliver: Callable):
        self._items: queue.SimpleQueue = queue.SimpleQueue()
        self._deliver = deliver
        self._guard = node.create_guard_condition(self._drain)  # the node's default callback group

    def put(self, item) -> None:
        """Any thread."""
        self._items.put(item)
        try:
            self._guard.trigger()
        except InvalidHandle:  # the node is gone: nobody to hand it to
            pass

    def _drain(self) -> None:
        # Triggers may coalesce (two puts, one callback), or come after their item was taken:
        # take whatever is there.
        while True:
            try:
                item = self._items.get_nowait()
            except queue.Empty:
                return
            self._deliver(item)


@dataclass
class _Running:
    """The identification in the worker: its job and who waits for its decision (a
    ``~/calibrate_now`` call; None for a scheduled one)."""

    seq: int
    job: Job
    started: float
    waiter: Future | None


class CalibrationNode(Node):
    """See the module docstring. Raises :class:`ConfigError` for bad settings."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.settings = Settings(declare_settings(self, SCHEMA))
        self.calibrator = Calibrator(self.settings.calibrator_config())
        self.router = MessageRouter(self.calibrator, self.settings)
        self.received: Counter = Counter()
        self._last_arrival: dict[str, float] = {}
        self._stretch_warned = False  # the stretch warning (elastic cables without tensions) is logged once
        self._last_flush: float | None = None
        # One identification at a time in the worker; ~/calibrate_now calls queue behind it
        # (each gets its own job, prepared when the worker is free, from the window and
        # geometry of then) and scheduled ones wait until nothing is pending.
        self._running: _Running | None = None
        self._queued: deque[Future] = deque()
        self.store = StateStore(self.settings.state_file(), self.settings, self.get_logger())
        self.store.restore(self.calibrator)
        self.published = PublishedParameters(self, self._published())
        self._publish_parameters()
        self._finished = Handover(self, self._on_finished)
        self.worker = IdentificationProcess(lambda seq, outcome, error: self._finished.put((seq, outcome, error)), self.get_logger())
        self.worker.start()  # its imports take a second: now, not at the first job

        # Sensor-data QoS (best effort, volatile: it matches drivers and ros2 bag play alike),
        # with a deeper queue so that bursts are not dropped. Messages arrive serialized and are
        # decoded by the same fast decoders as bags (rclpy's own decoding costs 20-30 us each).
        qos = QoSProfile(
            depth=SENSOR_QUEUE_DEPTH,
            reliability=qos_profile_sensor_data.reliability,
            durability=qos_profile_sensor_data.durability,
            history=qos_profile_sensor_data.history,
        )
        self._sensor_subscriptions = []
        for topic, type_name in self.router.topics().items():
            msg_type = JointState if type_name.endswith("JointState") else Imu
            decode = DECODERS[type_name]
            self._sensor_subscriptions.append(
                self.create_subscription(msg_type, topic, lambda data, t=topic, d=decode: self._on_raw(t, d, data), qos, raw=True)
            )
        # ~/calibrate_now is a coroutine that waits for its identification: a group of its own
        # (reentrant, so that calls queue in the node, not in DDS), lest it hold the default
        # group, which serves the parameter services, ~/reset and ~/save meanwhile.
        self.create_service(Trigger, "~/calibrate_now", self._srv_calibrate_now, callback_group=ReentrantCallbackGroup())
        self.create_service(Trigger, "~/reset", self._srv_reset)
        self.create_service(Trigger, "~/save", self._srv_save)
        self._diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(
            f"listening on {', '.join(self.router.topics())}; window {len(self.calibrator.window)} poses; "
            f"state file {self.store.path}; identification process {self.worker.pid}"
        )

    # --- parameters ----------------------------------------------------------------------
    def _published(self) -> dict:
        return published_values(self.calibrator.state, self.calibrator.report.last_summary)

    def _publish_parameters(self) -> None:
        why = self.published.publish(self._published())
        if why is not None:
            self.get_logger().error(f"could not publish the geometry parameters: {why}")

    # --- data ----------------------------------------------------------------------------
    def _on_raw(self, topic: str, decode, data: bytes) -> None:
        try:
            msg = decode(data)
        except CdrError:
            self.received[topic] += 1
            self.router.reject(topic, "decode_error")
            return
        self._on_message(topic, msg)

    def _on_message(self, topic: str, msg) -> None:
        self.received[topic] += 1
        self._last_arrival[topic] = time.monotonic()
        try:
            done = self.router.handle(topic, msg)
        except Exception as err:  # bad input must never stop the node
            self.router.reject(topic, "internal_error")
            self.get_logger().error(f"message on {topic} could not be processed: {type(err).__name__}: {err}", throttle_duration_sec=5.0)
            return
        if self.calibrator.events:
            self._announce()
        stretch = self.calibrator.stretch
        if done and stretch.warning and not self._stretch_warned:  # once: elastic cables without tensions
            self._stretch_warned = True
            self.get_logger().warning(stretch.warning)
        if topic == self.router.length_topic and self.pending() == 0 and self.calibrator.due():
            self._start(None)

    def _announce(self) -> None:
        """Log the calibrator's change events (a change found or not confirmed: WARN), save
        the state (a change's archive survives a restart) and republish the parameters."""
        events = self.calibrator.take_events()
        for event in events:
            if event.kind in ("change_found", "false_alarm"):
                self.get_logger().warning(event.text)
            else:
                self.get_logger().info(event.text)
        if events:
            self.store.save(self.calibrator)
            self._publish_parameters()

    # --- identification ------------------------------------------------------------------
    def pending(self) -> int:
        """Identifications running or queued."""
        return (self._running is not None) + len(self._queued)

    def _start(self, waiter: Future | None) -> None:
        """Start an identification in the (idle) worker; ``waiter`` gets (success, message)."""
        n, need = len(self.calibrator.window), self.calibrator.poses_needed()
        try:
            job = self.calibrator.prepare() if waiter is None or n >= need else None
            if job is None:
                if waiter is not None:
                    waiter.set_result((False, f"not enough poses: {n} in the window, {need} needed"))
                return
            seq = self.worker.submit(job)
        except (OSError, RuntimeError, ValueError, WorkerBusy) as err:  # no worker, or a surprise: logged, never fatal
            self.get_logger().error(f"identification not started: {type(err).__name__}: {err}")
            if waiter is not None:
                waiter.set_result((False, f"identification not started: {err}"))
            return
        self._running = _Running(seq, job, time.monotonic(), waiter)

    def _start_next(self) -> None:
        while self._running is None and self._queued:
            self._start(self._queued.popleft())

    def _on_finished(self, item) -> None:
        """A job's result, on the executor (the Handover's guard condition)."""
        seq, outcome, error = item
        running = self._running
        if running is None or running.seq != seq:
            self.get_logger().warning(f"result of identification {seq} came after it was given up")
            return
        self._running = None
        answer = (False, "identification failed (see the log)")
        try:
            answer = self._install(running, outcome, error)
        except Exception as err:  # whatever happens, whoever waits gets an answer
            self.get_logger().error(f"installing an identification failed: {type(err).__name__}: {err}")
        finally:
            if running.waiter is not None:
                # The waiting coroutine resumes when this callback returns: the executor then
                # takes up its pending tasks again (no wake-up of its own is needed).
                running.waiter.set_result(answer)
            self._start_next()

    def _install(self, running: _Running, outcome, error: str | None) -> tuple[bool, str]:
        if error is not None:  # a numerical surprise or a dead worker must not stop the node
            self.get_logger().error(f"identification failed: {error}")
            return False, f"identification failed: {error}"
        # The outcome crossed a process boundary without its job: give it back the job it
        # came from, whose poses and geometry are the very objects the calibrator holds.
        decision = self.calibrator.apply(replace(outcome, job=running.job))
        if decision.accepted:
            self.store.save(self.calibrator)
        if self.calibrator.events:
            self._announce()
        text = f"identification on {len(running.job.observations)} poses ({time.monotonic() - running.started:.2f} s): {decision.summary}"
        # (rclpy refuses one logging call site used at two severities)
        if decision.accepted:
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)
        self._publish_parameters()
        return bool(decision.accepted), decision.summary

    # --- services ------------------------------------------------------------------------
    async def _srv_calibrate_now(self, request, response):
        # A coroutine: while its identification runs (or waits for the one before it), the
        # executor goes on serving messages and the parameter services; the response is sent
        # with the decision of this call's own job.
        n, need = len(self.calibrator.window), self.calibrator.poses_needed()
        if n < need:
            response.success, response.message = False, f"not enough poses: {n} in the window, {need} needed"
            return response
        waiter = Future()
        self._queued.append(waiter)
        self._start_next()
        response.success, response.message = await waiter
        return response

    def _srv_reset(self, request, response):
        self.calibrator.reset()
        self.store.save(self.calibrator)
        self._publish_parameters()
        self.get_logger().info("reset: back to the nominal geometry, window cleared")
        response.success, response.message = True, "back to the nominal geometry, window cleared"
        return response

    def _srv_save(self, request, response):
        path = self.settings.params_output()
        name = self.get_fully_qualified_name().lstrip("/")
        try:
            write_params_file(path, self._published(), node_name=name, header=f"{name}: geometry saved by ~/save")
        except OSError as err:
            response.success, response.message = False, f"cannot write {path}: {err}"
            return response
        response.success, response.message = True, str(path)
        return response

    # --- diagnostics ---------------------------------------------------------------------
    def _flush_if_quiet(self, now: float) -> None:
        """When every sensor has gone quiet (the robot stopped publishing, a bag ended), finish
        the dwell still open: no later sample will close it."""
        quiet = self.settings["diagnostics.silent_after_s"]
        last = [self._last_arrival.get(t) for t in self.router.topics()]
        if all(t is not None and now - t > quiet for t in last) and self._last_flush != max(last):
            self._last_flush = max(last)
            try:
                done = self.calibrator.flush()
            except Exception as err:  # bad data must never stop the node (as in _on_message)
                self.get_logger().error(f"finishing the open dwells failed: {type(err).__name__}: {err}")
                return
            if done:
                self.get_logger().info(f"sensors quiet: finished {len(done)} open dwell(s)")

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        self._flush_if_quiet(now)
        inputs = collect(self.calibrator, self.router, self._last_arrival, self.received, now,
                         self.settings["diagnostics.silent_after_s"], self.pending())  # fmt: skip
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [diagnostic_status(inputs, f"{self.get_name()}: calibration", self.settings["robot.name"])]
        self._diagnostics.publish(array)

    def shutdown(self) -> None:
        """End the identification process (one running is abandoned) and write the state
        file's last snapshot."""
        self.worker.close()
        self.store.close()


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = CalibrationNode()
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
