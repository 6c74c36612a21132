"""The trial of one identification (``run_job``) on a robot with elastic cables: what it
installs (every window pose's information factors and the covariance of the free
parameters, which weigh the window and arm the change detector) carries the cables' stretch,
also when the validated trial was refitted on every pose (that copy once left it out)."""

from pathlib import Path

import numpy as np
from helpers import rest_pose
import pytest

from cable_calibration.model.sensors.inclinometers import errors_of
from cable_calibration.estimation.noise_components import scaled
from cable_calibration.estimation.observability import information_factors
from cable_calibration.io.settings import Settings
from cable_calibration.model import eight_cable_robot
from cable_calibration.model.sensors.tilt_model import tilts
from cable_calibration.model.robot import Noise
from cable_calibration.online.calibrator import Calibrator
from cable_calibration.online.rest_poses import RestPose
from cable_calibration.online.trial import run_job
from cable_calibration.sim.simulation import sample_poses
from cable_calibration.sim.world import World

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = 100  # sensor samples averaged per dwell
N_POSES = 40


def _dwells(rng: np.random.Generator) -> list[RestPose]:
    """Rest poses of the eight-cable robot as the simulator's world measures them (its own
    pulley wraps, stretch and tensions), each the mean of ``SAMPLES`` white-noise samples,
    with the cables' tensions as a force sensor would give them."""
    truth = eight_cable_robot.true_geometry()
    physics = eight_cable_robot.physics()
    world = World(truth, np.full(truth.n_cables, eight_cable_robot.STIFFNESS), physics)
    position, rotation = sample_poses(truth, N_POSES, rng, eight_cable_robot.workspace(), physics)
    readings, tension = world.measure(position, rotation)
    angles = tilts(rotation, errors_of(truth).gamma, errors_of(truth).bias, errors_of(truth).scale)
    noise, root = Noise(), np.sqrt(SAMPLES)
    sigma_cable, sigma_tilt = np.full(truth.n_cables, noise.cable / root), np.full(2, noise.tilt / root)
    return [
        rest_pose(
            start=1000.0 + 4.0 * k,
            end=1002.0 + 4.0 * k,
            readings=readings[k] + rng.normal(0.0, sigma_cable),
            tilts=angles[k] + rng.normal(0.0, sigma_tilt),
            sigma_readings=sigma_cable,
            sigma_tilts=sigma_tilt,
            n_lengths=SAMPLES,
            n_tilts=(SAMPLES, SAMPLES),
            tensions=tension[k],
        )
        for k in range(N_POSES)
    ]


@pytest.fixture(scope="module")
def elastic_outcome():
    config = Settings.from_file(ROOT / "config" / "eight_cable_robot.yaml").calibrator_config()
    cal = Calibrator(config)
    cal.add_rest_poses(_dwells(np.random.default_rng(5)))
    assert len(cal.window) == N_POSES and cal.stretch.counts == {"stretch_from_effort": N_POSES}
    job = cal.prepare()
    return job, run_job(job)


def test_the_installed_covariance_of_elastic_cables_carries_their_stretch(elastic_outcome):
    job, outcome = elastic_outcome
    assert outcome.decision.accepted, outcome.decision
    assert len(outcome.train) == N_POSES  # the validated trial was refitted on every pose: its copy of the covariance
    obs = job.observations
    assert obs.stretch is not None and np.all(obs.stretch > 1.0)
    free = job.convention.free(outcome.result.geometry.layout)
    sigmas = scaled(obs, outcome.scales.factors).sigmas

    def shares(stretch):
        """Each pose's share F^T F of the information (basis-free: F is defined up to a turn of its rows)."""
        f = information_factors(outcome.result.geometry, outcome.position, outcome.rotation, sigmas, stretch)
        return np.einsum("nki,nkj->nij", f[:, :, free], f[:, :, free])

    def std(per_pose):
        return np.sqrt(
            np.diag(np.linalg.pinv(per_pose.sum(axis=0) + np.diag(1.0 / job.options.prior.sigma[free] ** 2)))
        )

    elastic, rigid = shares(obs.stretch), shares(None)
    assert np.max(np.abs(std(rigid) / std(elastic) - 1.0)) > 1e-3  # the stretch matters, or this test proves nothing
    installed = np.einsum("nki,nkj->nij", outcome.factors, outcome.factors)
    np.testing.assert_allclose(installed, elastic, rtol=1e-8, atol=0.0)
    np.testing.assert_allclose(np.sqrt(np.diag(outcome.covariance)), std(elastic), rtol=1e-6, atol=0.0)
