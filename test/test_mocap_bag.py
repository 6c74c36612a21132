"""The bundled recording of the eight-cable robot with motion capture and without inclinometers
(``bags/eight_cable_mocap``, its params file ``config/eight_cable_mocap.yaml``): replayed, it
recovers the truth within honest sd and the registration (frame A in the mocap world) to a
fraction of a millimetre; a real node over DDS publishes the new parameters in the layout
``ros2 param get`` shows (the frames and their sd as 7 numbers: x y z, quaternion x y z w)."""

import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
import yaml
from rclpy.executors import SingleThreadedExecutor
from ros_helpers import NodeProcess, run_cli

from cable_calibration.cli.simulate_bag import read_truth, truth_path
from cable_calibration.intake.replay import replay
from cable_calibration.client import GeometryClient
from cable_calibration.io.published import (
    geometry_from_values,
    geometry_names,
    published_values,
    std_from_values,
    std_names,
)
from cable_calibration.io.settings import Settings
from cable_calibration.model.sensors.registration import published_frame_std
from cable_calibration.sim.accuracy import registration_error

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "eight_cable_mocap"
PARAMS = ROOT / "config" / "eight_cable_mocap.yaml"


@pytest.fixture(scope="module")
def replayed():
    return replay(BAG, Settings.from_file(PARAMS))


def test_the_bundled_mocap_recording_is_short_and_has_no_inclinometer():
    size = sum(p.stat().st_size for p in BAG.iterdir())
    assert size < 3.5e6
    text = (BAG / "metadata.yaml").read_text()
    assert "geometry_msgs/msg/PoseStamped" in text and "sensor_msgs/msg/Imu" not in text
    assert Settings.from_file(PARAMS).sensors().get("inclinometers") is None


def test_replay_recovers_the_truth_and_the_registration_with_honest_sd(replayed):
    state = replayed.calibrator.state
    counts = replayed.calibrator.extractor.summary()
    assert not any("silent" in key or "unsteady" in key for key in counts), counts
    assert state.status == "calibrated" and 0.6 < state.chi2_dof < 1.5
    truth = read_truth(truth_path(BAG))
    free = replayed.calibrator.convention.free(truth.layout)
    z = (state.geometry.to_vector() - truth.to_vector())[free] / state.std[free]
    # Without inclinometers A's z is the swivel axes' direction (model/convention.py), so the
    # base heights are estimated, pinned weakly through the axes (measured: 1.34 RMS, the largest
    # of the free parameters 3.6 sd; 1.19 and 5.2 sd when A's plane was that of a1, a3, a5).
    assert 0.6 < np.sqrt(np.mean(z**2)) < 1.5 and np.max(np.abs(z)) < 5.0
    assert registration_error(state.geometry, truth, "mocap") < 1e-3


def test_the_mocap_residual_rms_is_published_measured_from_the_window(replayed):
    """``calibration.residual_rms_mocap`` (the mocap's six rows together, metres and radians)
    is the RMS of the accepted fit's mocap residuals over its window, measured as the cables'
    is; the nominal geometry explains the readings worse. No inclinometer, no tracker: none
    of theirs."""
    state = replayed.calibrator.state
    values = published_values(state)
    for name in ("cable", "mocap"):
        rms, before = values[f"calibration.residual_rms_{name}"], values[f"calibration.nominal_residual_rms_{name}"]
        assert rms == state.residual_rms[name] and 0 < rms < before, (name, rms, before)
    assert values["calibration.residual_rms_mocap"] < 1e-3  # measured 2.0e-4 (nominal: 0.108)
    assert not any(
        name.startswith(("calibration.residual_rms_t", "calibration.nominal_residual_rms_t")) for name in values
    )


def test_a_node_publishes_the_mocap_parameters_over_dds(ros, tmp_path):
    """The params file in a real node: it subscribes to the cables and the mocap body, finds
    the dwells as replay does, calibrates, and publishes geometry.mocap_body and
    geometry.mocap_frame (x y z, quaternion x y z w) and their sd in the same layout (the
    quaternion's propagated from the rotation vector's: read back, they are the 6 the node keeps)."""
    tree = yaml.safe_load(PARAMS.read_text())["cable_calibration"]
    del tree["ros__parameters"]["state"]  # the node's own state file in tmp_path (NodeProcess)
    params = tmp_path / "mocap.yaml"
    params.write_text(yaml.safe_dump({"/**": tree}))
    name = "cc_mocap"
    node = NodeProcess(tmp_path, name, params_files=(params,))
    client = ros.client(name)
    try:
        node.wait_up(client)
        player = subprocess.run(
            run_cli("play", str(BAG), "--rate", "5", "--wait", "20"), capture_output=True, text=True, timeout=300
        )
        assert player.returncode == 0, player.stderr
        ros.diagnostics.wait(name, lambda s, _v: "no data for a while" in s.message, 30, "saying the sensors are quiet")
        client.trigger("calibrate_now")  # (refused when the last dwells add too few held-out poses)
        values = client.get(["calibration.status", "calibration.std.mocap_frame", "calibration.noise.mocap_rotation"])
        assert values["calibration.status"] == "calibrated"
        assert len(values["calibration.std.mocap_frame"]) == 7 and values["calibration.noise.mocap_rotation"] > 0
        sensors = Settings.from_file(PARAMS).sensors()
        names = list(geometry_names(sensors))
        assert "geometry.mocap_frame" in names and "geometry.mocap_body" in names
        published = client.get(names + list(std_names(sensors)))
        frame = published["geometry.mocap_frame"]
        assert len(frame) == 7 and abs(np.linalg.norm(frame[3:]) - 1) < 1e-9
        geometry = geometry_from_values(published)
        for name in ("mocap_frame", "mocap_body"):
            sd = published[f"calibration.std.{name}"]
            own = geometry.to_vector()[geometry.layout.slice(name)]
            kept = std_from_values(published, geometry)[geometry.layout.slice(name)]
            assert len(sd) == 7 and np.all(kept > 0)
            np.testing.assert_allclose(published_frame_std(own, kept), sd, rtol=1e-9)
        assert registration_error(geometry, read_truth(truth_path(BAG)), "mocap") < 1e-3
        _the_client_helper_follows(ros, node.target, geometry)
    finally:
        assert node.stop() == 0
    assert "Traceback" not in node.text()


def _the_client_helper_follows(ros, target: str, geometry) -> None:
    """The client helper (``cable_calibration.client``) of a controller of this robot: its
    geometry is the published one, mocap frames included (it asked for the paper robot's
    inclinometer parameters, which this node never declares, and never became ready)."""
    helper_node = rclpy.create_node("cc_test_mocap_client", context=ros.ctx)
    executor = SingleThreadedExecutor(context=ros.ctx)
    executor.add_node(helper_node)
    try:
        helper = GeometryClient(helper_node, target)
        deadline = time.monotonic() + 30.0
        while helper.current is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert helper.current is not None, "the client helper never read the mocap robot's geometry"
        got = helper.current
        assert got.geometry.sensors.get("mocap") is not None and got.geometry.sensors.get("inclinometers") is None
        np.testing.assert_allclose(got.geometry.to_vector(), geometry.to_vector(), rtol=0, atol=1e-12)
        assert np.all(np.isfinite(got.std[geometry.layout.slice("mocap_frame")]))
    finally:
        executor.shutdown()
        helper_node.destroy_node()
