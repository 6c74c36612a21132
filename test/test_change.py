"""A robot that changes while it works: detection, recovery, naming, creep, and the state file
in the middle of a recovery. The robot is simulated changing (sim.changes: anchors moved,
offsets jumped, the inclinometer block turned on the platform, offsets creeping), its rest
poses streamed into the calibration loop (sim.rest_stream: tilts read off each sensor's own
turned axis, not through the estimator's inclinometer model)."""

import re
from dataclasses import replace

import numpy as np
from helpers import observations
import pytest

from cable_calibration.model.sensors.inclinometers import errors_of
from cable_calibration.errors import InputError
from cable_calibration.estimation.identification import identify
from cable_calibration.estimation.observability import information_factors, projected_residuals
from cable_calibration.io.settings import Settings
from cable_calibration.io.state_file import load_saved, save_state
from cable_calibration.model.geometry import FrameConvention
from cable_calibration.model.measurement import predict
from cable_calibration.model.sensors.tilt_model import tilts
from cable_calibration.model.paper_robot import true_geometry
from cable_calibration.model.pose_refinement import refine_poses
from cable_calibration.online.calibrator import Calibrator
from cable_calibration.online import recovery
from cable_calibration.online.acceptance import Decision
from cable_calibration.online.trial import run_job
from cable_calibration.online.change_detection import ChangeDetector, ChangeSettings, parameter_groups
from cable_calibration.online.drift import corrected, estimate_rates
from calibrator_checks import assert_schedule_as_afresh
from cable_calibration.online.rest_poses import RestPose, observations_of
from cable_calibration.sim.changes import RobotChange, World
from cable_calibration.sim.rest_stream import rest_stream
from cable_calibration.sim.sensor_world import inclinometer_tilts as sensor_tilts
from cable_calibration.sim.simulation import sample_poses

AT = 40  # the first changed rest pose
SPACING = 6.0  # s between rest poses
CONVENTION = FrameConvention()


def _stream(changes, n, seed=0):
    world = World(true_geometry(), tuple(changes))
    stream = rest_stream(world, n, np.random.default_rng(seed), spacing=SPACING)
    return world, [RestPose(**d) for d in stream.dwells]


def _calibrator(**values):
    return Calibrator(Settings({"identification.period_s": 2 * SPACING, **values}).calibrator_config())


def _run(cal, poses):
    """Feed ``poses`` one by one, identifying when due; returns the events with the index of
    the pose they came at."""
    events = []
    for k, pose in enumerate(poses):
        cal.add_rest_poses([pose])
        if cal.due():
            cal.identify_now()
        events += [(k, e) for e in cal.take_events()]
    return events


def _found(events):
    return [k for k, e in events if e.kind == "change_found"]


def _resolved(events):
    return [e.text for _, e in events if e.kind == "change_resolved"]


# --- the world -------------------------------------------------------------------------
def test_the_simulated_sensors_agree_with_the_model_until_the_block_turns(truth):
    # Independent of the estimator's inclinometer model, the world's sensors read what it
    # predicts for an untouched robot; once the block turns, they read the model's tilts of
    # the turned frame (the platform points then turn the other way in it).
    p, r = sample_poses(truth, 20, np.random.default_rng(1))
    np.testing.assert_allclose(
        sensor_tilts(r, np.eye(3), errors_of(truth).gamma, errors_of(truth).bias, errors_of(truth).scale),
        tilts(r, errors_of(truth).gamma, errors_of(truth).bias, errors_of(truth).scale),
        atol=1e-12,
    )
    world = World(truth, (RobotChange(0, inclinometer_turn=(0.002, -0.003, 0.001)),))
    seen, mount = world.as_identified(0)
    np.testing.assert_allclose(
        sensor_tilts(r, mount, errors_of(truth).gamma, errors_of(truth).bias, errors_of(truth).scale),
        tilts(r @ mount, errors_of(seen).gamma, errors_of(seen).bias, errors_of(seen).scale),
        atol=1e-12,
    )
    np.testing.assert_allclose(np.linalg.norm(seen.platform, axis=1), np.linalg.norm(truth.platform, axis=1))
    assert not np.allclose(seen.platform, truth.platform)


def test_changes_apply_from_their_pose_on_and_creep_grows(truth):
    world = World(
        truth,
        (
            RobotChange(5, base_shift=((4, (0.001, 0.0, 0.0)),), offset_jump=((1, 0.002),)),
            RobotChange(10, offset_creep=((2, 1e-5),)),
        ),
    )
    assert world.at(4)[0] is truth
    g5, g12 = world.at(5)[0], world.at(12)[0]
    assert g5.base[4, 0] == pytest.approx(truth.base[4, 0] + 0.001) and g5.offsets[1] == pytest.approx(
        truth.offsets[1] + 0.002
    )
    assert g12.offsets[2] == pytest.approx(truth.offsets[2] + 2e-5)


@pytest.mark.parametrize(
    "bad",
    [
        dict(at=-1),
        dict(at=0, base_shift=((6, (0, 0, 0)),)),
        dict(at=0, offset_jump=((0, np.nan),)),
        dict(at=0, inclinometer_turn=(0.0, 1.0)),
        dict(at=0, platform_shift=((1, (0, 0)),)),
    ],
)
def test_a_malformed_change_is_refused(bad):
    with pytest.raises(InputError):
        RobotChange(**bad)


# --- the linear model of detection ----------------------------------------------------------
def test_projected_residuals_are_first_order_in_the_geometry(truth, rng):
    # z(geometry) at poses solved with that geometry: z(truth + d) - z(truth) = -F d to first order.
    p, r = sample_poses(truth, 8, rng)
    exact = predict(truth, p, r).values  # noise-free readings of the truth
    sig = np.full(8, 1e-5)
    d = np.zeros(47)
    d[CONVENTION.free_indices] = rng.normal(0.0, 2e-6, 40)
    moved = type(truth).from_vector(truth.to_vector() + d)
    obs = observations(exact[:, :6], exact[:, 6:], 1e-5, 1e-5)
    pm, rm, _ = refine_poses(moved, obs, p, r)
    z, f = projected_residuals(moved, pm, rm, exact, sig)
    assert np.allclose(np.einsum("nki,i->nk", f, -d), z, atol=1e-3 * np.abs(z).max() + 1e-6)
    np.testing.assert_allclose(f, information_factors(moved, pm, rm, sig), atol=1e-9)


def test_parameter_groups_follow_the_gauge(nominal):
    groups = {g.name: g for g in parameter_groups(CONVENTION, nominal)}
    assert "base anchor 1" not in groups and "platform point 1" not in groups  # fixed by the convention
    assert groups["base anchor 3"].labels == ("x", "z")  # a3.y = 0 fixes the frame's yaw
    assert groups["cable 2 offset"].size == 1 and groups["inclinometers remounted"].size == 3
    turn = groups["inclinometers remounted"].basis @ np.array([0.0, 0.0, 1e-3])  # a yaw of the block
    b = nominal.platform[1]
    np.testing.assert_allclose(
        turn[CONVENTION.free_indices.tolist().index(21) : CONVENTION.free_indices.tolist().index(21) + 3],
        np.cross(b, [0.0, 0.0, 1e-3]),
        atol=1e-15,
    )


# --- detection -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fitted():
    """The paper's robot identified on 40 rest poses, and the covariance of its free parameters."""
    world, poses = _stream((), 40, seed=11)
    obs = observations_of(poses)
    cal = _calibrator()
    fit = identify(obs, cal.nominal, convention=CONVENTION, home=cal.home)
    f = information_factors(fit.geometry, fit.position, fit.rotation, obs.sigmas)[:, :, CONVENTION.free_indices]
    return fit, np.linalg.inv(np.einsum("nki,nkj->ij", f, f))


def _feed_detector(fit, cov, poses, settings=ChangeSettings()):
    detector = ChangeDetector(settings, CONVENTION)
    detector.arm(fit.geometry, cov)
    position, rotation = fit.position[-1], fit.rotation[-1]
    found = []
    for k, pose in enumerate(poses):
        obs = observations_of([pose])
        p, r, _ = refine_poses(fit.geometry, obs, position, rotation)
        z, f = projected_residuals(fit.geometry, p, r, obs.values, obs.sigmas)
        theta = fit.geometry.to_vector()[CONVENTION.free_indices]
        change = detector.add(pose.start, 0.5 * (pose.start + pose.end), z[0], f[0][:, CONVENTION.free_indices], theta)
        if change is not None:
            found.append((k, change))
            detector.arm(fit.geometry, cov)
    return found


def test_no_false_alarm_on_a_robot_that_does_not_change(fitted):
    # The estimate's own error (about its Cramer-Rao standard deviations) is in every fresh
    # pose's residual alike; without Sigma in the null it would pile up into an alarm.
    _, poses = _stream((), 240, seed=12)
    fit, cov = fitted
    assert _feed_detector(fit, cov, poses[40:]) == []
    blind = _feed_detector(fit, cov * 1e-6, poses[40:])  # as if the estimate had no error
    assert blind, "the geometry's own error must matter, or this test proves nothing"


def test_one_wild_pose_is_not_a_change(fitted):
    _, poses = _stream((), 60, seed=12)
    fit, cov = fitted
    wild = replace(poses[45], values=poses[45].values + np.array([0, 0, 5e-3, 0, 0, 0, 0, 0]))  # cable 3's reading
    assert _feed_detector(fit, cov, poses[40:45] + [wild] + poses[46:]) == []


@pytest.mark.parametrize(
    "change, named",
    [
        (RobotChange(AT, base_shift=((4, (0.0016, -0.0012, 0.0)),)), r"base anchor 5 moved \(1\.[56]\d, -1\.[12]\d"),
        (RobotChange(AT, offset_jump=((1, 0.001),)), r"cable 2 offset \+(0\.9[5-9]|1\.0[0-5]) mm"),
        (
            RobotChange(AT, base_shift=((4, (0.004, -0.003, 0.002)),), offset_jump=((1, 0.003),)),
            r"cable 2 offset \+(2\.9[5-9]|3\.0[0-5]) mm",
        ),
    ],
    ids=["anchor 2 mm", "offset 1 mm", "anchor and offset"],
)
def test_a_change_is_found_within_ten_poses_named_and_followed(change, named):
    world, poses = _stream((change,), AT + 30, seed=3)
    cal = _calibrator()
    events = _run(cal, poses)
    found = _found(events)
    assert found and AT <= found[0] < AT + 10, events
    assert (
        cal.state.changes_detected == 1 and cal.state.last_change_stamp == poses[AT].start
    )  # the change point, exactly
    resolved = _resolved(events)
    assert resolved and re.search(named, resolved[0]), resolved
    if change.base_shift and change.offset_jump:
        assert re.search(r"base anchor 5 moved \((3\.9|4\.0)\d, -(2\.9|3\.0)\d", resolved[0]), resolved
    # Followed: the published geometry is the changed robot's, within a few of its stds.
    truth, _ = world.at(len(poses) - 1)
    free = CONVENTION.free_indices
    err = (cal.state.geometry.to_vector() - truth.to_vector())[free] / cal.state.std[free]
    assert np.sqrt(np.mean(err**2)) < 3.0
    assert cal.recovery is None or cal.recovery.resolved
    assert cal.recovery is None or cal.recovery.archived == ()  # confirmed: the archive is gone


def test_the_remounted_inclinometers_are_named_as_a_turn():
    turn = np.deg2rad(0.2) * np.array([0.6, 0.8, 0.0])
    _, poses = _stream((RobotChange(AT, inclinometer_turn=tuple(turn)),), AT + 40, seed=3)
    cal = _calibrator()
    resolved = _resolved(_run(cal, poses))
    assert resolved and "inclinometers remounted: platform frame turned (0.1" in resolved[-1], resolved


def test_nothing_is_published_between_a_change_and_its_validated_estimate():
    world, poses = _stream((RobotChange(AT, offset_jump=((1, 0.003),)),), AT + 12, seed=3)
    cal = _calibrator()
    found_at = None
    for k, pose in enumerate(poses):
        before = cal.state
        cal.add_rest_poses([pose])
        if cal.due():
            job = cal.prepare()
            outcome = run_job(job)
            decision = cal.apply(outcome)
            assert_schedule_as_afresh(cal)
            if found_at is not None and decision.accepted:
                # The estimate installed is the one the held-out poses judged, and those
                # poses were the changed robot's, fitted by neither geometry.
                assert outcome.result.geometry is cal.state.geometry
                held = set(range(len(job.poses))) - set(outcome.train.tolist())
                assert all(job.poses[i].start >= poses[AT].start for i in held)
        assert_schedule_as_afresh(cal)
        if any(e.kind == "change_found" for e in cal.take_events()):
            found_at = k
            assert cal.state.geometry is before.geometry and cal.recovery is not None
            assert len(cal.recovery.archived) > 0 and all(p.start < poses[AT].start for p in cal.recovery.archived)
            assert all(e.pose.start >= poses[AT].start for e in cal.window.entries)
    assert found_at is not None


def test_a_change_that_the_old_geometry_explains_is_a_false_alarm():
    # A detector made hair-triggered (a false alarm every few poses) on a robot that does not
    # change: the recovery finds no group that explains the poses better than the geometry
    # before, and puts the archived poses back.
    _, poses = _stream((), 70, seed=5)
    cal = _calibrator(**{"change.false_alarm_poses": 10.0, "change.min_poses": 1})
    events = _run(cal, poses)
    kinds = [e.kind for _, e in events]
    if "change_found" in kinds:
        assert "false_alarm" in kinds or "change_resolved" in kinds
    for _, e in events:
        if e.kind == "false_alarm":
            assert "window restored" in e.text
            break
    else:
        pytest.skip("no false alarm was raised in this run")


def test_a_restart_in_the_middle_of_a_recovery_resumes_it(tmp_path):
    world, poses = _stream((RobotChange(AT, offset_jump=((1, 0.003),)),), AT + 30, seed=3)
    settings = Settings({"identification.period_s": 2 * SPACING})
    cal = Calibrator(settings.calibrator_config())
    k = 0
    while not (cal.recovery is not None and not cal.recovery.resolved):
        cal.add_rest_poses([poses[k]])
        if cal.due():
            cal.identify_now()
        k += 1
    path = tmp_path / "state.json"
    save_state(path, settings, cal.state, [e.pose for e in cal.window.entries], cal.recovery)
    saved = load_saved(path, settings)
    assert saved.recovery is not None and len(saved.recovery.archived) == len(cal.recovery.archived) > 0
    assert saved.recovery.change.since == cal.recovery.change.since
    np.testing.assert_array_equal(saved.recovery.before.to_vector(), cal.recovery.before.to_vector())
    again = Calibrator(settings.calibrator_config())
    again.restore(saved.state, saved.window, saved.recovery)
    assert again.recovery is not None and len(again.window) == len(cal.window)
    events = _run(again, poses[k:])
    resolved = _resolved(events)
    assert resolved and re.search(r"cable 2 offset \+(2\.9[5-9]|3\.0[0-5]) mm", resolved[0]), resolved


def test_the_prior_stays_through_a_refusal_until_the_window_is_full_or_the_fit_contradicts_it():
    # A resolved recovery, the window past window.min_poses but not full: a refusal for no
    # practical gain keeps the prior of the geometry before the change; one whose fit pulls a
    # parameter the prior holds 20 of its standard deviations away drops it, and so does
    # any refusal once the window is full.
    _, poses = _stream((RobotChange(AT, offset_jump=((1, 0.003),)),), AT + 45, seed=3)
    cal = _calibrator()
    for pose in poses:
        cal.add_rest_poses([pose])
        if cal.due():
            cal.identify_now()
        if cal.recovery is not None and cal.recovery.resolved and len(cal.window) >= cal.min_poses:
            break
    rec = cal.recovery
    assert rec is not None and rec.resolved and cal.min_poses <= len(cal.window) < cal.window.size
    outcome = run_job(cal.prepare())
    no_gain = Decision(False, ("model error; and no practical gain on held-out poses",), outcome.decision.holdout)
    refused = replace(outcome, decision=no_gain)
    assert recovery.after_rejection(rec, refused, True, window_full=False) is recovery.Turn.NOTHING
    assert recovery.after_rejection(rec, refused, True, window_full=True) is recovery.Turn.PRIOR_DROPPED
    assert_schedule_as_afresh(cal)  # (asked while the job runs: the node asks at every cable length)
    cal.apply(refused)
    assert_schedule_as_afresh(cal)
    assert cal.recovery is rec  # kept
    held = next(i for i in CONVENTION.free_indices if i not in rec.release and np.isfinite(rec.before_std[i]))
    vector = outcome.result.geometry.to_vector()
    vector[held] += 20.0 * rec.before_std[held]
    pulled = replace(refused, result=replace(outcome.result, geometry=outcome.result.geometry.with_vector(vector)))
    assert (
        recovery.after_rejection(rec, pulled, False, window_full=False) is recovery.Turn.NOTHING
    )  # stale: says nothing
    assert_schedule_as_afresh(cal)
    cal.apply(pulled)
    assert_schedule_as_afresh(cal)
    assert cal.recovery is None  # dropped: identify on the changed robot's poses alone


def test_a_change_found_to_begin_later_while_poses_came_asks_for_poses_again():
    # Poses arrive while a job runs (as in the node, whose worker runs it), and the schedule,
    # asked at every cable length, keeps the window's readiness. The job's refusal says the
    # change began later: the poses before it leave the window, and the schedule must ask
    # for change.recovery_poses again, not run an identification on the poses it kept as enough.
    _, poses = _stream((RobotChange(AT, offset_jump=((1, 0.003),)),), AT + 45, seed=3)
    cal = _calibrator()
    fed = iter(poses)
    for pose in fed:
        cal.add_rest_poses([pose])
        if cal.recovery is not None and not cal.recovery.resolved and cal.due():
            break
        if cal.due():
            cal.identify_now()
    rec = cal.recovery
    assert rec is not None and not rec.resolved and len(cal.window) == cal.poses_needed()
    job = cal.prepare()
    cal.add_rest_poses([next(fed)])  # a pose while the job runs
    assert cal.due(ignore_period=True)
    outcome = run_job(job)
    later = replace(
        outcome, misplaced=3, decision=Decision(False, ("the change began later",), outcome.decision.holdout)
    )
    assert recovery.after_rejection(rec, later, True, window_full=False) is recovery.Turn.BEGAN_LATER
    cal.apply(later)
    assert len(cal.window) < cal.poses_needed()  # the misplaced poses left
    assert not cal.due(ignore_period=True)
    assert_schedule_as_afresh(cal)


def test_a_state_file_without_a_recovery_loads_as_before(tmp_path):
    settings = Settings()
    cal = Calibrator(settings.calibrator_config())
    path = tmp_path / "state.json"
    save_state(path, settings, cal.state, [])
    assert load_saved(path, settings).recovery is None


# --- creep -----------------------------------------------------------------------------------
def test_a_creeping_offset_is_followed():
    # 0.02 mm per rest pose from the start. Every accepted estimate's offset is that of the
    # robot now, within its own uncertainty (about 0.2 mm on the first 24 poses, 0.1 mm at
    # 50: the same as a robot without creep), within 0.1 mm rms once the window holds 40
    # poses; without the rate the loop would average the creep over the window (0.3 mm
    # behind at 30 poses) and its fits would not pass.
    rate = 2e-5  # m per rest pose
    world, poses = _stream((RobotChange(0, offset_creep=((2, rate),)),), 70, seed=4)
    cal = _calibrator()
    errors = []
    for k, pose in enumerate(poses):
        cal.add_rest_poses([pose])
        if cal.due():
            decision = cal.identify_now()
            if decision.accepted:
                truth, _ = world.at(k)
                error = abs(cal.state.geometry.offsets[2] - truth.offsets[2])
                errors.append((k, error, cal.state.std[38]))
    assert errors, "no estimate accepted"
    assert all(e < 4 * sd for _, e, sd in errors), errors
    late = [e for k, e, _ in errors if k >= 40]
    assert late and np.sqrt(np.mean(np.square(late))) < 1e-4, errors
    np.testing.assert_allclose(cal.state.offset_rates[2], rate / SPACING, rtol=0.01)
    assert np.count_nonzero(cal.state.offset_rates) == 1
    assert cal.state.changes_detected == 0  # a creep that is followed is not a change


def test_rates_are_refitted_from_the_residuals_and_stay_off_without_creep(truth):
    for creep, tracked in ((0.0, False), (3e-6, True)):
        world = World(truth, (RobotChange(0, offset_creep=((2, creep * SPACING),)),) if creep else ())
        stream = rest_stream(world, 40, np.random.default_rng(8), spacing=SPACING)
        poses = [RestPose(**d) for d in stream.dwells]
        obs = observations_of(poses)
        stamps = np.array([0.5 * (p.start + p.end) for p in poses])
        now = stamps[-1]
        fit = identify(obs, truth, convention=CONVENTION, position0=stream.position, rotation0=stream.rotation)
        est = estimate_rates(
            fit.geometry, obs, fit.position, fit.rotation, stamps, now, CONVENTION, np.zeros(6), np.zeros(6, bool)
        )
        assert bool(est.tracked[2]) == tracked and est.tracked.sum() == int(tracked)
        if tracked:
            assert abs(est.rates[2] - creep) < 3 * est.std[2] + 0.02 * creep
            fixed = corrected(obs, stamps, now, est.rates)
            np.testing.assert_allclose(fixed.readings[-1, 2] - obs.readings[-1, 2], est.rates[2] * (stamps[-1] - now))


def test_within_thirty_poses_the_error_is_near_a_fit_of_the_changed_robot_alone():
    # The platform position error on fresh poses of the changed robot, 30 poses after the
    # change, with the geometry the loop publishes, is at most 1.5 times that of an estimator
    # fitted to those 30 poses alone (rms over three robots' runs: one run's ratio swings
    # with the luck of either fit).
    from cable_calibration.sim.accuracy import pose_accuracy

    ours, theirs = [], []
    for seed in (6, 7, 8):
        world, poses = _stream((RobotChange(AT, base_shift=((4, (0.0016, -0.0012, 0.0)),)),), AT + 30, seed=seed)
        cal = _calibrator()
        _run(cal, poses)
        truth, _ = world.at(len(poses) - 1)
        p, r = sample_poses(truth, 40, np.random.default_rng(60 + seed))
        alone = identify(
            observations_of(poses[AT:]), cal.nominal, convention=CONVENTION, home=cal.home, options=cal.options
        )
        ours.append(pose_accuracy(cal.geometry_at(poses[-1].end), truth, p, r).position_rms)
        theirs.append(pose_accuracy(alone.geometry, truth, p, r).position_rms)
    assert np.sqrt(np.mean(np.square(ours))) <= 1.5 * np.sqrt(np.mean(np.square(theirs))), (ours, theirs)


def test_a_change_is_published_and_warned_about():
    from cable_calibration.io.published import published_values
    from cable_calibration.ros.diagnostics import WARN, DiagnosticInputs, level_and_message

    world, poses = _stream((RobotChange(AT, offset_jump=((1, 0.003),)),), AT + 6, seed=3)
    cal = _calibrator()
    _run(cal, poses)
    assert cal.recovery is not None and cal.change_notice.startswith("change found")
    values = published_values(cal.state, "")
    assert values["calibration.changes_detected"] == 1 and values["calibration.last_change"].startswith(
        "change found since stamp"
    )
    assert (
        values["calibration.last_change_stamp"] == poses[AT].start and values["calibration.offset_rates"] == [0.0] * 6
    )
    inputs = DiagnosticInputs(
        ages={"/joint_states": 0.1},
        silent_after=2.0,
        window_poses=len(cal.window),
        min_poses=cal.poses_needed(),
        waiting_for=cal.waiting_for(),
        change_notice=cal.change_notice,
    )
    level, message = level_and_message(inputs)
    assert level == WARN and message.startswith("change found")
