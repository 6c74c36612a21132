"""Talking to a running calibration node from another process, as ``ros2 param get`` and
``ros2 service call`` do: parameters through the node's parameter services, Trigger services."""

from __future__ import annotations

import rclpy
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from std_srvs.srv import Trigger

from ..io.params_files import NODE_NAME
from ..errors import CalibrationError


class NodeClient:
    """A small rclpy node that reads the calibration node's parameters and calls its
    services. Pass a ``context`` to use one other than the global."""

    def __init__(self, context=None, target: str = NODE_NAME):
        self.node = rclpy.create_node("cable_calibration_client", context=context)
        self.target = target
        self.params = AsyncParameterClient(self.node, target)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def _wait(self, future, timeout: float):
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        if not future.done():
            raise CalibrationError(f"no answer from {self.target} within {timeout} s")
        return future.result()

    def wait_for_node(self, timeout: float = 30.0) -> None:
        if not self.params.wait_for_services(timeout_sec=timeout):
            raise CalibrationError(f"node {self.target} did not come up within {timeout} s")

    def get(self, names: list[str], timeout: float = 5.0) -> dict:
        response = self._wait(self.params.get_parameters(names), timeout)
        return {n: parameter_value_to_python(v) for n, v in zip(names, response.values)}

    def set(self, params, timeout: float = 5.0):
        return self._wait(self.params.set_parameters(params), timeout)

    def trigger(self, service: str, timeout: float = 120.0) -> tuple[bool, str]:
        client = self.node.create_client(Trigger, f"/{self.target}/{service}")
        try:
            if not client.wait_for_service(timeout_sec=10.0):
                raise CalibrationError(f"service /{self.target}/{service} is not available")
            response = self._wait(client.call_async(Trigger.Request()), timeout)
            return response.success, response.message
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
