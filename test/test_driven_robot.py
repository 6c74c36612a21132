"""The simulated robot's physics (sim/driven_robot) and the controller's inverse kinematics
(model/inverse_kinematics): where the platform rests for the readings its motors hold."""

import numpy as np
import pytest

from cable_calibration.errors import InputError
from cable_calibration.model import eight_cable_robot
from cable_calibration.model.inverse_kinematics import encoder_commands, held_command
from cable_calibration.model.kinematics import cable_lengths, encoder_readings
from cable_calibration.model.robot import Physics
from cable_calibration.model.rotations import exp_so3
from cable_calibration.sim.driven_robot import ROUNDING, DrivenRobot
from cable_calibration.sim.simulation import sample_poses
from cable_calibration.sim.world import World, cable_paths

EIGHT = dict(physics=eight_cable_robot.physics(), workspace=eight_cable_robot.workspace())
STIFFNESS = np.full(8, eight_cable_robot.STIFFNESS)


def _eight(n, seed):
    truth = eight_cable_robot.true_geometry()
    rng = np.random.default_rng(seed)
    p, r = sample_poses(truth, n, rng, EIGHT["workspace"], EIGHT["physics"])
    return truth, p, r


def test_six_rigid_cables_rest_where_their_lengths_put_them(truth):
    robot = DrivenRobot(World(truth, None, Physics()), min_tension=1.0)
    p, r = sample_poses(truth, 8, np.random.default_rng(3))
    for k in range(len(p)):
        start = p[k] + [0.01, -0.02, 0.015], exp_so3(np.array([0.02, 0.0, -0.03])) @ r[k]
        rest = robot.rest(encoder_readings(truth, p[k], r[k])[0], *start)
        assert rest.converged and not rest.reeled.any()
        assert np.linalg.norm(rest.position - p[k]) < 1e-9 and np.abs(rest.rotation - r[k]).max() < 1e-9
        assert rest.length_error < 1e-10 and rest.force_residual < 1e-6 and rest.moment_residual < 1e-6
        assert np.all(rest.tensions > 1.0)
        assert np.array_equal(rest.readings, encoder_readings(truth, p[k], r[k])[0])  # the command, held


def test_elastic_cables_rest_in_the_equilibrium_of_their_stretch():
    truth, p, r = _eight(20, seed=4)
    physics = EIGHT["physics"]
    robot = DrivenRobot(World(truth, STIFFNESS, physics), min_tension=physics.tension_min)
    # The commands of the true geometry: the model's statics' tensions, the stretch they make; at the first 5
    # poses whose tensions stay 20 roundings above the winches' floor, where it bends a stretch by under 1e-9
    # (a cable nearer the floor: the reeling tests below).
    command = encoder_commands(truth, p, r, physics, STIFFNESS)
    clear = np.flatnonzero(command.tensions.min(axis=1) > physics.tension_min * (1.0 + 20 * ROUNDING))[:5]
    assert len(clear) == 5
    p, r = p[clear], r[clear]
    readings, tensions = command.readings[clear], command.tensions[clear]
    for k in range(len(p)):
        rest = robot.rest(readings[k], p[k] + [0.02, 0.0, -0.01], r[k])
        assert rest.converged and rest.force_residual < 1e-6 and rest.moment_residual < 1e-6
        assert np.all(rest.tensions > physics.tension_min)
        # The equilibrium, checked on its own terms: each cable's tension is its stretch ...
        lengths, _ = cable_paths(truth, rest.position[None], rest.rotation[None])
        unstretched = readings[k] + truth.offsets
        assert np.allclose(rest.tensions, STIFFNESS * (lengths[0] / unstretched - 1.0), rtol=1e-9)
        # ... and the pose is the one the controller commanded, with the tensions it planned.
        assert np.linalg.norm(rest.position - p[k]) < 1e-8
        assert np.allclose(rest.tensions, tensions[k], atol=1e-4)


def test_a_cable_the_command_would_slacken_is_reeled_in_and_its_encoder_says_so(truth, nominal):
    # The nominal geometry is centimetres off: some of its commands leave a cable slack.
    robot = DrivenRobot(World(truth, None, Physics()), min_tension=1.0)
    p, r = sample_poses(nominal, 30, np.random.default_rng(5))
    command = encoder_commands(nominal, p, r, Physics())
    reeled = 0
    for k in range(len(p)):
        rest = robot.rest(command.readings[k], p[k], r[k])
        assert rest.converged and np.all(rest.tensions >= 1.0 - 1e-6)
        # What the sensors say agrees with the pose: each encoder reads its cable's true length.
        assert np.allclose(encoder_readings(truth, rest.position, rest.rotation)[0], rest.readings, atol=1e-9)
        held = ~rest.reeled
        assert np.allclose(rest.readings[held], command.readings[k][held], atol=1e-12)
        assert np.all(rest.readings[rest.reeled] < command.readings[k][rest.reeled])  # reeled in: shorter
        assert np.allclose(rest.tensions[rest.reeled], 1.0)
        reeled += int(rest.reeled.sum())
    assert reeled > 0  # or this test proves nothing


def test_elastic_cables_the_floor_holds_report_the_length_the_winch_holds():
    truth, _, _ = _eight(1, seed=6)
    nominal = eight_cable_robot.nominal_geometry()
    physics = EIGHT["physics"]
    robot = DrivenRobot(World(truth, STIFFNESS, physics), min_tension=physics.tension_min)
    p, r = sample_poses(nominal, 4, np.random.default_rng(6), EIGHT["workspace"], physics)
    command = encoder_commands(nominal, p, r, physics, STIFFNESS)
    reeled = 0
    for k in range(len(p)):
        rest = robot.rest(command.readings[k], p[k], r[k])
        assert rest.converged and np.all(rest.tensions >= physics.tension_min)
        lengths = cable_lengths(truth, rest.position[None], rest.rotation[None])[0]
        # The model's reading of the stretched cable, from the tension it pulls: what the encoder says.
        assert np.allclose(lengths / (1.0 + rest.tensions / STIFFNESS) - truth.offsets, rest.readings, atol=1e-9)
        reeled += int(rest.reeled.sum())
    assert reeled > 0


def test_a_rigid_robot_of_more_cables_is_refused():
    with pytest.raises(InputError, match="statically indeterminate"):
        DrivenRobot(World(eight_cable_robot.true_geometry(), None, EIGHT["physics"]))


def test_rigid_commands_are_the_encoder_readings(truth, poses):
    p, r = poses
    command = encoder_commands(truth, p, r, Physics())
    assert np.array_equal(command.readings, encoder_readings(truth, p, r))
    assert command.tensions.shape == (len(p), 6) and command.feasible.dtype == bool


def test_an_elastic_command_the_statics_cannot_hold_is_not_a_number():
    truth, p, r = _eight(2, seed=7)
    weak = Physics(mass=20.0, center_of_mass=EIGHT["physics"].center_of_mass, tension_min=1000.0, tension_max=1001.0)
    command = encoder_commands(truth, p, r, weak, STIFFNESS)
    assert not command.feasible.any() and np.all(np.isnan(command.readings))


def test_a_pose_whose_tensions_leave_the_limits_has_no_command(truth, poses):
    # Six rigid cables always have tensions: the limits are what tells a pose the robot cannot hold.
    p, r = poses
    assert np.array_equal(held_command(truth, p[0], r[0], Physics()), encoder_readings(truth, p[:1], r[:1])[0])
    tight = Physics(tension_min=1e6, tension_max=2e6)
    assert encoder_commands(truth, p[:1], r[:1], tight).feasible[0] == np.False_
    assert held_command(truth, p[0], r[0], tight) is None
