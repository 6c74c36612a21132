"""Benchmark: replay speed against the recording's duration and against reading the bag.

Simulates a 10-minute recording at 100 Hz on three topics (JointState and two Imu) of the
paper's robot, writes it as a rosbag2 MCAP bag in a temporary folder, and takes the
eight-cable robot's bundled recording (pulleys, elastic cables, tensions in the JointState's
effort; 100 Hz on three topics, about 3.3 minutes: simulating that robot's world takes
minutes per minute of data; ``--simulate-eight`` simulates ``--minutes`` of it instead).
Measured for each, in one run, in CPU time of this process (``time.process_time``):

- the bare read by the ``mcap`` library's iterator (every message's bytes, not decoded);
- our read (``io.bag_reader.read_batches``: chunks read at once, records sliced by offset);
- decoding: one message at a time (``msg_adapters.cdr``) and a chunk's at once
  (``intake.batch_decode``); for the paper's robot also rosbags' and rclpy's decoders
  (the figure that keeps msg_adapters.cdr);
- the whole replay, its real-time factor and its ratio to the bare read (targets: within
  1.5 x, at least 300 x real time), and each stage's share, from a second replay whose
  stages are timed: the rest poses (the dwell extractor), the pose entry and the window,
  the change detection, the identifications; what is left is reading, decoding and routing;
- with ``--baseline DIR`` (a checkout of the previous main with its own ``.venv``): that
  checkout's ``cable-calibration replay`` of the same bag in a child process, and ours the
  same way, each timed by the child's CPU time (start-up included), and their ratio.

With ``--no-identifications`` (window.size and window.min_poses above any recording's poses,
in our replays and in both checkouts' child replays): the loop without identifications,
what the other stages cost (the window only grows: no exchanges).

Usage: python bench/replay.py [--minutes 10] [--rate 100] [--robots paper eight_cable] [--simulate-eight]
[--baseline DIR] [--no-identifications]
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cable_calibration.cli.robots import ROBOTS, robot_setup
from cable_calibration.cli.simulate_bag import write_bag
from cable_calibration.intake.batch_decode import BatchDecoder
from cable_calibration.intake.replay import replay
from cable_calibration.intake.router import MessageRouter
from cable_calibration.io.bag_reader import bag_files, read_batches
from cable_calibration.io.settings import Settings
from cable_calibration.online.calibrator import Calibrator
from cable_calibration.online.change_detection import ChangeDetector
from cable_calibration.online.rest_poses import RestPoseExtractor
from cable_calibration.sim.recording import RecordingPlan, record
from msg_adapters.cdr import DECODERS
from stage_timer import cpu_of, timed_stages

ROOT = Path(__file__).resolve().parents[1]
JS, IMU = "sensor_msgs/msg/JointState", "sensor_msgs/msg/Imu"


def make_bag(robot: str, minutes: float, rate: float, folder: Path) -> tuple[Path, Settings, float]:
    """The robot's simulated recording as a bag in ``folder``: (bag, settings, duration s)."""
    settings = Settings.from_file(ROOT / ROBOTS[robot].params_file)
    truth, world, workspace = robot_setup(robot, settings)
    plan = RecordingPlan(n_poses=int(minutes * 60 / 3.6), candidates=400, length_rate=rate, tilt_rate=rate)
    t0 = time.perf_counter()
    rec = record(
        truth,
        settings.nominal(),
        np.random.default_rng(11),
        plan,
        workspace=workspace,
        physics=settings.physics(),
        noise=settings.noise(),
        world=world,
        tension_noise=0.5,
    )
    bag = folder / robot
    write_bag(rec, bag, settings)
    size = sum(f.stat().st_size for f in bag_files(bag))
    print(
        f"\n{robot}: recording {rec.duration:.1f} s, {len(rec.dwells)} dwells, {size / 1e6:.1f} MB, made in "
        f"{time.perf_counter() - t0:.1f} s"
    )
    return bag, settings, rec.duration


def bundled_bag(robot: str) -> tuple[Path, Settings, float]:
    """The robot's bundled recording: (bag, settings, duration s: its log times' span)."""
    from mcap.reader import make_reader

    bag = ROOT / ROBOTS[robot].bag
    settings = Settings.from_file(ROOT / ROBOTS[robot].params_file)
    with open(bag_files(bag)[0], "rb") as stream:
        stats = make_reader(stream).get_summary().statistics
    duration = (stats.message_end_time - stats.message_start_time) * 1e-9
    print(f"\n{robot}: the bundled recording, {duration:.1f} s, {stats.message_count} messages")
    return bag, settings, duration


def bare_read(bag: Path, topics: list[str]) -> int:
    """Every message's bytes by the mcap library's iterator, in write order; how many."""
    from mcap.reader import make_reader

    n = 0
    for file in bag_files(bag):
        with open(file, "rb") as stream:
            for _, _, message in make_reader(stream).iter_messages(topics=topics, log_time_order=False):
                n += len(message.data) > 0
    return n


def reads_and_decodes(bag: Path, settings: Settings) -> tuple[float, list]:
    """Prints the bare read, ours and the decodings; returns the bare read's CPU time and the batches."""
    router = MessageRouter(Calibrator(settings.calibrator_config()), settings)
    topics = router.topics()
    t_bare, n = cpu_of(lambda: bare_read(bag, list(topics)))
    t_ours, batches = cpu_of(lambda: list(read_batches(bag, topics)))
    decoders = {t: DECODERS[name] for t, name in topics.items()}
    t_one, _ = cpu_of(lambda: [decoders[t](d) for batch in batches for t, _, d in batch])
    bulk = BatchDecoder(router)
    t_bulk, samples = cpu_of(lambda: [bulk.samples(batch) for batch in batches])
    left = sum(s is None for part in samples for s in part)
    print(f"bare read (mcap iterator): {t_bare:6.2f} s for {n} messages ({t_bare / n * 1e6:.1f} us each)")
    print(f"our read (chunks at once): {t_ours:6.2f} s ({t_ours / t_bare:.2f} x the bare read)")
    print(
        f"decode one by one (msg_adapters.cdr): {t_one:6.2f} s; a chunk's at once (batch_decode): {t_bulk:6.2f} s "
        f"({left} messages left to the one-message path)"
    )
    return t_bare, batches


def other_decoders(batches: list) -> None:
    """msg_adapters.cdr against rosbags' and rclpy's decoders, per message type."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Imu, JointState

    from cable_calibration.io.interfaces import typestore

    store = typestore()
    js = [bytes(d) for batch in batches for t, _, d in batch if t == "/joint_states"]
    imu = [bytes(d) for batch in batches for t, _, d in batch if t != "/joint_states"]
    decoders = {  # name: (decode a JointState, decode an Imu), each from CDR bytes
        "msg_adapters.cdr": (DECODERS[JS], DECODERS[IMU]),
        "rosbags": (lambda data: store.deserialize_cdr(data, JS), lambda data: store.deserialize_cdr(data, IMU)),
        "rclpy": (lambda data: deserialize_message(data, JointState), lambda data: deserialize_message(data, Imu)),
    }
    times = {}
    for name, (decode_js, decode_imu) in decoders.items():
        times[name] = (cpu_of(lambda: [decode_js(d) for d in js])[0], cpu_of(lambda: [decode_imu(d) for d in imu])[0])
    base = times["msg_adapters.cdr"]
    print(f"decode {len(js)} JointState and {len(imu)} Imu messages (per message; x: times msg_adapters.cdr's):")
    for name, (t_js, t_imu) in times.items():
        print(
            f"  {name:17s} {t_js + t_imu:6.2f} s; JointState {t_js / len(js) * 1e6:5.1f} us "
            f"({t_js / base[0]:4.1f} x), Imu {t_imu / len(imu) * 1e6:5.1f} us ({t_imu / base[1]:4.1f} x)"
        )


STAGES = {  # stage: the methods whose time is its (each call's own time, its inner stages' taken out)
    "rest poses": [
        (RestPoseExtractor, "add_lengths"),
        (RestPoseExtractor, "quiet_lengths"),
        (RestPoseExtractor, "take_quiet_lengths"),
        (RestPoseExtractor, "add_sample"),
        (RestPoseExtractor, "quiet_samples"),
        (RestPoseExtractor, "take_quiet_samples"),
        (RestPoseExtractor, "flush"),
    ],
    "pose entry and window": [(Calibrator, "_offer")],
    "change detection": [(ChangeDetector, "add")],
    "identification": [(Calibrator, "identify_now")],
}


def replays(bag: Path, settings: Settings, duration: float, t_bare: float) -> None:
    t_replay, out = cpu_of(lambda: replay(bag, settings))
    cal = out.calibrator
    print(
        f"replay: {t_replay:6.2f} s ({cal.counters.identifications} identifications, {cal.state.status}, "
        f"{cal.state.poses_used} poses); {duration / t_replay:.0f} x real time (target >= 300); "
        f"{t_replay / t_bare:.2f} x the bare read (target <= 1.5)"
    )
    spent: dict[str, float] = {}
    with timed_stages(STAGES, spent):
        t_timed, _ = cpu_of(lambda: replay(bag, settings))
    spent["read, decode, routing"] = t_timed - sum(spent.values())
    shares = ", ".join(f"{stage} {t:.2f} s ({t / t_timed:.0%})" for stage, t in spent.items())
    print(f"stages (a timed replay, {t_timed:.2f} s): {shares}")


def child_cpu(cmd: list[str], cwd: Path) -> float:
    """CPU time (s) of running ``cmd`` in a child process (its output dropped)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime


# Identifications left out: a window larger than any recording here, none due before it is full.
NO_IDENTIFICATIONS = {"window.size": 100_000, "window.min_poses": 100_000}
# A replay with those settings, run by a checkout's own python in its own folder: argv bag, params file.
REPLAY_WITHOUT = f"""
import sys
from cable_calibration.intake.replay import replay
from cable_calibration.io.settings import Settings
settings = Settings.from_file(sys.argv[2])
replay(sys.argv[1], Settings({{**settings.values, **{NO_IDENTIFICATIONS!r}}}))
"""


def against_baseline(bag: Path, robot: str, baseline: Path, identify: bool) -> None:
    """Our replay command and the baseline's on ``bag`` (``identify`` False: the replay
    without identifications, :data:`REPLAY_WITHOUT`, in each checkout)."""
    command = ["-m", "cable_calibration.cli.main", "replay", str(bag), "--quiet", "--params-file"]
    if not identify:
        command = ["-c", REPLAY_WITHOUT, str(bag)]
    params = ROBOTS[robot].params_file
    ours = child_cpu([sys.executable, *command, str(ROOT / params)], ROOT)
    base = child_cpu([str(baseline / ".venv" / "bin" / "python"), *command, str(baseline / params)], baseline)
    what = "replay command" if identify else "replay without identifications"
    print(
        f"{what} (child CPU, start-up included): this checkout {ours:.2f} s, "
        f"the baseline {base:.2f} s ({base / ours:.1f} x)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=100.0)
    parser.add_argument("--robots", nargs="+", choices=list(ROBOTS), default=list(ROBOTS))
    parser.add_argument("--simulate-eight", action="store_true", help="simulate the eight-cable robot's recording")
    parser.add_argument("--baseline", type=Path, help="a checkout of the previous main, with its .venv")
    parser.add_argument(
        "--no-identifications", action="store_true", help="a window none fills: the loop without identifications"
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for robot in args.robots:
            if robot == "paper" or args.simulate_eight:
                bag, settings, duration = make_bag(robot, args.minutes, args.rate, Path(tmp))
            else:
                bag, settings, duration = bundled_bag(robot)
            t_bare, batches = reads_and_decodes(bag, settings)
            if robot == "paper":
                other_decoders(batches)
            del batches
            if args.no_identifications:
                settings = Settings({**settings.values, **NO_IDENTIFICATIONS})
            replays(bag, settings, duration, t_bare)
            if args.baseline is not None:
                against_baseline(bag, robot, args.baseline, not args.no_identifications)


if __name__ == "__main__":
    main()
