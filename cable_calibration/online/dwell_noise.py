"""The standard deviation of a dwell mean, per stream (each cable, each inclinometer): the
statistics of correlated (AR(1)) sensor noise and of counted (quantized) readings, for the
dwells :mod:`.rest_poses` averages (:mod:`.dwell_average`).

Sensor noise is not white: inclinometers filter internally (AR(1)-like, correlation time
0.1-1 s), and an encoder at rest reads the same count. For an AR(1) noise of lag-1
correlation ``phi`` and marginal variance ``g0``, the mean of ``n`` consecutive samples has
variance ``g0 T / n^2`` with ``T = sum_ij phi^|i-j| = n (1 + phi) / (1 - phi) - 2 phi (1 -
phi^n) / (1 - phi)^2``: the ``n`` samples are worth ``n_eff = n^2 / T`` independent ones
(about ``n (1 - phi) / (1 + phi)`` for long dwells, ``n`` for white noise). A dwell of
100-200 samples tells little about ``phi`` when it is near 1, but a sensor's correlation is
the same in every dwell, so each stream pools the lag-0 and lag-1 sums of its samples less
their dwell mean (over kept, consecutive, evenly spaced samples: :func:`lag_sums`) and
``phi`` is estimated from the pool, current dwell included (:class:`NoisePool`). The mean
removal biases the lag-1 ratio low (about ``(1 + 3 phi) / n``, far more when ``n (1 - phi)``
is small); the estimate removes that bias exactly by the method of moments: ``phi`` is the
value at which the expected pooled sums, ``E[S0] = g0 sum_d A(phi, n_d)`` and ``E[S1] = g0
sum_d B(phi, n_d)`` (:class:`_LagMoments`), have the observed ratio. ``phi`` is kept in
``[0, PHI_MAX]`` and is 0 (white) while fewer than ``MIN_POOLED_PAIRS`` pairs are pooled.
The dwell mean's standard deviation is then ``max(noise, spread) / sqrt(n_eff)`` with the
dwell's own spread (``n - 1`` degrees of freedom; :func:`dwell_sigma`); for white noise
nothing changes (``n_eff = n``). For correlated noise the spread reads low (the dwell's mean
takes up part of the noise: by ``A(phi, n) / (n - 1)`` in variance), so ``noise`` must be
one sample's standard deviation, the marginal one: correcting the spread by ``A`` is
unstable, ``A -> 0`` as ``phi -> 1``, where ``n_eff -> 1`` is not.

Quantization (``cable_resolution`` > 0): the dwell mean of counted readings keeps a
deterministic rounding error of RMS :func:`quantization_floor` over the unknown position
within a count (``res / sqrt(12)`` without noise, nearly 0 when the noise dithers it well),
added in quadrature to each cable's standard deviation as a floor that does not shrink with
``n``. The noise under the counts is ``cable_noise``, or what the pooled spread of the
readings within dwells says if less (``spread^2 = s^2 + res^2/12 - floor^2`` averaged over
positions, :func:`_quantized_variance`).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from .dwell_average import column_median

PHI_MAX = 0.999  # largest lag-1 correlation the pooled estimate takes
MIN_POOLED_PAIRS = 100  # fewer pooled sample pairs: the stream is taken as white
EVEN_SPACING = 0.5  # a pair counts if its step is within this fraction of the dwell's median step
ROOT_STEP = 1e-6  # the correlation's search stops at a Newton step below this fraction of phi
ROOT_STEPS_MAX = 100  # (steps and halvings: the bracket is then far below a float's spacing)


# --- correlated noise: AR(1) moments of a short series less its mean ---------------------
def _ar1_sum(phi: float, n):
    """``T = sum_{i,j<n} phi^|i-j|`` (unit variance): the mean of ``n`` AR(1) samples has
    variance ``T / n^2`` of one sample's. ``n``: a float, or an array of floats."""
    if phi == 0.0:
        return n
    return n * (1 + phi) / (1 - phi) - 2 * phi * (1 - phi**n) / (1 - phi) ** 2


def effective_count(phi: float, n) -> np.ndarray | float:
    """How many independent samples ``n`` consecutive AR(1) samples of lag-1 correlation
    ``phi`` are worth for their mean: ``n^2 / T`` (``n`` for white noise, about
    ``n (1 - phi) / (1 + phi)`` when ``n (1 - phi)`` is large). ``n``: a float (reckoned on
    floats: a dwell's, without numpy's cost per call), or counts of any shape."""
    n = n if isinstance(n, float) else np.asarray(n, dtype=float)
    return n**2 / _ar1_sum(phi, n)


class _LagMoments:
    """Expected lag-0 and lag-1 sums of ``n`` consecutive unit-variance AR(1) samples less
    their own mean: ``A = E sum_i (x_i - m)^2 = n - T/n`` and ``B = E sum_{i<n-1} (x_i - m)
    (x_{i+1} - m) = (n - 1) phi - (n + 1) v + 2 c``, with ``v = T / n^2 = Var m`` and
    ``c = Cov(x_1, m) = (1 - phi^n) / ((1 - phi) n)`` (from ``E (x_i - m)(x_j - m) =
    phi^|i-j| - c_i - c_j + v``, ``c_i = Cov(x_i, m)``, summed over the pairs: the ``c_i`` of
    all but the last sample and of all but the first add to ``2 n v - c_1 - c_n``).

    For the dwell sizes ``n`` (S,), what does not depend on ``phi`` computed once: a root
    search asks at several values of ``phi``. There are few sizes (a handful of dwell lengths),
    so the arithmetic runs on plain floats, size by size: numpy's calls cost more than the few
    operations they would do. The same operations, in the same order, as the arrays' (IEEE
    powers, products, quotients and differences), so the same numbers."""

    def __init__(self, n: np.ndarray):
        n = np.asarray(n, dtype=float)
        # per size: n, n^2, n - 1, n + 1
        self._sizes = list(zip(*(x.tolist() for x in (n, n**2, n - 1, n + 1))))
        self._white = self._reckon(0.0)  # the terms at phi 0: every search of a white stream asks there

    def sums(self, phi: float, weights: list) -> tuple[float, float, float, float]:
        """``sum_s w0 A``, ``sum_s w1 B`` and their derivatives in ``phi``, for ``weights``
        (S, 2) of the sizes (a pool's dwells and pair shares per size)."""
        sum_a = sum_b = slope_a = slope_b = 0.0
        for (dwells, shares), (a, b, da, db) in zip(weights, self.terms(phi)):
            sum_a += dwells * a
            sum_b += shares * b
            slope_a += dwells * da
            slope_b += shares * db
        return sum_a, sum_b, slope_a, slope_b

    def terms(self, phi: float) -> list[tuple[float, float, float, float]]:
        """``(A, B, dA/dphi, dB/dphi)`` per size (not to be written to: phi 0's are kept)."""
        return self._white if phi == 0.0 else self._reckon(phi)

    def _reckon(self, phi: float) -> list[tuple[float, float, float, float]]:
        """:meth:`terms`, reckoned."""
        rise, fall, twice = 1 + phi, 1 - phi, 2 * phi
        fall2 = fall**2
        terms = []
        for n, n2, below, above in self._sizes:
            lower = phi**below  # phi^(n-1)
            power = phi**n
            left = 1 - power
            v = (n * rise / fall - twice * left / fall2) / n2  # T / n^2 (_ar1_sum: T = n at phi 0)
            c = left / (fall * n)
            # With d(phi^n) = n phi^(n-1): T' = (2 n - 2 (left - n phi^n) - 4 phi left / fall) / fall^2
            # and c' = (left - n phi^(n-1) fall) / (fall^2 n); A' = -n v', B' = (n - 1) - (n + 1) v' + 2 c'.
            dv = (2 * n - 2 * (left - n * power) - 2 * twice * left / fall) / (fall2 * n2)
            dc = (left - n * lower * fall) / (fall2 * n)
            terms.append((n - n * v, below * phi - above * v + 2 * c, -n * dv, below - above * dv + 2 * dc))
        return terms


def _moment_root(moments: _LagMoments, weights: list, ratio: float, start: float) -> float:
    """``phi`` in ``[0, PHI_MAX]`` at which the expected lag-sum ratio ``R = sum_s w1 B /
    sum_s w0 A`` (:meth:`_LagMoments.sums`) is ``ratio``; an end of the bracket when the gap
    ``R - ratio`` (increasing in ``phi``) has one sign over it (0 when ``R(0) >= ratio``).

    Newton's steps on the gap with its analytic slope, from ``start`` (the pool's last root:
    one more dwell moves it little, so two or three steps), kept in the bracket of the gap's
    signs seen: a step that leaves it asks at the bracket's end if not yet asked (the end may
    be the answer), else halves the bracket. Converged when a step is below ``ROOT_STEP`` of
    ``phi`` (plus 1e-16): Newton's error after a step is about the step's square times the
    gap's curvature over twice its slope (of order 1 here), some 1e-12 of ``phi`` at most
    (bench/node.py's recording: 2.4e-14 relative at most from a converged Brent search)."""
    lo, hi = 0.0, PHI_MAX  # the root lies in [lo, hi]
    unasked = [0.0, PHI_MAX]
    phi = min(max(start, lo), hi)
    for _ in range(ROOT_STEPS_MAX):
        sum_a, sum_b, slope_a, slope_b = moments.sums(phi, weights)
        gap = sum_b / sum_a - ratio
        if phi in unasked:
            unasked.remove(phi)
        if gap >= 0.0 and phi == 0.0:
            return 0.0
        if gap <= 0.0 and phi == PHI_MAX:
            return PHI_MAX
        if gap == 0.0:
            return phi
        lo, hi = (phi, hi) if gap < 0.0 else (lo, phi)
        slope = (slope_b * sum_a - sum_b * slope_a) / sum_a**2  # d(sum_b / sum_a) / dphi
        after = phi - gap / slope if slope > 0.0 else lo - 1.0  # (not increasing here: out of the bracket)
        if lo <= after <= hi and abs(after - phi) <= ROOT_STEP * phi + 1e-16:
            return after
        if not lo < after < hi:
            end = lo if after <= lo else hi
            after = end if end in unasked else 0.5 * (lo + hi)
        phi = after
    return phi


class NoisePool:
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
        self._moments: _LagMoments | None = None  # of the sizes so far (made anew when a size comes first)
        self._phi = 0.0  # the last pooled correlation found (the next search's start)

    def add(self, n: int, pairs: int, s0: float, s1: float) -> None:
        if n < 2:
            return
        self.s0 += s0
        self.s1 += s1
        self.pairs += pairs
        if n not in self._sizes:
            self._moments = None
        entry = self._sizes.setdefault(n, [0.0, 0.0])
        entry[0] += 1.0
        entry[1] += pairs / (n - 1)  # a dwell with holes has fewer pairs: B scaled by its share

    def phi(self) -> float:
        """The pooled lag-1 correlation, unbiased for the dwells' mean removal (method of
        moments: ``E[S1](phi) / E[S0](phi) = s1 / s0``, solved on ``[0, PHI_MAX]`` by
        :func:`_moment_root` from the last one found); 0 while too few pairs are pooled."""
        if self.pairs < MIN_POOLED_PAIRS or self.s0 <= 0.0:
            return 0.0
        if self._moments is None:
            self._moments = _LagMoments(np.fromiter(self._sizes, dtype=float))
        self._phi = _moment_root(self._moments, list(self._sizes.values()), self.s1 / self.s0, self._phi)
        return self._phi

    def variance(self) -> float | None:
        """Pooled variance of one sample about its dwell's mean (``s0 / sum_d (n_d - 1)``,
        unbiased for white noise), or None while too few pairs are pooled."""
        if self.pairs < MIN_POOLED_PAIRS:
            return None
        dof = sum(count * (n - 1) for n, (count, _) in self._sizes.items())
        return self.s0 / dof if dof > 0 else None


def lag_sums(values: np.ndarray, keep: np.ndarray, mean: np.ndarray, stamps: np.ndarray, count=None):
    """Per column of ``values`` (n, k): kept count, usable pairs, ``sum (x - mean)^2`` over
    the kept samples and ``sum (x_i - mean)(x_{i+1} - mean)`` over pairs of consecutive kept
    samples whose stamp step is within ``EVEN_SPACING`` of the median step. ``stamps``: (n,)
    seconds, or (n, k) one column a column; ``count``: the kept count (k,) where the caller has
    it (``keep``'s column sums)."""
    count = np.add.reduce(keep, axis=0) if count is None else count
    dev = np.where(keep, values - mean, 0.0)
    s0 = np.add.reduce(dev**2, axis=0)
    if len(stamps) < 2:
        return count, np.zeros(values.shape[1], dtype=int), s0, np.zeros(values.shape[1])
    step = stamps[1:] - stamps[:-1]
    median = column_median(step)
    off = step - median
    even = np.abs(off, out=off) <= EVEN_SPACING * median  # (the absolute value in place: no second array)
    pair = keep[:-1] & keep[1:] & (even if even.ndim == 2 else even[:, None])
    s1 = np.add.reduce(np.where(pair, dev[:-1] * dev[1:], 0.0), axis=0)
    return count, np.add.reduce(pair, axis=0), s0, s1


# --- quantization -------------------------------------------------------------------------
def _rounding_series(a: float) -> float:
    """``f(a) = sum_{k>=1} exp(-a^2 k^2) / k^2``. For ``a < 0.5`` from Jacobi's theta
    identity, ``sum_k exp(-a^2 k^2) = sqrt(pi) / (2 a) - 1/2 + O(exp(-pi^2 / a^2))``, so
    ``f'(a) = -sqrt(pi) + a`` and ``f = pi^2/6 - sqrt(pi) a + a^2/2`` (error below 1e-16);
    else the series itself (terms below ``exp(-36)`` left out)."""
    if a < 0.5:
        return np.pi**2 / 6 - np.sqrt(np.pi) * a + 0.5 * a * a
    k = np.arange(1, int(np.ceil(6.0 / a)) + 1, dtype=float)
    return float(np.sum(np.exp(-((a * k) ** 2)) / k**2))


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


def dwell_sigma(
    pool: NoisePool, noise: float, n: int, pairs: int, s0: float, s1: float, resolution: float = 0.0
) -> float:
    """Standard deviation of a dwell mean of one stream (units of the stream): its ``n`` kept
    samples with lag sums ``s0``, ``s1`` over ``pairs`` pairs (:func:`lag_sums`) join the
    stream's ``pool`` first, then ``max(noise, spread) / sqrt(n_eff)`` with the pooled
    correlation, and the quantization floor of ``resolution`` in quadrature (see the module
    docstring). ``noise``: one sample's standard deviation (the marginal one)."""
    pool.add(int(n), int(pairs), float(s0), float(s1))
    phi = pool.phi()
    # The dwell's own spread. For correlated noise it reads low (the dwell's mean takes up
    # part of the noise) and ``noise`` decides: correcting it by the mean removal
    # (s0 / A(phi, n)) is unstable, A -> 0 as phi -> 1, where n_eff -> 1 is not.
    spread = math.sqrt(s0 / max(n - 1, 1))
    n_eff = effective_count(phi, float(n))
    var = max(noise, spread) ** 2 / n_eff
    if resolution > 0.0:
        # The noise under the counts: the configured one, or what the readings' scatter
        # within dwells (pooled over many positions in a count) says if less. The floor
        # falls fast as the noise grows (exp(-2 pi^2 s^2 / res^2)), and the pooled figure
        # scatters with the dwells' positions, so the smaller (the larger floor) is used.
        pooled = pool.variance()
        under = noise if pooled is None else min(noise, _noise_under_counts(resolution, pooled))
        var += quantization_floor(resolution, under) ** 2
    return math.sqrt(var)
