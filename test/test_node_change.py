"""The node follows a robot that changes, live over DDS: a recording in which cable 2's
encoder offset jumps by 3 mm after rest pose 42 (simulated at the sample level: the cables
read the changed robot from the move into that pose on) is played into a node; its
parameters then say what changed and carry the changed robot's geometry."""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest
from helpers import wait_until
from ros_helpers import CONFIG, NodeProcess, run_cli
from test_node import _geometry

from cable_calibration.cli.simulate_bag import write_bag
from cable_calibration.io.settings import Settings
from cable_calibration.sim.changes import RobotChange, World
from cable_calibration.sim.recording import RecordingPlan, record

NAME = "cc_change"
AT = 42  # the first rest pose of the changed robot
JUMP = 3e-3  # m, cable 2's offset


@pytest.fixture(scope="module")
def changed_bag(tmp_path_factory, truth):
    settings = Settings.from_file(CONFIG)
    plan = RecordingPlan(
        n_poses=72, length_rate=25.0, tilt_rate=25.0, min_move=0.8, changes=(RobotChange(AT, offset_jump=((1, JUMP),)),)
    )
    recording = record(truth, settings.nominal(), np.random.default_rng(21), plan)
    path = tmp_path_factory.mktemp("change") / "changed"
    write_bag(recording, path, settings)
    return path, World(truth, plan.changes).at(plan.n_poses - 1)[0]


def test_the_node_follows_a_change_live(ros, changed_bag, tmp_path):
    bag, changed = changed_bag
    node = NodeProcess(tmp_path, NAME, params=("identification.period_s:=15.0",))
    client = ros.client(NAME)
    try:
        node.wait_up(client)
        player = subprocess.run(
            run_cli("play", str(bag), "--rate", "8", "--wait", "20"), capture_output=True, text=True, timeout=600
        )
        assert player.returncode == 0, player.stderr

        def resolved():
            values = client.get(["calibration.changes_detected", "calibration.last_change"])
            return values["calibration.changes_detected"] >= 1 and "resolved" in values["calibration.last_change"]

        assert wait_until(resolved, 120, step=1.0), f"{client.get(['calibration.last_change'])}\n{node.text()[-3000:]}"
        values = client.get(
            [
                "calibration.changes_detected",
                "calibration.last_change",
                "calibration.last_change_stamp",
                "calibration.offset_rates",
                "calibration.std.cable_offsets",
            ]
        )
        assert values["calibration.changes_detected"] == 1
        assert re.search(r"cable 2 offset \+(2\.9[5-9]|3\.0[0-5]) mm", values["calibration.last_change"]), values[
            "calibration.last_change"
        ]
        assert values["calibration.last_change_stamp"] > 0
        assert not np.any(values["calibration.offset_rates"])  # a jump, not a creep
        geometry = _geometry(client)
        sd = np.asarray(values["calibration.std.cable_offsets"])
        assert abs(geometry.offsets[1] - changed.offsets[1]) < max(4 * sd[1], 2e-4)
        # The log said it twice: found (a warning) and resolved.
        text = node.text()
        assert "change found since stamp" in text and "resolved: cable 2 offset" in text
    finally:
        node.stop()
