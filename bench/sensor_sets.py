"""Benchmark: the sensor sets a robot may carry, calibrated on the same simulated rest poses.

For the eight-cable pulley robot (swivelling pulleys, elastic cables whose tensions the
driver measures) and the paper's six-cable robot, one row per sensor set: the cables alone
(where m >= 7: six cables alone are refused), with one inclinometer, with two, then the two
with a laser tracker (15 um per sample), with motion capture (0.2 mm, 0.1 deg); on the
pulley robot with swivel encoders (``noise.swivel``, 1 mrad per sample), alone and with two
inclinometers; and with all of them. Data come from the simulator's world
(:mod:`cable_calibration.sim.world`, the other sensors' readings from
:mod:`cable_calibration.sim.sensor_world`, the outside sensors where its laboratory has
them): ``--poses`` rest poses chosen D-optimally among
300 feasible ones, each the mean of 200 samples (2 s dwells at 100 Hz) of an encoder of
``--cable-noise`` (20 um) per sample and inclinometers of 0.001 deg. The fit starts from
``--start`` (``oracle``: the truth; ``nominal``: the design), under the default prior, the
noise components refitted; the pulley radii (``--radii``, a row each) ``held`` at the nominal
or estimated under a prior of the standard deviation given in millimetres (``0.1``: a
machined pulley's effective radius; ``5``: the old default); ``--true-radii`` makes the
simulated robot's radii the nominal ones (``nominal``: the reference's case, held at the
truth), keeps its own (``real``: 0.5 mm sd about the nominal) or puts each a number of
millimetres off the nominal, alternately above and below (``0.3``).

Per row, over seeds: rest poses, chi2/dof, the RMS of error / reported standard deviation
over the free parameters (the truth expressed in the same frame convention as the estimate,
so both are in the same gauge), and the mean platform-point error on ``--fresh`` fresh poses
(the model's direct kinematics from the encoders' readings, its frame A aligned to the true
one by the base points: :func:`cable_calibration.sim.accuracy.platform_point_error`), with
the nominal's beside it, and the registration error of a tracker's or mocap's frame (the
base points seen through the estimated registration against the truth's,
:func:`cable_calibration.sim.accuracy.registration_error`; the nominal start has the
registration 3-5 cm and 2-4 deg off).
Usage: python bench/sensor_sets.py [--seeds 2] [--poses 80] [--start oracle] [--radii held 0.1 5]
[--true-radii nominal real 0.3]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy loads BLAS

import argparse  # noqa: E402

import numpy as np  # noqa: E402

from cable_calibration.estimation.identification import IdentificationOptions, identify  # noqa: E402
from cable_calibration.estimation.noise_components import identify_with_noise_scales  # noqa: E402
from cable_calibration.estimation.identification import Prior  # noqa: E402
from cable_calibration.estimation.priors import prior_sigmas  # noqa: E402
from cable_calibration.model import eight_cable_robot, paper_robot  # noqa: E402
from cable_calibration.model.geometry import FrameConvention  # noqa: E402
from cable_calibration.model.robot import Noise, Physics, Workspace  # noqa: E402
from cable_calibration.model.sensors import SensorSet, default_sensors  # noqa: E402
from cable_calibration.model.sensors.inclinometers import Inclinometers  # noqa: E402
from cable_calibration.model.sensors.mocap import Mocap  # noqa: E402
from cable_calibration.model.sensors.tracker import Tracker  # noqa: E402
from cable_calibration.sim.accuracy import platform_point_error, registration_error  # noqa: E402
from cable_calibration.sim.sensor_world import LAB  # noqa: E402
from cable_calibration.model.sensors.swivels import SwivelEncoders  # noqa: E402
from cable_calibration.sim.simulation import sample_poses, simulate_calibration  # noqa: E402
from cable_calibration.sim.world import World  # noqa: E402

SAMPLES = 200  # samples averaged per rest pose (2 s at 100 Hz)
CANDIDATES = 300
CONVENTION = FrameConvention()


def sensor_sets(n_cables: int, pulleys: bool) -> dict[str, SensorSet]:
    """The sets of a robot of ``n_cables`` cables: alone (m >= 7), one inclinometer, two, two
    and a tracker, two and motion capture; with pulleys, swivel encoders alone and with two
    inclinometers; all."""
    two = default_sensors(n_cables, pulleys)
    tracker, mocap = Tracker(topic="t"), Mocap(topic="m")
    sets = {
        "+ 1 inclinometer": SensorSet(two.cables, (Inclinometers(present=(0,)),)),
        "+ 2 inclinometers": two,
        "+ tracker": SensorSet(two.cables, (*two.others, tracker)),
        "+ mocap": SensorSet(two.cables, (*two.others, mocap)),
        "all": SensorSet(two.cables, (*two.others, tracker, mocap)),
    }
    if n_cables >= 7:
        sets = {"cables alone": SensorSet(two.cables, ()), **sets}
    if pulleys:
        swivels = SwivelEncoders(n_pulleys=n_cables)
        sets["+ swivel"] = SensorSet(two.cables, (swivels,))
        sets["+ 2 incl. + swivel"] = SensorSet(two.cables, (*two.others, swivels))
        sets["all"] = SensorSet(two.cables, (*two.others, swivels, tracker, mocap))
    return sets


def robots():
    """(name, module, workspace, physics, stiffness) of the two bundled robots."""
    e8 = eight_cable_robot
    return [
        ("eight-cable pulley robot", e8, e8.workspace(), e8.physics(), np.full(8, e8.STIFFNESS)),
        ("paper robot", paper_robot, Workspace(), Physics(), None),
    ]


def _geometries(module, sensors: SensorSet, true_radii: str):
    truth = module.true_geometry(CONVENTION, sensors)
    nominal = module.nominal_geometry(sensors=sensors, convention=CONVENTION)
    if truth.has_pulleys and true_radii == "nominal":
        truth = truth.replace(pulley_radii=nominal.pulley_radii)
    elif truth.has_pulleys and true_radii != "real":  # millimetres off, alternately above and below
        signs = np.where(np.arange(nominal.n_cables) % 2 == 0, 1.0, -1.0)
        truth = truth.replace(pulley_radii=nominal.pulley_radii + signs * float(true_radii) * 1e-3)
    for sensor in sensors.others:
        if sensor.kind in LAB:  # the registration a few cm and degrees off at the nominal
            truth = truth.with_sensor_values(sensor.kind, LAB[sensor.kind])
            off = LAB[sensor.kind] + np.concatenate([np.zeros(len(LAB[sensor.kind]) - 6), REGISTRATION_OFF])
            nominal = nominal.with_sensor_values(sensor.kind, off)
    return truth, nominal


REGISTRATION_OFF = np.array([0.03, -0.04, 0.05, 0.02, -0.03, 0.04])  # m, then a rotation vector's rad


def _prior(nominal, radii: str) -> Prior:
    """The default prior, the radii's standard deviation ``radii`` mm (``held``: the default's)."""
    sigma = prior_sigmas(nominal)
    if nominal.has_pulleys and radii != "held":
        sigma[nominal.layout.radii] = float(radii) * 1e-3
    return Prior(nominal, np.where(sigma > 0, sigma, np.inf))


def calibrate(data, truth, nominal, start: str, radii: str, workspace: Workspace):
    """The fit of ``data`` from the truth (at the true poses; its radii the nominal ones) or
    the nominal (poses from the workspace's home), the radii held at the nominal or
    estimated under a prior of ``radii`` mm."""
    free = CONVENTION.free(nominal.layout)
    if nominal.has_pulleys and radii == "held":
        layout = nominal.layout
        free = np.setdiff1d(free, np.arange(layout.radii.start, layout.radii.stop))
    options = IdentificationOptions(prior=_prior(nominal, radii))
    geometry = truth.replace(pulley_radii=nominal.pulley_radii) if start == "oracle" else nominal
    kw = (
        dict(position0=data.position, rotation0=data.rotation)
        if start == "oracle"
        else dict(home=workspace.home(nominal))
    )
    first = identify(data.observations, geometry, convention=CONVENTION, free_indices=free, options=options, **kw)
    fit, _ = identify_with_noise_scales(data.observations, first, convention=CONVENTION, options=options)
    return fit


def run_row(module, workspace, physics, stiffness, sensors, args, radii: str, true_radii: str):
    """Figures of one robot and sensor set over seeds, the radii ``held`` or under a prior of
    ``radii`` mm, the truth's ``true_radii``: (poses, chi2/dof, z rms, point error, nominal's,
    converged, registration error: the largest of its outside sensors', NaN without) per seed."""
    truth, nominal = _geometries(module, sensors, true_radii)
    world = World(truth, stiffness, physics) if truth.has_pulleys or stiffness is not None else None
    noise = Noise(cable=args.cable_noise)
    rows = []
    for seed in range(args.seeds):
        rng = np.random.default_rng(4000 + seed)
        data = simulate_calibration(
            truth, nominal, CANDIDATES, args.poses, rng, workspace=workspace, physics=physics, noise=noise,
            samples=SAMPLES, world=world,
        )  # fmt: skip
        fit = calibrate(data, truth, nominal, args.start, radii, workspace)
        free = fit.free_indices
        z = (fit.geometry.to_vector() - truth.to_vector())[free] / fit.std[free]
        p, r = sample_poses(truth, args.fresh, rng, workspace, physics)
        errors = [
            platform_point_error(g, truth, p, r, world=world, stiffness=stiffness) for g in (fit.geometry, nominal)
        ]
        outside = [registration_error(fit.geometry, truth, s.kind) for s in sensors.others if s.kind in LAB]
        registration = max(outside) if outside else np.nan
        rows.append((fit.n_poses, fit.chi2_dof, float(np.sqrt(np.mean(z**2))), *errors, fit.success, registration))
    return np.array(rows, dtype=float)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--poses", type=int, default=80)
    parser.add_argument("--fresh", type=int, default=300)
    parser.add_argument("--cable-noise", type=float, default=20e-6, help="m per encoder sample (default 20e-6)")
    parser.add_argument("--start", choices=("oracle", "nominal"), default="oracle")
    parser.add_argument("--radii", nargs="+", type=_radii_choice, default=["held", "0.1", "5"], help="held, or mm")
    parser.add_argument(
        "--true-radii", nargs="+", type=_true_radii_choice, default=["nominal"], help="nominal, real, or mm"
    )
    parser.add_argument("--robots", nargs="+", default=["eight", "paper"], choices=("eight", "paper"))
    args = parser.parse_args()
    print(
        f"{args.poses} rest poses of {SAMPLES} samples, {args.cable_noise * 1e6:g} um per encoder sample; start: "
        f"{args.start}; {args.seeds} seeds; error on {args.fresh} "
        "fresh poses"
    )
    heading = f"{'robot':26s} {'sensors':18s} {'true radii':10s} {'radii':9s} {'poses':>5s} {'chi2/dof':>8s}"
    print(f"{heading} {'err/sd':>7s} {'point err':>10s} {'nominal':>8s} {'registration':>12s}")
    for name, module, workspace, physics, stiffness in robots():
        if name.split()[0].split("-")[0] not in args.robots:
            continue
        pulleys = module is eight_cable_robot
        for label, sensors in sensor_sets(8 if pulleys else 6, pulleys).items():
            for true_radii in args.true_radii if pulleys else ["-"]:
                for radii in args.radii if pulleys else ["-"]:
                    f = run_row(module, workspace, physics, stiffness, sensors, args, radii, true_radii)
                    _print_row(name, label, true_radii, radii, f)


def _print_row(name: str, label: str, true_radii: str, radii: str, f: np.ndarray) -> None:
    ok = "" if np.all(f[:, 5]) else f"  ({int(len(f) - f[:, 5].sum())} not converged)"
    radii = radii if radii in ("held", "-") else f"sd {radii}"
    registration = "-" if np.isnan(f[0, 6]) else f"{np.mean(f[:, 6]) * 1e3:.4f} mm"
    print(
        f"{name:26s} {label:18s} {true_radii:10s} {radii:9s} {np.mean(f[:, 0]):5.0f} {np.mean(f[:, 1]):8.3f} "
        f"{np.mean(f[:, 2]):7.2f} {np.mean(f[:, 3]) * 1e3:7.4f} mm {np.mean(f[:, 4]) * 1e3:6.2f} mm "
        f"{registration:>12s}{ok}",
        flush=True,
    )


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
