"""What the node says on ``/diagnostics``: a level, a reason and the figures behind it,
computed from a plain snapshot of the node (:class:`DiagnosticInputs`), so that each level can
be checked on constructed inputs."""

from __future__ import annotations

from dataclasses import dataclass, field

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from ..online.acceptance import Decision

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


@dataclass(frozen=True)
class DiagnosticInputs:
    """A snapshot of the node. ``ages``: seconds since the last message on each topic (None:
    none yet), in topic order. ``condition``/``log_det``: the window's (None: no window
    index). ``pending``: identifications queued or running. ``active``: the lifecycle state
    is active (else the node neither listens nor identifies)."""

    ages: dict[str, float | None]
    silent_after: float
    window_poses: int
    min_poses: int
    waiting_for: str
    status: str = "nominal"
    condition: float | None = None
    log_det: float | None = None
    max_condition: float = float("inf")
    last_decision: Decision | None = None
    identifications: int = 0
    accepted: int = 0
    rejected: int = 0
    abandoned: int = 0
    pending: int = 0
    received: dict[str, int] = field(default_factory=dict)
    rejected_messages: dict[tuple[str, str], int] = field(default_factory=dict)
    rest: dict[str, int] = field(default_factory=dict)
    window: dict[str, int] = field(default_factory=dict)
    changes_detected: int = 0
    last_change: str = ""
    change_notice: str = ""  # a change found or resolved that a person should hear of, until the next quiet update
    active: bool = True


def collect(
    calibrator,
    router,
    last_arrival: dict[str, float],
    received: dict[str, int],
    now: float,
    silent_after: float,
    pending: int,
    active: bool = True,
) -> DiagnosticInputs:
    """The snapshot of a running calibrator and router (``last_arrival``: monotonic time of
    the last message per topic; ``now`` on the same clock)."""
    topics = list(router.topics())
    index = calibrator.window.indices()
    counters = calibrator.counters
    return DiagnosticInputs(
        ages={t: (now - last_arrival[t]) if t in last_arrival else None for t in topics},
        silent_after=silent_after,
        window_poses=len(calibrator.window),
        min_poses=calibrator.poses_needed(),
        waiting_for=calibrator.waiting_for(),
        status=calibrator.state.status,
        condition=index.condition if index is not None else None,
        log_det=index.log_det if index is not None else None,
        max_condition=calibrator.rules.max_condition,
        last_decision=counters.last_decision,
        identifications=counters.identifications,
        accepted=counters.accepted,
        rejected=counters.rejected,
        abandoned=counters.abandoned,
        pending=pending,
        received={t: received.get(t, 0) for t in topics},
        rejected_messages=dict(router.rejected),
        rest=dict(calibrator.extractor.summary()),
        window=dict(counters.window),
        changes_detected=calibrator.state.changes_detected,
        last_change=calibrator.state.last_change,
        change_notice=calibrator.change_notice,
        active=active,
    )


def level_and_message(d: DiagnosticInputs) -> tuple[int, str]:
    """ERROR: no data, or a sensor silent while others talk. WARN: every sensor quiet (robot
    off, bag ended), a change of the robot found or just resolved, too few poses, an
    ill-conditioned window, a rejected estimate, an estimate installed with a warning (a
    model error). Else OK. Inactive (a lifecycle manager's choice): OK, saying so."""
    if not d.active:
        return OK, f"inactive: not listening, the {d.status} geometry held"
    topics = list(d.ages)
    never = [t for t, age in d.ages.items() if age is None]
    silent = [t for t, age in d.ages.items() if age is not None and age > d.silent_after]
    if len(never) == len(topics):
        return ERROR, "no data on " + ", ".join(topics)
    if never or (silent and len(silent) < len(topics)):
        return ERROR, "sensor silent: " + ", ".join(never + silent)
    if len(silent) == len(topics):
        return WARN, "no data for a while on any topic (robot off or bag ended)"
    if d.change_notice:
        return WARN, d.change_notice
    if d.window_poses < d.min_poses:
        return WARN, d.waiting_for
    if d.condition is not None and d.condition > d.max_condition:
        return WARN, f"ill-conditioned window (condition {d.condition:.3g})"
    decision = d.last_decision
    if decision is not None and not decision.accepted:
        return WARN, f"estimate rejected: {decision.summary}"
    if decision is not None and decision.warnings:
        return WARN, f"estimate installed with a warning: {'; '.join(decision.warnings)}"
    message = f"{d.status}; {decision.summary if decision is not None else d.waiting_for}"
    if d.rejected_messages:
        message += f"; {sum(d.rejected_messages.values())} messages rejected"
    return OK, message


def status_values(d: DiagnosticInputs) -> dict[str, str]:
    values = {
        "status": d.status,
        "active": d.active,
        "window_poses": d.window_poses,
        "window_condition": f"{d.condition:.4g}" if d.condition is not None else "n/a",
        "window_log_det": f"{d.log_det:.4g}" if d.log_det is not None else "n/a",
        "identifications": d.identifications,
        "accepted": d.accepted,
        "rejected": d.rejected,
        "abandoned": d.abandoned,
        "last_decision": d.last_decision.summary if d.last_decision is not None else "",
        "identification_running": d.pending > 0,
        "identifications_pending": d.pending,
        "changes_detected": d.changes_detected,
        "last_change": d.last_change,
    }
    for t, n in d.received.items():
        values[f"received {t}"] = n
    for (t, reason), n in sorted(d.rejected_messages.items()):
        values[f"rejected {t} {reason}"] = n
    for k, n in d.rest.items():
        values[f"rest {k}"] = n
    for k, n in sorted(d.window.items()):
        values[f"window {k}"] = n
    return {k: str(v) for k, v in values.items()}


def diagnostic_status(d: DiagnosticInputs, name: str, hardware_id: str) -> DiagnosticStatus:
    """The status message (``name``: "node_name: task", by convention)."""
    level, message = level_and_message(d)
    status = DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id)
    status.values = [KeyValue(key=k, value=v) for k, v in status_values(d).items()]
    return status
