"""What a calibration run saw, for the report: its rest poses, its identifications' decisions
and its counters (messages, dwells, window). From a bag (replayed through the node's loop,
:func:`run_of_bag`) or from a live calibrator (:func:`run_of_calibrator`, the node's)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ReportError
from ..intake.replay import ReplayResult, replay
from ..io.settings import Settings
from ..online.acceptance import Decision
from ..online.calibrator import Calibrator
from ..online.loop_types import CalibrationState
from ..online.rest_poses import RestPose


@dataclass(frozen=True)
class Identification:
    """One identification of the run: the stamp time it ran at (s; NaN if unknown) and its
    decision."""

    stamp: float
    decision: Decision


@dataclass(frozen=True)
class RunRecord:
    """``poses``: the rest poses of the window, with a starting estimate of each pose
    (``position0`` (N, 3) metres in A, ``rotation0`` (N, 3, 3) B to A) for refitting them;
    ``identifications`` in order; ``counts``: tables of counters by title (messages used and
    rejected, dwells, window decisions); ``final``: the state the run ended in (None if
    unknown); ``source``: where it came from, for the page."""

    poses: tuple[RestPose, ...]
    position0: np.ndarray
    rotation0: np.ndarray
    identifications: tuple[Identification, ...] = ()
    counts: dict[str, dict[str, int]] = field(default_factory=dict)
    final: CalibrationState | None = None
    source: str = ""

    @property
    def start(self) -> float:
        """Stamp (s) of the first rest pose's start: the page's times count from it."""
        return min(p.start for p in self.poses) if self.poses else 0.0


def _window(calibrator: Calibrator) -> tuple[tuple[RestPose, ...], np.ndarray, np.ndarray]:
    entries = list(calibrator.window.entries)
    poses = tuple(e.pose for e in entries)
    position = np.array([e.position for e in entries]).reshape(-1, 3)
    rotation = np.array([e.rotation for e in entries]).reshape(-1, 3, 3)
    return poses, position, rotation


def _counts(calibrator: Calibrator) -> dict[str, dict[str, int]]:
    counts = calibrator.extractor.summary()
    return {
        "dwells": {k: v for k, v in counts.items() if k.startswith(("dwells_", "rejected_"))},
        "samples dropped": {k: v for k, v in counts.items() if k.startswith("sample_") or k == "time_jump"},
        "window decisions": dict(calibrator.counters.window),
    }


def run_of_calibrator(calibrator: Calibrator, source: str = "node's window") -> RunRecord:
    """A snapshot of a live calibrator (cheap: take it where the calibrator is driven, build
    the report elsewhere). Its window and counters (the identifications run, accepted,
    rejected and abandoned among them); of its identifications only the last decision is kept
    by the calibrator, and its stamp is not (NaN)."""
    poses, position, rotation = _window(calibrator)
    last = calibrator.counters.last_decision
    identifications = (Identification(float("nan"), last),) if last is not None else ()
    counters = calibrator.counters
    counts = _counts(calibrator)
    counts["identifications"] = {
        "run": counters.identifications,
        "accepted": counters.accepted,
        "rejected": counters.rejected,
        "abandoned": counters.abandoned,  # made stale by a change while they ran
    }
    return RunRecord(poses, position, rotation, identifications, counts, calibrator.state, source)


def run_of_replay(out: ReplayResult, source: str = "") -> RunRecord:
    """The record of a finished replay: its window, every decision with its stamp, its
    counters."""
    poses, position, rotation = _window(out.calibrator)
    identifications = tuple(Identification(t, d) for t, d in zip(out.stamps, out.decisions))
    counts = {
        "messages used": {str(k): int(v) for k, v in sorted(out.router.accepted.items())},
        "messages rejected": {
            f"{topic}: {reason}": int(v) for (topic, reason), v in sorted(out.router.rejected.items())
        },
    }
    counts.update(_counts(out.calibrator))
    return RunRecord(poses, position, rotation, identifications, counts, out.calibrator.state, source)


def run_of_bag(bag: str | Path, settings: Settings) -> RunRecord:
    """Replay ``bag`` with ``settings`` (as ``cable-calibration replay`` does) and keep its
    record. :class:`ReportError` (or :class:`BagError`) when the bag cannot be read, lacks the
    robot's topics, carries none of its joints or sensors' readings (a recording of another
    robot), or yields no rest pose."""
    out = replay(bag, settings)
    router = out.router
    name = settings["robot.name"]
    for topic in router.topics():
        if out.router.accepted.get(topic, 0) == 0:
            why = {reason: n for (t, reason), n in router.rejected.items() if t == topic}
            what = f"the joints {list(router.joints)}" if topic == router.length_topic else "a reading of its sensors"
            raise ReportError(
                f"{bag}: no message on {topic} carries {what} of robot {name!r} (rejected: {why or 'none'}): "
                "a recording of another robot? Pass that robot's --params-file"
            )
    if len(out.calibrator.window) == 0:
        counts = out.calibrator.extractor.summary()
        raise ReportError(
            f"{bag}: no rest pose of robot {name!r} found (dwells: {counts or 'none'}): nothing to report on"
        )
    return run_of_replay(out, source=f"replay of {bag}")
