"""Benchmark: our estimator against scipy on the same joint problem, and against the paper's
nested method, on the same simulated data in the same run.

Ours: maximum likelihood with the poses as unknowns, Schur-complement Levenberg-Marquardt,
analytic Jacobians (cable_calibration.estimation.identification.identify), timed with
``loss="linear"`` (plain least squares, what the scipy baseline solves) and, for
information, with the default Cauchy loss.

The scipy baseline, what a user would pick instead: scipy.optimize.least_squares
(trust-region reflective) on the same joint problem: the 36 free geometry parameters and 6
increments per pose (dp, dw from the starting poses), the same residuals weighted by their
standard deviations, finite differences with ``jac_sparsity`` set to the block pattern (each
pose's 8 residuals depend on its own 6 unknowns and the geometry parameters of its cables and
inclinometers), ``x_scale="jac"``, default tolerances. It starts from the same poses as ours
(each fitted to its observation at the nominal geometry) and the fit of those poses is in its
time, as it is in ours. Run once per pose count: it takes seconds.

The paper's method, as a careful user would write it: for a trial geometry, solve the direct
kinematics of every pose from its encoder readings (our vectorized damped solver, started from
the poses found at the nominal geometry), predict the tilts, and let
scipy.optimize.least_squares (trust-region reflective, like lsqnonlin) minimize the
noise-weighted tilt residuals with a finite-difference Jacobian.

All estimate the same 36 parameters in the same frame convention (a3.y = 0), from the nominal
geometry. Prints, per method and pose count: runs converged from nominal (the solver reports
success and no parameter is off by more than 5 mm: the nominal is off by up to 100 mm, a
stalled run by centimetres), median chi2/dof, largest parameter error, RMS and largest error
over standard deviation, and median time; then, per pose count, the times and the ratios
measured in this run. Our times are the median of several repeats of each identification.
Times are the CPU time of this process (``time.process_time``), with BLAS single-threaded as
in the node's identification process: on a shared machine the wall time also counts the
time other processes hold the cores, and BLAS threads make every timing erratic. The
per-seed lines give the wall time of the scipy baseline too.

Last, the cost of the real robots' model: identification at ``--robot-poses`` (100) poses of
the eight-cable robot with swivelling pulleys and elastic cables (69 parameters, 62 free;
10 measurements per pose; data from the simulator's world) against the six-cable
point-anchor robot, same options (the default Cauchy loss), same run, the median over seeds
of each one's median time; the target is at most 2x.
Usage: python bench/identification.py [--seeds 5] [--poses 50 100 300] [--repeats 5] [--robot-poses 100] [--robots-only]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy loads BLAS

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402

from cable_calibration.estimation.identification import (  # noqa: E402
    START_POSE_ITERATIONS,
    START_POSE_RTOL,
    IdentificationOptions,
    identify,
)  # noqa: E402
from cable_calibration.model.pose_refinement import refine_poses  # noqa: E402
from cable_calibration.model import eight_cable_robot, paper_robot  # noqa: E402
from cable_calibration.model.geometry import FrameConvention, Geometry  # noqa: E402
from cable_calibration.model.kinematics import direct_kinematics  # noqa: E402
from cable_calibration.model.measurement import predict  # noqa: E402
from cable_calibration.model.sensors.inclinometers import errors_of  # noqa: E402
from cable_calibration.model.sensors.tilt_model import tilts  # noqa: E402
from cable_calibration.model.pose_solver import apply_pose_increment  # noqa: E402
from cable_calibration.model.robot import Workspace  # noqa: E402
from cable_calibration.sim.simulation import simulate_calibration  # noqa: E402
from cable_calibration.sim.world import World  # noqa: E402

CONVERGED_ERROR = 5e-3  # m
LINEAR = IdentificationOptions(loss="linear")
CAUCHY = IdentificationOptions()  # the default: the node's setting


def timed_identify(obs, start, home, options, repeats: int):
    """The result, and the median and least time (s) of ``repeats`` identical identifications."""
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        result = identify(obs, start, home=home, options=options)
        times.append(time.process_time() - t0)
    return result, float(np.median(times)), float(np.min(times))


def joint_sparsity(start: Geometry, free: np.ndarray, position: np.ndarray, rotation: np.ndarray) -> sp.csr_matrix:
    """The block pattern of the joint Jacobian (8N rows; 36 geometry then 6N pose columns):
    measurement m of pose n depends on pose n and on the geometry parameters that the model's
    Jacobian row m involves at any pose (the attachments and offset of cable m; gamma for the
    tilts)."""
    n, nf = len(position), len(free)
    geometry_pattern = np.any(predict(start, position, rotation).geometry[:, :, free] != 0, axis=0)  # (8, nf)
    rows, cols = [], []
    for m in range(8):
        for j in np.flatnonzero(geometry_pattern[m]):
            rows.append(8 * np.arange(n) + m)
            cols.append(np.full(n, j))
        for k in range(6):
            rows.append(8 * np.arange(n) + m)
            cols.append(nf + 6 * np.arange(n) + k)
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    return sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(8 * n, nf + 6 * n))


def _geometry_of(template: np.ndarray, free: np.ndarray, theta: np.ndarray) -> Geometry:
    """The geometry whose parameters ``free`` are ``theta``, the others those of ``template``."""
    vec = template.copy()
    vec[free] = theta
    return Geometry.from_vector(vec)


def scipy_joint(obs, start: Geometry, free: np.ndarray, home):
    """The baseline: scipy least_squares on the joint problem (see the module docstring)."""
    p0, r0, _ = refine_poses(start, obs, *home, rtol=START_POSE_RTOL, max_iterations=START_POSE_ITERATIONS)
    template, n, nf = start.to_vector(), len(obs), len(free)
    values, sigmas = obs.values, obs.sigmas

    def residuals(x):
        try:
            geometry = _geometry_of(template, free, x[:nf])
        except ValueError:
            return np.full(8 * n, 1e6)
        position, rotation = apply_pose_increment(p0, r0, x[nf:].reshape(n, 6))
        return ((predict(geometry, position, rotation).values - values) / sigmas).ravel()

    x0 = np.concatenate([template[free], np.zeros(6 * n)])
    sol = least_squares(residuals, x0, jac_sparsity=joint_sparsity(start, free, p0, r0), method="trf", x_scale="jac")
    return _geometry_of(template, free, sol.x[:nf]), sol


def nested_method(obs, start: Geometry, free: np.ndarray, home):
    """The paper's formulation: direct kinematics inside least_squares, finite differences."""
    template = start.to_vector()
    dk0 = direct_kinematics(start, obs.readings, *home)
    p0, r0 = dk0.position, dk0.rotation

    def residuals(theta):
        try:
            geometry = _geometry_of(template, free, theta)
        except ValueError:
            return np.full(2 * len(obs), 1e6)
        dk = direct_kinematics(geometry, obs.readings, p0, r0, tol=1e-12)
        readings = tilts(dk.rotation, *errors_of(geometry))
        measured, sigma = obs.of("inclinometers")
        return ((readings - measured) / sigma).ravel()

    sol = least_squares(residuals, template[free], jac="2-point", method="trf", x_scale="jac", max_nfev=200 * len(free))
    jac = sol.jac
    dof = jac.shape[0] - jac.shape[1]
    try:
        cov = np.linalg.inv(jac.T @ jac)
        std = np.sqrt(np.abs(np.diag(cov)))
    except np.linalg.LinAlgError:
        std = np.full(len(free), np.inf)
    return _geometry_of(template, free, sol.x), std, float(np.sum(sol.fun**2) / dof), bool(sol.success), sol.nfev


def run(seeds: int, pose_counts: list[int], repeats: int) -> None:
    nominal = paper_robot.nominal_geometry()
    truth = paper_robot.true_geometry()
    free = FrameConvention().free_indices
    home = Workspace().home(nominal)
    rows, ratios = {}, []
    warm = simulate_calibration(truth, nominal, 60, 30, np.random.default_rng(0)).observations
    identify(warm, nominal, home=home)  # load BLAS and caches before anything is timed

    def record(method, k, ok, chi2, err, std, seconds):
        z = err / std
        rows.setdefault((method, k), []).append(
            (
                ok and np.abs(err).max() < CONVERGED_ERROR,
                chi2,
                np.abs(err).max(),
                np.sqrt(np.mean(z**2)),
                np.abs(z).max(),
                seconds,
            )
        )

    for k in pose_counts:
        for seed in range(seeds):
            obs = simulate_calibration(truth, nominal, 3 * k, k, np.random.default_rng(1000 + seed)).observations
            ours, t_ours, least = timed_identify(obs, nominal, home, LINEAR, repeats)
            record(
                "ours",
                k,
                ours.success,
                ours.chi2_dof,
                (ours.geometry.to_vector() - truth.to_vector())[free],
                ours.std[free],
                t_ours,
            )
            robust, t_robust, _ = timed_identify(obs, nominal, home, CAUCHY, repeats)
            record(
                "cauchy",
                k,
                robust.success,
                robust.chi2_dof,
                (robust.geometry.to_vector() - truth.to_vector())[free],
                robust.std[free],
                t_robust,
            )
            t0 = time.process_time()
            geometry, std, chi2, ok, nfev = nested_method(obs, nominal, free, home)
            t_nested = time.process_time() - t0
            record("nested", k, ok, chi2, (geometry.to_vector() - truth.to_vector())[free], std, t_nested)
            line = (
                f"  {k:4d} poses, seed {seed}: ours {t_ours * 1e3:7.1f} ms chi2 {ours.chi2_dof:6.3f} "
                f"({ours.iterations} iterations), "
                f"cauchy {t_robust * 1e3:7.1f} ms ({robust.iterations}); nested {t_nested:6.2f} s chi2 {chi2:8.3f} "
                f"({nfev} evaluations)"
            )
            if seed == 0:  # the scipy baseline, once per pose count, on the same data
                t0, w0 = time.process_time(), time.perf_counter()
                geometry, sol = scipy_joint(obs, nominal, free, home)
                t_scipy, wall_scipy = time.process_time() - t0, time.perf_counter() - w0
                _, t_again, least_again = timed_identify(
                    obs, nominal, home, LINEAR, repeats
                )  # ours again, after it: the load may have changed
                t_ours, least = min(t_ours, t_again), min(least, least_again)
                dz = np.abs((geometry.to_vector() - ours.geometry.to_vector())[free] / ours.std[free]).max()
                chi2 = 2 * sol.cost / ours.dof
                record(
                    "scipy",
                    k,
                    bool(sol.success),
                    chi2,
                    (geometry.to_vector() - truth.to_vector())[free],
                    ours.std[free],
                    t_scipy,
                )
                ratios.append((k, t_ours, least, t_robust, t_scipy, t_nested))
                line += (
                    f"; scipy joint {t_scipy:6.2f} s (wall {wall_scipy:.2f} s; {sol.nfev} evaluations + {sol.njev} "
                    f"sparse Jacobians, status {sol.status}), "
                    f"cost {sol.cost:.6g} vs ours {ours.cost:.6g}, estimates {dz:.2g} std apart"
                )
            print(line, file=sys.stderr, flush=True)
    print(
        f"\n{'method':<8}{'poses':>6}{'converged':>11}{'chi2/dof':>10}{'max err mm':>12}"
        f"{'rms err/std':>13}{'max err/std':>13}{'time s':>10}"
    )
    for (method, k), values in sorted(
        rows.items(), key=lambda item: (item[0][1], ["ours", "cauchy", "scipy", "nested"].index(item[0][0]))
    ):
        v = np.array(values, dtype=float)
        print(
            f"{method:<8}{k:>6}{int(v[:, 0].sum()):>6d} of "
            f"{len(v):<2d}{np.median(v[:, 1]):>10.3f}{v[:, 2].max() * 1e3:>12.3f}"
            f"{np.median(v[:, 3]):>13.2f}{v[:, 4].max():>13.2f}{np.median(v[:, 5]):>10.3f}"
        )
    print(
        "\nSame data, same run, CPU times (seed 0; ours: median of repeats, the lower of two rounds, least time in "
        "brackets; ratios on the median):"
    )
    for k, t_ours, least, t_robust, t_scipy, t_nested in ratios:
        print(
            f"{k:4d} poses: ours {t_ours * 1e3:6.1f} ms [{least * 1e3:5.1f}] ({t_ours / k * 1e3:.3f} ms/pose), scipy "
            f"joint {t_scipy:6.2f} s: "
            f"ratio {t_scipy / t_ours:5.0f}x; nested {t_nested:5.2f} s: ratio {t_nested / t_ours:4.0f}x; "
            f"ours with the cauchy loss {t_robust * 1e3:6.1f} ms"
        )
    lo, hi = min(pose_counts), max(pose_counts)
    t_lo = np.median([r[5] for r in rows[("ours", lo)]])
    t_hi = np.median([r[5] for r in rows[("ours", hi)]])
    if hi != lo:
        print(f"ours, time ratio {hi}/{lo} poses: {t_hi / t_lo:.2f} (linear growth would be {hi / lo:.2f})")


def robots(seeds: int, k: int, repeats: int) -> None:
    """The eight-cable pulley robot against the six-cable one at ``k`` poses (see the docstring)."""
    cases = {
        "six cables, point anchors": (
            paper_robot.true_geometry(),
            paper_robot.nominal_geometry(),
            Workspace(),
            None,
            {},
        ),
        "eight cables, pulleys, stretch": (
            eight_cable_robot.true_geometry(),
            eight_cable_robot.nominal_geometry(),
            eight_cable_robot.workspace(),
            World(
                eight_cable_robot.true_geometry(), np.full(8, eight_cable_robot.STIFFNESS), eight_cable_robot.physics()
            ),
            {"physics": eight_cable_robot.physics(), "workspace": eight_cable_robot.workspace()},
        ),
    }
    data = {
        name: [
            simulate_calibration(t, n, 3 * k, k, np.random.default_rng(2000 + s), world=w, **kw).observations
            for s in range(seeds)
        ]
        for name, (t, n, _, w, kw) in cases.items()
    }
    times: dict[str, list[float]] = {name: [] for name in cases}
    for s in range(seeds):  # alternate the two on each seed: the machine's load weighs on both alike
        for name, (truth, nominal, workspace, _, _) in cases.items():
            result, t_median, _ = timed_identify(data[name][s], nominal, workspace.home(nominal), CAUCHY, repeats)
            free = result.free_indices
            z = (result.geometry.to_vector() - truth.to_vector())[free] / result.std[free]
            times[name].append(t_median)
            print(
                f"  {name}, seed {s}: {t_median * 1e3:7.1f} ms, {result.status.value}, {result.iterations} iterations, "
                f"chi2/dof {result.chi2_dof:.3f}, rms err/std {np.sqrt(np.mean(z**2)):.2f}, {len(free)} free",
                file=sys.stderr,
                flush=True,
            )
    six, eight = (float(np.median(v)) for v in times.values())
    print(
        f"\nReal robots at {k} poses, same run, CPU time, median over {seeds} seeds of the median of {repeats} repeats:"
    )
    print(
        f"  six cables, point anchors: {six * 1e3:.1f} ms; eight cables with pulleys and stretch: {eight * 1e3:.1f} "
        f"ms; ratio {eight / six:.2f}x (target <= 2x)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--poses", type=int, nargs="+", default=[50, 100, 300])
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats of each of our identifications")
    parser.add_argument(
        "--robot-poses", type=int, default=100, help="poses of the real robots' comparison (default 100)"
    )
    parser.add_argument("--robots-only", action="store_true", help="only the real robots' comparison")
    args = parser.parse_args()
    if not args.robots_only:
        run(args.seeds, args.poses, args.repeats)
    robots(args.seeds, args.robot_poses, args.repeats)


if __name__ == "__main__":
    main()
