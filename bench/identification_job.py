"""Benchmark: what one identification job costs, step by step, against one ``identify()``.

The job is the node's (:func:`cable_calibration.online.trial.run_job`): the trial fit with its
noise scales, the held-out scoring, the information and covariance, the acceptance rules and
the refit on every pose. Set up as the loop meets it: a calibrator of the bundled params file
takes ``--poses`` minus ``--new`` simulated rest poses (each the mean of 100 samples, the
simulator's world: pulley wraps, stretch), identifies once from the nominal and installs the
result; then ``--new`` more poses arrive and the job timed is the next one (window full,
those poses unseen, a warm start from the geometry in use). One ``identify()``: the same
window's observations fitted from the geometry in use and its poses, as the job's first fit.

Prints per robot (the paper's and the eight-cable one): each step of the job (its calls, CPU
time, share of the job), inside them the ``identify()`` calls and the noise scales'
estimates, and the ratio job / one ``identify()``. With ``--base DIR`` (a checkout of the
previous main with its own ``.venv``) the same script runs there too, in the same run, and
the ratio of the two jobs is printed, and the pickled size of the outcome the node's
identification process sends back (``trial.for_parent``). Times are CPU time (``time.process_time``), medians of
``--repeats`` repeats. BLAS runs as the replay and the command line run it, with OpenBLAS's
own thread count (one per core), unless ``--blas-threads N`` sets it for the process (1: as
the node's worker runs). That is the gap issue 19 found between this benchmark (then always
on one thread) and the replay's identifications: a job of the replay cost 25 x this one's.
Since then the job and ``identify()`` limit BLAS to one thread themselves
(:mod:`cable_calibration.estimation.blas_threads`), whatever the process's setting. The
noise scales' rounds (:func:`~cable_calibration.estimation.noise_components.identify_with_noise_scales`:
the trial's, then the refit's) are printed too: a job whose rounds reach the cap costs more.

Usage: python bench/identification_job.py [--poses 100] [--new 20] [--repeats 5] [--robots paper eight_cable]
       [--blas-threads N] [--base DIR]
"""

from __future__ import annotations

import os

import sys

if "--blas-threads" in sys.argv[:-1]:  # before numpy loads BLAS
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[_var] = sys.argv[sys.argv.index("--blas-threads") + 1]

import argparse  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import pickle  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import cable_calibration  # noqa: E402
import cable_calibration.estimation.identification as identification  # noqa: E402
import cable_calibration.estimation.noise_components as noise_components  # noqa: E402
import cable_calibration.online.trial as trial  # noqa: E402
from cable_calibration.estimation.identification import identify  # noqa: E402
from cable_calibration.io.settings import Settings  # noqa: E402
from cable_calibration.model import eight_cable_robot, paper_robot  # noqa: E402
from cable_calibration.model.workspace_poses import sample_poses  # noqa: E402
from cable_calibration.online.calibrator import Calibrator  # noqa: E402
from cable_calibration.online.rest_poses import RestPose  # noqa: E402
from cable_calibration.sim.simulation import measure  # noqa: E402
from cable_calibration.sim.world import World  # noqa: E402
from base_checkout import run_json  # noqa: E402

ROOT = Path(cable_calibration.__file__).resolve().parents[1]  # the checkout that runs: its params files
SAMPLES = 100  # sensor samples averaged per rest pose
TENSION_NOISE = 0.5  # N, force sensors of the elastic robot
ROBOTS = {"paper": (paper_robot, "paper_robot.yaml"), "eight_cable": (eight_cable_robot, "eight_cable_robot.yaml")}
# The job's steps, as run_job calls them (inclusive CPU time each), and inside them the
# calls counted on their own (the identifications, the noise scales' estimates), and inside
# each identify() what it costs beyond its Levenberg-Marquardt iterations: the starting
# poses (each fitted with the start geometry fixed) and the end (covariance, status).
STEPS = ("_identifiable", "_fit", "_score_held_out", "information_at", "_misfit", "judge", "_refit", "explain")
INSIDE = {
    "identify": (trial, noise_components),
    "variance_estimate": (noise_components,),  # the noise scales' estimates (the previous main's: group_factors)
    "group_factors": (noise_components,),
    "_starting_point": (identification,),
    "_finish": (identification,),
}
ROUNDS = "identify_with_noise_scales"  # its rounds are counted (the trial's, then the refit's)


class Meter:
    """CPU time and calls of named functions, wrapped where the job's modules call them."""

    def __init__(self):
        self.calls: dict[str, int] = {}
        self.seconds: dict[str, float] = {}
        self.rounds: list[int] = []
        self.iterations: list[int] = []  # the Levenberg-Marquardt iterations of each identify() call
        self.estimates: list[list[float]] = []  # each noise estimate's plain factors, one per noise group
        original = getattr(trial, ROUNDS)

        @functools.wraps(original)
        def counted(*args, **kwargs):
            fit, scales = original(*args, **kwargs)
            self.rounds.append(scales.rounds)
            return fit, scales

        setattr(trial, ROUNDS, counted)

    def wrap(self, name: str, modules) -> None:
        for module in modules:
            original = getattr(module, name, None)
            if original is not None:
                setattr(module, name, self._timed(name, original))

    def _timed(self, name, original):
        @functools.wraps(original)
        def timed(*args, **kwargs):
            t0 = time.process_time()
            try:
                out = original(*args, **kwargs)
            finally:
                self.calls[name] = self.calls.get(name, 0) + 1
                self.seconds[name] = self.seconds.get(name, 0.0) + time.process_time() - t0
            if name == "identify":
                self.iterations.append(out.iterations)
            elif name in ("variance_estimate", "group_factors"):
                self.estimates.append([round(float(f), 4) for f in out[0]])
            return out

        return timed

    def reset(self) -> None:
        self.calls.clear()
        self.seconds.clear()
        self.rounds.clear()
        self.iterations.clear()
        self.estimates.clear()

    def snapshot(self) -> tuple[dict, dict, list, list, list]:
        return dict(self.calls), dict(self.seconds), list(self.rounds), list(self.iterations), list(self.estimates)


def rest_poses(name: str, settings: Settings, n: int, seed: int) -> list[RestPose]:
    """``n`` simulated rest poses of robot ``name`` (feasible, random), stamped 10 s apart."""
    module = ROBOTS[name][0]
    truth = module.true_geometry(settings.convention())
    world = World(truth, settings.stiffness(), settings.physics())
    rng = np.random.default_rng(seed)
    position, rotation = sample_poses(truth, n, rng, settings.workspace(), settings.physics())
    elastic = settings.stiffness() is not None
    noise = TENSION_NOISE if elastic else 0.0
    obs = measure(truth, position, rotation, rng, settings.noise(), SAMPLES, world, noise)
    tensions = world.measure(position, rotation)[1] if elastic else None
    return [
        RestPose(
            start=10.0 * i,
            end=10.0 * i + 2.0,
            values=obs.values[i],
            sigmas=obs.sigmas[i],
            counts=np.full(obs.sensors.rows, SAMPLES),
            n_cables=truth.n_cables,
            tensions=None if tensions is None else tensions[i],
        )
        for i in range(n)
    ]


def steady_job(name: str, poses: int, new: int, seed: int):
    """The calibrator's job once ``new`` poses arrived after a first accepted identification."""
    settings = Settings.from_file(ROOT / "config" / ROBOTS[name][1])
    cal = Calibrator(settings.calibrator_config())
    dwells = rest_poses(name, settings, poses, seed)
    cal.add_rest_poses(dwells[: poses - new])
    decision = cal.apply(trial.run_job(cal.prepare()))
    if not decision.accepted:
        raise RuntimeError(f"{name}: the first identification was not accepted: {decision}")
    cal.add_rest_poses(dwells[poses - new :])
    return cal.prepare()


def measure_robot(name: str, poses: int, new: int, repeats: int, seed: int) -> dict:
    """The job's steps and its time, and one identify()'s, medians over ``repeats``."""
    job = steady_job(name, poses, new, seed)
    meter = Meter()
    for step in STEPS:
        meter.wrap(step, (trial,))
    for inner, modules in INSIDE.items():
        meter.wrap(inner, modules)
    runs, jobs, singles, single_runs = [], [], [], []
    for _ in range(repeats):
        meter.reset()
        t0 = time.process_time()
        outcome = trial.run_job(job)
        jobs.append(time.process_time() - t0)
        runs.append(meter.snapshot())
        meter.reset()
        t0 = time.process_time()
        fit = identify(
            job.observations, job.current, position0=job.position, rotation0=job.rotation, options=job.options
        )
        singles.append(time.process_time() - t0)
        single_runs.append((meter.snapshot()[1], fit.iterations))
    k = int(np.argsort(jobs)[len(jobs) // 2])  # the median run's breakdown
    s = int(np.argsort(singles)[len(singles) // 2])
    return {
        "job": float(np.median(jobs)),
        "identify": float(np.median(singles)),
        "calls": runs[k][0],
        "seconds": runs[k][1],
        "rounds": runs[k][2],
        "iterations": runs[k][3],
        "estimates": runs[k][4],
        "single_seconds": single_runs[s][0],
        "single_iterations": single_runs[s][1],
        "breakdown_job": jobs[k],
        "breakdown_single": singles[s],
        "accepted": bool(outcome.decision.accepted),
        "window": len(job.observations),
        "bytes": outcome_bytes(outcome),
    }


def outcome_bytes(outcome) -> dict:
    """The pickled size of the outcome without its job (``whole``) and of what the node's
    identification process sends back (``sent``: ``trial.for_parent``, where it exists)."""
    size = functools.partial(pickle.dumps, protocol=pickle.HIGHEST_PROTOCOL)
    whole = len(size(replace(outcome, job=None)))
    send = getattr(trial, "for_parent", None)
    return {"whole": whole, "sent": whole if send is None else len(size(send(outcome)))}


def print_robot(name: str, ours: dict, base: dict | None) -> None:
    total = ours["breakdown_job"]
    print(f"\n{name}: a job at {ours['window']} poses (accepted: {ours['accepted']}), noise rounds {ours['rounds']}")
    print(f"  {'step':<20} {'calls':>5} {'CPU ms':>8} {'share':>6}")
    listed = 0.0
    for step in STEPS + tuple(INSIDE):
        if step not in ours["calls"]:
            continue
        seconds = ours["seconds"][step]
        inside = step in INSIDE
        listed += 0.0 if inside else seconds
        label = f"  ({step})" if inside else step
        print(f"  {label:<20} {ours['calls'][step]:>5} {seconds * 1e3:8.1f} {seconds / total:6.1%}")
    print(f"  {'other':<20} {'':>5} {(total - listed) * 1e3:8.1f} {(total - listed) / total:6.1%}")
    job, single = ours["job"], ours["identify"]
    print(f"  job {job * 1e3:.1f} ms, one identify() {single * 1e3:.1f} ms: ratio {job / single:.1f}x (target <= 4x)")
    print_iterations(ours)
    print(f"  noise estimates, round by round (plain factors per group): {ours['estimates']}")
    sizes = ours["bytes"]
    sent, whole = sizes["sent"] / 1e3, sizes["whole"] / 1e3
    print(f"  the outcome sent back {sent:.0f} KB (the whole outcome less its job {whole:.0f} KB)")
    if base is not None:
        b_job, b_single = base["job"], base["identify"]
        print(
            f"  previous main: job {b_job * 1e3:.1f} ms, one identify() {b_single * 1e3:.1f} ms, ratio "
            f"{b_job / b_single:.1f}x; this job is {b_job / job:.1f}x faster "
            f"(identify() {b_single / single:.2f}x); identify() calls {sum_calls(base)} -> {sum_calls(ours)}, "
            f"noise rounds {base.get('rounds')} -> {ours['rounds']}"
        )
        print(f"  previous main's noise estimates: {base.get('estimates', 'not recorded')}")
        if "bytes" in base:
            print(f"  previous main's outcome sent back {base['bytes']['sent'] / 1e3:.0f} KB")


def print_iterations(ours: dict) -> None:
    """The job's identify() calls against the one: their Levenberg-Marquardt iterations (the
    poses of the trial's calls are the window less its held-out ones), and what the one
    costs beyond them (its starting poses and its end)."""
    its, one = ours.get("iterations", []), ours.get("single_iterations")
    if not its or one is None:
        return
    seconds, total = ours["single_seconds"], ours["breakdown_single"]
    fixed = seconds.get("_starting_point", 0.0) + seconds.get("_finish", 0.0)
    print(
        f"  LM iterations: the job's identify() calls {its} = {sum(its)}, the one identify() {one}: "
        f"{sum(its) / one:.1f}x; the one's starting poses and end {fixed * 1e3:.1f} ms ({fixed / total:.0%})"
    )


def sum_calls(figures: dict) -> int:
    return figures["calls"].get("identify", 0)


def run_base(base: Path, args) -> dict:
    """This script run in ``base`` with its own interpreter: its figures, as JSON."""
    command = [str(base / ".venv" / "bin" / "python"), str(Path(__file__).resolve()), "--json"]
    command += ["--poses", str(args.poses), "--new", str(args.new), "--repeats", str(args.repeats)]
    command += ["--seed", str(args.seed), "--robots", *args.robots]
    command += [] if args.blas_threads is None else ["--blas-threads", str(args.blas_threads)]
    return run_json(base, command)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=100, help="the window's poses at the job")
    parser.add_argument("--new", type=int, default=20, help="poses arrived since the last identification")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--robots", nargs="+", choices=list(ROBOTS), default=list(ROBOTS))
    parser.add_argument("--blas-threads", type=int, help="BLAS threads of the process (default: OpenBLAS's own)")
    parser.add_argument("--base", type=Path, help="a checkout of the previous main with its own .venv")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON (how --base reads them)")
    args = parser.parse_args()
    figures = {}
    for name in args.robots:  # the base runs after, on the same jobs: the seed makes them
        figures[name] = measure_robot(name, args.poses, args.new, args.repeats, args.seed)
    if args.json:
        json.dump(figures, sys.stdout)
        return
    base = run_base(args.base, args) if args.base is not None else {}
    threads = "OpenBLAS's own" if args.blas_threads is None else args.blas_threads
    print(f"One identification job, CPU time, median of {args.repeats} repeats; the process's BLAS threads: {threads}")
    for name in args.robots:
        print_robot(name, figures[name], base.get(name))


if __name__ == "__main__":
    main()
