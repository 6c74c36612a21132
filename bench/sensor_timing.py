"""Identification time with today's sensor set (cables and two inclinometers), this checkout
against another, for the sensor-set benchmark (:mod:`sensor_sets` ``--parts timing``).

Run as a script it times, in the interpreter running it (so the checkout whose package that
interpreter imports), ``--repeats`` identifications of one simulated data set of ``--poses``
rest poses of a bundled robot (the paper's robot, or the eight-cable robot with its pulleys
and elastic cables from the simulator's world), from the nominal geometry under the default
prior, and prints one JSON line: the median and the least CPU time (``time.process_time``,
BLAS single-threaded as in the node's identification process; the least is the steadiest on a
shared machine, where caches and clocks suffer from the other processes), the fit's chi2/dof and its counts
(the same in both checkouts when they solve the same problem). :func:`compare_timing` runs it
under this checkout's interpreter and another's, alternately and in turn first, so both see
the same load.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy loads BLAS

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402


def time_identification(robot: str, poses: int, repeats: int) -> dict:
    """Median CPU seconds of ``repeats`` identifications of ``poses`` rest poses of ``robot``."""
    import numpy as np

    from cable_calibration.estimation.identification import IdentificationOptions, identify
    from cable_calibration.estimation.priors import prior_of
    from cable_calibration.model import eight_cable_robot as e8
    from cable_calibration.model import paper_robot
    from cable_calibration.model.robot import Physics, Workspace
    from cable_calibration.sim.simulation import simulate_calibration
    from cable_calibration.sim.world import World

    if robot == "eight":
        truth, nominal, workspace, physics = e8.true_geometry(), e8.nominal_geometry(), e8.workspace(), e8.physics()
        world = World(truth, np.full(8, e8.STIFFNESS), physics)
    else:
        truth, nominal, workspace, physics = (
            paper_robot.true_geometry(),
            paper_robot.nominal_geometry(),
            Workspace(),
            Physics(),
        )
        world = None
    rng = np.random.default_rng(5000)
    data = simulate_calibration(
        truth, nominal, 3 * poses, poses, rng, workspace=workspace, physics=physics, samples=100, world=world
    )
    options = IdentificationOptions(prior=prior_of(nominal))
    times = []
    for _ in range(repeats):
        start = time.process_time()
        result = identify(data.observations, nominal, home=workspace.home(nominal), options=options)
        times.append(time.process_time() - start)
    return {
        "seconds": statistics.median(times),
        "fastest": min(times),
        "chi2_dof": float(result.chi2_dof),
        "free": int(len(result.free_indices)),
        "poses": int(result.n_poses),
    }


def _child(python: str, robot: str, poses: int, repeats: int) -> dict:
    command = [
        python,
        str(Path(__file__).resolve()),
        "--robot",
        robot,
        "--poses",
        str(poses),
        "--repeats",
        str(repeats),
    ]
    out = subprocess.run(command, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def compare_timing(baseline: str | None, robots: list[str], poses: int, rounds: int, repeats: int = 30) -> None:
    """Print, per robot, this checkout's and ``baseline``'s times over ``rounds`` alternating
    child runs of ``repeats`` each (the median of their medians, and the least) and their
    ratios (target: at most 1.2)."""
    if baseline is None:
        raise SystemExit("--parts timing needs --baseline: a checkout with its own .venv")
    pythons = {"this": sys.executable, "baseline": str(Path(baseline) / ".venv" / "bin" / "python")}
    print(f"\nidentification at {poses} poses, cables and two inclinometers; CPU s, {rounds} rounds of {repeats}")
    for robot in robots:
        runs = {name: [] for name in pythons}
        for r in range(rounds):
            order = list(pythons.items()) if r % 2 == 0 else list(pythons.items())[::-1]  # neither always first
            for name, python in order:
                got = _child(python, robot, poses, repeats)
                runs[name].append(got)
                print(f"  {robot} round {r} {name}: {got}", flush=True)
        this, base = (statistics.median(g["seconds"] for g in runs[n]) for n in ("this", "baseline"))
        fast, base_fast = (min(g["fastest"] for g in runs[n]) for n in ("this", "baseline"))
        print(
            f"{robot}: median this {this:.4f} s, baseline {base:.4f} s, ratio {this / base:.3f}; least this "
            f"{fast:.4f} s, baseline {base_fast:.4f} s, ratio {fast / base_fast:.3f} (target <= 1.2)"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robot", choices=("paper", "eight"), default="paper")
    parser.add_argument("--poses", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    print(json.dumps(time_identification(args.robot, args.poses, args.repeats)))


if __name__ == "__main__":
    main()
