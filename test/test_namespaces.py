"""Two robots on one graph: two nodes of the same name in two namespaces, each fed its own
recording on its own (namespaced) topics over real DDS, each calibrates its own robot.

Robot A plays the bundled recording; robot B a simulated one of the same design whose
inclinometer 1 has a zero bias of 3 mrad (robot A's has none). Each node must hear only its
own topics and recover its own robot's truth, bias included."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from helpers import wait_until
from ros_helpers import BAG, CONFIG, NodeProcess, run_cli

from cable_calibration.cli.simulate_bag import read_truth, truth_path
from cable_calibration.model.sensors.inclinometers import errors_of, with_errors
from cable_calibration.io.published import GEOMETRY_NAMES, STD_NAMES, geometry_from_values
from cable_calibration.io.settings import Settings

NAME = "cable_calibration"  # both nodes: the default name, told apart by their namespaces
BIAS_B = 0.003  # rad, robot B's inclinometer 1


@pytest.fixture(scope="module")
def robot_b_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("robot_b") / "robot_b"
    run = subprocess.run(
        run_cli("simulate", "--out", str(out), "--poses", "40", "--seed", "11", "--tilt-bias", str(BIAS_B), "0.0"),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    return out


def _count(values: dict, key: str) -> int:
    return int(values.get(key, 0))


def test_two_namespaced_robots_calibrate_each_its_own(ros, tmp_path, robot_b_bag):
    bags = {"/cc_robot_a": BAG, "/cc_robot_b": robot_b_bag}
    nodes = {ns: NodeProcess(tmp_path, NAME, namespace=ns) for ns in bags}
    players = []
    try:
        for node in nodes.values():
            node.wait_up(ros.client(node.target))
        # Both recordings at once, each into its robot's namespace.
        players = [
            subprocess.Popen(
                run_cli("play", str(bag), "--rate", "5", "--wait", "20", "--namespace", ns),
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            for ns, bag in bags.items()
        ]
        for player in players:
            out, err = player.communicate(timeout=300)
            assert player.returncode == 0, err
        results = {}
        for ns, node in nodes.items():
            _, values = ros.diagnostics.wait(
                node.target, lambda s, _v: "no data for a while" in s.message, 30, "saying its sensors are quiet"
            )
            # Each heard its own topics only: counted under their namespaced names.
            assert all(
                _count(values, f"received {ns}/{t}") > 1000
                for t in ("joint_states", "inclinometer_1/imu", "inclinometer_2/imu")
            ), values
            assert not any(k.startswith("received /joint_states") for k in values), values
            client = ros.client(node.target)
            # The last dwell in too (replay identifies once more at the end of a bag); the
            # estimate of the schedule may stay, as in replay.
            ok, message = client.trigger("calibrate_now")
            assert message.startswith(("accepted", "rejected")), f"{ns}: {message}"
            assert client.get(["calibration.status"])["calibration.status"] == "calibrated", f"{ns}: {message}"
            std = client.get(list(STD_NAMES))
            results[ns] = (
                geometry_from_values(client.get(list(GEOMETRY_NAMES))),
                geometry_from_values(std, prefix="calibration.std."),
            )
    finally:
        for player in players:
            if player.poll() is None:
                player.kill()
                player.wait(timeout=30)
        codes = {ns: node.stop() for ns, node in nodes.items()}
    assert codes == {ns: 0 for ns in bags}
    free = Settings.from_file(CONFIG).convention().free_indices
    biases = {"/cc_robot_a": (0.0, 0.0), "/cc_robot_b": (BIAS_B, 0.0)}
    for ns, bag in bags.items():
        estimate, std = (g.to_vector()[free] for g in results[ns])
        want = with_errors(read_truth(truth_path(bag)), bias=biases[ns]).to_vector()[
            free
        ]  # the sensors' errors are the plan's
        z = (estimate - want) / std
        assert np.max(np.abs(z)) < 4.5, (ns, z)  # its own robot, within a few standard deviations
    # ... so the robots differ where they do: only B's inclinometer 1 has a bias.
    assert abs(errors_of(results["/cc_robot_a"][0]).bias[0]) < 3e-4
    assert errors_of(results["/cc_robot_b"][0]).bias[0] == pytest.approx(BIAS_B, abs=3e-4)
    assert wait_until(lambda: all((tmp_path / f"cc_robot_{k}_{NAME}.state.json").exists() for k in "ab"), 10)
