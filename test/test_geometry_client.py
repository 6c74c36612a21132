"""The client helper (``cable_calibration.client``) against a node that publishes updates
faster than a read of its parameters completes (as on a loaded machine): real rclpy nodes
over DDS, the node's parameters published by the node's own class (ros/parameters)."""

import threading
import time

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from cable_calibration.io.published import published_values
from cable_calibration.io.settings import Settings
from cable_calibration.online.calibrator import Calibrator
from cable_calibration.ros.geometry_client import RETRY_S, GeometryClient
from cable_calibration.ros.parameters import PublishedParameters

from ros_helpers import CONFIG

PERIOD_S = 0.002  # between two updates: far less than a read (two service calls) takes


class BusyNode:
    """A node (on an executor thread of its own) whose published parameters are set anew every
    ``PERIOD_S``: each update a new ``calibration.updates`` and a cable offset of its own."""

    def __init__(self, ctx: Context, name: str):
        state = Calibrator(Settings.from_file(CONFIG).calibrator_config()).nominal_state()
        self.values = published_values(state)
        self.node = rclpy.create_node(name, context=ctx)
        self.published = PublishedParameters(self.node, self.values)
        self.version = 0
        self.timer = self.node.create_timer(PERIOD_S, self._update)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _update(self) -> None:
        self.version += 1
        self.published.publish(self.update(self.version))

    def update(self, version: int) -> dict:
        offsets = list(self.values["geometry.cable_offsets"])
        offsets[0] = 1e-6 * version
        return {
            **self.values,
            "calibration.updates": version,
            "calibration.last_update_stamp": float(version),
            "geometry.cable_offsets": offsets,
        }

    def stop(self) -> int:
        """No more updates; the last version published."""
        self.timer.cancel()
        return self.version

    def close(self) -> None:
        self.executor.shutdown()
        self.thread.join(5.0)
        self.node.destroy_node()


@pytest.fixture
def busy():
    ctx = Context()
    rclpy.init(context=ctx)
    target = BusyNode(ctx, "cc_busy_target")
    node = rclpy.create_node("cc_busy_controller", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        yield ctx, target, node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        target.close()
        rclpy.shutdown(context=ctx)


def spin_until(executor, condition, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while not condition() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    return condition()


def test_a_node_updating_faster_than_a_read_still_gives_a_geometry(busy):
    """Every read is interrupted by updates; each is still a consistent snapshot and is
    installed, newer than the one before; once the updates stop, the client reaches the last
    one and follows the node exactly."""
    _, target, node, executor = busy
    updates = []
    client = GeometryClient(node, "cc_busy_target", on_update=updates.append)
    assert spin_until(executor, lambda: client.current is not None, 10 * RETRY_S + 10.0), "no geometry while busy"
    assert spin_until(executor, lambda: len(updates) >= 3, 10 * RETRY_S + 10.0), "snapshots stopped coming"
    versions = [u.version for u in updates]
    assert versions == sorted(set(versions)) and versions[0] > 0
    for u in updates:  # each snapshot whole: its offset is the one its version published
        assert u.values["geometry.cable_offsets"][0] == pytest.approx(1e-6 * u.version, abs=1e-15)
    last = target.stop()
    assert spin_until(executor, lambda: client.current.version == last, 10 * RETRY_S + 10.0)
    np.testing.assert_array_equal(
        client.current.values["geometry.cable_offsets"], target.update(last)["geometry.cable_offsets"]
    )
