"""The standard deviation of a dwell mean, per stream (each cable, each inclinometer): the
statistics of correlated (AR(1)) sensor noise and of counted (quantized) readings, for the
dwells :mod:`.rest_poses` averages (:mod:`.dwell_average`), every channel of a stream at once.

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
sum_d B(phi, n_d)`` (:func:`_lag_moments`), have the observed ratio. ``phi`` is kept in
``[0, PHI_MAX]`` and is 0 (white) while fewer than ``MIN_POOLED_PAIRS`` pairs are pooled.
The dwell mean's standard deviation is then ``max(noise, spread) / sqrt(n_eff)`` with the
dwell's own spread (``n - 1`` degrees of freedom; :func:`dwell_sigmas`); for white noise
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

import numpy as np
from scipy.optimize import brentq

PHI_MAX = 0.999  # largest lag-1 correlation the pooled estimate takes
MIN_POOLED_PAIRS = 100  # fewer pooled sample pairs: the stream is taken as white
EVEN_SPACING = 0.5  # a pair counts if its step is within this fraction of the dwell's median step


# --- correlated noise: AR(1) moments of a short series less its mean ---------------------
# ``phi`` may be an array (one per channel) broadcast against ``n``; at ``phi = 0`` the
# formulas give ``T = n`` and ``c = 1 / n`` exactly (white noise).
def _ar1_sum(phi, n: np.ndarray) -> np.ndarray:
    """``T = sum_{i,j<n} phi^|i-j|`` (unit variance): the mean of ``n`` AR(1) samples has
    variance ``T / n^2`` of one sample's."""
    n = np.asarray(n, dtype=float)
    return n * (1 + phi) / (1 - phi) - 2 * phi * (1 - phi**n) / (1 - phi) ** 2


def effective_count(phi, n) -> np.ndarray:
    """How many independent samples ``n`` consecutive AR(1) samples of lag-1 correlation
    ``phi`` are worth for their mean: ``n^2 / T`` (``n`` for white noise, about
    ``n (1 - phi) / (1 + phi)`` when ``n (1 - phi)`` is large)."""
    n = np.asarray(n, dtype=float)
    return n**2 / _ar1_sum(phi, n)


def _lag_moments(phi, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Expected lag-0 and lag-1 sums of ``n`` consecutive unit-variance AR(1) samples less
    their own mean: ``A = E sum_i (x_i - m)^2 = n - T/n`` and ``B = E sum_{i<n-1} (x_i - m)
    (x_{i+1} - m) = (n - 1) phi - (n + 1) v + 2 c``, with ``v = T / n^2 = Var m`` and
    ``c = Cov(x_1, m) = (1 - phi^n) / ((1 - phi) n)`` (from ``E (x_i - m)(x_j - m) =
    phi^|i-j| - c_i - c_j + v``, ``c_i = Cov(x_i, m)``, summed over the pairs: the ``c_i`` of
    all but the last sample and of all but the first add to ``2 n v - c_1 - c_n``)."""
    n = np.asarray(n, dtype=float)
    v = _ar1_sum(phi, n) / n**2
    c = (1 - phi**n) / ((1 - phi) * n)
    return n - n * v, (n - 1) * phi - (n + 1) * v + 2 * c


class NoisePool:
    """The pooled lag sums of ``channels`` streams (channels) over their dwells, and the AR(1)
    correlation each pool gives, all channels at once.

    ``add`` takes a dwell's kept samples ``n``, usable lag-1 pairs ``pairs`` and sums ``s0 =
    sum (x - m)^2``, ``s1 = sum (x_i - m)(x_{i+1} - m)`` (each (channels,), stream units
    squared). The dwell sizes are kept as counts per channel (at most ``max_samples``
    distinct values), since the expected sums depend on each dwell's own ``n``."""

    def __init__(self, channels: int):
        self.s0 = np.zeros(channels)
        self.s1 = np.zeros(channels)
        self.pairs = np.zeros(channels, dtype=int)
        self._row: dict[int, int] = {}  # dwell size n -> its row in the two tables below
        self._dwells = np.zeros((0, channels))  # (sizes, channels): dwells of that size
        self._shares = np.zeros((0, channels))  # ... and their summed pairs / (n - 1)

    def add(self, n: np.ndarray, pairs: np.ndarray, s0: np.ndarray, s1: np.ndarray) -> None:
        n, pairs = np.asarray(n, dtype=int), np.asarray(pairs, dtype=int)
        used = n >= 2  # a channel with fewer kept samples adds nothing
        self.s0 += np.where(used, s0, 0.0)
        self.s1 += np.where(used, s1, 0.0)
        self.pairs += np.where(used, pairs, 0)
        for size in np.unique(n[used]).tolist():  # the few distinct sizes, not the channels
            row = self._row.setdefault(size, len(self._row))
            if row == len(self._dwells):
                self._dwells = np.vstack([self._dwells, np.zeros(len(n))])
                self._shares = np.vstack([self._shares, np.zeros(len(n))])
            these = n == size
            self._dwells[row, these] += 1.0
            # A dwell with holes has fewer pairs: B scaled by its share.
            self._shares[row, these] += pairs[these] / (size - 1)

    def _sizes(self) -> np.ndarray:
        """(sizes, 1) the dwell sizes of the tables' rows."""
        return np.fromiter(self._row, dtype=float, count=len(self._row))[:, None]

    def phi(self) -> np.ndarray:
        """(channels,) the pooled lag-1 correlations, unbiased for the dwells' mean removal
        (method of moments: ``E[S1](phi) / E[S0](phi) = s1 / s0``, solved on ``[0,
        PHI_MAX]``; the ratio is increasing in ``phi``); 0 where too few pairs are pooled."""
        out = np.zeros(len(self.s0))
        live = np.flatnonzero((self.pairs >= MIN_POOLED_PAIRS) & (self.s0 > 0.0))
        if not live.size:
            return out
        ratio = self.s1[live] / self.s0[live]
        n, dwells, shares = self._sizes(), self._dwells[:, live], self._shares[:, live]

        def gap(phi: np.ndarray, at: np.ndarray) -> np.ndarray:
            """The moment ratio less the observed one, of the live channels ``at``."""
            a, b = _lag_moments(phi, n)
            return np.sum(shares[:, at] * b, axis=0) / np.sum(dwells[:, at] * a, axis=0) - ratio[at]

        every = np.arange(live.size)
        low, high = gap(np.zeros(live.size), every), gap(np.full(live.size, PHI_MAX), every)
        # White where the moment ratio is not below the observed one at 0; the most
        # correlated where it is still below at PHI_MAX; a root between them elsewhere.
        phi = np.where((low < 0.0) & (high <= 0.0), PHI_MAX, 0.0)
        inside = np.flatnonzero((low < 0.0) & (high > 0.0))
        if inside.size:
            phi[inside] = brentq_many(gap, 0.0, PHI_MAX, low[inside], high[inside], inside, xtol=1e-7)
        out[live] = phi
        return out

    def variance(self) -> np.ndarray:
        """(channels,) pooled variance of one sample about its dwell's mean (``s0 / sum_d
        (n_d - 1)``, unbiased for white noise), NaN where too few pairs are pooled."""
        dof = np.sum(self._dwells * (self._sizes() - 1), axis=0)
        known = (self.pairs >= MIN_POOLED_PAIRS) & (dof > 0)
        return np.where(known, self.s0 / np.where(known, dof, 1.0), np.nan)


BRENT_RTOL = 4 * np.finfo(float).eps  # scipy's brentq default relative tolerance
BRENT_ITERATIONS = 100


def brentq_many(f, a: float, b: float, fa: np.ndarray, fb: np.ndarray, which: np.ndarray, xtol: float):
    """Roots of ``len(which)`` functions at once by Brent's method, step for step as
    :func:`scipy.optimize.brentq` takes them on each (bracket ``[a, b]``, ``fa`` and ``fb`` of
    opposite signs there). ``f(x, at)`` evaluates the functions ``which[at]`` at ``x`` (len(at),).

    Per function: ``cur`` the best point so far, ``pre`` the previous one, ``blk`` the other
    end of the bracket; each step tries inverse interpolation (secant from two points, inverse
    quadratic from three) and falls back to bisection when the step is not short enough."""
    k = len(which)
    x_pre, x_cur = np.full(k, float(a)), np.full(k, float(b))
    f_pre, f_cur = np.array(fa, dtype=float), np.array(fb, dtype=float)
    x_blk, f_blk, s_pre, s_cur = np.zeros(k), np.zeros(k), np.zeros(k), np.zeros(k)
    active = np.ones(k, dtype=bool)
    for _ in range(BRENT_ITERATIONS):
        # A new bracket where the last step crossed the root.
        cross = active & (f_pre != 0) & (f_cur != 0) & (np.signbit(f_pre) != np.signbit(f_cur))
        x_blk, f_blk = np.where(cross, x_pre, x_blk), np.where(cross, f_pre, f_blk)
        s_pre, s_cur = np.where(cross, x_cur - x_pre, s_pre), np.where(cross, x_cur - x_pre, s_cur)
        # Keep the better end as the current point.
        swap = active & (np.abs(f_blk) < np.abs(f_cur))
        x_pre, x_cur, x_blk = np.where(swap, x_cur, x_pre), np.where(swap, x_blk, x_cur), np.where(swap, x_cur, x_blk)
        f_pre, f_cur, f_blk = np.where(swap, f_cur, f_pre), np.where(swap, f_blk, f_cur), np.where(swap, f_cur, f_blk)
        delta = (xtol + BRENT_RTOL * np.abs(x_cur)) / 2
        s_bis = (x_blk - x_cur) / 2
        active &= ~((f_cur == 0) | (np.abs(s_bis) < delta))
        if not active.any():
            break
        with np.errstate(divide="ignore", invalid="ignore"):
            secant = -f_cur * (x_cur - x_pre) / (f_cur - f_pre)
            d_pre = (f_pre - f_cur) / (x_pre - x_cur)
            d_blk = (f_blk - f_cur) / (x_blk - x_cur)
            quadratic = -f_cur * (f_blk * d_blk - f_pre * d_pre) / (d_blk * d_pre * (f_blk - f_pre))
        s_try = np.where(x_pre == x_blk, secant, quadratic)
        tried = (np.abs(s_pre) > delta) & (np.abs(f_cur) < np.abs(f_pre))
        short = tried & (2 * np.abs(s_try) < np.minimum(np.abs(s_pre), 3 * np.abs(s_bis) - delta))
        s_pre, s_cur = np.where(short, s_cur, s_bis), np.where(short, s_try, s_bis)
        x_pre, f_pre = np.where(active, x_cur, x_pre), np.where(active, f_cur, f_pre)
        step = np.where(np.abs(s_cur) > delta, s_cur, np.where(s_bis > 0, delta, -delta))
        x_cur = np.where(active, x_cur + step, x_cur)
        at = np.flatnonzero(active)
        f_cur[at] = f(x_cur[at], which[at])
    return x_cur


def lag_sums(values: np.ndarray, keep: np.ndarray, mean: np.ndarray, stamps: np.ndarray):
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


def dwell_sigmas(pool: NoisePool, noise: float, sums, resolution: float = 0.0) -> np.ndarray:
    """(channels,) standard deviations of a dwell's means of the ``pool``'s channels (units of
    the stream): their kept samples ``n``, pairs and lag sums ``s0``, ``s1`` (``sums``, as
    :func:`lag_sums` gives them) join the pool first, then ``max(noise, spread) / sqrt(n_eff)``
    with the pooled correlations, and the quantization floor of ``resolution`` in quadrature
    (see the module docstring). ``noise``: one sample's standard deviation (the marginal one)."""
    n, pairs, s0, s1 = (np.asarray(x) for x in sums)
    pool.add(n, pairs, s0, s1)
    phi = pool.phi()
    # The dwell's own spread. For correlated noise it reads low (the dwell's mean takes up
    # part of the noise) and ``noise`` decides: correcting it by the mean removal
    # (s0 / A(phi, n)) is unstable, A -> 0 as phi -> 1, where n_eff -> 1 is not.
    spread = np.sqrt(s0 / np.maximum(n - 1, 1))
    var = np.maximum(noise, spread) ** 2 / effective_count(phi, n)
    if resolution > 0.0:
        # The noise under the counts: the configured one, or what the readings' scatter
        # within dwells (pooled over many positions in a count) says if less. The floor
        # falls fast as the noise grows (exp(-2 pi^2 s^2 / res^2)), and the pooled figure
        # scatters with the dwells' positions, so the smaller (the larger floor) is used.
        # (One root per channel: counted readings only, none of today's bundled robots.)
        under = [noise if np.isnan(v) else min(noise, _noise_under_counts(resolution, v)) for v in pool.variance()]
        var = var + np.array([quantization_floor(resolution, u) for u in under]) ** 2
    return np.sqrt(var)
