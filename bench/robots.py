"""Benchmark: the paper's six-cable robot and the eight-cable suspended robot with swivelling
pulleys and elastic cables, each calibrated from its nominal geometry on simulated rest
poses, and the eight-cable robot once more with its pulleys and stretch left out of the model.

Data come from the simulator's world (:mod:`cable_calibration.sim.world`: the wrap over each
pulley built from its circle and tangent, the stretch of each cable under the tensions that
hold the platform, measured by force sensors with 0.5 N of noise); each rest pose is the mean
of 100 samples (dwell-level noise: 1 um, 1.7 urad). Per robot and model, over seeds: rest
poses used, chi2/dof, RMS of error / standard deviation against the truth (the free
parameters), the largest noise factor of a sensor group (``acceptance.misfit_factor`` = 2
calls a model error a misfit), and the platform pose error of the direct kinematics on 200
fresh poses, nominal and calibrated (position mm, orientation deg; RMS).
Usage: python bench/robots.py [--seeds 3] [--poses 100]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy loads BLAS

import argparse  # noqa: E402

import numpy as np  # noqa: E402

from cable_calibration.estimation.identification import IdentificationOptions, identify  # noqa: E402
from cable_calibration.estimation.noise_components import identify_with_noise_scales  # noqa: E402
from cable_calibration.estimation.priors import prior_of  # noqa: E402
from cable_calibration.model import eight_cable_robot, paper_robot  # noqa: E402
from cable_calibration.model.geometry import FrameConvention  # noqa: E402
from cable_calibration.model.measurement import Observations  # noqa: E402
from cable_calibration.model.robot import Physics, Workspace  # noqa: E402
from cable_calibration.sim.accuracy import pose_accuracy  # noqa: E402
from cable_calibration.sim.simulation import sample_poses, simulate_calibration  # noqa: E402
from cable_calibration.sim.world import World  # noqa: E402

SAMPLES = 100  # samples averaged per rest pose
TENSION_NOISE = 0.5  # N, force sensors


def _robots():
    e8 = eight_cable_robot
    stiffness = np.full(8, e8.STIFFNESS)
    truth8 = e8.true_geometry()
    return [
        (
            "paper, 6 cables",
            paper_robot.true_geometry(),
            paper_robot.nominal_geometry(),
            Workspace(),
            Physics(),
            None,
            None,
        ),
        (
            "8 cables, pulleys, stretch",
            truth8,
            e8.nominal_geometry(),
            e8.workspace(),
            e8.physics(),
            World(truth8, stiffness, e8.physics()),
            stiffness,
        ),
    ]


def _calibrate(obs, nominal, workspace):
    options = IdentificationOptions(prior=prior_of(nominal))
    first = identify(obs, nominal, home=workspace.home(nominal), options=options)
    result, scales = identify_with_noise_scales(obs, first, convention=FrameConvention(), options=options)
    return result, float(np.max(scales.factors))


def run(seeds: int, k: int) -> None:
    rows = []
    for name, truth, nominal, workspace, physics, world, stiffness in _robots():
        models = [("full model", nominal, stiffness)]
        if world is not None:
            models.append(("no pulleys, no stretch", nominal.replace(pulley_radii=None, pulley_axes=None), None))
        for label, model, model_stiffness in models:
            figures = []
            for seed in range(seeds):
                rng = np.random.default_rng(3000 + seed)
                data = simulate_calibration(
                    truth, nominal, 3 * k, k, rng, workspace=workspace, physics=physics, samples=SAMPLES, world=world
                )
                obs = data.observations
                if model_stiffness is None and obs.stretch is not None:
                    obs = Observations(obs.values, obs.sigmas, obs.sensors)
                result, factor = _calibrate(obs, model, workspace)
                free = result.free_indices
                # Against the truth where the model has the truth's parameters (the full model).
                z = (
                    (result.geometry.to_vector() - truth.to_vector())[free] / result.std[free]
                    if model.layout == truth.layout
                    else np.full(1, np.nan)
                )
                test_p, test_r = sample_poses(truth, 200, rng, workspace, physics)
                before = pose_accuracy(model, truth, test_p, test_r, world=world, stiffness=model_stiffness)
                after = pose_accuracy(result.geometry, truth, test_p, test_r, world=world, stiffness=model_stiffness)
                figures.append(
                    (
                        len(obs),
                        result.chi2_dof,
                        np.sqrt(np.mean(z**2)),
                        factor,
                        before.position_rms,
                        after.position_rms,
                        before.orientation_rms,
                        after.orientation_rms,
                        result.status.value,
                    )
                )
                print(
                    f"  {name}, {label}, seed {seed}: {result.status.value}, chi2/dof {result.chi2_dof:.3g}, factor "
                    f"{factor:.3g}",
                    flush=True,
                )
            rows.append((name, label, figures))
    print(
        f"\n{'robot':<28}{'model':<24}{'poses':>6}{'fit':>16}{'chi2/dof':>10}{'err/std':>9}{'noise factor':>14}"
        f"{'pos mm nominal':>16}{'calibrated':>12}{'ori deg nominal':>17}{'calibrated':>12}"
    )
    for name, label, figures in rows:
        v = np.array([f[:8] for f in figures], dtype=float)
        med = np.median(v, axis=0)
        statuses = sorted({f[8] for f in figures})
        print(
            f"{name:<28}{label:<24}{int(med[0]):>6d}{'/'.join(statuses):>16}{med[1]:>10.3g}{med[2]:>9.2f}{med[3]:>14.3g}"
            f"{med[4] * 1e3:>16.3f}{med[5] * 1e3:>12.4f}{np.rad2deg(med[6]):>17.4f}{np.rad2deg(med[7]):>12.5f}"
        )
    print(
        f"(medians over {seeds} seeds; err/std: RMS over the free parameters; noise factor above 2: a misfit, refused "
        "or installed only with a warning;"
        " a fit whose every residual is an outlier of the robust loss gets no noise factor, 1)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--poses", type=int, default=100)
    args = parser.parse_args()
    run(args.seeds, args.poses)


if __name__ == "__main__":
    main()
