"""Stamps checked per stream before anything else sees them (stamps in seconds).

A sample whose stamp disagrees with its stream's neighbours (a driver's clock glitch:
2^31 - 1 s, or a stamp in the past) is dropped, and :mod:`.rest_poses` counts it as
``sample_stamp_outlier``; a jump (backwards: a bag played in a loop, a sim-time reset, or a
pause forwards) counts only once ``CONFIRM_SAMPLES`` further samples of that stream continue
from the new time (:class:`StampGate`). Until then the stream's samples are held back (a
few per stream, bounded); they are then passed on in their order, so stamp order is kept.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

CONFIRM_SAMPLES = 3  # samples continuing from a new time that confirm a jump of a stream
JUMP_STEPS = 4.0  # a step over max(max_gap, this many typical steps) is a jump to be confirmed
MAX_BRANCHES = 3  # unconfirmed jumps held at once per stream (the oldest dropped beyond)
STEP_HISTORY = 16  # recent forward steps of a stream whose median is its typical step


class StampGate:
    """Holds back a stream's samples whose stamps jump, until the stream says whether the
    jump is real (stamps in seconds).

    A sample continues from a stamp ``t0`` if it comes after it by at most ``reach`` =
    ``max(max_gap, JUMP_STEPS * typical step)`` (the typical step: the median of the
    stream's last ``STEP_HISTORY`` forward steps between arrivals). A sample that continues
    from the last passed stamp passes at once. One that does not (a stamp in the past, or
    far ahead) opens a branch; later samples that continue from a branch's last stamp join
    it (the one whose last stamp is nearest). A sample that continues from the last passed
    stamp again ends every branch: their samples were glitches (stamp outliers). A branch of
    ``1 + CONFIRM_SAMPLES`` samples is a real jump: it passes, in order, and the other
    branches are outliers. At most ``MAX_BRANCHES`` are held (the oldest dropped as
    outliers), so at most ``MAX_BRANCHES * CONFIRM_SAMPLES`` samples. A stamp equal to the
    last passed or held one is a duplicate. Before any sample has passed, every sample opens
    or joins a branch (so a stream's first stamp can be a glitch too)."""

    def __init__(self, max_gap: float):
        self.max_gap = max_gap
        self.last: float | None = None  # the last stamp passed on
        self.branches: list[list[tuple]] = []  # held (stamp, payload), each branch in order
        self._steps: deque = deque(maxlen=STEP_HISTORY)
        # The last stamp pushed: +inf before any (no stamp comes after it: no step to record).
        self._arrival = math.inf

    def _reach(self) -> float:
        if not self._steps:
            return self.max_gap
        return max(self.max_gap, JUMP_STEPS * float(np.median(self._steps)))

    def push(self, stamp: float, payload) -> tuple[list[tuple], int, bool] | None:
        """A sample: None if it passes on at once, alone (the usual case); else the samples
        to pass on now (stamp, payload) in order, how many held samples turned out stamp
        outliers, and whether this one duplicates a stamp."""
        arrival, self._arrival = self._arrival, stamp
        if stamp > arrival:
            self._steps.append(stamp - arrival)
        last = self.last
        if last is not None and not self.branches and 0.0 < stamp - last <= self.max_gap:
            self.last = stamp
            return None
        return self._held(stamp, payload, last)

    def _held(self, stamp: float, payload, last: float | None) -> tuple[list[tuple], int, bool]:
        """:meth:`push` of a sample that does not pass on at once, alone (``last``: the last
        stamp passed on)."""
        if stamp == last or any(b[-1][0] == stamp for b in self.branches):
            return [], 0, True
        if last is not None and 0.0 < stamp - last <= self.max_gap:
            return self._pass(stamp, payload)
        reach = self._reach()
        if last is not None and 0.0 < stamp - last <= reach:
            return self._pass(stamp, payload)
        joined = [b for b in self.branches if 0.0 < stamp - b[-1][0] <= reach]
        if joined:
            branch = max(joined, key=lambda b: b[-1][0])  # the one it follows most closely
            branch.append((stamp, payload))
            if len(branch) > CONFIRM_SAMPLES:
                dropped = sum(len(b) for b in self.branches if b is not branch)
                self.branches = []
                self.last = branch[-1][0]
                return branch, dropped, False
            return [], 0, False
        self.branches.append([(stamp, payload)])
        if len(self.branches) > MAX_BRANCHES:
            return [], len(self.branches.pop(0)), False
        return [], 0, False

    def passing(self, stamps: np.ndarray) -> int:
        """How many of ``stamps`` (s, in order), pushed one after the other, would each pass on
        at once, alone: none is held and each comes after the one before (the first after
        the last passed) by at most ``max_gap``."""
        if self.branches or self.last is None or len(stamps) == 0:
            return 0
        steps = np.empty(len(stamps))  # np.diff(stamps, prepend=self.last), without its overhead
        steps[0] = stamps[0] - self.last
        np.subtract(stamps[1:], stamps[:-1], out=steps[1:])
        ok = (steps > 0.0) & (steps <= self.max_gap)
        return len(stamps) if ok.all() else int(np.argmin(ok))

    def take_passing(self, stamps: np.ndarray) -> None:
        """``stamps`` (s), all of which :meth:`passing` passes: the gate as if each had been pushed."""
        steps = (stamps[1:] - stamps[:-1]).tolist()  # np.diff's steps, without its overhead
        first = float(stamps[0])
        if first > self._arrival:
            steps.insert(0, first - self._arrival)
        self._steps.extend(steps[-STEP_HISTORY:])
        self._arrival = self.last = float(stamps[-1])

    def _pass(self, stamp: float, payload) -> tuple[list[tuple], int, bool]:
        dropped = sum(len(b) for b in self.branches)
        self.branches = []
        self.last = stamp
        return [(stamp, payload)], dropped, False

    def drop_held(self) -> int:
        """End of data: the held samples were never confirmed; how many they were."""
        dropped = sum(len(b) for b in self.branches)
        self.branches = []
        return dropped
