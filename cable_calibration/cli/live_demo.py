"""The main job: the node in one process, the bundled bag played into it over DDS from
another, and what the node publishes read back through its parameter services."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path


from ..errors import CalibrationError
from ..model.geometry import Geometry
from ..io.published import geometry_from_values, geometry_names, std_from_values, std_names
from ..io.settings import Settings
from .robots import ROBOTS
from .report import geometry_table
from ..io.resources import share_path

FIGURES = (  # and the standard deviations of the robot's sensors' parameters (std_names)
    "calibration.status",
    "calibration.poses_used",
    "calibration.chi2_dof",
    "calibration.condition_number",
    "calibration.residual_rms_cable",
    "calibration.residual_rms_tilt",
    "calibration.nominal_residual_rms_cable",
    "calibration.nominal_residual_rms_tilt",
    "calibration.message",
)


def _report(saved: tuple[bool, str], out_dir: str, params_file: Path, bag: Path) -> Path:
    """The report of what the node saved (``~/save``'s answer: its params file)."""
    from dataclasses import replace

    from ..report import read_result, write_report

    ok, path = saved
    if not ok:
        raise CalibrationError(f"the node's ~/save failed: {path}")
    result = replace(read_result(path), source="what the node's ~/save wrote")
    return write_report(result, out_dir, Settings.from_file(params_file), bag=bag)


def live_demo(args) -> int:
    robot = ROBOTS[getattr(args, "robot", "paper")]
    bag = Path(args.bag) if args.bag else share_path(robot.bag)
    params_file = Path(args.params_file) if args.params_file else share_path(robot.params_file)
    sensors = Settings.from_file(params_file).sensors()
    with tempfile.TemporaryDirectory() as tmp:
        node = _start_node(params_file, Path(tmp) / "state.json")  # the state file holds JSON
        before, after, saved = _play_into(node, bag, args.rate, sensors, save=bool(args.report))
        if args.report:
            page = _report(saved, args.report, params_file, bag)
    _print_published(before, after, sensors)
    if args.report:
        print(f"\ncalibration report (the node's ~/save, the bag replayed for the residuals and decisions): {page}")
    if after["calibration.status"] != "calibrated":
        raise CalibrationError(f"the node did not calibrate: {after['calibration.message']}")
    return 0


def _start_node(params_file: Path, state: Path) -> subprocess.Popen:
    """The node, started in a process of its own with ``params_file`` and its state file at ``state``."""
    node_cmd = [
        sys.executable,
        "-m",
        "cable_calibration.ros.node",
        "--ros-args",
        "--params-file",
        str(params_file),
        "-p",
        f"state.file:={state}",
    ]
    print(f"starting the node: {' '.join(node_cmd[1:])}", flush=True)
    return subprocess.Popen(node_cmd, env=dict(os.environ))


def _play_into(
    node: subprocess.Popen, bag: Path, rate: float, sensors, save: bool
) -> tuple[dict, dict, tuple[bool, str]]:
    """Play ``bag`` into the running ``node`` (of a robot measured by ``sensors``) at ``rate``
    times its speed, ask for one last
    identification once the node has seen the sensors fall quiet, and stop the node. Returns
    what the node published before (its geometry) and after (geometry and figures), and, with
    ``save``, the answer of its ``~/save`` (else ``(False, "")``)."""
    import rclpy

    from ..ros.client import NodeClient

    rclpy.init()
    client = NodeClient()
    try:
        client.wait_for_node(timeout=60.0)
        names = list(geometry_names(sensors))
        before = client.get(names)
        print(f"playing {bag} into it at {rate:g}x over DDS ...", flush=True)
        play_cmd = [
            sys.executable,
            "-m",
            "cable_calibration.cli.main",
            "play",
            str(bag),
            "--rate",
            str(rate),
            "--wait",
            "20",
        ]
        t0 = time.monotonic()
        subprocess.run(play_cmd, env=dict(os.environ), check=True)
        # Once the sensors have been quiet for diagnostics.silent_after_s the node finishes
        # the last dwell; then one more identification takes it in.
        quiet = float(client.get(["diagnostics.silent_after_s"])["diagnostics.silent_after_s"])
        print(f"played in {time.monotonic() - t0:.1f} s; after {quiet + 1.5:g} s of quiet, ~/calibrate_now", flush=True)
        time.sleep(quiet + 1.5)
        _, message = client.trigger("calibrate_now")
        print(f"~/calibrate_now: {message}")
        after = client.get(names + list(FIGURES) + list(std_names(sensors)))
        saved = client.trigger("save") if save else (False, "")
    finally:
        client.close()
        rclpy.try_shutdown()
        _stop(node)
    return before, after, saved


def _stop(node: subprocess.Popen) -> None:
    """The node stopped as Ctrl-C stops it, killed if it has not ended within 20 s."""
    node.send_signal(signal.SIGINT)
    try:
        node.wait(timeout=20)
    except subprocess.TimeoutExpired:
        node.kill()


def _print_published(before: dict, after: dict, sensors) -> None:
    """The geometry the node published before and after, and its figures."""
    nominal: Geometry = geometry_from_values(before, sensors=sensors)
    current = geometry_from_values(after, sensors=sensors)
    print("\nWhat the node publishes (read over its parameter services, as `ros2 param get` does):")
    print(geometry_table(nominal, current, std_from_values(after)))
    print(
        f"\nstatus {after['calibration.status']}, {after['calibration.poses_used']} poses used, "
        f"chi2/dof {after['calibration.chi2_dof']:.3f}, condition {after['calibration.condition_number']:.3g}"
    )
    rms = [(s.rms_name, *s.reading_shown) for s in sensors.all]  # cable in um, tilt in urad
    at_nominal = {n: after[f"calibration.nominal_residual_rms_{n}"] for n, _, _ in rms}
    words = ", ".join(
        f"{n} {at_nominal[n] * k:.3g} -> {after[f'calibration.residual_rms_{n}'] * k:.3g} {u}" for n, k, u in rms
    )
    print(f"residual RMS over the window, nominal -> calibrated: {words}")
