"""Rest-pose extraction: dwells found in the raw sensor streams and averaged into poses.

Inclinometers read tilt only at rest (motion adds acceleration to what they measure), and
every sensor's noise averages down over a dwell, so the calibration uses dwells: spans where
every cable length holds still. Streams arrive sample by sample, unsynchronized and at their
own rates; everything is driven by the samples' stamps (seconds), never by a clock, so a
replay gives the same poses as the live run.

A run of cable-length samples lasts while every cable stays within ``length_tolerance`` of
the run's mean (a lone sample off it is a spike and is dropped; three in a row are motion).
When it ends (the lengths move, the stream pauses longer than ``max_gap``, or time jumps
backwards) it is judged: its first ``settle_time`` (the platform still swinging) and last
``trim_time`` (motion starting) are dropped, and what is left must last ``min_duration``.
It is then finished once every other configured stream (the sensors' :class:`~..model.sensors.Stream`:
each inclinometer, ...) has passed its end (or after ``max_latency`` of stream time): each
channel is cleaned of outliers by median and MAD (the scale floored at half the noise, and
for counted readings at one count), each stream must be steady (robust spread under its
``max_spread``) and must have spoken (``min_samples``), and the kept samples are averaged.
With no other stream configured (cables alone), a dwell waits for nothing.

Each dwell mean comes with its standard deviation per channel (:mod:`.dwell_noise`:
correlated noise pooled over the dwells, the quantization floor of counted readings).
Stamps are checked per stream first (:mod:`.stamp_gate`): a glitch is dropped and a jump
waits for the samples that confirm it.
"""

from __future__ import annotations

from bisect import bisect_left, bisect_right
from collections import Counter, deque
from dataclasses import dataclass, field
from itertools import islice
from operator import add, itemgetter
from typing import Sequence

import numpy as np

from ..model.measurement import Observations
from ..model.sensors import SensorSet, default_sensors
from ..setting import setting
from .dwell_average import least_count, robust_average
from .dwell_noise import NoisePool, dwell_sigma, lag_sums
from .rest_arrays import PRUNE_ABOVE, SUSPECTS_FOR_MOTION, ArrayIntake
from .stamp_gate import StampGate
from .stream_average import stream_statistics


@dataclass(frozen=True)
class RestSettings:
    """Thresholds of the dwell detector (seconds, metres); see the module docstring. The
    sensors' own rules (noise, counts, steadiness) are theirs
    (:class:`~..model.sensors.Stream`, the cables' ``noise`` and ``resolution``)."""

    length_tolerance: float = setting(
        1e-4, "m", "A dwell lasts while every cable stays this close to the dwell's mean.", low=0.0, low_open=True
    )
    min_duration: float = setting(
        1.0, "s", "Shortest usable dwell, after settling and trimming.", low=0.0, low_open=True
    )
    settle_time: float = setting(0.5, "s", "Dropped at the start of a dwell (the platform still swings).", low=0.0)
    trim_time: float = setting(0.1, "s", "Dropped at the end of a dwell (motion starting).", low=0.0)
    max_gap: float = setting(
        0.25, "s", "A pause of the cable stream longer than this ends a dwell.", low=0.0, low_open=True
    )
    max_latency: float = setting(
        0.5,
        "s",
        "How long a finished dwell waits for late samples of the other sensors (inclinometers ...).",
        low=0.0,
        low_open=True,
    )
    outlier_threshold: float = setting(
        5.0,
        "MAD",
        "Samples further than this many robust deviations from the dwell median are dropped.",
        low=0.0,
        low_open=True,
    )
    max_outlier_fraction: float = 0.2
    max_samples: int = 5000


@dataclass(frozen=True)
class RestPose:
    """One averaged dwell. ``values`` (R,) and ``sigmas`` (R,): the mean of each row of the
    sensor set (the ``n_cables`` encoder readings first, metres; then each other sensor's,
    e.g. the inclinometers' tilts, radians) and its standard deviation; ``counts`` (R,): the
    samples kept for each row (the cables': the fewest kept over the cables);
    ``start``/``end``: the span averaged (stamps, seconds). ``tensions`` (m,) newtons: the
    mean of the cables' measured tensions (JointState effort) over the span, or None where
    the driver gave none. ``stretch`` (m,): the cables' stretch factors ``1 + T / EA`` the
    loop found for the pose (:mod:`cable_calibration.online.stretch_source`; None: rigid)."""

    start: float
    end: float
    values: np.ndarray
    sigmas: np.ndarray
    counts: np.ndarray
    n_cables: int
    tensions: np.ndarray | None = None
    stretch: np.ndarray | None = None

    @property
    def key(self) -> tuple[float, float]:
        """What identifies this pose over its life: its stamp span. (The window refuses a pose
        whose span overlaps a member's, so no two members share one; an object's ``id()``
        would not do, CPython reuses the ids of freed objects.)"""
        return (self.start, self.end)

    @property
    def readings(self) -> np.ndarray:
        """(m,) the encoder readings, metres."""
        return self.values[: self.n_cables]

    @property
    def sigma_readings(self) -> np.ndarray:
        return self.sigmas[: self.n_cables]

    @property
    def n_lengths(self) -> int:
        """Cable-length samples kept (the fewest over the cables)."""
        return int(self.counts[0])

    def of(self, sensors: SensorSet, kind: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The values, sigmas and counts of the rows of the sensor of ``kind`` in ``sensors``
        (the set the pose was averaged for)."""
        rows = sensors.rows_of(kind)
        if rows is None:
            raise KeyError(f"no {kind} among {sensors.describe()}")
        return self.values[rows], self.sigmas[rows], self.counts[rows]


def observations_of(poses: list[RestPose], sensors: SensorSet | None = None) -> Observations:
    """The engine's observations of a list of rest poses, averaged for ``sensors`` (default:
    their cables and two inclinometers). The poses' stretch factors go with them where any
    pose has some (1, rigid, for a pose without)."""
    if sensors is None:
        sensors = default_sensors(poses[0].n_cables if poses else 6)
    m, rows = sensors.cables.n_cables, sensors.rows
    stretch = None
    if any(p.stretch is not None for p in poses):
        stretch = np.array([p.stretch if p.stretch is not None else np.ones(m) for p in poses]).reshape(-1, m)
    values = _rows_of([p.values for p in poses], rows)
    sigmas = _rows_of([p.sigmas for p in poses], rows)
    return Observations(values, sigmas, sensors, stretch)


def _rows_of(arrays: list, rows: int) -> np.ndarray:
    """The poses' ``arrays`` (each (rows,)) as (N, rows): for one pose (a new pose's entry) its
    array itself (the observations copy it) rather than a stack of one."""
    return (np.asarray(arrays[0]) if len(arrays) == 1 else np.array(arrays)).reshape(-1, rows)


@dataclass
class _Dwell:
    start: float  # first sample of the run
    end: float  # last sample of the run
    epoch: int = 0  # of the cable stream
    stream_epochs: tuple[int, ...] = ()  # of the other streams when the run ended
    stamps: list = field(default_factory=list)
    lengths: list = field(default_factory=list)  # the samples' cable lengths (m), flat: m floats a sample
    efforts: list = field(default_factory=list)  # per sample: (m,) newtons or None


class RestPoseExtractor(ArrayIntake):
    """Streaming dwell detector of a robot measured by ``sensors`` (default: six cables and
    two inclinometers). Feed it with :meth:`add_lengths` and :meth:`add_sample` (stream k of
    :attr:`~..model.sensors.SensorSet.streams`); each returns the rest poses that sample
    completed; or with arrays where one by one they would only be stored
    (:class:`~.rest_arrays.ArrayIntake`). :attr:`counts` tallies dwells found, kept and
    rejected (by reason) and samples dropped (by reason)."""

    def __init__(self, settings: RestSettings = RestSettings(), sensors: SensorSet | None = None):
        self.settings = settings
        self.sensors = default_sensors() if sensors is None else sensors
        self.n_cables = self.sensors.cables.n_cables
        self.streams = self.sensors.streams
        k = len(self.streams)
        self.counts: Counter = Counter()
        self._run: _Dwell | None = None
        self._sum = [0.0] * self.n_cables  # the open run's running sum of each cable's lengths (m), floats
        self._last_length: float | None = None
        self._last_sample: list[float | None] = [None] * k
        # (epoch, stamp, values) per stream, in (epoch, stamp) order (a stream's stamps rise within an epoch)
        self._samples: list[deque] = [deque() for _ in range(k)]
        # Each stream counts its backward time jumps (a bag played in a loop, a sim-time reset).
        # A dwell takes the samples of the epochs the streams were in when it ended, never a
        # later (or earlier) pass's samples with the same stamps.
        self._length_epoch = 0
        self._epoch_start: float | None = None
        self._stream_epoch = [0] * k
        self._pending: list[_Dwell] = []
        self._prune_above = PRUNE_ABOVE  # the longest a stream buffer grows to unpruned (see _prune)
        self._suspects: list[tuple[float, np.ndarray]] = []
        # Stamp glitches are told from jumps per stream before anything else sees them.
        self._length_gate = StampGate(settings.max_gap)
        self._stream_gates = [StampGate(settings.max_gap) for _ in range(k)]
        # Pooled lag sums of each row over its dwells: the cables, then the streams' channels.
        self._pools = [NoisePool() for _ in range(self.sensors.rows)]
        rows = np.arange(self.sensors.rows)  # each stream's pools, in its channels' order
        self._stream_pools = [[self._pools[r] for r in rows[where].tolist()] for _, where in self.streams]

    @property
    def stamp(self) -> float | None:
        """The last cable-length stamp taken (seconds; stamp glitches left out), or None."""
        return self._last_length

    @property
    def stream_stamps(self) -> tuple[float | None, ...]:
        """The last stamp taken of each other stream (seconds; stamp glitches left out), None
        for one not heard yet."""
        return tuple(self._last_sample)

    # --- input -------------------------------------------------------------------------
    def add_lengths(
        self, stamp: float, lengths: np.ndarray | Sequence[float], efforts: np.ndarray | None = None
    ) -> list[RestPose]:
        """A cable-length sample (stamp in seconds, m encoder readings in metres), and the
        cables' tensions (m, newtons) where the driver measures them. ``lengths``: an array, or
        Python floats (a tuple or list: the node's readers give them so, no array made)."""
        payload = (lengths.tolist() if isinstance(lengths, np.ndarray) else lengths, efforts)
        gated = self._length_gate.push(stamp, payload)
        if gated is None:
            return self._take_lengths(stamp, payload)
        return [pose for t, q in self._count(*gated) for pose in self._take_lengths(t, q)]

    def add_sample(self, stream: int, stamp: float, value) -> list[RestPose]:
        """A sample of stream ``stream`` (its channels' values, in their units; a float for
        one channel, e.g. an inclinometer's tilt in radians), stamped in seconds."""
        gated = self._stream_gates[stream].push(stamp, value)
        if gated is None:
            return self._take_sample(stream, stamp, value)
        return [pose for t, a in self._count(*gated) for pose in self._take_sample(stream, t, a)]

    def _count(self, passed: list[tuple], outliers: int, duplicate: bool) -> list[tuple]:
        if duplicate:
            self.counts["sample_duplicate_stamp"] += 1
        elif outliers:
            self.counts["sample_stamp_outlier"] += outliers
        return passed

    def _take_lengths(self, stamp: float, payload) -> list[RestPose]:
        done: list[RestPose] = []
        last = self._last_length
        if last is not None and stamp <= last:
            if stamp == last:
                self.counts["sample_duplicate_stamp"] += 1
                return done
            # Time went backwards (a bag played in a loop, a sim-time reset): what was open
            # cannot be continued; finish what is pending with the data at hand.
            self.counts["time_jump"] += 1
            done += self._close_run() if self._run is not None else []
            self._length_epoch += 1
            self._epoch_start = stamp
            self._suspects = []
        elif last is not None and stamp - last > self.settings.max_gap and self._run is not None:
            done += self._close_run()
        self._last_length = stamp
        run = self._run
        summed = None if run is None else self._summed_near(payload[0])  # the run's sums with it, if near
        if run is not None and summed is None:
            # Off the run's mean: a spike, or motion. Motion shows in consecutive samples;
            # an isolated spike is dropped and the run goes on.
            self._suspects.append((stamp, payload))
            if len(self._suspects) < SUSPECTS_FOR_MOTION:
                return done
            suspects, self._suspects = self._suspects, []
            done += self._close_run()
            for t, q in suspects:
                self._append(t, q)
        else:
            if self._suspects:
                self.counts["sample_outlier"] += len(self._suspects)
                self._suspects = []
            self._append(stamp, payload, summed)
        if self._pending:
            done += self._finish_ready(stamp)
        return done

    def _append(self, stamp: float, payload, summed: list[float] | None = None) -> None:
        """The sample (stamp s, (lengths: m floats, m; tensions or None)) into the open run (a
        new one if none); ``summed``: the run's sums with it added, where the caller has them
        (:meth:`~.rest_arrays.ArrayIntake._summed_near`)."""
        lengths, efforts = payload
        run = self._run if self._run is not None else self._start_run(stamp)
        run.end = stamp
        if len(run.stamps) < self.settings.max_samples:
            run.stamps.append(stamp)
            run.lengths += lengths
            run.efforts.append(efforts)
            self._sum = summed if summed is not None else list(map(add, self._sum, lengths))

    def _start_run(self, stamp: float) -> _Dwell:
        """A new run of cable-length samples from ``stamp`` (s), empty."""
        self._run = _Dwell(start=stamp, end=stamp, epoch=self._length_epoch)
        self._sum = [0.0] * self.n_cables
        return self._run

    def _take_sample(self, stream: int, stamp: float, value) -> list[RestPose]:
        last = self._last_sample[stream]
        done: list[RestPose] = []
        if last is not None and stamp <= last:
            if stamp == last:
                self.counts["sample_duplicate_stamp"] += 1
                return done
            self.counts["time_jump"] += 1
            self._stream_epoch[stream] += 1
        self._last_sample[stream] = stamp
        self._samples[stream].append((self._stream_epoch[stream], stamp, value))
        if self._pending and self._last_length is not None:
            done += self._finish_ready(self._last_length)
        if len(self._samples[stream]) > self._prune_above:
            self._prune()
        return done

    def flush(self) -> list[RestPose]:
        """End of data: judge the open run and finish every pending dwell. Samples still held
        for an unconfirmed jump are dropped as stamp outliers."""
        held = self._length_gate.drop_held() + sum(g.drop_held() for g in self._stream_gates)
        if held:
            self.counts["sample_stamp_outlier"] += held
        done = self._close_run() if self._run is not None else []
        pending, self._pending = self._pending, []
        return done + [p for p in (self._finish(d) for d in pending) if p is not None]

    # --- internals ---------------------------------------------------------------------
    def _close_run(self) -> list[RestPose]:
        run, self._run = self._run, None
        self._suspects = []
        s = self.settings
        if run is None or run.end - run.start < self._shortest_run():
            return []  # the robot was moving (or barely paused): not a dwell
        self.counts["dwells_found"] += 1
        usable_start, usable_end = run.start + s.settle_time, run.end - s.trim_time
        if usable_end - usable_start < s.min_duration:
            self.counts["rejected_too_short"] += 1
            return []
        run.start, run.end = usable_start, usable_end
        run.stream_epochs = tuple(self._stream_epoch)
        self._pending.append(run)
        return []

    def _caught_up(self, dwell: _Dwell, now: float) -> bool:
        """Have the other streams passed the dwell's end (or waited long enough)?"""
        ready = all(
            e > mine or (e == mine and t is not None and t >= dwell.end)
            for e, mine, t in zip(self._stream_epoch, dwell.stream_epochs, self._last_sample)
        )
        if ready:
            return True
        if self._length_epoch > dwell.epoch:  # the cable stream restarted: wait from there
            return self._epoch_start is not None and now - self._epoch_start > self.settings.max_latency
        return now - dwell.end > self.settings.max_latency

    def _finish_ready(self, now: float) -> list[RestPose]:
        done, still = [], []
        for dwell in self._pending:
            if self._caught_up(dwell, now):
                pose = self._finish(dwell)
                if pose is not None:
                    done.append(pose)
            else:
                still.append(dwell)
        self._pending = still
        return done

    def _prune(self) -> None:
        """Forget samples no open or pending dwell can use."""
        for k, buf in enumerate(self._samples):
            needed = [(d.stream_epochs[k], d.start) for d in self._pending]
            if self._run is not None:
                needed.append((self._stream_epoch[k], self._run.start))
            if needed:
                keep_from = min(needed)
            elif self._last_length is not None:
                keep_from = (self._stream_epoch[k], self._last_length - self.settings.max_latency)
            else:
                continue
            for _ in range(bisect_left(buf, keep_from, key=_epoch_stamp)):  # the samples before keep_from lead
                buf.popleft()
        # The next prune once a buffer grew by PRUNE_ABOVE samples: a dwell longer than that keeps
        # its samples, and pruning at each of its samples would find nothing to drop.
        self._prune_above = PRUNE_ABOVE + max(map(len, self._samples), default=0)

    def _finish(self, dwell: _Dwell) -> RestPose | None:
        s, cables = self.settings, self.sensors.cables
        # The run's stamps rise: the span averaged is one slice of its samples.
        first, stop = bisect_left(dwell.stamps, dwell.start), bisect_right(dwell.stamps, dwell.end)
        if stop == first:  # (samples beyond max_samples are not kept: none may be left in the span)
            return self._reject("too_short")
        n, m = stop - first, self.n_cables
        # (the floats read in one pass, their count given: a third less than np.array's)
        stamps = np.fromiter(dwell.stamps[first:stop], float, n)
        lengths = np.fromiter(dwell.lengths[first * m : stop * m], float, n * m).reshape(n, m)  # (n, m) m
        mean_l, count_l, _, keep_l = robust_average(lengths, cables.noise, s.outlier_threshold, cables.resolution)
        fewest = least_count(count_l)
        if fewest < (1 - s.max_outlier_fraction) * len(lengths):
            return self._reject("too_many_outliers")
        averaged = self._streams_averaged(dwell)
        if isinstance(averaged, str):
            return self._reject(averaged)
        self.counts["dwells_kept"] += 1
        # Only a kept dwell enters the pools (a rejected one may be motion, not noise).
        sums = lag_sums(lengths, keep_l, mean_l, stamps, count_l)
        pools = self._pools
        rows = self.sensors.rows
        values, sigmas, counts = np.empty(rows), np.empty(rows), np.empty(rows, dtype=int)
        values[:m], counts[:m] = mean_l, fewest
        sigmas[:m] = _sigmas(pools[:m], cables.noise, sums, cables.resolution)
        for (stream, where), stream_pools, (mean, count, stream_sums) in zip(
            self.streams, self._stream_pools, averaged
        ):
            values[where], counts[where] = mean, count
            sigmas[where] = _sigmas(stream_pools, stream.noise, stream_sums)
        efforts = dwell.efforts[first:stop]
        # The tension of a dwell: the mean of its samples' efforts, if every sample had them.
        tensions = None if any(e is None for e in efforts) else np.add.reduce(_stacked(efforts), axis=0) / len(efforts)
        return RestPose(dwell.start, dwell.end, values, sigmas, counts, m, tensions)

    def _streams_averaged(self, dwell: _Dwell) -> list | str:
        """Every other stream's samples over the dwell's span: (mean, kept count, lag sums) per
        channel each, or the reason the dwell is rejected (the first stream's to fail, in their
        order: silent, unsteady, too many outliers)."""
        s = self.settings
        blocks = [self._span_samples(k, dwell) for k in range(len(self.streams))]
        noises = [stream.noise for stream, _ in self.streams]
        statistics = stream_statistics([b and b[:2] for b in blocks], noises, s.outlier_threshold)
        averaged = []
        for (stream, _), block, got in zip(self.streams, blocks, statistics):
            if got is None:
                return f"{stream.name}_silent"
            mean, count, mad, sums = got
            if any(spread > stream.max_spread for spread in mad.tolist()):  # (a channel or few: on floats)
                return stream.unsteady
            if least_count(count) < (1 - s.max_outlier_fraction) * len(block[0]):
                return "too_many_outliers"
            averaged.append((block[2](mean), count, sums))
        return averaged

    def _span_samples(self, k: int, dwell: _Dwell):
        """Stream ``k``'s samples over the dwell's span: stamps (n,) s, values (n, channels) in
        the coordinates they are averaged in, and the map of their mean back to a reading; None
        when fewer than the stream's ``min_samples``."""
        stream, _ = self.streams[k]
        mine, buf = dwell.stream_epochs[k], self._samples[k]
        first = bisect_left(buf, (mine, dwell.start), key=_epoch_stamp)
        inside = list(islice(buf, first, bisect_right(buf, (mine, dwell.end), key=_epoch_stamp)))
        if len(inside) < stream.min_samples:
            return None
        # (epoch, stamp, values) rows: one column at a time (an array of the tuples costs several times more)
        channels = len(stream.rows)
        times = np.fromiter(map(_STAMP, inside), float, len(inside))
        shape = float if channels == 1 else np.dtype((float, channels))  # a float each, or a row of channels
        values = np.fromiter(map(_VALUES, inside), shape, len(inside)).reshape(len(inside), channels)
        return (times, *stream.around_first(values))  # angles, rotations: from the first (none split at a wrap)

    def _reject(self, reason: str) -> None:
        self.counts[f"rejected_{reason}"] += 1
        return None

    def summary(self) -> dict[str, int]:
        """Dwells found, kept, rejected by reason, and samples dropped by reason."""
        return dict(sorted(self.counts.items()))


_STAMP, _VALUES = itemgetter(1), itemgetter(2)  # of a stream buffer's sample (epoch, stamp, values)
_epoch_stamp = itemgetter(0, 1)  # a buffer's sample by its place in the buffer: (epoch, stamp) (a bisection's key)


def _stacked(rows: list[np.ndarray]) -> np.ndarray:
    """Equal rows (k,), at least one, stacked (n, k): as ``np.array(rows)``, in a third less time."""
    return np.concatenate(rows).reshape(len(rows), -1)


def _sigmas(pools: list[NoisePool], noise: float, sums: tuple, resolution: float = 0.0) -> list[float]:
    """The standard deviation of the dwell mean of each channel of one sensor (its ``pools``,
    one a channel), its lag sums (:func:`~.dwell_noise.lag_sums`: arrays, one entry a channel)
    joining its pool first (:func:`~.dwell_noise.dwell_sigma`)."""
    return [
        dwell_sigma(pool, noise, *channel, resolution) for pool, *channel in zip(pools, *(x.tolist() for x in sums))
    ]
