"""The pose-only measurement model a pose solve evaluates (issue 19): every sensor kind's
readings and pose Jacobian exactly those of the full model (the same arithmetic, the
geometry Jacobian not formed); the pose solve on it finds the full model's poses to the last
bit, a pose solved alone the same as among others; skipping the steps that promise less than
the tolerance saves evaluations; the geometry Jacobian added to a pose-only model and the model
a one-pose solve keeps are the full model's at the solved pose to the last bit, a pose entry
started from a member's kept model the same entry, an evaluation saved; the window's
nearest start the member whose readings are closest, as the list of members gave it."""

import numpy as np
import pytest

from cable_calibration.model import eight_cable_robot, paper_robot
from cable_calibration.model.rotations import from_euler_zyx
from cable_calibration.model.geometry import FrameConvention
from cable_calibration.model.measurement import Observations
from cable_calibration.model import pose_refinement
from cable_calibration.model.pose_refinement import refine_poses, refine_with_model
from cable_calibration.model.pose_solver import solve_poses
from cable_calibration.model.robot import Physics, Workspace
from cable_calibration.model.sensors import SensorSet, default_sensors
from cable_calibration.model.sensors.inclinometers import Inclinometers
from cable_calibration.model.sensors.tilt_model import tilt_jacobians
from cable_calibration.model.sensors.mocap import Mocap
from cable_calibration.model.sensors.swivels import SwivelEncoders
from cable_calibration.model.sensors.tracker import Tracker
from cable_calibration.model.sparse_model import model_point, with_geometry_jacobian
from cable_calibration.online.pose_entry import nearest_start, pose_entry
from cable_calibration.online.stretch_source import StretchSource
from cable_calibration.online.rest_poses import RestPose
from cable_calibration.online.window import PoseWindow, WindowEntry
from cable_calibration.sim.sensor_world import LAB
from cable_calibration.sim.simulation import sample_poses

SWIVEL_OFFSETS = np.array([0.03, -0.05, 3.1, -3.12, 0.0, 1.5, -1.5, 0.07])  # rad: two near the wrap


def _robot(case: str):
    """(truth, workspace, physics) of a robot with sensors of every kind among its cases:
    point-anchor cables with one or two inclinometers, the tracker and mocap; cables over
    swivelling pulleys with their swivel encoders, two inclinometers, the tracker and mocap."""
    if case == "paper, inclinometer 1":
        sensors = SensorSet(default_sensors(6, False).cables, (Inclinometers(present=(0,)),))
        return paper_robot.true_geometry(FrameConvention(), sensors), Workspace(), Physics()
    if case == "paper, outside sensors":
        sensors = SensorSet(default_sensors(6, False).cables, (Inclinometers(), Tracker(), Mocap()))
        truth = paper_robot.true_geometry(FrameConvention(), sensors)
        workspace, physics = Workspace(), Physics()
    else:  # "eight over pulleys, every kind"
        two = default_sensors(8, True)
        sensors = SensorSet(two.cables, (*two.others, SwivelEncoders(8), Tracker(), Mocap()))
        truth = eight_cable_robot.true_geometry(FrameConvention(), sensors).with_sensor_values(
            "swivels", SWIVEL_OFFSETS
        )
        workspace, physics = eight_cable_robot.workspace(), eight_cable_robot.physics()
    for kind in ("tracker", "mocap"):
        truth = truth.with_sensor_values(kind, LAB[kind])
    return truth, workspace, physics


CASES = ["paper, inclinometer 1", "paper, outside sensors", "eight over pulleys, every kind"]


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("stretched", [False, True])
def test_the_pose_only_model_is_the_full_models_values_and_pose_jacobian_exactly(case, stretched):
    truth, workspace, physics = _robot(case)
    position, rotation = sample_poses(truth, 5, np.random.default_rng(3), workspace, physics)
    inv_stretch = 1.0 - np.random.default_rng(4).uniform(0, 1e-3, (5, truth.n_cables)) if stretched else None
    full = model_point(truth, position, rotation, inv_stretch)
    pose_only = model_point(truth, position, rotation, inv_stretch, geometry_jacobian=False)
    assert pose_only.geometry is None
    for sensor, rows in zip(truth.sensors.all, truth.sensors.row_slices):  # each kind's own rows, named
        assert np.array_equal(pose_only.values[:, rows], full.values[:, rows]), sensor.kind
        assert np.array_equal(pose_only.pose[:, rows], full.pose[:, rows]), sensor.kind


@pytest.mark.parametrize("case", CASES)
def test_the_pose_solve_on_the_pose_only_model_finds_the_full_models_poses_exactly(case):
    """From a start off the truth: the same poses and chi-squares to the last bit as the
    solve on the full model (as it was before the pose-only model)."""
    truth, workspace, physics = _robot(case)
    position, rotation = sample_poses(truth, 4, np.random.default_rng(5), workspace, physics)
    exact = model_point(truth, position, rotation).values
    values = exact + 1e-5 * np.random.default_rng(6).normal(size=exact.shape)
    sigmas = np.full(exact.shape, 1e-5)

    def on_the_full_model(index, pos, rot):
        model = model_point(truth, pos, rot)
        return truth.sensors.difference(model.values, values[index]) / sigmas[index], model.pose / sigmas[
            index, :, None
        ]

    start = (position + 0.01, rotation)
    found = refine_poses(truth, Observations(values, sigmas, truth.sensors), *start, rtol=1e-6, max_iterations=30)
    full = solve_poses(on_the_full_model, *start, rtol=1e-6, max_iterations=30)[:3]
    for a, b in zip(found, full):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("poses", [1, 5])
@pytest.mark.parametrize("stretched", [False, True])
def test_the_geometry_jacobian_added_to_a_pose_only_model_is_the_full_models_exactly(case, poses, stretched):
    truth, workspace, physics = _robot(case)
    position, rotation = sample_poses(truth, poses, np.random.default_rng(3), workspace, physics)
    inv_stretch = 1.0 - np.random.default_rng(4).uniform(0, 1e-3, (poses, truth.n_cables)) if stretched else None
    full = model_point(truth, position, rotation, inv_stretch)
    pose_only = model_point(truth, position, rotation, inv_stretch, geometry_jacobian=False)
    added = with_geometry_jacobian(truth, pose_only, position, rotation, inv_stretch)
    assert added.values is pose_only.values and added.pose is pose_only.pose
    for sensor, rows in zip(truth.sensors.all, truth.sensors.row_slices):
        assert np.array_equal(added.geometry[:, rows], full.geometry[:, rows]), sensor.kind


@pytest.mark.parametrize("case", CASES)
def test_a_one_pose_solve_keeps_the_model_at_the_pose_it_found(case):
    """The same pose as :func:`refine_poses`, and the pose-only model evaluated there (from a
    start and from the solved pose itself, where no step is taken); none for several poses."""
    truth, workspace, physics = _robot(case)
    obs, start = _noisy_readings(truth, workspace, physics)
    one, at = obs.subset([0]), (start[0][:1], start[1][:1])
    found = refine_with_model(truth, one, *at, rtol=1e-6, max_iterations=30, skip_small_steps=True)
    again = refine_with_model(truth, one, found.position, found.rotation, rtol=1e-6, skip_small_steps=True)
    for refined, begun in ((found, at), (again, (found.position, found.rotation))):
        plain = refine_poses(truth, one, *begun, rtol=1e-6, max_iterations=30, skip_small_steps=True)
        for a, b in zip(refined[:3], plain):
            assert np.array_equal(a, b)
        model = model_point(truth, refined.position, refined.rotation, geometry_jacobian=False)
        assert np.array_equal(refined.model.values, model.values)
        assert np.array_equal(refined.model.pose, model.pose)
    assert refine_with_model(truth, obs, *start, rtol=1e-6, max_iterations=30).model is None


def _noisy_readings(truth, workspace, physics):
    """Four poses, their readings with noise (sigma 1e-5) and a start 1 cm off."""
    position, rotation = sample_poses(truth, 4, np.random.default_rng(5), workspace, physics)
    exact = model_point(truth, position, rotation).values
    values = exact + 1e-5 * np.random.default_rng(6).normal(size=exact.shape)
    return Observations(values, np.full(exact.shape, 1e-5), truth.sensors), (position + 0.01, rotation)


@pytest.mark.parametrize("robot", ["paper", "eight"])
def test_a_pose_solved_alone_is_the_same_pose_solved_among_others(robot):
    """A one-pose solve (its own loop, the inclinometers' model on Python floats) gives the
    pose and chi-square of the batched solve to the last bit (cables and inclinometers; the
    outside sensors' solves differed in the last bits alone and together before it too)."""
    if robot == "paper":
        truth, workspace, physics = paper_robot.true_geometry(FrameConvention()), Workspace(), Physics()
    else:
        truth = eight_cable_robot.true_geometry(FrameConvention())
        workspace, physics = eight_cable_robot.workspace(), eight_cable_robot.physics()
    obs, start = _noisy_readings(truth, workspace, physics)
    together = refine_poses(truth, obs, *start, rtol=1e-6, max_iterations=30)
    for k in range(4):
        alone = refine_poses(truth, obs.subset([k]), start[0][k], start[1][k], rtol=1e-6, max_iterations=30)
        for a, b in zip(alone, together):
            assert np.array_equal(a[0], b[k])


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("poses", [1, 4])
def test_skipping_the_steps_that_promise_less_than_the_tolerance_saves_evaluations(case, poses):
    truth, workspace, physics = _robot(case)
    obs, start = _noisy_readings(truth, workspace, physics)
    obs, start = obs.subset(np.arange(poses)), (start[0][:poses], start[1][:poses])
    calls = []

    def counted(index, pos, rot):
        calls.append(len(index))
        model = model_point(truth, pos, rot, geometry_jacobian=False)
        return truth.sensors.difference(model.values, obs.values[index]) / 1e-5, model.pose / 1e-5

    tried = solve_poses(counted, *start, rtol=1e-6, max_iterations=30)
    every = sum(calls)
    calls.clear()
    skipped = solve_poses(counted, *start, rtol=1e-6, max_iterations=30, skip_small_steps=True)
    assert sum(calls) < every
    assert np.all(skipped[2] <= tried[2] * (1 + 1e-5))


@pytest.mark.parametrize("with_residual", [False, True])
def test_a_pose_entry_started_from_a_members_kept_model_is_the_same_entry_one_evaluation_fewer(
    with_residual, monkeypatch
):
    truth = paper_robot.true_geometry(FrameConvention())
    obs, start = _noisy_readings(truth, Workspace(), Physics())
    poses = [RestPose(k, k + 1.0, obs.values[k], obs.sigmas[k], np.full(8, 100), 6) for k in range(2)]
    free, rigid, factors = np.arange(truth.layout.n_params), StretchSource(6), np.ones(len(truth.sensors.noise_groups))
    member = pose_entry(poses[0], truth, (start[0][0], start[1][0]), rigid, factors, free, False).entry
    assert member.solve_model is not None
    calls = []
    monkeypatch.setattr(pose_refinement, "model_point", lambda *a, **k: calls.append(1) or model_point(*a, **k))
    entries = {}
    for name, kept in (("kept", member.solve_model), ("plain", None), ("other geometry", member.solve_model)):
        geometry = truth.replace(offsets=truth.offsets.copy()) if name == "other geometry" else truth
        at = (member.position, member.rotation) if kept is None else nearest_start_of(member, kept)
        calls.clear()
        entries[name] = (pose_entry(poses[1], geometry, at, rigid, factors, free, with_residual), len(calls))
    (kept, kept_calls), (plain, plain_calls) = entries["kept"], entries["plain"]
    assert kept_calls == plain_calls - 1 and entries["other geometry"][1] == plain_calls
    for a, b in ((kept.entry.position, plain.entry.position), (kept.entry.factor, plain.entry.factor)):
        assert np.array_equal(a, b)
    assert with_residual == (kept.z is not None) and (kept.z is None or np.array_equal(kept.z, plain.z))


def nearest_start_of(member: WindowEntry, kept) -> tuple:
    """The start :func:`nearest_start` gives for ``member`` (its pose and kept model)."""
    window = PoseWindow(size=5, max_age=1e9)
    window.offer(WindowEntry(member.pose, member.position, member.rotation, member.factor, kept))
    return nearest_start(window, member.pose, None)


def _pose(rng, start: float, m: int = 6) -> RestPose:
    values = rng.uniform(1.0, 2.0, m + 2)
    return RestPose(start, start + 1.0, values, np.full(m + 2, 1e-6), np.full(m + 2, 100), m)


def test_the_windows_nearest_start_is_the_closest_members_pose_as_members_come_and_go():
    rng = np.random.default_rng(7)
    window = PoseWindow(size=5, max_age=1e9)
    home = (np.zeros(3), np.eye(3))
    probe = _pose(rng, -10.0)
    assert nearest_start(window, probe, home) is home
    for k in range(12):  # filling, then exchanging (random factors), then ageing out
        factor = rng.normal(size=(2, 9))
        window.offer(WindowEntry(_pose(rng, 10.0 * k), rng.normal(size=3), np.eye(3), factor))
        if k == 9:
            window.age_out(10.0 * k + 1.0 + 1e9 - 35.0)
        apart = np.array([e.pose.readings for e in window.entries]) - probe.readings
        near = window.entries[int(np.argmin(np.einsum("ij,ij->i", apart, apart)))]
        assert nearest_start(window, probe, home)[0] is near.position
    window.clear()
    assert nearest_start(window, probe, home) is home


def test_one_systems_solve_is_numpys():
    # LAPACK's gesv called for one pose's 6 x 6 system: numpy's solve's numbers, and its error
    # for a singular system.
    from cable_calibration.model.pose_solver import _solve_one_system

    rng = np.random.default_rng(8)
    for _ in range(200):
        jac = rng.normal(size=(8, 6)) * rng.uniform(1e-3, 1e6, size=6)
        lhs, rhs = jac.T @ jac, rng.normal(size=6)
        assert np.array_equal(_solve_one_system(lhs, rhs), np.linalg.solve(lhs[None], rhs[None, :, None])[0, :, 0])
    with pytest.raises(np.linalg.LinAlgError):
        _solve_one_system(np.zeros((6, 6)), np.ones(6))


def test_one_damped_system_is_the_diagonal_added():
    # A one-pose damped system formed in place: the bits of J^T J + diag(damping diag + ridge),
    # a -0.0 off the diagonal turned 0.0 as adding the diagonal matrix's zeros does.
    from cable_calibration.model.pose_solver import RIDGE, _damped_system

    rng = np.random.default_rng(9)
    for k in range(300):
        jac = rng.normal(size=(8, 6)) * 10.0 ** rng.uniform(-6, 6, size=6)
        jtj = jac.T @ jac
        jtj[1, 2] = jtj[4, 0] = -0.0 if k % 2 else jtj[1, 2]
        damping = float(10.0 ** rng.uniform(-12, 10))
        want = jtj + np.diag(damping * jtj.diagonal() + RIDGE)
        assert _damped_system(jtj, damping).tobytes() == want.tobytes()


def test_one_rotations_tilts_keep_gammas_sign_and_type():
    # The one-pose tilts keep each gamma's cosine and sine: 0.0 and -0.0 asked in turn give the
    # many-pose model's numbers each (their sines differ in sign); a numpy scalar of gamma (a
    # float32 0.5 is an equal key with another cosine) is reckoned, not taken for the float's.
    from cable_calibration.model.sensors.tilt_model import tilts_of_one

    rotation = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-0.0, 0.0, 1.0]])  # d gamma: -(-0.0 + 0.0 sin g)
    turned = from_euler_zyx(0.3, 0.2, -0.1)
    for gamma in (0.0, -0.0, 0.0, -0.0, 0.01, np.float32(0.5), 0.5, np.float64(0.5), np.float32(0.5)):
        for at in (rotation, turned):
            readings, _, d_gamma, _ = tilts_of_one(at, gamma, (0.0, 0.0), (1.0, 1.0))
            many, _, many_gamma, _ = tilt_jacobians(np.stack([at, at]), gamma)
            assert (
                np.array(readings).tobytes() == many[0].tobytes()
                and np.float64(d_gamma).tobytes() == many_gamma[0, 1].tobytes()
            ), (gamma, type(gamma))


def test_a_one_pose_start_of_any_layout_solves_as_a_contiguous_one():
    # A one-pose solve keeps its start's residuals and Jacobian without a copy only when they
    # are C-ordered: a strided start (another summation order in J^T r) is copied as before.
    rng = np.random.default_rng(1)
    a, b = rng.standard_normal((30, 6)), rng.standard_normal(30)

    def fun(index, position, rotation):
        x = np.concatenate([position, rotation[:, :, 0]], axis=1)
        return x @ a.T - b, np.broadcast_to(a, (len(index), 30, 6)).copy()

    p0, r0 = np.zeros((1, 3)), np.eye(3)[None]
    res, jac = fun([0], p0, r0)
    wide_res, wide_jac = np.zeros((1, 60)), np.zeros((1, 60, 12))
    wide_res[:, ::2], wide_jac[:, ::2, ::2] = res, jac
    strided = solve_poses(fun, p0, r0, start=(wide_res[:, ::2], wide_jac[:, ::2, ::2]))
    contiguous = solve_poses(fun, p0, r0, start=(res, jac))
    for x, y in zip(strided[:3], contiguous[:3]):
        assert x.tobytes() == y.tobytes()
