"""Benchmark: rest poses needed to reach a target accuracy by (a) random feasible poses, (b) a
condition-number design from a large random pool, (c) the plan, (d) on-line guidance.

In simulation from the simulator's world (:mod:`cable_calibration.sim.world`: the real
robot's cable paths, stretch and tensions computed its own way), for the paper's robot and
the eight-cable pulley robot, each rest pose the mean of 100 samples (dwell-level noise:
1 um, 1.7 urad; the eight-cable robot's force sensors 0.5 N). Accuracy: the RMS platform
position error of the direct kinematics on 300 fresh workspace poses of the real robot with
the estimated geometry (both in the frame convention: frames aligned by the anchors that
define it, :mod:`cable_calibration.sim.accuracy`). After each new rest pose (from the 10th)
the geometry is identified again (the prior of the params file; warm-started from the last
converged estimate and its poses, from the nominal until one converges).

- (a) random feasible poses of the real robot, in the order drawn;
- (b) the condition-number design (greedy on the scaled condition number at the nominal)
  from the plan's candidates (``--pool`` random poses feasible at every geometry of its
  ensemble);
- (c) the plan, made at the nominal as ``cable-calibration plan`` makes it (the greedy
  I-optimal design over an ensemble of 4 geometries at 0.4 prior standard deviations, with
  the params file's ``workspace.tension_margin``); its first k poses are its plan of k;
- (d) on-line guidance: the first 10 poses of (a), then the first suggestion refreshed after
  each new rest pose, at the geometry in use (the last converged estimate) on the poses so
  far: what the node publishes on ``~/next_poses``.

A planned or suggested pose the real robot cannot hold (a tension out of limits) is skipped
(counted). One realization of the noise makes the error at a pose count a random variable
(its RMS over the 300 test poses varies by a factor of 3 between realizations at the same
design), so each method runs ``--runs`` times per seed, each with its own noise (and its own
random poses for (a) and (d)); the error at a count is the RMS over the runs, and the count
needed is the first at which it is at or below the target. The count at which the
criterion at the true geometry (the expected error of the same poses, no noise) reaches the
target is printed beside it. The predicted error (each fit's own covariance, prior
included, over the test poses) is held against the true one at a fixed count (RMS over
seeds and runs). Seeds: the median count and the range over them.

The robustness part judges 30-pose plans made at the nominal for ensembles of 1, 4 and 8
geometries (at 0.4 and 1 prior standard deviations; the 4 also without the D-optimal start)
by the expected error at the true geometry, against random poses, the condition-number
design and a plan made at the truth itself.

Usage: python bench/guidance.py [--seeds 5] [--runs 3] [--robots paper eight_cable]
[--methods random condition plan guidance] [--pool 2000] [--parts needed robustness timing]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy loads BLAS

import argparse  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass, field, replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from cable_calibration.errors import InputError  # noqa: E402
from cable_calibration.estimation.identification import identify  # noqa: E402
from cable_calibration.estimation.observability import information_factors, select_poses  # noqa: E402
from cable_calibration.io.settings import Settings  # noqa: E402
from cable_calibration.model import eight_cable_robot, paper_robot  # noqa: E402
from cable_calibration.model.measurement import Observations  # noqa: E402
from cable_calibration.model.workspace_poses import sample_poses  # noqa: E402
from cable_calibration.online.calibrator import Calibrator  # noqa: E402
from cable_calibration.online.rest_poses import RestPose  # noqa: E402
from cable_calibration.online.trial import run_job  # noqa: E402
from cable_calibration.planning.campaign import CampaignRequest, design, plan_campaign  # noqa: E402
from cable_calibration.planning.criterion import pose_error_model, predicted_error, prior_information  # noqa: E402
from cable_calibration.planning.guidance import GuidanceJob, suggest  # noqa: E402
from cable_calibration.planning.selection import greedy  # noqa: E402
from cable_calibration.sim.accuracy import pose_accuracy  # noqa: E402
from cable_calibration.sim.simulation import measure  # noqa: E402
from cable_calibration.sim.world import World  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = 100  # samples averaged per rest pose
TENSION_NOISE = 0.5  # N, force sensors of the elastic robot
TEST_POSES = 300
START = 10  # random poses guidance starts from, and the first pose count identified
METHODS = ("random", "condition", "plan", "guidance")
# The robustness part's ensembles: (label, geometries, spread in prior standard deviations).
ENSEMBLES = (("nominal alone", 1, 0.0), ("4 at 0.4 sd", 4, 0.4), ("8 at 0.4 sd", 8, 0.4), ("8 at 1 sd", 8, 1.0))


@dataclass(frozen=True)
class Robot:
    """A bundled robot as the benchmark runs it: its params file's settings, the simulated
    truth and world, the target (m, RMS position error), the most poses a sequence may take,
    and the count at which the predicted error is judged."""

    name: str
    settings: Settings
    truth: object
    world: World
    stiffness: np.ndarray | None
    target: float
    max_poses: int
    judge_at: int


def robots(names) -> list[Robot]:
    table = {
        "paper": (paper_robot, "paper_robot.yaml", 0.1e-3, 60, 40),
        "eight_cable": (eight_cable_robot, "eight_cable_robot.yaml", 0.25e-3, 80, 60),
    }
    out = []
    for name in names:
        module, config, target, cap, judge_at = table[name]
        settings = Settings.from_file(ROOT / "config" / config)
        truth = module.true_geometry(settings.convention())
        world = World(truth, settings.stiffness(), settings.physics())
        out.append(Robot(name, settings, truth, world, settings.stiffness(), target, cap, judge_at))
    return out


class Trial:
    """One seed of one robot: its settings as engine objects, the test poses with the real
    robot's readings at them (once), and the criterion at the true geometry over them."""

    def __init__(self, robot: Robot, seed: int):
        self.robot, self.seed = robot, seed
        self.rng = np.random.default_rng(seed)
        s = robot.settings
        self.nominal, self.options = s.nominal(), s.identification_options()
        self.workspace, self.physics, self.convention = s.workspace(), s.physics(), s.convention()
        self.free = self.convention.free(self.nominal.layout)
        self.prior = prior_information(self.options.prior.sigma[self.free])
        self.sigmas = s.sensors().sample_sigmas / np.sqrt(SAMPLES)
        self.test = sample_poses(robot.truth, TEST_POSES, self.rng, self.workspace, self.physics)
        self.test_measured = robot.world.measure(*self.test)
        self.truth_model = pose_error_model(robot.truth, *self.test, self.free)

    def holds(self, position, rotation) -> np.ndarray:
        """Which poses the real robot can hold."""
        return self.physics.feasible(self.robot.truth, position, rotation)

    def error(self, geometry) -> float:
        r = self.robot
        acc = pose_accuracy(
            geometry, r.truth, *self.test, world=r.world, stiffness=r.stiffness, measured=self.test_measured
        )
        return acc.position_rms

    def predicted(self, result, obs: Observations) -> float:
        """The predicted RMS position error of a fit over the test poses (its covariance at
        its own geometry, the prior included)."""
        g = result.geometry
        f = information_factors(g, result.position, result.rotation, obs.sigmas, obs.stretch)[:, :, self.free]
        info = self.prior + np.einsum("nki,nkj->ij", f, f)
        return predicted_error(pose_error_model(g, *self.test, self.free), info).position


@dataclass
class Run:
    """One run of a method: where its poses come from (``next_pose(run)``: (position (3,),
    rotation (3, 3)) or None), its own noise, and what it has so far: the observations, the
    true poses, the last fit and the geometry in use, the information the poses give at the
    true geometry (for the expected error), the poses skipped."""

    trial: Trial
    next_pose: object
    rng: np.random.Generator
    obs: Observations | None = None
    result: object = None
    geometry: object = None
    info_truth: np.ndarray | None = None
    skipped: int = 0
    judged: tuple[float, float] | None = field(default=None)

    def __len__(self) -> int:
        return 0 if self.obs is None else len(self.obs)

    def step(self) -> tuple[float, float] | None:
        """The next pose the real robot can hold, measured and fitted: (true error, expected
        error at the true geometry), or None before the START-th pose or when the source is
        dry."""
        t, robot = self.trial, self.trial.robot
        while True:
            pose = self.next_pose(self)
            if pose is None:
                return None
            position, rotation = pose[0][None], pose[1][None]
            if t.holds(position, rotation)[0]:
                break
            self.skipped += 1
        noise = TENSION_NOISE if robot.stiffness is not None else 0.0
        new = measure(robot.truth, position, rotation, self.rng, robot.settings.noise(), SAMPLES, robot.world, noise)
        f = information_factors(robot.truth, position, rotation, t.sigmas)[0][:, t.free]
        self.info_truth = (t.prior if self.info_truth is None else self.info_truth) + f.T @ f
        self.obs = new if self.obs is None else _joined(self.obs, new)
        if len(self) < START:
            return None
        self._fit()
        expected = predicted_error(t.truth_model, self.info_truth).position
        return t.error(self.result.geometry), expected

    def _fit(self) -> None:
        """Identify on every pose so far, warm-started from the last fit (its poses, the new
        one from the pose nearest in readings) or from home."""
        t = self.trial
        start = self.geometry if self.geometry is not None else t.nominal
        p0 = r0 = None
        if self.result is not None:
            old = self.obs.readings[:-1]
            near = int(np.argmin(np.linalg.norm(old - self.obs.readings[-1], axis=1)))
            p0 = np.vstack([self.result.position, self.result.position[near][None]])
            r0 = np.concatenate([self.result.rotation, self.result.rotation[near][None]])
        home = t.workspace.home(t.nominal)
        kw = dict(convention=t.convention, options=t.options, position0=p0, rotation0=r0, home=home)
        self.result = identify(self.obs, start, **kw)
        if self.result.success:
            self.geometry = self.result.geometry

    def judge(self) -> None:
        self.judged = (self.trial.error(self.result.geometry), self.trial.predicted(self.result, self.obs))


def _joined(a: Observations, b: Observations) -> Observations:
    stretch = None if a.stretch is None else np.vstack([a.stretch, b.stretch])
    return Observations(np.vstack([a.values, b.values]), np.vstack([a.sigmas, b.sigmas]), a.sensors, stretch)


def listed(position: np.ndarray, rotation: np.ndarray):
    """``next_pose`` of a fixed sequence."""
    poses = iter(zip(position, rotation))
    return lambda _run: next(poses, None)


def guided(start: tuple[np.ndarray, np.ndarray]):
    """``next_pose`` of on-line guidance: the ``start`` poses, then the suggestions refreshed
    after each new rest pose, the first of each refresh (the next of the same refresh where
    the real robot cannot hold it; a new refresh, of other candidates, when it can hold none
    of them: a controller asking again)."""
    first = listed(*start)
    left: list = []
    refreshed = [-1]  # the pose count of the last refresh

    def next_pose(run: Run):
        pose = first(run)
        if pose is not None:
            return pose
        if len(run) == refreshed[0] and left:  # no new rest pose since the last refresh: its next suggestion
            return left.pop(0)
        s = suggest(_guidance_job(run))
        left[:] = list(zip(s.position[1:], s.rotation[1:]))
        refreshed[0] = len(run)
        return s.position[0], s.rotation[0]

    return next_pose


def _guidance_job(run: Run) -> GuidanceJob:
    """The node's guidance job: the geometry in use, the window's factors at it."""
    t, r, obs = run.trial, run.result, run.obs
    geometry = run.geometry if run.geometry is not None else t.nominal
    f = information_factors(geometry, r.position, r.rotation, obs.sigmas, obs.stretch)[:, :, t.free]
    prior_sigma = t.options.prior.sigma[t.free]
    seed = int(run.rng.integers(2**31))
    fitted = run.geometry is not None  # else the nominal, off by the prior
    return GuidanceJob(geometry, t.free, f, prior_sigma, t.sigmas, t.workspace, t.physics, seed=seed, fitted=fitted)


def designs(trial: Trial, n: int, pool: int):
    """The plan's poses in the order of its greedy design (its first k are its plan of k) and
    the condition-number design's from the same candidates, n each."""
    made = design(_request(trial, n, pool), trial.rng)
    cond = select_poses(made.scenarios[0].factors, n, "condition")
    return (made.position[made.chosen], made.rotation[made.chosen]), (made.position[cond], made.rotation[cond])


@dataclass(frozen=True)
class Outcome:
    """A method on one seed: the count needed by the true error (RMS over the runs) and by
    the expected error at the true geometry (None: not within the cap), the (true,
    predicted) errors of each run at the judging count, and the poses skipped."""

    needed: int | None
    expected: int | None
    judged: list
    skipped: int


def lockstep(runs: list[Run], robot: Robot) -> Outcome:
    """Step the runs together until the RMS over them of the true and of the expected error
    are both at or below the target and the judging count is in (or the cap)."""
    needed = expected = None
    while max(len(r) for r in runs) < robot.max_poses:
        steps = [r.step() for r in runs]
        n = len(runs[0])
        if any(s is None for s in steps):
            if all(len(r) < START for r in runs):
                continue
            break  # a source ran dry
        true = float(np.sqrt(np.mean([s[0] ** 2 for s in steps])))
        exp = float(np.sqrt(np.mean([s[1] ** 2 for s in steps])))
        needed = n if needed is None and true <= robot.target else needed
        expected = n if expected is None and exp <= robot.target else expected
        if n == robot.judge_at:
            for r in runs:
                r.judge()
        if needed is not None and expected is not None and n >= robot.judge_at:
            break
    for r in runs:
        if r.judged is None:
            r.judge()
    return Outcome(needed, expected, [r.judged for r in runs], sum(r.skipped for r in runs))


def run_seed(robot: Robot, seed: int, args) -> dict[str, Outcome]:
    trial = Trial(robot, seed)
    rngs = {m: [np.random.default_rng([seed, k, r]) for r in range(args.runs)] for k, m in enumerate(METHODS)}
    random_poses = [
        sample_poses(robot.truth, robot.max_poses, rng, trial.workspace, trial.physics) for rng in rngs["random"]
    ]
    sources = {
        "random": [listed(*poses) for poses in random_poses],
        "guidance": [guided((p[:START], r[:START])) for p, r in random_poses],
    }
    if {"plan", "condition"} & set(args.methods):
        t0 = time.process_time()
        plan, cond = designs(trial, robot.max_poses, args.pool)
        print(f"    (designs of {robot.max_poses} poses: {time.process_time() - t0:.1f} s CPU)", flush=True)
        sources["plan"] = [listed(*plan) for _ in range(args.runs)]
        sources["condition"] = [listed(*cond) for _ in range(args.runs)]
    out = {}
    for m in args.methods:
        runs = [Run(trial, source, rng) for source, rng in zip(sources[m], rngs[m])]
        out[m] = lockstep(runs, robot)
    return out


def needed(args) -> None:
    for robot in robots(args.robots):
        print(
            f"\n{robot.name}: target {robot.target * 1e3:.3g} mm RMS position error on {TEST_POSES} fresh poses, "
            f"{args.runs} runs per seed (predicted against true at {robot.judge_at} poses)",
            flush=True,
        )
        results: dict[str, list[Outcome]] = {m: [] for m in args.methods}
        for seed in range(args.seeds):
            t0 = time.perf_counter()
            got = run_seed(robot, seed, args)
            for m in args.methods:
                results[m].append(got[m])
            words = ", ".join(f"{m} {_count(got[m].needed, robot.max_poses)}" for m in args.methods)
            print(f"  seed {seed}: {words} ({time.perf_counter() - t0:.0f} s)", flush=True)
        _table(results, robot.max_poses)


def _count(n, cap) -> str:
    return str(n) if n is not None else f">{cap}"


def _counts(values, cap) -> tuple[float, str]:
    counts = np.array([v if v is not None else np.inf for v in values], dtype=float)
    median = float(np.median(counts))
    span = f"{_count(_int(counts.min()), cap)}-{_count(_int(counts.max()), cap)}"
    return median, f"{_count(_int(median), cap)} ({span})"


def _table(results: dict[str, list[Outcome]], cap: int) -> None:
    """Per method: the median count needed (range over seeds) against random poses, by the
    true error and by the expected one; the RMS of the true error over that of the predicted
    one over seeds and runs (and the range of each run's ratio); the poses skipped."""
    print(f"  {'method':<10}{'needed':>14}{'vs random':>11}{'expected':>14}{'true/predicted':>28}{'skipped':>9}")
    base = None
    for m, rows in results.items():
        median, words = _counts([r.needed for r in rows], cap)
        _, expected = _counts([r.expected for r in rows], cap)
        base = median if m == "random" else base
        pairs = np.array([p for r in rows for p in r.judged])
        overall = float(np.sqrt(np.mean(pairs[:, 0] ** 2) / np.mean(pairs[:, 1] ** 2)))
        ratio = pairs[:, 0] / pairs[:, 1]
        versus = f"{(median / base - 1) * 100:+.0f} %" if base and np.isfinite(median) and np.isfinite(base) else "-"
        judged = f"{overall:.2f} (each {ratio.min():.2f}-{ratio.max():.2f})"
        print(f"  {m:<10}{words:>14}{versus:>11}{expected:>14}{judged:>28}{sum(r.skipped for r in rows):>9d}")


def _int(x):
    return None if not np.isfinite(x) else int(round(x))


def robustness(args) -> None:
    """How a plan made at the nominal holds for the real robot: plans of 30 poses made for
    the :data:`ENSEMBLES` (and the 4 I-optimal from the first pose; an ensemble with too few
    candidates feasible at all its geometries is said and left out), each visited by the real robot (the poses it cannot
    hold skipped), judged by the expected error at the true geometry (the criterion there,
    no noise) against random poses, the condition-number design and a plan made at the true
    geometry itself; medians over seeds."""
    n = 30
    for robot in robots(args.robots):
        rows: dict[str, list] = {}
        for seed in range(args.seeds):
            trial = Trial(robot, seed)
            for label, robust, spread in ENSEMBLES:
                request = _request(trial, n, args.pool, robust=robust, spread=spread)
                try:
                    made = design(request, trial.rng)
                except InputError as err:  # too few candidates feasible at every geometry
                    print(f"  seed {seed}, {label}: {err}", flush=True)
                    continue
                chosen = made.position[made.chosen], made.rotation[made.chosen]
                rows.setdefault(label, []).append(_expected(trial, *chosen))
                if robust == 4:
                    rows.setdefault("random", []).append(_expected(trial, made.position[:n], made.rotation[:n]))
                    i_only = greedy(made.scenarios, n, "i_optimal", d_start=False)  # no D-optimal start
                    rows.setdefault("4, I from pose 1", []).append(
                        _expected(trial, made.position[i_only], made.rotation[i_only])
                    )
                    cond = select_poses(made.scenarios[0].factors, n, "condition")
                    rows.setdefault("condition", []).append(_expected(trial, made.position[cond], made.rotation[cond]))
            oracle = design(replace(_request(trial, n, args.pool, robust=1), geometry=robot.truth), trial.rng)
            rows.setdefault("at the truth", []).append(
                _expected(trial, oracle.position[oracle.chosen], oracle.rotation[oracle.chosen])
            )
        print(f"{robot.name}: {n} poses planned at the nominal, visited by the real robot ({args.seeds} seeds)")
        print(f"  (no candidates: {', '.join(label for label, *_ in ENSEMBLES if label not in rows) or 'none'})")
        for label, got in rows.items():
            error, skipped = np.median(np.array(got), axis=0)
            print(f"  {label:<14} expected position error {error * 1e3:.4f} mm, {skipped:.0f} poses skipped")


def _request(trial: Trial, n: int, pool: int, **kw) -> CampaignRequest:
    return CampaignRequest(
        trial.nominal,
        trial.options.prior.sigma,
        trial.sigmas,
        n,
        trial.convention,
        trial.workspace,
        trial.physics,
        pool=pool,
        **kw,
    )


def _expected(trial: Trial, position, rotation) -> tuple[float, int]:
    """The expected RMS position error at the true geometry of the poses the real robot can
    hold, and how many it cannot."""
    keep = trial.holds(position, rotation)
    f = information_factors(trial.robot.truth, position[keep], rotation[keep], trial.sigmas)[:, :, trial.free]
    info = trial.prior + np.einsum("nki,nkj->ij", f, f)
    return predicted_error(trial.truth_model, info).position, int((~keep).sum())


def timing(args) -> None:
    """A 30-pose plan's time, and a refresh of the suggestions against the node's
    identification job (trial fit, noise scales, validation, covariance, refit) at 100 poses."""
    for robot in robots(args.robots):
        trial = Trial(robot, 0)
        t0 = time.process_time()
        plan_campaign(_request(trial, 30, args.pool), trial.rng)
        t_plan = time.process_time() - t0
        position, rotation = sample_poses(robot.truth, 100, trial.rng, trial.workspace, trial.physics)
        noise = TENSION_NOISE if robot.stiffness is not None else 0.0
        obs = measure(robot.truth, position, rotation, trial.rng, robot.settings.noise(), SAMPLES, robot.world, noise)
        t_identify = _job_seconds(robot, obs, position, rotation)
        result = identify(obs, trial.nominal, home=trial.workspace.home(trial.nominal), options=trial.options)
        f = information_factors(result.geometry, result.position, result.rotation, obs.sigmas, obs.stretch)
        job = GuidanceJob(
            result.geometry,
            trial.free,
            f[:, :, trial.free],
            trial.options.prior.sigma[trial.free],
            trial.sigmas,
            trial.workspace,
            trial.physics,
        )
        t0 = time.process_time()
        for seed in range(3):
            suggest(replace(job, seed=seed))
        t_refresh = (time.process_time() - t0) / 3
        print(
            f"{robot.name}: a 30-pose plan {t_plan:.1f} s CPU; at 100 poses a refresh of the suggestions "
            f"{t_refresh * 1e3:.0f} ms CPU against {t_identify * 1e3:.0f} ms for the node's identification job",
            flush=True,
        )


def _job_seconds(robot: Robot, obs: Observations, position, rotation) -> float:
    """CPU seconds of the node's identification job on these rest poses (a first one, from
    the nominal)."""
    cal = Calibrator(robot.settings.calibrator_config())
    tensions = robot.world.measure(position, rotation)[1] if robot.stiffness is not None else None
    poses = [
        RestPose(
            start=10.0 * i,
            end=10.0 * i + 2.0,
            values=obs.values[i],
            sigmas=obs.sigmas[i],
            counts=np.full(obs.sensors.rows, SAMPLES),
            n_cables=robot.truth.n_cables,
            tensions=None if tensions is None else tensions[i],
        )
        for i in range(len(obs))
    ]
    cal.add_rest_poses(poses)
    job = cal.prepare()
    t0 = time.process_time()
    run_job(job)
    return time.process_time() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--runs", type=int, default=3, help="runs per seed, each with its own noise")
    parser.add_argument("--robots", nargs="+", choices=["paper", "eight_cable"], default=["paper", "eight_cable"])
    parser.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
    parser.add_argument("--pool", type=int, default=2000, help="candidates of the plan and the condition design")
    parts = {"needed": needed, "robustness": robustness, "timing": timing}
    parser.add_argument("--parts", nargs="+", choices=list(parts), default=list(parts))
    args = parser.parse_args()
    for name in args.parts:
        print()
        parts[name](args)


if __name__ == "__main__":
    main()
