"""Benchmark: the loop's work per rest pose, stage by stage (issue 19), in milliseconds of CPU per pose.

Two runs of the loop, each with the per-pose functions timed (``bench/stage_timer.py``; the
stages of ``bench/node.py``'s table: the dwell averaging, the pose entry's bookkeeping, the
pose solve, the pose factor and the assembly test, the window's exchange; and the change
detection of ``bench/replay.py``):

- the node's subscription path in this process on ``bench/node.py``'s recording (378 s of 100
  Hz data on three topics, 159 short dwells; identifications off, so no change detection), and
  the path's whole CPU time per second of data in an untimed run before;
- a replay of ``bench/replay.py``'s simulated 10-minute recording of the paper's robot (made
  once, in a temporary folder), identifications on as configured.

With ``--baseline DIR`` (a checkout of the previous main with its own ``.venv``) the same runs
in that checkout, on the same recordings. Each checkout runs in a child process (its package,
its bench modules), ``--repeats`` times in turn, the order reversed each time (ours, the
baseline's, the baseline's, ours, ...); each figure is the least of its runs (a busy machine
only adds time).

Usage: python bench/pose_stages.py [--baseline DIR] [--minutes 10] [--rate 100] [--repeats 2]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve()


def measure(tree: Path, bag: Path) -> dict:
    """Per-pose stage times (ms per pose) of the node path and the replay, with the package and
    bench modules of ``tree``."""
    sys.path[:0] = [str(tree), str(tree / "bench")]
    import node as node_bench
    import numpy as np
    import replay as replay_bench
    from stage_timer import timed_stages

    from cable_calibration.intake.replay import replay
    from cable_calibration.io.settings import Settings
    from cable_calibration.model import paper_robot
    from cable_calibration.sim.recording import RecordingPlan, record

    rec = record(  # bench/node.py's recording
        paper_robot.true_geometry(),
        Settings().nominal(),
        np.random.default_rng(3),
        RecordingPlan(n_poses=160, candidates=300, dwell=1.8, min_move=0.5, speed=0.5),
    )
    msgs = node_bench.stamped_messages(rec, 0.0)
    seconds = msgs[-1][1] - msgs[0][1]
    config = Settings.from_file(node_bench.CONFIG)
    path = node_bench.SubscriptionPath(config)
    t0 = time.process_time()
    path.feed(msgs)
    out = {"node path, ms per s of data": (time.process_time() - t0) * 1e3 / seconds}
    stages = dict(node_bench.POSE_STAGES)
    stages["change detection"] = replay_bench.STAGES["change detection"]
    for run in ("node", "replay"):
        spent: dict[str, float] = {}
        with timed_stages(stages, spent):
            if run == "node":
                path = node_bench.SubscriptionPath(config)
                path.feed(msgs)
                calibrator = path.calibrator
            else:
                settings = Settings.from_file(replay_bench.ROOT / replay_bench.ROBOTS["paper"].params_file)
                calibrator = replay(bag, settings).calibrator
        poses = sum(calibrator.counters.window.values())
        out[f"{run}: rest poses offered"] = poses
        out.update({f"{run}: {stage}": t * 1e3 / poses for stage, t in spent.items()})
    return out


def in_child(python: Path, tree: Path, bag: Path) -> dict:
    """:func:`measure` in a child process of ``python`` (a checkout's ``.venv``)."""
    cmd = [str(python), str(HERE), "--tree", str(tree), "--bag", str(bag)]
    done = subprocess.run(cmd, cwd=tree, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, help="a checkout of the previous main, with its .venv")
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=100.0)
    parser.add_argument("--repeats", type=int, default=2, help="runs of each checkout, in turn; the least time kept")
    parser.add_argument("--tree", type=Path, help=argparse.SUPPRESS)  # a child's checkout
    parser.add_argument("--bag", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.tree is not None:
        print(json.dumps(measure(args.tree, args.bag)))
        return
    root = HERE.parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        sys.path.insert(0, str(root / "bench"))
        import replay as replay_bench

        bag, _, _ = replay_bench.make_bag("paper", args.minutes, args.rate, Path(tmp))
        checkouts = {"this checkout": (Path(sys.executable), root)}
        if args.baseline is not None:
            checkouts["baseline"] = (args.baseline / ".venv" / "bin" / "python", args.baseline.resolve())
        runs: dict[str, dict] = {}
        for k in range(args.repeats):  # in turn, the order reversed each time (A B B A ...): the least of each
            for name in list(checkouts)[:: 1 if k % 2 == 0 else -1]:
                got = in_child(*checkouts[name], bag)
                runs[name] = {key: min(v, runs.get(name, got)[key]) for key, v in got.items()}
    names = list(runs)
    print(f"\n{'ms per rest pose (CPU)':58s}" + "".join(f"{name:>15s}" for name in names))
    for key in runs[names[0]]:
        print(f"{key:58s}" + "".join(f"{runs[name].get(key, float('nan')):15.2f}" for name in names))


if __name__ == "__main__":
    main()
