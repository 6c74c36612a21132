"""The managed node over real DDS: each lifecycle transition driven through its
lifecycle_msgs services as a lifecycle manager drives it, the services and the sensors in
each state, and transitions the state does not allow refused without harm.

The node starts with ``lifecycle.autostart:=false`` on a state file written offline (the
bundled bag replayed: its window, under the nominal geometry), so that it has poses to
identify on from its first configure."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import rclpy
from helpers import wait_until
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import BAG, CONFIG, Lifecycle, NodeProcess
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from cable_calibration.io.published import GEOMETRY_NAMES, geometry_from_values
from cable_calibration.intake.replay import replay
from cable_calibration.io.settings import Settings
from cable_calibration.io.state_file import load_state, save_state
from cable_calibration.ros.diagnostics import DiagnosticInputs, level_and_message, status_values
from msg_adapters import lengths_to_joint_state


@pytest.fixture(scope="module")
def window_state(tmp_path_factory):
    """A state file: the nominal geometry and the window the bundled bag leaves."""
    settings = Settings.from_file(CONFIG)
    out = replay(BAG, settings)
    cal = out.calibrator
    path = tmp_path_factory.mktemp("lifecycle") / "window.state.json"
    save_state(path, settings, cal.nominal_state(), [e.pose for e in cal.window.entries])
    return path, len(cal.window)


def test_diagnostics_of_an_inactive_node():
    """Inactive is a lifecycle manager's choice, not a fault: OK, saying so, whatever the
    sensors (they are not listened to)."""
    d = DiagnosticInputs(
        ages={"/joint_states": None},
        silent_after=2.0,
        window_poses=0,
        min_poses=30,
        waiting_for="no data",
        status="restored",
        active=False,
    )
    assert level_and_message(d) == (DiagnosticStatus.OK, "inactive: not listening, the restored geometry held")
    assert status_values(d)["active"] == "False"
    assert level_and_message(replace(d, active=True))[0] == DiagnosticStatus.ERROR  # the same inputs, active: no data


def _copy(source, tmp_path, name):
    path = tmp_path / name
    path.write_bytes(source.read_bytes())
    return path


def test_autostart_is_active_at_once(ros, tmp_path):
    node = NodeProcess(tmp_path, "cc_life_auto")
    try:
        node.wait_up(ros.client(node.target))
        life = Lifecycle(ros.ctx, node.target)
        try:
            assert life.state() == "active"
        finally:
            life.close()
    finally:
        assert node.stop() == 0


def test_each_transition(ros, tmp_path, window_state):
    source, poses = window_state
    state_file = _copy(source, tmp_path, "life.state.json")
    node = NodeProcess(tmp_path, "cc_life", state_file, params=("lifecycle.autostart:=false",))
    client = ros.client(node.target)
    diagnostics = ros.diagnostics
    pub_node = rclpy.create_node("cc_life_sensors", context=ros.ctx)
    js = pub_node.create_publisher(
        JointState, "/joint_states", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    )
    life = None
    try:
        node.wait_up(client)  # the parameter services answer in every state
        life = Lifecycle(ros.ctx, node.target)
        # --- unconfigured: no settings read, nothing published, services refuse ---------
        assert life.state() == "unconfigured"
        ok, message = client.trigger("save")
        assert not ok and "unconfigured: configure it first" in message
        assert not life.change("activate")  # not from unconfigured: refused, the node lives on
        assert wait_until(lambda: "transition activate refused in state unconfigured" in node.text(), 10), node.text()
        assert life.state() == "unconfigured" and node.proc.poll() is None
        # --- configure: settings read, state restored, geometry published, inactive ------
        assert life.change("configure")
        assert life.state() == "inactive"
        assert client.get(["calibration.status"])["calibration.status"] == "restored"
        nominal = Settings.from_file(CONFIG).nominal()
        assert np.allclose(geometry_from_values(client.get(list(GEOMETRY_NAMES))).to_vector(), nominal.to_vector())
        status, values = diagnostics.wait(node.target, timeout=15, what="after configure")
        assert (
            status.message.startswith("inactive")
            and values["active"] == "False"
            and int(values["window_poses"]) == poses
        )
        ok, message = client.trigger("calibrate_now")
        assert not ok and "inactive" in message and "activate it first" in message
        ok, message = client.trigger("reset")  # the geometry is held while inactive
        assert not ok and "activate it first" in message
        # Sensors while inactive: no subscription, nothing heard.
        for i in range(50):
            js.publish(lengths_to_joint_state(np.full(6, 0.9), [f"cable_{k}" for k in range(1, 7)], 1.0 + 0.01 * i))
        assert js.get_subscription_count() == 0
        _, values = diagnostics.wait(node.target, timeout=15)
        assert int(values["received /joint_states"]) == 0
        # --- activate: listening and identifying -----------------------------------------
        assert life.change("activate")
        assert life.state() == "active"
        assert wait_until(lambda: js.get_subscription_count() == 1, 20)

        def heard(_status, v):
            js.publish(lengths_to_joint_state(np.full(6, 0.9), [f"cable_{k}" for k in range(1, 7)], 10.0))
            return int(v["received /joint_states"]) > 0

        diagnostics.wait(node.target, heard, 20, "hearing /joint_states once active")
        ok, message = client.trigger("calibrate_now")  # identifies (a restored window validates nothing: rejected)
        assert message.startswith(("accepted", "rejected")), message
        _, values = diagnostics.wait(
            node.target, lambda _s, v: int(v["identifications"]) == 1, 15, "counting the identification"
        )
        calibrated = client.get(["geometry.base_attachments", "calibration.updates"])
        # --- deactivate while identifications run and queue: answered, none installed ----
        caller = client.node.create_client(Trigger, f"/{node.target}/calibrate_now")
        assert caller.wait_for_service(timeout_sec=10)
        calls = [
            caller.call_async(Trigger.Request()) for _ in range(10)
        ]  # one runs, the others queue (a fraction of a second or more each)

        def answered(n):
            return wait_until(
                lambda: (client.executor.spin_once(timeout_sec=0.1), sum(c.done() for c in calls) >= n)[1],
                120,
                step=0.0,
            )

        assert answered(1), "no answer to ~/calibrate_now"
        assert life.change("deactivate")  # with several calls still running or queued
        assert life.state() == "inactive"
        assert answered(len(calls)), "~/calibrate_now calls got no answer across deactivate"
        answers = [c.result() for c in calls]
        print("~/calibrate_now across deactivate:", [a.message for a in answers])
        # Those that finished before the transition have their decision; a running one's
        # result is discarded, the queued ones are answered without an identification.
        assert all(a.message.startswith("rejected") or "deactivated" in a.message for a in answers), [
            a.message for a in answers
        ]
        assert sum("deactivated" in a.message for a in answers) >= 1, [a.message for a in answers]
        assert all(not a.success for a in answers), [a.message for a in answers]
        assert wait_until(lambda: js.get_subscription_count() == 0, 20)
        held = client.get(["geometry.base_attachments", "calibration.updates"])
        assert (
            held["geometry.base_attachments"] == calibrated["geometry.base_attachments"]
            and held["calibration.updates"] == calibrated["calibration.updates"]
        )
        ok, path = client.trigger("save")  # allowed while inactive: it changes nothing
        assert ok, path
        # --- cleanup: the state is saved, back to unconfigured ---------------------------
        state_file.unlink()
        assert life.change("cleanup")
        assert life.state() == "unconfigured"
        assert wait_until(state_file.exists, 10), "cleanup did not save the state"
        saved, window = load_state(state_file, Settings.from_file(CONFIG))
        assert (
            np.allclose(saved.geometry.base.ravel(), calibrated["geometry.base_attachments"])
            and saved.updates == calibrated["calibration.updates"]
        )
        assert len(window) == poses
        ok, message = client.trigger("reject")
        assert not ok and "configure it first" in message
        # --- configure again (restores what cleanup saved), then shutdown -----------------
        assert life.change("configure")
        assert client.get(["calibration.status"])["calibration.status"] == "restored"
        assert np.allclose(
            client.get(["geometry.base_attachments"])["geometry.base_attachments"],
            calibrated["geometry.base_attachments"],
        )
        state_file.unlink()
        assert life.change("shutdown")
        assert life.state() == "finalized"
        assert wait_until(state_file.exists, 10), "shutdown did not save the state"
        assert not life.change("configure")  # nothing leaves finalized
        assert life.state() == "finalized" and node.proc.poll() is None
    finally:
        if life is not None:
            life.close()
        pub_node.destroy_node()
        code = node.stop()
    assert code == 0, node.text()
    assert "Traceback" not in node.text(), node.text()
