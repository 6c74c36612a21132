"""Benchmark: our estimator against the paper's method on the same simulated data.

Ours: maximum likelihood with the poses as unknowns, Schur-complement Levenberg-Marquardt,
analytic Jacobians (cable_calibration.estimation.identification.identify).
The paper's method, as a careful user would write it: for a trial geometry, solve the direct
kinematics of every pose from its encoder readings (our vectorized damped solver, started from
the poses found at the nominal geometry), predict the tilts, and let
scipy.optimize.least_squares (trust-region reflective, like lsqnonlin) minimize the
noise-weighted tilt residuals with a finite-difference Jacobian. Both estimate the same 36
parameters in the same frame convention (a3.y = 0), from the nominal geometry.

Prints, per method and pose count: runs converged from nominal (the solver reports success
and no parameter is off by more than 5 mm: the nominal is off by up to 100 mm, a stalled run
by centimetres), median chi2/dof, largest parameter error, RMS and largest error over standard
deviation, and median time; then the speed-up at each pose count and the time per pose.
Usage: python bench/identification.py [--seeds 5] [--poses 50 100 300]
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from scipy.optimize import least_squares

from cable_calibration.model import paper_robot
from cable_calibration.model.geometry import FrameConvention, Geometry
from cable_calibration.estimation.identification import IdentificationOptions, identify
from cable_calibration.model.kinematics import direct_kinematics
from cable_calibration.model.measurement import tilts
from cable_calibration.model.robot import Workspace
from cable_calibration.sim.simulation import simulate_calibration


CONVERGED_ERROR = 5e-3  # m


def nested_method(obs, start: Geometry, free: np.ndarray, home):
    """The paper's formulation: direct kinematics inside least_squares, finite differences."""
    template = start.to_vector()
    dk0 = direct_kinematics(start, obs.readings, *home)
    p0, r0 = dk0.position, dk0.rotation

    def geometry_of(theta):
        vec = template.copy()
        vec[free] = theta
        return Geometry.from_vector(vec)

    def residuals(theta):
        try:
            geometry = geometry_of(theta)
        except ValueError:
            return np.full(2 * len(obs), 1e6)
        dk = direct_kinematics(geometry, obs.readings, p0, r0, tol=1e-12)
        return ((tilts(dk.rotation, geometry.gamma) - obs.tilts) / obs.sigma_tilts).ravel()

    sol = least_squares(residuals, template[free], jac="2-point", method="trf", x_scale="jac", max_nfev=200 * len(free))
    jac = sol.jac
    dof = jac.shape[0] - jac.shape[1]
    try:
        cov = np.linalg.inv(jac.T @ jac)
        std = np.sqrt(np.abs(np.diag(cov)))
    except np.linalg.LinAlgError:
        std = np.full(len(free), np.inf)
    return geometry_of(sol.x), std, float(np.sum(sol.fun**2) / dof), bool(sol.success), sol.nfev


def run(seeds: int, pose_counts: list[int]) -> None:
    nominal = paper_robot.nominal_geometry()
    truth = paper_robot.true_geometry()
    free = FrameConvention().free_indices
    home = Workspace().home(nominal)
    rows = {}
    warm = simulate_calibration(truth, nominal, 60, 30, np.random.default_rng(0)).observations
    identify(warm, nominal, home=home)  # load BLAS and caches before anything is timed
    for k in pose_counts:
        for seed in range(seeds):
            rng = np.random.default_rng(1000 + seed)
            data = simulate_calibration(truth, nominal, 3 * k, k, rng)
            obs = data.observations
            t0 = time.perf_counter()
            ours = identify(obs, nominal, home=home, options=IdentificationOptions(loss="linear"))
            t_ours = time.perf_counter() - t0
            err = (ours.geometry.to_vector() - truth.to_vector())[free]
            z = err / ours.std[free]
            rows.setdefault(("ours", k), []).append(
                (ours.success and np.abs(err).max() < CONVERGED_ERROR, ours.chi2_dof, np.abs(err).max(), np.sqrt(np.mean(z**2)), np.abs(z).max(), t_ours)
            )
            t0 = time.perf_counter()
            geometry, std, chi2, ok, nfev = nested_method(obs, nominal, free, home)
            t_nested = time.perf_counter() - t0
            err = (geometry.to_vector() - truth.to_vector())[free]
            z = err / std
            rows.setdefault(("nested", k), []).append(
                (ok and np.abs(err).max() < CONVERGED_ERROR, chi2, np.abs(err).max(), np.sqrt(np.mean(z**2)), np.abs(z).max(), t_nested)
            )
            print(
                f"  {k:4d} poses, seed {seed}: ours {t_ours:7.3f} s chi2 {ours.chi2_dof:6.3f}; "
                f"nested {t_nested:7.2f} s chi2 {chi2:9.3f} ({nfev} evaluations)",
                file=sys.stderr,
                flush=True,
            )
    print(f"\n{'method':<8}{'poses':>6}{'converged':>11}{'chi2/dof':>10}{'max err mm':>12}{'rms err/std':>13}{'max err/std':>13}{'time s':>10}")
    for (method, k), values in rows.items():
        v = np.array(values, dtype=float)
        print(
            f"{method:<8}{k:>6}{int(v[:, 0].sum()):>6d} of {len(v):<2d}{np.median(v[:, 1]):>10.3f}{v[:, 2].max() * 1e3:>12.3f}"
            f"{np.median(v[:, 3]):>13.2f}{v[:, 4].max():>13.2f}{np.median(v[:, 5]):>10.3f}"
        )
    print()
    for k in pose_counts:
        ours = np.median([r[5] for r in rows[("ours", k)]])
        nested = np.median([r[5] for r in rows[("nested", k)]])
        print(f"{k:4d} poses: ours {ours * 1e3:8.1f} ms ({ours / k * 1e3:.3f} ms/pose), nested {nested:7.2f} s: ours is {nested / ours:6.1f} x faster")
    lo, hi = min(pose_counts), max(pose_counts)
    t_lo = np.median([r[5] for r in rows[("ours", lo)]])
    t_hi = np.median([r[5] for r in rows[("ours", hi)]])
    print(f"ours, time ratio {hi}/{lo} poses: {t_hi / t_lo:.2f} (linear growth would be {hi / lo:.2f})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--poses", type=int, nargs="+", default=[50, 100, 300])
    args = parser.parse_args()
    run(args.seeds, args.poses)


if __name__ == "__main__":
    main()
