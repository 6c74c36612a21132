"""Benchmark: the closed loop, the platform's true position error at the task's targets.

For each bundled robot it runs ``cable-calibration closed-loop`` (the simulated robot, the
calibration node and the reference controller over DDS, faster than real time, a 4 mm slip
of anchor 5 along x at 55 % of the run) and reads back its ``errors.json`` and
``loop.json``. It prints the median true error per minute of simulated time, then: before
calibration (the nominal geometry), with the first accepted geometry, at steady state (the
last 20 targets before the change), the largest error after the change, the recovery (rest
poses and seconds from the change to the first of 3 targets within 2x of the steady
state; target: under 20 rest poses) and the geometry switches found inside a move (target:
none). From the node's log (wall clock): the course after the change (found, an identification
it made stale abandoned or not, each identification after it with its wall time, resolved),
where the recovery's rest poses went (bench/recovery_split.py), and the load of the machine
(the 1-minute load average at the end of the run: the machine may be shared).

The replay accuracy of the same robot and noise, measured in the same run: the bundled
recording of the robot (same truth, the same params file's sensor noise) is replayed
(``cable-calibration replay``) and the platform's true error computed at the same task
targets with the replayed geometry, the same way the simulated robot places the platform
(the controller's inverse kinematics on that geometry, the true robot's rest under those
readings: sim/driven_robot). Target: steady state within 1.5x of it.

Usage: python bench/closed_loop.py [--robots paper eight_cable] [--minutes M (default 16)] [--rate 2] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: small matrices, shared machine
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from cable_calibration.cli.robots import ROBOTS  # noqa: E402
from cable_calibration.io.geometry_file import read_geometry  # noqa: E402
from cable_calibration.io.resources import share_path  # noqa: E402
from cable_calibration.io.settings import Settings  # noqa: E402
from cable_calibration.io.task_file import read_task  # noqa: E402
from cable_calibration.model.inverse_kinematics import encoder_commands  # noqa: E402
from cable_calibration.report.loop_errors import per_minute, read_errors, summarize  # noqa: E402
from cable_calibration.sim.world import World  # noqa: E402
from cable_calibration.sim.driven_robot import DrivenRobot  # noqa: E402
from recovery_split import change_course, recovery_split  # noqa: E402

SLIP = "base_shift=5:0.004,0,0"  # 4 mm, anchor 5, along x (frame A)
# Simulated minutes per robot: 16, the slip at 55 % (528 s), so that the steady state is measured
# once the node's window is full (window.size 100 rest poses: about 7 minutes of the paper robot's
# task) and not while the geometry still improves from update to update; the eight-cable robot's
# first geometry (62 parameters) also needs about 5 minutes of rest poses before the slip.
MINUTES = {"paper": 16.0, "eight_cable": 16.0}
CLI = [sys.executable, "-m", "cable_calibration.cli.main"]


def target_errors(robot: str, geometry) -> np.ndarray:
    """The true position error (m) at each target of the robot's task, the controller using
    ``geometry``: its commands put through the true robot (NaN where none hold the pose)."""
    bundled = ROBOTS[robot]
    settings = Settings.from_file(share_path(bundled.params_file))
    task = read_task(share_path(f"config/tasks/{Path(bundled.params_file).stem}.yaml"))
    truth = read_geometry(share_path(f"{bundled.bag}_truth.yaml"))
    physics, stiffness = settings.physics(), settings.stiffness()
    driven = DrivenRobot(World(truth, stiffness, physics), physics.tension_min)
    readings = encoder_commands(geometry, task.position, task.rotation, physics, stiffness).readings
    errors = np.full(len(task), np.nan)
    for k, q in enumerate(readings):
        if np.all(np.isfinite(q)):
            rest = driven.rest(q, task.position[k], task.rotation[k])
            errors[k] = np.linalg.norm(rest.position - task.position[k])
    return errors


def replay_accuracy(robot: str, tmp: Path) -> tuple[float, float]:
    """The median true error (m) at the task's targets with the geometry a replay of the
    robot's bundled recording gives, and the replay's wall time (s)."""
    bundled = ROBOTS[robot]
    result = tmp / f"{robot}_replay.yaml"
    t0 = time.perf_counter()
    cmd = [*CLI, "replay", str(share_path(bundled.bag)), "--params-file", str(share_path(bundled.params_file))]
    subprocess.run([*cmd, "--output", str(result)], check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    return float(np.nanmedian(target_errors(robot, read_geometry(result)))), wall


def closed_loop(robot: str, minutes: float, rate: float, out: Path) -> dict:
    """One closed-loop run; its targets' course and ``loop.json``."""
    change_at = round(0.55 * minutes * 60.0)
    cmd = [*CLI, "closed-loop", "--robot", robot, "--minutes", str(minutes), "--rate", str(rate)]
    cmd += ["--change", f"{SLIP}@{change_at}", "--output", str(out)]
    print("$", " ".join(cmd[2:]).replace("cable_calibration.cli.main", "cable-calibration"), flush=True)
    with open(out.with_suffix(".log"), "w") as log:
        subprocess.run(cmd, check=True, stdout=log, stderr=subprocess.STDOUT)
    targets = read_errors(out / "errors.json")
    info = json.loads((out / "loop.json").read_text())
    node_log = out / "logs" / "calibration_node.log"
    stamps = np.array([t.stamp for t in targets])
    return {
        "targets": targets,
        "summary": summarize(targets, float(change_at)),
        "info": info,
        "course": change_course(node_log),
        "split": recovery_split(node_log, out.with_suffix(".log"), stamps, float(change_at)),
        "load": os.getloadavg()[0],
    }


def report(robot: str, run: dict, replay_m: float, replay_wall: float, minutes: float, rate: float) -> None:
    mm = lambda x: f"{x * 1e3:.3g} mm" if np.isfinite(x) else "-"  # noqa: E731
    s, info = run["summary"], run["info"]
    print(f"\n{ROBOTS[robot].description}: {minutes:g} min of simulated time at {rate:g}x, {info['wall_s']} s wall")
    print(" minute  targets  median true error  geometry versions")
    for minute, n, median, versions in per_minute(run["targets"], 0.0):
        print(f" {minute:6d}  {n:7d}  {mm(median):>17}  {', '.join(map(str, versions))}")
    print(
        f"  before calibration: {mm(s.before)}; first accepted geometry (from {s.first_version_stamp:.0f} s): "
        f"{mm(s.first)}"
    )
    ratio = s.steady / replay_m
    print(
        f"  steady state: {mm(s.steady)}; replay of the bundled recording ({replay_wall:.0f} s): {mm(replay_m)} "
        f"at the same targets: {ratio:.2f}x (target <= 1.5x)"
    )
    recovery = f"{s.recovery_targets} rest poses, {s.recovery_s:.0f} s" if s.recovery_targets > 0 else "not recovered"
    print(
        f"  after the 4 mm slip at {info['change_stamp']:g} s: up to {mm(s.after_change)}; recovered in {recovery} "
        f"(target < 20 rest poses)"
    )
    intake = info["intake"]
    print(
        f"  geometry switches inside a move: {info['switches_in_moves']} (target 0); sensor messages received "
        f"{intake['received']} of {intake['published']}, rejected {intake['rejected']}"
    )
    course, split = run["course"], run["split"]
    abandoned = sum("identification abandoned" in text for _, text in course)
    print(f"  the node's log after the change (wall s since found; {abandoned} identification(s) abandoned):")
    for stamp, text in course:
        print(f"    {stamp - course[0][0]:7.1f}  {text[:160]}")
    if split is not None:
        print(f"  the recovery's rest poses: {split.describe()}")
    print(f"  load average (1 min) at the end of the run: {run['load']:.1f} on {os.cpu_count()} cores")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", nargs="+", choices=sorted(ROBOTS), default=["paper", "eight_cable"])
    parser.add_argument("--minutes", type=float, help="simulated minutes (default: 16, both robots)")
    parser.add_argument("--rate", type=float, default=2.0)
    parser.add_argument("--keep", type=Path, help="keep each run's output and the nodes' logs in this folder")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        tmp = args.keep or Path(scratch)
        tmp.mkdir(parents=True, exist_ok=True)
        for robot in args.robots:
            replay_m, replay_wall = replay_accuracy(robot, tmp)
            minutes = args.minutes or MINUTES[robot]
            run = closed_loop(robot, minutes, args.rate, tmp / robot)
            report(robot, run, replay_m, replay_wall, minutes, args.rate)


if __name__ == "__main__":
    main()
