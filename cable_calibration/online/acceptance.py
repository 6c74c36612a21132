"""When a new estimate may replace the geometry the controller uses.

A new estimate is accepted only if it converged, is identifiable and well conditioned, its
standard deviations are small enough, it explains held-out window poses at least as well as
the current geometry, and it stays within bounds of the nominal. Otherwise the current
geometry stays, and the reasons say why.

"At least as well" is judged paired, pose by pose, on poses neither geometry was fitted on
(at least ``min_holdout`` of them): each pose scores the fit's own robust cost (the sum over
its residuals of the loss, unbounded: a grossly wrong geometry scores worse than a slightly
wrong one, where a capped chi-square would score both at the cap), and the mean difference
must not exceed ``holdout_tolerance`` standard errors of that mean. Once both geometries are
at the noise level, which is better on a dozen poses is a coin toss; a demand for a strict
improvement would then refuse every further update, and with it the smaller standard
deviations that more poses bring.

Significance is not size: two geometries whose held-out poses differ by micrometres can
differ "significantly" when their score differences are all alike. So a worse score is a
reason to refuse only when it is also felt: when the platform poses the two geometries give
for the held-out readings differ by more than ``negligible_position`` (rms, metres) or
``negligible_rotation`` (rms, radians), what a controller using them would see.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.geometry import Geometry
from ..estimation.identification import IdentificationResult
from ..setting import setting


@dataclass(frozen=True)
class AcceptanceRules:
    """``holdout_fraction``: share of the window held out of the trial fit (at least
    ``min_holdout`` poses). ``max_condition``:
    of the column-scaled identification Jacobian. ``max_std``: largest standard deviation of a
    length (m). ``max_deviation``: largest change of a length (a coordinate, an offset, a
    radius) from the nominal (m); the other parameters' bounds are their sensors' settings
    (:meth:`~..model.sensors.Sensor.deviation_bounds`). ``holdout_tolerance``:
    how many standard errors worse than the current geometry the new one may score on the
    held-out poses (0: no worse on average). ``misfit_factor`` and ``misfit_gain``: when a
    fit's noise scales show a model error, and how much better on held-out poses it must
    then be (see :func:`judge`)."""

    holdout_fraction: float = setting(
        0.2, "", "Share of the window held out to validate a new estimate.", low=0.0, high=0.5, high_open=True
    )
    max_condition: float = setting(
        1e5,
        "",
        "Largest condition number of the scaled identification Jacobian (data alone) accepted.",
        low=0.0,
        low_open=True,
    )
    max_std: float = setting(5e-3, "m", "Largest standard deviation of a length accepted.", low=0.0, low_open=True)
    max_deviation: float = setting(
        0.15, "m", "Largest change of a coordinate or offset from the nominal accepted.", low=0.0, low_open=True
    )
    holdout_tolerance: float = setting(
        2.0,
        "stderr",
        "A new estimate may score this many standard errors worse than the current on held-out poses.",
        low=0.0,
    )
    min_holdout: int = setting(
        3,
        "poses",
        "Fewest held-out poses (not fitted by the current geometry) a new estimate is validated on; an identification "
        "waits for twice as many new poses (half go into the fit).",
        low=2,
    )
    negligible_position: float = setting(
        5e-5,
        "m",
        "Held-out platform positions that move less than this (rms) between two geometries: a worse score is not felt "
        "(below a calibrated robot's own accuracy).",
        low=0.0,
    )
    max_holdout_excess: float = setting(
        10.0,
        "",
        "A new estimate's mean held-out score may be at most this multiple of what the noise and its own uncertainty "
        "explain; above, the poses show a robot neither geometry describes (a change under way).",
        low=1.0,
    )
    negligible_rotation: float = setting(
        5e-5,
        "rad",
        "Held-out platform orientations that turn less than this (rms) between two geometries: a worse score is not "
        "felt (0.003 deg).",
        low=0.0,
    )
    misfit_factor: float = setting(
        2.0,
        "",
        "A sensor group whose residuals exceed its dwells' noise by this factor shows a model error (reported, and "
        "judged by acceptance.misfit_gain).",
        low=1.0,
    )
    misfit_gain: float = setting(
        0.1,
        "",
        "With a model error, a new estimate is installed (with its rescaled uncertainty and a warning) only if its "
        "held-out mean chi-square beats the current by this fraction.",
        low=0.0,
        high=1.0,
        high_open=True,
    )


@dataclass(frozen=True)
class HoldoutScore:
    """Mean score (robust cost) per held-out pose under the new and the current geometry,
    the standard error of their paired difference (NaN when nothing was held out), and how
    far the held-out platform poses move from the current geometry to the new one (rms:
    ``position_shift`` metres, ``rotation_shift`` radians; NaN when not computed).
    ``expected``: the mean score a held-out pose would have under the new estimate from the
    noise and the estimate's own uncertainty, ``2 + trace(F Sigma F')`` per pose (2: the
    residual dimensions a pose leaves; F its information factor, Sigma the covariance)."""

    new: float
    current: float
    stderr: float
    count: int
    position_shift: float = float("nan")
    rotation_shift: float = float("nan")
    expected: float = float("nan")  # mean score per held-out pose the noise and the new estimate's uncertainty explain

    @classmethod
    def of(
        cls,
        new: np.ndarray,
        current: np.ndarray,
        position_shift: float = float("nan"),
        rotation_shift: float = float("nan"),
        expected: float = float("nan"),
    ) -> "HoldoutScore":
        new, current = np.asarray(new, dtype=float), np.asarray(current, dtype=float)
        diff = new - current
        stderr = float(np.std(diff, ddof=1) / np.sqrt(len(diff))) if len(diff) > 1 else float("inf")
        return cls(
            float(np.mean(new)),
            float(np.mean(current)),
            stderr,
            len(diff),
            float(position_shift),
            float(rotation_shift),
            float(expected),
        )

    @classmethod
    def none(cls) -> "HoldoutScore":
        nan = float("nan")
        return cls(nan, nan, nan, 0)

    def felt(self, rules: "AcceptanceRules") -> bool:
        """Do the held-out poses move enough between the two geometries for a controller to
        feel it? (True when the shifts are unknown.)"""
        if not (np.isfinite(self.position_shift) and np.isfinite(self.rotation_shift)):
            return True
        return self.position_shift > rules.negligible_position or self.rotation_shift > rules.negligible_rotation


@dataclass(frozen=True)
class Decision:
    """Whether an estimate replaces the current geometry, the reasons (each rule that failed,
    or "all checks passed"), and the held-out score it was judged on. It stays an object
    until it is printed (:attr:`summary`)."""

    accepted: bool
    reasons: tuple[str, ...]
    holdout: HoldoutScore
    warnings: tuple[str, ...] = ()  # what an accepted estimate's user should know (a model error)

    @property
    def summary(self) -> str:
        head = "accepted" if self.accepted else "rejected"
        text = f"{head}: " + "; ".join(self.reasons)
        h = self.holdout
        if h.count:
            text += f" (held-out mean score {h.new:.3g} vs current {h.current:.3g}, {h.count} poses"
            if np.isfinite(h.position_shift):
                text += f"; poses move {h.position_shift * 1e3:.3g} mm, {np.rad2deg(h.rotation_shift):.2g} deg rms"
            text += ")"
        if self.warnings:
            text += "; warning: " + "; ".join(self.warnings)
        return text


def _margin(tolerance: float, stderr: float) -> float:
    """How much worse (mean chi-square per held-out pose) a new estimate may score: ``tolerance``
    standard errors; none at tolerance 0, even where the standard error is unknown (inf, one
    held-out pose) or zero (identical differences). (Too few held-out poses are refused
    before it comes to this: see ``min_holdout``.)"""
    return tolerance * stderr if tolerance > 0 else 0.0


def judge(
    result: IdentificationResult,
    nominal: Geometry,
    rules: AcceptanceRules,
    holdout: HoldoutScore,
    misfit: str | None = None,
) -> Decision:
    """Apply the rules to a finished identification and its held-out score. ``misfit``: the
    description of a model error the fit showed (residuals above the dwells' noise by more
    than ``rules.misfit_factor``), or None. A fit with a misfit is installed -- with the
    uncertainty its rescaled noise gives, and a warning -- only if it explains the held-out
    poses better than the current geometry by ``rules.misfit_gain`` (a practical margin,
    not a coin toss between two wrong models)."""
    reasons, warnings = _misfit_reasons(rules, holdout, misfit)
    if not result.success:
        reasons.append(f"identification {result.status.value}: {result.message}")
    if not result.condition_number <= rules.max_condition:
        reasons.append(f"ill-conditioned window: condition {result.condition_number:.3g} > {rules.max_condition:.3g}")
    length_std = result.std[result.geometry.layout.length_indices]  # coordinates, offsets and pulley radii, metres
    if not np.max(length_std) <= rules.max_std:
        reasons.append(f"standard deviation {np.max(length_std) * 1e3:.3g} mm > {rules.max_std * 1e3:.3g} mm")
    if rules.holdout_fraction > 0:
        reasons += _holdout_reasons(rules, holdout)
    reasons += _bounds_reasons(result.geometry, nominal, rules)
    if reasons and misfit is not None and not any(misfit in r for r in reasons):
        reasons.append(misfit)  # the cause, beside the symptom another rule saw
    if reasons:
        return Decision(False, tuple(reasons), holdout, ())
    return Decision(True, ("all checks passed",), holdout, warnings)


def _misfit_reasons(rules: AcceptanceRules, holdout: HoldoutScore, misfit: str | None):
    """Why a fit with a model error is refused (no practical gain on the held-out poses, or
    none to show one), and the warning it is installed with otherwise."""
    if misfit is None:
        return [], ()
    if rules.holdout_fraction > 0 and holdout.count and np.isfinite(holdout.new):
        if not holdout.new <= (1.0 - rules.misfit_gain) * holdout.current:
            gain = f"mean score {holdout.new:.3g} vs {holdout.current:.3g}, {rules.misfit_gain:.0%} better needed"
            return [f"{misfit}; and no practical gain on held-out poses ({gain})"], (misfit,)
        return [], (misfit,)
    # No held-out poses to show a practical gain: a misfit estimate is not installed.
    return [f"{misfit}; and no held-out poses to show a practical gain"], ()


def _holdout_reasons(rules: AcceptanceRules, holdout: HoldoutScore) -> list[str]:
    """Why the held-out poses do not validate the new estimate (none: they do)."""
    if holdout.count == 0:
        return ["no pose the current geometry was not fitted on: nothing to validate a new estimate with"]
    if holdout.count < rules.min_holdout:
        needed = f"at least {rules.min_holdout} are needed to validate a new estimate"
        return [f"only {holdout.count} held-out poses: {needed}"]
    if not np.isfinite(holdout.new):
        return ["held-out poses could not be evaluated"]
    if np.isfinite(holdout.expected) and holdout.new > rules.max_holdout_excess * holdout.expected:
        scores = f"mean score {holdout.new:.3g} per pose, {holdout.expected:.2g} expected"
        why = f"({scores} from the noise and the estimate's uncertainty): the robot may be changing"
        return [f"held-out poses not explained {why}"]
    worse = holdout.new - holdout.current
    if worse > _margin(rules.holdout_tolerance, holdout.stderr) and holdout.felt(rules):
        known = 0 < holdout.stderr < np.inf
        how_much = f"{worse / holdout.stderr:.1f} standard errors" if known else "standard error unknown"
        return [
            f"explains held-out poses worse than the current geometry (mean score {holdout.new:.3g} vs "
            f"{holdout.current:.3g}, {how_much})"
        ]
    return []


def _bounds_reasons(geometry: Geometry, nominal: Geometry, rules: AcceptanceRules) -> list[str]:
    """Why ``geometry`` is out of the bounds around the nominal (none: it is within): its
    lengths (``max_deviation``), and each block a sensor bounds (the inclinometers' gamma,
    biases and scales: their own settings)."""
    lay = geometry.layout
    delta = geometry.to_vector() - nominal.to_vector()
    reasons = []
    lengths = np.abs(delta[lay.deviation_indices])
    if lengths.max() > rules.max_deviation:
        far = f"{lengths.max() * 1e3:.1f} mm from the nominal > {rules.max_deviation * 1e3:.0f} mm"
        reasons.append(f"out of bounds: {far}")
    for sensor in nominal.sensors.others:
        for block, limit, words in sensor.deviation_bounds():
            where = lay.slice(block)
            if where is None:
                continue
            change = delta[where]
            largest = float(change[0]) if change.size == 1 else float(np.max(np.abs(change)))  # a lone one signed
            if abs(largest) > limit:
                unit = lay.units[where.start]
                reasons.append(f"out of bounds: {words} {largest:.3g}{' ' + unit if unit else ''} from the nominal")
    return reasons
