"""Swivelling pulleys: the length formula on hand-worked cases, its Jacobians against finite
differences, and the estimator's closed form against the simulator's own construction."""

import numpy as np
import pytest
from helpers import central_differences, pose_differences

from cable_calibration.errors import GeometryError, InputError
from cable_calibration.model import eight_cable_robot, paper_robot
from cable_calibration.model.kinematics import cable_jacobians, cable_lengths, pulley_lengths
from cable_calibration.model.pose_solver import apply_pose_increment
from cable_calibration.model.robot import Workspace
from cable_calibration.sim.world import cable_paths

UP = np.array([[0.0, 0.0, 1.0]])


@pytest.mark.parametrize(
    "v, r, length, tangent",
    [
        # Centre (1, 0, 0); P level with it at 2 r: the cable goes up from a (the circle's
        # leftmost point), over the top and leaves at 60 deg toward P: wrap 2 pi / 3, span sqrt 3.
        ((3.0, 0.0, 0.0), 1.0, 2 * np.pi / 3 + np.sqrt(3), (np.sqrt(3) / 2, 0.0, -0.5)),
        # P straight above the centre at 2 r: the first tangent point is at 150 deg: wrap pi / 6.
        ((1.0, 0.0, 2.0), 1.0, np.pi / 6 + np.sqrt(3), (0.5, 0.0, np.sqrt(3) / 2)),
        # P straight below the centre: the cable goes over the top and round to -30 deg: 7 pi / 6.
        ((1.0, 0.0, -2.0), 1.0, 7 * np.pi / 6 + np.sqrt(3), (-0.5, 0.0, -np.sqrt(3) / 2)),
        # The same below, with the plane swivelled to the y axis and a radius of 0.5 m.
        ((0.0, 0.5, -1.0), 0.5, 0.5 * 7 * np.pi / 6 + np.sqrt(0.75), (0.0, -0.5, -np.sqrt(3) / 2)),
        # r = 0: a point anchor, |v|.
        ((1.0, 2.0, -2.0), 0.0, 3.0, (1 / 3, 2 / 3, -2 / 3)),
    ],
)
def test_length_formula_on_hand_worked_cases(v, r, length, tangent):
    lengths, grad, _, _ = pulley_lengths(np.array([[v]]), np.array([r]), UP)
    assert lengths[0, 0] == pytest.approx(length, abs=1e-12)
    assert np.allclose(grad[0, 0], tangent, atol=1e-12)  # the unit tangent toward P: the pull is its opposite
    # The simulator's construction (circle, tangent found numerically) agrees.
    geometry = paper_robot.nominal_geometry()
    base = np.zeros((6, 3))
    platform = np.zeros((6, 3))
    platform[0] = v
    g = geometry.replace(base=base, platform=platform, pulley_radii=np.full(6, r), pulley_axes=np.tile(UP, (6, 1)))
    lengths_w, pulls = cable_paths(g.replace(platform=np.tile(v, (6, 1))), np.zeros(3), np.eye(3))
    assert lengths_w[0, 0] == pytest.approx(length, abs=1e-9)
    assert np.allclose(-pulls[0, 0], tangent, atol=1e-9)


def test_a_point_inside_its_pulley_is_an_error_not_a_length():
    with pytest.raises(InputError, match="inside its pulley"):
        pulley_lengths(np.array([[[1.5, 0.0, 0.0]]]), np.array([1.0]), UP)  # rho = 0.5 < r


def test_bad_pulleys_are_refused():
    g = paper_robot.nominal_geometry()
    with pytest.raises(GeometryError, match="unit vectors: cables \\[2\\]"):
        g.replace(pulley_radii=np.full(6, 0.02), pulley_axes=np.array([[0, 0, 1.0], [0, 0, 2.0]] + [[0, 0, 1.0]] * 4))
    with pytest.raises(GeometryError, match=">= 0"):
        g.replace(pulley_radii=np.array([0.02, -0.01, 0.02, 0.02, 0.02, 0.02]))
    with pytest.raises(GeometryError, match="shape \\(6,\\)"):
        g.replace(pulley_radii=np.full(8, 0.02))


def _pulley_robot():
    truth = eight_cable_robot.true_geometry()
    rng = np.random.default_rng(3)
    axes = np.array([[0.0, 0.0, 1.0]] * 8) + rng.normal(0, 0.2, (8, 3))  # tilted swivel axes, to exercise every term
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    truth = truth.replace(pulley_axes=axes)
    home = Workspace(home_depth=1.8, home_yaw=0.0).home(truth)
    n = 6
    delta = np.hstack([rng.uniform(-0.5, 0.5, (n, 3)), rng.uniform(-0.15, 0.15, (n, 3))])
    position, rotation = apply_pose_increment(np.tile(home[0], (n, 1)), np.tile(home[1], (n, 1, 1)), delta)
    return truth, position, rotation


def test_the_closed_form_matches_the_simulators_construction():
    truth, position, rotation = _pulley_robot()
    jac = cable_jacobians(truth, position, rotation)
    lengths, pulls = cable_paths(truth, position, rotation)
    assert np.max(np.abs(jac.lengths - lengths)) < 1e-9
    assert np.max(np.abs(jac.direction + pulls)) < 1e-8  # the cable pulls along the tangent
    assert np.all(
        jac.lengths
        > np.linalg.norm(position[:, None] + np.einsum("njk,ik->nij", rotation, truth.platform) - truth.base, axis=2)
    )


def test_pulley_jacobians_match_finite_differences():
    truth, position, rotation = _pulley_robot()
    jac = cable_jacobians(truth, position, rotation)
    h = 1e-6
    fd = pose_differences(lambda p, r: cable_lengths(truth, p, r), position, rotation, h)
    for k in range(6):  # pose increments
        assert np.allclose(fd[:, :, k], jac.pose[:, :, k], atol=1e-8)
    for field, analytic in (("base", jac.base), ("platform", jac.platform)):
        fd = central_differences(
            lambda pts: cable_lengths(truth.replace(**{field: pts}), position, rotation), getattr(truth, field), h
        )
        for i in range(8):
            for k in range(3):
                assert np.allclose(fd[:, i, i, k], analytic[:, i, k], atol=1e-8)
                assert np.allclose(np.delete(fd[:, :, i, k], i, axis=1), 0.0, atol=1e-10)
    fd = central_differences(
        lambda radii: cable_lengths(truth.replace(pulley_radii=radii), position, rotation), truth.pulley_radii, h
    )
    for i in range(8):  # radius
        assert np.allclose(fd[:, i, i], jac.radius[:, i], atol=1e-8)
    # The axis, as a free 3-vector (the formula reads e as given), the same step on every cable's.
    vec = position[:, None] + np.einsum("njk,ik->nij", rotation, truth.platform) - truth.base
    fd = central_differences(
        lambda e: pulley_lengths(vec, truth.pulley_radii, truth.pulley_axes + e)[0], np.zeros(3), h
    )
    for k in range(3):
        assert np.allclose(fd[:, :, k], jac.axis[:, :, k], atol=1e-8)


def test_radius_zero_is_the_point_anchor_model(truth, poses):
    position, rotation = poses[0][:10], poses[1][:10]
    point = cable_jacobians(truth, position, rotation)
    zero = cable_jacobians(truth.replace(pulley_radii=np.zeros(6)), position, rotation)
    for a, b in (
        (point.lengths, zero.lengths),
        (point.pose, zero.pose),
        (point.base, zero.base),
        (point.platform, zero.platform),
    ):
        assert np.allclose(a, b, atol=1e-12)
    # A radius of zero leaves the layout with the radii (the model has pulleys) ...
    assert zero.radius is not None and truth.replace(pulley_radii=np.zeros(6)).layout.n_params == 53
    # ... while the point-anchor geometry keeps the 47-vector.
    assert truth.layout.n_params == 47 and point.radius is None


def test_pulley_report_says_how_well_the_data_see_the_radii():
    """A diagnostic: the radii are always estimated under their prior (below)."""
    from cable_calibration.estimation.identifiability import pulley_report
    from cable_calibration.sim.simulation import sample_poses

    truth = eight_cable_robot.true_geometry()
    position, rotation = sample_poses(
        truth, 60, np.random.default_rng(0), eight_cable_robot.workspace(), eight_cable_robot.physics()
    )
    dwell = np.concatenate([np.full(8, 1e-6), np.full(2, 1.7e-6)])  # dwell-level noise: radii to tens of micrometres
    report = pulley_report(truth, position, rotation, dwell)
    assert np.all(report.radius_std < 1e-4)
    assert np.all(report.along_axis_std < 1e-3) and report.axis_std.shape == (8,)
    assert "held at the nominal" in report.summary()
    # Ten poses and metre-level noise: the data say nothing of the radii (their prior holds them).
    poor = pulley_report(truth, position[:10], rotation[:10], np.concatenate([np.full(8, 1e-2), np.full(2, 1e-2)]))
    assert np.all(poor.radius_std > 1e-3)
    with pytest.raises(InputError, match="needs a geometry with pulleys"):
        pulley_report(paper_robot.true_geometry(), position[:3], rotation[:3], np.ones(8))


@pytest.mark.parametrize("sigma, near", [(1e-6, "nominal"), (5e-3, "truth")])
def test_the_radii_prior_alone_decides_how_far_the_data_move_them(sigma, near):
    """Every radius is estimated, 0.3 mm off the nominal in truth, the data seeing it to tens
    of a tenth of a millimetre: a tight prior (1 um) keeps it at the nominal, a loose one (5 mm) lets it
    go to the truth, within its reported standard deviation."""
    from cable_calibration.estimation.identification import IdentificationOptions, Prior, identify
    from cable_calibration.model.geometry import FrameConvention
    from cable_calibration.model.robot import Noise
    from cable_calibration.sim.simulation import measure, sample_poses

    nominal = eight_cable_robot.nominal_geometry()
    off = np.where(np.arange(8) % 2 == 0, 3e-4, -3e-4)
    truth = eight_cable_robot.true_geometry().replace(pulley_radii=nominal.pulley_radii + off)
    rng = np.random.default_rng(5)
    position, rotation = sample_poses(truth, 60, rng, eight_cable_robot.workspace(), eight_cable_robot.physics())
    obs = measure(truth, position, rotation, rng, Noise(cable=20e-6), samples=200)
    sigmas = np.full(nominal.layout.n_params, np.inf)
    sigmas[nominal.layout.radii] = sigma
    options = IdentificationOptions(prior=Prior(nominal, sigmas))
    start = truth.replace(pulley_radii=nominal.pulley_radii)
    fit = identify(obs, start, position0=position, rotation0=rotation, options=options)
    radii, std = fit.geometry.pulley_radii, fit.std[nominal.layout.radii]
    assert fit.success and np.array_equal(fit.free_indices, FrameConvention().free(nominal.layout))
    if near == "nominal":
        assert np.all(np.abs(radii - nominal.pulley_radii) < 3e-6) and np.all(std < 1.1e-6)
    else:
        moved = np.sqrt(np.mean((radii - truth.pulley_radii) ** 2))
        assert np.all(std < 1.5e-4) and np.all(np.abs(radii - truth.pulley_radii) < 4 * std) and moved < 1.5e-4
