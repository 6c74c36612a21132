"""Honest uncertainty under real sensors: a table over sensor cases.

Each case simulates a recording of the paper's real robot with one sensor effect (made by
the simulator's own sensor model, independently of the estimator's), writes it as a bag,
replays it through the same loop the node runs, and compares the result with the truth:
calibrated or not, chi-square per degree of freedom, the RMS and worst parameter error over
its reported standard deviation, and the platform pose error on fresh poses. The last
column is the pose error of an estimator given the true noise: the same rest poses, each
weighted by the standard deviation its dwell mean really has under the simulated noise.

The encoder's count (``noise.cable_resolution``) is configured in the rows that have one, as
a user would from the datasheet; without it the loop still calibrates (the count shows in
the readings), with a misfit warning and a rescaled noise.

Targets (issue 8): calibrated in every row; RMS error / sigma within 0.7-1.4 and worst below
4; pose error within 1.5 x that of the estimator that knows the true noise.

Each row pools several seeds (three by default): the RMS of error / sigma over all of their
parameters, the worst of them, and the mean pose errors; one seed's RMS over 40 parameters
scatters by about 0.1, so a single seed can cross a target by chance.

Run: ``.venv/bin/python bench/sensors.py [--poses N] [--seeds S ...] [--cases NAME ...]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from cable_calibration.cli.simulate_bag import write_bag  # noqa: E402
from cable_calibration.estimation.identification import identify  # noqa: E402
from cable_calibration.intake.replay import replay  # noqa: E402
from cable_calibration.io.settings import Settings  # noqa: E402
from cable_calibration.model import paper_robot  # noqa: E402
from cable_calibration.model.geometry import Geometry  # noqa: E402
from cable_calibration.model.measurement import Observations  # noqa: E402
from cable_calibration.model.sensors import default_sensors  # noqa: E402
from cable_calibration.model.sensors.inclinometers import with_errors  # noqa: E402
from cable_calibration.online.rest_poses import observations_of  # noqa: E402
from cable_calibration.sim.accuracy import pose_accuracy  # noqa: E402
from cable_calibration.sim.recording import RecordingPlan, record  # noqa: E402
from cable_calibration.sim.simulation import sample_poses  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEG = np.pi / 180.0

CASES = {
    "white": {},
    "tilt tau 0.1 s": {"tilt_noise_tau": 0.1},
    "tilt tau 0.3 s": {"tilt_noise_tau": 0.3},
    "tilt tau 1 s": {"tilt_noise_tau": 1.0},
    "count 5 um": {"cable_resolution": 5e-6},
    "count 20 um": {"cable_resolution": 20e-6},
    "count 50 um": {"cable_resolution": 50e-6},
    "bias 0.02 deg": {"tilt_bias": (0.02 * DEG, -0.02 * DEG)},
    "scale 5e-4": {"tilt_scale": (5e-4, -5e-4)},
    "all together": {
        "tilt_noise_tau": 0.3,
        "cable_resolution": 20e-6,
        "tilt_bias": (0.02 * DEG, -0.015 * DEG),
        "tilt_scale": (5e-4, -2e-4),
    },
}


def _true_geometry(plan: RecordingPlan, convention) -> Geometry:
    """The truth the estimate is compared with: the paper's real robot, and the simulated
    inclinometers' bias and scale where the model has them (reading = (1 + s) alpha + b)."""
    truth = paper_robot.true_geometry(convention)
    return with_errors(truth, bias=np.asarray(plan.tilt_bias, float), scale=1.0 + np.asarray(plan.tilt_scale, float))


def _quantization_sd(res: float, s: float) -> float:
    """RMS error of a dwell mean of counted readings (count ``res``, noise ``s`` under it)."""
    if res <= 0:
        return 0.0
    k = np.arange(1, 200)
    return float(res / (np.pi * np.sqrt(2.0)) * np.sqrt(np.sum(np.exp(-4 * np.pi**2 * k**2 * s**2 / res**2) / k**2)))


def _true_sigmas(poses, plan: RecordingPlan, noise) -> Observations:
    """The rest poses with the standard deviations their dwell means really have."""
    obs = observations_of(poses, default_sensors())
    n_l = np.array([p.n_lengths for p in poses], float)
    n_t = np.array([p.counts[6:] for p in poses], float)
    sig_l = np.sqrt(noise.cable**2 / n_l + _quantization_sd(plan.cable_resolution, noise.cable) ** 2)
    if plan.tilt_noise_tau > 0:
        phi = np.exp(-1.0 / (plan.tilt_rate * plan.tilt_noise_tau))
        t = n_t * (1 + phi) / (1 - phi) - 2 * phi * (1 - phi**n_t) / (1 - phi) ** 2  # sum of phi^|i-j|
        sig_t = noise.tilt * np.sqrt(t) / n_t
    else:
        sig_t = noise.tilt / np.sqrt(n_t)
    return obs.with_sigmas(np.concatenate([np.repeat(sig_l[:, None], 6, axis=1), sig_t], axis=1))


def run_case(name: str, effects: dict, poses: int, seed: int, workdir: Path) -> dict:
    settings = Settings.from_file(ROOT / "config" / "paper_robot.yaml")
    if effects.get("cable_resolution"):  # the encoder's count is on its datasheet: the user sets it
        settings = Settings({**settings.values, "noise.cable_resolution": effects["cable_resolution"]})
    convention = settings.convention()
    plan = RecordingPlan(n_poses=poses, candidates=max(300, poses), **effects)
    rng = np.random.default_rng(seed)
    truth_model = paper_robot.true_geometry(convention)
    rec = record(
        truth_model,
        settings.nominal(),
        rng,
        plan,
        workspace=settings.workspace(),
        physics=settings.physics(),
        noise=settings.noise(),
    )
    bag = workdir / f"{name.replace(' ', '_').replace('.', 'p')}_{seed}"
    write_bag(rec, bag, settings)
    out = replay(bag, settings)
    cal = out.calibrator
    state = cal.state
    truth = _true_geometry(plan, convention)
    fresh = sample_poses(truth_model, 200, np.random.default_rng(seed + 1000))
    row = {"case": name, "calibrated": state.status == "calibrated", "chi2_dof": state.chi2_dof}
    free = np.flatnonzero(np.isfinite(state.std) & (state.std > 0))
    if row["calibrated"]:
        z = (state.geometry.to_vector() - truth.to_vector())[free] / state.std[free]
        row.update(rms_z=float(np.sqrt(np.mean(z**2))), worst_z=float(np.max(np.abs(z))))
        row["pose_mm"] = pose_accuracy(state.geometry, truth_model, *fresh).position_rms * 1e3
    else:
        row.update(
            rms_z=np.nan, worst_z=np.nan, pose_mm=pose_accuracy(state.geometry, truth_model, *fresh).position_rms * 1e3
        )
    # The estimator that knows the true noise: the same rest poses, true dwell sigmas.
    window = [e.pose for e in cal.window.entries]
    p0 = np.array([e.position for e in cal.window.entries])
    r0 = np.array([e.rotation for e in cal.window.entries])
    start = state.geometry if row["calibrated"] else settings.nominal()
    oracle = identify(
        _true_sigmas(window, plan, settings.noise()),
        start,
        convention=convention,
        position0=p0,
        rotation0=r0,
        options=settings.identification_options(),
    )
    row["oracle_mm"] = pose_accuracy(oracle.geometry, truth_model, *fresh).position_rms * 1e3
    row["messages"] = out.messages
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=60)
    parser.add_argument("--seeds", type=int, nargs="+", default=[7, 8, 9])
    parser.add_argument("--cases", nargs="*", default=list(CASES))
    args = parser.parse_args(argv)
    print(f"seeds {args.seeds}, {args.poses} poses each")
    print(
        f"{'case':16s} {'calibrated':>10s} {'chi2/dof':>9s} {'rms err/sd':>10s} {'worst':>7s} {'pose mm':>8s} "
        f"{'true-noise mm':>13s} {'ratio':>6s} {'time s':>7s}  [rms err/sd per seed]"
    )
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.cases:
            t0 = time.perf_counter()
            rows = [run_case(name, CASES[name], args.poses, seed, Path(tmp)) for seed in args.seeds]
            row = {
                "calibrated": all(r["calibrated"] for r in rows),
                "chi2_dof": float(np.mean([r["chi2_dof"] for r in rows])),
                "rms_z": float(np.sqrt(np.mean([r["rms_z"] ** 2 for r in rows]))),
                "worst_z": float(np.max([r["worst_z"] for r in rows])),
                "pose_mm": float(np.mean([r["pose_mm"] for r in rows])),
                "oracle_mm": float(np.mean([r["oracle_mm"] for r in rows])),
                "per_seed": " ".join(f"{r['rms_z']:.2f}" for r in rows),
            }
            ratio = row["pose_mm"] / row["oracle_mm"]
            meets = row["calibrated"] and 0.7 <= row["rms_z"] <= 1.4 and row["worst_z"] < 4 and ratio <= 1.5
            ok &= bool(meets)
            print(
                f"{name:16s} {'yes' if row['calibrated'] else 'NO':>10s} {row['chi2_dof']:9.3f} {row['rms_z']:10.2f} "
                f"{row['worst_z']:7.2f} "
                f"{row['pose_mm']:8.3f} {row['oracle_mm']:13.3f} {ratio:6.2f} {time.perf_counter() - t0:7.1f}  "
                f"[{row['per_seed']}]"
                f"{'' if meets else '  <- misses a target'}",
                flush=True,
            )
    print("all targets met" if ok else "some targets missed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
