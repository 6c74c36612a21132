import numpy as np
import pytest
from helpers import sensor_set, feed_extractor, n_tilts_of, sigma_tilts_of, tilts_of

from cable_calibration.online.rest_arrays import PRUNE_ABOVE
from cable_calibration.online.rest_poses import RestPoseExtractor, RestSettings, observations_of

SETTINGS = RestSettings()
SENSORS = sensor_set(cable_noise=1e-5, tilt_noise=2e-5)
BASE = np.array([0.90, 0.91, 0.92, 0.93, 0.94, 0.95])


def _stream(segments, rng, rate=100.0, tilt_rate=80.0, silent=(), swing=0.0, decay=0.1, spikes=()):
    """segments: (duration, lengths or None for motion, tilts). Returns sorted events."""
    events, t = [], 0.0
    for duration, lengths, tilts in segments:
        n = int(duration * rate)
        for i in range(n):
            ts = t + i / rate
            if lengths is None:
                q = BASE + 0.05 * np.sin(ts)  # moving
            else:
                q = lengths + rng.normal(0, 1e-5, 6)
            events.append((ts, "l", q))
        for k in range(2):
            if k in silent:
                continue
            m = int(duration * tilt_rate)
            for i in range(m):
                ts = t + (i + 0.3 + 0.2 * k) / tilt_rate
                since = i / tilt_rate
                a = (tilts[k] if tilts is not None else 0.1 * np.sin(ts)) + rng.normal(0, 2e-5)
                a += swing * np.exp(-since / decay) * np.cos(12 * since)
                events.append((ts, k, a))
        t += duration
    for ts, kind, value in spikes:
        events.append((ts, kind, value))
    events.sort(key=lambda e: e[0])
    return events


def _run(events, sensors=SENSORS):
    return feed_extractor(RestPoseExtractor(SETTINGS, sensors), events)


def test_dwells_are_found_and_averaged(rng):
    tilts = [(0.1, -0.2), (0.05, 0.15), (-0.1, 0.02)]
    segs = []
    for i, tt in enumerate(tilts):
        segs += [(1.0, None, None), (2.5, BASE + 0.01 * i, tt)]
    poses, counts = _run(_stream(segs, rng))
    assert counts["dwells_found"] == 3 and counts["dwells_kept"] == 3
    for i, (pose, tt) in enumerate(zip(poses, tilts)):
        assert np.allclose(pose.readings, BASE + 0.01 * i, atol=5e-6)
        assert np.allclose(tilts_of(pose), tt, atol=2e-5)
        assert pose.n_lengths > 150 and min(n_tilts_of(pose)) > 100
        # standard deviation of a mean of n samples
        assert np.allclose(pose.sigma_readings, 1e-5 / np.sqrt(pose.n_lengths), rtol=0.3)
        assert np.allclose(sigma_tilts_of(pose), 2e-5 / np.sqrt(n_tilts_of(pose)), rtol=0.3)
        # The span averaged: the dwell less its settling and trimming.
        # (The run may start a sample or two late, where the motion's last samples end it.)
        assert pose.start == pytest.approx(3.5 * i + 1.0 + SETTINGS.settle_time, abs=0.035)
        assert pose.end == pytest.approx(3.5 * (i + 1) - 0.01 - SETTINGS.trim_time, abs=0.011)
    obs = observations_of(poses)
    assert obs.readings.shape == (3, 6) and tilts_of(obs).shape == (3, 2)


def test_settling_swing_is_dropped(rng):
    segs = [(1.0, None, None), (3.0, BASE, (0.1, 0.2))]
    poses, _ = _run(_stream(segs, rng, swing=2e-3))
    assert len(poses) == 1 and np.allclose(tilts_of(poses[0]), (0.1, 0.2), atol=2e-5)


def test_a_platform_that_keeps_swinging_is_not_at_rest(rng):
    segs = [(1.0, None, None), (3.0, BASE, (0.1, 0.2))]
    poses, counts = _run(_stream(segs, rng, swing=2e-3, decay=100.0))
    assert poses == [] and counts["rejected_tilt_unsteady"] == 1


def test_spikes_are_dropped_not_breaking_the_dwell(rng):
    spikes = [(1.5005, "l", BASE + 1e-3), (2.0005, 0, 0.5), (2.2005, 1, -0.5)]
    segs = [(1.0, None, None), (2.5, BASE, (0.1, 0.2))]
    poses, counts = _run(_stream(segs, rng, spikes=spikes))
    assert len(poses) == 1 and counts["sample_outlier"] == 1
    assert np.allclose(poses[0].readings, BASE, atol=5e-6)
    assert np.allclose(tilts_of(poses[0]), (0.1, 0.2), atol=2e-5)


def test_silent_inclinometer_rejects_the_dwell(rng):
    segs = [(1.0, None, None), (2.5, BASE, (0.1, 0.2))]
    poses, counts = _run(_stream(segs, rng, silent=(1,)))
    assert poses == [] and counts["rejected_inclinometer_2_silent"] == 1


def test_short_stop_is_rejected(rng):
    segs = [(1.0, None, None), (1.2, BASE, (0.1, 0.2)), (1.0, None, None)]
    poses, counts = _run(_stream(segs, rng))
    assert poses == [] and counts["rejected_too_short"] == 1


def test_time_going_backwards_and_repeated_stamps(rng):
    segs = [(1.0, None, None), (2.5, BASE, (0.1, 0.2))]
    once = _stream(segs, rng)
    # A bag played in a loop: the same stamps again, and a repeated sample.
    events = once + [(once[-1][0], "l", once[-1][2])] if once[-1][1] == "l" else once + [once[-1]]
    events = events + once
    poses, counts = _run(events)
    assert counts["time_jump"] >= 1 and counts["sample_duplicate_stamp"] >= 1
    assert len(poses) == 2 and np.array_equal(poses[0].readings, poses[1].readings)


def test_gap_in_the_cable_stream_ends_the_dwell(rng):
    segs = [(1.0, None, None), (2.5, BASE, (0.1, 0.2))]
    events = [e for e in _stream(segs, rng) if not (e[1] == "l" and 2.0 < e[0] < 2.6)]
    poses, counts = _run(events)
    # Before the gap 1.0 s of dwell (too short after settling), after it 0.9 s: none kept.
    assert poses == [] and counts["dwells_found"] == 2 and counts["rejected_too_short"] == 2
    # Without the gap, the same samples are one dwell.
    poses, counts = _run(_stream(segs, np.random.default_rng(1)))
    assert len(poses) == 1 and counts["dwells_found"] == 1


@pytest.mark.parametrize("latency", [0.0, 0.3])
def test_late_tilt_samples_are_waited_for(rng, latency):
    segs = [(1.0, None, None), (2.5, BASE, (0.1, 0.2)), (1.0, None, None)]
    events = [(t + latency, k, v) if k != "l" else (t, k, v) for t, k, v in _stream(segs, rng)]
    events.sort(key=lambda e: e[0])
    poses, _ = _run(events)
    assert len(poses) == 1 and min(n_tilts_of(poses[0])) > 100


def test_a_jump_of_the_cable_stream_alone_keeps_the_tilts(rng):
    segs = [(1.0, None, None), (2.5, BASE, (0.1, 0.2)), (1.0, None, None)]
    events = _stream(segs, rng)
    first_length = next(i for i, e in enumerate(events) if e[1] == "l" and e[0] > 0.5)
    events.insert(first_length, (0.2, "l", BASE))  # one cable sample from the past
    poses, counts = _run(events)
    # A lone sample out of line is a glitch, not a jump (a confirmed cable-only jump is in
    # test_dwell_noise): it is dropped and counted, and the dwell and its tilts stand.
    assert counts["sample_stamp_outlier"] == 1 and counts.get("time_jump", 0) == 0 and len(poses) == 1


def test_too_many_tilt_outliers_reject_the_dwell(rng):
    segs = [(1.0, None, None), (2.5, BASE, (0.1, 0.2)), (1.0, None, None)]
    # 60 spikes of inclinometer 1 among its ~150 samples of the usable span: more than 20 %.
    spikes = [(1.6 + 0.03 * i + 0.001, 0, 0.5) for i in range(60)]
    poses, counts = _run(_stream(segs, rng, spikes=spikes))
    assert poses == [] and counts["rejected_too_many_outliers"] == 1
    # A few are dropped and the dwell kept.
    poses, counts = _run(_stream(segs, np.random.default_rng(2), spikes=spikes[:10]))
    assert len(poses) == 1 and np.allclose(tilts_of(poses[0]), (0.1, 0.2), atol=2e-5)
    assert n_tilts_of(poses[0])[0] == n_tilts_of(poses[0])[1]  # exactly the spikes were dropped


def test_a_dwell_whose_kept_samples_end_before_its_span_is_too_short(rng):
    """Beyond ``max_samples`` a run's samples are not kept: with fewer than its settling time
    holds, none is left in the span averaged, and the dwell is rejected (not averaged empty)."""
    segs = [(1.0, None, None), (2.5, BASE, (0.1, 0.2)), (1.0, None, None)]
    events = _stream(segs, rng)
    poses, counts = feed_extractor(RestPoseExtractor(RestSettings(max_samples=20), SENSORS), events)
    assert poses == [] and counts["dwells_found"] == 1 and counts["rejected_too_short"] == 1
    kept, _ = feed_extractor(RestPoseExtractor(RestSettings(max_samples=200), SENSORS), events)
    assert len(kept) == 1  # the same dwell with its samples kept: the control


class _PrunedAtEverySample(RestPoseExtractor):
    """The extractor as it pruned before: at every sample once a buffer holds PRUNE_ABOVE."""

    def _prune(self):
        super()._prune()
        self._prune_above = PRUNE_ABOVE


def test_long_dwells_are_pruned_seldom_with_the_same_poses(rng):
    # Dwells of 8 s at 80 Hz: each buffer holds some 640 samples of the open run, more than
    # PRUNE_ABOVE, which a prune cannot drop.
    segs = [(1.0, None, None), (8.0, BASE, (0.1, -0.2)), (1.0, None, None), (8.0, BASE + 0.01, (0.05, 0.15))]
    segs += [(1.0, None, None)]
    events = _stream(segs, rng)
    extractor, every = RestPoseExtractor(SETTINGS, SENSORS), _PrunedAtEverySample(SETTINGS, SENSORS)
    prunes = {}
    for x in (extractor, every):
        prune, prunes[x] = x._prune, 0

        def counted(prune=prune, x=x):
            prunes[x] += 1
            prune()

        x._prune = counted
    poses, counts = feed_extractor(extractor, events)
    before, counts_before = feed_extractor(every, events)
    assert counts == counts_before and counts["dwells_kept"] == 2
    for pose, old in zip(poses, before, strict=True):
        assert pose.key == old.key and np.array_equal(pose.values, old.values)
        assert np.array_equal(pose.sigmas, old.sigmas) and np.array_equal(pose.counts, old.counts)
    assert prunes[every] > 1000 and prunes[extractor] < 20
    # A buffer holds at most a dwell's samples (8 s at 80 Hz) and PRUNE_ABOVE more.
    assert max(map(len, extractor._samples)) <= 8 * 80 + PRUNE_ABOVE
