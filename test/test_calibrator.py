"""The calibration loop on samples: schedule, identification, held-out poses, stale results,
reset and restore. Rest poses come from simulated dwells of the paper's real robot, fed as
the sensor samples the node would receive."""

import copy
from dataclasses import replace

import numpy as np
import pytest

from cable_calibration.model.sensors.inclinometers import errors_of
from cable_calibration.io.settings import Settings
from cable_calibration.io.state_file import load_state, save_state
from cable_calibration.model.geometry import LENGTH_SLICE as LENGTHS
from cable_calibration.model.kinematics import encoder_readings
from cable_calibration.model.sensors.tilt_model import tilts
from cable_calibration.model.robot import Noise
from cable_calibration.online.calibrator import Calibrator
from cable_calibration.online.trial import for_parent, run_job
from cable_calibration.sim.simulation import sample_poses
from calibrator_checks import assert_schedule_as_afresh

T0 = 1_000.0  # stamp of the first dwell (s)
EVERY = 4.0  # a dwell starts every 4 s of stamp time
PERIOD = 30.0
STALE = "stale: the window or the geometry changed while it ran"


@pytest.fixture(scope="module")
def dwells(truth):
    """True encoder readings (60, 6) and tilts (60, 2) of 60 feasible poses."""
    position, rotation = sample_poses(truth, 60, np.random.default_rng(3))
    return encoder_readings(truth, position, rotation), tilts(rotation, errors_of(truth).gamma)


def _calibrator(**settings):
    values = {"window.min_poses": 10, "identification.period_s": PERIOD, **settings}
    return Calibrator(Settings(values).calibrator_config())


def _feed(cal, dwells, which, t0=T0, seed=1):
    """Samples of the dwells ``which`` (indices into ``dwells``), the k-th starting at
    ``t0 + EVERY * k``: 2 s at rest (20 Hz, both inclinometers a little later), then 2 s of
    silence. Returns the rest poses completed (each is completed by the next dwell's first
    sample; call ``flush`` for the last)."""
    rng, noise = np.random.default_rng(seed), Noise()
    readings, angles = dwells
    done = []
    for k, i in enumerate(which):
        start = t0 + EVERY * k
        for j in range(41):
            t = start + j / 20.0
            done += cal.add_lengths(t, readings[i] + rng.normal(0.0, noise.cable, 6))
            for s in range(2):
                done += cal.add_sample(s, t + 0.01 * (s + 1), angles[i][s] + rng.normal(0.0, noise.tilt))
    return done


def _calibrated(dwells, n=30, **settings):
    cal = _calibrator(**settings)
    _feed(cal, dwells, range(n))
    cal.flush()
    decision = cal.identify_now()
    assert decision is not None and decision.accepted, decision
    return cal


@pytest.fixture(scope="module")
def _calibrated_once(dwells):
    return _calibrated(dwells)


@pytest.fixture
def calibrated(_calibrated_once):
    """A calibrator after one accepted identification on 30 poses (a copy of its own)."""
    return copy.deepcopy(_calibrated_once)


def _keys(cal):
    return [e.pose.key for e in cal.window.entries]


# --- schedule ---------------------------------------------------------------------------
def test_nothing_is_due_before_enough_poses(dwells):
    cal = _calibrator()
    assert not cal.due() and cal.waiting_for() == "no data"
    poses = _feed(cal, dwells, range(9))  # 8 completed, the 9th waits for the next sample
    assert len(poses) == 8 and len(cal.window) == 8
    assert not cal.due() and not cal.due(ignore_period=True)
    assert cal.waiting_for() == "not enough poses: 8 of 10 in the window"
    poses = _feed(cal, dwells, range(9, 11), t0=T0 + 9 * EVERY)
    assert len(cal.window) == 10 and cal.due()  # the first identification is due at once


def test_identification_is_due_period_seconds_of_stamp_time_after_the_last(dwells, calibrated):
    cal = calibrated
    last = cal.now
    assert not cal.due() and cal.waiting_for() == "no new poses since the last identification"
    # New poses, but less than PERIOD seconds of stamp time later.
    start = last + 2.0
    _feed(cal, dwells, range(30, 37), t0=start)  # samples up to start + 26.05 + 2: six poses, enough to validate with
    assert cal.now - last < PERIOD
    assert not cal.due() and cal.waiting_for() == "waiting for the schedule"
    assert cal.due(ignore_period=True)
    # The cable stream goes on: due exactly once PERIOD seconds have passed.
    stamp = cal.now
    while stamp + 0.05 < last + PERIOD:
        stamp += 0.05
        cal.add_lengths(stamp, dwells[0][30])
    assert cal.now == stamp and not cal.due()
    cal.add_lengths(last + PERIOD, dwells[0][30])
    assert cal.now == last + PERIOD and cal.due()


def test_the_schedule_kept_between_changes_answers_as_asked_afresh(dwells):
    """due() keeps the window's readiness until a method changes it (O(1) at each cable
    length): after every sample and every step of the loop it answers as a calibrator that
    asks everything again."""
    cal = _calibrator()

    def check():
        assert_schedule_as_afresh(cal)

    class Checked:
        def add_lengths(self, *args):
            done = cal.add_lengths(*args)
            check()
            return done

        def add_sample(self, *args):
            done = cal.add_sample(*args)
            check()
            return done

    check()
    _feed(Checked(), dwells, range(30))
    cal.flush()
    check()
    assert cal.due() and cal.identify_now().accepted  # (as _calibrated)
    check()
    _feed(Checked(), dwells, range(30, 38), t0=cal.now + 2.0)
    job = cal.prepare()
    check()
    _feed(Checked(), dwells, range(38, 41), t0=cal.now + 2.0)  # two poses arrive while the job runs
    cal.apply(run_job(job))
    check()  # (installing marks the job's poses fitted: the two are new, too few to validate)
    state, window = cal.state, [e.pose for e in cal.window.entries]
    cal.reset()
    check()
    _feed(Checked(), dwells, range(41, 47), t0=cal.now + 2.0)
    cal.restore(state, window)
    check()
    _feed(Checked(), dwells, range(47, 55), t0=cal.now + 2.0)
    assert cal.due(ignore_period=True)


def test_time_going_backwards_restarts_the_schedule(dwells, calibrated):
    cal = calibrated
    assert cal.now > T0 + 29 * EVERY
    # A simulation restarted from an earlier time: its poses span other stamps, they enter.
    _feed(cal, dwells, range(30, 37), t0=T0 - 500.0)  # six new poses complete: enough to validate with
    assert cal.extractor.summary()["time_jump"] >= 1 and len(cal.window) >= 36
    assert cal.now < T0
    assert cal.due()  # no waiting for a stamp PERIOD after the last run, which lies in the future


def test_prepare_needs_half_the_minimum_of_poses(dwells):
    cal = _calibrator()
    _feed(cal, dwells, range(5))  # 4 poses: fewer than 10 // 2
    assert len(cal.window) == 4
    assert cal.prepare() is None and cal.identify_now() is None
    assert cal.state.status == "nominal" and cal.counters.identifications == 0
    _feed(cal, dwells, range(5, 7), t0=T0 + 5 * EVERY)
    assert len(cal.window) == 6
    job = cal.prepare()  # calibrate_now may run below the minimum (down to half of it)
    assert job is not None and len(job.poses) == 6 and job.stamp == cal.now


# --- identification ---------------------------------------------------------------------
def test_good_data_is_accepted_and_the_state_changes(dwells, truth, nominal):
    cal = _calibrator()
    _feed(cal, dwells, range(30))
    cal.flush()
    assert cal.state.status == "nominal" and np.all(np.isnan(cal.state.std))
    decision = cal.identify_now()
    assert decision.accepted and decision.reasons == ("all checks passed",)
    assert decision.holdout.count == 6 and decision.holdout.new < decision.holdout.current  # 20 % of 30
    state = cal.state
    # What is installed is the fit the held-out poses validated, refitted on all 30 (the
    # refit stays within the validated fit's uncertainty, so the validation covers it).
    assert state.status == "calibrated" and state.updates == 1 and state.poses_used == 30
    assert state.updated_at == cal.now
    free, fixed = cal.convention.free_indices, cal.convention.fixed_indices
    assert np.all(np.isfinite(state.std[free])) and np.all(state.std[free] > 0)
    assert np.all(state.std[fixed] == 0)
    error = (state.geometry.to_vector() - truth.to_vector())[free]
    assert np.max(np.abs(error / state.std[free])) < 4.5  # the truth within a few standard deviations
    assert np.max(np.abs(error)) < 0.1 * np.max(np.abs((nominal.to_vector() - truth.to_vector())[free]))
    assert 0.5 < state.chi2_dof < 1.5 and np.isfinite(state.condition_number)
    assert state.nominal_rms["cable"] > 10 * state.residual_rms["cable"]
    assert (cal.counters.identifications, cal.counters.accepted, cal.counters.rejected) == (1, 1, 0)
    assert cal.counters.last_decision is decision and cal.counters.last_summary == decision.summary
    # The window's poses now carry the fit's pose estimates.
    for entry in cal.window.entries:
        assert np.all(np.isfinite(entry.position)) and np.allclose(entry.rotation @ entry.rotation.T, np.eye(3))


def test_held_out_poses_are_only_poses_the_geometry_was_not_fitted_on(dwells, calibrated):
    cal = calibrated
    fitted = set(_keys(cal))
    assert cal.fitted == fitted  # the installed refit used every member
    # Nothing new: nothing to validate a new estimate with.
    job = cal.prepare()
    assert not job.unseen.any()
    decision = cal.apply(run_job(job))
    assert not decision.accepted and "nothing to validate" in decision.reasons[0] and cal.state.updates == 1
    # Six new poses: half of them, and only they, are held out (the other half goes into the
    # trial, so that the held-out poses judge what new poses did to the estimate).
    _feed(cal, dwells, range(30, 37), t0=cal.now + 2.0)
    job = cal.prepare()
    new = [p.key not in fitted for p in job.poses]
    assert sum(new) == 6 and job.unseen.tolist() == new
    outcome = run_job(job)
    assert outcome.decision.holdout.count == 3
    assert cal.apply(outcome).accepted and cal.state.updates == 2
    assert cal.fitted == {job.poses[i].key for i in outcome.train}


def test_the_outcome_sent_back_installs_what_the_whole_outcome_does(dwells, calibrated):
    # The node's identification process sends the outcome without its job and the fit's
    # measurement model (for_parent); with the job given back it installs the same state.
    _feed(calibrated, dwells, range(30, 37), t0=calibrated.now + 2.0)
    job = calibrated.prepare()
    outcome = run_job(job)
    sent = replace(for_parent(outcome), job=job)
    assert sent.job is job and sent.result.model is None and outcome.result.model is not None
    whole, slim = calibrated, copy.deepcopy(calibrated)
    assert whole.apply(outcome).accepted and slim.apply(sent).accepted
    for name, value in vars(whole.state).items():
        other = getattr(slim.state, name)
        assert np.array_equal(value, other, equal_nan=True) if isinstance(value, np.ndarray) else value == other, name
    for a, b in zip(whole.window.entries, slim.window.entries):
        assert np.array_equal(a.position, b.position) and np.array_equal(a.factor, b.factor)


def test_an_identification_waits_for_enough_poses_to_validate_with(dwells, calibrated):
    # Every pose fitted (a restore from the state file): nothing to validate with, so none is
    # due, and a forced one says why; each new pose is unseen, and at min_holdout it is due.
    cal = calibrated
    cal.restore(cal.state, [e.pose for e in cal.window.entries])
    assert not cal.due(ignore_period=True)
    decision = cal.apply(run_job(cal.prepare()))
    assert not decision.accepted and "nothing to validate" in decision.reasons[0]
    _feed(cal, dwells, range(30, 36), t0=cal.now + 2.0)  # five complete, the sixth still open
    assert not cal.due(ignore_period=True) and "to validate with: 5 of 6" in cal.waiting_for()
    cal.flush()
    assert cal.due(ignore_period=True)


def test_poses_count_as_fitted_by_their_span_not_by_object(dwells, calibrated):
    # Poses recreated with the same content (as a restart reads them back from the state
    # file, or as CPython recycles freed objects' ids) are the same poses: identity is the span.
    cal = calibrated
    for entry in cal.window.entries:
        entry.pose = replace(entry.pose)  # another object, the same dwell
    _feed(cal, dwells, range(30, 33), t0=cal.now + 2.0)
    job = cal.prepare()
    assert job.unseen.sum() == 2  # the two new poses only (the third is still open)
    assert all(u == (p.key not in cal.fitted) for u, p in zip(job.unseen, job.poses))


def test_poses_that_came_while_it_ran_keep_theirs(dwells, calibrated):
    cal = calibrated
    _feed(cal, dwells, range(30, 37), t0=cal.now + 2.0)
    job = cal.prepare()
    came = _feed(cal, dwells, range(37, 41), t0=cal.now + 2.0)  # while the job runs
    assert len(came) == 4
    before = {e.pose.key: e.position.copy() for e in cal.window.entries}
    outcome = run_job(job)
    decision = cal.apply(outcome)
    assert decision.accepted  # new poses do not make the result stale
    late = {p.key for p in came}
    row = {p.key: i for i, p in enumerate(job.poses)}
    assert len(cal.window) == len(job.poses) + 4
    for entry in cal.window.entries:
        if entry.pose.key in late:  # keeps the pose solved when it came
            np.testing.assert_array_equal(entry.position, before[entry.pose.key])
        else:  # takes the fit's pose and factor
            np.testing.assert_array_equal(entry.position, outcome.position[row[entry.pose.key]])
            np.testing.assert_array_equal(entry.factor, outcome.factors[row[entry.pose.key]])
    assert cal.fitted == {job.poses[i].key for i in outcome.train} and not late & cal.fitted
    assert cal.prepare().unseen.sum() == 4 + len(job.poses) - len(
        outcome.train
    )  # the late four (and any held out, if the trial was installed)


@pytest.mark.parametrize("change", ["reset", "restore", "geometry"])
def test_a_result_whose_window_or_geometry_changed_is_stale(dwells, calibrated, change):
    cal = calibrated
    _feed(cal, dwells, range(30, 37), t0=cal.now + 2.0)
    job = cal.prepare()
    if change == "reset":
        cal.reset()
    elif change == "restore":
        cal.restore(cal.state, [e.pose for e in cal.window.entries])
    else:  # another identification was accepted meanwhile
        assert cal.apply(run_job(cal.prepare())).accepted
    state, keys, report = cal.state, _keys(cal), dict(vars(cal.counters))
    outcome = run_job(job)
    assert outcome.decision.accepted  # on its own it would have been accepted
    decision = cal.apply(outcome)
    assert not decision.accepted and decision.reasons == (STALE,)
    assert cal.state is state and _keys(cal) == keys
    assert cal.counters.rejected == report["rejected"] + 1 and cal.counters.accepted == report["accepted"]
    assert cal.counters.last_summary.startswith("rejected: " + STALE)


def test_reset(dwells, calibrated):
    cal = calibrated
    generation = cal.generation
    cal.reset()
    assert cal.generation == generation + 1
    state = cal.state
    assert state.status == "nominal" and state.updates == 0 and state.geometry is cal.nominal
    assert np.all(np.isnan(state.std)) and np.isnan(state.chi2_dof)
    assert len(cal.window) == 0 and cal.fitted == set() and not cal.due() and cal.prepare() is None
    # The loop starts over: new poses, a new first identification.
    _feed(cal, dwells, range(30, 60), t0=cal.now + 2.0)
    assert cal.due() and cal.identify_now().accepted and cal.state.updates == 1


def test_restore(dwells, calibrated, tmp_path):
    # A restart: the state and window saved, read back (new objects), restored.
    source = calibrated
    settings = Settings({"window.min_poses": 10, "identification.period_s": PERIOD})
    save_state(tmp_path / "state.json", settings, source.state, [e.pose for e in source.window.entries])
    saved_state, saved_window = load_state(tmp_path / "state.json", settings)
    cal = _calibrator()
    cal.restore(saved_state, saved_window)
    assert cal.state.status == "restored"
    assert cal.state.geometry is saved_state.geometry and cal.state.updates == 1
    np.testing.assert_array_equal(cal.state.geometry.to_vector(), source.state.geometry.to_vector())
    np.testing.assert_array_equal(cal.state.std, source.state.std)
    assert _keys(cal) == [p.key for p in saved_window]  # the window refilled, in order
    assert cal.fitted == set(_keys(cal))  # the saved geometry came from them
    assert not cal.due()  # nothing new
    assert not cal.prepare().unseen.any()  # nothing to validate a new estimate with
    # New poses after the restart: they, and only they, validate a new estimate against the
    # restored geometry.
    _feed(cal, dwells, range(30, 37), t0=source.now + 10.0)
    assert cal.due()
    job = cal.prepare()
    assert job.unseen.sum() == 6
    decision = cal.apply(run_job(job))
    assert decision.holdout.count == 3 and np.isfinite(
        decision.holdout.new
    )  # half of them: the others go into the trial
    assert not any("nothing to validate" in r for r in decision.reasons)
    if decision.accepted:  # whether 3 noise-level poses prefer it is a coin toss
        assert cal.state.status == "calibrated" and cal.state.updates == 2
    else:
        assert decision.reasons[0].startswith("explains held-out poses worse") and cal.state.status == "restored"


def test_a_wild_cable_stamp_moves_neither_the_schedule_nor_the_ages(dwells):
    # A driver's clock glitch: the first length sample of a dwell (the one that completes the
    # previous rest pose) stamped 2^31 - 1 s.
    wild = float(2**31 - 1)

    class Glitching:
        """Passes samples to the calibrator, the ``at``-th length sample with a wild stamp."""

        def __init__(self, cal, at):
            self.cal, self.at, self.lengths = cal, at, 0

        def add_lengths(self, t, x):
            self.lengths += 1
            return self.cal.add_lengths(wild if self.lengths == self.at else t, x)

        def add_sample(self, s, t, a):
            return self.cal.add_sample(s, t, a)

    cal = _calibrator(**{"window.max_age_s": 3600.0})
    _feed(Glitching(cal, at=41 * 6 + 1), dwells, range(12))
    assert cal.now < T0 + 12 * EVERY  # never the wild stamp
    assert cal.counters.window.get("aged_out", 0) == 0 and len(cal.window) == 11
    assert cal.due() and cal.identify_now() is not None and not cal.due()
    # Three more dwells, less than PERIOD later, with another glitch: still not due (a wild
    # stamp followed by a normal one must not read as time going backwards).
    _feed(Glitching(cal, at=41 + 1), dwells, range(12, 15), t0=cal.now + 2.0)
    assert cal.extractor.summary().get("sample_stamp_outlier", 0) == 2
    assert len(cal.window) == 14 and not cal.due() and cal.waiting_for() == "waiting for the schedule"


def test_the_noise_the_residuals_imply_is_estimated_and_used(dwells):
    # Configured encoder noise 5x the truth (the samples carry Noise().cable): the dwells'
    # sigmas follow the configuration (it is their floor), the residuals do not.
    told = 5 * Noise().cable
    cal = _calibrated(dwells, **{"noise.cable": told})
    implied = cal.state.noise
    assert implied.shape == (3,) and np.all(np.isfinite(implied))
    assert 0.6 * Noise().cable < implied[0] < 1.6 * Noise().cable, implied
    # The covariance follows: the std are those of a fit with the right noise, not 5x larger.
    right = _calibrated(dwells)
    free = right.state.std[LENGTHS] > 0
    ratio = np.median(cal.state.std[LENGTHS][free] / right.state.std[LENGTHS][free])
    assert 0.6 < ratio < 1.6, ratio
    assert not cal.counters.last_decision.warnings  # less noise than told is no model error
