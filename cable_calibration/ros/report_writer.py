"""The calibration report that ``~/save`` writes beside the params file, built off the
executor thread.

Building the page takes seconds (each window pose refitted under both geometries, six
figures): the node takes a snapshot of what the report shows where it drives the
calibrator (the published values and :func:`~cable_calibration.report.run_of_calibrator`,
cheap), and a thread of its own writes the page; the outcome comes back through a
:class:`~.handover.Handover`, so that whoever waits is answered on the executor. One report
at a time: a ``~/save`` while one is written saves its params file and waits for that
report."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

from rclpy.task import Future

from ..errors import CalibrationError
from ..report import run_of_calibrator, write_report
from .handover import Handover


class ReportWriter:
    """Writes reports for ``node`` (see the module docstring)."""

    def __init__(self, node):
        self._handover = Handover(node, self._deliver)
        self._current: Future | None = None

    def start(self, values: dict[str, Any], calibrator, settings, out_dir: Path) -> Future:
        """Snapshot ``calibrator`` now (the executor thread) and write the report of
        ``values`` (the published parameters) into ``out_dir`` on a thread. Returns a future
        of (True, the page's path) or (False, why not); while a report is written, the
        future of that one (a ``~/save`` asked again gets the report being written)."""
        if self._current is not None:
            return self._current
        run = run_of_calibrator(calibrator, source="node's window")  # "the rest poses of the node's window"
        result = dict(values, **{"robot.name": settings["robot.name"]})
        self._current = done = Future()
        thread = threading.Thread(
            target=self._write, args=(result, settings, run, out_dir), name="report-writer", daemon=True
        )
        thread.start()
        return done

    def _write(self, result, settings, run, out_dir: Path) -> None:
        try:
            page = write_report(result, out_dir, settings, run=run)
            self._handover.put((True, str(page)))
        except CalibrationError as err:  # a malformed result, an unwritable folder, no matplotlib
            self._handover.put((False, str(err)))
        except Exception as err:  # a surprise must not end the thread without an answer
            self._handover.put((False, f"{type(err).__name__}: {err}"))

    def _deliver(self, item) -> None:
        done, self._current = self._current, None
        if done is not None:
            # Whoever awaits it resumes when this callback returns (the executor's next turn).
            done.set_result(item)
