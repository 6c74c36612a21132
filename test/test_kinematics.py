import numpy as np
import pytest
from helpers import central_differences, pose_differences

from cable_calibration.errors import InputError
from cable_calibration.model.geometry import Geometry
from cable_calibration.model.kinematics import (
    GRAVITY,
    cable_jacobians,
    cable_lengths,
    cable_tensions,
    direct_kinematics,
    encoder_readings,
    tensions_feasible,
)
from cable_calibration.model.rotations import from_euler_zyx
from cable_calibration.model.robot import Physics


def test_pose_jacobian_matches_finite_differences(truth, poses):
    position, rotation = poses[0][:10], poses[1][:10]
    jac = cable_jacobians(truth, position, rotation).pose
    fd = pose_differences(lambda p, r: cable_lengths(truth, p, r), position, rotation, 1e-7)
    for k in range(6):
        assert np.allclose(fd[:, :, k], jac[:, :, k], atol=1e-7)


def test_geometry_jacobians_match_finite_differences(truth, poses):
    position, rotation = poses[0][:5], poses[1][:5]
    jac = cable_jacobians(truth, position, rotation)
    for field, analytic in (("base", jac.base), ("platform", jac.platform)):
        fd = central_differences(
            lambda pts: cable_lengths(truth.replace(**{field: pts}), position, rotation), getattr(truth, field), 1e-7
        )
        for i in range(6):
            for k in range(3):
                assert np.allclose(fd[:, i, i, k], analytic[:, i, k], atol=1e-7)
                # Cable i alone depends on point i.
                assert np.allclose(np.delete(fd[:, :, i, k], i, axis=1), 0.0, atol=1e-9)


def test_inverse_direct_round_trip_from_home(truth, poses, home):
    position, rotation = poses
    readings = encoder_readings(truth, position, rotation)
    dk = direct_kinematics(truth, readings, *home)
    assert dk.converged.all()
    assert np.allclose(dk.position, position, atol=1e-8)
    assert np.allclose(dk.rotation, rotation, atol=1e-8)


def test_direct_kinematics_from_a_poor_start_flags_what_it_cannot_solve(truth, poses):
    position, rotation = poses
    readings = encoder_readings(truth, position, rotation)
    readings[0] += 5.0  # no pose has these lengths: the cables cannot all be 5 m longer
    far = from_euler_zyx(np.pi, 1.0, 0.5)
    dk = direct_kinematics(truth, readings, np.array([3.0, -2.0, 4.0]), far)
    assert not dk.converged[0]
    assert dk.residual[0] > 1e-3
    assert np.all(dk.residual[dk.converged] <= 1e-9)  # what is flagged converged is solved


def test_direct_kinematics_rejects_bad_readings(truth, home):
    with pytest.raises(InputError, match="shape"):
        direct_kinematics(truth, np.zeros((3, 5)), *home)
    with pytest.raises(InputError, match="NaN"):
        direct_kinematics(truth, np.full((2, 6), np.nan), *home)


def test_tensions_balance_gravity(truth, poses):
    physics = Physics()
    position, rotation = poses
    t = cable_tensions(truth, position, rotation, mass=physics.mass, center_of_mass=np.array(physics.center_of_mass))
    assert tensions_feasible(t, physics.tension_min, physics.tension_max).all()
    # Net force of the cables plus gravity is zero.
    vec = truth.base[None] - (position[:, None] + np.einsum("njk,ik->nij", rotation, truth.platform))
    unit = vec / np.linalg.norm(vec, axis=-1, keepdims=True)
    force = np.einsum("ni,nij->nj", t, unit)
    assert np.allclose(force, [0, 0, physics.mass * GRAVITY], atol=1e-8)


def test_mirror_pose_above_the_base_is_infeasible(truth, poses):
    physics = Physics()
    position, rotation = poses[0][:1].copy(), poses[1][:1]
    mirror = np.diag([1.0, 1.0, -1.0])
    # Reflect the platform through the base plane (z = 0): same lengths for a planar base.
    flat = truth.replace(base=truth.base * [1, 1, 0])
    p_m = position @ mirror
    r_m = mirror @ rotation @ mirror  # a proper rotation again
    assert np.allclose(
        cable_lengths(flat, position, rotation),
        cable_lengths(flat.replace(platform=flat.platform * [1, 1, -1]), p_m, r_m),
    )
    t = cable_tensions(flat, p_m, r_m, mass=physics.mass, center_of_mass=np.array(physics.center_of_mass))
    assert not tensions_feasible(t, physics.tension_min, physics.tension_max).any()


def test_singular_structure_gives_nan(poses):
    position, rotation = poses[0][:2], poses[1][:2]
    flat = Geometry(np.zeros((6, 3)), np.zeros((6, 3)))  # all cables through one point
    t = cable_tensions(flat, position, rotation, mass=1.0, center_of_mass=np.zeros(3))
    assert np.isnan(t).all()
    assert not tensions_feasible(t, 0.0, 1e9).any()
