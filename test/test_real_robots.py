"""Real cable robots: eight cables over swivelling pulleys, elastic cables. Data come from
the simulator's world (its own wrap construction, stretch and tensions); the estimator must
recover the truth, and the model without pulleys and stretch must not fit."""

from dataclasses import replace
from itertools import product

import numpy as np
from helpers import observations, rest_pose, sigma_tilts_of, tilts_of
import pytest

from cable_calibration.errors import InputError
from cable_calibration.estimation.identification import IdentificationOptions, Prior, identify
from cable_calibration.estimation.priors import prior_of
from cable_calibration.model import eight_cable_robot, paper_robot
from cable_calibration.model.kinematics import (
    GRAVITY,
    direct_kinematics,
    encoder_readings,
    gravity_wrench,
    wrench_matrix,
)
from cable_calibration.model.measurement import Observations
from cable_calibration.model.robot import Physics, Workspace
from cable_calibration.model.rotations import exp_so3
from cable_calibration.model.sensors import SensorSet, default_sensors
from cable_calibration.model.statics import feasible_tensions, tensions_within_limits
from cable_calibration.model.stretch import stretch_factors
from cable_calibration.online.stretch_source import StretchSource
from cable_calibration.sim.simulation import simulate_calibration
from cable_calibration.sim.world import World, cable_paths


def _options(nominal):
    """The default prior, the eight-cable robot's radii's that of its params files (the
    tolerance its pulleys are drawn with)."""
    prior = prior_of(nominal)
    if nominal.has_pulleys:
        sigma = prior.sigma.copy()
        sigma[nominal.layout.radii] = eight_cable_robot.RADIUS_TOLERANCE
        prior = Prior(nominal, sigma)
    return IdentificationOptions(prior=prior)


@pytest.fixture(scope="module")
def eight():
    truth, nominal = eight_cable_robot.true_geometry(), eight_cable_robot.nominal_geometry()
    world = World(truth, np.full(8, eight_cable_robot.STIFFNESS), eight_cable_robot.physics())
    data = simulate_calibration(
        truth,
        nominal,
        200,
        100,
        np.random.default_rng(0),
        workspace=eight_cable_robot.workspace(),
        physics=eight_cable_robot.physics(),
        samples=100,
        world=world,
    )
    return truth, nominal, data


def test_eight_cables_with_pulleys_and_stretch_recover_the_truth(eight):
    truth, nominal, data = eight
    home = eight_cable_robot.workspace().home(nominal)
    result = identify(data.observations, nominal, home=home, options=_options(nominal))
    assert result.success, result.message
    assert 0.7 < result.chi2_dof < 1.4
    free = result.free_indices
    ratio = (result.geometry.to_vector() - truth.to_vector())[free] / result.std[free]
    assert 0.6 < np.sqrt(np.mean(ratio**2)) < 1.4 and np.max(np.abs(ratio)) < 4.5
    radii = truth.layout.radii
    assert np.all(np.abs(result.geometry.pulley_radii - truth.pulley_radii) < 4 * result.std[radii])
    assert np.max(result.std[radii]) < 1e-4  # the radii are identified, to tens of micrometres
    # The model without stretch, and without pulleys as well, does not fit: a misfit, not an estimate.
    rigid = Observations(data.observations.values, data.observations.sigmas, data.observations.sensors)
    without = identify(rigid, nominal, home=home, options=_options(nominal))
    point = nominal.replace(pulley_radii=None, pulley_axes=None)
    neither = identify(rigid, point, home=eight_cable_robot.workspace().home(point), options=_options(point))
    assert without.chi2_dof > 50 and neither.chi2_dof > 50


def test_direct_kinematics_of_eight_cables_is_a_least_squares_pose(eight):
    truth, _, data = eight
    readings = encoder_readings(truth, data.position[:10], data.rotation[:10])
    dk = direct_kinematics(truth, readings, *eight_cable_robot.workspace().home(truth))
    assert dk.converged.all() and np.allclose(dk.position, data.position[:10], atol=1e-8)
    noisy = readings + np.random.default_rng(1).normal(0, 1e-5, readings.shape)  # inconsistent lengths
    dk = direct_kinematics(truth, noisy, *eight_cable_robot.workspace().home(truth))
    assert dk.converged.all() and np.max(np.abs(dk.position - data.position[:10])) < 1e-4
    with pytest.raises(InputError, match="\\(N, 8\\) for 8 cables"):
        direct_kinematics(truth, readings[:, :6], *eight_cable_robot.workspace().home(truth))


def test_tension_feasibility_is_a_linear_program():
    truth = eight_cable_robot.true_geometry()
    physics = eight_cable_robot.physics()
    position, rotation = eight_cable_robot.workspace().home(truth)
    ok, t = tensions_within_limits(
        truth, position, rotation, mass=physics.mass, center_of_mass=physics.center_of_mass, minimum=5.0, maximum=1500.0
    )
    assert ok[0] and np.all(t >= 5.0) and np.all(t <= 1500.0)
    w, g = (
        wrench_matrix(truth, position, rotation)[0],
        gravity_wrench(rotation[None], physics.mass, physics.center_of_mass)[0],
    )
    assert np.allclose(w @ t[0], -g, atol=1e-6)  # the weight is balanced
    # Limits no distribution meets: the total pull must hold 196 N.
    assert feasible_tensions(w, g, 0.0, 10.0) is None
    ok, t = tensions_within_limits(
        truth, position, rotation, mass=physics.mass, center_of_mass=physics.center_of_mass, minimum=0.0, maximum=10.0
    )
    assert not ok[0] and np.all(np.isnan(t))
    # The LP itself (the pre-check bypassed): a minimum near what the pre-check's answer holds.
    x = feasible_tensions(w, g, 20.0, 1500.0)
    assert x is not None and np.all(x >= 20.0 - 1e-7) and np.allclose(w @ x, -g, atol=1e-6)
    # Upside down the cables would have to push: infeasible.
    flipped = rotation @ np.diag([1.0, -1.0, -1.0])
    assert not Physics(mass=20.0, center_of_mass=(0.0, 0.0, 0.0), tension_min=1.0, tension_max=1e4).feasible(
        truth, position + [0, 0, 4.0], flipped
    )[0]
    # No poses at all: no answers (a filter that has already refused every pose).
    assert physics.feasible(truth, np.zeros((0, 3)), np.zeros((0, 3, 3))).shape == (0,)


def test_a_redundant_world_never_pulls_with_a_pushing_cable():
    """A pose the statics can hold but the closed-form distribution cannot (it ran out of free
    tensions at -497 N): the world's controller takes the most central tensions within the
    limits, and they hold the platform."""
    cables = default_sensors(8, True).cables
    truth = eight_cable_robot.true_geometry(sensors=SensorSet(cables, ()))  # cables alone: B from its points
    physics = eight_cable_robot.physics()
    position, rotation = np.array([[2.109, 1.654, -1.364]]), exp_so3(np.array([[-0.005, 0.175, -0.155]]))
    assert physics.feasible(truth, position, rotation)[0]
    _, pulls = cable_paths(truth, position, rotation)
    world = World(truth, np.full(8, eight_cable_robot.STIFFNESS), physics)
    tension = world.tensions(rotation, pulls)[0]
    assert np.all(tension >= physics.tension_min - 1e-6) and np.all(tension <= physics.tension_max + 1e-6)
    arms = rotation[0] @ truth.platform.T  # (3, m): the points from B's origin, in A
    com = rotation[0] @ np.asarray(physics.center_of_mass)
    weight = np.array([0.0, 0.0, -physics.mass * GRAVITY])
    assert np.allclose(pulls[0].T @ tension, -weight, atol=1e-6)  # forces balance
    assert np.allclose(np.cross(arms.T, pulls[0]).T @ tension, -np.cross(com, weight), atol=1e-6)  # moments


def test_six_elastic_cables_take_the_static_tensions():
    truth, nominal = paper_robot.true_geometry(), paper_robot.nominal_geometry()
    physics = Physics()
    world = World(truth, np.full(6, 5e3), physics)  # a soft cable: about 1e-3 of strain at 5 N
    rng = np.random.default_rng(4)
    data = simulate_calibration(truth, nominal, 300, 60, rng, samples=100, world=world)
    obs = data.observations
    assert obs.stretch is not None and obs.stretch.max() > 1.0005
    # The loop's stretch from statics, at the poses and geometry of a calibration: the world's
    # own tensions (from its wrap construction) and the model's statics agree.
    source = StretchSource(6, np.full(6, 5e3), physics)
    stretch = []
    for k in range(len(obs)):
        pose = rest_pose(
            0.0, 1.0, obs.readings[k], tilts_of(obs)[k], obs.sigma_readings[k], sigma_tilts_of(obs)[k], 100, (100, 100)
        )
        stretch.append(source.apply(pose, truth, data.position[k], data.rotation[k]).stretch)
    assert source.counts == {"stretch_from_statics": len(obs)} and not source.warning
    assert np.max(np.abs(np.array(stretch) - obs.stretch)) < 1e-12
    home = Workspace().home(nominal)
    elastic = observations(obs.readings, tilts_of(obs), obs.sigma_readings, sigma_tilts_of(obs), np.array(stretch))
    result = identify(elastic, nominal, home=home, options=_options(nominal))
    assert result.success and result.chi2_dof < 1.5
    rigid = observations(obs.readings, tilts_of(obs), obs.sigma_readings, sigma_tilts_of(obs))
    assert identify(rigid, nominal, home=home, options=_options(nominal)).chi2_dof > 5 * result.chi2_dof


def test_stretch_without_tensions_is_said_and_rigid():
    source = StretchSource(8, np.full(8, 2e5))
    pose = rest_pose(0.0, 1.0, np.ones(8), np.zeros(2), np.full(8, 1e-6), np.full(2, 1e-6), 100, (100, 100))
    assert source.apply(pose, eight_cable_robot.nominal_geometry(), np.zeros(3), np.eye(3)).stretch is None
    assert "cannot model cable stretch" in source.warning and source.counts == {"stretch_not_modelled": 1}
    measured = source.apply(
        pose.__class__(**{**pose.__dict__, "tensions": np.full(8, 100.0)}),
        eight_cable_robot.nominal_geometry(),
        np.zeros(3),
        np.eye(3),
    )
    assert np.allclose(measured.stretch, 1.0 + 100.0 / 2e5)
    with pytest.raises(InputError, match="8 values"):
        StretchSource(8, np.full(6, 2e5))
    with pytest.raises(InputError, match=">= 0"):
        stretch_factors(np.ones((1, 6)), np.array([1.0, 1, 1, 1, 1, -1]))


def test_the_eight_cable_workspace_is_what_its_frame_holds():
    """The bundled eight-cable box (+-0.8 m, +-0.7 m, +-10 deg; bench/workspace_extent.py): every
    one of its 64 corners held with the tensions 1 N (workspace.min_tension_margin) inside their
    limits, at the nominal and the real robot, the platform's points 0.4 m inside the frame's walls,
    0.8 m under the pulleys and 0.3 m above the floor, and no cable inside the platform's box."""
    corners = np.array(list(product((-1.0, 1.0), repeat=6)))
    physics = eight_cable_robot.physics()
    workspace, nominal = eight_cable_robot.workspace(), eight_cable_robot.nominal_geometry()
    margin = workspace.min_tension_margin
    assert margin == 1.0
    narrowed = replace(physics, tension_min=physics.tension_min + margin, tension_max=physics.tension_max - margin)
    for geometry in (nominal, eight_cable_robot.true_geometry()):
        assert narrowed.feasible(geometry, *workspace.at(nominal, corners)).all()
    position, rotation = workspace.at(nominal, corners)
    points = np.einsum("nij,kj->nki", rotation, nominal.platform) + position[:, None, :]
    top = nominal.base[:, 2].max()
    assert np.all(points[..., :2] > nominal.base[:, :2].min(axis=0) + 0.4)
    assert np.all(points[..., :2] < nominal.base[:, :2].max(axis=0) - 0.4)
    assert np.all(points[..., 2] < top - 0.8) and np.all(points[..., 2] > top - eight_cable_robot.HEIGHT + 0.3)
    # The limit that sets the box: no cable, straight from a_i to b_i, runs into the box the platform's
    # attachment points span in frame B (nominal geometry, no margin; +-0.82 m across would enter it).
    assert _deepest_cable_in_platform(nominal, position, rotation) <= 0.0


def _deepest_cable_in_platform(geometry, position, rotation, steps: int = 200) -> float:
    """The deepest (m) any point of a cable, its last 1 % at b_i left out, lies inside the platform's box
    (the box of the attachment points in frame B; <= 0: outside it), over the poses."""
    ends = np.einsum("nij,kj->nki", rotation, geometry.platform) + position[:, None, :]
    low, high = geometry.platform.min(axis=0), geometry.platform.max(axis=0)
    t = np.linspace(0.0, 0.99, steps)[None, :, None]
    deepest = -np.inf
    for i in range(geometry.n_cables):
        along = geometry.base[i] + t * (ends[:, i] - geometry.base[i])[:, None, :] - position[:, None, :]
        in_b = np.einsum("nji,ntj->nti", rotation, along)  # R^T (a_i + t (b_i - a_i) - p)
        deepest = max(deepest, float(np.minimum(in_b - low, high - in_b).min(axis=2).max()))
    return deepest


def test_workspace_coordinates_of_another_shape_are_refused():
    """``Workspace.at`` takes (n, 6) or (6,) box coordinates; an (n, 5) array whose size six
    divides is refused, not regrouped."""
    workspace, nominal = eight_cable_robot.workspace(), eight_cable_robot.nominal_geometry()
    position, rotation = workspace.at(nominal, np.zeros(6))
    assert position.shape == (1, 3) and rotation.shape == (1, 3, 3)
    for shape in ((6, 5), (2, 2, 6), (7,)):
        with pytest.raises(InputError, match="workspace coordinates"):
            workspace.at(nominal, np.zeros(shape))
