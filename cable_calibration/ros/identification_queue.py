"""The node's identifications: one at a time in the identification process (:mod:`.worker`),
``~/calibrate_now`` calls queued behind it, and each result handed back to the executor.

Each ``~/calibrate_now`` call gets its own job, prepared when the process is free, from the
window and geometry of then, and is answered with that job's decision; a scheduled
identification starts only when nothing is running or queued. A result comes back on the
process's reader thread and is handed to the executor (:class:`~.handover.Handover`) before
anything is touched. What a finished job changes (the decision installed or held, the state
saved, the parameters published) is the node's: :class:`IdentificationQueue` hands the
outcome to its ``install``.

Every method but the worker's result callback runs on the node's executor thread.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, replace
from typing import Callable

from rclpy.task import Future

from ..online.calibrator import Calibrator
from ..online.loop_types import Job, Outcome
from .handover import Handover
from .worker import IdentificationProcess, WorkerBusy

# install(outcome, started): an outcome of the running job (its ``job`` given back) and when
# the job started (time.monotonic(), s); returns (accepted, what was decided) for whoever waits.
Install = Callable[[Outcome, float], "tuple[bool, str]"]


@dataclass
class Running:
    """The identification in the worker: its job and who waits for its decision (a
    ``~/calibrate_now`` call; None for a scheduled one). ``started``: monotonic seconds."""

    seq: int
    job: Job
    started: float
    waiter: Future | None


class IdentificationQueue:
    """The identifications of ``node`` (see the module docstring). ``active()``: whether the
    node is active (else nothing starts, and a result that comes is discarded);
    ``install``: what a finished job's outcome does (:data:`Install`). :meth:`open` at
    *configure* starts the worker for a calibrator, :meth:`close` at *cleanup* ends it."""

    def __init__(self, node, active: Callable[[], bool], install: Install):
        self._log = node.get_logger()
        self._active = active
        self._install = install
        self._finished = Handover(node, self._on_finished)
        self._calibrator: Calibrator | None = None
        self._worker: IdentificationProcess | None = None
        self.running: Running | None = None
        self._queued: deque[Future] = deque()

    @property
    def pid(self) -> int | None:
        """The identification process's id (None: not running)."""
        return self._worker.pid if self._worker is not None else None

    def open(self, calibrator: Calibrator) -> None:
        """Start the worker for ``calibrator`` (its imports take a second: now, not at the
        first job)."""
        self._calibrator = calibrator
        self._worker = IdentificationProcess(
            lambda seq, outcome, error: self._finished.put((seq, outcome, error)), self._log
        )
        self._worker.start()

    def close(self) -> None:
        """End the worker; a running identification is abandoned (its result, should it
        still come, is logged as given up)."""
        if self._worker is not None:
            self._worker.close()
            self._worker = None
        self.running = None
        self._calibrator = None

    def pending(self) -> int:
        """Identifications running or queued."""
        return (self.running is not None) + len(self._queued)

    def start_if_due(self) -> None:
        """A scheduled identification, if nothing is running or queued and the calibrator's
        schedule says one is due (the node asks at each cable-length message)."""
        if self.pending() == 0 and self._calibrator.due():
            self._start(None)

    def request(self) -> Future:
        """Queue a ``~/calibrate_now`` call; the future gets (success, message) of its job."""
        waiter = Future()
        self._queued.append(waiter)
        self._start_next()
        return waiter

    def stop(self) -> None:
        """At *deactivate*: answer the queued calls; whoever waits for the running one is
        answered now (its result will be discarded)."""
        while self._queued:
            self._queued.popleft().set_result((False, "the node was deactivated: no identification"))
        if self.running is not None and self.running.waiter is not None:
            why = "the node was deactivated: the running identification's result is discarded"
            self.running.waiter.set_result((False, why))
            self.running = replace(self.running, waiter=None)

    def abandon_stale(self, reason: str) -> bool:
        """Give up the running identification if the calibrator would judge its result stale
        (its window generation or geometry is no longer the calibrator's: a change was found or
        resolved while it ran): the worker's process is replaced at once, the abandonment is
        logged and counted (``counters.abandoned``), whoever waits is answered, and the queued
        calls start. ``reason``: why, in words ("change found"). Returns whether one was
        abandoned (not if none runs, it is current, or its result is already on its way: that
        one is judged stale when it comes)."""
        running = self.running
        if running is None or self._calibrator.is_current(running.job):
            return False
        if self._worker.abandon() != running.seq:
            return False
        self.running = None
        self._calibrator.counters.abandoned += 1
        seconds = time.monotonic() - running.started
        poses = len(running.job.observations)
        self._log.warning(
            f"identification abandoned: {reason} (identification {running.seq} on {poses} poses, {seconds:.1f} s in; "
            f"its result would be stale)"
        )
        if running.waiter is not None:
            running.waiter.set_result((False, f"identification abandoned: {reason}; its result would be stale"))
        self._start_next()
        return True

    def _start(self, waiter: Future | None) -> None:
        """Start an identification in the (idle) worker; ``waiter`` gets (success, message)."""
        cal = self._calibrator
        n, need = len(cal.window), cal.poses_needed()
        try:
            job = cal.prepare() if waiter is None or n >= need else None
            if job is None:
                if waiter is not None:
                    waiter.set_result((False, f"not enough poses: {n} in the window, {need} needed"))
                return
            seq = self._worker.submit(job)
        except (OSError, RuntimeError, ValueError, WorkerBusy) as err:  # no worker, or a surprise: logged, never fatal
            self._log.error(f"identification not started: {type(err).__name__}: {err}")
            if waiter is not None:
                waiter.set_result((False, f"identification not started: {err}"))
            return
        self.running = Running(seq, job, time.monotonic(), waiter)

    def _start_next(self) -> None:
        while self._active() and self.running is None and self._queued:
            self._start(self._queued.popleft())

    def _on_finished(self, item) -> None:
        """A job's result, on the executor (the Handover's guard condition)."""
        seq, outcome, error = item
        running = self.running
        if running is None or running.seq != seq:
            self._log.warning(f"result of identification {seq} came after it was given up")
            return
        self.running = None
        answer = (False, "identification failed (see the log)")
        try:
            if not self._active():
                answer = (False, "the node is inactive: the result is discarded, the geometry held")
                self._log.info(f"identification {seq} finished while inactive: discarded")
            elif error is not None:  # a numerical surprise or a dead worker must not stop the node
                self._log.error(f"identification failed: {error}")
                answer = (False, f"identification failed: {error}")
            else:
                # The outcome crossed a process boundary without its job: give it back the job it
                # came from, whose poses and geometry are the very objects the calibrator holds.
                answer = self._install(replace(outcome, job=running.job), running.started)
        except Exception as err:  # whatever happens, whoever waits gets an answer
            self._log.error(f"installing an identification failed: {type(err).__name__}: {err}")
        finally:
            if running.waiter is not None:
                # The waiting coroutine resumes when this callback returns: the executor then
                # takes up its pending tasks again (no wake-up of its own is needed).
                running.waiter.set_result(answer)
            self._start_next()
