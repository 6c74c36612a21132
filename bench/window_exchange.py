"""Benchmark: the window's pose exchange by D-optimality (the window's own, ``online/window``)
against the I-optimal criterion of ``planning/criterion`` (measured before switching).

A robot rests at a stream of random feasible poses (the simulator's world, dwell-level
noise); a window of ``--size`` poses takes each in turn: while there is room every pose
enters; once full, a pose enters only if exchanging it for some member improves the
criterion, and the member whose removal costs least leaves. The D window is the loop's
:class:`~cable_calibration.online.window.PoseWindow` (its information factors at the true
geometry: the geometry in use once calibrated). The I window scores the same exchange by the
predicted mean platform-pose variance over the workspace (the prior included). At the end of
the stream each window's poses are identified from the nominal; printed: the true RMS
position error on 300 fresh poses, and the expected one (the criterion at the true
geometry), medians over seeds.

Usage: python bench/window_exchange.py [--seeds 5] [--size 40] [--stream 200] [--robots paper eight_cable]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy loads BLAS

import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from guidance import SAMPLES, TENSION_NOISE, Trial, robots  # noqa: E402

from cable_calibration.estimation.identification import identify  # noqa: E402
from cable_calibration.estimation.observability import information_factors  # noqa: E402
from cable_calibration.model.workspace_poses import sample_poses  # noqa: E402
from cable_calibration.online.rest_poses import RestPose  # noqa: E402
from cable_calibration.online.window import PoseWindow, WindowEntry  # noqa: E402
from cable_calibration.planning.criterion import predicted_error  # noqa: E402
from cable_calibration.sim.simulation import measure  # noqa: E402


def d_window(factors: np.ndarray, size: int) -> list[int]:
    """The stream's poses the loop's D-optimal window keeps."""
    window = PoseWindow(size, max_age=np.inf)
    for i, f in enumerate(factors):
        pose = RestPose(float(i), i + 0.5, np.zeros(3), np.ones(3), np.ones(3, dtype=int), 1)
        window.offer(WindowEntry(pose, np.zeros(3), np.eye(3), f))
    return sorted(int(e.pose.start) for e in window.entries)


def i_window(factors: np.ndarray, size: int, prior: np.ndarray, weights: np.ndarray) -> list[int]:
    """The poses an I-optimal window keeps: a new pose enters a full window if exchanging it
    for the member whose removal raises ``tr(weights C)`` least lowers it."""
    kept: list[int] = []
    for i, f in enumerate(factors):
        if len(kept) < size:
            kept.append(i)
            continue
        members = factors[kept]
        info = prior + np.einsum("nki,nkj->ij", members, members) + f.T @ f
        c = np.linalg.inv(info)
        now = float(np.trace(weights @ np.linalg.inv(info - f.T @ f)))
        # Removing member F: C' = C + C F^T (I - F C F^T)^-1 F C (the inversion lemma).
        fc = members @ c
        k = np.eye(members.shape[1]) - fc @ members.transpose(0, 2, 1)
        rise = np.einsum("nii->n", np.linalg.solve(k, fc @ weights @ fc.transpose(0, 2, 1)))
        best = int(np.argmin(rise))
        if np.trace(weights @ c) + rise[best] < now:
            kept[best] = i
    return sorted(kept)


def run(args) -> None:
    for robot in robots(args.robots):
        rows = []
        for seed in range(args.seeds):
            trial = Trial(robot, seed)
            position, rotation = sample_poses(robot.truth, args.stream, trial.rng, trial.workspace, trial.physics)
            noise = TENSION_NOISE if robot.stiffness is not None else 0.0
            obs = measure(
                robot.truth, position, rotation, trial.rng, robot.settings.noise(), SAMPLES, robot.world, noise
            )
            factors = information_factors(robot.truth, position, rotation, obs.sigmas, obs.stretch)[:, :, trial.free]
            row = []
            for kept in (
                d_window(factors, args.size),
                i_window(factors, args.size, trial.prior, trial.truth_model.combined),
            ):
                home = trial.workspace.home(trial.nominal)
                result = identify(obs.subset(np.array(kept)), trial.nominal, home=home, options=trial.options)
                f = factors[kept]
                expected = predicted_error(trial.truth_model, trial.prior + np.einsum("nki,nkj->ij", f, f))
                row += [trial.error(result.geometry), expected.position, expected.rotation]
            rows.append(row)
            print(f"  {robot.name} seed {seed}: D {row[0] * 1e3:.4f} mm, I {row[3] * 1e3:.4f} mm", flush=True)
        med = np.median(np.array(rows), axis=0) * [1e3, 1e3, 1e6, 1e3, 1e3, 1e6]
        print(
            f"{robot.name}, window of {args.size} over {args.stream} rest poses ({args.seeds} seeds, medians): "
            f"D exchange {med[0]:.4f} mm true, {med[1]:.4f} mm / {med[2]:.1f} urad expected; "
            f"I exchange {med[3]:.4f} mm true, {med[4]:.4f} mm / {med[5]:.1f} urad expected"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--size", type=int, default=40, help="window size")
    parser.add_argument("--stream", type=int, default=200, help="rest poses offered")
    parser.add_argument("--robots", nargs="+", choices=["paper", "eight_cable"], default=["paper", "eight_cable"])
    run(parser.parse_args())


if __name__ == "__main__":
    main()
