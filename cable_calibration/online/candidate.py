"""The deliberate apply step (``acceptance.auto_apply`` false): an accepted estimate is held
as the candidate instead of replacing the geometry, until ``~/apply`` installs it or
``~/reject`` drops it.

One candidate at a time: a newer accepted estimate replaces the one held. A candidate is
applied only while it is current: estimated on the geometry in use and the window
generation of now (:meth:`Calibrator.is_current`); one older than the current geometry (the
geometry was reset or another estimate installed since) is refused and dropped. Applying
goes through the calibrator's own :meth:`~Calibrator.install`, so an applied candidate is
exactly what ``auto_apply`` would have installed. (The ``candidate.*`` parameters that show it
are laid out by :func:`cable_calibration.io.published.held_candidate_values`.)"""

from __future__ import annotations

from dataclasses import dataclass

from .acceptance import Decision
from .calibrator import Calibrator
from .loop_types import CalibrationState, Outcome


@dataclass(frozen=True)
class Candidate:
    """An accepted outcome waiting, the decision that accepted it, and the state applying it
    would make (figures and standard deviations in the layouts of the current state)."""

    outcome: Outcome
    decision: Decision
    state: CalibrationState


class CandidateHolder:
    """The candidate of one calibrator (see the module docstring)."""

    def __init__(self, calibrator: Calibrator):
        self.calibrator = calibrator
        self.held: Candidate | None = None

    def offer(self, outcome: Outcome) -> Decision:
        """Judge an outcome as :meth:`Calibrator.apply` does, without installing it; an
        accepted one becomes the candidate (replacing any held)."""
        decision = self.calibrator.apply(outcome, install=False)
        if decision.accepted:
            self.held = Candidate(outcome, decision, self.calibrator.state_of(outcome))
        return decision

    def apply(self) -> tuple[bool, str]:
        """Install the candidate: (True, what changed) or (False, why not)."""
        held = self.held
        if held is None:
            return False, "no candidate to apply"
        self.held = None
        if not self.calibrator.is_current(held.outcome.job):
            return False, (
                f"candidate of stamp {held.outcome.job.stamp:.3f} refused and dropped: it was estimated "
                "on a geometry or window that has changed since (reset or another update); "
                "wait for the next estimate"
            )
        before = self.calibrator.state
        self.calibrator.install(held.outcome)
        return True, (
            f"applied the candidate of stamp {held.outcome.job.stamp:.3f} ({held.state.poses_used} poses) "
            f"over the {before.status} geometry: {held.decision.summary}"
        )

    def reject(self) -> tuple[bool, str]:
        """Drop the candidate: (True, which) or (False, 'no candidate')."""
        held, self.held = self.held, None
        if held is None:
            return False, "no candidate to reject"
        return True, f"rejected the candidate of stamp {held.outcome.job.stamp:.3f}; the geometry stays"

    def clear(self) -> None:
        self.held = None
