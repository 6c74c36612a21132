"""The simulated robot over time (sim/robot_run), its sensors (sim/sensor_streams) and a
change written as text (sim/change_spec)."""

import numpy as np
import pytest

from cable_calibration.errors import InputError
from cable_calibration.model.kinematics import encoder_readings
from cable_calibration.model.sensors.inclinometers import errors_of
from cable_calibration.model.sensors.tilt_model import tilts
from cable_calibration.model.robot import Physics
from cable_calibration.sim.change_spec import parse_change
from cable_calibration.sim.driven_robot import DrivenRobot
from cable_calibration.sim.robot_run import RobotRun
from cable_calibration.sim.sensor_streams import EncoderStream, InclinometerStream, SampleClock
from cable_calibration.sim.simulation import sample_poses
from cable_calibration.sim.world import World


@pytest.fixture
def two_poses(truth):
    p, r = sample_poses(truth, 2, np.random.default_rng(11))
    return p, r, encoder_readings(truth, p, r)


def _run(truth, p, r, q):
    robot = DrivenRobot(World(truth, None, Physics()), min_tension=1.0)
    return RobotRun(robot, robot.rest(q[0], p[0], r[0]))


def test_a_move_goes_rest_to_rest_and_the_platform_dwells_where_it_ends(truth, two_poses):
    p, r, q = two_poses
    run = _run(truth, p, r, q)
    ends = run.command(10.0, [(13.0, q[1])])
    assert ends[-1].converged and np.linalg.norm(ends[-1].position - p[1]) < 1e-9
    t = np.array([9.0, 10.0, 11.5, 13.0, 20.0])
    at = run.at(t)
    assert np.allclose(at.readings[:2], q[0]) and np.allclose(at.readings[3:], q[1])
    assert np.allclose(at.readings[2], 0.5 * (q[0] + q[1]))  # minimum jerk: half way at half time
    assert list(at.moving) == [False, True, True, False, False]  # moving over [start, end)
    assert np.linalg.norm(at.position[4] - p[1]) < 1e-9
    # Smooth: the readings' speed vanishes at both ends of the move.
    near = run.at(np.array([10.0, 10.001, 12.999, 13.0])).readings
    assert np.abs(near[1] - near[0]).max() < 1e-7 and np.abs(near[3] - near[2]).max() < 1e-7


def test_a_new_trajectory_starts_from_where_the_motors_are(truth, two_poses):
    p, r, q = two_poses
    run = _run(truth, p, r, q)
    run.command(0.0, [(4.0, q[1])])
    middle = run.at(np.array([2.0])).readings[0]
    run.command(2.0, [(5.0, q[0])])  # back, from the middle of the first move
    at = run.at(np.array([2.0, 5.0, 6.0]))
    assert np.allclose(at.readings[0], middle, atol=1e-12) and np.allclose(at.readings[1:], q[0])


def test_a_change_waits_for_the_platform_to_rest(truth, two_poses):
    p, r, q = two_poses
    run = _run(truth, p, r, q)
    run.command(0.0, [(3.0, q[1])])
    geometry, mount = parse_change("base_shift=5:0.004,0,0").apply(truth, np.eye(3))
    run.change(DrivenRobot(World(geometry, None, Physics()), 1.0), mount)
    assert run.advance(1.0) is None and run.pending is not None  # moving: not yet
    note = run.advance(3.5)
    assert "settled" in note and run.pending is None
    assert np.allclose(encoder_readings(geometry, run.rest.position, run.rest.rotation)[0], q[1], atol=1e-9)
    assert np.linalg.norm(run.rest.position - p[1]) > 1e-4  # the slip moved the platform


def test_changes_are_read_from_text(truth):
    change = parse_change("base_shift=5:0.004,-0.001,0@300")
    assert (change.kind, change.cable, change.values, change.at) == ("base_shift", 4, (0.004, -0.001, 0.0), 300.0)
    geometry, mount = change.apply(truth, np.eye(3))
    assert np.allclose(geometry.base[4] - truth.base[4], [0.004, -0.001, 0.0]) and np.array_equal(mount, np.eye(3))
    geometry, _ = parse_change("offset_jump=2:0.002").apply(truth, np.eye(3))
    assert geometry.offsets[1] == pytest.approx(truth.offsets[1] + 0.002)
    _, mount = parse_change("inclinometer_turn=0.002,0,0").apply(truth, np.eye(3))
    assert np.allclose(mount[1:, 1:], [[np.cos(0.002), -np.sin(0.002)], [np.sin(0.002), np.cos(0.002)]])
    geometry, _ = parse_change("platform_shift=1:0,0,0.001").apply(truth, np.eye(3))
    assert geometry.platform[0][2] == pytest.approx(truth.platform[0][2] + 0.001)


@pytest.mark.parametrize(
    "text", ["base_shift=5:0.004,0", "moved=1:0,0,0", "offset_jump=0:0.001", "offset_jump=x:1", "base_shift=1:0,0,0@-5"]
)
def test_a_malformed_change_is_refused(text):
    with pytest.raises(InputError, match="expected KIND=VALUES|numbered from 1"):
        parse_change(text)


def test_a_change_of_a_cable_the_robot_has_not_is_refused(truth):
    with pytest.raises(InputError, match="has 6 cables"):
        parse_change("offset_jump=7:0.001").apply(truth, np.eye(3))


def test_sample_clocks_hand_out_each_stamp_once():
    clock = SampleClock(100.0, 50.0, 0.005, jitter=0.0005)
    rng = np.random.default_rng(1)
    stamps = np.concatenate([clock.until(t, rng) for t in (50.013, 50.5, 50.5, 51.0001)])
    assert len(stamps) == 100 and np.all(np.diff(stamps) > 0.002)
    assert stamps[0] == pytest.approx(50.005, abs=0.0004) and stamps[-1] < 51.0001


def test_the_sensors_read_the_truth_with_their_noise(truth, two_poses):
    p, r, q = two_poses
    run = _run(truth, p, r, q)
    rng = np.random.default_rng(2)
    encoders = EncoderStream(SampleClock(100.0, 0.0), 1e-5, tension_noise=0.5)
    times, readings, efforts = encoders.sample(run, 20.0, rng)
    assert len(times) == 2001 and np.std(readings - q[0]) == pytest.approx(1e-5, rel=0.05)
    assert np.allclose(np.mean(efforts, axis=0), run.rest.tensions, atol=0.05)
    counted = EncoderStream(SampleClock(100.0, 0.0), 1e-6, resolution=2e-5).sample(run, 1.0, rng)[1]
    assert np.allclose(counted / 2e-5, np.round(counted / 2e-5))
    model = tilts(r[:1], *errors_of(truth))[0]
    for k in range(2):
        _, frames = InclinometerStream(k, SampleClock(100.0, 0.0), 1.75e-5).sample(run, 20.0, rng)
        alpha = np.arcsin(frames[:, 2, 0])  # the tilt of the sensitive axis, as msg_adapters reads it
        assert np.mean(alpha) == pytest.approx(model[k], abs=4 * 1.75e-5 / np.sqrt(len(alpha)))
        assert np.std(alpha) == pytest.approx(1.75e-5, rel=0.05)


def test_correlated_inclinometer_noise_carries_on_across_calls(truth, two_poses):
    p, r, q = two_poses
    run = _run(truth, p, r, q)
    stream = InclinometerStream(0, SampleClock(100.0, 0.0), 1e-4, tau=0.5)
    rng = np.random.default_rng(3)
    alpha = np.concatenate([np.arcsin(stream.sample(run, t, rng)[1][:, 2, 0]) for t in np.arange(0.5, 200.0, 0.5)])
    noise = alpha - alpha.mean()
    phi = np.exp(-0.01 / 0.5)  # the lag-1 correlation of AR(1) at 100 Hz
    assert np.corrcoef(noise[:-1], noise[1:])[0, 1] == pytest.approx(phi, abs=0.01)
    assert np.std(noise) == pytest.approx(1e-4, rel=0.15)
