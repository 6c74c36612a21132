"""``cable-calibration closed-loop``: a short run end to end (its outputs' layouts), the task it
writes, and ``live --closed-loop`` reaching it."""

import json
import subprocess

import numpy as np
import pytest

from cable_calibration.cli.closed_loop import LIVE_DEFAULTS, plan_of
from cable_calibration.cli.main import build_parser
from cable_calibration.errors import ConfigError
from cable_calibration.io.params_files import read_params_file
from cable_calibration.io.settings_table import DEFAULTS
from cable_calibration.io.task_file import read_task
from ros_helpers import ROOT, run_cli


def test_a_short_run_writes_the_nodes_parameters_and_the_errors(tmp_path):
    out = tmp_path / "out"
    run = subprocess.run(
        run_cli("closed-loop", "--minutes", "1.5", "--rate", "10", "--change", "none", "--output", str(out)),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    assert "median true error" in run.stdout and "geometry switches inside a move: 0" in run.stdout
    errors = json.loads((out / "errors.json").read_text())
    assert set(errors) == {"targets"} and len(errors["targets"]) >= 10
    for target in errors["targets"]:
        assert set(target) == {"stamp", "error_m", "geometry_version"} and target["geometry_version"] == 0
    stamps = [t["stamp"] for t in errors["targets"]]
    assert stamps == sorted(stamps) and np.median([t["error_m"] for t in errors["targets"]]) > 0.01
    values = read_params_file(out / "calibration.yaml")  # ros2 param dump's layout, node /cable_calibration
    assert set(DEFAULTS) <= set(values) and "geometry.base_attachments" in values
    assert values["calibration.status"] == "nominal" and values["use_sim_time"] is True
    assert (out / "logs" / "calibration_node.log").is_file() and (out / "logs" / "cable_robot_sim.log").is_file()


def test_the_default_task_is_written_as_bundled(tmp_path):
    run = subprocess.run(
        run_cli("closed-loop", "--write-task", str(tmp_path / "task.yaml")), capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    written, bundled = read_task(tmp_path / "task.yaml"), read_task(ROOT / "config" / "tasks" / "paper_robot.yaml")
    assert np.array_equal(written.position, bundled.position) and np.allclose(written.rotation, bundled.rotation)


def test_live_closed_loop_is_the_command_with_its_defaults():
    args = build_parser().parse_args(["live", "--closed-loop", "--rate", "3"])
    assert args.closed_loop and all(getattr(args, k) == v for k, v in LIVE_DEFAULTS.items())
    plan = plan_of(args)
    assert plan.rate == 3.0 and plan.robot == "paper" and plan.changes == ("base_shift=5:0.004,0,0@264",)
    assert plan.change_stamp == 264.0 and plan.task_file.name == "paper_robot.yaml"


def test_a_malformed_change_is_refused():
    args = build_parser().parse_args(["closed-loop", "--change", "base_shift=5"])
    with pytest.raises(ConfigError, match="expected KIND=VALUES"):
        plan_of(args)
