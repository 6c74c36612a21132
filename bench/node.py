"""Benchmark: the message rate the node sustains, and its memory after an hour of data.

The node runs in its own process (as deployed); this process publishes JointState and two Imu
streams at a given rate per topic, with real dwells and moves (a simulated recording), and
reads from the node's /diagnostics how many messages it received. Each rate runs twice: with
identifications disabled (window.min_poses above what the run can give) and with them running
every 2 s of stamp time once 8 poses are in (the recording has short dwells, so that at any
rate here identifications run through most of the measurement). Loss = 1 - received / sent.
Baseline in the same run: this publisher's own rate limit (what it reaches with nobody
listening). Memory: the node's resident set size before and after an hour of simulated data
(stamp time) published as fast as the node takes it. Latency: how long the node takes to answer
parameter queries (as ``ros2 param get`` makes them) while another process has identifications
run back to back on the bundled bag's window; the slowest must stay under 100 ms (the exit
status says whether it did).

CPU (issue 19): ``cpu``, the node's subscription path in this process (decode, route, the
schedule's question; identifications off) per second of 100 Hz data on three topics against
decoding the same messages (target: within 1.5x); ``growth``, its cost per message in the
first and the last five minutes of an hour of stamp time (no cost that grows with the
window or the history); ``node_cpu``, the node process's CPU time per second of the same
data published at 100 Hz, above its idle; ``batches`` (not by default), the subscription
path with the messages buffered and fed in batches through replay's array path. With
``--baseline DIR`` (a checkout of the previous main with its own ``.venv``) the ``cpu`` part
of DIR's bench runs right after ours, for the ratio in the same run; ``--repeats N`` (3): the
``cpu`` part's path and bare decode also run in turn block by block N times (the median
ratio, the target's figure: the machine's speed drifts too much for two passes in a row).

Usage: python bench/node.py [--parts rates hour latency cpu growth node_cpu batches] [--rates 200 500 1000]
[--seconds 20] [--hour-rate 20] [--calls 8] [--repeats 3] [--baseline DIR]
"""

from __future__ import annotations

import argparse
import gc
import os
import subprocess
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

from cable_calibration.errors import CalibrationError
from cable_calibration.intake.chunk_feed import ChunkFeed
from cable_calibration.intake.known_layouts import KnownLayouts
from cable_calibration.intake.replay import replay
from cable_calibration.intake.router import MessageRouter
from cable_calibration.io.settings import Settings
from cable_calibration.io.state_file import save_state
from cable_calibration.model import paper_robot
from cable_calibration.online import calibrator as calibrator_module
from cable_calibration.online import pose_entry as pose_entry_module
from cable_calibration.online.calibrator import Calibrator
from cable_calibration.online.change_detection import ChangeDetector
from cable_calibration.online.rest_poses import RestPoseExtractor
from cable_calibration.online.window import PoseWindow
from cable_calibration.ros.client import NodeClient
from cable_calibration.sim.recording import RecordingPlan, record
from msg_adapters import lengths_to_joint_state, tilt_state_to_imu
from msg_adapters.cdr import DECODERS
from msg_adapters.cdr_encode import imus_cdr, joint_states_cdr
from base_checkout import interpreter, run_in
from stage_timer import cpu_of, timed_stages

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config" / "paper_robot.yaml"
BAG = ROOT / "bags" / "paper_robot"
LATENCY_LIMIT_S = 0.1  # the slowest parameter query while identifications run
TOPICS = ["/joint_states", "/inclinometer_1/imu", "/inclinometer_2/imu"]


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def children(pid: int) -> list[int]:
    out = []
    for f in Path(f"/proc/{pid}/task").glob("*/children"):
        out += [int(c) for c in f.read_text().split()]
    return out


def messages(rec, n: int):
    """n messages per topic from the recording, in time order: (topic index, serialized)."""
    from rclpy.serialization import serialize_message

    joints = [f"cable_{i}" for i in range(1, 7)]
    out = []
    for i in range(n):
        k = i % len(rec.length_times)
        out.append((0, serialize_message(lengths_to_joint_state(rec.lengths[k], joints, rec.length_times[k]))))
        for s in range(2):
            j = i % len(rec.tilt_times[s])
            out.append(
                (s + 1, serialize_message(tilt_state_to_imu(rec.tilt_rotations[s][j], rec.tilt_times[s][j], f"imu{s}")))
            )
    return out


class Bench:
    def __init__(self):
        rclpy.init()
        self.node = rclpy.create_node("bench_publisher")
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.pubs = [self.node.create_publisher(t, n, qos) for t, n in zip((JointState, Imu, Imu), TOPICS)]
        self.diag = None
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)

    def _on_diag(self, msg):
        self.diag = {kv.key: kv.value for kv in msg.status[0].values}

    def start_node(self, state: Path, min_poses: int, period: float):
        cmd = [
            sys.executable,
            "-m",
            "cable_calibration.ros.node",
            "--ros-args",
            "--params-file",
            str(CONFIG),
            "-p",
            f"state.file:={state}",
            "-p",
            f"window.min_poses:={min_poses}",
            "-p",
            f"identification.period_s:={period}",
        ]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not all(p.get_subscription_count() for p in self.pubs):
            rclpy.spin_once(self.node, timeout_sec=0.05)
        # Matched here does not yet mean matched there: give the node's side a moment, or the
        # first samples are lost to discovery, not to the node.
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.05)
        return proc

    def publish(self, msgs, rate: float) -> float:
        """Publish at ``rate`` per topic; returns the rate reached per topic."""
        period = 1.0 / rate
        t0 = time.perf_counter()
        for i in range(0, len(msgs), 3):
            due = t0 + (i // 3) * period
            while time.perf_counter() < due:
                pass
            for k, data in msgs[i : i + 3]:
                self.pubs[k].publish(data)
        return (len(msgs) // 3) / (time.perf_counter() - t0)

    def received(self, wait: float = 2.5) -> dict:
        self.diag = None
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline or self.diag is None:
            rclpy.spin_once(self.node, timeout_sec=0.1)
            if time.monotonic() > deadline + 10:
                break
        return self.diag or {}


def rates(bench: Bench, args, rec, tmp: Path) -> None:
    n_max = int(max(args.rates) * args.seconds)
    msgs = messages(rec, n_max)
    print(
        f"{'rate/topic':>10} {'identify':>9} {'reached':>8} {'sent/topic':>10} {'received':>26} {'loss':>7} "
        f"{'identifications':>15}"
    )
    for rate in args.rates:
        n = int(rate * args.seconds)
        for identify in (False, True):
            state = tmp / f"s{rate}{identify}.json"
            proc = bench.start_node(state, min_poses=8 if identify else 100, period=2.0)
            reached = bench.publish(msgs[: 3 * n], rate)
            diag = bench.received()
            got = [int(diag.get(f"received {t}", 0)) for t in TOPICS]
            loss = 1.0 - sum(got) / (3 * n)
            print(
                f"{rate:10.0f} {str(identify):>9} {reached:8.0f} {n:10d} {str(got):>26} {loss:7.2%} "
                f"{diag.get('identifications', '?'):>15}"
            )
            proc.terminate()
            proc.wait(timeout=30)


def hour(bench: Bench, args, rec, tmp: Path) -> None:
    """An hour of stamp time at hour-rate per topic, paced at 1000 messages per topic and
    second (what the node was shown to take without loss)."""
    samples = int(args.hour_rate * 3600)
    proc = bench.start_node(tmp / "hour.json", min_poses=30, period=60.0)
    time.sleep(1.0)
    before = rss_mb(proc.pid)
    workers = children(proc.pid)
    worker_before = sum(rss_mb(c) for c in workers)
    step = 1.0 / args.hour_rate
    joints = [f"cable_{j}" for j in range(1, 7)]
    base = rec.length_times[0]
    t0 = time.perf_counter()
    sent = 0
    for i in range(samples):
        due = t0 + i / 1000.0
        while time.perf_counter() < due:
            pass
        k = i % len(rec.length_times)
        t = base + i * step  # stamps move forward an hour; the poses repeat the recording
        bench.pubs[0].publish(lengths_to_joint_state(rec.lengths[k], joints, t))
        for s in range(2):
            j = min(k, len(rec.tilt_times[s]) - 1)
            bench.pubs[s + 1].publish(tilt_state_to_imu(rec.tilt_rotations[s][j], t + 0.001 * (s + 1), f"imu{s}"))
        sent += 3
    elapsed = time.perf_counter() - t0
    diag = bench.received(3.0)
    after = rss_mb(proc.pid)
    worker_after = sum(rss_mb(c) for c in children(proc.pid))
    got = sum(int(diag.get(f"received {t}", 0)) for t in TOPICS)
    print(
        f"\nan hour of data ({samples} samples per topic at {args.hour_rate:g} Hz stamp rate) published in "
        f"{elapsed:.0f} s: "
        f"node received {got}/{sent}, window {diag.get('window_poses')} poses, {diag.get('identifications')} "
        "identifications; "
        f"resident memory {before:.0f} MB before, {after:.0f} MB after (identification process {worker_before:.0f} -> "
        f"{worker_after:.0f} MB)"
    )
    proc.terminate()
    proc.wait(timeout=30)


def stamped_messages(rec, shift: float) -> list[tuple[int, float, bytes]]:
    """The recording's three topics as CDR bytes, stamps moved on by ``shift`` seconds, in stamp
    order: (topic index, stamp s, bytes)."""
    joints = [f"cable_{j}" for j in range(1, 7)]
    times = rec.length_times + shift
    out = list(zip([0] * len(times), times.tolist(), joint_states_cdr(rec.lengths, joints, times)))
    for s in range(2):
        times = rec.tilt_times[s] + shift
        out += zip([s + 1] * len(times), times.tolist(), imus_cdr(rec.tilt_rotations[s], times, f"imu{s}"))
    out.sort(key=lambda m: m[1])
    return out


class SubscriptionPath:
    """The node's subscription path without rclpy (ros/node._on_raw and _on_message): each
    message read from its bytes where its stream keeps its layout (intake/known_layouts),
    else decoded and adapted (``from_bytes`` False: every message so, the path before issue
    19), routed into the calibrator, the events looked at, and at each cable length the
    schedule's question (identification_queue.start_if_due), its answer not acted on:
    identifications off."""

    def __init__(self, settings: Settings, from_bytes: bool = True):
        self.calibrator = Calibrator(settings.calibrator_config())
        self.router = MessageRouter(self.calibrator, settings)
        topics = self.router.topics()
        self.decoders = [DECODERS[topics[t]] for t in TOPICS]
        known = KnownLayouts(self.router) if from_bytes else None
        self.intakes = [known.intake(t) if known else (lambda _: None, None) for t in TOPICS]  # (read, take)
        self.due = 0

    def decode(self, k: int, data: bytes):
        return self.decoders[k](data)

    def feed(self, messages) -> None:
        router, calibrator, intakes = self.router, self.calibrator, self.intakes
        for k, _, data in messages:
            read, take = intakes[k]
            sample = read(data)
            if sample is None:
                router.handle(TOPICS[k], self.decode(k, data))
            else:
                take(*sample)
            if calibrator.events:
                calibrator.take_events()
            if k == 0 and calibrator.due():
                self.due += 1


POSE_STAGES = {  # per rest pose: the functions whose time is its (each call's own, its inner stages' taken out)
    "dwell averaging": [(RestPoseExtractor, "_finish")],
    "pose entry (nearest start, bookkeeping)": [(Calibrator, "_offer"), (calibrator_module, "nearest_start")],
    "pose solve": [(pose_entry_module, "refine_with_model")],
    "pose factor, assembly test": [
        (calibrator_module, "pose_entry"),
        (pose_entry_module, "information_factors"),
        (pose_entry_module, "projected_residuals"),
    ],
    "window exchange": [(PoseWindow, "offer"), (PoseWindow, "age_out")],
    "change detection": [(ChangeDetector, "add")],
}


def adapted(path: SubscriptionPath, msgs) -> list[tuple]:
    """The messages decoded and adapted as the router does it (:meth:`MessageRouter.sample`):
    (k, stamp, lengths, efforts) for a JointState, (k, stamp, [(stream index, value)]) for
    another topic."""
    sample = path.router.sample
    return [(k, *sample(TOPICS[k], path.decode(k, data))) for k, _, data in msgs]


def read_from_bytes(path: SubscriptionPath, msgs) -> int:
    """The messages read from their bytes (intake/known_layouts, each topic's reader as the
    node binds it); how many were left to the one-message path."""
    known = KnownLayouts(path.router)
    reads = [known.intake(t)[0] for t in TOPICS]
    return sum(reads[k](data) is None for k, _, data in msgs)


def extract(extractor: RestPoseExtractor, samples: list[tuple]) -> None:
    """The dwell extractor alone, fed the adapted samples."""
    for sample in samples:
        if sample[0] == 0:
            extractor.add_lengths(*sample[1:])
        else:
            for j, value in sample[2]:
                extractor.add_sample(j, sample[1], value)


def stage_table(msgs, seconds: float, t_decode: float) -> None:
    """The subscription path's stages: the per-message ones by difference (decode, decode and
    adapt, read from the bytes, the extractor alone on the samples, the whole path), the
    per-pose ones timed function by function in the whole path (few calls: the timing costs
    nothing to speak of)."""
    settings = Settings.from_file(CONFIG)
    path = SubscriptionPath(settings)
    t_adapt, samples = cpu_of(lambda: adapted(path, msgs))
    t_bytes, left = cpu_of(lambda: read_from_bytes(path, msgs))
    spent: dict[str, float] = {}
    rest, sensors = path.calibrator.config.rest, path.calibrator.sensors
    with timed_stages({"dwell averaging": POSE_STAGES["dwell averaging"]}, spent):
        t_extract, _ = cpu_of(lambda: extract(RestPoseExtractor(rest, sensors), samples))
    spent.clear()
    with timed_stages(POSE_STAGES, spent):
        path = SubscriptionPath(settings)
        t_path, _ = cpu_of(lambda: path.feed(msgs))
    per_pose = sum(t for stage, t in spent.items() if stage != "dwell averaging")
    rows = {
        "(decode alone, the one-message path)": t_decode,
        "(decode and adapt, the one-message path)": t_adapt,
        f"read from the bytes ({left} left to decoding)": t_bytes,
        "dwell extractor per sample": t_extract - spent["dwell averaging"],
        "routing, calibrator, schedule, loop": t_path - t_bytes - t_extract - per_pose,
    }
    poses = sum(path.calibrator.counters.window.values())
    print(f"stages ({t_path:.2f} s, {len(msgs)} messages, {poses} rest poses offered):")
    for stage, t in rows.items():
        print(f"  {stage:46s} {t * 1e3 / seconds:6.2f} ms per s of data  {t / len(msgs) * 1e6:7.2f} us per message")
    for stage, t in spent.items():
        print(
            f"  {stage + ' (per pose)':46s} {t * 1e3 / seconds:6.2f} ms per s of data  "
            f"{t / poses * 1e3:7.2f} ms per pose"
        )
    t_poses = sum(spent.values())
    print(
        f"  in all: per message {(t_path - t_poses) * 1e3 / seconds:.2f} ms per s of data "
        f"({(t_path - t_poses) / t_decode:.2f} x the bare decode), per pose {t_poses * 1e3 / seconds:.2f} ms "
        f"({t_poses / t_decode:.2f} x)"
    )


def cpu(rec, repeats: int = 3) -> None:
    """CPU time per second of data (100 Hz per topic in the recording) of the subscription
    path in this process against decoding the same messages, the path before issue 19 (every
    message decoded and adapted) and rclpy's deserialization of the same bytes in the same
    run; the path and the decode in turn block by block ``repeats`` times (the target's figure:
    :func:`interleaved`), and the path's stages."""
    msgs = stamped_messages(rec, 0.0)
    seconds = msgs[-1][1] - msgs[0][1]
    decoders = SubscriptionPath(Settings.from_file(CONFIG)).decoders
    t_decode, _ = cpu_of(lambda: decode_each(msgs, decoders))
    times = {}
    for from_bytes in (False, True):
        path = SubscriptionPath(Settings.from_file(CONFIG), from_bytes)
        times[from_bytes], _ = cpu_of(lambda: path.feed(msgs))
    per = 1e3 / seconds
    t_path, t_before = times[True], times[False]
    print(
        f"\nsubscription path, {len(msgs)} messages over {seconds:.0f} s of data, identifications off: "
        f"{t_path * per:.1f} ms CPU per second of data ({t_path / len(msgs) * 1e6:.1f} us per message); "
        f"bare decode {t_decode * per:.1f} ms per second (ratio {t_path / t_decode:.2f}, target <= 1.5); "
        f"every message decoded and adapted (the path before) {t_before * per:.1f} ms per second (ratio "
        f"{t_before / t_decode:.2f}); {len(path.calibrator.window)} poses"
    )
    from rclpy.serialization import deserialize_message

    classes = (JointState, Imu, Imu)
    t_rclpy, _ = cpu_of(lambda: decode_each(msgs, [partial(deserialize_message, message_type=c) for c in classes]))
    print(
        f"rclpy's deserialize_message of the same bytes: {t_rclpy * per:.1f} ms per second of data "
        f"({t_rclpy / len(msgs) * 1e6:.1f} us per message; the path is {t_path / t_rclpy:.2f} x it)"
    )
    interleaved(msgs, decoders, repeats, per)
    stage_table(msgs, seconds, t_decode)


def decode_each(msgs, decoders) -> None:
    """Each message decoded by its topic's decoder, and dropped (none kept: keeping them
    all would time the garbage collector)."""
    for k, _, data in msgs:
        decoders[k](data)


def interleaved(msgs, decoders, repeats: int, per: float, block: int = 1000) -> None:
    """The bare decode and the path in turn block by block (``block`` messages, about 3 s of
    data and 5-15 ms of CPU), which goes first switched at each block, over the whole
    recording, ``repeats`` times (a fresh calibrator each): on this shared machine the speed
    drifts by tens of percent over seconds, and block by block both see the same drift, where
    two passes one after the other do not. The path's blocks are its messages in order, so it
    does what one pass does. The median of the passes' ratios (the target's figure)."""
    paths, decodes = [], []
    for _ in range(repeats):
        path = SubscriptionPath(Settings.from_file(CONFIG))
        t_path = t_decode = 0.0
        for i, start in enumerate(range(0, len(msgs), block)):
            part = msgs[start : start + block]
            for step in (0, 1) if i % 2 else (1, 0):
                if step:
                    t_path += cpu_of(lambda: path.feed(part))[0]
                else:
                    t_decode += cpu_of(lambda: decode_each(part, decoders))[0]
        paths.append(t_path)
        decodes.append(t_decode)
    ratios = np.array(paths) / np.array(decodes)
    print(
        f"{repeats} passes, the path and the bare decode in turn every {block} messages: the path "
        f"{np.median(paths) * per:.2f} ms per second of data, bare decode {np.median(decodes) * per:.2f} ms, "
        f"ratio median {np.median(ratios):.2f} (least {ratios.min():.2f}, most {ratios.max():.2f}; target <= 1.5)"
    )


def baseline_cpu(baseline: Path, seconds: float, repeats: int) -> None:
    """The same ``cpu`` part of ``baseline``'s own bench/node.py (a checkout of the previous
    main with its ``.venv``), run as a child right after ours: its summary lines (its ratios
    are to its own bare decode, measured in that run, by its own method: the previous main's
    bench times one pass of each and, with ``--repeats``, alternating whole passes, not the
    block-by-block turns of :func:`interleaved`, so only its figures of the same kind compare)."""
    command = [interpreter(baseline), "bench/node.py", "--parts", "cpu", "--seconds", str(seconds)]
    out = run_in(baseline, [*command, "--repeats", str(repeats)])
    for line in out.splitlines():
        if line.startswith("subscription path") or " passes" in line.split(":")[0]:
            print(f"\nthe baseline ({baseline.name}), {line}")


def batches(rec) -> None:
    """The subscription path one message at a time against the same messages buffered and
    fed in batches of N in arrival order through replay's array path (intake/chunk_feed),
    the events and the schedule's question after each cable-length step: whether buffering
    in the node pays, and the latency it would add (N messages at 300 per second). Both with
    the schedule off for real (``window.size`` and ``window.min_poses`` above the recording's
    poses, as ``bench/replay.py --no-identifications``: the window only grows). With it on and
    no identification ever run, as in the ``cpu`` part, one is due at every sample once the
    window is ready, and the array path would take one sample at a time from then on."""
    msgs = stamped_messages(rec, 0.0)
    seconds = msgs[-1][1] - msgs[0][1]
    settings = Settings.from_file(CONFIG)
    settings = Settings({**settings.values, "window.size": 100_000, "window.min_poses": 100_000})
    path = SubscriptionPath(settings)
    t_one, _ = cpu_of(lambda: path.feed(msgs))
    line = [f"one by one {t_one * 1e3 / seconds:.1f}"]
    for size in (8, 16, 32, 64, 128, 512):
        path = SubscriptionPath(settings)
        feed = ChunkFeed(path.router, {t: DECODERS[name] for t, name in path.router.topics().items()})
        batch = [(TOPICS[k], 0, data) for k, _, data in msgs]

        def fed(calibrator=path.calibrator, feed=feed, batch=batch, size=size):
            for i in range(0, len(batch), size):
                for _ in feed.feed(batch[i : i + size]):
                    if calibrator.events:
                        calibrator.take_events()
                    calibrator.due()

        t_batched, _ = cpu_of(fed)
        line.append(f"{size} ({size / 300 * 1e3:.0f} ms) {t_batched * 1e3 / seconds:.1f}")
    print(f"\nsubscription path, ms CPU per second of data, messages in batches of N (latency): {'; '.join(line)}")


def growth(rec) -> None:
    """The subscription path's cost per message over an hour of stamp time (the recording
    repeated, its stamps moved on each time): the first and the last five minutes."""
    path = SubscriptionPath(Settings.from_file(CONFIG))
    start = None
    spans: dict[int, list[float]] = {}  # five-minute span -> [CPU s, messages]
    shift = 0.0
    while start is None or shift < 3600.0:
        msgs = stamped_messages(rec, shift)
        start = msgs[0][1] if start is None else start
        for i in range(0, len(msgs), 1000):
            part = msgs[i : i + 1000]
            t0 = time.process_time()
            path.feed(part)
            span = spans.setdefault(int((part[0][1] - start) // 300), [0.0, 0])
            span[0] += time.process_time() - t0
            span[1] += len(part)
        shift += rec.duration + 1.0
    first, last = spans[min(spans)], spans[max(spans) - 1]  # (the last complete span)
    print(
        f"\nan hour of stamp time through the subscription path ({sum(n for _, n in spans.values())} messages, "
        f"window {len(path.calibrator.window)} poses, {dict(path.calibrator.counters.window)}): "
        f"{first[0] / first[1] * 1e6:.1f} us per message in the first five minutes, "
        f"{last[0] / last[1] * 1e6:.1f} us in the last"
    )


def node_cpu(bench: Bench, args, rec, tmp: Path) -> None:
    """The node process's CPU time per second of 100 Hz data on three topics, identifications
    off, less its CPU time idle over as long."""
    msgs = stamped_messages(rec, 0.0)
    n = int(100 * args.seconds) * 3
    proc = bench.start_node(tmp / "cpu.json", min_poses=100, period=3600.0)
    idle = cpu_seconds(proc.pid)
    time.sleep(args.seconds)
    idle = (cpu_seconds(proc.pid) - idle) / args.seconds  # CPU s per s, idle
    before, t0 = cpu_seconds(proc.pid), time.monotonic()
    bench.publish([(k, data) for k, _, data in msgs[:n]], 100.0)
    diag = bench.received(3.0)
    busy = cpu_seconds(proc.pid) - before - idle * (time.monotonic() - t0)
    got = sum(int(diag.get(f"received {t}", 0)) for t in TOPICS)
    print(
        f"\nthe node at 100 Hz on three topics for {args.seconds:g} s, identifications off: "
        f"{busy / (n / 300.0) * 1e3:.1f} ms CPU per second of data above idle "
        f"(idle {idle * 1e3:.1f} ms per second; received {got}/{n})"
    )
    proc.terminate()
    proc.wait(timeout=30)


def cpu_seconds(pid: int) -> float:
    """User and system CPU time (s) of process ``pid``."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def latency(args, tmp: Path) -> bool:
    """Parameter queries timed while ``args.calls`` ~/calibrate_now calls from another process
    run identifications back to back on the bundled bag's window; True if the slowest
    stayed under LATENCY_LIMIT_S."""
    settings = Settings.from_file(CONFIG)
    cal = replay(BAG, settings).calibrator
    state = tmp / "latency.json"
    save_state(state, settings, cal.state, [e.pose for e in cal.window.entries])
    cmd = [
        sys.executable,
        "-m",
        "cable_calibration.ros.node",
        "--ros-args",
        "--params-file",
        str(CONFIG),
        "-p",
        f"state.file:={state}",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    client = NodeClient()

    def timed(until) -> np.ndarray:
        """Milliseconds per query, querying until ``until()``. This process's garbage
        collector must not pause the measurement: it is the node's answers that are timed,
        not this process's housekeeping."""
        times = []
        gc.collect()
        gc.disable()
        try:
            while not until():
                t0 = time.perf_counter()
                client.get(["geometry.base_attachments", "calibration.status"])
                times.append(time.perf_counter() - t0)
        finally:
            gc.enable()
        return np.array(times) * 1e3

    try:
        client.wait_for_node(timeout=60)
        for _ in range(10):  # Fast DDS may drop the answers to a client the node has not matched yet
            try:
                client.get(["calibration.status"], timeout=2.0)
                break
            except CalibrationError:
                pass
        end = time.monotonic() + 3.0
        idle = timed(lambda: time.monotonic() > end)  # the machine's own share: no identification
        caller = subprocess.Popen(
            [sys.executable, "-m", "cable_calibration.cli.main", "call", "calibrate_now", "--repeat", str(args.calls)],
            stdout=subprocess.PIPE,
            text=True,
        )
        # Timed once the caller is up and its first identification is through: its start-up
        # and discovery load the machine, not the node's identification.
        first = caller.stdout.readline()
        t_start = time.perf_counter()
        ms = timed(lambda: caller.poll() is not None)
        span = time.perf_counter() - t_start
        answers = (first + caller.stdout.read()).count("calibrate_now:")
    finally:
        client.close()
        proc.terminate()
        proc.wait(timeout=30)
    ok = len(ms) > 0 and ms.max() < LATENCY_LIMIT_S * 1e3
    print(
        f"\nparameter queries with no identification (3 s): {len(idle)} queries, median {np.median(idle):.1f} ms, "
        f"99th percentile {np.percentile(idle, 99):.1f} ms, max {idle.max():.1f} ms; load average "
        f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )
    print(
        f"parameter queries while {answers - 1} identifications ran back to back ({span:.1f} s, {len(cal.window)} "
        f"poses): {len(ms)} queries, "
        f"median {np.median(ms):.1f} ms, 99th percentile {np.percentile(ms, 99):.1f} ms, max {ms.max():.1f} ms "
        f"(limit {LATENCY_LIMIT_S * 1e3:.0f} ms: {'ok' if ok else 'EXCEEDED'})"
    )
    return ok


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--parts",
        nargs="+",
        choices=["rates", "hour", "latency", "cpu", "growth", "node_cpu", "batches"],
        default=["rates", "hour", "latency", "cpu", "growth", "node_cpu"],
    )
    parser.add_argument("--rates", type=float, nargs="+", default=[200.0, 500.0, 1000.0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--hour-rate", type=float, default=20.0, help="sensor rate (Hz) of the hour of data")
    parser.add_argument("--calls", type=int, default=8, help="~/calibrate_now calls of the latency part")
    parser.add_argument("--repeats", type=int, default=3, help="the cpu part's interleaved passes")
    parser.add_argument(
        "--baseline", type=Path, help="a checkout of the previous main with its .venv: its cpu part after ours"
    )
    args = parser.parse_args()
    settings = Settings()
    rec = record(
        paper_robot.true_geometry(),
        settings.nominal(),
        np.random.default_rng(3),
        RecordingPlan(n_poses=160, candidates=300, dwell=1.8, min_move=0.5, speed=0.5),
    )
    bench = Bench()
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        if "rates" in args.parts:
            rates(bench, args, rec, Path(tmp))
        if "hour" in args.parts:
            hour(bench, args, rec, Path(tmp))
        if "latency" in args.parts:
            ok = latency(args, Path(tmp))
        if "cpu" in args.parts:
            cpu(rec, args.repeats)
            if args.baseline is not None:
                baseline_cpu(args.baseline, args.seconds, args.repeats)
        if "growth" in args.parts:
            growth(rec)
        if "batches" in args.parts:
            batches(rec)
        if "node_cpu" in args.parts:
            node_cpu(bench, args, rec, Path(tmp))
    sys.stdout.flush()
    os._exit(0 if ok else 1)


if __name__ == "__main__":
    main()
