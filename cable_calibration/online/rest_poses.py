"""Rest-pose extraction: dwells found in the raw sensor streams and averaged into poses.

Inclinometers read tilt only at rest (motion adds acceleration to what they measure), so the
calibration uses dwells: spans where every cable length holds still. Streams arrive sample
by sample, unsynchronized and at their own rates; everything is driven by the samples'
stamps (seconds), never by a clock, so a replay gives the same poses as the live run.

A run of cable-length samples lasts while every cable stays within ``length_tolerance`` of
the run's mean (a lone sample off it is a spike and is dropped; three in a row are motion). When it ends (the lengths move, the stream pauses longer than ``max_gap``, or
time jumps backwards) it is judged: its first ``settle_time`` (the platform still swinging)
and last ``trim_time`` (motion starting) are dropped, and what is left must last
``min_duration``. It is then finished once the tilt streams have passed its end (or after
``max_latency`` of stream time): each channel is cleaned of outliers by median and MAD, the
tilts must be steady (robust spread under ``max_tilt_spread``) and both inclinometers must
have spoken, and the kept samples are averaged.

Standard deviation of a dwell mean, per stream (each cable, each inclinometer). Sensor noise
is not white: inclinometers filter internally (AR(1)-like, correlation time 0.1-1 s), and an
encoder at rest reads the same count. For an AR(1) noise of lag-1 correlation ``phi`` and
marginal variance ``g0``, the mean of ``n`` consecutive samples has variance ``g0 T / n^2``
with ``T = sum_ij phi^|i-j| = n (1 + phi) / (1 - phi) - 2 phi (1 - phi^n) / (1 - phi)^2``:
the ``n`` samples are worth ``n_eff = n^2 / T`` independent ones (about
``n (1 - phi) / (1 + phi)`` for long dwells, ``n`` for white noise). A dwell of 100-200 samples
tells little about ``phi`` when it is near 1, but a sensor's correlation is the same in every
dwell, so each stream pools the lag-0 and lag-1 sums of its samples less their dwell mean
(over kept, consecutive, evenly spaced samples) and ``phi`` is estimated from the pool,
current dwell included. The mean removal biases the lag-1 ratio low (about
``(1 + 3 phi) / n``, far more when ``n (1 - phi)`` is small); the estimate removes that bias
exactly by the method of moments: ``phi`` is the value at which the expected pooled sums,
``E[S0] = g0 sum_d A(phi, n_d)`` and ``E[S1] = g0 sum_d B(phi, n_d)``
(:func:`_lag_moments`), have the observed ratio. ``phi`` is kept in ``[0, PHI_MAX]`` and is 0
(white) while fewer than ``MIN_POOLED_PAIRS`` pairs are pooled. The dwell mean's standard
deviation is then ``max(noise, spread) / sqrt(n_eff)`` with the dwell's own spread (``n - 1``
degrees of freedom, as before); for white noise nothing changes (``n_eff = n``). For
correlated noise the spread reads low (the dwell's mean takes up part of the noise: by
``A(phi, n) / (n - 1)`` in variance), so ``noise`` must be one sample's standard deviation,
the marginal one: correcting the spread by ``A`` is unstable, ``A -> 0`` as ``phi -> 1``,
where ``n_eff -> 1`` is not.

Quantization (``cable_resolution`` > 0): the dwell mean of counted readings keeps a
deterministic rounding error of RMS :func:`quantization_floor` over the unknown position
within a count (``res / sqrt(12)`` without noise, nearly 0 when the noise dithers it well),
added in quadrature to each cable's standard deviation as a floor that does not shrink with
``n``. The noise under the counts is ``cable_noise``, or what the pooled spread of the
readings within dwells says if less (``spread^2 = s^2 + res^2/12 - floor^2`` averaged over
positions, :func:`_quantized_variance`). The outlier scale of counted readings is floored at
one count.

Stamps: a sample whose stamp disagrees with its stream's neighbours (a driver's clock
glitch: 2^31 - 1 s, or a stamp in the past) is dropped and counted as
``sample_stamp_outlier``; a jump (backwards: a bag played in a loop, a sim-time reset, or a
pause forwards) counts only once ``CONFIRM_SAMPLES`` further samples of that stream continue
from the new time (:class:`_StampGate`). Until then the stream's samples are held back (a
few per stream, bounded); they are then passed on in their order, so stamp order is kept.
"""
from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

from ..model.measurement import Observations
from ..model.robot import Noise
from ..setting import setting

SUSPECTS_FOR_MOTION = 3  # consecutive off-mean length samples that mean the robot moves
PHI_MAX = 0.999  # largest lag-1 correlation the pooled estimate takes
MIN_POOLED_PAIRS = 100  # fewer pooled sample pairs: the stream is taken as white
EVEN_SPACING = 0.5  # a pair counts if its step is within this fraction of the dwell's median step
CONFIRM_SAMPLES = 3  # samples continuing from a new time that confirm a jump of a stream
JUMP_STEPS = 4.0  # a step over max(max_gap, this many typical steps) is a jump to be confirmed
MAX_BRANCHES = 3  # unconfirmed jumps held at once per stream (the oldest dropped beyond)
STEP_HISTORY = 16  # recent forward steps of a stream whose median is its typical step


# --- correlated noise: AR(1) moments of a short series less its mean ---------------------
def _ar1_sum(phi: float, n: np.ndarray) -> np.ndarray:
    """``T = sum_{i,j<n} phi^|i-j|`` (unit variance): the mean of ``n`` AR(1) samples has
    variance ``T / n^2`` of one sample's."""
    n = np.asarray(n, dtype=float)
    if phi == 0.0:
        return n
    return n * (1 + phi) / (1 - phi) - 2 * phi * (1 - phi**n) / (1 - phi) ** 2


def effective_count(phi: float, n) -> np.ndarray:
    """How many independent samples ``n`` consecutive AR(1) samples of lag-1 correlation
    ``phi`` are worth for their mean: ``n^2 / T`` (``n`` for white noise, about
    ``n (1 - phi) / (1 + phi)`` when ``n (1 - phi)`` is large)."""
    n = np.asarray(n, dtype=float)
    return n**2 / _ar1_sum(phi, n)


def _lag_moments(phi: float, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Expected lag-0 and lag-1 sums of ``n`` consecutive unit-variance AR(1) samples less
    their own mean: ``A = E sum_i (x_i - m)^2 = n - T/n`` and ``B = E sum_{i<n-1} (x_i - m)
    (x_{i+1} - m) = (n - 1) phi - (n + 1) v + 2 c``, with ``v = T / n^2 = Var m`` and
    ``c = Cov(x_1, m) = (1 - phi^n) / ((1 - phi) n)`` (from ``E (x_i - m)(x_j - m) =
    phi^|i-j| - c_i - c_j + v``, ``c_i = Cov(x_i, m)``, summed over the pairs: the ``c_i`` of
    all but the last sample and of all but the first add to ``2 n v - c_1 - c_n``)."""
    n = np.asarray(n, dtype=float)
    v = _ar1_sum(phi, n) / n**2
    c = 1.0 / n if phi == 0.0 else (1 - phi**n) / ((1 - phi) * n)
    return n - n * v, (n - 1) * phi - (n + 1) * v + 2 * c


class _NoisePool:
    """One stream's pooled lag sums over its dwells, and the AR(1) correlation they give.

    ``add`` takes a dwell's ``n`` kept samples, its ``pairs`` usable lag-1 pairs and its sums
    ``s0 = sum (x - m)^2``, ``s1 = sum (x_i - m)(x_{i+1} - m)`` (stream units squared). The
    dwell sizes are kept as counts (at most ``max_samples`` distinct values), since the
    expected sums depend on each dwell's own ``n``."""

    def __init__(self):
        self.s0 = 0.0
        self.s1 = 0.0
        self.pairs = 0
        self._sizes: dict[int, list[float]] = {}  # n -> [dwells, sum of pairs / (n - 1)]

    def add(self, n: int, pairs: int, s0: float, s1: float) -> None:
        if n < 2:
            return
        self.s0 += s0
        self.s1 += s1
        self.pairs += pairs
        entry = self._sizes.setdefault(n, [0.0, 0.0])
        entry[0] += 1.0
        entry[1] += pairs / (n - 1)  # a dwell with holes has fewer pairs: B scaled by its share

    def phi(self) -> float:
        """The pooled lag-1 correlation, unbiased for the dwells' mean removal (method of
        moments: ``E[S1](phi) / E[S0](phi) = s1 / s0``, solved on ``[0, PHI_MAX]``; the
        ratio is increasing in ``phi``); 0 while too few pairs are pooled."""
        if self.pairs < MIN_POOLED_PAIRS or self.s0 <= 0.0:
            return 0.0
        ratio = self.s1 / self.s0
        n = np.fromiter(self._sizes, dtype=float)
        weights = np.array(list(self._sizes.values()))  # (dwells, pair shares) per size

        def gap(phi: float) -> float:
            a, b = _lag_moments(phi, n)
            return float(weights[:, 1] @ b) / float(weights[:, 0] @ a) - ratio

        if gap(0.0) >= 0.0:
            return 0.0
        if gap(PHI_MAX) <= 0.0:
            return PHI_MAX
        return float(brentq(gap, 0.0, PHI_MAX, xtol=1e-7))

    def variance(self) -> float | None:
        """Pooled variance of one sample about its dwell's mean (``s0 / sum_d (n_d - 1)``,
        unbiased for white noise), or None while too few pairs are pooled."""
        if self.pairs < MIN_POOLED_PAIRS:
            return None
        dof = sum(count * (n - 1) for n, (count, _) in self._sizes.items())
        return self.s0 / dof if dof > 0 else None


def _lag_sums(values: np.ndarray, keep: np.ndarray, mean: np.ndarray, stamps: np.ndarray):
    """Per column of ``values`` (n, k): kept count, usable pairs, ``sum (x - mean)^2`` over
    the kept samples and ``sum (x_i - mean)(x_{i+1} - mean)`` over pairs of consecutive kept
    samples whose stamp step is within ``EVEN_SPACING`` of the median step."""
    dev = np.where(keep, values - mean, 0.0)
    s0 = np.sum(dev**2, axis=0)
    if len(stamps) < 2:
        return keep.sum(axis=0), np.zeros(values.shape[1], dtype=int), s0, np.zeros(values.shape[1])
    step = np.diff(stamps)
    median = np.median(step)
    even = np.abs(step - median) <= EVEN_SPACING * median
    pair = keep[:-1] & keep[1:] & even[:, None]
    s1 = np.sum(np.where(pair, dev[:-1] * dev[1:], 0.0), axis=0)
    return keep.sum(axis=0), pair.sum(axis=0), s0, s1


# --- quantization -------------------------------------------------------------------------
def _rounding_series(a: float) -> float:
    """``f(a) = sum_{k>=1} exp(-a^2 k^2) / k^2``. For ``a < 0.5`` from Jacobi's theta
    identity, ``sum_k exp(-a^2 k^2) = sqrt(pi) / (2 a) - 1/2 + O(exp(-pi^2 / a^2))``, so
    ``f'(a) = -sqrt(pi) + a`` and ``f = pi^2/6 - sqrt(pi) a + a^2/2`` (error below 1e-16);
    else the series itself (terms below ``exp(-36)`` left out)."""
    if a < 0.5:
        return np.pi**2 / 6 - np.sqrt(np.pi) * a + 0.5 * a * a
    k = np.arange(1, int(np.ceil(6.0 / a)) + 1, dtype=float)
    return float(np.sum(np.exp(-(a * k) ** 2) / k**2))


def quantization_floor(resolution: float, sigma: float) -> float:
    """RMS, over the unknown position within a count, of the error a long average of
    readings ``res * round((x + e) / res)`` keeps (metres; ``e`` normal of sd ``sigma``).

    The rounding error is a sawtooth, ``y - res round(y / res) = (res / pi) sum_k (-1)^(k+1)
    sin(2 pi k y / res) / k``; the noise averages each harmonic down by the normal's
    characteristic function, ``exp(-2 pi^2 k^2 sigma^2 / res^2)``, and sin^2 averages to 1/2
    over the position, so the bias has ``RMS^2 = res^2 / (2 pi^2) sum_k exp(-4 pi^2 k^2
    sigma^2 / res^2) / k^2``: ``res / sqrt(12)`` without noise, ~1.3 um for a 20 um count
    under 5 um of noise."""
    if resolution <= 0.0:
        return 0.0
    a = 2 * np.pi * sigma / resolution
    return float(resolution / (np.pi * np.sqrt(2)) * np.sqrt(_rounding_series(a)))


def _quantized_variance(resolution: float, sigma: float) -> float:
    """Variance of counted readings about their own (long-run) mean, averaged over the
    position within a count: ``sigma^2 + res^2/12 - floor^2`` (the rounding error is
    uniform and independent of the noise when the position is, so readings scatter about the
    truth by ``sigma^2 + res^2/12``, of which the floor is the part common to a dwell)."""
    floor = quantization_floor(resolution, sigma)
    return sigma**2 + resolution**2 / 12 - floor**2


def _noise_under_counts(resolution: float, variance: float) -> float:
    """The noise sd ``sigma`` under counts of ``resolution`` whose readings scatter with
    ``variance`` (:func:`_quantized_variance` is increasing in sigma from 0)."""
    if variance <= 0.0:
        return 0.0
    hi = np.sqrt(variance)  # _quantized_variance(sigma) >= sigma^2
    return float(brentq(lambda s: _quantized_variance(resolution, s) - variance, 0.0, hi, xtol=1e-12 * max(hi, 1e-12)))


@dataclass(frozen=True)
class RestSettings:
    """Thresholds of the dwell detector (seconds, metres, radians); see the module docstring.
    ``cable_noise`` and ``tilt_noise`` are one sample's standard deviations (for correlated
    noise the marginal one), ``cable_resolution`` the encoder count (metres, 0: none)."""

    length_tolerance: float = setting(1e-4, "m", "A dwell lasts while every cable stays this close to the dwell's mean.", low=0.0, low_open=True)
    min_duration: float = setting(1.0, "s", "Shortest usable dwell, after settling and trimming.", low=0.0, low_open=True)
    settle_time: float = setting(0.5, "s", "Dropped at the start of a dwell (the platform still swings).", low=0.0)
    trim_time: float = setting(0.1, "s", "Dropped at the end of a dwell (motion starting).", low=0.0)
    max_gap: float = setting(0.25, "s", "A pause of the cable stream longer than this ends a dwell.", low=0.0, low_open=True)
    max_latency: float = setting(0.5, "s", "How long a finished dwell waits for late inclinometer samples.", low=0.0, low_open=True)
    min_tilt_samples: int = setting(10, "", "Fewer inclinometer samples than this in a dwell: that sensor is silent.", low=1)
    max_tilt_spread: float = setting(1e-4, "rad", "Robust spread of the tilt over a dwell above which the platform is not at rest.", low=0.0, low_open=True)
    outlier_threshold: float = setting(5.0, "MAD", "Samples further than this many robust deviations from the dwell median are dropped.", low=0.0, low_open=True)
    max_outlier_fraction: float = 0.2
    max_samples: int = 5000
    cable_noise: float = Noise.cable  # the settings noise.cable, noise.tilt and noise.cable_resolution (declared on Noise)
    tilt_noise: float = Noise.tilt
    cable_resolution: float = Noise.cable_resolution


@dataclass(frozen=True)
class RestPose:
    """One averaged dwell. ``readings`` (m,) metres and ``tilts`` (2,) radians with their
    standard deviations; ``start``/``end``: the span averaged (stamps, seconds); counts of the
    samples kept. ``tensions`` (m,) newtons: the mean of the cables' measured tensions
    (JointState effort) over the span, or None where the driver gave none. ``stretch``
    (m,): the cables' stretch factors ``1 + T / EA`` the loop found for the pose
    (:mod:`cable_calibration.online.stretch_source`; None: rigid)."""

    start: float
    end: float
    readings: np.ndarray
    tilts: np.ndarray
    sigma_readings: np.ndarray
    sigma_tilts: np.ndarray
    n_lengths: int
    n_tilts: tuple[int, int]
    tensions: np.ndarray | None = None
    stretch: np.ndarray | None = None

    @property
    def key(self) -> tuple[float, float]:
        """What identifies this pose over its life: its stamp span. (The window refuses a pose
        whose span overlaps a member's, so no two members share one; an object's ``id()``
        would not do, CPython reuses the ids of freed objects.)"""
        return (self.start, self.end)


def observations_of(poses: list[RestPose], n_cables: int | None = None) -> Observations:
    """The engine's observations of a list of rest poses (of ``n_cables`` cables; by default
    as many as the poses' readings). The poses' stretch factors go with them where any pose
    has some (1, rigid, for a pose without)."""
    m = n_cables if n_cables is not None else (len(poses[0].readings) if poses else 6)
    stretch = None
    if any(p.stretch is not None for p in poses):
        stretch = np.array([p.stretch if p.stretch is not None else np.ones(m) for p in poses]).reshape(-1, m)
    return Observations(
        np.array([p.readings for p in poses]).reshape(-1, m),
        np.array([p.tilts for p in poses]).reshape(-1, 2),
        np.array([p.sigma_readings for p in poses]).reshape(-1, m),
        np.array([p.sigma_tilts for p in poses]).reshape(-1, 2),
        stretch,
    )


@dataclass
class _Dwell:
    start: float  # first sample of the run
    end: float  # last sample of the run
    epoch: int = 0  # of the cable stream
    tilt_epochs: tuple[int, int] = (0, 0)  # of the tilt streams when the run ended
    stamps: list = field(default_factory=list)
    lengths: list = field(default_factory=list)
    efforts: list = field(default_factory=list)  # per sample: (m,) newtons or None


QUANTIZED_SHARE = 0.25  # a column with fewer distinct values than this share of its samples is counted


def _apparent_counts(values: np.ndarray) -> np.ndarray:
    """Per column of ``values`` (n, k): the smallest spacing between its distinct values when
    they are few (counted readings), else 0."""
    out = np.zeros(values.shape[1])
    for c in range(values.shape[1]):
        distinct = np.unique(values[:, c])
        if 1 < len(distinct) <= QUANTIZED_SHARE * len(values):
            out[c] = float(np.min(np.diff(distinct)))
    return out


def _robust_mean(values: np.ndarray, noise: float, threshold: float, resolution: float = 0.0):
    """Mean, spread, kept count, MAD and kept mask of ``values`` (n, k) per column after
    dropping samples more than ``threshold`` robust deviations from the median (scale floored
    at half the noise, and at one count of ``resolution``: counted readings at rest mostly
    repeat one count, MAD 0, and the neighbouring count is not an outlier). Where the count
    is not configured but a column takes few distinct values, their smallest spacing (the
    count the readings show) floors the scale the same way."""
    median = np.median(values, axis=0)
    mad = 1.4826 * np.median(np.abs(values - median), axis=0)
    scale = np.maximum(mad, max(0.5 * noise, resolution))
    if resolution <= 0.0 and values.ndim == 2:
        scale = np.maximum(scale, _apparent_counts(values))
    keep = np.abs(values - median) <= threshold * scale
    count = keep.sum(axis=0)
    mean = np.where(count > 0, np.sum(np.where(keep, values, 0.0), axis=0) / np.maximum(count, 1), median)
    var = np.sum(np.where(keep, (values - mean) ** 2, 0.0), axis=0) / np.maximum(count - 1, 1)
    return mean, np.sqrt(var), count, mad, keep


class _StampGate:
    """Holds back a stream's samples whose stamps jump, until the stream says whether the
    jump is real (stamps in seconds).

    A sample continues from a stamp ``t0`` if it comes after it by at most ``reach`` =
    ``max(max_gap, JUMP_STEPS * typical step)`` (the typical step: the median of the
    stream's last ``STEP_HISTORY`` forward steps between arrivals). A sample that continues
    from the last passed stamp passes at once. One that does not (a stamp in the past, or
    far ahead) opens a branch; later samples that continue from a branch's last stamp join
    it (the one whose last stamp is nearest). A sample that continues from the last passed
    stamp again ends every branch: their samples were glitches (stamp outliers). A branch of
    ``1 + CONFIRM_SAMPLES`` samples is a real jump: it passes, in order, and the other
    branches are outliers. At most ``MAX_BRANCHES`` are held (the oldest dropped as
    outliers), so at most ``MAX_BRANCHES * CONFIRM_SAMPLES`` samples. A stamp equal to the
    last passed or held one is a duplicate. Before any sample has passed, every sample opens
    or joins a branch (so a stream's first stamp can be a glitch too)."""

    def __init__(self, max_gap: float):
        self.max_gap = max_gap
        self.last: float | None = None  # the last stamp passed on
        self.branches: list[list[tuple]] = []  # held (stamp, payload), each branch in order
        self._steps: deque = deque(maxlen=STEP_HISTORY)
        self._arrival: float | None = None

    def _reach(self) -> float:
        if not self._steps:
            return self.max_gap
        return max(self.max_gap, JUMP_STEPS * float(np.median(self._steps)))

    def push(self, stamp: float, payload) -> tuple[list[tuple], int, bool] | None:
        """A sample: None if it passes on at once, alone (the usual case); else the samples
        to pass on now (stamp, payload) in order, how many held samples turned out stamp
        outliers, and whether this one duplicates a stamp."""
        arrival, last = self._arrival, self.last
        if arrival is not None and stamp > arrival:
            self._steps.append(stamp - arrival)
        self._arrival = stamp
        if not self.branches and last is not None and 0.0 < stamp - last <= self.max_gap:
            self.last = stamp
            return None
        if stamp == last or any(b[-1][0] == stamp for b in self.branches):
            return [], 0, True
        if last is not None and 0.0 < stamp - last <= self.max_gap:
            return self._pass(stamp, payload)
        reach = self._reach()
        if last is not None and 0.0 < stamp - last <= reach:
            return self._pass(stamp, payload)
        joined = [b for b in self.branches if 0.0 < stamp - b[-1][0] <= reach]
        if joined:
            branch = max(joined, key=lambda b: b[-1][0])  # the one it follows most closely
            branch.append((stamp, payload))
            if len(branch) > CONFIRM_SAMPLES:
                dropped = sum(len(b) for b in self.branches if b is not branch)
                self.branches = []
                self.last = branch[-1][0]
                return branch, dropped, False
            return [], 0, False
        self.branches.append([(stamp, payload)])
        if len(self.branches) > MAX_BRANCHES:
            return [], len(self.branches.pop(0)), False
        return [], 0, False

    def _pass(self, stamp: float, payload) -> tuple[list[tuple], int, bool]:
        dropped = sum(len(b) for b in self.branches)
        self.branches = []
        self.last = stamp
        return [(stamp, payload)], dropped, False

    def drop_held(self) -> int:
        """End of data: the held samples were never confirmed; how many they were."""
        dropped = sum(len(b) for b in self.branches)
        self.branches = []
        return dropped


class RestPoseExtractor:
    """Streaming dwell detector. Feed it with :meth:`add_lengths` and :meth:`add_tilt`; each
    returns the rest poses that sample completed. :attr:`counts` tallies dwells found, kept
    and rejected (by reason) and samples dropped (by reason)."""

    def __init__(self, settings: RestSettings = RestSettings(), n_cables: int = 6):
        self.settings = settings
        self.n_cables = n_cables
        self.counts: Counter = Counter()
        self._run: _Dwell | None = None
        self._sum = np.zeros(n_cables)
        self._last_length: float | None = None
        self._last_tilt: list[float | None] = [None, None]
        self._tilts: list[deque] = [deque(), deque()]  # (epoch, stamp, tilt) per inclinometer
        # Each stream counts its backward time jumps (a bag played in a loop, a sim-time reset).
        # A dwell takes the tilt samples of the epochs the tilt streams were in when it ended,
        # never a later (or earlier) pass's samples with the same stamps.
        self._length_epoch = 0
        self._epoch_start: float | None = None
        self._tilt_epoch = [0, 0]
        self._pending: list[_Dwell] = []
        self._suspects: list[tuple[float, np.ndarray]] = []
        # Stamp glitches are told from jumps per stream before anything else sees them.
        self._length_gate = _StampGate(settings.max_gap)
        self._tilt_gates = [_StampGate(settings.max_gap), _StampGate(settings.max_gap)]
        # Pooled lag sums of each stream over its dwells: cables 1-m, inclinometers 1-2.
        self._pools = [_NoisePool() for _ in range(n_cables + 2)]

    @property
    def stamp(self) -> float | None:
        """The last cable-length stamp taken (seconds; stamp glitches left out), or None."""
        return self._last_length

    # --- input -------------------------------------------------------------------------
    def add_lengths(self, stamp: float, lengths: np.ndarray, efforts: np.ndarray | None = None) -> list[RestPose]:
        """A cable-length sample (stamp in seconds, m encoder readings in metres), and the
        cables' tensions (m, newtons) where the driver measures them."""
        payload = (lengths, efforts)
        gated = self._length_gate.push(stamp, payload)
        if gated is None:
            return self._take_lengths(stamp, payload)
        return [pose for t, q in self._count(*gated) for pose in self._take_lengths(t, q)]

    def add_tilt(self, sensor: int, stamp: float, tilt: float) -> list[RestPose]:
        """A tilt sample of inclinometer ``sensor`` (0 or 1): stamp in seconds, radians."""
        gated = self._tilt_gates[sensor].push(stamp, tilt)
        if gated is None:
            return self._take_tilt(sensor, stamp, tilt)
        return [pose for t, a in self._count(*gated) for pose in self._take_tilt(sensor, t, a)]

    def _count(self, passed: list[tuple], outliers: int, duplicate: bool) -> list[tuple]:
        if duplicate:
            self.counts["sample_duplicate_stamp"] += 1
        elif outliers:
            self.counts["sample_stamp_outlier"] += outliers
        return passed

    def _take_lengths(self, stamp: float, payload) -> list[RestPose]:
        lengths = payload[0]
        s = self.settings
        done: list[RestPose] = []
        last = self._last_length
        if last is not None and stamp <= last:
            if stamp == last:
                self.counts["sample_duplicate_stamp"] += 1
                return done
            # Time went backwards (a bag played in a loop, a sim-time reset): what was open
            # cannot be continued; finish what is pending with the data at hand.
            self.counts["time_jump"] += 1
            done += self._close_run() if self._run is not None else []
            self._length_epoch += 1
            self._epoch_start = stamp
            self._suspects = []
        elif last is not None and stamp - last > s.max_gap and self._run is not None:
            done += self._close_run()
        self._last_length = stamp
        run = self._run
        if run is not None and np.max(np.abs(lengths - self._sum / len(run.lengths))) > s.length_tolerance:
            # Off the run's mean: a spike, or motion. Motion shows in consecutive samples;
            # an isolated spike is dropped and the run goes on.
            self._suspects.append((stamp, payload))
            if len(self._suspects) < SUSPECTS_FOR_MOTION:
                return done
            suspects, self._suspects = self._suspects, []
            done += self._close_run()
            for t, q in suspects:
                self._append(t, q)
        else:
            if self._suspects:
                self.counts["sample_outlier"] += len(self._suspects)
                self._suspects = []
            self._append(stamp, payload)
        done += self._finish_ready(stamp)
        return done

    def _append(self, stamp: float, payload) -> None:
        lengths, efforts = payload
        run = self._run
        if run is None:
            run = self._run = _Dwell(start=stamp, end=stamp, epoch=self._length_epoch)
            self._sum = np.zeros(self.n_cables)
        run.end = stamp
        if len(run.lengths) < self.settings.max_samples:
            run.stamps.append(stamp)
            run.lengths.append(lengths)
            run.efforts.append(efforts)
            self._sum += lengths

    def _take_tilt(self, sensor: int, stamp: float, tilt: float) -> list[RestPose]:
        last = self._last_tilt[sensor]
        done: list[RestPose] = []
        if last is not None and stamp <= last:
            if stamp == last:
                self.counts["sample_duplicate_stamp"] += 1
                return done
            self.counts["time_jump"] += 1
            self._tilt_epoch[sensor] += 1
        self._last_tilt[sensor] = stamp
        self._tilts[sensor].append((self._tilt_epoch[sensor], stamp, tilt))
        if self._pending and self._last_length is not None:
            done += self._finish_ready(self._last_length)
        if len(self._tilts[sensor]) > 256:  # pruning every sample costs more than it saves
            self._prune()
        return done

    def flush(self) -> list[RestPose]:
        """End of data: judge the open run and finish every pending dwell. Samples still held
        for an unconfirmed jump are dropped as stamp outliers."""
        held = self._length_gate.drop_held() + sum(g.drop_held() for g in self._tilt_gates)
        if held:
            self.counts["sample_stamp_outlier"] += held
        done = self._close_run() if self._run is not None else []
        pending, self._pending = self._pending, []
        return done + [p for p in (self._finish(d) for d in pending) if p is not None]

    # --- internals ---------------------------------------------------------------------
    def _close_run(self) -> list[RestPose]:
        run, self._run = self._run, None
        self._suspects = []
        s = self.settings
        if run is None or run.end - run.start < 0.5 * s.min_duration:
            return []  # the robot was moving (or barely paused): not a dwell
        self.counts["dwells_found"] += 1
        usable_start, usable_end = run.start + s.settle_time, run.end - s.trim_time
        if usable_end - usable_start < s.min_duration:
            self.counts["rejected_too_short"] += 1
            return []
        run.start, run.end = usable_start, usable_end
        run.tilt_epochs = (self._tilt_epoch[0], self._tilt_epoch[1])
        self._pending.append(run)
        return []

    def _caught_up(self, dwell: _Dwell, now: float) -> bool:
        """Have the tilt streams passed the dwell's end (or waited long enough)?"""
        ready = all(
            e > mine or (e == mine and t is not None and t >= dwell.end)
            for e, mine, t in zip(self._tilt_epoch, dwell.tilt_epochs, self._last_tilt)
        )
        if ready:
            return True
        if self._length_epoch > dwell.epoch:  # the cable stream restarted: wait from there
            return self._epoch_start is not None and now - self._epoch_start > self.settings.max_latency
        return now - dwell.end > self.settings.max_latency

    def _finish_ready(self, now: float) -> list[RestPose]:
        done, still = [], []
        for dwell in self._pending:
            if self._caught_up(dwell, now):
                pose = self._finish(dwell)
                if pose is not None:
                    done.append(pose)
            else:
                still.append(dwell)
        self._pending = still
        return done

    def _prune(self) -> None:
        """Forget tilt samples no open or pending dwell can use."""
        for k, buf in enumerate(self._tilts):
            needed = [(d.tilt_epochs[k], d.start) for d in self._pending]
            if self._run is not None:
                needed.append((self._tilt_epoch[k], self._run.start))
            if needed:
                keep_from = min(needed)
            elif self._last_length is not None:
                keep_from = (self._tilt_epoch[k], self._last_length - self.settings.max_latency)
            else:
                continue
            while buf and buf[0][:2] < keep_from:
                buf.popleft()

    def _finish(self, dwell: _Dwell) -> RestPose | None:
        s = self.settings
        stamps = np.asarray(dwell.stamps)
        span = (stamps >= dwell.start) & (stamps <= dwell.end)
        lengths = np.asarray(dwell.lengths)[span]
        mean_l, _, count_l, _, keep_l = _robust_mean(lengths, s.cable_noise, s.outlier_threshold, s.cable_resolution)
        if np.any(count_l < (1 - s.max_outlier_fraction) * len(lengths)):
            return self._reject("too_many_outliers")
        tilt_mean, tilt_count, tilt_sums = [], [], []
        for k, buf in enumerate(self._tilts):
            mine = dwell.tilt_epochs[k]
            samples = np.array([(t, v) for e, t, v in buf if e == mine and dwell.start <= t <= dwell.end]).reshape(-1, 2)
            if len(samples) < s.min_tilt_samples:
                return self._reject(f"inclinometer_{k + 1}_silent")
            values = samples[:, 1:]
            mean_t, _, count_t, mad_t, keep_t = _robust_mean(values, s.tilt_noise, s.outlier_threshold)
            if mad_t[0] > s.max_tilt_spread:
                return self._reject("tilt_unsteady")
            if count_t[0] < (1 - s.max_outlier_fraction) * len(values):
                return self._reject("too_many_outliers")
            tilt_mean.append(mean_t[0])
            tilt_count.append(int(count_t[0]))
            tilt_sums.append(_lag_sums(values, keep_t, mean_t, samples[:, 0]))
        self.counts["dwells_kept"] += 1
        # Only a kept dwell enters the pools (a rejected one may be motion, not noise).
        sums = _lag_sums(lengths, keep_l, mean_l, stamps[span])
        m = self.n_cables
        sigma_l = np.array([self._sigma(c, s.cable_noise, *(x[c] for x in sums), s.cable_resolution) for c in range(m)])
        sigma_t = np.array([self._sigma(m + k, s.tilt_noise, *(x[0] for x in tilt_sums[k])) for k in range(2)])
        efforts = [e for e, inside in zip(dwell.efforts, span) if inside and e is not None]
        # The tension of a dwell: the mean of its samples' efforts, if every sample had them.
        tensions = np.mean(efforts, axis=0) if efforts and len(efforts) == int(span.sum()) else None
        return RestPose(
            start=dwell.start,
            end=dwell.end,
            readings=mean_l,
            tilts=np.array(tilt_mean),
            sigma_readings=sigma_l,
            sigma_tilts=sigma_t,
            n_lengths=int(count_l.min()),
            n_tilts=(tilt_count[0], tilt_count[1]),
            tensions=tensions,
        )

    def _sigma(self, stream: int, noise: float, n: int, pairs: int, s0: float, s1: float, resolution: float = 0.0) -> float:
        """Standard deviation of a dwell mean of stream ``stream`` (units of the stream):
        its ``n`` kept samples with lag sums ``s0``, ``s1`` over ``pairs`` pairs are pooled
        first, then ``max(noise, spread) / sqrt(n_eff)`` with the pooled correlation, and the
        quantization floor of ``resolution`` in quadrature (see the module docstring)."""
        pool = self._pools[stream]
        pool.add(int(n), int(pairs), float(s0), float(s1))
        phi = pool.phi()
        # The dwell's own spread, as before. For correlated noise it reads low (the dwell's
        # mean takes up part of the noise) and ``noise`` decides: correcting it by the mean
        # removal (s0 / A(phi, n)) is unstable, A -> 0 as phi -> 1, where n_eff -> 1 is not.
        spread = np.sqrt(s0 / max(n - 1, 1))
        var = max(noise, spread) ** 2 / effective_count(phi, n)
        if resolution > 0.0:
            # The noise under the counts: the configured one, or what the readings' scatter
            # within dwells (pooled over many positions in a count) says if less. The floor
            # falls fast as the noise grows (exp(-2 pi^2 s^2 / res^2)), and the pooled figure
            # scatters with the dwells' positions, so the smaller (the larger floor) is used.
            pooled = pool.variance()
            under = noise if pooled is None else min(noise, _noise_under_counts(resolution, pooled))
            var += quantization_floor(resolution, under) ** 2
        return float(np.sqrt(var))

    def _reject(self, reason: str) -> None:
        self.counts[f"rejected_{reason}"] += 1
        return None

    def summary(self) -> dict[str, int]:
        """Dwells found, kept, rejected by reason, and samples dropped by reason."""
        return dict(sorted(self.counts.items()))
