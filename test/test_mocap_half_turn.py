"""Motion capture whose body is a half turn from the mocap world's axes (a world whose x and y
point opposite A's: turned by 180 deg about z), where the reading's rotation vector jumps
between +pi and -pi times its axis from sample to sample and from pose to pose: a dwell
straddling the jump is averaged as rotations, the residual is the rotation between model and
reading (never 2 pi) with Jacobians matching finite differences, the registration is recovered
from the simulator's world with honest sd, and bad quaternions are still rejected."""

from types import SimpleNamespace

import numpy as np
import pytest
from helpers import assert_model_jacobians
from scipy.spatial.transform import Rotation

from cable_calibration.estimation.identification import identify
from cable_calibration.model import eight_cable_robot
from cable_calibration.model.geometry import FrameConvention, to_convention
from cable_calibration.model.robot import Noise
from cable_calibration.model.sensors import SensorSet, default_sensors
from cable_calibration.model.sensors.mocap import Mocap
from cable_calibration.model.sensors.registration import around_first_rotation, rotation_difference
from cable_calibration.model.sparse_model import model_point
from cable_calibration.online.rest_poses import RestPoseExtractor, RestSettings
from cable_calibration.sim.accuracy import registration_error
from cable_calibration.sim.simulation import sample_poses, simulate_calibration
from msg_adapters import Rejected, pose_position, pose_rotation_vector

NOISE = np.deg2rad(0.1)  # rad, one mocap rotation sample (noise.mocap_rotation's default)


def _world(angle_deg: float):
    """The eight-cable robot over point anchors seen by motion capture alone, the mocap world
    turned by ``angle_deg`` about A's z (the body's axes those of B): (truth, workspace, physics)."""
    sensors = SensorSet(default_sensors(8, False).cables, (Mocap(),))
    truth = eight_cable_robot.true_geometry(FrameConvention(), sensors)
    truth = to_convention(truth.replace(pulley_radii=None, pulley_axes=None).with_sensors(sensors))
    turn = Rotation.from_euler("z", angle_deg, degrees=True).as_rotvec()
    truth = truth.with_sensor_values("mocap", np.concatenate([[0.02, -0.015, 0.04, 0, 0, 0, 0.8, 0.3, -1.1], turn]))
    return truth, eight_cable_robot.workspace(), eight_cable_robot.physics()


def _pose_message(position, quaternion):
    x, y, z, w = quaternion
    return SimpleNamespace(
        pose=SimpleNamespace(
            position=SimpleNamespace(x=position[0], y=position[1], z=position[2]),
            orientation=SimpleNamespace(x=x, y=y, z=z, w=w),
        )
    )


def test_a_dwell_straddling_a_half_turn_is_averaged_as_rotations():
    """A body at rest exactly a half turn about a tilted axis, its samples turned by 0.1 deg
    noise: the adapter reads about half of them as +pi and half as -pi times the axis; the
    dwell (through the extractor, 200 samples) is kept, its reading the true orientation
    within its sd, and its sd the noise over sqrt(n) (not the jump's)."""
    rng = np.random.default_rng(4)
    axis = np.array([0.3, -0.2, 0.9]) / np.linalg.norm([0.3, -0.2, 0.9])
    body = Rotation.from_rotvec(np.pi * axis)
    sensors = SensorSet(default_sensors(6, False).cables, (Mocap(),))
    extractor = RestPoseExtractor(RestSettings(), sensors)
    lengths, signs, poses = np.full(6, 1.2), [], []
    for k in range(201):
        t = 100.0 + 0.01 * k
        poses += extractor.add_lengths(t, lengths + rng.normal(0.0, 1e-6, 6))
        seen = Rotation.from_rotvec(rng.normal(0.0, NOISE, 3)) * body
        msg = _pose_message((0.1, 0.2, 0.3), seen.as_quat())
        vector = pose_rotation_vector(msg)
        signs.append(np.sign(np.dot(vector, axis)))
        poses += extractor.add_sample(0, t + 0.002, pose_position(msg))
        poses += extractor.add_sample(1, t + 0.002, vector)
    poses += extractor.flush()
    assert 0.3 < np.mean(np.array(signs) > 0) < 0.7  # the vector jumps from sample to sample
    (pose,) = poses
    rows = sensors.rows_of("mocap")
    reading, sigma = pose.values[rows][3:], pose.sigmas[rows][3:]
    error = rotation_difference(reading, body.as_rotvec())
    assert np.all(np.abs(error) < 4 * sigma), (error, sigma)
    np.testing.assert_allclose(sigma, NOISE / np.sqrt(pose.counts[rows][3:]), rtol=0.3)


def test_the_rotation_mean_around_the_first_sample_is_the_turns_mean():
    """Samples on either side of the jump: coordinates around the first are small turns, and
    their mean maps back to the mean rotation (either representation of it)."""
    body = Rotation.from_euler("z", 180, degrees=True)
    turns = np.array([[0.01, 0, 0], [-0.01, 0, 0], [0, 0.002, 0.003], [0, -0.002, -0.003]])
    samples = (Rotation.from_rotvec(turns) * body).as_rotvec()
    assert np.ptp(samples[:, 2]) > 6.0  # +pi and -pi about z
    local, back = around_first_rotation(samples)
    assert np.max(np.abs(local)) < 0.03
    np.testing.assert_allclose(rotation_difference(back(local.mean(axis=0)), body.as_rotvec()), 0.0, atol=1e-5)


@pytest.mark.parametrize("angle", [180.0, 179.9, 170.0])
def test_jacobians_at_a_half_turn_match_finite_differences_of_the_residual(angle):
    """By the pose increment and by every entry of the packed vector, the residual against
    readings the model explains (the home pose: the body exactly at ``angle``); the reading
    given in the other representation of a half turn changes no residual."""
    truth, workspace, physics = _world(angle)
    position, rotation = sample_poses(truth, 4, np.random.default_rng(5), workspace, physics)
    position, rotation = np.vstack([position, [[0.0, 0.0, -0.3]]]), np.concatenate([rotation, np.eye(3)[None]])
    point = model_point(truth, position, rotation)
    sensors = truth.sensors
    flipped = point.values.copy()
    rows = sensors.rows_of("mocap")
    turned = flipped[:, rows][:, 3:]
    length = np.linalg.norm(turned, axis=1, keepdims=True)
    flipped[:, rows.start + 3 : rows.stop] = turned * (1 - 2 * np.pi / length)  # the same rotations
    np.testing.assert_allclose(sensors.difference(point.values, flipped), 0.0, atol=1e-9)

    assert_model_jacobians(truth, position, rotation, lambda values: sensors.difference(values, flipped))


@pytest.mark.parametrize("angle", [180.0, 179.9, 170.0])
def test_the_half_turn_registration_is_recovered_from_the_world_with_honest_sd(angle):
    """The mocap world turned by ``angle`` about z, the start a few cm and degrees off (2
    seeds, 60 rest poses of 100 samples, the noise the world's turns): error / sd 0.7-1.4 RMS
    (the mean over the seeds) in the convention's frames (the rotation vectors compared as
    rotations), the registration's error (the anchors through it) under 0.5 mm."""
    truth, workspace, physics = _world(angle)
    start_values = truth.sensor_and_values("mocap")[1].copy()
    start_values[6:9] += [0.03, -0.04, 0.02]
    start_values[9:] = (Rotation.from_rotvec([0.02, -0.03, 0.04]) * Rotation.from_rotvec(start_values[9:])).as_rotvec()
    nominal = eight_cable_robot.nominal_geometry(FrameConvention())
    nominal = nominal.replace(pulley_radii=None, pulley_axes=None).with_sensors(truth.sensors)
    start = nominal.with_sensor_values("mocap", start_values)
    rms = []
    for seed in (1, 2):
        data = simulate_calibration(
            truth, start, 150, 60, np.random.default_rng(seed), workspace=workspace, physics=physics,
            noise=Noise(cable=10e-6), samples=100,
        )  # fmt: skip
        result = identify(data.observations, start, home=workspace.home(truth))
        error = result.geometry.to_vector() - truth.to_vector()
        for block in ("mocap_body", "mocap_frame"):
            turn = slice(truth.layout.slice(block).start + 3, truth.layout.slice(block).start + 6)
            error[turn] = rotation_difference(result.geometry.to_vector()[turn], truth.to_vector()[turn])
        z = error[result.free_indices] / result.std[result.free_indices]
        rms.append(np.sqrt(np.mean(z**2)))
        registration = registration_error(result.geometry, truth, "mocap")
        print(
            f"{angle} deg, seed {seed}: error / sd RMS {rms[-1]:.2f}, chi2/dof {result.chi2_dof:.2f}, "
            f"registration {registration * 1e6:.0f} um"
        )
        assert 0.7 < result.chi2_dof < 1.4 and np.max(np.abs(z)) < 5.0
        assert registration < 0.5e-3
    assert 0.7 < np.mean(rms) < 1.4, rms


@pytest.mark.parametrize(
    "quaternion, reason",
    [
        ((0.0, 0.0, 0.0, 0.0), "bad_quaternion"),
        ((np.nan, 0.0, 1.0, 0.0), "non_finite"),
        ((0.0, 0.0, 1.1, 0.0), "bad_quaternion"),
        ((0.0, 0.0, 0.5, 0.0), "bad_quaternion"),
    ],
)
def test_bad_quaternions_are_still_rejected(quaternion, reason):
    with pytest.raises(Rejected) as caught:
        pose_rotation_vector(_pose_message((0.0, 0.0, 0.0), quaternion))
    assert caught.value.reason == reason


def test_a_half_turn_quaternion_reads_as_a_vector_of_length_pi_either_sign():
    for sign in (1.0, -1.0):
        vector = pose_rotation_vector(_pose_message((0.0, 0.0, 0.0), (0.0, 0.0, sign, 0.0)))
        assert np.isclose(np.linalg.norm(vector), np.pi)
        np.testing.assert_allclose(rotation_difference(np.array(vector), [0.0, 0.0, np.pi]), 0.0, atol=1e-12)
