"""Benchmark: replay speed against the recording's duration.

Simulates a 10-minute recording of the paper's robot at 100 Hz on three topics (JointState
and two Imu), writes it as a rosbag2 MCAP bag in a temporary folder, and replays it through
the same loop the node runs. Baselines measured in the same run: reading the bag's messages
without decoding them (the mcap library alone), and decoding them with our decoders
(msg_adapters.cdr), with rosbags' typestore.deserialize_cdr and with
rclpy.serialization.deserialize_message: the figure that keeps msg_adapters.cdr.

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
from cable_calibration.io.bag_reader import read_raw
from cable_calibration.io.settings import Settings
from cable_calibration.sim.recording import RecordingPlan, record
from cable_calibration.intake.replay import replay
from cable_calibration.cli.simulate_bag import write_bag

JS, IMU = "sensor_msgs/msg/JointState", "sensor_msgs/msg/Imu"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=100.0)
    args = parser.parse_args()
    settings = Settings()
    plan = RecordingPlan(
        n_poses=int(args.minutes * 60 / 3.6), candidates=400, length_rate=args.rate, tilt_rate=args.rate
    )
    t0 = time.perf_counter()
    rec = record(paper_robot.true_geometry(), settings.nominal(), np.random.default_rng(11), plan)
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bench"
        write_bag(rec, bag, settings)
        size = sum(f.stat().st_size for f in bag.iterdir())
        print(
            f"recording: {rec.duration:.1f} s, {len(rec.dwells)} dwells, {size / 1e6:.1f} MB, made in "
            f"{time.perf_counter() - t0:.1f} s"
        )
        topics = ["/joint_states", "/inclinometer_1/imu", "/inclinometer_2/imu"]

        t0 = time.perf_counter()
        raw = list(read_raw(bag, topics))
        t_read = time.perf_counter() - t0
        print(
            f"baseline, read only (mcap):            {t_read:6.2f} s for {len(raw)} messages "
            f"({t_read / len(raw) * 1e6:.1f} us each)"
        )

        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import Imu, JointState

        from cable_calibration.io.interfaces import typestore
        from msg_adapters.cdr import decode_imu, decode_joint_state

        store = typestore()
        js = [data for topic, _, data in raw if topic == "/joint_states"]
        imu = [data for topic, _, data in raw if topic != "/joint_states"]
        decoders = {  # name: (decode a JointState, decode an Imu), each from CDR bytes
            "msg_adapters.cdr": (decode_joint_state, decode_imu),
            "rosbags": (lambda data: store.deserialize_cdr(data, JS), lambda data: store.deserialize_cdr(data, IMU)),
            "rclpy": (lambda data: deserialize_message(data, JointState), lambda data: deserialize_message(data, Imu)),
        }
        times = {}
        for name, (decode_js, decode_other) in decoders.items():
            t0 = time.perf_counter()
            for data in js:
                decode_js(data)
            t1 = time.perf_counter()
            for data in imu:
                decode_other(data)
            times[name] = (t1 - t0, time.perf_counter() - t1)
        base = times["msg_adapters.cdr"]
        print(f"decode {len(js)} JointState and {len(imu)} Imu messages (per message; x: times msg_adapters.cdr's):")
        for name, (t_js, t_imu) in times.items():
            print(
                f"  {name:17s} {t_js + t_imu:6.2f} s; JointState {t_js / len(js) * 1e6:5.1f} us "
                f"({t_js / base[0]:4.1f} x), "
                f"Imu {t_imu / len(imu) * 1e6:5.1f} us ({t_imu / base[1]:4.1f} x)"
            )

        t0 = time.perf_counter()
        out = replay(bag, settings)
        t_replay = time.perf_counter() - t0
        state = out.calibrator.state
        print(
            f"replay (read, decode, rest poses, window, {out.calibrator.counters.identifications} identifications): "
            f"{t_replay:6.2f} s; "
            f"{state.status}, {state.poses_used} poses"
        )
        print(f"replay speed: {rec.duration / t_replay:.0f} x the recording's duration (target >= 100)")


if __name__ == "__main__":
    main()
