"""The open dwell finished when the sensors fall quiet.

A dwell is closed by the sample that leaves it. When every sensor has gone quiet (the robot
stopped publishing, a bag played into the node ended), no later sample will close the dwell
still open: once every sensor has been silent for longer than ``quiet_after_s``, it is
finished, once per quiet spell. Replay needs no such rule (it finishes the open dwells at the
end of the bag); the node asks :meth:`QuietFlush.check` on its timer.

Like the rest of the loop this reads no clock: it is given when each sensor's last message
arrived and the time now, both on the caller's clock (the node's is monotonic wall time,
since arrival is what falls quiet, not the stamps).
"""

from __future__ import annotations

from typing import Iterable

from .calibrator import Calibrator
from .rest_poses import RestPose


class QuietFlush:
    """Finishes ``calibrator``'s open dwells when every sensor has been quiet for longer than
    ``quiet_after_s`` seconds (see the module docstring)."""

    def __init__(self, calibrator: Calibrator, quiet_after_s: float):
        self._calibrator = calibrator
        self.quiet_after_s = quiet_after_s
        self._flushed_after: float | None = None  # the last arrival the open dwells were finished after

    def check(self, arrivals: Iterable[float | None], now: float) -> list[RestPose]:
        """``arrivals``: when each sensor's last message came (seconds; None: none yet);
        ``now`` on the same clock. Returns the rest poses the dwells finished now made (none
        unless every sensor is quiet and no dwell was finished since the last arrival)."""
        last = list(arrivals)
        if not last or not all(t is not None and now - t > self.quiet_after_s for t in last):
            return []
        if self._flushed_after == max(last):  # this quiet spell's dwells are finished already
            return []
        self._flushed_after = max(last)
        return self._calibrator.flush()
