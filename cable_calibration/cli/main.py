"""The ``cable-calibration`` command line. Subcommands print; the engine they call does not."""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from .plan_command import add_plan
from .replay_command import add_replay
from .robots import ROBOTS, robot_setup, with_inclinometers, with_outside, with_swivels
from .closed_loop import add_closed_loop, add_live_closed_loop
from ..sim.accuracy import pose_accuracy
from ..io.settings import Settings
from ..errors import CalibrationError, ConfigError
from ..estimation.identifiability import analyze
from ..estimation.identification import identify
from ..estimation.observability import indices, information_factors
from .report import accuracy_line, geometry_table, result_summary
from ..sim.simulation import sample_poses, simulate_calibration


def _params_file(args) -> str | None:
    """The params file asked for, or the bundled one of the robot asked for."""
    if args.params_file or args.robot == "paper":
        return args.params_file
    from ..io.resources import share_path

    return str(share_path(ROBOTS[args.robot].params_file))


def _demo(args: argparse.Namespace) -> int:
    settings = Settings.from_file(_params_file(args))
    nominal = settings.nominal()
    convention = settings.convention()
    truth, world, workspace = robot_setup(args.robot, settings)
    rng = np.random.default_rng(args.seed)
    physics, noise = settings.physics(), settings.noise()
    free = convention.free(nominal.layout)
    print(f"Simulating {ROBOTS[args.robot].description}; frame: {convention.describe()}")
    data = simulate_calibration(
        truth,
        nominal,
        args.candidates,
        args.poses,
        rng,
        workspace=workspace,
        physics=physics,
        noise=noise,
        free_indices=free,
        world=world,
    )
    sig = data.observations.sigmas
    factors = information_factors(nominal, data.position, data.rotation, sig, data.observations.stretch)
    idx = indices(factors[:, :, free])
    print(
        f"{args.poses} of {args.candidates} feasible poses selected (D-optimal): condition {idx.condition:.3g}, "
        f"largest Cramer-Rao std {idx.max_std * 1e3:.3f} mm"
    )
    identifiability = analyze(nominal, factors, convention=convention).summary()
    print("Identifiability at the nominal geometry:\n  " + identifiability.replace("\n", "\n  "))
    t0 = time.perf_counter()
    result = identify(
        data.observations,
        nominal,
        convention=convention,
        home=workspace.home(nominal),
        options=settings.identification_options(),
    )
    elapsed = time.perf_counter() - t0
    print(f"\nIdentification from the nominal geometry: {result_summary(result)}; {elapsed:.3f} s\n")
    print(geometry_table(nominal, result.geometry, result.std, truth))
    test_p, test_r = sample_poses(truth, args.test_poses, rng, workspace, physics)
    print(f"\nPose accuracy on {args.test_poses} other poses (direct kinematics from the true encoder readings):")
    print(accuracy_line("nominal", pose_accuracy(nominal, truth, test_p, test_r)))
    print(accuracy_line("calibrated", pose_accuracy(result.geometry, truth, test_p, test_r)))
    return 0 if result.success else 1


def _report(args: argparse.Namespace) -> int:
    from ..report import write_report

    settings = Settings.from_file(args.params_file)
    page = write_report(args.result, args.out, settings, bag=args.bag)
    print(f"report written: {page}")
    return 0


def _simulate(args: argparse.Namespace) -> int:
    from ..sim.recording import record
    from .simulate_bag import write_bag

    settings = with_swivels(with_inclinometers(Settings.from_file(_params_file(args)), args.inclinometers), args.swivel)
    try:
        settings = with_outside(settings, args.tracker, args.mocap)
    except ConfigError as err:
        print(f"cable-calibration simulate: error: {err}", file=sys.stderr)
        return 2
    truth, world, workspace = robot_setup(args.robot, settings)
    for name in ("wild_stamp_rate", "garbage_rate"):
        if not 0.0 <= getattr(args, name) <= 1.0:
            print(f"cable-calibration simulate: error: --{name.replace('_', '-')} must be in [0, 1]", file=sys.stderr)
            return 2
    try:
        plan = _recording_plan(args)
    except ValueError as err:
        print(f"cable-calibration simulate: error: {err}", file=sys.stderr)
        return 2
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    rec = record(
        truth,
        settings.nominal(),
        rng,
        plan,
        workspace=workspace,
        physics=settings.physics(),
        noise=settings.noise(),
        world=world,
        tension_noise=args.tension_noise,
    )
    info = {
        "seed": args.seed,
        "plan": {k: getattr(plan, k) for k in plan.__dataclass_fields__},
        "bag": {"wild_stamp_rate": args.wild_stamp_rate, "garbage_rate": args.garbage_rate},
    }
    # The bag's glitches draw from the same generator, after the recording: the recording is
    # the same with them or without.
    truth_file = write_bag(
        rec, args.out, settings, info, wild_stamp_rate=args.wild_stamp_rate, garbage_rate=args.garbage_rate, rng=rng
    )
    print(
        f"wrote {args.out}: {rec.duration:.1f} s, {len(rec.dwells)} dwells, {len(rec.length_times)} cable samples, "
        f"{sum(len(t) for t in rec.tilt_times)} inclinometer samples ({time.perf_counter() - t0:.1f} s); "
        f"truth in {truth_file}"
    )
    return 0


def _recording_plan(args: argparse.Namespace):
    """The :class:`~..sim.recording.RecordingPlan` of ``simulate``'s options (ValueError when one is out of range)."""
    from ..sim.recording import RecordingPlan

    return RecordingPlan(
        n_poses=args.poses,
        candidates=max(args.poses, args.candidates),
        dwell=args.dwell,
        length_rate=args.length_rate,
        tilt_rate=args.tilt_rate,
        outside_rate=args.outside_rate,
        outlier_rate=args.outliers,
        dropouts=args.dropouts,
        tilt_noise_tau=args.tilt_noise_tau,
        cable_resolution=args.cable_resolution,
        tilt_bias=tuple(args.tilt_bias),
        tilt_scale=tuple(args.tilt_scale),
    )


def _play(args: argparse.Namespace) -> int:
    from ..ros.player import play

    n = play(args.bag, rate=args.rate, loop=args.loop, wait=args.wait, topics=args.topics, namespace=args.namespace)
    print(f"played {n} messages from {args.bag}")
    return 0


def _call(args: argparse.Namespace) -> int:
    import rclpy

    from ..ros.client import NodeClient

    rclpy.init()
    client = NodeClient(target=args.node)
    ok = True
    try:
        for _ in range(args.repeat):
            success, message = client.trigger(args.service)
            print(f"{args.service}: {message}", flush=True)
            ok = ok and success
    finally:
        client.close()
        rclpy.try_shutdown()
    return 0 if ok or args.repeat > 1 else 1


def _live(args: argparse.Namespace) -> int:
    if args.closed_loop:  # the main job with the loop closed (cli/closed_loop.py)
        from .closed_loop import closed_loop

        return closed_loop(args)
    from .live_demo import live_demo

    return live_demo(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cable-calibration", description="Calibration of cable-driven parallel robots (6 or more cables)."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for add_command in (_add_demo, add_replay, _add_report, _add_simulate, add_plan, _add_play, _add_call, _add_live):
        add_command(sub)
    add_closed_loop(sub)
    return parser


def _add_bundled_robot(command: argparse.ArgumentParser) -> None:
    """``--robot`` and ``--params-file`` of the commands that simulate a bundled robot."""
    command.add_argument(
        "--robot", choices=sorted(ROBOTS), default="paper", help="bundled robot simulated (default paper)"
    )
    command.add_argument("--params-file", help="ROS params file (default: the robot's bundled one)")


def _add_demo(sub) -> None:
    demo = sub.add_parser("demo", help="calibrate the paper's simulated robot from its nominal geometry")
    _add_bundled_robot(demo)
    demo.add_argument("--poses", type=int, default=100, help="poses used for identification (default 100)")
    demo.add_argument(
        "--candidates", type=int, default=400, help="feasible candidate poses to select from (default 400)"
    )
    demo.add_argument("--test-poses", type=int, default=200, help="poses for the accuracy check (default 200)")
    demo.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    demo.set_defaults(func=_demo)


def _add_report(sub) -> None:
    rpt = sub.add_parser("report", help="write the calibration report of a result as a page with figures (HTML, PNG)")
    rpt.add_argument("result", help="result params file (replay --output, the node's ~/save)")
    rpt.add_argument("--bag", help="the recording the result came from: residuals, coverage, validation and decisions")
    rpt.add_argument("--params-file", help="ROS params file of the robot (default: the paper's robot)")
    rpt.add_argument("--out", required=True, help="folder to write index.html and its figures into")
    rpt.set_defaults(func=_report)


def _add_simulate(sub) -> None:
    sim = sub.add_parser("simulate", help="write a synthetic recording of the robot as a bag, with its truth")
    sim.add_argument("--out", required=True, help="bag folder to create")
    _add_bundled_robot(sim)
    sim.add_argument(
        "--tension-noise",
        type=float,
        default=0.5,
        metavar="N",
        help="force sensors' noise on the tensions (JointState effort) of robots with pulleys or "
        "elastic cables, N (default 0.5)",
    )
    sim.add_argument("--poses", type=int, default=60, help="dwell poses (default 60)")
    sim.add_argument("--candidates", type=int, default=300, help="feasible poses to choose them from (default 300)")
    sim.add_argument(
        "--inclinometers",
        type=int,
        choices=(0, 1, 2),
        default=None,
        help="inclinometers recorded (default: those the params file configures); replay the bag with a params "
        "file that configures as many",
    )
    sim.add_argument(
        "--no-inclinometers",
        dest="inclinometers",
        action="store_const",
        const=0,
        help="record the cables alone (as --inclinometers 0)",
    )
    sim.add_argument(
        "--tracker", type=float, metavar="SD", help="record a laser tracker of SD m per sample (on topics.tracker)"
    )
    sim.add_argument(
        "--mocap",
        type=float,
        nargs=2,
        metavar=("SD_M", "SD_RAD"),
        help="record motion capture of SD_M m and SD_RAD rad per sample (on topics.mocap)",
    )
    sim.add_argument(
        "--outside-rate", type=float, default=100.0, help="rate of a laser tracker and motion capture, Hz (default 100)"
    )
    sim.add_argument(
        "--swivel",
        type=float,
        default=None,
        metavar="SD",
        help="record the pulleys' swivel encoders, SD rad per sample (noise.swivel), in the cables' JointState "
        "under robot.swivel_joints (swivel_1 .. swivel_m where the params file names none); robots with pulleys",
    )
    sim.add_argument("--dwell", type=float, default=2.0, help="dwell duration, s (default 2)")
    sim.add_argument("--length-rate", type=float, default=100.0, help="JointState rate, Hz (default 100)")
    sim.add_argument("--tilt-rate", type=float, default=100.0, help="rate of each Imu, Hz (default 100)")
    sim.add_argument("--outliers", type=float, default=0.0, help="fraction of samples that are spikes (default 0)")
    sim.add_argument("--dropouts", type=int, default=0, help="spans of 3 s where one sensor is silent (default 0)")
    _add_sensor_errors(sim)
    sim.add_argument(
        "--wild-stamp-rate",
        type=float,
        default=0.0,
        metavar="F",
        help="fraction of each topic's messages whose header stamp seconds are 2^31 - 1, log time right (default 0)",
    )
    sim.add_argument(
        "--garbage-rate",
        type=float,
        default=0.0,
        metavar="F",
        help="fraction of messages written as random or truncated bytes (default 0)",
    )
    sim.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    sim.set_defaults(func=_simulate)


def _add_sensor_errors(sim: argparse.ArgumentParser) -> None:
    """The options of ``simulate`` for the sensor errors of :class:`~..sim.recording.RecordingPlan`."""
    sim.add_argument(
        "--tilt-noise-tau",
        type=float,
        default=0.0,
        metavar="S",
        help="correlation time of the inclinometers' noise (AR(1), sd noise.tilt), s (default 0: white)",
    )
    sim.add_argument(
        "--cable-resolution",
        type=float,
        default=0.0,
        metavar="M",
        help="encoder count: readings are multiples of it, noise under the count, m (default 0: none)",
    )
    sim.add_argument(
        "--tilt-bias",
        type=float,
        nargs=2,
        default=[0.0, 0.0],
        metavar=("B1", "B2"),
        help="zero bias of inclinometers 1 and 2, rad (default 0 0; negative values as -0.002, not -2e-3)",
    )
    sim.add_argument(
        "--tilt-scale",
        type=float,
        nargs=2,
        default=[0.0, 0.0],
        metavar=("S1", "S2"),
        help="scale error of inclinometers 1 and 2 (dimensionless): they read (1 + S) tilt + B (default 0 0)",
    )


def _add_play(sub) -> None:
    ply = sub.add_parser("play", help="publish a bag's messages on their topics with their original timing")
    ply.add_argument("bag", help="a .mcap file or a rosbag2 folder")
    ply.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    ply.add_argument("--loop", action="store_true", help="start over at the end, until interrupted")
    ply.add_argument("--wait", type=float, default=0.0, help="seconds to wait for subscribers first (default 0)")
    ply.add_argument("--topics", nargs="+", help="only these topics")
    ply.add_argument(
        "--namespace", default="", help="publish the topics under this namespace, e.g. /robot7 (default: as recorded)"
    )
    ply.set_defaults(func=_play)


def _add_call(sub) -> None:
    call = sub.add_parser("call", help="call a Trigger service of the node (calibrate_now, reset, save, apply, reject)")
    call.add_argument("service", choices=["calibrate_now", "reset", "save", "apply", "reject"])
    call.add_argument("--repeat", type=int, default=1, help="call it this many times in a row (default 1)")
    call.add_argument(
        "--node",
        default="cable_calibration",
        help="node name, with its namespace if any: robot7/cable_calibration (default cable_calibration)",
    )
    call.set_defaults(func=_call)


def _add_live(sub) -> None:
    live = sub.add_parser(
        "live", help="the main job: start the node, play a bag into it over DDS, print what it publishes"
    )
    live.add_argument(
        "--robot",
        choices=sorted(ROBOTS),
        default="paper",
        help="bundled robot whose recording and params file to use (default paper)",
    )
    live.add_argument("--bag", default=None, help="bag to play (default: the bundled recording of the robot)")
    live.add_argument(
        "--params-file", default=None, help="params file for the node (default: the robot's, config/<robot>.yaml)"
    )
    live.add_argument("--rate", type=float, default=5.0, help="playback speed factor (default 5)")
    live.add_argument(
        "--report", metavar="DIR", help="also write the calibration report of what the node saved into DIR"
    )
    add_live_closed_loop(live)
    live.set_defaults(func=_live)


def main(argv: list[str] | None = None) -> int:
    if argv is None:
        argv = sys.argv[1:]
        if "--ros-args" in argv:
            from rclpy.utilities import remove_ros_args

            argv = remove_ros_args(sys.argv)[1:]
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except CalibrationError as err:
        print(f"cable-calibration: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
