"""The node's next poses: the suggestions refreshed in a process of their own, one refresh at a
time, and each result handed back to the executor.

The guidance process is the identification's worker (:mod:`.worker`) running
:func:`~cable_calibration.planning.guidance.suggest`: its numpy work never holds the node's
interpreter lock, so subscriptions and the parameter services keep answering, and it does
not wait behind an identification. A refresh asked for while one runs is kept as one more,
started when that one is through (so a burst of rest poses costs two refreshes, not one per
pose). A result comes back on the process's reader thread and is handed to the executor
(:class:`~.handover.Handover`); one prepared before the last :meth:`GuidanceQueue.clear`
(``~/reset``) is dropped. What a result changes (``~/next_poses``, the parameters, the
markers) is the node's: the queue hands it to ``publish``.

Every method but the worker's result callback runs on the node's executor thread.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseArray
from scipy.spatial.transform import Rotation

from ..io.settings import Settings
from ..online.calibrator import Calibrator
from ..online.guidance_job import guidance_job
from ..planning.guidance import Suggestions
from .handover import Handover
from .worker import IdentificationProcess, WorkerBusy


def pose_array(suggestions: Suggestions | None, frame_id: str, stamp: Time) -> PoseArray:
    """``~/next_poses``: the suggested poses of frame B in frame A (``frame_id``), best first:
    the position of B's origin (m) and the rotation B -> A as a quaternion (x, y, z, w);
    empty without suggestions."""
    msg = PoseArray()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    if suggestions is None:
        return msg
    quaternions = Rotation.from_matrix(suggestions.rotation).as_quat(canonical=True)
    for p, q in zip(suggestions.position, quaternions):
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = (float(v) for v in p)
        pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = (float(v) for v in q)
        msg.poses.append(pose)
    return msg


class GuidanceQueue:
    """The refreshes of ``node``'s suggestions (see the module docstring). :meth:`open` at
    *configure* starts the process (when ``guidance.enabled``), :meth:`close` at *cleanup*
    ends it; ``publish(suggestions)`` gets each result on the executor (None after
    :meth:`clear`). :attr:`latest` holds the last one."""

    def __init__(self, node, publish: Callable[[Suggestions | None], None]):
        self._log = node.get_logger()
        self._publish = publish
        self._finished = Handover(node, self._on_finished)
        self._calibrator: Calibrator | None = None
        self._settings: Settings | None = None
        self._worker: IdentificationProcess | None = None
        self._running = False
        self._wanted = False
        self._generation = 0  # moved on by clear(): a result of an older one is dropped
        self._seed = np.random.SeedSequence()
        self.latest: Suggestions | None = None

    @property
    def pid(self) -> int | None:
        """The guidance process's id (None: not running)."""
        return self._worker.pid if self._worker is not None else None

    def open(self, calibrator: Calibrator, settings: Settings) -> None:
        self._calibrator, self._settings = calibrator, settings
        self.latest = None
        if not settings.guidance().enabled:
            return
        self._worker = IdentificationProcess(
            lambda _seq, result, error: self._finished.put((result, error)), self._log, target="guidance"
        )
        self._worker.start()

    def close(self) -> None:
        if self._worker is not None:
            self._worker.close()
            self._worker = None
        self._running = self._wanted = False
        self._calibrator = None

    def refresh(self) -> None:
        """Suggest again from the window and geometry of now (after the running refresh, if
        one runs)."""
        if self._worker is None:
            return
        if self._running:
            self._wanted = True
            return
        job = guidance_job(
            self._calibrator,
            self._settings.guidance(),
            self._settings.workspace(),
            int(self._seed.spawn(1)[0].generate_state(1)[0]),
            self._generation,
        )
        if job is None:  # an empty window (after ~/reset): nothing to suggest from
            if self.latest is not None:
                self.clear()
            self._generation += 1
            return
        try:
            self._worker.submit(job)
        except (OSError, RuntimeError, WorkerBusy) as err:  # logged, never fatal
            self._log.error(f"guidance not started: {type(err).__name__}: {err}", throttle_duration_sec=10.0)
            return
        self._running = True

    def clear(self) -> None:
        """No suggestions (the window was cleared): ``publish(None)``; a running refresh's
        result will be dropped."""
        self._generation += 1
        self._wanted = False
        self.latest = None
        self._publish(None)

    def _on_finished(self, item) -> None:
        """A refresh's result, on the executor (the Handover's guard condition)."""
        result, error = item
        self._running = False
        if error is not None:
            self._log.error(f"guidance failed: {error}", throttle_duration_sec=10.0)
        elif result.generation == self._generation and self._calibrator is not None:
            self.latest = result
            self._publish(result)
        if self._wanted:
            self._wanted = False
            self.refresh()
