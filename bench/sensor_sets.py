"""Benchmark: the sensor sets a robot may carry, paired on the same rest poses, fresh poses and noise.

Parts (``--parts``):

- ``rows``: for the eight-cable pulley robot (swivelling pulleys, elastic cables whose
  tensions the driver measures) and the paper's six-cable robot, one row per sensor set: the
  cables alone (where m >= 7: six cables alone are refused), with one inclinometer, with two;
  on the pulley robot swivel encoders (1 mrad per sample), alone and with two inclinometers;
  two inclinometers with a laser tracker (15 um per sample), with motion capture (0.2 mm,
  0.1 deg); all of them. The rows are PAIRED: per seed, one pool of ``--pool`` feasible poses
  of the real robot (less those some set's robot cannot hold: :func:`held_by_every_set`), from
  which ``--poses`` are chosen once, D-optimally for the robot's smallest set (``--design-for
  smallest``: the cables alone, or one inclinometer on the paper robot; ``all``: the full set),
  and every set reads those same physical poses, with the same cable noise and the same fresh
  poses (:mod:`sensor_trials`). Then, for every set and each
  set it extends by one sensor kind, the per-seed ratio of their point errors.
- ``alone``: the cables alone on the eight-cable robot against issue 16's reference (0.043 mm),
  with the poses chosen by each ``--designs`` (``d_optimal``, the ``plan`` command's I-optimal
  design, ``random``) from pools of each ``--pools`` size (nested: the first 300 of the 2000),
  the pools drawn in each of ``--regions`` (``workspace``: the robot's configured one; ``H/V/DEG``:
  the centroid within +-H m across and +-V m up and down, +-DEG of tilt and of yaw), the fresh
  poses in ``--fresh-region`` (``workspace``, the robot's, by default; or ``H/V/DEG``); ``--known``:
  a row each with the ``offsets`` or A's tilt (``a-tilt``) held at the truth, what each unknown
  costs; ``--predict``: beside the Monte
  Carlo's point error, the one the fit's information predicts (:mod:`sensor_trials`).
- ``timing``: identification at ``--timing-poses`` (100) poses with today's set (cables and two
  inclinometers) of ``--timing-robots`` (the paper robot: the eight-cable robot's default prior
  on its radii differs between checkouts, so its problems differ), this tree against
  ``--baseline`` (another checkout with its own ``.venv``), alternately, in child processes
  (:mod:`sensor_timing`), the CPU time's median per run.

Data come from the simulator's world (:mod:`cable_calibration.sim.world`, the other sensors'
readings from :mod:`cable_calibration.sim.sensor_world`, the outside sensors where its
laboratory has them); each rest pose is the mean of ``--samples`` (200: 2 s dwells at 100 Hz)
samples of an encoder of ``--cable-noise`` (20 um) per sample and inclinometers of 0.001 deg.
The fit starts from ``--start`` (``oracle``: the truth, its radii the nominal ones, at the true poses;
``nominal``: the design from the workspace's home), under the default prior, the noise
components refitted; the pulley radii (``--radii``, a row each) ``held`` at the nominal or
estimated under a prior of that many millimetres (``0.1``: the default, a machined pulley);
``--true-radii``: the simulated robot's radii at the nominal (``nominal``: the reference's
case), its own (``real``: 0.5 mm sd) or that many millimetres off, alternately above and below.

Per row, over seeds: rest poses, chi2/dof, the RMS of error / reported standard deviation over
the free parameters (the truth in the same frame convention as the estimate: the same gauge),
the mean platform-point error on ``--fresh`` fresh poses (the model's direct kinematics from
the encoders' readings, its frame A aligned to the true one by the base points:
:func:`cable_calibration.sim.accuracy.platform_point_error`) with the nominal's beside it, and
the registration error of a tracker's or mocap's frame (the base points seen through the
estimated registration against the truth's, the largest of the set's:
:func:`cable_calibration.sim.accuracy.registration_error`).
Usage: python bench/sensor_sets.py [--parts rows alone timing] [--seeds 6] [--robots eight paper] [--sets ...]
[--radii held 0.1] [--designs d_optimal plan random] [--pools 300 2000] [--regions workspace 1.0/0.6/10]
[--fresh-region workspace] [--known none offsets a-tilt] [--predict] [--poses 80] [--samples 200] [--baseline PATH]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy loads BLAS

import argparse  # noqa: E402
from dataclasses import dataclass, replace  # noqa: E402

import numpy as np  # noqa: E402

from cable_calibration.estimation.identification import IdentificationOptions, Prior, identify  # noqa: E402
from cable_calibration.estimation.noise_components import identify_with_noise_scales  # noqa: E402
from cable_calibration.estimation.priors import prior_sigmas  # noqa: E402
from cable_calibration.model import eight_cable_robot, paper_robot  # noqa: E402
from cable_calibration.model.geometry import FrameConvention  # noqa: E402
from cable_calibration.model.robot import Noise, Physics, Workspace  # noqa: E402
from cable_calibration.model.sensors import SensorSet, default_sensors  # noqa: E402
from cable_calibration.model.sensors.inclinometers import Inclinometers  # noqa: E402
from cable_calibration.model.sensors.mocap import Mocap  # noqa: E402
from cable_calibration.model.sensors.swivels import SwivelEncoders  # noqa: E402
from cable_calibration.model.sensors.tracker import Tracker  # noqa: E402
from cable_calibration.sim.accuracy import platform_point_error, registration_error  # noqa: E402
from cable_calibration.sim.sensor_world import LAB  # noqa: E402
from cable_calibration.sim.simulation import measure  # noqa: E402
from cable_calibration.sim.world import World  # noqa: E402
from sensor_timing import compare_timing  # noqa: E402
from sensor_trials import (  # noqa: E402
    DESIGNS,
    Poses,
    Seed,
    design,
    draw_seed,
    dwell_sigmas,
    poses_in,
    predicted_point_error,
)
from workspace_box import box_of, box_spec  # noqa: E402

SAMPLES = 200  # samples averaged per rest pose (2 s at 100 Hz)
CONVENTION = FrameConvention()
REFERENCE = 0.043e-3  # m: issue 16's cables-alone figure on the eight-cable robot
REGISTRATION_OFF = np.array([0.03, -0.04, 0.05, 0.02, -0.03, 0.04])  # m, then a rotation vector's rad
INCLINED = ("incl1", "incl2")
EIGHT_SETS = {
    "cables alone": (),
    "+ 1 inclinometer": ("incl1",),
    "+ 2 inclinometers": INCLINED,
    "+ swivel": ("swivel",),
    "+ 2 incl. + swivel": (*INCLINED, "swivel"),
    "+ tracker": (*INCLINED, "tracker"),
    "+ mocap": (*INCLINED, "mocap"),
    "all": (*INCLINED, "swivel", "tracker", "mocap"),
}
PAPER_SETS = {k: v for k, v in EIGHT_SETS.items() if v and "swivel" not in v}
PAPER_SETS["all"] = (*INCLINED, "tracker", "mocap")


@dataclass(frozen=True)
class Robot:
    """A bundled robot, its sensor sets (label: the sensors beside the cables) and its world's
    cable ``stiffness`` (N per unit strain; None: rigid cables, no world)."""

    name: str
    module: object
    workspace: Workspace
    physics: Physics
    stiffness: np.ndarray | None
    sets: dict[str, tuple[str, ...]]
    shown: tuple[str, ...] = ()  # the sets of the rows (none: all)

    @property
    def labels(self) -> list[str]:
        """The sets of the rows: :attr:`shown` (those the robot has), or all."""
        return [label for label in self.sets if not self.shown or label in self.shown]

    @property
    def pulleys(self) -> bool:
        return self.module is eight_cable_robot

    def sensors(self, label: str) -> SensorSet:
        """The sensor set of ``label``."""
        parts, n = self.sets[label], 8 if self.pulleys else 6
        cables = default_sensors(n, self.pulleys).cables
        present = tuple(i for i, name in enumerate(INCLINED) if name in parts)
        others = (Inclinometers(present=present),) if present else ()
        others += (SwivelEncoders(n_pulleys=n),) if "swivel" in parts else ()
        others += (Tracker(topic="t"),) if "tracker" in parts else ()
        others += (Mocap(topic="m"),) if "mocap" in parts else ()
        return SensorSet(cables, others)

    def pairs(self) -> list[tuple[str, str]]:
        """(set, the set without one of its sensor kinds) for every set it extends directly
        (no set of the rows between them)."""
        kinds = {label: set(self.sets[label]) for label in self.labels}
        out = []
        for big, has in kinds.items():
            for small, lacks in kinds.items():
                between = any(lacks < mid < has for mid in kinds.values())
                if lacks < has and not between:
                    out.append((big, small))
        return out


def robots(names, shown=()) -> list[Robot]:
    """The bundled robots of ``names`` (``eight``, ``paper``), their rows the sets ``shown`` (none: all)."""
    e8 = eight_cable_robot
    made = {
        "eight": Robot(
            "eight-cable pulley robot", e8, e8.workspace(), e8.physics(), np.full(8, e8.STIFFNESS), EIGHT_SETS, shown
        ),
        "paper": Robot("paper robot", paper_robot, Workspace(), Physics(), None, PAPER_SETS, shown),
    }
    return [made[n] for n in names]


def geometries(robot: Robot, sensors: SensorSet, true_radii: str):
    """(truth, nominal) of ``robot`` with ``sensors``, both in :data:`CONVENTION`; the truth's
    radii as ``true_radii`` says, an outside sensor's registration a few cm and degrees off at the nominal."""
    truth = robot.module.true_geometry(CONVENTION, sensors)
    nominal = robot.module.nominal_geometry(sensors=sensors, convention=CONVENTION)
    if truth.has_pulleys and true_radii == "nominal":
        truth = truth.replace(pulley_radii=nominal.pulley_radii)
    elif truth.has_pulleys and true_radii != "real":  # millimetres off, alternately above and below
        signs = np.where(np.arange(nominal.n_cables) % 2 == 0, 1.0, -1.0)
        truth = truth.replace(pulley_radii=nominal.pulley_radii + signs * float(true_radii) * 1e-3)
    for sensor in sensors.others:
        if sensor.kind in LAB:
            truth = truth.with_sensor_values(sensor.kind, LAB[sensor.kind])
            off = LAB[sensor.kind] + np.concatenate([np.zeros(len(LAB[sensor.kind]) - 6), REGISTRATION_OFF])
            nominal = nominal.with_sensor_values(sensor.kind, off)
    return truth, nominal


def prior(nominal, radii: str) -> Prior:
    """The default prior, the radii's standard deviation ``radii`` mm (``held``: the default's)."""
    sigma = prior_sigmas(nominal)
    if nominal.has_pulleys and radii != "held":
        sigma[nominal.layout.radii] = float(radii) * 1e-3
    return Prior(nominal, np.where(sigma > 0, sigma, np.inf))


KNOWN = ("none", "offsets", "a-tilt")  # alone: what a fit may be told beyond the radii


def fit_free(nominal, radii: str, known: str = "none") -> np.ndarray:
    """The parameters a fit estimates: the convention's free ones, less the radii when
    ``held`` and the :data:`KNOWN` group ``known`` (held at the start's values: the truth's
    from the oracle): ``offsets``, or ``a-tilt``, the two coordinates that would fix A's tilt
    were it a gauge direction (a_x.z, a_p.z; over pulleys the swivel axes pin it, weakly)."""
    lay = nominal.layout
    free = CONVENTION.free(lay)
    if nominal.has_pulleys and radii == "held":
        free = np.setdiff1d(free, np.arange(lay.radii.start, lay.radii.stop))
    if known == "offsets":
        free = np.setdiff1d(free, np.arange(lay.offsets.start, lay.offsets.stop))
    elif known == "a-tilt":
        free = np.setdiff1d(free, [lay.base.start + 3 * i + 2 for i in (CONVENTION.base_x_axis, CONVENTION.base_plane)])
    return free


def calibrate(obs, position, rotation, truth, nominal, start: str, radii: str, workspace: Workspace, known="none"):
    """The fit of ``obs`` from the truth (at the true poses; its radii the nominal ones) or the
    nominal (poses from the workspace's home), over :func:`fit_free` (the radii held at the
    nominal or estimated under a prior of ``radii`` mm); the noise components refitted."""
    free = fit_free(nominal, radii, known)
    options = IdentificationOptions(prior=prior(nominal, radii))
    if start == "oracle":
        geometry, kw = truth.replace(pulley_radii=nominal.pulley_radii), dict(position0=position, rotation0=rotation)
    else:
        geometry, kw = nominal, dict(home=workspace.home(nominal))
    first = identify(obs, geometry, convention=CONVENTION, free_indices=free, options=options, **kw)
    fit, _ = identify_with_noise_scales(obs, first, convention=CONVENTION, options=options)
    return fit


FIELDS = ("poses", "chi2/dof", "err/sd", "point err", "nominal", "converged", "registration", "predicted")


def evaluate(
    robot: Robot, label: str, seed: Seed, chosen, args, radii: str, true_radii: str, known="none", predict=False
) -> np.ndarray:
    """One set on one seed's shared draws at the pool's poses ``chosen``: the :data:`FIELDS`
    (metres; registration NaN without an outside sensor; ``predict``: the point error the
    fit's information promises, :func:`sensor_trials.predicted_point_error`, else NaN)."""
    sensors = robot.sensors(label)
    truth, nominal = geometries(robot, sensors, true_radii)
    world = World(truth, robot.stiffness, robot.physics) if robot.stiffness is not None else None
    position, rotation = poses_in(seed.pool.take(chosen), truth)
    rng = np.random.default_rng(seed.noise_seed)
    noise = Noise(cable=args.cable_noise)
    obs = measure(truth, position, rotation, rng, noise, args.samples, world, sensors=nominal.sensors)
    fit = calibrate(obs, position, rotation, truth, nominal, args.start, radii, robot.workspace, known)
    z = (fit.geometry.to_vector() - truth.to_vector())[fit.free_indices] / fit.std[fit.free_indices]
    fresh = poses_in(seed.fresh, truth)
    kw = dict(world=world, stiffness=robot.stiffness)
    errors = [platform_point_error(g, truth, *fresh, **kw) for g in (fit.geometry, nominal)]
    outside = [registration_error(fit.geometry, truth, s.kind) for s in sensors.others if s.kind in LAB]
    registration = max(outside) if outside else np.nan
    predicted = np.nan
    if predict:
        sigmas = dwell_sigmas(nominal, noise, args.samples)
        free, prior_sigma = fit.free_indices, prior(nominal, radii).sigma
        predicted = predicted_point_error(truth, position, rotation, fresh, free, sigmas, prior_sigma, rng)
    z_rms = np.sqrt(np.mean(z**2))
    return np.array([fit.n_poses, fit.chi2_dof, z_rms, *errors, fit.success, registration, predicted])


def design_sets(robot: Robot, which: str) -> str:
    """The set whose D-optimal poses every set reads: the robot's smallest, or ``all``."""
    return "all" if which == "all" else min(robot.sets, key=lambda label: len(robot.sets[label]))


def chosen_poses(robot: Robot, label: str, seed: Seed, name: str, pool: int, k: int, true_radii: str, rng, samples):
    """The indices of the ``k`` of the seed's first ``pool`` candidates design ``name`` chooses
    at the nominal of set ``label`` (its free parameters, the default prior), for dwells of
    ``samples`` samples."""
    sensors = robot.sensors(label)
    _, nominal = geometries(robot, sensors, true_radii)
    sigmas = dwell_sigmas(nominal, Noise(cable=NOISE_CABLE), samples)
    free = CONVENTION.free(nominal.layout)
    return design(name, nominal, seed.pool.take(np.arange(pool)), k, sigmas, free, prior(nominal, "held").sigma, rng)


NOISE_CABLE = 20e-6  # m per encoder sample, what the designs assume (the default --cable-noise)


def run_rows(robot: Robot, args) -> None:
    """The ``rows`` part for one robot: every set and radii on each seed's shared poses, then
    the table and the pairs."""
    base = design_sets(robot, args.design_for)
    radii_rows = args.radii if robot.pulleys else ["-"]
    for true_radii in args.true_radii if robot.pulleys else ["nominal"]:
        truth, _ = geometries(robot, robot.sensors(base), true_radii)
        figures = {(label, radii): [] for label in robot.labels for radii in radii_rows}
        for s in range(args.seeds):
            seed = held_by_every_set(
                robot, draw_seed(truth, s, args.pools[0], args.fresh, robot.workspace, robot.physics), true_radii
            )
            rng = np.random.default_rng((4000 + s, 2))
            chosen = chosen_poses(
                robot, base, seed, "d_optimal", len(seed.pool), args.poses, true_radii, rng, args.samples
            )
            for label in robot.labels:
                for radii in radii_rows:
                    f = evaluate(robot, label, seed, chosen, args, radii, true_radii)
                    figures[label, radii].append(f)
                    print(f"  seed {s} {label:18s} radii {radii:5s} point err {f[3] * 1e3:.4f} mm", flush=True)
        print(f"\n{robot.name}, true radii {true_radii}: poses D-optimal for '{base}' among {args.pools[0]}")
        print_rows(figures)
        print_pairs(robot, figures, radii_rows)


def held_by_every_set(robot: Robot, seed: Seed, true_radii: str) -> Seed:
    """The seed with its pool and fresh poses cut to those every set's truth holds (tensions
    within the limits), for a robot with a world (without, the model measures and no tension
    enters): the centre of mass is given in frame B, whose convention differs by set, so a pose
    near the limits that one set's robot holds another's may not (its world would then push
    with a cable, a model-world mismatch of millimetres)."""
    if robot.stiffness is None:
        return seed

    def held(poses: Poses) -> np.ndarray:
        ok = np.ones(len(poses), dtype=bool)
        for label in robot.labels:
            truth, _ = geometries(robot, robot.sensors(label), true_radii)
            ok &= robot.physics.feasible(truth, *poses_in(poses, truth))
        return np.flatnonzero(ok)

    return replace(seed, pool=seed.pool.take(held(seed.pool)), fresh=seed.fresh.take(held(seed.fresh)))


def print_rows(figures: dict) -> None:
    print(
        f"{'sensors':18s} {'radii':6s} {'chi2/dof':>8s} {'err/sd':>6s} {'point err mm':>22s} "
        f"{'nominal':>8s} {'reg mm':>7s}"
    )
    for (label, radii), rows in figures.items():
        f = np.array(rows)
        err = f[:, 3] * 1e3
        reg = "-" if np.isnan(f[0, 6]) else f"{np.mean(f[:, 6]) * 1e3:.4f}"
        bad = "" if np.all(f[:, 5]) else f" ({int(len(f) - f[:, 5].sum())} not converged)"
        print(
            f"{label:18s} {radii:6s} {np.mean(f[:, 1]):8.3f} {np.mean(f[:, 2]):6.2f} "
            f"{np.mean(err):7.4f} ({np.min(err):.3f}-{np.max(err):.3f}) {np.mean(f[:, 4]) * 1e3:8.2f} {reg:>7s}{bad}"
        )


def print_pairs(robot: Robot, figures: dict, radii_rows) -> None:
    """Per pair (set, set without one of its kinds) and radii: on how many seeds the set was no
    worse, and the per-seed ratio of their point errors: its geometric mean, that mean's
    standard error as a factor (exp of the log ratios' sd over sqrt(seeds)) and its range."""
    print(f"\n{'set':18s} {'against':18s} {'radii':6s} {'no worse':>8s} {'ratio':>6s} {'se x':>5s} {'range':>13s}")
    for big, small in robot.pairs():
        for radii in radii_rows:
            logs = np.log(np.array(figures[big, radii])[:, 3] / np.array(figures[small, radii])[:, 3])
            se = np.std(logs, ddof=1) / np.sqrt(len(logs)) if len(logs) > 1 else np.nan
            print(
                f"{big:18s} {small:18s} {radii:6s} {int(np.sum(logs <= 0.0)):>4d} of {len(logs)} "
                f"{np.exp(np.mean(logs)):6.3f} {np.exp(se):5.2f} {np.exp(np.min(logs)):6.3f}-{np.exp(np.max(logs)):.3f}"
            )


FEASIBILITY_DRAWS = 4000  # poses drawn per region to tell the share the statics can hold


def feasible_share(robot: Robot, truth, workspace: Workspace) -> float:
    """The share of poses drawn uniformly in ``workspace`` that ``truth`` holds within its
    tension limits (the statics alone: no cable interference or collisions)."""
    position, rotation = workspace.draw(truth, FEASIBILITY_DRAWS, np.random.default_rng(1))
    return float(np.mean(robot.physics.feasible(truth, position, rotation)))


def run_alone(args) -> None:
    """The ``alone`` part: the cables alone on the eight-cable robot, each candidate region,
    design, pool, known group and radii, paired by seed; the fresh poses (where the figure is
    defined) in ``--fresh-region``, the same for every region."""
    robot = robots(["eight"])[0]
    label = "cables alone"
    truth, _ = geometries(robot, robot.sensors(label), "nominal")
    methods = [(d, p) for d in args.designs for p in (args.pools if d != "random" else args.pools[:1])]
    keys = [(g, d, p, k, r) for g in args.regions for d, p in methods for k in args.known for r in args.radii]
    figures = {key: [] for key in keys}
    for where in args.regions:
        share = feasible_share(robot, truth, box_of(robot.workspace, where))
        print(f"region {where}: {share:.1%} of {FEASIBILITY_DRAWS} poses drawn there feasible", flush=True)
    for s in range(args.seeds):
        for where in args.regions:
            ws = box_of(robot.workspace, where)
            fresh_ws = box_of(robot.workspace, args.fresh_region)
            seed = draw_seed(truth, s, max(args.pools), args.fresh, ws, robot.physics, fresh_ws)
            for name, pool in methods:
                rng = np.random.default_rng((4000 + s, 2))
                chosen = chosen_poses(robot, label, seed, name, pool, args.poses, "nominal", rng, args.samples)
                for known in args.known:
                    for radii in args.radii:
                        f = evaluate(robot, label, seed, chosen, args, radii, "nominal", known, predict=args.predict)
                        figures[where, name, pool, known, radii].append(f)
                        print(
                            f"  seed {s} {where} {name:9s} pool {pool:5d} known {known} radii {radii:5s} "
                            f"point err {f[3] * 1e3:.4f} mm"
                            + (f", predicted {f[7] * 1e3:.4f} mm" if args.predict else ""),
                            flush=True,
                        )
    print_alone(figures, args)


def print_alone(figures: dict, args) -> None:
    """The ``alone`` table: per region, design, pool, known group and radii, the means over
    seeds, the point error against :data:`REFERENCE` (and its prediction, with ``--predict``),
    the seeds within 1.5x of it, and the per-seed ratio of the point error to the first row's
    at the same radii (geometric mean)."""
    print(
        f"\ncables alone, eight-cable robot, {args.poses} poses of {args.samples} samples, against "
        f"{REFERENCE * 1e3:.3f} mm (1.5x: 0.0645 mm); fresh poses in {args.fresh_region}"
    )
    print(
        f"{'region':13s} {'design':9s} {'pool':>5s} {'known':7s} {'radii':6s} {'chi2/dof':>8s} {'err/sd':>6s} "
        f"{'point err mm':>22s} {'predicted':>9s} {'x ref':>6s} {'seeds <= 1.5x':>13s} {'paired':>7s}"
    )
    first = next(iter(figures))[:4]
    for (where, name, pool, known, radii), rows in figures.items():
        f = np.array(rows)
        err = f[:, 3]
        predicted = f"{np.mean(f[:, 7]) * 1e3:9.4f}" if np.all(np.isfinite(f[:, 7])) else f"{'-':>9s}"
        within = int(np.sum(err <= 1.5 * REFERENCE))
        paired = np.exp(np.mean(np.log(err / np.array(figures[(*first, radii)])[:, 3])))
        print(
            f"{where:13s} {name:9s} {pool:5d} {known:7s} {radii:6s} {np.mean(f[:, 1]):8.3f} {np.mean(f[:, 2]):6.2f} "
            f"{np.mean(err) * 1e3:7.4f} ({np.min(err) * 1e3:.3f}-{np.max(err) * 1e3:.3f}) "
            f"{predicted} {np.mean(err) / REFERENCE:6.2f} {within:>6d} of {len(err)} {paired:7.3f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--parts", nargs="+", default=["rows"], choices=("rows", "alone", "timing"))
    parser.add_argument("--seeds", type=int, default=6)
    parser.add_argument("--poses", type=int, default=80)
    parser.add_argument("--fresh", type=int, default=300)
    parser.add_argument("--pools", type=int, nargs="+", default=[300, 2000], help="candidate pools (rows: the first)")
    parser.add_argument("--designs", nargs="+", default=list(DESIGNS), choices=DESIGNS, help="alone: pose designs")
    parser.add_argument(
        "--design-for", choices=("smallest", "all"), default="smallest", help="rows: whose D-optimal poses"
    )
    parser.add_argument("--cable-noise", type=float, default=NOISE_CABLE, help="m per encoder sample (20e-6)")
    parser.add_argument("--samples", type=int, default=SAMPLES, help="samples averaged per rest pose (200)")
    parser.add_argument(
        "--regions", nargs="+", type=box_spec, default=["workspace"], help="alone: candidates' regions, H/V/DEG"
    )
    parser.add_argument("--fresh-region", type=box_spec, default="workspace", help="alone: fresh poses' region")
    parser.add_argument("--known", nargs="+", default=["none"], choices=KNOWN, help="alone: groups held at the truth")
    parser.add_argument("--predict", action="store_true", help="alone: the covariance's predicted point error too")
    parser.add_argument("--start", choices=("oracle", "nominal"), default="oracle")
    parser.add_argument("--radii", nargs="+", type=_radii_choice, default=["held", "0.1"], help="held, or mm")
    parser.add_argument(
        "--true-radii", nargs="+", type=_true_radii_choice, default=["nominal"], help="nominal, real, mm"
    )
    parser.add_argument("--sets", nargs="+", default=[], choices=list(EIGHT_SETS), help="rows: these sets (all)")
    parser.add_argument("--robots", nargs="+", default=["eight", "paper"], choices=("eight", "paper"))
    parser.add_argument("--baseline", help="timing: another checkout (with its .venv) to time against")
    parser.add_argument("--timing-poses", type=int, default=100)
    parser.add_argument(
        "--timing-robots", nargs="+", default=["paper"], choices=("eight", "paper"), help="timing: robots (paper)"
    )
    parser.add_argument("--timing-rounds", type=int, default=6, help="timing: alternating child runs per tree")
    args = parser.parse_args()
    print(
        f"{args.poses} rest poses of {args.samples} samples, {args.cable_noise * 1e6:g} um per encoder sample; start "
        f"{args.start}; {args.seeds} seeds; error on {args.fresh} fresh poses",
        flush=True,
    )
    if "rows" in args.parts:
        for robot in robots(args.robots, tuple(args.sets)):
            run_rows(robot, args)
    if "alone" in args.parts:
        run_alone(args)
    if "timing" in args.parts:
        compare_timing(args.baseline, args.timing_robots, args.timing_poses, args.timing_rounds)


def _radii_choice(text: str) -> str:
    if text != "held":
        float(text)  # a prior in mm
    return text


def _true_radii_choice(text: str) -> str:
    if text not in ("nominal", "real"):
        float(text)  # mm off the nominal
    return text


if __name__ == "__main__":
    main()
