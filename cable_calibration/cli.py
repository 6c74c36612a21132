"""The ``cable-calibration`` command line. Subcommands print; the engine they call does not."""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from . import paper_robot
from .accuracy import pose_accuracy
from .config import Settings
from .errors import CalibrationError
from .identifiability import analyze
from .identification import identify
from .observability import indices, information_factors
from .report import accuracy_line, geometry_table, result_summary
from .simulation import sample_poses, simulate_calibration


def _demo(args: argparse.Namespace) -> int:
    settings = Settings.from_file(args.params_file)
    nominal = settings.nominal()
    convention = settings.convention()
    truth = paper_robot.true_geometry(convention)
    rng = np.random.default_rng(args.seed)
    workspace, physics, noise = settings.workspace(), settings.physics(), settings.noise()
    print(f"Simulating the paper's robot (Tables 2 and 4, offsets, gamma {np.rad2deg(truth.gamma):.2f} deg); frame: {convention.describe()}")
    data = simulate_calibration(
        truth, nominal, args.candidates, args.poses, rng, workspace=workspace, physics=physics, noise=noise,
        free_indices=convention.free_indices,
    )
    sig = data.observations.sigmas
    factors = information_factors(nominal, data.position, data.rotation, sig)
    idx = indices(factors[:, :, convention.free_indices])
    print(
        f"{args.poses} of {args.candidates} feasible poses selected (D-optimal): condition {idx.condition:.3g}, "
        f"largest Cramer-Rao std {idx.max_std * 1e3:.3f} mm"
    )
    print("Identifiability at the nominal geometry:\n  " + analyze(nominal, factors, convention=convention).summary().replace("\n", "\n  "))
    t0 = time.perf_counter()
    result = identify(
        data.observations, nominal, convention=convention, home=workspace.home(nominal), options=settings.identification_options()
    )
    elapsed = time.perf_counter() - t0
    print(f"\nIdentification from the nominal geometry: {result_summary(result)}; {elapsed:.3f} s\n")
    print(geometry_table(nominal, result.geometry, result.std, truth))
    test_p, test_r = sample_poses(truth, args.test_poses, rng, workspace, physics)
    print(f"\nPose accuracy on {args.test_poses} other poses (direct kinematics from the true encoder readings):")
    print(accuracy_line("nominal", pose_accuracy(nominal, truth, test_p, test_r)))
    print(accuracy_line("calibrated", pose_accuracy(result.geometry, truth, test_p, test_r)))
    return 0 if result.success else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cable-calibration", description="Calibration of a 6-cable parallel robot.")
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="calibrate the paper's simulated robot from its nominal geometry")
    demo.add_argument("--params-file", help="ROS params file (default: the paper's robot)")
    demo.add_argument("--poses", type=int, default=100, help="poses used for identification (default 100)")
    demo.add_argument("--candidates", type=int, default=400, help="feasible candidate poses to select from (default 400)")
    demo.add_argument("--test-poses", type=int, default=200, help="poses for the accuracy check (default 200)")
    demo.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    demo.set_defaults(func=_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except CalibrationError as err:
        print(f"cable-calibration: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
