"""Creeping encoder offsets: a rate per cable, so that the geometry follows a cable that
settles (a new polymer cable, a spliced steel one) instead of averaging it over the window.

Model: cable i's offset drifts linearly in stamp time, ``rho_i(t) = rho_i(now) + r_i (t -
now)`` (``r_i`` in metres per second). A reading ``q`` taken at ``t`` then says ``l = q +
rho_i(t)``, so the reading "as if taken now" is ``q + r_i (t - now)``: with the readings so
corrected, the identification sees a robot that does not change, and its offsets are those
of ``now``.

The rates are estimated where the window shows them: at a fit's solution, each pose's
projected residual ``z_k`` (:func:`~cable_calibration.estimation.observability.projected_residuals`)
is regressed on the geometry's columns ``F_k`` and on the offsets' columns times ``t_k -
now`` (the Gauss-Newton step of the model with rates, the poses eliminated). A cable's
rate is tracked once it is significant on its own (:data:`START_Z` standard deviations, and
a drop of the chi-square significant at :data:`START_P`; cables are taken in one at a time,
since a creep of every cable alike is nearly a pose change) and dropped when it no longer is
(:data:`STOP_Z`). A new rate must agree (within 3 standard deviations) with the rate of the
older three quarters of the window: a step change in the last poses looks like a ramp over the whole window, but
not over its older part.

Why rates and not a forgetting window: at dwell-level noise the offsets are known to a few
micrometres from a full window, and a creep of 0.02 mm per pose moves an offset 1 mm over a
window of 100 poses; a window short enough to follow that (a handful of poses) would not
determine the other 39 parameters. A rate costs one parameter per creeping cable and keeps
the whole window's information (measured in ``bench/change.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2 as chi2_distribution

from ..estimation.observability import projected_residuals
from ..model.geometry import N_CABLES, FrameConvention, Geometry
from ..model.measurement import Observations

START_Z = 5.0  # a rate is tracked once it is this many standard deviations from 0 ...
START_P = 1e-6  # ... and it lowers the chi-square significantly at this level
STOP_Z = 2.0  # a tracked rate within this many standard deviations of 0 is dropped


def corrected(obs: Observations, stamps: np.ndarray, now: float, rates: np.ndarray) -> Observations:
    """The readings as if taken at ``now`` (s) under offsets creeping at ``rates`` (m,; m/s):
    ``q + r (t - now)`` for a reading taken at ``stamps`` (N,; s)."""
    rates = np.asarray(rates, dtype=float)
    if not np.any(rates):
        return obs
    shift = (np.asarray(stamps, dtype=float) - now)[:, None] * rates[None, :]
    values = obs.values.copy()
    values[:, : obs.n_cables] = obs.readings + shift
    return obs.with_values(values)


def advanced(geometry: Geometry, rates: np.ndarray, seconds: float) -> Geometry:
    """``geometry`` with its offsets moved on by ``rates`` (m/s) for ``seconds``."""
    rates = np.asarray(rates, dtype=float)
    if not rates.any() or seconds == 0:
        return geometry
    return geometry.replace(offsets=geometry.offsets + rates * seconds)


@dataclass(frozen=True)
class RateEstimate:
    """Offset rates (m,; m/s) with their standard deviations, and which are tracked."""

    rates: np.ndarray
    std: np.ndarray
    tracked: np.ndarray  # (m,) bool

    @classmethod
    def none(cls, n_cables: int = N_CABLES) -> "RateEstimate":
        return cls(np.zeros(n_cables), np.full(n_cables, np.nan), np.zeros(n_cables, dtype=bool))

    def describe(self) -> str:
        """The tracked creeps in words (per hour of stamp time)."""
        parts = [
            f"cable {i + 1} offset creeping {self.rates[i] * 3.6e6:+.3f} mm/h +- {self.std[i] * 3.6e6:.3f}"
            for i in np.flatnonzero(self.tracked)
        ]
        return "; ".join(parts)


def estimate_rates(
    geometry: Geometry,
    obs: Observations,
    position: np.ndarray,
    rotation: np.ndarray,
    stamps: np.ndarray,
    now: float,
    convention: FrameConvention,
    rates: np.ndarray,
    tracked: np.ndarray,
) -> RateEstimate:
    """The offset rates the residuals of a fit show (see the module docstring). ``geometry``,
    ``position``/``rotation``: the fit of ``obs`` corrected with ``rates`` (m/s); ``stamps``
    (N,; s): when each pose was read; ``tracked``: which rates were tracked. Returns the
    rates after the correction, and which to track."""
    m = geometry.n_cables
    regression = _RateRegression(geometry, obs, position, rotation, stamps, now, convention)
    rates = np.asarray(rates, dtype=float)
    chosen = _chosen_cables(regression, rates, [int(i) for i in np.flatnonzero(tracked)], m)
    _, step, std = regression.solve(chosen)
    new = np.zeros(m)
    sd = np.full(m, np.nan)
    for k, cable in enumerate(chosen):
        new[cable], sd[cable] = rates[cable] + step[k], std[k]
    # A tracked rate that is no longer significant is dropped.
    keep = np.array([i in chosen and abs(new[i]) > STOP_Z * sd[i] for i in range(m)])
    return RateEstimate(np.where(keep, new, 0.0), sd, keep)


class _RateRegression:
    """The model with rates, linearized at a fit's solution with the poses eliminated: each
    pose's projected residual ``z_k`` regressed on the geometry's columns ``F_k`` and on the
    offsets' columns times ``t_k - now``."""

    def __init__(self, geometry: Geometry, obs: Observations, position, rotation, stamps, now: float, convention):
        lay = geometry.layout
        free = convention.free(lay)
        z, factors = projected_residuals(geometry, position, rotation, obs.values, obs.sigmas, obs.stretch)
        stamps = np.asarray(stamps, dtype=float)
        dt = (stamps - now)[:, None, None]
        self.base = factors[:, :, free].reshape(-1, len(free))
        self.ramps = (factors[:, :, lay.offsets] * dt).reshape(-1, geometry.n_cables)
        self.z = z.reshape(-1)
        self.n_free = len(free)
        t = np.repeat(stamps, z.shape[1])
        self.older = t <= np.quantile(stamps, 0.75)  # rows of the older three quarters of the poses

    def solve(self, cables: list[int], rows=slice(None)):
        """The step of the model with rates for ``cables`` (on ``rows``): (its chi-square,
        rate steps, stds)."""
        x = np.hstack([self.base, self.ramps[:, cables]])[rows]
        y = self.z[rows]
        info = x.T @ x
        try:
            cov = np.linalg.inv(info)
        except np.linalg.LinAlgError:
            return np.inf, np.zeros(len(cables)), np.full(len(cables), np.inf)
        step = cov @ (x.T @ y)
        chi2 = float(np.sum((y - x @ step) ** 2))
        p = self.n_free
        return chi2, step[p:], np.sqrt(np.maximum(np.diag(cov)[p:], 0.0))


def _chosen_cables(regression: _RateRegression, rates: np.ndarray, chosen: list[int], m: int) -> list[int]:
    """The cables whose rates are tracked: ``chosen`` (those tracked), and more taken in one
    at a time, each where its rate is significant on its own and agrees with the older
    poses'. Uniform creep of every cable is nearly a pose change (the platform drops a
    little): a rate per cable is poorly determined when all are fitted at once."""
    current = regression.solve(chosen)[0]
    while len(chosen) < m:
        trials = [(regression.solve(chosen + [i]), i) for i in range(m) if i not in chosen]
        (chi2, step, std), cable = min(trials, key=lambda t: t[0][0])
        z_new = abs(rates[cable] + step[-1]) / max(std[-1], 1e-300)
        if not (current - chi2 > chi2_distribution.isf(START_P, 1) and z_new > START_Z):
            break
        # A creep shows over the whole window; a step at its end (a change under way, the
        # change detector's business) looks like a ramp too, but not in the older poses.
        _, early, early_std = regression.solve(chosen + [cable], regression.older)
        rate, early_rate = rates[cable] + step[-1], rates[cable] + early[-1]
        if not abs(early_rate - rate) < 3 * np.hypot(early_std[-1], std[-1]):
            break
        chosen.append(cable)
        current = chi2
    return chosen
