"""The loop's guidance job: what the calibrator knows, as the snapshot the next poses are
suggested from; after a change, the recovery's prior and the suspected groups' emphasis."""

from __future__ import annotations

import numpy as np

from cable_calibration.estimation.observability import information_factors
from cable_calibration.io.settings import Settings
from cable_calibration.model.kinematics import encoder_readings
from cable_calibration.model.sensors.inclinometers import errors_of
from cable_calibration.model.sensors.tilt_model import tilts
from cable_calibration.model.workspace_poses import sample_poses
from cable_calibration.online.calibrator import Calibrator
from cable_calibration.online.change_detection import Change, GroupChange, parameter_groups
from cable_calibration.online.guidance_job import guidance_job
from cable_calibration.online.loop_types import Recovery
from cable_calibration.planning.criterion import prior_information
from cable_calibration.planning.guidance import GuidanceJob, GuidanceSettings, suggest

from helpers import rest_pose
from ros_helpers import CONFIG


def _calibrator(settings, n=30, seed=6):
    """A calibrator whose window holds n noise-free rest poses of the nominal robot."""
    nominal = settings.nominal()
    position, rotation = sample_poses(nominal, n, np.random.default_rng(seed), settings.workspace(), settings.physics())
    sigmas = settings.sensors().sample_sigmas / np.sqrt(100)
    readings, angles = encoder_readings(nominal, position, rotation), tilts(rotation, errors_of(nominal).gamma)
    m = nominal.n_cables
    poses = [
        rest_pose(10.0 * i, 10.0 * i + 2, readings[i], angles[i], sigmas[:m], sigmas[m:], 100, (100, 100))
        for i in range(n)
    ]
    cal = Calibrator(settings.calibrator_config())
    cal.add_rest_poses(poses)
    return cal


def test_the_job_is_the_window_and_the_noise():
    settings = Settings.from_file(CONFIG)
    cal = Calibrator(settings.calibrator_config())
    assert guidance_job(cal, GuidanceSettings(), settings.workspace(), seed=0) is None  # an empty window
    cal = _calibrator(settings)
    job = guidance_job(cal, GuidanceSettings(), settings.workspace(), seed=0, generation=7)
    assert job.factors.shape == (len(cal.window), 2, 40) and job.generation == 7 and job.emphasis is None
    np.testing.assert_allclose(job.sigmas, settings.sensors().sample_sigmas / np.sqrt(100))
    np.testing.assert_allclose(job.prior_sigma, settings.identification_options().prior.sigma[job.free])


def test_after_a_change_the_suspected_groups_weigh_more():
    """A change named 'base anchor 5' makes the suggestions favour the poses that best
    resolve anchor 5: the first suggestion lowers its variance at least as much as the
    first one without the emphasis; and the loop's guidance job holds the recovery's prior
    (the geometry before the change known to its standard deviations, anchor 5 not)."""
    settings = Settings.from_file(CONFIG)
    nominal, convention, ws = settings.nominal(), settings.convention(), settings.workspace()
    cal = _calibrator(settings)
    group = next(g for g in parameter_groups(convention, nominal) if g.name == "base anchor 5")
    change = Change(0.0, 1.0, 3, 50.0, 20.0, (GroupChange(group, np.zeros(3), np.full(3, 1e-3)),))
    before_std = np.full(nominal.layout.n_params, 1e-5)
    cal.recovery = Recovery(change, nominal, before_std)
    job = guidance_job(cal, GuidanceSettings(count=2, candidates=200), ws, seed=3)
    anchor = group.released()
    assert np.allclose(np.delete(job.prior_sigma, anchor), 1e-5)  # the geometry before the change
    assert np.allclose(job.prior_sigma[anchor], settings.identification_options().prior.sigma[job.free][anchor])
    assert job.emphasis.shape == (len(job.free), 3)
    plain = suggest(GuidanceJob(**{**job.__dict__, "emphasis": None}))
    weighted = suggest(job)
    info = prior_information(job.prior_sigma) + np.einsum("nki,nkj->ij", job.factors, job.factors)

    def anchor_variance(s):
        f = information_factors(nominal, s.position[:1], s.rotation[:1], job.sigmas)[0][:, job.free]
        return np.trace(np.linalg.inv(info + f.T @ f)[np.ix_(anchor, anchor)])

    assert anchor_variance(weighted) <= anchor_variance(plain) * (1 + 1e-9)
