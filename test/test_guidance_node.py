"""``~/next_poses`` over real DDS: a node restored from the bundled bag's window publishes its
suggestions at configure (latched: a subscriber that comes later gets them), in the frame
``markers.frame_id``, ``guidance.count`` of them, each a pose the robot can hold, with the
guidance's parameters; an identification refreshes them; the markers draw them."""

from __future__ import annotations

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseArray
from helpers import wait_until
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_helpers import BAG, CONFIG, NodeProcess
from scipy.spatial.transform import Rotation
from visualization_msgs.msg import MarkerArray

from cable_calibration.intake.replay import replay
from cable_calibration.io.published import GUIDANCE_NAMES
from cable_calibration.io.settings import Settings
from cable_calibration.io.state_file import save_state
from cable_calibration.model.kinematics import hangs_below_base

NAME = "cc_guide"
FRAME = "cc_guide_base"
COUNT = 3


class Latched:
    """The latest messages of the node's latched ``~/next_poses`` and ``~/markers``."""

    def __init__(self, ctx, target: str):
        self.node = rclpy.create_node("cc_test_next_poses", context=ctx)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.node)
        latched = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        self.poses: list[PoseArray] = []
        self.markers: list[MarkerArray] = []
        self.node.create_subscription(PoseArray, f"/{target}/next_poses", self.poses.append, latched)
        self.node.create_subscription(MarkerArray, f"/{target}/markers", self.markers.append, latched)

    def wait(self, predicate, timeout: float = 60.0):
        def got():
            self.executor.spin_once(timeout_sec=0.1)
            return predicate()

        return wait_until(got, timeout, step=0.0)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


def _stamp(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def _poses(msg: PoseArray) -> tuple[np.ndarray, np.ndarray]:
    p = np.array([[q.position.x, q.position.y, q.position.z] for q in msg.poses])
    quat = np.array([[q.orientation.x, q.orientation.y, q.orientation.z, q.orientation.w] for q in msg.poses])
    return p, Rotation.from_quat(quat).as_matrix()


@pytest.fixture(scope="module")
def restored(tmp_path_factory):
    """A state file of the bundled bag's replay: a calibrated window of 57 poses."""
    tmp = tmp_path_factory.mktemp("guidance")
    settings = Settings.from_file(CONFIG)
    cal = replay(BAG, settings).calibrator
    state = tmp / "restored.state.json"
    save_state(state, settings, cal.state, [e.pose for e in cal.window.entries])
    return tmp, state, settings, cal


def test_next_poses_latched_framed_counted_and_refreshed(ros, restored):
    tmp, state, settings, cal = restored
    params = (f"guidance.count:={COUNT}", f"markers.frame_id:={FRAME}", "guidance.candidates:=200")
    node = NodeProcess(tmp, NAME, state, params=params)
    client = ros.client(NAME)
    listener = None
    try:
        node.wait_up(client)
        # The first suggestions come at configure, from the restored window: wait for their
        # figures, then subscribe. Latched: the late subscriber still gets them.
        assert wait_until(lambda: client.get(list(GUIDANCE_NAMES))[GUIDANCE_NAMES[0]] > 0, 60), node.text()
        listener = Latched(ros.ctx, NAME)
        assert listener.wait(lambda: listener.poses), "no ~/next_poses for a subscriber that came later"
        first = listener.poses[-1]
        assert first.header.frame_id == FRAME and len(first.poses) == COUNT
        position, rotation = _poses(first)
        geometry, physics = cal.state.geometry, settings.physics()
        assert physics.feasible(geometry, position, rotation).all()
        assert hangs_below_base(geometry, position, rotation).all()
        figures = client.get(list(GUIDANCE_NAMES))
        error, turn, gain = (figures[n] for n in GUIDANCE_NAMES)
        assert 1e-6 < error < 1e-3 and 0.0 < turn < 1e-2 and 0.0 < gain < 1.0, figures
        # The markers draw them: one outline and one label per suggestion, in the frame.
        assert listener.wait(lambda: any(_drawn(a) == COUNT for a in listener.markers))
        # An identification refreshes them (a newer message; the same count and frame).
        ok, message = client.trigger("calibrate_now")
        assert message, message
        assert listener.wait(lambda: _stamp(listener.poses[-1]) > _stamp(first)), "not refreshed"
        again = listener.poses[-1]
        assert again.header.frame_id == FRAME and len(again.poses) == COUNT
        # ~/reset clears the window: no suggestions, the figures not available.
        ok, _ = client.trigger("reset")
        assert ok and listener.wait(lambda: len(listener.poses[-1].poses) == 0)
        assert client.get([GUIDANCE_NAMES[0]])[GUIDANCE_NAMES[0]] == -1.0
    finally:
        if listener is not None:
            listener.close()
        node.stop()


def _drawn(array: MarkerArray) -> int:
    outlines = [m for m in array.markers if m.ns == "next_poses" and m.header.frame_id == FRAME]
    labels = [m for m in array.markers if m.ns == "next_pose_labels"]
    return len(outlines) if len(outlines) == len(labels) else -1
