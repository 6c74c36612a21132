"""``cable-calibration closed-loop`` (and ``live --closed-loop``, what ``make demo`` runs):
the simulated robot, the calibration node and the reference controller, the loop closed.

The calibration node and the simulated robot (:mod:`~cable_calibration.ros.sim_robot`, its
true geometry the ``--truth`` file) run in processes of their own; the controller
(:mod:`~cable_calibration.ros.ik_controller`, working the task from the nominal geometry the
node publishes at first) and the evaluator (:mod:`~cable_calibration.ros.loop_evaluator`)
in this one, on simulated time. It prints, minute by minute of simulated time, the
platform's true position error at the targets reached and the geometry versions used, the
geometries taken into use and the change of the robot; then the course (before calibration,
with the first accepted geometry, at steady state, after the change, the recovery), the
geometry switches found inside a move (none: the controller switches at rest) and what the
node took in. ``--output DIR`` writes ``DIR/calibration.yaml`` (the node's parameters at the
end, ``ros2 param dump``'s layout), ``DIR/errors.json``, ``DIR/loop.json`` (the run's plan and
its figures: switches inside moves, intake, wall time) and the nodes' logs in ``DIR/logs``; ``--report DIR`` the node's
calibration report (``~/save``) and the loop's page beside it (``DIR/closed_loop.html``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import CalibrationError, ConfigError
from ..io.atomic import atomic_write
from ..io.resources import share_path
from ..io.settings import Settings
from ..io.task_file import Task, write_task
from ..report.loop_errors import LoopSummary, per_minute, summarize
from ..sim.change_spec import parse_change
from .robots import ROBOTS, robot_setup

DEFAULT_MINUTES = 8.0
DEFAULT_RATE = 5.0
DEFAULT_SLIP = "base_shift=5:0.004,0,0"  # a 4 mm slip of anchor 5 along x
STALL_S = 60.0  # s of wall time without simulated time moving on: the run is given up
ROW_DELAY_S = 10.0  # s of simulated time: a minute's row waits this long for its last targets' dwells
SETTLE_S = 15.0  # s of wall time the final intake waits for the counts to stop moving
TASK_TARGETS, TASK_MARGIN = 40, 5.0  # the bundled tasks: targets, tension margin over robot.tension_min
# What ``live --closed-loop`` runs: the closed-loop command with these defaults (live's --robot,
# --params-file, --rate and --report are its own: the same names, the same meaning).
LIVE_DEFAULTS = {"truth": None, "task": None, "minutes": DEFAULT_MINUTES, "change": None, "output": None}


@dataclass(frozen=True)
class LoopPlan:
    """What a closed loop runs: files, ``minutes`` of simulated time, ``rate`` times real
    time, the ``changes`` of the robot (change specs), the ``change_stamp`` (s) the evaluation
    splits at (the first timed change), and where the outputs go."""

    robot: str
    params_file: Path
    truth_file: Path
    task_file: Path
    minutes: float
    rate: float
    changes: tuple[str, ...]
    change_stamp: float | None
    output: Path | None
    report: Path | None


def plan_of(args) -> LoopPlan:
    """The plan of the command's options (ConfigError for a malformed change)."""
    bundled = ROBOTS[args.robot]
    params = Path(args.params_file) if args.params_file else share_path(bundled.params_file)
    truth = Path(args.truth) if args.truth else share_path(f"{bundled.bag}_truth.yaml")
    task = Path(args.task) if args.task else share_path(f"config/tasks/{Path(bundled.params_file).stem}.yaml")
    minutes = float(args.minutes)
    if args.change == ["none"]:
        changes = ()
    else:
        changes = tuple(args.change or [f"{DEFAULT_SLIP}@{round(0.55 * minutes * 60.0)}"])
    try:
        timed = [parse_change(c).at for c in changes]
    except CalibrationError as err:
        raise ConfigError(str(err)) from err
    stamp = min((t for t in timed if t is not None), default=None)
    output = Path(args.output) if getattr(args, "output", None) else None
    report = Path(args.report) if getattr(args, "report", None) else None
    return LoopPlan(args.robot, params, truth, task, minutes, float(args.rate), changes, stamp, output, report)


def plan_task(robot: str, settings: Settings, n: int = TASK_TARGETS, seed: int = 1) -> Task:
    """A task for a bundled robot: targets feasible with a tension margin on the nominal
    geometry, chosen D-optimally (a task the calibration learns from), in that order, kept
    where the true robot holds them (a task a working robot can do)."""
    from ..sim.simulation import select_feasible_poses

    truth, _, workspace = robot_setup(robot, settings)
    nominal, physics = settings.nominal(), settings.physics()
    margin = replace(physics, tension_min=TASK_MARGIN * physics.tension_min)
    rng = np.random.default_rng(seed)
    position, rotation = select_feasible_poses(
        nominal, nominal, 10 * n, 2 * n, rng, workspace=workspace, physics=margin, noise=settings.noise()
    )
    held, _ = physics.tensions(truth, position, rotation)
    position, rotation = position[held][:n], rotation[held][:n]
    return Task(position, rotation, np.full(len(position), 2.0), settings["markers.frame_id"], True)


# --- processes ---------------------------------------------------------------------------
def _start(module: str, ros_args: list[str], log: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", module, "--ros-args", *ros_args]
    print(f"starting {module.rsplit('.', 1)[-1]} (log {log})", flush=True)
    return subprocess.Popen(cmd, stdout=open(log, "w"), stderr=subprocess.STDOUT, env=dict(os.environ))


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()


def _processes(plan: LoopPlan, tmp: Path, logs: Path) -> list[subprocess.Popen]:
    """The calibration node and the simulated robot, each in a process of its own (state
    files in ``tmp``, logs in ``logs``)."""
    node_args = ["--params-file", str(plan.params_file), "-p", f"state.file:={tmp / 'state.json'}"]
    node_args += ["-p", "use_sim_time:=true"]
    if plan.report is not None:
        node_args += ["-p", f"state.report_dir:={plan.report}", "-p", f"state.params_file:={tmp / 'saved.yaml'}"]
    changes = ", ".join(f'"{c}"' for c in plan.changes) if plan.changes else '""'
    sim_args = ["-p", f"robot_params_file:={plan.params_file}", "-p", f"truth_file:={plan.truth_file}"]
    sim_args += ["-p", f"rate:={plan.rate}", "-p", f"changes:=[{changes}]"]
    return [
        _start("cable_calibration.ros.node", node_args, logs / "calibration_node.log"),
        _start("cable_calibration.ros.sim_robot", sim_args, logs / "cable_robot_sim.log"),
    ]


# --- the run -----------------------------------------------------------------------------
def _fmt(error_m: float) -> str:
    """An error in millimetres, three significant digits."""
    return "-" if not np.isfinite(error_m) else f"{error_m * 1e3:.3g} mm"


class _Run:
    """The controller and the evaluator in this process, spun until the end of the run."""

    def __init__(self, plan: LoopPlan, context):
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter

        from ..ros.ik_controller import PARAMETERS, IKController
        from ..ros.loop_evaluator import LoopEvaluator

        self.plan = plan
        self.started = time.monotonic()
        self.events: list[str] = []
        overrides = [
            Parameter("use_sim_time", value=True),
            Parameter("task_file", value=str(plan.task_file)),
        ]
        self.evaluator = LoopEvaluator(PARAMETERS["command_topic"][0], context=context)
        self.controller = IKController(
            on_reached=self.evaluator.reached, on_switch=self._switched, context=context, parameter_overrides=overrides
        )
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.controller)
        self.executor.add_node(self.evaluator)

    def _switched(self, version: int, stamp: float) -> None:
        self.events.append(f"{stamp:7.1f} s: the controller takes geometry {version} into use (at rest)")

    def now(self) -> float:
        return self.controller.get_clock().now().nanoseconds * 1e-9

    def spin(self, processes: list[subprocess.Popen]) -> None:
        """Until ``minutes`` of simulated time; a row per minute once its targets are in."""
        end, printed = self.plan.minutes * 60.0, 0
        moved, last = time.monotonic(), self.now()
        print("\n minute  targets  median true error  geometry versions", flush=True)
        while self.now() < end:
            self.executor.spin_once(timeout_sec=0.05)
            if any(p.poll() is not None for p in processes):
                raise CalibrationError("a node of the loop ended early (see its log)")
            if self.now() > last:
                moved, last = time.monotonic(), self.now()
            elif time.monotonic() - moved > STALL_S:
                raise CalibrationError(f"simulated time stood still for {STALL_S:g} s")
            printed = self._print_minutes(printed, int((self.now() - ROW_DELAY_S) // 60.0))
        self._print_minutes(printed, int(np.ceil(end / 60.0)))

    def _print_minutes(self, printed: int, upto: int) -> int:
        """The events since the last call, and the rows of minutes ``printed`` .. ``upto - 1``."""
        for event in self.events:
            print(f"         {event}", flush=True)
        self.events.clear()
        for minute, n, median, versions in per_minute(self.evaluator.targets, 0.0):
            if printed <= minute < upto:
                print(f" {minute:6d}  {n:7d}  {_fmt(median):>17}  {', '.join(map(str, versions))}", flush=True)
        return max(printed, upto)

    def final_intake(self, calibration_node: str, timeout: float = SETTLE_S) -> tuple[dict, bool]:
        """The node's intake once final: the simulated robot's sensors stopped, then spun until the
        node's count of messages received stays the same over two of its diagnostics (the counts
        of each side, taken at their own times while messages flow, are seconds apart). Returns the
        intake and whether it settled within ``timeout`` s of wall time."""
        future, deadline = self.evaluator.stop_sensors(), time.monotonic() + timeout
        while future is not None and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
            if future.done() and self.evaluator.intake_settled(calibration_node):
                return self.evaluator.intake(calibration_node), True
        return self.evaluator.intake(calibration_node), False

    def close(self) -> None:
        self.executor.shutdown()
        self.controller.destroy_node()
        self.evaluator.destroy_node()


def _node_parameters(client) -> dict:
    """Every parameter of the calibration node now (its settings and what it publishes)."""
    future = client.params.list_parameters()
    client.executor.spin_until_future_complete(future, timeout_sec=10.0)
    if not future.done() or future.result() is None:
        raise CalibrationError("the calibration node did not list its parameters")
    names = sorted(future.result().result.names)
    return client.get(names, timeout=10.0)


def _print_summary(summary: LoopSummary, plan: LoopPlan, switches_in_moves: int, targets: int) -> None:
    print(f"\n{targets} targets reached in {plan.minutes:g} minutes of simulated time at {plan.rate:g}x:")
    print(f"  before calibration (the nominal geometry): median true error {_fmt(summary.before)}")
    print(f"  with the first accepted geometry (from {summary.first_version_stamp:.0f} s): {_fmt(summary.first)}")
    print(f"  steady state (the last 20 targets before the change, or the end): {_fmt(summary.steady)}")
    if plan.change_stamp is not None:
        recovery = (
            f"back within 2x of the steady state after {summary.recovery_targets} targets ({summary.recovery_s:.0f} s)"
            if summary.recovery_targets > 0
            else "not back within 2x of the steady state by the end"
        )
        print(f"  after the change at {plan.change_stamp:g} s: up to {_fmt(summary.after_change)}; {recovery}")
    print(f"  geometry switches inside a move: {switches_in_moves}")


def closed_loop(args) -> int:
    """The command (see the module docstring)."""
    import rclpy

    from ..ros.client import NodeClient

    plan = plan_of(args)
    print(
        f"closed loop on {ROBOTS[plan.robot].description}: {plan.minutes:g} min of simulated time at {plan.rate:g}x; "
        f"task {plan.task_file}; truth {plan.truth_file}; changes: {', '.join(plan.changes) or 'none'}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        logs = plan.output / "logs" if plan.output is not None else Path(tmp)  # kept with the outputs
        logs.mkdir(parents=True, exist_ok=True)
        processes = _processes(plan, Path(tmp), logs)
        context = rclpy.context.Context()
        rclpy.init(context=context)
        run = client = None
        try:
            client = NodeClient(context=context)
            client.wait_for_node(timeout=60.0)
            run = _Run(plan, context)
            run.spin(processes)
            _finish(plan, run, client)
        finally:
            if run is not None:
                run.close()
            if client is not None:
                client.close()
            rclpy.try_shutdown(context=context)
            for proc in reversed(processes):
                _stop(proc)
    return 0


def _finish(plan: LoopPlan, run: _Run, client) -> None:
    """The summary, the node's intake, and the outputs."""
    from ..io.params_files import write_params_file
    from ..report.loop_errors import write_errors

    targets = run.evaluator.targets
    summary = summarize(targets, plan.change_stamp)
    _print_summary(summary, plan, run.evaluator.switches_in_moves(), len(targets))
    intake, final = run.final_intake(client.target)
    print(
        f"the node received {intake['received']} of the {intake['published']} sensor messages published"
        f"{'' if final else ' (counts taken while messages still flowed: not comparable)'}, "
        f"rejected {intake['rejected']}; dwells found {intake['dwells_found']}, kept {intake['dwells_kept']}"
    )
    values = _node_parameters(client)
    print(
        f"the node: {values['calibration.status']}, {values['calibration.updates']} updates, "
        f"{values['calibration.changes_detected']} change(s) found; last: {values['calibration.message']}"
    )
    if plan.output is not None:
        header = "cable-calibration closed-loop: the calibration node's parameters at the end"
        write_params_file(plan.output / "calibration.yaml", values, header=header)
        write_errors(plan.output / "errors.json", targets)
        run_info = {
            "robot": plan.robot,
            "minutes": plan.minutes,
            "rate": plan.rate,
            "changes": list(plan.changes),
            "change_stamp": plan.change_stamp,
            "switches_in_moves": run.evaluator.switches_in_moves(),
            "intake": intake,
            "wall_s": round(time.monotonic() - run.started, 1),
        }
        atomic_write(plan.output / "loop.json", json.dumps(run_info, indent=1) + "\n")
        print(
            f"wrote {plan.output / 'calibration.yaml'}, {plan.output / 'errors.json'} and {plan.output / 'loop.json'}"
        )
    if plan.report is not None:
        from ..report.loop_page import write_loop_page

        ok, message = client.trigger("save")
        print(f"~/save: {message}")
        page = write_loop_page(plan.report, targets, summary, plan.change_stamp, ROBOTS[plan.robot].description)
        print(f"the loop's page: {page} (the calibration report: {plan.report / 'index.html'})")


def write_default_task(args) -> int:
    """``--write-task FILE``: the bundled robot's task (:func:`plan_task`) written to FILE."""
    settings = Settings.from_file(args.params_file or share_path(ROBOTS[args.robot].params_file))
    task = plan_task(args.robot, settings)
    header = (
        f"The task of {ROBOTS[args.robot].description} for cable_ik_controller: {len(task)} targets,\n"
        f"written by cable-calibration closed-loop --robot {args.robot} --write-task FILE (cli/closed_loop.plan_task)."
    )
    write_task(args.write_task, task, header=header)
    print(f"wrote {args.write_task}: {len(task)} targets")
    return 0


def add_closed_loop(sub) -> None:
    """The ``closed-loop`` command's parser."""
    cmd = sub.add_parser(
        "closed-loop", help="the simulated robot, the calibration node and the controller, the loop closed"
    )
    cmd.add_argument("--robot", choices=sorted(ROBOTS), default="paper", help="bundled robot simulated (default paper)")
    cmd.add_argument("--params-file", help="the robot's params file, its nominal geometry (default: the bundled one)")
    cmd.add_argument("--truth", help="params file whose geometry.* is the true robot (default: the bundled truth)")
    cmd.add_argument("--task", help="task file of target poses (default: config/tasks/<robot>.yaml)")
    cmd.add_argument("--minutes", type=float, default=DEFAULT_MINUTES, help="simulated time, minutes (default 8)")
    cmd.add_argument("--rate", type=float, default=DEFAULT_RATE, help="times real time (default 5)")
    cmd.add_argument(
        "--change",
        action="append",
        metavar="SPEC",
        help=f"a change of the robot, KIND=VALUES[@T] (repeatable; 'none': no change; default {DEFAULT_SLIP}@T, "
        "T 55 %% of the run)",
    )
    cmd.add_argument("--output", metavar="DIR", help="write DIR/calibration.yaml and DIR/errors.json")
    cmd.add_argument("--report", metavar="DIR", help="write the calibration report and the loop's page into DIR")
    cmd.add_argument("--write-task", metavar="FILE", help="write the robot's default task to FILE and exit")
    cmd.set_defaults(func=lambda args: write_default_task(args) if args.write_task else closed_loop(args))


def add_live_closed_loop(live) -> None:
    """``live --closed-loop``: the main job with the loop closed (:data:`LIVE_DEFAULTS`)."""
    live.add_argument(
        "--closed-loop", action="store_true", help="close the loop: the closed-loop command with its defaults"
    )
    live.set_defaults(**LIVE_DEFAULTS)
