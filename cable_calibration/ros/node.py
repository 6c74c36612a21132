"""The on-line calibration node (ROS 2 Jazzy, rclpy).

Subscribes to the cable lengths and the inclinometers with sensor-data QoS, feeds the
:class:`calibrator.Calibrator` through the same :class:`ingest.MessageRouter` replay uses,
runs identifications in a worker process (so subscriptions and the parameter services keep
answering), and publishes the accepted geometry as parameters (``geometry.*``,
``calibration.*``), diagnostics on ``/diagnostics``, and services ``~/calibrate_now``,
``~/reset`` and ``~/save``. The accepted geometry and the window are saved to a state file
after each update and restored at start.

Run: ``ros2 run cable_calibration calibration_node --ros-args --params-file config/paper_robot.yaml``
(or the console script ``calibration_node`` of a pip install).
"""
from __future__ import annotations

import sys
import threading
import time
from collections import Counter
import multiprocessing
import os
from concurrent.futures import Future as ConcurrentFuture
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import replace

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from rclpy.task import Future
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from msg_adapters.cdr import DECODERS, CdrError

from ..online.calibrator import Calibrator, Job, run_job
from ..io.settings import NODE_NAME, SCHEMA, Settings
from ..errors import ConfigError, StateError
from ..io.router import MessageRouter
from ..io.params_files import write_params_file
from ..io.published import published_values
from ..io.state_file import load_state, save_state

PUBLISHED_PREFIXES = ("geometry.", "calibration.")
SENSOR_QUEUE_DEPTH = 100
PUBLISHED_HELP = {
    "geometry.base_attachments": "Base attachment points a_i, x1 y1 z1 ... x6 y6 z6, metres, base frame A.",
    "geometry.platform_attachments": "Platform attachment points b_i, metres, platform (inclinometer) frame B.",
    "geometry.cable_offsets": "Encoder offsets rho_i, metres (true length = reading + offset).",
    "geometry.inclinometer_gamma": "Non-perpendicularity of the inclinometers, radians.",
}


WORKER_NICENESS = 10  # identification is background work: the node's I/O (and the controller) come first
_SINGLE_THREAD_BLAS = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _lower_priority() -> None:
    os.nice(WORKER_NICENESS)


def _new_pool() -> ProcessPoolExecutor:
    """The identification process, started now (its imports cost a second): spawned, not
    forked (forking a process that runs DDS threads is not safe), at a lower priority, and
    with single-threaded BLAS so that it keeps to one core."""
    saved = {k: os.environ.get(k) for k in _SINGLE_THREAD_BLAS}
    os.environ.update(_SINGLE_THREAD_BLAS)  # the child reads them at its start
    try:
        pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"), initializer=_lower_priority)
        pool.submit(int).result()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return pool


class CalibrationNode(Node):
    """See the module docstring. Raises :class:`ConfigError` for bad settings."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        for s in SCHEMA:
            desc = ParameterDescriptor(description=f"{s.description} [{s.unit}]" if s.unit else s.description, read_only=True)
            self.declare_parameter(s.name, s.default, desc)
        self.settings = Settings({s.name: self.get_parameter(s.name).value for s in SCHEMA})
        self._lock = threading.RLock()  # guards the calibrator and the counters
        self._publishing = threading.Lock()
        self._last_published: dict = {}
        self._saving = threading.Lock()
        self._publisher_thread: int | None = None
        self.calibrator = Calibrator(self.settings.calibrator_config())
        self.router = MessageRouter(self.calibrator, self.settings)
        self.received: Counter = Counter()
        self._last_arrival: dict[str, float] = {}
        self._started = time.monotonic()
        self._job = None  # the identification queued or running (a concurrent Future of its decision)
        self._last_flush: float | None = None
        # Identification runs in its own process: its numpy work then never holds this
        # process's interpreter lock, and the executor answers messages and parameter queries
        # at once while it runs.
        self._pool = _new_pool()
        self.state_path = self.settings.state_file()
        self._restore()

        # Published parameters: writable only by this node (see _on_set_parameters).
        for name, value in self._published().items():
            help_text = PUBLISHED_HELP.get(name, "Calibration status and figures (see the README).")
            desc = ParameterDescriptor(
                description=help_text,
                additional_constraints="Published by cable_calibration; set from outside is refused.",
            )
            self.declare_parameter(name, value, desc)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._publish_parameters()

        # Sensor-data QoS (best effort, volatile: it matches drivers and ros2 bag play alike),
        # with a deeper queue so that bursts are not dropped. Messages arrive serialized and are
        # decoded by the same fast decoders as bags (rclpy's own decoding costs 20-30 us each).
        qos = QoSProfile(
            depth=SENSOR_QUEUE_DEPTH,
            reliability=qos_profile_sensor_data.reliability,
            durability=qos_profile_sensor_data.durability,
            history=qos_profile_sensor_data.history,
        )
        sensors = MutuallyExclusiveCallbackGroup()
        self._sensor_subscriptions = []
        for topic, type_name in self.router.topics().items():
            msg_type = JointState if type_name.endswith("JointState") else Imu
            decode = DECODERS[type_name]
            self._sensor_subscriptions.append(
                self.create_subscription(
                    msg_type, topic, lambda data, t=topic, d=decode: self._on_raw(t, d, data), qos, callback_group=sensors, raw=True
                )
            )
        services = MutuallyExclusiveCallbackGroup()
        self.create_service(Trigger, "~/calibrate_now", self._srv_calibrate_now, callback_group=services)
        self.create_service(Trigger, "~/reset", self._srv_reset, callback_group=services)
        self.create_service(Trigger, "~/save", self._srv_save, callback_group=services)
        self._diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(1.0, self._publish_diagnostics, callback_group=MutuallyExclusiveCallbackGroup())
        self.get_logger().info(
            f"listening on {', '.join(self.router.topics())}; window {len(self.calibrator.window)} poses; "
            f"state file {self.state_path}"
        )

    # --- state ---------------------------------------------------------------------------
    def _restore(self) -> None:
        path = self.state_path
        if not path.exists():
            self.get_logger().info(f"no state file at {path}: starting from the nominal geometry")
            return
        try:
            state, window = load_state(path, self.settings)
        except StateError as err:
            self.get_logger().warning(f"{err}; starting from the nominal geometry")
            return
        self.calibrator.restore(state, window)
        self.get_logger().info(
            f"restored the {state.status} geometry from {path}: {len(self.calibrator.window)} window poses, "
            f"{state.updates} updates, last at stamp {state.updated_at:.3f}"
        )

    def _snapshot(self):
        """What the state file holds, taken under the lock (cheap)."""
        return self.calibrator.state, [e.pose for e in self.calibrator.window.entries]

    def _save_state(self, snapshot) -> None:
        """Write a snapshot, outside the lock: formatting a full window takes tens of
        milliseconds, which the sensor callbacks must not wait for."""
        with self._saving:  # one writer at a time, in order
            try:
                save_state(self.state_path, self.settings, *snapshot)
            except OSError as err:
                self.get_logger().error(f"cannot save the state to {self.state_path}: {err}")

    # --- parameters ----------------------------------------------------------------------
    def _published(self) -> dict:
        return published_values(self.calibrator.state, self.calibrator.report.last_decision)

    def _publish_parameters(self) -> None:
        """Set the published parameters that changed, atomically (one /parameter_events
        message per update)."""
        with self._lock:
            values = self._published()
        with self._publishing:
            changed = {k: v for k, v in values.items() if self._last_published.get(k) != v}
            if not changed:
                return
            params = [Parameter(name, value=value) for name, value in changed.items()]
            self._publisher_thread = threading.get_ident()
            try:
                result = self.set_parameters_atomically(params)
            finally:
                self._publisher_thread = None
            if result.successful:
                self._last_published.update(changed)
        if not result.successful:
            self.get_logger().error(f"could not publish the geometry parameters: {result.reason}")

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        if threading.get_ident() == self._publisher_thread:
            return SetParametersResult(successful=True)
        for p in params:
            if p.name.startswith(PUBLISHED_PREFIXES):
                return SetParametersResult(
                    successful=False,
                    reason=f"{p.name} is published by {NODE_NAME} from its estimate and cannot be set from outside "
                    "(use the ~/reset or ~/calibrate_now services)",
                )
        return SetParametersResult(successful=True)

    # --- data ----------------------------------------------------------------------------
    def _on_raw(self, topic: str, decode, data: bytes) -> None:
        try:
            msg = decode(data)
        except CdrError:
            with self._lock:
                self.received[topic] += 1
                self.router.reject(topic, "decode_error")
            return
        self._on_message(topic, msg)

    def _on_message(self, topic: str, msg) -> None:
        now = time.monotonic()
        with self._lock:
            self.received[topic] += 1
            self._last_arrival[topic] = now
            try:
                self.router.handle(topic, msg)
            except Exception as err:  # bad input must never stop the node
                self.router.reject(topic, "internal_error")
                self.get_logger().error(f"message on {topic} could not be processed: {type(err).__name__}: {err}", throttle_duration_sec=5.0)
                return
            if topic == self.router.length_topic and self._job is None and self.calibrator.due():
                job = self.calibrator.prepare()
                if job is not None:
                    self._job = self._submit(job)

    def _submit(self, job: Job):
        """Run ``job`` in the identification process; returns a concurrent Future of the
        decision (None if it failed). The outcome is installed from the pool's thread."""
        result: ConcurrentFuture = ConcurrentFuture()
        t0 = time.monotonic()
        try:
            work = self._pool.submit(run_job, job)
        except (BrokenProcessPool, RuntimeError) as err:
            self.get_logger().error(f"identification process unavailable ({err}); starting a new one")
            self._pool = _new_pool()
            work = self._pool.submit(run_job, job)

        def finished(f) -> None:
            decision = None
            try:
                decision = self._install(f, job, t0)
            finally:  # whatever happens, whoever waits gets an answer
                result.set_result(decision)

        work.add_done_callback(finished)
        return result

    def _install(self, f, job: Job, t0: float):
        """Install a finished job's outcome; returns the decision (None if the job failed)."""
        try:
            # The outcome crossed a process boundary: give it back the job it came from,
            # whose poses and geometry are the very objects the calibrator holds.
            outcome = replace(f.result(), job=job)
        except Exception as err:  # a numerical surprise or a dead worker must not stop the node
            self.get_logger().error(f"identification failed: {type(err).__name__}: {err}")
            with self._lock:
                self._job = None
            return None
        with self._lock:
            decision = self.calibrator.apply(outcome)
            self._job = None
            snapshot = self._snapshot() if decision.accepted else None
        if snapshot is not None:
            self._save_state(snapshot)
        text = f"identification on {len(job.observations)} poses ({time.monotonic() - t0:.2f} s): {decision.summary}"
        # (rclpy refuses one logging call site used at two severities)
        if decision.accepted:
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)
        self._publish_parameters()
        return decision

    # --- services ------------------------------------------------------------------------
    async def _srv_calibrate_now(self, request, response):
        # A coroutine: while the worker identifies, the executor goes on serving messages and
        # the parameter services; the response is sent when the worker is done.
        with self._lock:
            n, need = len(self.calibrator.window), self.calibrator.min_poses
            job = self.calibrator.prepare() if n >= need else None
            if job is not None:
                done = Future(executor=self.executor)
                done.add_done_callback(lambda _: None)  # so that set_result wakes the executor
                work = self._submit(job)  # queues behind a running one
                self._job = work
                work.add_done_callback(lambda f: done.set_result(None if f.exception() else f.result()))
        if job is None:
            response.success = False
            response.message = f"not enough poses: {n} in the window, {need} needed"
            return response
        decision = await done
        response.success = bool(decision is not None and decision.accepted)
        response.message = decision.summary if decision is not None else "identification failed (see the log)"
        return response

    def _srv_reset(self, request, response):
        with self._lock:
            self.calibrator.reset()
            snapshot = self._snapshot()
        self._save_state(snapshot)
        self._publish_parameters()
        self.get_logger().info("reset: back to the nominal geometry, window cleared")
        response.success, response.message = True, "back to the nominal geometry, window cleared"
        return response

    def _srv_save(self, request, response):
        path = self.settings.params_output()
        with self._lock:
            values = self._published()
        try:
            write_params_file(path, values, header=f"{NODE_NAME}: geometry saved by ~/save")
        except OSError as err:
            response.success, response.message = False, f"cannot write {path}: {err}"
            return response
        response.success, response.message = True, str(path)
        return response

    # --- diagnostics ---------------------------------------------------------------------
    def diagnostic_status(self) -> DiagnosticStatus:
        """What /diagnostics says now: level, reason and the figures behind it."""
        now = time.monotonic()
        silent_after = self.settings["diagnostics.silent_after_s"]
        with self._lock:
            cal, router = self.calibrator, self.router
            topics = list(router.topics())
            heard = {t: self._last_arrival.get(t) for t in topics}
            rejected = dict(router.rejected)
            index = cal.window.indices()
            level, message = DiagnosticStatus.OK, ""
            silent = [t for t, last in heard.items() if last is not None and now - last > silent_after]
            never = [t for t, last in heard.items() if last is None]
            if all(last is None for last in heard.values()):
                level, message = DiagnosticStatus.ERROR, "no data on " + ", ".join(topics)
            elif never or (silent and len(silent) < len(topics)):
                level, message = DiagnosticStatus.ERROR, "sensor silent: " + ", ".join(never + silent)
            elif len(silent) == len(topics):
                level, message = DiagnosticStatus.WARN, "no data for a while on any topic (robot off or bag ended)"
            elif len(cal.window) < cal.min_poses:
                level, message = DiagnosticStatus.WARN, cal.waiting_for()
            elif index is not None and index.condition > cal.rules.max_condition:
                level, message = DiagnosticStatus.WARN, f"ill-conditioned window (condition {index.condition:.3g})"
            elif cal.report.last_decision.startswith("rejected"):
                level, message = DiagnosticStatus.WARN, f"estimate rejected: {cal.report.last_decision}"
            else:
                message = f"{cal.state.status}; {cal.report.last_decision or cal.waiting_for()}"
            if rejected and level == DiagnosticStatus.OK:
                message += f"; {sum(rejected.values())} messages rejected"
            values = {
                "status": cal.state.status,
                "window_poses": len(cal.window),
                "window_condition": f"{index.condition:.4g}" if index else "n/a",
                "window_log_det": f"{index.log_det:.4g}" if index else "n/a",
                "identifications": cal.report.identifications,
                "accepted": cal.report.accepted,
                "rejected": cal.report.rejected,
                "last_decision": cal.report.last_decision,
                "identification_running": self._job is not None,
            }
            for t in topics:
                values[f"received {t}"] = self.received.get(t, 0)
            for (t, reason), n in sorted(rejected.items()):
                values[f"rejected {t} {reason}"] = n
            for k, n in cal.extractor.summary().items():
                values[f"rest {k}"] = n
            for k, n in sorted(cal.report.window.items()):
                values[f"window {k}"] = n
        status = DiagnosticStatus(level=level, name=f"{self.get_name()}: calibration", message=message, hardware_id=self.settings["robot.name"])
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        return status

    def _flush_if_quiet(self) -> None:
        """When every sensor has gone quiet (the robot stopped publishing, a bag ended), finish
        the dwell still open: no later sample will close it."""
        now = time.monotonic()
        quiet = self.settings["diagnostics.silent_after_s"]
        with self._lock:
            last = [self._last_arrival.get(t) for t in self.router.topics()]
            if all(t is not None and now - t > quiet for t in last) and self._last_flush != max(last):
                self._last_flush = max(last)
                done = self.calibrator.flush()
                if done:
                    self.get_logger().info(f"sensors quiet: finished {len(done)} open dwell(s)")

    def _publish_diagnostics(self) -> None:
        self._flush_if_quiet()
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [self.diagnostic_status()]
        self._diagnostics.publish(array)

    def shutdown(self) -> None:
        """Stop the identification process (one running is abandoned)."""
        self._pool.shutdown(wait=True, cancel_futures=True)


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = CalibrationNode()
        # One executor thread serves the sensors, the services and the parameter services;
        # identification runs on the node's own worker thread, so none of them waits for it.
        # (rclpy's MultiThreadedExecutor costs several times more per message.)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigError as err:
        print(f"calibration_node: bad settings: {err}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
        print("calibration_node: shut down", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
