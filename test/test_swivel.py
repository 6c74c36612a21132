"""Swivel encoders (issue 16): the model module's Jacobians against finite differences, the
world's swivel angles against the model's, residuals compared modulo 2 pi, the gauge the
information matrix shows for the eight-cable pulley robot with swivels (with and without
inclinometers), the truth recovered from the simulator's world with honest standard
deviations, the settings (refused on point anchors, saying why) and bad messages."""

from pathlib import Path

import numpy as np
import pytest
from helpers import central_differences, pose_differences

from cable_calibration.errors import ConfigError, GeometryError
from cable_calibration.estimation.identifiability import analyze, gauge_basis
from cable_calibration.estimation.identification import IdentificationOptions, identify
from cable_calibration.estimation.noise_components import identify_with_noise_scales
from cable_calibration.estimation.observability import information_factors
from cable_calibration.estimation.priors import prior_of
from cable_calibration.io.params_files import read_params_file
from cable_calibration.io.settings import Settings
from cable_calibration.model import eight_cable_robot
from cable_calibration.model.geometry import FrameConvention
from cable_calibration.model.measurement import predict
from cable_calibration.model.robot import Noise
from cable_calibration.model.sensors import GAUGE_DIRECTIONS, SensorSet, default_sensors
from cable_calibration.model.sensors.swivels import SwivelEncoders, offsets_of, swivel_jacobians, wrap
from cable_calibration.model.sparse_model import jacobian_params, model_point
from cable_calibration.sim.simulation import sample_poses, simulate_calibration
from cable_calibration.sim.world import World, swivel_angles

ROOT = Path(__file__).resolve().parents[1]
SWIVEL_FILE = ROOT / "config" / "eight_cable_swivel.yaml"
TRUE_OFFSETS = np.array([0.03, -0.05, 3.1, -3.12, 0.0, 1.5, -1.5, 0.07])  # rad: two near the wrap


def _sensors(inclinometers: bool) -> SensorSet:
    two = default_sensors(8, True)
    return SensorSet(two.cables, (*(two.others if inclinometers else ()), SwivelEncoders(8)))


def _truth(inclinometers: bool = True):
    truth = eight_cable_robot.true_geometry(FrameConvention(), _sensors(inclinometers))
    return truth.with_sensor_values("swivels", TRUE_OFFSETS)


def _poses(truth, n: int, seed: int):
    return sample_poses(
        truth, n, np.random.default_rng(seed), eight_cable_robot.workspace(), eight_cable_robot.physics()
    )


@pytest.mark.parametrize("inclinometers", [True, False])
def test_swivel_jacobians_match_finite_differences(inclinometers):
    """By the pose increment, and by every entry of the packed vector (the points, the
    offsets) scattered from the sparse per-row layout."""
    truth = _truth(inclinometers)
    position, rotation = _poses(truth, 5, 3)
    point = model_point(truth, position, rotation)
    rows = truth.sensors.rows_of("swivels")
    fd_pose = pose_differences(lambda p, r: model_point(truth, p, r).values, position, rotation, 1e-6)
    np.testing.assert_allclose(fd_pose[:, rows], point.pose[:, rows], rtol=0, atol=1e-7)
    fd = central_differences(
        lambda v: model_point(truth.with_vector(v), position, rotation).values, truth.to_vector(), 1e-7
    )
    table = jacobian_params(truth.layout)
    dense = np.zeros_like(fd)
    r, c = np.nonzero(table >= 0)
    np.add.at(dense, (slice(None), r, table[r, c]), point.geometry[:, r, c])
    np.testing.assert_allclose(dense[:, rows], fd[:, rows], rtol=0, atol=1e-6)
    offsets = truth.layout.slice("swivel_offsets")
    np.testing.assert_allclose(fd[:, rows, offsets], np.broadcast_to(np.eye(8), (5, 8, 8)), atol=1e-6)


def test_the_worlds_swivel_angles_are_the_models():
    """The world's pulleys (turned to hold the platform point, from their housings' zero)
    and the model's closed form agree, away from the reference rule's switch too."""
    truth = _truth()
    position, rotation = _poses(truth, 20, 5)
    theta = swivel_jacobians(truth, position, rotation)[0]
    np.testing.assert_allclose(theta, swivel_angles(truth, position, rotation), atol=1e-12)
    tilted = truth.replace(pulley_axes=np.tile([0.95, 0.0, np.sqrt(1 - 0.95**2)], (8, 1)))  # reference: A's y
    theta = swivel_jacobians(tilted, position, rotation)[0]
    np.testing.assert_allclose(theta, swivel_angles(tilted, position, rotation), atol=1e-12)


def test_residuals_are_wrapped_to_within_pi():
    truth = _truth()
    sensors = truth.sensors
    rows = sensors.rows_of("swivels")
    model = np.zeros((1, sensors.rows))
    measured = np.zeros((1, sensors.rows))
    model[0, rows] = np.pi - 0.01
    measured[0, rows] = -np.pi + 0.01
    measured[0, 0] = 7.0  # a cable: no wrapping
    out = sensors.difference(model, measured)
    np.testing.assert_allclose(out[0, rows], -0.02, atol=1e-12)
    assert out[0, 0] == -7.0
    assert wrap(np.array([np.pi, -np.pi]))[1] == pytest.approx(np.pi)


def test_the_frame_convention_carries_the_offsets_with_frame_a():
    """A geometry given in a frame A turned about the vertical, moved into the convention: the
    references turn with A, the offsets with them (:meth:`reframed`), and every reading is
    explained as before. (A's tilt is no free direction over pulleys: the axes pin it,
    :meth:`Cables.fixes`, so the convention turns A about the vertical alone.)"""
    from cable_calibration.model.convention import to_convention
    from cable_calibration.model.rotations import from_euler_zyx

    truth = _truth(False)
    turn = from_euler_zyx(np.array([0.3]), np.array([0.0]), np.array([0.0]))[0]
    turned = truth.replace(base=truth.base @ turn.T, pulley_axes=truth.pulley_axes @ turn.T)
    back = to_convention(turned, FrameConvention())
    position, rotation = _poses(truth, 5, 0)
    seen = predict(turned, position @ turn.T, np.einsum("ij,njk->nik", turn, rotation)).values
    np.testing.assert_allclose(truth.sensors.difference(predict(back, position, rotation).values, seen), 0, atol=1e-12)
    np.testing.assert_allclose(back.base, truth.base, atol=1e-12)


# --- the gauge ------------------------------------------------------------------------------
def _report(inclinometers: bool):
    truth = _truth(inclinometers)
    position, rotation = _poses(truth, 150, 1)
    sensors = truth.sensors
    noise = np.array([group.configured for group, _ in sensors.noise_groups])[sensors.group_of_row]
    factors = information_factors(truth, position, rotation, noise)
    return truth, analyze(truth, factors, convention=FrameConvention())


def test_with_inclinometers_the_gauge_is_the_seven_and_the_offsets_turn_with_a():
    """Swivels and two inclinometers: exactly the 7 directions of the cables with two
    inclinometers are unidentifiable; the turn of A about the vertical is among them only
    with the offsets moving against it (the swivels pin no gauge direction)."""
    truth, report = _report(True)
    assert report.gauge_dimension == 7 == report.n_unidentifiable == len(truth.sensors.free_gauge)
    assert report.gauge_match < 1e-6 and np.all(np.isfinite(report.std))
    column = gauge_basis(truth)[:, truth.sensors.free_gauge.index(GAUGE_DIRECTIONS[3])]
    offsets = column[truth.layout.slice("swivel_offsets")]
    assert np.all(offsets < 0) and np.ptp(offsets) < 1e-12  # every axis +z: each offset by -1 per radian


def test_without_inclinometers_swivels_leave_ten_exact_null_directions_inside_the_gauge():
    """Swivels alone: 10 exact null directions, the gauge of the cables over pulleys: A's
    translation, A's turn about the axes' common direction (A's z, the convention's over
    pulleys) with the offsets against it, and B's 6. A's tilt is seen through the axes held at
    the nominal, weakly but not null: the cables pin it (:meth:`Cables.fixes`) and the
    convention fixes the other 10."""
    truth, report = _report(False)
    assert report.gauge_dimension == 10 and report.n_unidentifiable == 10
    assert len(report.fixed_set.fixed) == 10 and np.all(np.isfinite(report.std))
    position, rotation = _poses(truth, 150, 1)
    jac = information_factors(truth, position, rotation, truth.sensors.sample_sigmas)
    _, sv, vt = np.linalg.svd(jac.reshape(-1, truth.layout.n_params))
    null = vt[-10:].T
    basis, _ = np.linalg.qr(gauge_basis(truth))
    assert np.linalg.norm(null - basis @ (basis.T @ null)) < 1e-6  # inside the gauge's span
    sv = sv / sv[0]
    assert np.all(sv[-12:-10] > 1e-6) and np.all(sv[-12:-10] < 1e-3)  # A's tilt: weak, not null


# --- recover the truth from the simulator's world --------------------------------------------
def test_the_truth_is_recovered_from_the_worlds_swivels_with_honest_sd():
    """The eight-cable pulley robot with two inclinometers and swivel encoders (offsets up to
    3.12 rad: across the wrap), measured by the world (its pulleys, its elastic cables), 60
    rest poses of 200 samples, fit from the truth at the true poses: the error over the
    reported sd is 0.7-1.4 RMS and the offsets are found to a small fraction of a degree."""
    truth = _truth()
    nominal = eight_cable_robot.nominal_geometry(FrameConvention(), truth.sensors)
    truth = truth.replace(pulley_radii=nominal.pulley_radii)  # the radii held at the nominal (their true ones)
    stiffness = np.full(8, eight_cable_robot.STIFFNESS)
    world = World(truth, stiffness, eight_cable_robot.physics())
    z2 = []
    for seed in range(2):
        data = simulate_calibration(
            truth, nominal, 240, 60, np.random.default_rng(100 + seed), workspace=eight_cable_robot.workspace(),
            physics=eight_cable_robot.physics(), noise=Noise(cable=20e-6), samples=200, world=world,
        )  # fmt: skip
        layout = nominal.layout
        free = np.setdiff1d(FrameConvention().free(layout), np.arange(layout.radii.start, layout.radii.stop))
        options = IdentificationOptions(prior=prior_of(nominal))
        first = identify(
            data.observations, truth, convention=FrameConvention(), free_indices=free, options=options,
            position0=data.position, rotation0=data.rotation,
        )  # fmt: skip
        fit, _ = identify_with_noise_scales(data.observations, first, convention=FrameConvention(), options=options)
        assert fit.success and 0.6 < fit.chi2_dof < 1.5
        z2.append(((fit.geometry.to_vector() - truth.to_vector())[free] / fit.std[free]) ** 2)
        error = wrap(offsets_of(fit.geometry) - TRUE_OFFSETS)
        assert np.max(np.abs(error)) < 2e-3
    rms = float(np.sqrt(np.mean(np.concatenate(z2))))
    assert 0.7 < rms < 1.4, rms


def test_the_residuals_of_the_truth_are_the_noise():
    """At the truth the swivel rows' residuals are the sample noise (no 2 pi jumps)."""
    truth = _truth()
    position, rotation = _poses(truth, 30, 8)
    data = simulate_calibration(truth, truth, 30, 30, np.random.default_rng(2), workspace=eight_cable_robot.workspace(),
                                physics=eight_cable_robot.physics(), noise=Noise(swivel=1e-3))  # fmt: skip
    pred = predict(truth, data.position, data.rotation)
    rows = truth.sensors.rows_of("swivels")
    r = truth.sensors.difference(pred.values, data.observations.values)[:, rows]
    assert 0.7e-3 < np.std(r) < 1.3e-3 and np.max(np.abs(r)) < 6e-3
    del position, rotation


# --- settings --------------------------------------------------------------------------------
def _with_pulleys(values: dict) -> dict:
    tree = read_params_file(SWIVEL_FILE)
    return {**tree, **values}


def test_the_swivel_params_file_configures_swivels_and_their_settings():
    settings = Settings(read_params_file(SWIVEL_FILE), strict=True)
    sensors = settings.sensors()
    swivels = sensors.get("swivels")
    assert swivels is not None and swivels.n_pulleys == 8 and swivels.joints[0] == "swivel_1"
    assert "swivel encoder 1 slipped" in [
        g.name for g in swivels.change_groups(settings.nominal(), settings.nominal().layout)
    ]
    assert settings.nominal().layout.names[-16:-8] == tuple(f"swivel{i}" for i in range(1, 9))
    assert settings.noise().swivel == swivels.noise


def test_swivels_on_a_robot_without_pulleys_are_refused_saying_why():
    names = [f"swivel_{i}" for i in range(1, 7)]
    with pytest.raises(ConfigError, match="swivel encoders .* measure swivelling pulleys, and this robot has none"):
        Settings({"robot.swivel_joints": names})
    with pytest.raises(ConfigError, match="names 7 swivel encoders for 8 cables"):
        Settings(_with_pulleys({"robot.swivel_joints": names + ["swivel_7"]}))
    with pytest.raises(ConfigError, match=r"share the names \['cable_8'\]"):
        Settings(_with_pulleys({"robot.swivel_joints": names + ["swivel_7", "cable_8"]}))
    with pytest.raises(ConfigError, match="distinct non-empty names"):
        Settings(_with_pulleys({"robot.swivel_joints": ["s"] * 8}))
    with pytest.raises(GeometryError, match="has none"):
        SensorSet(default_sensors(6, False).cables, (SwivelEncoders(6),))
    assert Settings().sensors().get("swivels") is None  # the default [""]: none


# --- messages: the swivel angles ride on the cables' JointState -------------------------------
LENGTHS = "/joint_states"
CABLES = [f"cable_{i}" for i in range(1, 9)]
SWIVELS = [f"swivel_{i}" for i in range(1, 9)]


def _message(t: float, names, positions):
    from types import SimpleNamespace

    sec = int(np.floor(t))
    stamp = SimpleNamespace(sec=sec, nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))
    header = SimpleNamespace(stamp=stamp, frame_id="")
    return SimpleNamespace(header=header, name=list(names), position=list(positions), velocity=[], effort=[])


def _swivel_router():
    from cable_calibration.intake.router import MessageRouter
    from cable_calibration.online.calibrator import Calibrator

    values = {**read_params_file(SWIVEL_FILE), "topics.inclinometer_1": "", "topics.inclinometer_2": ""}
    settings = Settings(values)
    return MessageRouter(Calibrator(settings.calibrator_config()), settings)


def _dwell(router, spoil=lambda _k, names, positions: (names, positions)):
    """A 2 s dwell at 20 Hz: JointStates of the 8 cables and the 8 swivel angles (the
    swivel joints first, any order), ``spoil`` applied to the k-th. Returns the poses."""
    rng = np.random.default_rng(0)
    lengths, angles = np.linspace(2.0, 3.0, 8), np.linspace(-3.0, 3.0, 8)
    done = []
    for k in range(41):
        q = lengths + rng.normal(0.0, 1e-6, 8)
        a = angles + rng.normal(0.0, 1e-4, 8)
        names, positions = spoil(k, SWIVELS[::-1] + CABLES, [*a[::-1], *q])
        done += router.handle(LENGTHS, _message(T0_MESSAGES + k / 20.0, names, positions))
    return done + router.calibrator.flush(), angles


T0_MESSAGES = 100.0


def test_the_swivel_angles_come_by_name_from_the_cables_joint_state():
    router = _swivel_router()
    assert router.topics() == {LENGTHS: "sensor_msgs/msg/JointState"}
    (pose,), angles = _dwell(router)
    rows = router.calibrator.sensors.rows_of("swivels")
    np.testing.assert_allclose(pose.values[rows], angles, atol=1e-4)
    assert router.accepted == {LENGTHS: 41} and not router.rejected


def test_a_dwell_at_the_wrap_is_averaged_across_it():
    """An encoder at rest reading about pi, its samples on both sides of the wrap (pi - e,
    -pi + e): one dwell, its mean within the noise of pi (modulo 2 pi), not unsteady."""
    router = _swivel_router()
    rng = np.random.default_rng(1)

    def at_the_wrap(_k, names, positions):
        positions = list(positions)
        positions[7] = float(wrap(np.pi + rng.normal(0.0, 1e-3)))  # swivel 1 (listed last of the swivels)
        return names, positions

    (pose,), _ = _dwell(router, at_the_wrap)
    rows = router.calibrator.sensors.rows_of("swivels")
    assert abs(wrap(pose.values[rows][0] - np.pi)) < 1e-3 and pose.sigmas[rows][0] < 1e-3


@pytest.mark.parametrize(
    "spoil, reason",
    [
        (lambda names, positions: (names[1:], positions[1:]), "missing_swivel_joint"),
        (lambda names, positions: (names, [float("nan"), *positions[1:]]), "non_finite_swivel"),
    ],
)
def test_bad_swivel_angles_are_counted_and_rejected_the_lengths_kept(spoil, reason):
    """A JointState lacking a swivel joint, or with a NaN angle: the angles rejected and
    counted, the lengths taken; a dwell whose every angle sample was bad is flagged (the
    encoders silent), never averaged."""
    router = _swivel_router()
    poses, _ = _dwell(router, lambda k, n, p: spoil(n, p) if k % 4 == 0 else (n, p))
    assert len(poses) == 1 and router.rejected == {(LENGTHS, reason): 11} and router.accepted == {LENGTHS: 41}
    router = _swivel_router()
    poses, _ = _dwell(router, lambda _k, n, p: spoil(n, p))
    assert poses == [] and router.rejected == {(LENGTHS, reason): 41}
    assert router.calibrator.extractor.summary()["rejected_swivel_silent"] == 1


# --- simulate --swivel, then replay -------------------------------------------------------------
@pytest.fixture(scope="module")
def swivel_bag(tmp_path_factory):
    """``simulate --swivel 0.001`` of the eight-cable robot (its params file names no swivel
    joints: swivel_1 .. swivel_8, the swivel params file's)."""
    from cable_calibration.cli.main import main

    bag = tmp_path_factory.mktemp("swivel") / "bag"
    args = ["simulate", "--robot", "eight_cable", "--swivel", "0.001", "--poses", "40", "--candidates", "160"]
    assert main([*args, "--length-rate", "50", "--tilt-rate", "50", "--seed", "5", "--out", str(bag)]) == 0
    return bag


def test_simulate_swivel_writes_the_swivel_joints_into_the_joint_state(swivel_bag):
    from msg_adapters.cdr import decode_joint_state

    from cable_calibration.cli.simulate_bag import read_sensors, truth_path
    from cable_calibration.io.bag_reader import read_raw

    msg = decode_joint_state(next(read_raw(swivel_bag, [LENGTHS]))[2])
    assert list(msg.name) == CABLES + SWIVELS and len(msg.effort) == 16 and np.all(np.isnan(msg.effort[8:]))
    assert read_sensors(truth_path(swivel_bag))["noise_swivel"] == 0.001


def test_replay_recovers_the_swivel_offsets_from_the_simulated_bag(swivel_bag):
    from cable_calibration.cli.simulate_bag import read_truth, truth_path
    from cable_calibration.intake.replay import replay

    out = replay(swivel_bag, Settings.from_file(SWIVEL_FILE))
    state = out.calibrator.state
    assert state.status == "calibrated" and 0.6 < state.chi2_dof < 1.5
    assert out.calibrator.extractor.summary()["dwells_kept"] == 40
    truth = read_truth(truth_path(swivel_bag))
    free = out.calibrator.convention.free(truth.layout)
    z = (state.geometry.to_vector() - truth.to_vector())[free] / state.std[free]
    assert 0.6 < np.sqrt(np.mean(z**2)) < 1.6 and np.max(np.abs(z)) < 5.0
    offsets = truth.layout.slice("swivel_offsets")
    assert np.max(np.abs(wrap(state.geometry.to_vector()[offsets] - truth.to_vector()[offsets]))) < 5e-4


def test_simulate_swivel_on_point_anchors_is_refused_saying_why(tmp_path, capsys):
    from cable_calibration.cli.main import main

    assert main(["simulate", "--swivel", "0.001", "--poses", "5", "--out", str(tmp_path / "b")]) == 2
    assert "this robot has none" in capsys.readouterr().err


# --- change detection: "swivel encoder 3 slipped" ---------------------------------------------
def test_a_slipped_swivel_encoder_is_found_and_named():
    """The eight-cable robot with swivels identified on 60 rest poses; fresh poses from the
    same robot raise nothing, and from the tenth on encoder 3's zero slipped by 0.5 deg:
    found within ten poses and named alone."""
    from cable_calibration.estimation.observability import projected_residuals
    from cable_calibration.model.pose_refinement import refine_poses
    from cable_calibration.online.change_detection import ChangeDetector, ChangeSettings
    from cable_calibration.sim.simulation import measure

    convention = FrameConvention()
    truth = _truth()
    workspace, physics = eight_cable_robot.workspace(), eight_cable_robot.physics()
    rng = np.random.default_rng(21)
    data = simulate_calibration(truth, truth, 200, 60, rng, workspace=workspace, physics=physics, samples=100)
    fit = identify(data.observations, truth, convention=convention, position0=data.position, rotation0=data.rotation)
    free = fit.free_indices
    f = information_factors(fit.geometry, fit.position, fit.rotation, data.observations.sigmas)[:, :, free]
    cov = np.linalg.inv(np.einsum("nki,nkj->ij", f, f))
    slipped = truth.with_sensor_values("swivels", TRUE_OFFSETS + np.deg2rad(0.5) * (np.arange(8) == 2))
    detector = ChangeDetector(ChangeSettings(), convention, fit.geometry.layout)
    detector.arm(fit.geometry, cov)
    position, rotation = _poses(truth, 30, 22)
    found = []
    for k in range(30):
        robot = truth if k < 10 else slipped
        obs = measure(robot, position[k : k + 1], rotation[k : k + 1], rng, samples=100)
        p, r, _ = refine_poses(fit.geometry, obs, position[k], rotation[k])
        z, factor = projected_residuals(fit.geometry, p, r, obs.values, obs.sigmas)
        change = detector.add(float(k), float(k) + 0.5, z[0], factor[0][:, free], fit.geometry.to_vector()[free])
        if change is not None:
            found.append((k, change))
            break
    assert found and 10 <= found[0][0] < 20, found
    words = found[0][1].describe()
    assert words.startswith("swivel encoder 3 slipped by +0.") and ";" not in words, words


# --- a real node over DDS ------------------------------------------------------------------------
def test_a_node_publishes_and_calibrates_the_swivel_offsets(ros, tmp_path, swivel_bag):
    """The swivel params file in a real node: it reads the swivel angles from the cables'
    JointState of the simulated bag (played fast) and publishes ``geometry.swivel_offsets``
    and ``calibration.std.swivel_offsets`` (m doubles, rad) and ``calibration.noise.swivel``."""
    import subprocess

    import yaml
    from ros_helpers import NodeProcess, run_cli

    from cable_calibration.cli.simulate_bag import read_truth, truth_path

    tree = yaml.safe_load(SWIVEL_FILE.read_text())["cable_calibration"]
    del tree["ros__parameters"]["state"]  # the node's own state file in tmp_path (NodeProcess)
    params = tmp_path / "swivel.yaml"
    params.write_text(yaml.safe_dump({"/**": tree}))
    name = "cc_swivel"
    node = NodeProcess(tmp_path, name, params_files=(params,))
    client = ros.client(name)
    names = ["geometry.swivel_offsets", "calibration.std.swivel_offsets", "calibration.noise.swivel"]
    try:
        node.wait_up(client)
        before = client.get(names)
        assert before["geometry.swivel_offsets"] == [0.0] * 8
        player = subprocess.run(
            run_cli("play", str(swivel_bag), "--rate", "5", "--wait", "20"), capture_output=True, text=True, timeout=300
        )
        assert player.returncode == 0, player.stderr
        ros.diagnostics.wait(name, lambda s, _v: "no data for a while" in s.message, 30, "saying the sensors are quiet")
        client.trigger("calibrate_now")
        values = client.get(["calibration.status", *names])
        assert values["calibration.status"] == "calibrated"
        truth = offsets_of(read_truth(truth_path(swivel_bag)))
        assert np.max(np.abs(wrap(np.array(values["geometry.swivel_offsets"]) - truth))) < 1e-3
        std = np.array(values["calibration.std.swivel_offsets"])
        assert (
            std.shape == (8,) and np.all((std > 0) & (std < 1e-3)) and 3e-4 < values["calibration.noise.swivel"] < 3e-3
        )
    finally:
        assert node.stop() == 0
    assert "Traceback" not in node.text()
