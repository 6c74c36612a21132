"""Dwell uncertainty from the data, and stamp glitches.

The streams are simulated here directly with numpy, independently of the estimator: white
noise, AR(1) noise of a known correlation (an inclinometer's internal filter), and counted
(quantized) encoder readings. Over many dwells the standard deviation the extractor reports
for a dwell mean must match the RMS of the dwell means' actual errors against the truth.
Units: metres, radians, seconds.
"""

import numpy as np
import pytest
from helpers import sensor_set, feed_extractor, n_tilts_of, sigma_tilts_of, tilts_of
from scipy.optimize import brentq
from scipy.signal import lfilter

from cable_calibration.online.dwell_noise import (
    PHI_MAX,
    _ar1_sum,
    _LagMoments,
    _moment_root,
    effective_count,
    quantization_floor,
)
from cable_calibration.online.rest_poses import RestPoseExtractor, RestSettings

RATE = 100.0  # Hz, every stream
DWELL, MOVE = 2.5, 0.6  # s: each dwell (1.9 s usable after settling and trimming) and each move
PERIOD = DWELL + MOVE
BASE = np.array([0.90, 0.91, 0.92, 0.93, 0.94, 0.95])
CABLE_SD, TILT_SD = 5e-6, 1.7e-5  # one sample's noise: m, rad
WILD_SECONDS = 2**31 - 1  # a driver's clock glitch: the seconds field


def _ar1(rng, n, sd, tau):
    """n samples of stationary AR(1) noise at RATE: marginal sd ``sd``, correlation time ``tau``
    (s; 0: white), ``x_k = phi x_(k-1) + sqrt(1 - phi^2) e_k`` with ``phi = exp(-1 / (RATE tau))``."""
    if tau == 0:
        return rng.normal(0.0, sd, n)
    phi = np.exp(-1.0 / (RATE * tau))
    x0 = rng.normal(0.0, sd)
    e = rng.normal(0.0, sd * np.sqrt(1 - phi**2), n)
    return lfilter([1.0], [1.0, -phi], e, zi=[phi * x0])[0]


def _recording(rng, n_dwells, tilt_tau=0.0, resolution=0.0):
    """Dwells at random lengths and tilts with moves between them. Returns the true lengths
    (n_dwells, 6) and tilts (n_dwells, 2) of the dwells and the samples as events (stamp,
    stream, value) in arrival order; stream "l" (six lengths) or 0, 1 (inclinometers)."""
    lengths = BASE + rng.uniform(-0.02, 0.02, (n_dwells, 6))  # a random place within a count
    tilts = rng.uniform(-0.2, 0.2, (n_dwells, 2))
    n = int(n_dwells * PERIOD * RATE)
    events = []
    t = np.arange(n) / RATE
    seg = np.minimum((t // PERIOD).astype(int), n_dwells - 1)
    rest = t - seg * PERIOD >= MOVE
    q = np.where(rest[:, None], lengths[seg], BASE + 0.05 * np.sin(t)[:, None]) + rng.normal(0.0, CABLE_SD, (n, 6))
    if resolution > 0:
        q = resolution * np.round(q / resolution)  # the encoder counts
    events += [(float(ti), "l", qi) for ti, qi in zip(t, q)]
    for k in range(2):
        tk = t + (0.3 + 0.2 * k) / RATE
        a = np.where(rest, tilts[seg, k], 0.1 * np.sin(tk)) + _ar1(rng, n, TILT_SD, tilt_tau)
        events += [(float(ti), k, float(ai)) for ti, ai in zip(tk, a)]
    events.sort(key=lambda e: e[0])
    return lengths, tilts, events


def _run(events, sensors):
    return feed_extractor(RestPoseExtractor(RestSettings(), sensors), events)


def _errors(poses, lengths, tilts):
    """Actual errors and reported sigmas of the dwell means: cables (m) and tilts (rad)."""
    seg = np.array([int(0.5 * (p.start + p.end) // PERIOD) for p in poses])
    assert len(set(seg)) == len(seg) == len(lengths)  # every dwell found, once
    err_l = np.array([p.readings for p in poses]) - lengths[seg]
    err_t = np.array([tilts_of(p) for p in poses]) - tilts[seg]
    return err_l, np.array([p.sigma_readings for p in poses]), err_t, np.array([sigma_tilts_of(p) for p in poses])


def _ratio(err, sigma, skip=3):
    """RMS of the actual errors over the RMS of the reported sigmas, and the RMS of the
    errors in sigmas after the first ``skip`` dwells (the pools still filling)."""
    return float(np.sqrt(np.mean(err**2) / np.mean(sigma**2))), float(
        np.sqrt(np.mean((err[skip:] / sigma[skip:]) ** 2))
    )


CASES = {  # name: (tilt correlation time s, encoder count m, dwells, seed)
    "white": (0.0, 0.0, 80, 1),
    "tau 0.1 s, count 5 um": (0.1, 5e-6, 80, 2),
    "tau 0.3 s, count 20 um": (0.3, 20e-6, 80, 3),
    "tau 1 s, count 50 um": (1.0, 50e-6, 80, 4),
}


@pytest.fixture(scope="module")
def runs():
    out = {}
    for name, (tau, res, n, seed) in CASES.items():
        lengths, tilts, events = _recording(np.random.default_rng(seed), n, tilt_tau=tau, resolution=res)
        settings = sensor_set(cable_noise=CABLE_SD, tilt_noise=TILT_SD, cable_resolution=res)
        poses, counts = _run(events, settings)
        out[name] = (lengths, tilts, events, poses, counts)
    return out


@pytest.mark.parametrize("name", list(CASES))
def test_reported_sigma_matches_the_actual_error_of_dwell_means(runs, name):
    lengths, tilts, _, poses, counts = runs[name]
    assert counts["dwells_kept"] == len(lengths)
    err_l, sig_l, err_t, sig_t = _errors(poses, lengths, tilts)
    cable, tilt = _ratio(err_l, sig_l), _ratio(err_t, sig_t)
    # Figures (seeds above), RMS error / RMS sigma, cables / tilts: white 1.01 / 0.90;
    # count 5 um 1.01, tau 0.1 s 0.92; count 20 um 0.99, tau 0.3 s 0.85; count 50 um 0.92,
    # tau 1 s 0.89. Over seeds 10-17 all lay within 0.82-1.21. sigma / sqrt(n) would give
    # 1.07 / 4.1, 4.1 / 6.5 and 27 / 10.6 in the three correlated or counted cases.
    assert 0.75 < cable[0] < 1.3 and 0.75 < tilt[0] < 1.3, (cable, tilt)
    assert 0.75 < cable[1] < 1.3 and 0.75 < tilt[1] < 1.3, (cable, tilt)


@pytest.mark.parametrize("tau", [0.1, 0.3, 1.0])
def test_white_sigmas_would_understate_correlated_noise(runs, tau):
    """The case the change is for: sigma / sqrt(n) is far too small for AR(1) noise."""
    name = next(k for k, v in CASES.items() if v[0] == tau)
    lengths, tilts, _, poses, _ = runs[name]
    _, _, err_t, _ = _errors(poses, lengths, tilts)
    white = TILT_SD / np.sqrt(np.array([n_tilts_of(p) for p in poses]))
    phi, n = np.exp(-1.0 / (RATE * tau)), 187
    lags = np.abs(np.subtract.outer(np.arange(n), np.arange(n)))
    expected = np.sqrt(np.sum(phi**lags) / n)  # sd of a mean of n AR(1) samples over sd / sqrt(n)
    assert _ratio(err_t, white)[0] > 0.7 * expected > 2.0
    # The extractor's count of independent samples is that sum's.
    assert effective_count(phi, n) == pytest.approx(n**2 / np.sum(phi**lags), rel=1e-9)


def test_white_noise_sigmas_stay_what_they_were(runs):
    """``max(noise, spread) / sqrt(n)`` per stream, computed here from the samples in each
    pose's span, is what the extractor reported before: white noise keeps it (the pooled
    correlation estimate stays near 0). Streams of a dwell that lost a sample as an outlier
    are left out (NaN)."""
    _, _, events, poses, _ = runs["white"]
    stamps = np.array([e[0] for e in events])
    kinds = np.array([-1 if e[1] == "l" else e[1] for e in events])
    ratios = []
    for p in poses:
        span = (stamps >= p.start) & (stamps <= p.end)
        q = np.array([events[i][2] for i in np.flatnonzero(span & (kinds == -1))])
        before = [
            max(CABLE_SD, s) / np.sqrt(len(q)) if len(q) == p.n_lengths else np.nan for s in q.std(axis=0, ddof=1)
        ]
        for k in range(2):
            a = np.array([events[i][2] for i in np.flatnonzero(span & (kinds == k))])
            before.append(max(TILT_SD, a.std(ddof=1)) / np.sqrt(len(a)) if len(a) == n_tilts_of(p)[k] else np.nan)
        ratios.append(np.r_[p.sigma_readings, sigma_tilts_of(p)] / before)
    ratios = np.array(ratios)
    assert np.isnan(ratios).sum() < 5
    ratios = np.where(np.isnan(ratios), 1.0, ratios)
    assert np.all(ratios >= 1 - 1e-9)  # never smaller: phi is kept >= 0
    assert np.median(ratios) < 1.01 and np.percentile(ratios[3:], 95) < 1.05 and ratios[3:].max() < 1.1


@pytest.mark.parametrize(
    "res, sd", [(20e-6, 5e-6), (5e-6, 5e-6), (50e-6, 5e-6), (20e-6, 1e-6), (20e-6, 0.0), (20e-6, 12e-6)]
)
def test_quantization_floor_is_the_rms_bias_of_a_long_average(res, sd):
    """The deterministic error of the mean of many counted readings, averaged over the
    position within a count, against the closed form."""
    rng = np.random.default_rng(11)
    x = rng.uniform(0.0, res, 4000)  # true positions within a count
    q = res * np.round((x[:, None] + rng.normal(0.0, sd, (4000, 1000))) / res)
    bias = q.mean(axis=1) - x
    random = q.var(axis=1, ddof=1).mean() / q.shape[1]  # what is left of the noise in a 1000-mean
    measured = np.sqrt(max(np.mean(bias**2) - random, 0.0))
    assert quantization_floor(res, sd) == pytest.approx(measured, rel=0.05, abs=0.02 * res / np.sqrt(12))
    assert quantization_floor(res, 0.0) == pytest.approx(res / np.sqrt(12), rel=1e-12)
    assert quantization_floor(0.0, sd) == 0.0


def test_quantization_floor_figures():
    assert quantization_floor(20e-6, 5e-6) == pytest.approx(1.31e-6, abs=0.01e-6)  # reality.md measured 1.4 um
    assert quantization_floor(5e-6, 5e-6) < 1e-12  # noise as large as the count dithers it away
    # Continuous across the two ways it is computed (small and large noise against the count).
    a = 0.5 / (2 * np.pi)
    assert quantization_floor(1.0, a * (1 - 1e-9)) == pytest.approx(quantization_floor(1.0, a * (1 + 1e-9)), rel=1e-8)


# --- stamp glitches --------------------------------------------------------------------
def _glitch(events, rng, fraction=0.01):
    """1 % of each stream's messages with a wild stamp: forward (seconds field 2^31 - 1, the
    nanoseconds kept), backward to the epoch (seconds field 0) or 7.3 s into the past.
    Returns the events with glitches, the events without those messages and how many."""
    wild = (rng.random(len(events)) < fraction) & (
        np.array([e[0] for e in events]) > 1.0
    )  # (seconds field 0 is no glitch before 1 s)
    kind = rng.integers(0, 3, len(events))
    out = []
    for (t, k, v), w, how in zip(events, wild, kind):
        if w:
            frac = t - np.floor(t)
            t = (WILD_SECONDS + frac, frac, t - 7.3)[how]
        out.append((t, k, v))
    return out, [e for e, w in zip(events, wild) if not w], int(wild.sum())


def _same(a, b):
    assert len(a) == len(b)
    for p, q in zip(a, b):
        assert (p.start, p.end, p.n_lengths, n_tilts_of(p)) == (q.start, q.end, q.n_lengths, n_tilts_of(q))
        for f in ("values", "sigmas"):  # readings, tilts and their standard deviations
            np.testing.assert_array_equal(getattr(p, f), getattr(q, f))


def test_wild_stamps_are_dropped_as_samples_not_taken_as_time_jumps(runs):
    settings = sensor_set(cable_noise=CABLE_SD, tilt_noise=TILT_SD)
    events = runs["white"][2]
    events = events[: int(30 * PERIOD * RATE * 3)]  # 30 dwells
    clean, clean_counts = _run(events, settings)
    wild, dropped, n_wild = _glitch(events, np.random.default_rng(5))
    assert n_wild > 200  # about 90 per stream
    poses, counts = _run(wild, settings)
    assert counts["sample_stamp_outlier"] == n_wild
    assert "time_jump" not in counts and "sample_duplicate_stamp" not in counts
    assert counts["dwells_found"] == counts["dwells_kept"] == clean_counts["dwells_kept"] == len(clean) == len(poses)
    # The same dwells as the clean stream (one may start a sample or two off: a sample less
    # in a move shifts where the detector, which takes motion from three samples off the
    # run's mean, sees the motion stop; the clean stream less those messages does the same) ...
    spans, clean_spans = np.array([(p.start, p.end) for p in poses]), np.array([(p.start, p.end) for p in clean])
    np.testing.assert_allclose(spans, clean_spans, rtol=0, atol=3.01 / RATE)
    # ... and exactly what the clean stream less those messages gives.
    _same(poses, _run(dropped, settings)[0])


@pytest.mark.parametrize("stream", ["l", 0, 1])
@pytest.mark.parametrize("stamp", [WILD_SECONDS + 0.5, 0.5, -3.0, 2.3])
def test_a_lone_wild_stamp_of_each_stream(runs, stream, stamp):
    settings = sensor_set(cable_noise=CABLE_SD, tilt_noise=TILT_SD)
    events = runs["white"][2][: int(6 * PERIOD * RATE * 3)]  # 6 dwells
    at = next(i for i, e in enumerate(events) if e[1] == stream and e[0] > 2 * PERIOD + 1.7)  # mid-dwell
    glitched = events[:at] + [(stamp, events[at][1], events[at][2])] + events[at + 1 :]
    poses, counts = _run(glitched, settings)
    assert counts["sample_stamp_outlier"] == 1 and "time_jump" not in counts
    _same(poses, _run(events[:at] + events[at + 1 :], settings)[0])


def test_the_first_sample_of_a_stream_may_be_the_glitch(runs):
    settings = sensor_set(cable_noise=CABLE_SD, tilt_noise=TILT_SD)
    events = runs["white"][2][: int(4 * PERIOD * RATE * 3)]
    first = next(i for i, e in enumerate(events) if e[1] == 0)
    glitched = [(WILD_SECONDS + 0.1, 0, events[first][2])] + events[:first] + events[first + 1 :]
    poses, counts = _run(glitched, settings)
    assert counts["sample_stamp_outlier"] == 1 and "time_jump" not in counts and len(poses) == 4


def test_a_confirmed_jump_backwards_is_still_a_time_jump(runs):
    """A bag played in a loop: every stream goes back, and its next samples continue from
    there. Both passes give their dwells; wild stamps in both are still dropped."""
    settings = sensor_set(cable_noise=CABLE_SD, tilt_noise=TILT_SD)
    once = runs["white"][2][: int(5 * PERIOD * RATE * 3)]
    first, _ = _run(once, settings)
    poses, counts = _run(once + once, settings)
    assert counts["time_jump"] == 3 and "sample_stamp_outlier" not in counts  # one per stream
    assert len(poses) == 2 * len(first) == 10
    for a, b in zip(poses[:5], poses[5:]):
        assert (a.start, a.end) == (b.start, b.end)
        np.testing.assert_array_equal(a.readings, b.readings)
    wild, _, n_wild = _glitch(once + once, np.random.default_rng(9))
    poses, counts = _run(wild, settings)
    assert counts["time_jump"] == 3 and counts["sample_stamp_outlier"] == n_wild and len(poses) == 10


def test_a_confirmed_jump_of_the_cable_stream_alone_keeps_the_tilts(runs):
    """The cable stream alone goes back 0.3 s and continues from there for a few samples
    (then a pause forwards back to its time): one time jump, and the dwell keeps the tilts.
    A lone sample from the past is a stamp outlier instead."""
    settings = sensor_set(cable_noise=CABLE_SD, tilt_noise=TILT_SD)
    events = runs["white"][2][: int(2 * PERIOD * RATE * 3)]
    at = next(i for i, e in enumerate(events) if e[1] == "l" and e[0] > 0.5)
    past = [(0.2 + i / RATE, "l", events[at][2]) for i in range(4)]
    poses, counts = _run(events[:at] + past + events[at:], settings)
    assert counts["time_jump"] == 1 and "sample_stamp_outlier" not in counts
    assert len(poses) == 2 and min(min(n_tilts_of(p)) for p in poses) > 150
    poses, counts = _run(events[:at] + past[:1] + events[at:], settings)
    assert counts["sample_stamp_outlier"] == 1 and "time_jump" not in counts and len(poses) == 2


def test_counts_not_configured_are_no_outliers():
    # A 50 um encoder whose count nobody configured: at rest it reads one or two counts, the
    # MAD of a dwell is 0, and without the counts the readings show, the neighbouring count
    # would be dropped as an outlier and the dwell rejected.
    lengths, tilts, events = _recording(np.random.default_rng(6), 20, resolution=50e-6)
    poses, counts = _run(events, sensor_set(cable_noise=CABLE_SD, tilt_noise=TILT_SD))
    assert len(poses) == 20 and counts.get("rejected_too_many_outliers", 0) == 0, counts
    err_l, sig_l, _, _ = _errors(poses, lengths, tilts)
    assert np.sqrt(np.mean(err_l**2)) < 50e-6 / np.sqrt(12) * 1.5  # the means are a count's rounding off, not more


@pytest.mark.parametrize("phi", [0.0, 1e-9, 0.3, 0.7, 0.95, PHI_MAX])
def test_lag_moments_on_floats_are_the_array_formula_to_the_last_bit(phi):
    """:class:`_LagMoments` reckons size by size on plain floats: the very numbers of the
    formula on arrays (``A = n - n v``, ``B = (n - 1) phi - (n + 1) v + 2 c``), at the
    bracket's ends and inside it."""
    n = np.array([2.0, 3.0, 57.0, 118.0, 119.0, 131.0, 4999.0])
    v = _ar1_sum(phi, n) / n**2
    c = 1.0 / n if phi == 0.0 else (1 - phi**n) / ((1 - phi) * n)
    moments = _LagMoments(n)
    for _ in range(2):  # asked again: the same numbers
        a, b, _, _ = np.array(moments.terms(phi)).T  # (A, B, and their slopes, per size)
        assert np.array_equal(a, n - n * v) and np.array_equal(b, (n - 1) * phi - (n + 1) * v + 2 * c)


SIZES = {122: [3.0, 3.0], 124: [3.0, 2.5], 121: [5.0, 4.9], 123: [2.0, 2.0], 57: [1.0, 1.0]}  # n -> [dwells, shares]


def _ratio_at(moments, weights, phi):
    sum_a, sum_b, _, _ = moments.sums(phi, weights)
    return sum_b / sum_a


@pytest.mark.parametrize("phi", [0.0, 1e-6, 0.3, 0.9, 0.998])
def test_lag_moment_sums_slope_is_the_ratio_s_derivative(phi):
    """The slopes :meth:`_LagMoments.sums` gives the root search: central differences agree."""
    moments, weights = _LagMoments(np.fromiter(SIZES, float)), list(SIZES.values())
    sum_a, sum_b, slope_a, slope_b = moments.sums(phi, weights)
    h = 1e-4 * (1 - phi)  # (near PHI_MAX the ratio keeps some 13 digits: not too small a step)
    lo, hi = max(phi - h, 0.0), phi + h
    numeric = (_ratio_at(moments, weights, hi) - _ratio_at(moments, weights, lo)) / (hi - lo)
    assert (slope_b * sum_a - sum_b * slope_a) / sum_a**2 == pytest.approx(numeric, rel=1e-6)


@pytest.mark.parametrize("start", [0.0, 0.5, PHI_MAX])
@pytest.mark.parametrize("truth", [1e-9, 1e-6, 0.004, 0.3, 0.8, 0.99, 0.998, 0.9989])
def test_moment_root_is_the_converged_bracketed_root(truth, start):
    """The pooled correlation's Newton search lands on the root a converged Brent search finds
    (1e-9 relative or better), from any start: the previous root, an end of the bracket."""
    moments, weights = _LagMoments(np.fromiter(SIZES, float)), list(SIZES.values())
    ratio = _ratio_at(moments, weights, truth)
    found = _moment_root(moments, weights, ratio, start)
    gap = lambda phi: _ratio_at(moments, weights, phi) - ratio  # noqa: E731
    reference = brentq(gap, 0.0, PHI_MAX, xtol=1e-16, rtol=8.9e-16, maxiter=500)
    assert found == pytest.approx(reference, rel=1e-9, abs=0.0)
    assert found == pytest.approx(truth, rel=1e-9, abs=1e-17)  # (the ratio at truth keeps about 1e-18 of phi)


@pytest.mark.parametrize("start", [0.0, 0.5, PHI_MAX])
def test_moment_root_without_a_root_is_the_bracket_s_end(start):
    """White-looking pools (the ratio below ``R(0)``) give 0 exactly, pools more correlated
    than ``PHI_MAX`` allows give ``PHI_MAX``, from any start."""
    moments, weights = _LagMoments(np.fromiter(SIZES, float)), list(SIZES.values())
    at_zero, at_most = _ratio_at(moments, weights, 0.0), _ratio_at(moments, weights, PHI_MAX)
    for ratio in (at_zero - 1e-12, -0.5):
        assert _moment_root(moments, weights, ratio, start) == 0.0
    for ratio in (at_most + 1e-12, 1.0):
        assert _moment_root(moments, weights, ratio, start) == PHI_MAX
    # The ratio at an end itself: the end, or a Newton step's convergence beside it.
    assert _moment_root(moments, weights, at_zero, start) == pytest.approx(0.0, abs=1e-15)
    assert _moment_root(moments, weights, at_most, start) == pytest.approx(PHI_MAX, rel=1e-12)
