"""The node's state file: restored at start, saved after each accepted update and reset.

A save takes a snapshot of the calibrator where it is called (the executor thread: cheap, and
consistent with what the node publishes) and leaves formatting and the synced write to a
writer thread of its own, so that the executor never waits for the disk. Snapshots are whole
states: a newer one replaces one not yet written."""

from __future__ import annotations

import threading
from pathlib import Path

from ..errors import StateError
from ..io.state_file import load_saved, save_state


class StateStore:
    """The state file ``path`` of the node with ``settings``; ``logger``: the node's."""

    def __init__(self, path: Path, settings, logger):
        self.path = path
        self._settings = settings
        self._log = logger
        self._cond = threading.Condition()
        self._pending = None  # the snapshot to write next
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="state-writer", daemon=True)
        self._thread.start()

    def restore(self, calibrator) -> bool:
        """Install the saved state into ``calibrator``; False (and a log line) if there is
        none or it is refused."""
        path = self.path
        if not path.exists():
            self._log.info(f"no state file at {path}: starting from the nominal geometry")
            return False
        try:
            saved = load_saved(path, self._settings)
        except StateError as err:
            self._log.warning(f"{err}; starting from the nominal geometry")
            return False
        state = saved.state
        calibrator.restore(state, saved.window, saved.recovery)
        if saved.recovery is not None:
            self._log.warning(f"resuming the recovery from a change: {saved.recovery.text}")
        self._log.info(
            f"restored the {state.status} geometry from {path}: {len(calibrator.window)} window poses, "
            f"{state.updates} updates, last at stamp {state.updated_at:.3f}"
        )
        return True

    def save(self, calibrator) -> None:
        """Snapshot ``calibrator`` now; the writer thread writes it."""
        snapshot = (calibrator.state, [e.pose for e in calibrator.window.entries], calibrator.recovery)
        with self._cond:
            if self._closed:
                return
            self._pending = snapshot
            self._cond.notify()

    def close(self, timeout: float = 10.0) -> None:
        """Write what is pending, then stop the writer."""
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(timeout)

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._pending is not None or self._closed)
                snapshot, self._pending = self._pending, None
            if snapshot is None:  # closed, nothing left
                return
            try:
                save_state(self.path, self._settings, *snapshot)
            except (OSError, ValueError) as err:
                self._log.error(f"cannot save the state to {self.path}: {err}")
