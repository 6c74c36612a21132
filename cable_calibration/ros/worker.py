"""The identification process: a child process that runs :func:`run_job` on the jobs the node
sends it, one at a time (and the guidance process, the same child running
:func:`~cable_calibration.planning.guidance.suggest`: :data:`TARGETS`).

Identification runs in a process of its own so that its numpy work never holds the node's
interpreter lock: the executor answers messages and parameter queries at once while it runs.
The child is a plain ``python -m cable_calibration.ros.worker`` (no multiprocessing: nothing
here starts multiprocessing's resource tracker, a second process that would outlive a killed
node), started at a lower priority and with single-threaded BLAS so that it keeps to one
core. Jobs and outcomes cross pipes as pickles.

The child ends with its parent, however the parent ends: on Linux the kernel kills it when
the parent dies (``PR_SET_PDEATHSIG``; the signal follows the death of the *thread* that
started the child, so the node starts it from its constructor or its executor thread), and on
any POSIX system a watchdog thread ends it when a pipe whose write end only the parent holds
reaches end-of-file, or when its parent process id changes.

This module imports nothing of ROS: the child imports it too.
"""

from __future__ import annotations

import os
import pickle
import queue
import select
import signal
import itertools
import subprocess
import sys
import threading
from pathlib import Path
from typing import Callable

WORKER_NICENESS = 10  # identification is background work: the node's I/O (and the controller) come first
SINGLE_THREAD_BLAS = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
PARENT_CHECK_S = 0.5  # how often the child's watchdog checks its parent process id
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
_PROTOCOL = pickle.HIGHEST_PROTOCOL
# Job numbers, one series per target for every worker of the process: a result of a worker
# closed at cleanup, still waiting in a handover, can never pass for a later worker's job.
_JOB_NUMBERS: dict[str, itertools.count] = {}
_PACKAGE_ROOT = Path(__file__).resolve().parents[2]

TARGETS = ("identification", "guidance")  # what a child runs on its jobs (see _runner)

# on_result(seq, outcome, error): ``outcome`` an Outcome without its job (None on failure),
# ``error`` the reason of a failure (None on success). Called on the reader thread.
ResultCallback = Callable[[int, object, "str | None"], None]


class WorkerBusy(RuntimeError):
    """A job was submitted while another one runs (the node runs one at a time)."""


class _Child:
    """One started child: its process and our ends of its pipes."""

    def __init__(self, proc: subprocess.Popen, jobs, results, lifeline: int):
        self.proc = proc
        self.jobs = jobs  # we write (seq, job)
        self.results = results  # we read messages
        self.lifeline = lifeline  # we hold the write end and never write: its EOF ends the child
        self.outbox: queue.SimpleQueue = queue.SimpleQueue()
        self.alive = True
        self.ready = False
        self._lock = threading.Lock()

    def close_lifeline(self) -> None:
        """Close our end of the lifeline (once: a closed fd number may be reused)."""
        with self._lock:
            fd, self.lifeline = self.lifeline, -1
        if fd >= 0:
            os.close(fd)


class IdentificationProcess:
    """The node's identification process (see the module docstring). :meth:`submit` sends a
    job and returns at once; the outcome comes to ``on_result`` on a reader thread. A dead
    process is noticed (the job it held fails with the exit code as the reason) and replaced
    at the next :meth:`submit`. ``target``: what the child runs on each job, one of
    :data:`TARGETS` (the identification's :func:`run_job` by default)."""

    def __init__(self, on_result: ResultCallback, logger=None, target: str = "identification"):
        if target not in TARGETS:
            raise ValueError(f"target must be one of {TARGETS}, got {target!r}")
        self._on_result = on_result
        self._log = logger
        self._target = target
        self._lock = threading.Lock()
        self._child: _Child | None = None
        self._in_flight: int | None = None
        self._closed = False

    @property
    def pid(self) -> int | None:
        child = self._child
        return child.proc.pid if child is not None and child.alive else None

    @property
    def ready(self) -> bool:
        """Has the child finished its imports (and said so)?"""
        child = self._child
        return child is not None and child.alive and child.ready

    def start(self) -> None:
        """Start the child if none is running (its imports take a second: start it early)."""
        with self._lock:
            if self._closed or (self._child is not None and self._child.alive):
                return
            self._child = self._spawn()

    def _spawn(self) -> _Child:
        r_jobs, w_jobs = os.pipe()
        r_results, w_results = os.pipe()
        r_life, w_life = os.pipe()
        env = dict(os.environ, **SINGLE_THREAD_BLAS)  # the child's BLAS reads them at its start
        # The package as this process found it, whatever the child's working directory.
        env["PYTHONPATH"] = os.pathsep.join(
            [str(_PACKAGE_ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])
        )
        fds = (str(r_jobs), str(w_results), str(r_life), str(os.getpid()))
        cmd = [sys.executable, "-m", __name__, *fds, self._target]
        try:
            proc = subprocess.Popen(cmd, pass_fds=(r_jobs, w_results, r_life), env=env, stdin=subprocess.DEVNULL)
        except BaseException:
            for fd in (w_jobs, r_results, w_life):
                os.close(fd)
            raise
        finally:
            # The child's ends: closed here, so that the child's death is our end-of-file.
            for fd in (r_jobs, w_results, r_life):
                os.close(fd)
        child = _Child(proc, os.fdopen(w_jobs, "wb"), os.fdopen(r_results, "rb"), w_life)
        threading.Thread(target=self._send, args=(child,), name="identification-sender", daemon=True).start()
        threading.Thread(target=self._read, args=(child,), name="identification-reader", daemon=True).start()
        return child

    def submit(self, job) -> int:
        """Send ``job``; returns its sequence number (the ``seq`` of its result). Raises
        :class:`WorkerBusy` if a job is in flight, OSError if no child can be started."""
        with self._lock:
            if self._closed:
                raise RuntimeError("the identification process is closed")
            if self._in_flight is not None:
                raise WorkerBusy(f"job {self._in_flight} is still running")
            if self._child is None or not self._child.alive:
                if self._child is not None and self._log is not None:
                    self._log.warning("identification process gone: starting a new one")
                self._child = self._spawn()
            seq = next(_JOB_NUMBERS.setdefault(self._target, itertools.count(1)))
            self._in_flight = seq
            # Pickled here (a millisecond), written by the sender thread: a pipe takes 64 kB
            # before a write blocks, and the executor must not wait for a child still importing.
            self._child.outbox.put(pickle.dumps((seq, job), protocol=_PROTOCOL))
            return seq

    def _send(self, child: _Child) -> None:
        while True:
            data = child.outbox.get()
            if data is None:
                return
            try:
                child.jobs.write(data)
                child.jobs.flush()
            except (OSError, ValueError):  # the child died (the reader reports it) or we closed
                return

    def _read(self, child: _Child) -> None:
        while True:
            try:
                msg = pickle.load(child.results)
            except Exception:  # EOF: the child ended (or sent garbage, which ends it too)
                break
            if msg[0] == "ready":
                child.ready = True
                continue
            kind, seq, payload = msg
            with self._lock:
                if self._child is not child or self._in_flight != seq:
                    continue
                self._in_flight = None
            if kind == "result":
                self._on_result(seq, payload, None)
            else:
                self._on_result(seq, None, payload)
        try:
            code = child.proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            child.proc.kill()
            code = child.proc.wait()
        with self._lock:
            child.alive = False
            lost = self._in_flight if (self._child is child and not self._closed) else None
            if lost is not None:
                self._in_flight = None
        self._close_pipes(child)
        if lost is not None:
            self._on_result(lost, None, f"the identification process ended (exit code {code})")

    @staticmethod
    def _close_pipes(child: _Child) -> None:
        child.outbox.put(None)
        for f in (child.jobs, child.results):
            try:
                f.close()
            except OSError:
                pass
        child.close_lifeline()

    def abandon(self, timeout: float = 5.0) -> int | None:
        """Give up the job in flight, if any: its child is killed and reaped here, and a new
        one started at once (its imports take a second). Returns the job's sequence number
        (None: no job was in flight, nothing done). A result the old child sent before it died
        is dropped by the reader (its child is no longer ours). Killing the child rather than
        asking the solver to stop: a job is pure (the child holds no state but its imports), so a
        new child is the old one without the job, and a kill ends it wherever it is, deep in a
        factorization or between two fits of a release choice, with no check in the numeric
        code. If no new child can be started (OSError: no processes or file descriptors
        left), that is logged and the next :meth:`submit` tries again (and says so): the job is
        abandoned all the same."""
        with self._lock:
            seq, child = self._in_flight, self._child
            if seq is None or self._closed:
                return None
            self._in_flight = None
            self._child = None  # from here the reader drops whatever the old child sends
        self._end(child, timeout, kill=True)
        with self._lock:
            if self._closed or self._child is not None:
                return seq
            try:
                self._child = self._spawn()
            except OSError as err:
                if self._log is not None:
                    self._log.error(f"no new identification process after abandoning job {seq}: {err}")
        return seq

    @staticmethod
    def _end(child: _Child, timeout: float, kill: bool = False) -> None:
        """End ``child`` and reap it (no zombie left): killed at once (``kill``), or told to
        go (its lifeline closed) and killed if it has not within ``timeout`` seconds."""
        child.close_lifeline()  # the child's watchdog sees end-of-file and exits at once
        child.outbox.put(None)
        if kill:
            child.proc.kill()
        try:
            child.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            child.proc.kill()
            child.proc.wait()

    def close(self, timeout: float = 5.0) -> None:
        """End the child now (a job it runs is abandoned)."""
        with self._lock:
            self._closed = True
            child, self._child = self._child, None
        if child is not None:
            self._end(child, timeout)


# --- the child -----------------------------------------------------------------------------
def _die_with_parent(parent: int, lifeline: int) -> None:
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the watchdog below still ends it
    if os.getppid() != parent:  # the parent died before the line above
        os._exit(0)

    def watch() -> None:
        while True:
            readable, _, _ = select.select([lifeline], [], [], PARENT_CHECK_S)
            if readable or os.getppid() != parent:  # the parent never writes: readable is EOF
                os._exit(0)

    threading.Thread(target=watch, name="parent-watchdog", daemon=True).start()


def _runner(target: str) -> Callable:
    """What the child runs on each job: the identification (its outcome goes back without its
    job: the node holds it, and gives it back, the calibrator checks it by identity; and
    without what the node does not use: :func:`~..online.trial.for_parent`) or the
    guidance's suggestions."""
    if target == "guidance":
        from ..planning.guidance import suggest

        return suggest
    from ..online.trial import for_parent, run_job

    return lambda job: for_parent(run_job(job))


def _serve(jobs_fd: int, results_fd: int, lifeline_fd: int, parent: int, target: str) -> int:
    _die_with_parent(parent, lifeline_fd)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C in the terminal is the node's to handle
    try:
        os.nice(WORKER_NICENESS)
    except OSError:
        pass
    run = _runner(target)
    jobs = os.fdopen(jobs_fd, "rb")
    results = os.fdopen(results_fd, "wb")

    results.write(pickle.dumps(("ready", os.getpid()), protocol=_PROTOCOL))
    results.flush()
    while True:
        try:
            seq, job = pickle.load(jobs)
        except EOFError:
            return 0
        try:
            data = pickle.dumps(("result", seq, run(job)), protocol=_PROTOCOL)
        except Exception as err:  # a numerical surprise must not end the process
            data = pickle.dumps(("error", seq, f"{type(err).__name__}: {err}"), protocol=_PROTOCOL)
        results.write(data)
        results.flush()


if __name__ == "__main__":
    sys.exit(_serve(*(int(a) for a in sys.argv[1:5]), sys.argv[5] if len(sys.argv) > 5 else "identification"))
