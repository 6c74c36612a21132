"""What a closed loop did for the platform: the true position error at each task target
reached, and its course (per minute of simulated time, before and after calibration, at
steady state, after a change and how long it took to recover).

Each :class:`TargetError` is one target reached: its stamp (s, simulated time: the start of
its dwell), the distance (m) between the target's position and the platform's true position
while it dwelt there, and the version of the geometry its move was computed on
(``calibration.updates``: 0 is the nominal). :func:`summarize` reads the course off a run;
every figure is a median over the targets it names, measured, never assumed.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..io.atomic import atomic_write

STEADY_TARGETS = 20  # the steady state: the median of the last this many targets before the change (or the end)
RECOVERY_RUN = 3  # recovered at the first target of a run of this many within 2 x the steady state


@dataclass(frozen=True)
class TargetError:
    stamp: float
    error_m: float
    geometry_version: int


@dataclass(frozen=True)
class LoopSummary:
    """The course of a run (m; NaN where it did not happen): ``before`` (the nominal's
    targets), ``first`` (those of the first accepted geometry), ``steady``, ``after_change``
    (the largest after the change, before recovery), and ``recovery_targets`` and
    ``recovery_s`` (from the change to the first target of a run of :data:`RECOVERY_RUN`
    within twice the steady state; -1: not recovered), ``first_version_stamp`` (s, when the
    first accepted geometry was first used)."""

    before: float
    first: float
    steady: float
    after_change: float
    recovery_targets: int
    recovery_s: float
    first_version_stamp: float


def _median(values) -> float:
    values = [v for v in values]
    return float(np.median(values)) if values else float("nan")


def summarize(targets: list[TargetError], change_stamp: float | None = None) -> LoopSummary:
    """The course of ``targets`` (in order), a change of the robot at ``change_stamp`` (s) if any."""
    before = _median(t.error_m for t in targets if t.geometry_version == 0)
    calibrated = [t for t in targets if t.geometry_version > 0]
    first_version = calibrated[0].geometry_version if calibrated else None
    first = _median(t.error_m for t in calibrated if t.geometry_version == first_version)
    ahead = [t for t in calibrated if change_stamp is None or t.stamp < change_stamp]
    steady = _median(t.error_m for t in ahead[-STEADY_TARGETS:])
    after = [t for t in targets if change_stamp is not None and t.stamp >= change_stamp]
    recovered = -1
    for k in range(len(after) - RECOVERY_RUN + 1):
        if all(t.error_m <= 2.0 * steady for t in after[k : k + RECOVERY_RUN]):
            recovered = k
            break
    peak = max((t.error_m for t in after[: recovered if recovered >= 0 else None]), default=float("nan"))
    return LoopSummary(
        before=before,
        first=first,
        steady=steady,
        after_change=peak,
        recovery_targets=recovered + 1 if recovered >= 0 else -1,
        recovery_s=after[recovered].stamp - change_stamp if recovered >= 0 else -1.0,
        first_version_stamp=calibrated[0].stamp if calibrated else float("nan"),
    )


def per_minute(targets: list[TargetError], start: float) -> list[tuple[int, int, float, list[int]]]:
    """(minute, targets, median error m, geometry versions used) for each minute of simulated
    time from ``start`` (s) in which targets were reached."""
    rows: dict[int, list[TargetError]] = {}
    for t in targets:
        rows.setdefault(int((t.stamp - start) // 60.0), []).append(t)
    return [
        (minute, len(ts), _median(t.error_m for t in ts), sorted({t.geometry_version for t in ts}))
        for minute, ts in sorted(rows.items())
    ]


def write_errors(path: str | Path, targets: list[TargetError]) -> None:
    """``{"targets": [{"stamp": s, "error_m": e, "geometry_version": k}, ...]}`` at ``path``."""
    entries = [{"stamp": t.stamp, "error_m": t.error_m, "geometry_version": t.geometry_version} for t in targets]
    atomic_write(path, json.dumps({"targets": entries}, indent=1) + "\n")


def read_errors(path: str | Path) -> list[TargetError]:
    """The targets of an errors file (:func:`write_errors`)."""
    data = json.loads(Path(path).read_text())
    return [TargetError(float(t["stamp"]), float(t["error_m"]), int(t["geometry_version"])) for t in data["targets"]]
