"""The dwell extractor's array entry points (:class:`ArrayIntake`, a base of
:class:`~.rest_poses.RestPoseExtractor`): samples taken as arrays where one by one they would
only be stored, with the very state, counts and rest poses one by one gives.

- Cable lengths that extend the dwell in course (within ``length_tolerance`` of its running
  mean): appended at once.
- Cable lengths of a move: one by one, the run restarts from every ``SUSPECTS_FOR_MOTION``
  consecutive samples off its mean (three suspects close a run too short to be a dwell and
  open the next). Found with numpy: each group of three is compared with the mean of the
  group before (the first with the open run's); only the move's edges go one by one.
- Samples of another stream (an inclinometer's tilt): appended to its buffer at once while
  no dwell waits to be finished (nothing else reads them until a dwell is judged).

Stamps in seconds, lengths in metres, tensions in newtons.
"""

from __future__ import annotations

from itertools import repeat

import numpy as np

SUSPECTS_FOR_MOTION = 3  # consecutive off-mean length samples that mean the robot moves
FIRST_BLOCK = 8 * SUSPECTS_FOR_MOTION  # samples a move's first check looks at (then blocks of twice as many)
# samples a stream buffer takes before it is pruned (pruning every sample costs more than it
# saves), at first and after each prune (RestPoseExtractor._prune)
PRUNE_ABOVE = 256


class ArrayIntake:
    """Array entry points of the dwell extractor (see the module docstring); the state they
    read and write is :class:`~.rest_poses.RestPoseExtractor`'s."""

    # --- cable lengths -------------------------------------------------------------------
    def quiet_lengths(self, stamps: np.ndarray, lengths: np.ndarray) -> int:
        """How many of the leading cable-length samples (stamps (N,) s, lengths (N, m) m) can
        be taken at once (:meth:`take_quiet_lengths`): each passes the stamp gate at once, no
        dwell waits to be finished, no spike is held, and either each is within
        ``length_tolerance`` of the run's mean so far (the dwell goes on) or they are a move
        (every sample off the mean of the run it meets, every run they close too short to be
        a dwell). The rest go one by one, with the very poses one by one would give."""
        run, gate = self._run, self._length_gate
        if run is None or self._pending or self._suspects or gate.last != self._last_length or len(stamps) == 0:
            return 0
        if self._off_mean(lengths[0]):
            return self._move_span(stamps[: gate.passing(stamps)], lengths)
        n = gate.passing(stamps[: self.settings.max_samples - len(run.stamps)])
        return self._first_off_mean(lengths[:n]) if n else 0

    def take_quiet_lengths(self, stamps: np.ndarray, lengths: np.ndarray, efforts: np.ndarray | None = None) -> None:
        """Samples that :meth:`quiet_lengths` counted (or fewer of its first), taken at once:
        the same state as :meth:`add_lengths` of each in turn (which would return no pose).
        ``efforts`` (N, m) newtons or None."""
        self._length_gate.take_passing(stamps)
        times = stamps.tolist()
        forces = [None] * len(times) if efforts is None else list(efforts)
        if self._off_mean(lengths[0]):
            self._take_move(times, lengths.tolist(), forces)
        else:
            run = self._run
            self._sum = np.add.accumulate(np.vstack([self._sum, lengths]))[-1].tolist()
            run.stamps += times
            run.lengths += lengths.ravel().tolist()
            run.efforts += forces
            run.end = times[-1]
        self._last_length = times[-1]

    def _shortest_run(self) -> float:
        """The shortest run of quiet samples (s) that may be a dwell: shorter ones are moves."""
        return 0.5 * self.settings.min_duration

    def _off_mean(self, lengths: np.ndarray) -> bool:
        """Is the sample ``lengths`` (m,) off the open run's mean (as :meth:`_take_lengths` finds)?"""
        return self._summed_near(lengths.tolist()) is None

    def _summed_near(self, lengths: list[float]) -> list[float] | None:
        """The open run's running sums (m,) with the sample ``lengths`` (m floats) added, if it is
        within ``length_tolerance`` of the run's mean; None if it is off the mean. On plain
        floats, one sample at a time: for the m values of one message, numpy's calls cost twice
        the arithmetic, and the test and the sum share one pass. The same numbers as numpy's
        (IEEE division, subtraction, addition), and the same answer: a NaN anywhere is in
        tolerance, as ``max`` of an array with a NaN compares False."""
        count, tolerance, off, nan = len(self._run.stamps), self.settings.length_tolerance, False, False
        sums = []
        for length, total in zip(lengths, self._sum):
            difference = abs(length - total / count)
            if difference > tolerance:
                off = True
            elif difference != difference:  # NaN
                nan = True
            sums.append(total + length)
        return None if off and not nan else sums

    def _first_off_mean(self, lengths: np.ndarray) -> int:
        """The index of the first of ``lengths`` (n, m) off the open run's mean as each would
        find it (the mean over the run and the samples before it), or n. The running sums add
        one sample at a time, as :meth:`_append` does (``np.add.accumulate`` is sequential),
        so each mean is the one-by-one path's to the last bit. Blocks of growing size: a run
        that ends early costs little."""
        total, count, start, size = self._sum, len(self._run.stamps), 0, 16
        tolerance = self.settings.length_tolerance
        while start < len(lengths):
            block = lengths[start : start + size]
            sums = np.add.accumulate(np.vstack([total, block[:-1]]))  # the sum before each sample
            counts = np.arange(count + start, count + start + len(block), dtype=float)
            # (a NaN compares False: in tolerance, as one by one)
            off = np.abs(block - sums / counts[:, None]).max(axis=1) > tolerance
            if off.any():
                return start + int(np.argmax(off))
            total = sums[-1] + block[-1]
            start, size = start + len(block), 2 * size
        return len(lengths)

    def _move_span(self, stamps: np.ndarray, lengths: np.ndarray) -> int:
        """How many of the leading samples (all passing the gate) are a move as one by one
        would take it (see :meth:`quiet_lengths`), in blocks of growing size (a multiple of
        three, so each block starts a group)."""
        if self.settings.max_samples < SUSPECTS_FOR_MOTION:
            return 0
        run = self._run
        before = (np.divide(self._sum, len(run.stamps)), run.start, run.end)  # the run the next group meets
        start, size = 0, FIRST_BLOCK
        while start < len(stamps):
            stop = min(len(stamps), start + size)
            good, before = self._move_block(stamps[start:stop], lengths[start:stop], *before)
            if good < stop - start:
                return start + good
            start, size = stop, 2 * size
        return len(stamps)

    def _move_block(self, stamps: np.ndarray, lengths: np.ndarray, mean: np.ndarray, first: float, last: float):
        """How many of a block's samples (n,) s and (n, m) m, from a group's start, are a move
        after a run of mean ``mean`` (m,) spanning ``first``..``last`` s; and the same of the
        block's last whole group (for the next block)."""
        k, n = SUSPECTS_FOR_MOTION, len(stamps)
        groups = n // k
        whole = groups * k
        # Each group's sum as _append adds it (from zeros, one sample at a time), then its mean.
        sums = np.zeros((groups, lengths.shape[1]))
        for c in range(k):
            sums += lengths[c:whole:k]
        means = np.vstack([mean, sums / k])
        # Sample i meets the run of the group before its own (the first group: the open run).
        off = np.abs(lengths - means[np.arange(n) // k]).max(axis=1) > self.settings.length_tolerance
        # A group's third sample closes the run before it, which must be too short to be a dwell.
        spans = np.concatenate([[last - first], stamps[k - 1 : whole : k] - stamps[0:whole:k]])
        off[k - 1 : whole : k] &= spans[:groups] < self._shortest_run()
        good = n if off.all() else int(np.argmin(off))
        if groups == 0:
            return good, (mean, first, last)
        return good, (means[-1], float(stamps[whole - k]), float(stamps[whole - 1]))

    def _take_move(self, times: list[float], rows: list, forces: list) -> None:
        """A move's samples (stamps s, lengths m floats each, m, tensions or None), as one by one: the
        run is the last whole group (if any), the samples after it are held as suspects."""
        k = SUSPECTS_FOR_MOTION
        whole = len(times) // k * k
        if whole:
            a = whole - k
            self._start_run(times[a])
            for t, q, f in zip(times[a:whole], rows[a:whole], forces[a:whole]):
                self._append(t, (q, f))
        self._suspects = [(t, (q, f)) for t, q, f in zip(times[whole:], rows[whole:], forces[whole:])]

    # --- the other streams ---------------------------------------------------------------
    def quiet_samples(self, stream: int, stamps: np.ndarray) -> int:
        """How many of the leading samples of stream ``stream`` (stamps (N,) s) can be taken
        at once (:meth:`take_quiet_samples`): no dwell waits to be finished and each passes the
        stamp gate at once."""
        gate = self._stream_gates[stream]
        if self._pending or gate.last != self._last_sample[stream]:
            return 0
        return gate.passing(stamps)

    def take_quiet_samples(self, stream: int, stamps: np.ndarray, values: np.ndarray) -> None:
        """Samples that :meth:`quiet_samples` counted (or fewer of its first), ``values`` (N,)
        one channel each (an inclinometer's tilt, radians): stored as :meth:`add_sample` of
        each in turn would (which would return no pose). The buffer is pruned once at the end
        rather than at each sample: what a prune drops (samples before every open or waiting
        dwell's start) no later dwell uses, unless the cable stream jumps back in time while
        this stream does not (then one by one, too, depends on when its prunes fell)."""
        self._stream_gates[stream].take_passing(stamps)
        times = stamps.tolist()
        buffer = self._samples[stream]
        buffer.extend(zip(repeat(self._stream_epoch[stream]), times, values.tolist()))
        self._last_sample[stream] = times[-1]
        if len(buffer) > self._prune_above:
            self._prune()
