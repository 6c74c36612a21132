"""Benchmark: replay speed against the recording's duration.

Simulates a 10-minute recording of the paper's robot at 100 Hz on three topics (JointState
and two Imu), writes it as a rosbag2 MCAP bag in a temporary folder, and replays it through
the same loop the node runs. Baselines measured in the same run: reading the bag's messages
without decoding them (the mcap library alone), and decoding them with
rclpy.serialization.deserialize_message instead of our decoders.

Prints the recording's duration, the replay time, their ratio (target: at least 100), and
the baselines. Usage: python bench/replay.py [--minutes 10] [--rate 100]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from cable_calibration.model import paper_robot
from cable_calibration.io.bag import read_raw
from cable_calibration.io.settings import Settings
from cable_calibration.sim.recording import RecordingPlan, record
from cable_calibration.io.replay import replay
from cable_calibration.cli.simulate_bag import write_bag


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=100.0)
    args = parser.parse_args()
    settings = Settings()
    plan = RecordingPlan(n_poses=int(args.minutes * 60 / 3.6), candidates=400, length_rate=args.rate, tilt_rate=args.rate)
    t0 = time.perf_counter()
    rec = record(paper_robot.true_geometry(), settings.nominal(), np.random.default_rng(11), plan)
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bench"
        write_bag(rec, bag, settings)
        size = sum(f.stat().st_size for f in bag.iterdir())
        print(f"recording: {rec.duration:.1f} s, {len(rec.dwells)} dwells, {size / 1e6:.1f} MB, made in {time.perf_counter() - t0:.1f} s")
        topics = ["/joint_states", "/inclinometer_1/imu", "/inclinometer_2/imu"]

        t0 = time.perf_counter()
        raw = list(read_raw(bag, topics))
        t_read = time.perf_counter() - t0
        print(f"baseline, read only (mcap):            {t_read:6.2f} s for {len(raw)} messages ({t_read / len(raw) * 1e6:.1f} us each)")

        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import Imu, JointState

        from msg_adapters.cdr import decode_imu, decode_joint_state

        t0 = time.perf_counter()
        for topic, _, data in raw:
            deserialize_message(data, JointState if topic == "/joint_states" else Imu)
        t_rclpy = time.perf_counter() - t0
        t0 = time.perf_counter()
        for topic, _, data in raw:
            (decode_joint_state if topic == "/joint_states" else decode_imu)(data)
        t_ours = time.perf_counter() - t0
        print(f"baseline, decode with rclpy:           {t_rclpy:6.2f} s; with msg_adapters.cdr: {t_ours:.2f} s ({t_rclpy / t_ours:.1f} x faster)")

        t0 = time.perf_counter()
        out = replay(bag, settings)
        t_replay = time.perf_counter() - t0
        state = out.calibrator.state
        print(
            f"replay (read, decode, rest poses, window, {out.calibrator.report.identifications} identifications): {t_replay:6.2f} s; "
            f"{state.status}, {state.poses_used} poses"
        )
        print(f"replay speed: {rec.duration / t_replay:.0f} x the recording's duration (target >= 100)")


if __name__ == "__main__":
    main()
