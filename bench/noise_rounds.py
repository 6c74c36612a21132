"""Benchmark: the noise scales' rounds job after job, and how close each lands to its fixed point.

The loop of :mod:`bench/identification_job.py` (its robots, rest poses and seed: ``--poses`` minus
``--new`` poses, a first identification from the nominal, then ``--new`` new poses a job),
run for ``--jobs`` successive jobs, each warm from the last installed fit and its noise
factors. Per job it prints the noise scales' rounds (the trial's, then the refit's), the
``identify()`` calls and their Levenberg-Marquardt iterations and the factors installed:
whether many rounds are a transient of the first identifications or the loop's steady state.

Per noise call (:func:`~cable_calibration.estimation.noise_components.identify_with_noise_scales`,
the trial's and the refit's) it also prints how far the call's result is from the fixed point
of the same call (the same observations and first fit) iterated to SETTLED = 1e-6 in at most
100 rounds: the largest |log f / f*| over the noise groups' factors, and the largest
geometry difference in the reference's standard deviations. With ``--base DIR`` (a checkout
of the previous main with its own ``.venv``) the same script runs there, in the same run, on
its own loop (its fits differ from the first job on, so its calls are its own).

Usage: python bench/noise_rounds.py [--jobs 6] [--poses 100] [--new 20] [--seed 7] [--robots paper eight_cable]
       [--base DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

import cable_calibration.estimation.noise_components as noise_components
import cable_calibration.online.trial as trial
from cable_calibration.io.settings import Settings
from cable_calibration.online.calibrator import Calibrator
from base_checkout import interpreter, run_json
from identification_job import ROBOTS, ROOT, rest_poses

REFERENCE = (1e-6, 100)  # SETTLED and MAX_ROUNDS of the reference iteration


class Recorder:
    """The noise calls' and identify() calls' figures of one job, wrapped where trial calls them."""

    def __init__(self):
        self.calls: list[dict] = []
        self.iterations: list[int] = []
        self._noise, self._identify = trial.identify_with_noise_scales, trial.identify
        trial.identify_with_noise_scales, trial.identify = self._noise_call, self._identify_call
        noise_components.identify = self._identify_call

    def _identify_call(self, *args, **kwargs):
        fit = self._identify(*args, **kwargs)
        self.iterations.append(fit.iterations)
        return fit

    def _noise_call(self, obs, first, **kwargs):
        fit, scales = self._noise(obs, first, **kwargs)
        self.calls.append(dict(rounds=scales.rounds, distance=self._distance(obs, first, kwargs, fit, scales.factors)))
        return fit, scales

    def _distance(self, obs, first, kwargs, fit, factors) -> tuple[float, float]:
        """(max |log f / f*|, max |geometry - geometry*| / std*) of a call's result against
        the same call iterated to the reference tolerance (its identify() calls not counted)."""
        saved = noise_components.SETTLED, noise_components.MAX_ROUNDS, noise_components.identify
        noise_components.SETTLED, noise_components.MAX_ROUNDS = REFERENCE
        noise_components.identify = self._identify
        try:
            ref, ref_scales = self._noise(obs, first, **kwargs)
        finally:
            noise_components.SETTLED, noise_components.MAX_ROUNDS, noise_components.identify = saved
        free = np.asarray(ref.free_indices)
        moved = (fit.geometry.to_vector() - ref.geometry.to_vector())[free] / ref.std[free]
        return float(np.max(np.abs(np.log(factors / ref_scales.factors)))), float(np.max(np.abs(moved)))


def series(name: str, jobs: int, poses: int, new: int, seed: int) -> list[dict]:
    """Each job's figures: the first from the nominal on ``poses - new`` poses, then ``new`` more a job."""
    settings = Settings.from_file(ROOT / "config" / ROBOTS[name][1])
    cal = Calibrator(settings.calibrator_config())
    dwells = rest_poses(name, settings, poses, seed)
    later = rest_poses(name, settings, new * jobs, seed + 1)
    shift = dwells[-1].start + (dwells[1].start - dwells[0].start)  # the later poses follow on, as spaced
    dwells += [dataclasses.replace(p, start=p.start + shift, end=p.end + shift) for p in later]
    cal.add_rest_poses(dwells[: poses - new])
    recorder, figures = Recorder(), []
    for j in range(jobs + 1):
        recorder.calls.clear()
        recorder.iterations.clear()
        job = cal.prepare()
        outcome = trial.run_job(job)
        decision = cal.apply(outcome)
        figures.append(
            dict(
                calls=list(recorder.calls),
                iterations=list(recorder.iterations),
                accepted=bool(decision.accepted),
                factors=[round(float(f), 4) for f in cal.noise_factors],
            )
        )
        cal.add_rest_poses(dwells[poses - new + new * j : poses + new * j])
    return figures


def print_series(name: str, ours: list[dict], base: list[dict] | None) -> None:
    print(f"\n{name}: job, noise rounds (trial, refit), identify() calls = LM iterations, factors installed;")
    print("  each noise call's distance from its fixed point: max |log f/f*|, max |geometry - geometry*|/sd*")
    for label, figures in (("this checkout", ours), ("previous main", base)):
        if figures is None:
            continue
        print(f"  {label}:")
        for j, job in enumerate(figures):
            rounds = [c["rounds"] for c in job["calls"]]
            near = "  ".join(f"{c['distance'][0]:.1e} {c['distance'][1]:.1e}" for c in job["calls"])
            print(
                f"    job {j}: rounds {rounds}, {len(job['iterations'])} calls = {sum(job['iterations'])} iterations, "
                f"factors {job['factors']}, accepted {job['accepted']}; distance {near}"
            )
        later = figures[1:]
        print(
            f"    jobs 1-{len(later)}: {sum(len(j['iterations']) for j in later)} identify() calls, "
            f"{sum(sum(j['iterations']) for j in later)} LM iterations"
        )


def run_base(base: Path, args) -> dict:
    """This script run in ``base`` with its own interpreter: its figures, as JSON."""
    command = [interpreter(base), str(Path(__file__).resolve()), "--json"]
    command += ["--jobs", str(args.jobs), "--poses", str(args.poses), "--new", str(args.new)]
    command += ["--seed", str(args.seed), "--robots", *args.robots]
    return run_json(base, command)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=6, help="jobs after the first")
    parser.add_argument("--poses", type=int, default=100, help="the window's poses")
    parser.add_argument("--new", type=int, default=20, help="new poses a job")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--robots", nargs="+", choices=list(ROBOTS), default=list(ROBOTS))
    parser.add_argument("--base", type=Path, help="a checkout of the previous main with its own .venv")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON (how --base reads them)")
    args = parser.parse_args()
    figures = {name: series(name, args.jobs, args.poses, args.new, args.seed) for name in args.robots}
    if args.json:
        json.dump(figures, sys.stdout)
        return
    base = run_base(args.base, args) if args.base is not None else {}
    for name in args.robots:
        print_series(name, figures[name], base.get(name))


if __name__ == "__main__":
    main()
