"""The deliberate apply step and the markers, over real DDS.

A node with ``acceptance.auto_apply:=false`` (in a namespace of its own) calibrates from the
bundled bag: its accepted estimates wait as ``candidate.*`` while ``geometry.*`` stays; the
test rejects one, applies another (one atomic parameter update, saved to the state file),
and sees a candidate refused once the geometry it was estimated on is gone (``~/reset``).
``~/markers`` (latched) is read before and after: counts, frames and sizes. The candidate's
bookkeeping on the real engine, offline, is in the last tests."""

from __future__ import annotations

import subprocess

import html
from pathlib import Path

import numpy as np
import pytest
import rclpy
import yaml
from helpers import wait_until
from rcl_interfaces.msg import ParameterEvent
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_helpers import BAG, CONFIG, NodeProcess, run_cli
from visualization_msgs.msg import Marker, MarkerArray

from cable_calibration.io.published import (
    GEOMETRY_NAMES,
    STD_NAMES,
    geometry_from_values,
    geometry_values,
    held_candidate_values,
)
from cable_calibration.io.bag_reader import read_raw
from cable_calibration.intake.router import MessageRouter
from cable_calibration.io.settings import Settings
from cable_calibration.io.state_file import load_state
from cable_calibration.online.calibrator import Calibrator
from cable_calibration.online.trial import run_job
from cable_calibration.online.candidate import CandidateHolder
from msg_adapters.cdr import DECODERS
from cable_calibration.ros.markers import FIXED_DIAMETER, POINT_DIAMETER

NS = "/cc_apply_ns"
NAME = "cc_apply"
CANDIDATE_NAMES = [n.replace("geometry.", "candidate.") for n in GEOMETRY_NAMES]


class Listener:
    """The latest ~/markers array (latched: transient local) and /parameter_events of the node."""

    def __init__(self, ctx, target: str):
        self.node = rclpy.create_node("cc_test_listener", context=ctx)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.node)
        self.arrays: list[MarkerArray] = []
        self.events: list[ParameterEvent] = []
        latched = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        self.node.create_subscription(MarkerArray, f"/{target}/markers", self.arrays.append, latched)
        self.node.create_subscription(
            ParameterEvent,
            "/parameter_events",
            lambda e: self.events.append(e) if e.node == f"/{target}" else None,
            1000,
        )

    def markers(self, predicate, timeout: float = 20.0) -> MarkerArray:
        found = []

        def got():
            self.executor.spin_once(timeout_sec=0.1)
            found[:] = [a for a in self.arrays if predicate(a)]
            return bool(found)

        assert wait_until(got, timeout, step=0.0), (
            f"no ~/markers array as expected within {timeout} s; last: {self._summary()}"
        )
        return found[-1]

    def spin_for_events(self, predicate, timeout: float = 10.0) -> list[ParameterEvent]:
        def got():
            self.executor.spin_once(timeout_sec=0.1)
            return any(predicate(e) for e in self.events)

        assert wait_until(got, timeout, step=0.0), "no /parameter_events message as expected"
        return [e for e in self.events if predicate(e)]

    def _summary(self):
        return by_ns(self.arrays[-1]) if self.arrays else None

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


def by_ns(array: MarkerArray) -> dict[str, list[Marker]]:
    out: dict[str, list[Marker]] = {}
    for m in array.markers:
        if m.action == Marker.ADD:
            out.setdefault(m.ns, []).append(m)
    return out


def _counts(array) -> dict[str, int]:
    return {ns: len(ms) for ns, ms in by_ns(array).items()}


def _xyz(p) -> np.ndarray:
    return np.array([p.x, p.y, p.z])


def _play(rate: str):
    run = subprocess.run(
        run_cli("play", str(BAG), "--rate", rate, "--wait", "20", "--namespace", NS),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr


def _vector(values: dict, prefix: str) -> np.ndarray:
    """The published layouts under ``prefix``, concatenated (a change, say: no geometry)."""
    return np.concatenate([np.atleast_1d(values[n.replace("geometry.", prefix)]) for n in GEOMETRY_NAMES])


def _geometry(client):
    return geometry_from_values(client.get(list(GEOMETRY_NAMES)))


def _check_points(array, geometry, frame_id="cable_base"):
    """Every marker in ``frame_id``; the anchors at the geometry's base points, the cables
    from them to the platform points."""
    groups = by_ns(array)
    assert all(m.header.frame_id == frame_id for ms in groups.values() for m in ms)
    assert array.markers[0].action == Marker.DELETEALL
    anchors = np.array([_xyz(m.pose.position) for m in sorted(groups["base_anchors"], key=lambda m: m.id)])
    np.testing.assert_allclose(anchors, geometry.base, atol=1e-9)
    assert all(
        m.scale.x == m.scale.y == m.scale.z == POINT_DIAMETER
        for m in groups["base_anchors"] + groups["platform_points"]
    )
    (cables,) = groups["cables"]
    ends = np.array([_xyz(p) for p in cables.points]).reshape(6, 2, 3)
    platform = np.array([_xyz(m.pose.position) for m in sorted(groups["platform_points"], key=lambda m: m.id)])
    np.testing.assert_allclose(ends[:, 0], geometry.base, atol=1e-9)
    np.testing.assert_allclose(ends[:, 1], platform, atol=1e-9)
    return platform


def test_candidates_apply_reject_and_markers(ros, tmp_path):
    # (No suggestions on the markers: their count is the geometry's alone; test_guidance_node draws them.)
    params = ("acceptance.auto_apply:=false", "window.min_poses:=20", "guidance.enabled:=false")
    node = NodeProcess(tmp_path, NAME, params=params, namespace=NS)
    client = ros.client(node.target)
    listener = None
    try:
        node.wait_up(client)
        listener = Listener(ros.ctx, node.target)
        nominal = Settings.from_file(CONFIG).nominal()
        # --- before any estimate: nothing to apply or reject; the nominal drawn ----------
        assert client.get(["candidate.status"])["candidate.status"] == "none"
        assert client.trigger("apply") == (False, "no candidate to apply")
        assert client.trigger("reject") == (False, "no candidate to reject")
        first = listener.markers(lambda _array: True)
        assert _counts(first) == {
            "base_anchors": 6,
            "platform_points": 6,
            "cables": 1,
            "label": 1,
        }  # no std: no ellipsoids
        _check_points(first, nominal)
        assert "nominal" in by_ns(first)["label"][0].text and "x100" in by_ns(first)["label"][0].text
        # --- calibrate: accepted estimates wait, the published geometry stays ------------
        _play("10")
        ros.diagnostics.wait(
            node.target,
            lambda s, v: "no data for a while" in s.message and v["identification_running"] == "False",
            60,
            "quiet",
        )
        ok, message = client.trigger("calibrate_now")
        assert ok, message
        assert np.array_equal(_geometry(client).to_vector(), nominal.to_vector())
        figures = client.get(
            [
                "calibration.status",
                "candidate.status",
                "candidate.message",
                "candidate.max_change_sigma",
                "candidate.holdout_poses",
                "candidate.poses_used",
                *CANDIDATE_NAMES,
            ]
        )
        assert figures["calibration.status"] == "nominal" and figures["candidate.status"] == "pending"
        assert figures["candidate.message"].startswith("accepted") and figures["candidate.holdout_poses"] > 0
        assert figures["candidate.max_change_sigma"] > 100  # the nominal is far from the robot
        change = client.get([n.replace("candidate.", "candidate.change.") for n in CANDIDATE_NAMES])
        candidate = geometry_from_values(figures, prefix="candidate.")
        expected = _vector(geometry_values(candidate), "geometry.") - _vector(geometry_values(nominal), "geometry.")
        np.testing.assert_allclose(_vector(change, "candidate.change."), expected, atol=1e-12)
        # --- reject: dropped, nothing changes --------------------------------------------
        ok, message = client.trigger("reject")
        assert ok and "rejected the candidate" in message, message
        assert client.get(["candidate.status"])["candidate.status"] == "none"
        assert np.array_equal(_geometry(client).to_vector(), nominal.to_vector())
        # --- apply: one atomic update, saved ---------------------------------------------
        ok, message = client.trigger("calibrate_now")
        assert ok, message
        waiting = client.get(CANDIDATE_NAMES + [n.replace("calibration.std.", "candidate.std.") for n in STD_NAMES])
        listener.events.clear()
        ok, message = client.trigger("apply")
        assert ok and message.startswith("applied the candidate"), message
        applied = _geometry(client)
        np.testing.assert_array_equal(
            applied.to_vector(), geometry_from_values(waiting, prefix="candidate.").to_vector()
        )
        assert client.get(["calibration.status", "candidate.status"]) == {
            "calibration.status": "calibrated",
            "candidate.status": "none",
        }
        events = listener.spin_for_events(
            lambda e: any(p.name == "geometry.base_attachments" for p in e.changed_parameters)
        )
        changed = {p.name for p in events[0].changed_parameters}
        moved = set(GEOMETRY_NAMES) - {
            "geometry.pulley_radii",
            "geometry.pulley_axes",
        }  # point anchors: those stay as they were
        assert moved <= changed and {"calibration.status", "candidate.status"} <= changed  # one event: all of it
        state_file = tmp_path / f"{NS.strip('/')}_{NAME}.state.json"
        settings = Settings.from_file(CONFIG)
        assert wait_until(
            lambda: (
                state_file.exists()
                and np.array_equal(load_state(state_file, settings)[0].geometry.to_vector(), applied.to_vector())
            ),
            10,
        ), "the applied geometry was not saved"
        # --- ~/save: the params file, and the report of it and the window beside it ------
        ok, path = client.trigger("save")
        assert ok, path
        saved = yaml.safe_load(Path(path).read_text())[f"/{node.target}"]["ros__parameters"]
        np.testing.assert_allclose(saved["geometry"]["base_attachments"], applied.base.ravel(), rtol=0, atol=1e-12)
        assert "candidate" not in saved  # a candidate is not saved
        page = Path(path).with_name("paper_robot.report") / "index.html"  # the default state.report_dir
        assert page.is_file(), node.text()
        assert all((page.parent / f).is_file() for f in ("geometry.png", "residuals_per_pose.png", "coverage.png")), (
            sorted(page.parent.iterdir())
        )
        assert "rest poses of the node's window" in html.unescape(page.read_text())  # the run: the node's own window
        # --- markers of the applied geometry: the 3-sigma ellipsoids, scaled -------------
        array = listener.markers(lambda a: "calibrated" in by_ns(a).get("label", [Marker()])[0].text)
        assert _counts(array) == {
            "base_anchors": 6,
            "platform_points": 6,
            "cables": 1,
            "label": 1,
            "base_uncertainty": 5,
            "platform_uncertainty": 5,
        }  # a1 and b1 are fixed whole
        platform = _check_points(array, applied)
        std = geometry_from_values(client.get(STD_NAMES), prefix="calibration.std.")
        base_e = {m.id: m for m in by_ns(array)["base_uncertainty"]}
        assert sorted(base_e) == [1, 2, 3, 4, 5]
        a3 = base_e[2]  # a3.y is fixed by the convention (a3 on A's x axis)
        np.testing.assert_allclose([a3.scale.x, a3.scale.z], 2 * 3 * std.base[2, [0, 2]] * 100, rtol=1e-9)
        assert a3.scale.y == FIXED_DIAMETER and "3-sigma ellipsoids x100" in a3.text
        np.testing.assert_allclose(_xyz(a3.pose.position), applied.base[2], atol=1e-9)
        for i, m in {m.id: m for m in by_ns(array)["platform_uncertainty"]}.items():
            np.testing.assert_allclose([m.scale.x, m.scale.y, m.scale.z], 2 * 3 * std.platform[i] * 100, rtol=1e-9)
            np.testing.assert_allclose(_xyz(m.pose.position), platform[i], atol=1e-9)
        # The platform points are a rest pose of the applied geometry: the cable lengths
        # drawn are the geometry's lengths at some pose in the workspace, below the base.
        assert np.all(platform[:, 2] < applied.base[:, 2].min())
        # --- a stale candidate is refused ------------------------------------------------
        ok, message = client.trigger("reset")  # the nominal again, the window cleared
        assert ok, message
        _play("5")  # the bag again: new poses to the cleared window
        ros.diagnostics.wait(
            node.target,
            lambda s, v: "no data for a while" in s.message and v["identification_running"] == "False",
            60,
            "quiet",
        )
        ok, message = client.trigger("calibrate_now")
        assert ok, message
        assert client.get(["candidate.status"])["candidate.status"] == "pending"
        ok, message = client.trigger("reset")  # the geometry the candidate was estimated on is gone
        assert ok, message
        ok, message = client.trigger("apply")
        assert not ok and "refused and dropped" in message, message
        assert client.get(["candidate.status", "calibration.status"]) == {
            "candidate.status": "none",
            "calibration.status": "nominal",
        }
        assert np.array_equal(_geometry(client).to_vector(), nominal.to_vector())
    finally:
        if listener is not None:
            listener.close()
        code = node.stop()
    assert code == 0 and "Traceback" not in node.text(), node.text()


@pytest.fixture(scope="module")
def fed():
    """A calibrator fed the bundled bag's messages (as replay feeds them) without identifying:
    its window full, its geometry the nominal; and two outcomes run on that, accepted."""
    settings = Settings.from_file(CONFIG)
    cal = Calibrator(settings.calibrator_config())
    router = MessageRouter(cal, settings)
    wanted = router.topics()
    for topic, _, data in read_raw(BAG, wanted):
        router.handle(topic, DECODERS[wanted[topic]](data))
    cal.flush()
    outcomes = [run_job(cal.prepare()) for _ in range(2)]
    assert all(o.decision.accepted for o in outcomes), [o.decision.summary for o in outcomes]
    return cal, outcomes


def test_candidates_on_the_real_engine(fed):
    cal, (one, two) = fed
    nominal = cal.state
    holder, other = CandidateHolder(cal), CandidateHolder(cal)
    assert holder.offer(one).accepted and holder.held.outcome is one
    assert holder.offer(two).accepted and holder.held.outcome is two  # the newer replaces it
    assert cal.state is nominal  # held, not installed
    values = held_candidate_values(holder)
    assert values["candidate.status"] == "pending" and values["candidate.max_change_sigma"] > 100
    assert holder.reject() == (True, f"rejected the candidate of stamp {two.job.stamp:.3f}; the geometry stays")
    assert holder.apply() == (False, "no candidate to apply") and holder.reject() == (False, "no candidate to reject")
    assert held_candidate_values(holder)["candidate.status"] == "none"
    assert other.offer(two).accepted  # another holder keeps one estimated on the nominal
    assert holder.offer(one).accepted
    expected = holder.held.state
    ok, message = holder.apply()
    assert ok and message.startswith(f"applied the candidate of stamp {one.job.stamp:.3f}"), message
    # Applied is what auto_apply installs: the state the candidate showed.
    assert cal.state.geometry is one.result.geometry and cal.state.status == "calibrated" and cal.state.updates == 1
    np.testing.assert_array_equal(cal.state.std, expected.std)
    assert cal.state.poses_used == expected.poses_used and cal.state.chi2_dof == expected.chi2_dof
    # The other candidate is older than the geometry now: refused, dropped, nothing changes.
    ok, message = other.apply()
    assert not ok and "refused and dropped" in message and other.held is None
    assert cal.state.geometry is one.result.geometry
    # ... and an outcome of the old geometry is not even held.
    decision = holder.offer(two)
    assert not decision.accepted and decision.reasons[0].startswith("stale") and holder.held is None
