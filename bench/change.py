"""Following a changing robot: detection delay, false alarms, the change's name, and the
platform pose error on fresh poses of the robot as it is, against an estimator fitted to the
poses after the change alone.

Each case drives the calibration loop (``Calibrator``) with a stream of rest poses of the
paper's real robot (dwell-level noise, a pose every 6 s of stamp time, an identification
every 12 s), the robot changing at rest pose ``CHANGE_AT`` (after the loop has calibrated
it). Run: ``python bench/change.py [--seeds N] [--quick]``.

Columns: ``delay``: rest poses from the change to its detection (the first changed pose
counts 1); ``false``: changes raised where there was none (before the change, or in the
case without one); ``named``: what the loop said once it resolved the change; ``pose err
+k``: rms platform position error (mm) / orientation error (deg) on fresh poses of the
robot as it is, k poses after the change, with the geometry the loop publishes, and
``post-only``: with an estimator fitted to the k poses since the change alone (the
configured prior around the nominal; at 10 poses that is all it has). ``offset 3 err``
(creep rows, and the robot without change for comparison): the largest error (mm) of the
published offset of cable 3 against the true one of now over the first 150 poses, once the
first estimate was accepted / from rest pose 40 on.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: small matrices, shared machine
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from cable_calibration.errors import InsufficientDataError  # noqa: E402
from cable_calibration.estimation.identification import identify  # noqa: E402
from cable_calibration.io.settings import Settings  # noqa: E402
from cable_calibration.model.paper_robot import true_geometry  # noqa: E402
from cable_calibration.online.calibrator import Calibrator  # noqa: E402
from cable_calibration.online.rest_poses import RestPose, observations_of  # noqa: E402
from cable_calibration.sim.accuracy import pose_accuracy  # noqa: E402
from cable_calibration.sim.changes import RobotChange, World  # noqa: E402
from cable_calibration.sim.rest_stream import rest_stream  # noqa: E402
from cable_calibration.sim.simulation import sample_poses  # noqa: E402

CHANGE_AT = 50  # rest pose index of the first changed pose
AFTER = (10, 30, 60)  # poses after the change at which the pose error is measured
SPACING = 6.0  # s of stamp time between rest poses
PERIOD = 12.0  # s between identifications
TURN = np.deg2rad(0.2)


def cases(quick: bool) -> list[tuple[str, tuple, int]]:
    """(name, changes, number of rest poses)."""
    n = CHANGE_AT + max(AFTER)
    return [
        ("anchor 5 +2 mm", (RobotChange(CHANGE_AT, base_shift=((4, (0.0016, -0.0012, 0.0)),)),), n),
        ("anchor 5 +5 mm", (RobotChange(CHANGE_AT, base_shift=((4, (0.004, -0.003, 0.0)),)),), n),
        ("offset 2 +1 mm", (RobotChange(CHANGE_AT, offset_jump=((1, 0.001),)),), n),
        ("offset 2 +3 mm", (RobotChange(CHANGE_AT, offset_jump=((1, 0.003),)),), n),
        (
            "anchor 5 and offset 2",
            (RobotChange(CHANGE_AT, base_shift=((4, (0.004, -0.003, 0.002)),), offset_jump=((1, 0.003),)),),
            n,
        ),
        ("remount 0.2 deg", (RobotChange(CHANGE_AT, inclinometer_turn=(0.6 * TURN, 0.8 * TURN, 0.0)),), n),
        ("creep 0.005 mm/pose", (RobotChange(0, offset_creep=((2, 5e-6),)),), 150),
        ("creep 0.02 mm/pose", (RobotChange(0, offset_creep=((2, 2e-5),)),), 150),
        ("no change", (), 200 if quick else 1000),
    ]


def _pose_error(geometry, world: World, k: int, rng) -> tuple[float, float]:
    truth, mount = world.as_identified(k)
    body, _ = world.at(k)
    p, r = sample_poses(body, 30, rng)
    acc = pose_accuracy(geometry, truth, p, r @ mount)
    return acc.position_rms * 1e3, np.rad2deg(acc.orientation_rms)


def _post_only(settings: Settings, poses, world: World, k: int, rng) -> tuple[float, float]:
    config = settings.calibrator_config()
    try:
        fit = identify(
            observations_of(poses),
            config.nominal,
            convention=config.convention,
            home=config.home,
            options=config.options,
        )
    except InsufficientDataError:
        return float("nan"), float("nan")
    return _pose_error(fit.geometry, world, k, rng)


def run_case(name: str, changes: tuple, n: int, seed: int) -> dict:
    settings = Settings({"identification.period_s": PERIOD})
    world = World(true_geometry(), changes)
    rng = np.random.default_rng(seed)
    stream = rest_stream(world, n, rng, spacing=SPACING)
    cal = Calibrator(settings.calibrator_config())
    test_rng = np.random.default_rng(seed + 1000)
    row = {
        "name": name,
        "delay": None,
        "false": 0,
        "named": "",
        "ours": {},
        "post": {},
        "creep": 0.0,
        "accepted_at": None,
    }
    creeping = [c for c in changes if c.offset_creep]
    stepped = bool(changes) and not creeping
    seconds = 0.0
    for k, dwell in enumerate(stream.dwells):
        t0 = time.perf_counter()
        cal.add_rest_poses([RestPose(**dwell)])
        if cal.due():
            cal.identify_now()
        seconds += time.perf_counter() - t0
        for event in cal.take_events():
            if event.kind == "change_found":
                if stepped and k >= CHANGE_AT and row["delay"] is None:
                    row["delay"] = k - CHANGE_AT + 1
                elif not creeping:
                    row["false"] += 1
            elif event.kind == "change_resolved" and stepped and not row["named"]:
                row["named"] = event.text.split("resolved: ", 1)[1]
            elif event.kind == "false_alarm" and not stepped:
                pass  # raised and withdrawn: counted when raised
            elif event.kind == "drift" and creeping and not row["named"]:
                row["named"] = event.text
        if cal.state.updates and row["accepted_at"] is None:
            row["accepted_at"] = k
        after = k - CHANGE_AT + 1
        if stepped and after in AFTER:
            row["ours"][after] = _pose_error(cal.geometry_at(stream.dwells[k]["end"]), world, k, test_rng)
            post = [RestPose(**d) for d in stream.dwells[CHANGE_AT : k + 1]]
            row["post"][after] = _post_only(settings, post, world, k, test_rng)
        if not stepped and cal.state.updates and k < 150:
            truth, _ = world.at(k)
            published = cal.state.geometry.offsets[2]  # what ros2 param get shows now
            err = abs(published - truth.offsets[2]) * 1e3
            row["creep"] = max(row["creep"], err)
            if k >= 40:
                row["creep_late"] = max(row.get("creep_late", 0.0), err)
    row["seconds"] = seconds
    row["poses"] = n
    return row


def _fmt(pair) -> str:
    return "-" if pair is None or not np.isfinite(pair[0]) else f"{pair[0]:.3f}/{pair[1]:.3f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=1, help="seeds per case")
    parser.add_argument("--quick", action="store_true", help="200 poses without change, not 1000")
    args = parser.parse_args()
    print(
        f"{'case':24} {'delay':>5} {'false':>5} "
        + " ".join(f"{'ours +' + str(a):>13} {'post-only +' + str(a):>15}" for a in AFTER)
        + f" {'offset 3 err':>12}  named"
    )
    for name, changes, n in cases(args.quick):
        for seed in range(args.seeds):
            row = run_case(name, changes, n, seed)
            cols = " ".join(f"{_fmt(row['ours'].get(a)):>13} {_fmt(row['post'].get(a)):>15}" for a in AFTER)
            creep = f"{row['creep']:.2f}/{row.get('creep_late', float('nan')):.2f}" if not row["ours"] else "-"
            delay = "-" if row["delay"] is None else str(row["delay"])
            print(
                f"{name:24} {delay:>5} {row['false']:>5} {cols} {creep:>12}  {row['named'][:150]}  "
                f"[{row['seconds']:.1f} s, {row['poses']} poses]",
                flush=True,
            )


if __name__ == "__main__":
    main()
