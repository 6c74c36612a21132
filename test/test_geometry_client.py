"""The client helper (``cable_calibration.client``) against what a loaded or failing system
does to it: a node that publishes updates faster than a read of its parameters completes, a
read whose answer never comes, an event lost. Real rclpy nodes over DDS, the node's
parameters published by the node's own class (ros/parameters)."""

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
from cable_calibration.ros.geometry_client import READ_TIMEOUT_S, RETRY_S, GeometryClient
from cable_calibration.ros.parameters import PublishedParameters

from ros_helpers import CONFIG

PERIOD_S = 0.002  # between two updates: far less than a read (two service calls) takes


class BusyNode:
    """A node (on an executor thread of its own) whose published parameters are set anew every
    ``period`` s (None: only when the test says): each update a new ``calibration.updates``
    and a cable offset of its own. ``spin=False``: a node that never answers (hung)."""

    def __init__(self, ctx: Context, name: str, period: float | None = PERIOD_S, spin: bool = True):
        state = Calibrator(Settings.from_file(CONFIG).calibrator_config()).nominal_state()
        self.values = published_values(state)
        self.node = rclpy.create_node(name, context=ctx)
        self.published = PublishedParameters(self.node, self.values)
        self.version = 0
        self.timer = self.node.create_timer(period, self._update) if period is not None else None
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        if spin:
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
        if self.thread.is_alive():
            self.thread.join(5.0)
        self.node.destroy_node()


@pytest.fixture
def ros_context():
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("cc_client_controller", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        yield ctx, node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


@pytest.fixture
def busy(ros_context):
    ctx, node, executor = ros_context
    target = BusyNode(ctx, "cc_busy_target")
    try:
        yield ctx, target, node, executor
    finally:
        target.close()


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


def test_a_read_never_answered_is_asked_again(ros_context):
    """The node is found but never answers (hung), then ends with the request pending and
    comes back: the request is lost for good. The client asks again after READ_TIMEOUT_S,
    then after twice as long, and gets the new node's geometry."""
    ctx, node, executor = ros_context
    hung = BusyNode(ctx, "cc_hung_target", period=None, spin=False)
    client = GeometryClient(node, "cc_hung_target")
    try:
        assert spin_until(executor, lambda: client.reading, 20.0), "no read asked"
        assert spin_until(executor, lambda: client.reads_abandoned == 1, READ_TIMEOUT_S + 10.0)
        first = time.monotonic()
        assert spin_until(executor, lambda: client.reads_abandoned == 2, 2 * READ_TIMEOUT_S + 10.0)
        assert time.monotonic() - first > 2 * READ_TIMEOUT_S - RETRY_S  # the second read given twice as long
        assert client.current is None  # nobody answered
    finally:
        hung.close()
    back = BusyNode(ctx, "cc_hung_target", period=None)
    try:
        back.published.publish(back.update(7))
        assert spin_until(executor, lambda: client.current is not None, 4 * READ_TIMEOUT_S + 20.0), (
            "the lost read stuck"
        )
        assert client.current.version == 7 and client.reads_abandoned >= 1
    finally:
        back.close()


def test_events_lost_while_the_controller_stalls_are_made_good_by_a_read(ros_context):
    """The node publishes only the values that changed, one event an update. A controller that
    stalls while the node publishes more events than the subscription keeps (1000) loses the
    oldest; one of them held the only change of the inclinometer bias. The first event the
    client sees is then many versions on: it reads the node, and holds exactly what it publishes."""
    ctx, node, executor = ros_context
    target = BusyNode(ctx, "cc_lossy_target", period=None)
    client = GeometryClient(node, "cc_lossy_target")
    try:
        assert spin_until(executor, lambda: client.current is not None, 20.0)
        bias = [1e-3, -2e-3]
        target.published.publish({**target.update(1), "geometry.inclinometer_bias": bias})  # the controller stalls
        last = 1500
        for version in range(2, last + 1):
            target.published.publish({**target.update(version), "geometry.inclinometer_bias": bias})
        assert spin_until(executor, lambda: client.current.version == last, 20.0)
        spin_until(executor, lambda: False, 2.0)  # a read under way ends
        assert client.events_skipped >= 1  # (events were lost: the first one seen was not the next version)
        assert client.current.values["geometry.inclinometer_bias"] == bias
        np.testing.assert_array_equal(
            client.current.values["geometry.cable_offsets"], target.update(last)["geometry.cable_offsets"]
        )
    finally:
        target.close()
