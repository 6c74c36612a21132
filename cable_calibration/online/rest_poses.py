"""Rest-pose extraction: dwells found in the raw sensor streams and averaged into poses.

Inclinometers read tilt only at rest (motion adds acceleration to what they measure), so the
calibration uses dwells: spans where every cable length holds still. Streams arrive sample
by sample, unsynchronized and at their own rates; everything is driven by the samples'
stamps (seconds), never by a clock, so a replay gives the same poses as the live run.

A run of cable-length samples lasts while every cable stays within ``length_tolerance`` of
the run's mean (a lone sample off it is a spike and is dropped; three in a row are motion). When it ends (the lengths move, the stream pauses longer than ``max_gap``, or
time jumps backwards) it is judged: its first ``settle_time`` (the platform still swinging)
and last ``trim_time`` (motion starting) are dropped, and what is left must last
``min_duration``. It is then finished once the tilt streams have passed its end (or after
``max_latency`` of stream time): each channel is cleaned of outliers by median and MAD, the
tilts must be steady (robust spread under ``max_tilt_spread``) and both inclinometers must
have spoken, and the kept samples are averaged, with standard deviation
``max(sensor noise, sample spread) / sqrt(count)``.
"""
from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field

import numpy as np

from ..model.measurement import Observations
from ..model.robot import Noise
from ..setting import setting

SUSPECTS_FOR_MOTION = 3  # consecutive off-mean length samples that mean the robot moves


@dataclass(frozen=True)
class RestSettings:
    """Thresholds of the dwell detector (seconds, metres, radians); see the module docstring.
    ``cable_noise`` and ``tilt_noise`` are one sample's standard deviations."""

    length_tolerance: float = setting(1e-4, "m", "A dwell lasts while every cable stays this close to the dwell's mean.", low=0.0, low_open=True)
    min_duration: float = setting(1.0, "s", "Shortest usable dwell, after settling and trimming.", low=0.0, low_open=True)
    settle_time: float = setting(0.5, "s", "Dropped at the start of a dwell (the platform still swings).", low=0.0)
    trim_time: float = setting(0.1, "s", "Dropped at the end of a dwell (motion starting).", low=0.0)
    max_gap: float = setting(0.25, "s", "A pause of the cable stream longer than this ends a dwell.", low=0.0, low_open=True)
    max_latency: float = setting(0.5, "s", "How long a finished dwell waits for late inclinometer samples.", low=0.0, low_open=True)
    min_tilt_samples: int = setting(10, "", "Fewer inclinometer samples than this in a dwell: that sensor is silent.", low=1)
    max_tilt_spread: float = setting(1e-4, "rad", "Robust spread of the tilt over a dwell above which the platform is not at rest.", low=0.0, low_open=True)
    outlier_threshold: float = setting(5.0, "MAD", "Samples further than this many robust deviations from the dwell median are dropped.", low=0.0, low_open=True)
    max_outlier_fraction: float = 0.2
    max_samples: int = 5000
    cable_noise: float = Noise.cable  # the settings noise.cable and noise.tilt (declared on Noise)
    tilt_noise: float = Noise.tilt


@dataclass(frozen=True)
class RestPose:
    """One averaged dwell. ``readings`` (6,) metres and ``tilts`` (2,) radians with their
    standard deviations; ``start``/``end``: the span averaged (stamps, seconds); counts of the
    samples kept."""

    start: float
    end: float
    readings: np.ndarray
    tilts: np.ndarray
    sigma_readings: np.ndarray
    sigma_tilts: np.ndarray
    n_lengths: int
    n_tilts: tuple[int, int]

    @property
    def key(self) -> tuple[float, float]:
        """What identifies this pose over its life: its stamp span. (The window refuses a pose
        whose span overlaps a member's, so no two members share one; an object's ``id()``
        would not do, CPython reuses the ids of freed objects.)"""
        return (self.start, self.end)


def observations_of(poses: list[RestPose]) -> Observations:
    """The engine's observations of a list of rest poses."""
    return Observations(
        np.array([p.readings for p in poses]).reshape(-1, 6),
        np.array([p.tilts for p in poses]).reshape(-1, 2),
        np.array([p.sigma_readings for p in poses]).reshape(-1, 6),
        np.array([p.sigma_tilts for p in poses]).reshape(-1, 2),
    )


@dataclass
class _Dwell:
    start: float  # first sample of the run
    end: float  # last sample of the run
    epoch: int = 0  # of the cable stream
    tilt_epochs: tuple[int, int] = (0, 0)  # of the tilt streams when the run ended
    stamps: list = field(default_factory=list)
    lengths: list = field(default_factory=list)


def _robust_mean(values: np.ndarray, noise: float, threshold: float):
    """Mean, spread and kept count of ``values`` (n, k) per column after dropping samples more
    than ``threshold`` robust deviations from the median (scale floored at half the noise)."""
    median = np.median(values, axis=0)
    mad = 1.4826 * np.median(np.abs(values - median), axis=0)
    scale = np.maximum(mad, 0.5 * noise)
    keep = np.abs(values - median) <= threshold * scale
    count = keep.sum(axis=0)
    mean = np.where(count > 0, np.sum(np.where(keep, values, 0.0), axis=0) / np.maximum(count, 1), median)
    var = np.sum(np.where(keep, (values - mean) ** 2, 0.0), axis=0) / np.maximum(count - 1, 1)
    return mean, np.sqrt(var), count, mad


class RestPoseExtractor:
    """Streaming dwell detector. Feed it with :meth:`add_lengths` and :meth:`add_tilt`; each
    returns the rest poses that sample completed. :attr:`counts` tallies dwells found, kept
    and rejected (by reason) and samples dropped (by reason)."""

    def __init__(self, settings: RestSettings = RestSettings()):
        self.settings = settings
        self.counts: Counter = Counter()
        self._run: _Dwell | None = None
        self._sum = np.zeros(6)
        self._last_length: float | None = None
        self._last_tilt: list[float | None] = [None, None]
        self._tilts: list[deque] = [deque(), deque()]  # (epoch, stamp, tilt) per inclinometer
        # Each stream counts its backward time jumps (a bag played in a loop, a sim-time reset).
        # A dwell takes the tilt samples of the epochs the tilt streams were in when it ended,
        # never a later (or earlier) pass's samples with the same stamps.
        self._length_epoch = 0
        self._epoch_start: float | None = None
        self._tilt_epoch = [0, 0]
        self._pending: list[_Dwell] = []
        self._suspects: list[tuple[float, np.ndarray]] = []

    # --- input -------------------------------------------------------------------------
    def add_lengths(self, stamp: float, lengths: np.ndarray) -> list[RestPose]:
        """A cable-length sample (stamp in seconds, six encoder readings in metres)."""
        s = self.settings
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
        elif last is not None and stamp - last > s.max_gap and self._run is not None:
            done += self._close_run()
        self._last_length = stamp
        run = self._run
        if run is not None and np.max(np.abs(lengths - self._sum / len(run.lengths))) > s.length_tolerance:
            # Off the run's mean: a spike, or motion. Motion shows in consecutive samples;
            # an isolated spike is dropped and the run goes on.
            self._suspects.append((stamp, lengths))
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
            self._append(stamp, lengths)
        done += self._finish_ready(stamp)
        return done

    def _append(self, stamp: float, lengths: np.ndarray) -> None:
        run = self._run
        if run is None:
            run = self._run = _Dwell(start=stamp, end=stamp, epoch=self._length_epoch)
            self._sum = np.zeros(6)
        run.end = stamp
        if len(run.lengths) < self.settings.max_samples:
            run.stamps.append(stamp)
            run.lengths.append(lengths)
            self._sum += lengths

    def add_tilt(self, sensor: int, stamp: float, tilt: float) -> list[RestPose]:
        """A tilt sample of inclinometer ``sensor`` (0 or 1): stamp in seconds, radians."""
        last = self._last_tilt[sensor]
        done: list[RestPose] = []
        if last is not None and stamp <= last:
            if stamp == last:
                self.counts["sample_duplicate_stamp"] += 1
                return done
            self.counts["time_jump"] += 1
            self._tilt_epoch[sensor] += 1
        self._last_tilt[sensor] = stamp
        self._tilts[sensor].append((self._tilt_epoch[sensor], stamp, tilt))
        if self._pending and self._last_length is not None:
            done += self._finish_ready(self._last_length)
        if len(self._tilts[sensor]) > 256:  # pruning every sample costs more than it saves
            self._prune()
        return done

    def flush(self) -> list[RestPose]:
        """End of data: judge the open run and finish every pending dwell."""
        done = self._close_run() if self._run is not None else []
        pending, self._pending = self._pending, []
        return done + [p for p in (self._finish(d) for d in pending) if p is not None]

    # --- internals ---------------------------------------------------------------------
    def _close_run(self) -> list[RestPose]:
        run, self._run = self._run, None
        self._suspects = []
        s = self.settings
        if run is None or run.end - run.start < 0.5 * s.min_duration:
            return []  # the robot was moving (or barely paused): not a dwell
        self.counts["dwells_found"] += 1
        usable_start, usable_end = run.start + s.settle_time, run.end - s.trim_time
        if usable_end - usable_start < s.min_duration:
            self.counts["rejected_too_short"] += 1
            return []
        run.start, run.end = usable_start, usable_end
        run.tilt_epochs = (self._tilt_epoch[0], self._tilt_epoch[1])
        self._pending.append(run)
        return []

    def _caught_up(self, dwell: _Dwell, now: float) -> bool:
        """Have the tilt streams passed the dwell's end (or waited long enough)?"""
        ready = all(
            e > mine or (e == mine and t is not None and t >= dwell.end)
            for e, mine, t in zip(self._tilt_epoch, dwell.tilt_epochs, self._last_tilt)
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
        """Forget tilt samples no open or pending dwell can use."""
        for k, buf in enumerate(self._tilts):
            needed = [(d.tilt_epochs[k], d.start) for d in self._pending]
            if self._run is not None:
                needed.append((self._tilt_epoch[k], self._run.start))
            if needed:
                keep_from = min(needed)
            elif self._last_length is not None:
                keep_from = (self._tilt_epoch[k], self._last_length - self.settings.max_latency)
            else:
                continue
            while buf and buf[0][:2] < keep_from:
                buf.popleft()

    def _finish(self, dwell: _Dwell) -> RestPose | None:
        s = self.settings
        stamps = np.asarray(dwell.stamps)
        span = (stamps >= dwell.start) & (stamps <= dwell.end)
        lengths = np.asarray(dwell.lengths)[span]
        mean_l, spread_l, count_l, _ = _robust_mean(lengths, s.cable_noise, s.outlier_threshold)
        if np.any(count_l < (1 - s.max_outlier_fraction) * len(lengths)):
            return self._reject("too_many_outliers")
        tilt_mean, tilt_sigma, tilt_count = [], [], []
        for k, buf in enumerate(self._tilts):
            mine = dwell.tilt_epochs[k]
            values = np.array([v for e, t, v in buf if e == mine and dwell.start <= t <= dwell.end])
            if len(values) < s.min_tilt_samples:
                return self._reject(f"inclinometer_{k + 1}_silent")
            mean_t, spread_t, count_t, mad_t = _robust_mean(values[:, None], s.tilt_noise, s.outlier_threshold)
            if mad_t[0] > s.max_tilt_spread:
                return self._reject("tilt_unsteady")
            if count_t[0] < (1 - s.max_outlier_fraction) * len(values):
                return self._reject("too_many_outliers")
            tilt_mean.append(mean_t[0])
            tilt_sigma.append(max(s.tilt_noise, spread_t[0]) / np.sqrt(count_t[0]))
            tilt_count.append(int(count_t[0]))
        self.counts["dwells_kept"] += 1
        return RestPose(
            start=dwell.start,
            end=dwell.end,
            readings=mean_l,
            tilts=np.array(tilt_mean),
            sigma_readings=np.maximum(s.cable_noise, spread_l) / np.sqrt(count_l),
            sigma_tilts=np.array(tilt_sigma),
            n_lengths=int(count_l.min()),
            n_tilts=(tilt_count[0], tilt_count[1]),
        )

    def _reject(self, reason: str) -> None:
        self.counts[f"rejected_{reason}"] += 1
        return None

    def summary(self) -> dict[str, int]:
        """Dwells found, kept, rejected by reason, and samples dropped by reason."""
        return dict(sorted(self.counts.items()))
