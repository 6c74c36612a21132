"""The integration tests' side of DDS (importable as ``ros_helpers``): the node in a process of
its own, its client asking again when Fast DDS drops a response, and a /diagnostics listener.
Every wait is on a condition with a deadline."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from cable_calibration.errors import CalibrationError
from cable_calibration.ros.client import NodeClient

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config" / "paper_robot.yaml"
BAG = ROOT / "bags" / "paper_robot"


def run_cli(*args):
    """The command line of ``cable-calibration ARGS`` in this interpreter."""
    return [sys.executable, "-m", "cable_calibration.cli.main", *args]


def params_file(tmp: Path) -> Path:
    """The robot's params file for a node of any name (``/**``)."""
    tree = yaml.safe_load(CONFIG.read_text())
    path = tmp / "params.yaml"
    if not path.exists():
        path.write_text(yaml.safe_dump({"/**": tree["cable_calibration"]}))
    return path


class NodeProcess:
    """The node in a process of its own, named ``name`` (in ``namespace``, if given), its
    output in ``tmp/<name>.log``. ``target``: its name as clients address it. ``params_files``:
    more params files, after the robot's."""

    def __init__(
        self,
        tmp: Path,
        name: str,
        state: Path | None = None,
        params: tuple[str, ...] = (),
        namespace: str = "",
        params_files: tuple[Path, ...] = (),
    ):
        self.name = name
        self.target = f"{namespace.strip('/')}/{name}" if namespace else name
        stem = self.target.replace("/", "_")
        self.log_path = tmp / f"{stem}.log"
        self.log = open(self.log_path, "a")
        state = state or tmp / f"{stem}.state.json"
        args = ["-r", f"__node:={name}", "-p", f"state.file:={state}", "-p", "diagnostics.silent_after_s:=1.5"]
        if namespace:
            args += ["-r", f"__ns:={namespace}"]
        for p in params:
            args += ["-p", p]
        for path in params_files:
            args += ["--params-file", str(path)]
        cmd = [
            sys.executable,
            "-m",
            "cable_calibration.ros.node",
            "--ros-args",
            "--params-file",
            str(params_file(tmp)),
            *args,
        ]
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT)

    def stop(self, sig=signal.SIGINT) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            code = self.proc.wait(timeout=30)
        finally:
            self.log.close()
        return code

    def text(self) -> str:
        if not self.log.closed:
            self.log.flush()
        return self.log_path.read_text()

    def wait_up(self, client: NodeClient, timeout: float = 60.0) -> None:
        """Until the node's parameter services answer; fails at once if the process ends."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                pytest.fail(f"node {self.target} ended (exit status {self.proc.returncode}):\n{self.text()}")
            if client.params.wait_for_services(timeout_sec=0.5):
                client.get(["calibration.status"])  # one answer: matched both ways
                return
        pytest.fail(f"node {self.target} did not come up within {timeout} s:\n{self.text()}")


class Client(NodeClient):
    """The node's client, asking idempotent requests again when no answer comes: Fast DDS
    drops a service's response when the server has not yet matched the reader of a client it
    has just heard from (100 ms: "failed to send response (timeout): client will not receive
    response" in the node's log), which a loaded machine makes likely for a new client.
    ~/calibrate_now is not asked again (it would run a second identification)."""

    ATTEMPT_S = 3.0
    DEADLINE_S = 30.0

    def _again(self, ask, timeout):
        end = time.monotonic() + max(timeout, self.DEADLINE_S)
        while True:
            try:
                return ask(min(timeout, self.ATTEMPT_S))
            except CalibrationError:
                if time.monotonic() > end:
                    raise

    def get(self, names, timeout: float = 5.0):
        return self._again(lambda t: super(Client, self).get(names, timeout=t), timeout)

    def set(self, params, timeout: float = 5.0):
        return self._again(lambda t: super(Client, self).set(params, timeout=t), timeout)

    def trigger(self, service: str, timeout: float = 120.0):
        if service == "calibrate_now":
            return super().trigger(service, timeout)
        return self._again(lambda t: super(Client, self).trigger(service, timeout=t), timeout)

    def describe(self, names, timeout: float = 5.0):
        def ask(t):
            future = self.params.describe_parameters(names)
            self.executor.spin_until_future_complete(future, timeout_sec=t)
            if not future.done():
                raise CalibrationError(f"no answer from {self.target} within {t} s")
            return future.result().descriptors

        return self._again(ask, timeout)


class Diagnostics:
    """A /diagnostics listener, spun while a test waits on it."""

    def __init__(self, ctx):
        self.node = rclpy.create_node("cc_test_diagnostics", context=ctx)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.node)
        self._seen: list = []
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._seen.append, 50)

    def wait(self, node_name: str, predicate=lambda _status, _values: True, timeout: float = 15.0, what: str = ""):
        """The first status of ``node_name`` published after this call that satisfies
        ``predicate(status, values)``: (status, values); fails the test after ``timeout``."""
        since = time.time()
        deadline = time.monotonic() + timeout
        last = None
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.1)
            seen, self._seen[:] = list(self._seen), []
            for msg in seen:
                if msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9 < since:
                    continue
                for status in msg.status:
                    if status.name != f"{node_name}: calibration":
                        continue
                    values = {kv.key: kv.value for kv in status.values}
                    last = (status.level, status.message, values)
                    if predicate(status, values):
                        return status, values
        pytest.fail(f"no /diagnostics of {node_name} within {timeout} s {what}; last: {last}")

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


class Ros:
    def __init__(self):
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.diagnostics = Diagnostics(self.ctx)
        self._clients: dict[str, Client] = {}

    def client(self, target: str) -> Client:
        if target not in self._clients:
            self._clients[target] = Client(context=self.ctx, target=target)
        return self._clients[target]

    def close(self):
        for client in self._clients.values():
            client.close()
        self.diagnostics.close()
        rclpy.shutdown(context=self.ctx)


class Lifecycle:
    """The lifecycle services of node ``target`` (lifecycle_msgs ChangeState and GetState),
    called as a lifecycle manager does."""

    def __init__(self, ctx, target: str):
        from lifecycle_msgs.srv import ChangeState, GetState

        self._request = ChangeState.Request
        self.node = rclpy.create_node("cc_test_lifecycle", context=ctx)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.node)
        self._change = self.node.create_client(ChangeState, f"/{target}/change_state")
        self._get = self.node.create_client(GetState, f"/{target}/get_state")
        self._get_request = GetState.Request
        assert self._change.wait_for_service(timeout_sec=30) and self._get.wait_for_service(timeout_sec=30), (
            f"no lifecycle services of {target}"
        )

    def _call(self, client, request, timeout: float = 60.0):
        # The request is idempotent only for get_state; a change is asked once, with a long
        # deadline (a transition may start or end the worker process).
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        if not future.done():
            raise CalibrationError(f"no answer from {client.srv_name} within {timeout} s")
        return future.result()

    def state(self) -> str:
        for _ in range(10):
            try:
                return self._call(self._get, self._get_request(), timeout=3.0).current_state.label
            except CalibrationError:
                continue
        raise CalibrationError("no answer from get_state")

    def change(self, label: str) -> bool:
        request = self._request()
        request.transition.label = label
        return self._call(self._change, request).success

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
