"""The calibration loop on samples: rest poses -> window -> identification -> acceptance ->
current geometry. Replay and the on-line node both drive this one class; it holds the loop's
state (the window, the schedule, the geometry in use, the change being recovered from) and
calls the rooms that do the work: :mod:`.rest_poses` (samples into poses), :mod:`.pose_entry`
(a pose solved at the geometry in use), :mod:`.window`,
:mod:`.change_detection`, :mod:`.trial` (one identification, pure), :mod:`.recovery` (the
course of a change). Its data types are in :mod:`.loop_types`.

Everything is driven by the samples' stamps (seconds), never by a clock: identification is
due ``period`` seconds of stamp time after the last one, when the window holds enough poses
and new ones came. An identification is three steps so that the node can run the middle one
off its subscription thread: :meth:`prepare` snapshots what it needs,
:func:`~.trial.run_job` is pure (it touches no shared state), :meth:`apply` installs an
accepted result. ``identify_now`` does all three in sequence, as replay does.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Sequence

import numpy as np

from ..estimation.noise_components import per_sample_noise
from ..model.geometry import Geometry
from ..model.robot import Workspace
from . import recovery
from .acceptance import Decision
from .change_detection import Change, ChangeDetector
from .drift import RateEstimate, advanced
from .pose_entry import nearest_start, pose_entry
from .loop_types import CalibrationState, CalibratorConfig, Event, Job, LoopCounters, Outcome, Recovery
from .recovery import Turn
from .rest_poses import RestPose, RestPoseExtractor
from .stretch_source import StretchSource
from .trial import covariance_of, run_job
from .window import PoseWindow

STALE = "stale: the window or the geometry changed while it ran"


def residual_rms(result) -> dict[str, float]:
    """The RMS residual of each sensor of a fit, in its readings' units, by its ``rms_name``
    (``cable`` m, ``tilt`` rad)."""
    sensors = result.geometry.sensors
    resid = result.measured_residuals
    return {
        s.rms_name: float(np.sqrt(np.mean(resid[:, rows] ** 2))) for s, rows in zip(sensors.all, sensors.row_slices)
    }


class Calibrator:
    """The calibration loop of one robot (see the module docstring)."""

    def __init__(self, config: CalibratorConfig):
        self.config = config
        self.nominal = config.nominal
        self.convention = config.convention
        self.options = config.options
        self.rules = config.rules
        self.change_settings = config.change
        self.home = config.home if config.home is not None else Workspace().home(self.nominal)
        self.period = config.schedule.period_s
        self.min_poses = config.window.min_poses
        self.sensors = self.nominal.sensors
        self.extractor = RestPoseExtractor(config.rest, self.sensors)
        self.stretch = StretchSource(self.nominal.n_cables, config.stiffness, config.physics)
        self.window = PoseWindow(config.window.size, config.window.max_age_s, sensors=self.sensors)
        self.detector = ChangeDetector(config.change, config.convention, self.nominal.layout)
        self.counters = LoopCounters()
        self.generation = 0
        self.now: float | None = None
        self.recovery: Recovery | None = None
        self.events: list[Event] = []
        self.change_notice = ""  # a change found or resolved, until the next accepted update after it (a WARN)
        self._last_run: float | None = None
        self._new_poses = 0
        self._ready: bool | None = None  # _window_ready's answer, None: to be asked again (see there)
        self._noise_factors = self._no_factors()  # the current geometry's fit's noise factors, one per noise group
        self._rates = RateEstimate.none(self.nominal.n_cables)  # the creep the current geometry follows
        self.state = self.nominal_state()

    def nominal_state(self) -> CalibrationState:
        std = np.full(self.nominal.layout.n_params, np.nan)  # not estimated: not available
        noise = np.full(len(self.sensors.noise_groups), np.nan)
        return CalibrationState(
            geometry=self.nominal, std=std, noise=noise, offset_rates=np.zeros(self.nominal.n_cables)
        )

    def _no_factors(self) -> np.ndarray:
        """The noise factors of no fit: 1 for each noise group (the dwells' own noise)."""
        return np.ones(len(self.sensors.noise_groups))

    @property
    def noise_factors(self) -> np.ndarray:
        """The factors (cables, inclinometers 1, 2) the window's poses are weighed with: those
        of the noise the current geometry's fit found (1 before one)."""
        return self._noise_factors.copy()

    @property
    def fitted(self) -> frozenset[tuple[float, float]]:
        """The keys (:attr:`~.rest_poses.RestPose.key`) of the window poses the geometry in use
        was fitted on; the others are unseen by it, and may validate the next estimate."""
        return self.window.fitted

    # --- samples -----------------------------------------------------------------------
    def add_lengths(
        self, stamp: float, lengths: np.ndarray | Sequence[float], efforts: np.ndarray | None = None
    ) -> list[RestPose]:
        """A cable-length sample (lengths m: an array or floats; and the cables' measured
        tensions, newtons, if any); returns the rest poses it completed (already offered to the
        window)."""
        extractor = self.extractor
        done = extractor.add_lengths(stamp, lengths, efforts)
        # Stamp time is the extractor's: a lone wild stamp (a driver's clock glitch) is held
        # back and dropped there, and moves neither the schedule nor the window's ages.
        taken = extractor.stamp
        if taken is not None:
            if self.now is not None and taken < self.now:
                self._last_run = None  # time went backwards: restart the schedule from here
            self.now = taken
        return self._take(done) if done else done

    def add_quiet_lengths(self, stamps: np.ndarray, lengths: np.ndarray, efforts: np.ndarray | None = None) -> int:
        """Cable-length samples (stamps (N,) s, lengths (N, m) m, tensions (N, m) N or None)
        taken at once as far as they only extend the dwell in course
        (:meth:`.rest_poses.RestPoseExtractor.quiet_lengths`), up to the one at which an
        identification falls due; how many were taken. The same as :meth:`add_lengths` of
        each of them in turn (none completes a pose); the others are for that."""
        n = self.extractor.quiet_lengths(stamps, lengths)
        if n == 0 or (self.now is not None and stamps[0] < self.now):
            return 0
        n = self._due_within(stamps[:n])
        self.extractor.take_quiet_lengths(stamps[:n], lengths[:n], None if efforts is None else efforts[:n])
        self.now = float(stamps[n - 1])
        return n

    def _due_within(self, stamps: np.ndarray) -> int:
        """How many of ``stamps`` (s, rising) pass up to the first at which :meth:`due` would
        say yes, that one included (all if none), the window as it is."""
        if not self._window_ready():
            return len(stamps)
        if self._last_run is None:
            return 1
        due = stamps - self._last_run >= self.period
        return int(np.argmax(due)) + 1 if due.any() else len(stamps)

    def add_quiet_samples(self, streams: list[int], stamps: np.ndarray, values: np.ndarray) -> int:
        """Samples of the sensors' ``streams`` (column j of ``values`` (N, c) that of stream
        ``streams[j]``, stamps (N,) s) taken at once as far as the dwell extractor only stores
        them (:meth:`~.rest_arrays.ArrayIntake.quiet_samples`: none completes a pose); how many
        were taken. The same as :meth:`add_sample` of each of them in turn; the others are for that."""
        n = min(self.extractor.quiet_samples(k, stamps) for k in streams)
        for j, k in enumerate(streams if n else ()):
            self.extractor.take_quiet_samples(k, stamps[:n], values[:n, j])
        return n

    def add_sample(self, stream: int, stamp: float, value) -> list[RestPose]:
        """A sample of the sensors' stream ``stream`` (:attr:`~..model.sensors.SensorSet.streams`:
        e.g. an inclinometer's tilt, radians); returns the rest poses it completed."""
        done = self.extractor.add_sample(stream, stamp, value)
        return self._take(done) if done else done

    def flush(self) -> list[RestPose]:
        """End of data: finish the dwells still open."""
        return self._take(self.extractor.flush())

    def add_rest_poses(self, poses: list[RestPose]) -> list[RestPose]:
        """Rest poses found elsewhere (a dwell detector upstream, a simulated stream): each is
        offered as if the extractor had found it, and moves stamp time to its end."""
        for pose in poses:
            if self.now is None or pose.end > self.now:
                self.now = pose.end
        return self._take(list(poses))

    def take_events(self) -> list[Event]:
        """The change events since the last call (for the node's log and diagnostics)."""
        events, self.events = self.events, []
        return events

    def _take(self, poses: list[RestPose]) -> list[RestPose]:
        for pose in poses:
            self._offer(pose)
        return poses

    def geometry_at(self, stamp: float) -> Geometry:
        """The geometry in use, its offsets moved on to ``stamp`` by the creep it follows."""
        return advanced(self.state.geometry, self._rates.rates, stamp - self.state.updated_at)

    def _offer(self, pose: RestPose) -> None:
        """A new rest pose: solved at the geometry of its stamp (:mod:`.pose_entry`), tested for
        a change, offered to the window."""
        self._ready = None
        stamp = 0.5 * (pose.start + pose.end)
        geometry = self.geometry_at(stamp)
        free = self.convention.free(geometry.layout)
        start = nearest_start(self.window, pose, self.home)
        solved = pose_entry(pose, geometry, start, self.stretch, self._noise_factors, free, self.detector.armed)
        if solved is None:
            self.counters.window["rejected_wrong_assembly"] += 1
            return
        entry = solved.entry
        if self.now is not None:
            self.counters.window["aged_out"] += self.window.age_out(self.now)
        entered, why = self.window.offer(entry)
        self.counters.window[why] += 1
        if entered:
            self._new_poses += 1
        if self.detector.armed and why != "duplicate":
            change = self.detector.add(entry.pose.start, stamp, solved.z, entry.factor, geometry.to_vector()[free])
            if change is not None:
                self._on_change(change)

    # --- changes -----------------------------------------------------------------------
    def _on_change(self, change: Change) -> None:
        """A change found: the poses before it leave the window (archived), identification
        restarts on the poses since, and everyone hears of it (:func:`.recovery.begin`)."""
        self._ready = None
        self.recovery, event = recovery.begin(change, self.window, self.state.geometry, self.state.std)
        self.generation += 1  # a job still running was fitted across the change: stale
        self._new_poses = len(self.window)
        self._last_run = None
        self.window.mark_fitted(())  # the current geometry is not the changed robot's: every pose is unseen by it
        found = self.state.changes_detected + 1
        self.state = replace(self.state, changes_detected=found, last_change_stamp=change.since)
        self._tell(event)

    def _tell(self, event: Event) -> None:
        """A change found, resolved or not confirmed: the state's last words, an event for the
        log, and the diagnostics' notice until the next quiet update."""
        self.state = replace(self.state, last_change=event.text)
        self.events.append(event)
        self.change_notice = event.text

    def _after_rejection(self, outcome: Outcome, current: bool) -> None:
        """What a rejected outcome says of the recovery in course (:func:`.recovery.after_rejection`)."""
        self._ready = None
        full = len(self.window) >= self.window.size
        turn = recovery.after_rejection(self.recovery, outcome, current, full)
        if turn is Turn.BEGAN_LATER:
            self.recovery = recovery.move_change_point(self.recovery, self.window, outcome.misplaced)
            self.state = replace(self.state, last_change_stamp=self.recovery.change.since)
            self.generation += 1
            self._new_poses = len(self.window)
        elif turn is Turn.FALSE_ALARM:
            rec, self.recovery = self.recovery, None
            fitted, event = recovery.false_alarm(rec, self._offer, self.window, outcome.job.stamp)
            self.window.mark_fitted(fitted)
            self._tell(event)
            self._arm()
        elif turn is Turn.PRIOR_DROPPED:
            self.recovery = None

    def _arm(self, covariance: np.ndarray | None = None) -> None:
        """Test new poses against the current geometry (not the nominal: its error is not
        known), with its covariance (from the window's factors when not given)."""
        if self.state.status == "nominal" or recovery.holds_detector(self.recovery):
            self.detector.disarm()
            return
        if covariance is None:
            if not self.window.entries:
                return
            f = np.array([e.factor for e in self.window.entries])
            covariance = covariance_of(f)
        self.detector.arm(self.state.geometry, covariance, self.geometry_at)

    # --- schedule and identification ---------------------------------------------------
    def poses_needed(self) -> int:
        """Poses the window must hold for an identification: the configured minimum, or after
        a change the fewer that, with the geometry before it as a prior, are enough."""
        if self.recovery is not None:
            return min(self.min_poses, self.change_settings.recovery_poses)
        return self.min_poses

    def _too_few_to_validate(self) -> bool:
        """Are the poses the geometry in use was not fitted on too few to validate a new one?"""
        rules = self.rules
        return (
            rules.holdout_fraction > 0 and self.state.status != "nominal" and self.window.unseen < 2 * rules.min_holdout
        )

    def due(self, ignore_period: bool = False) -> bool:
        """Is an identification due at the current stamp time? (``ignore_period``: due as soon
        as the window holds enough poses and new ones came, as at the end of a replay.) Asked
        at every cable length: O(1), the window's readiness kept until something changes it."""
        ready = self._ready  # (read here first: the method call only when it must be asked again)
        if ready is None:
            ready = self._window_ready()
        if not ready or self.now is None:
            return False
        return ignore_period or self._last_run is None or self.now - self._last_run >= self.period

    def _window_ready(self) -> bool:
        """Enough poses, new ones since the last identification, and enough to validate (window
        poses the geometry in use was not fitted on): what :meth:`due` and :meth:`_due_within`
        ask before the period. Kept in ``_ready`` until a method that may change the answer
        (the window, the poses since the last identification, the poses marked fitted, the
        recovery and its prior, the state's status) clears it."""
        if self._ready is None:
            self._ready = (
                len(self.window) >= self.poses_needed() and self._new_poses > 0 and not self._too_few_to_validate()
            )
        return self._ready

    def waiting_for(self) -> str:
        """Why no identification is due, in words (for diagnostics)."""
        if self.now is None:
            return "no data"
        if len(self.window) < self.poses_needed():
            since = " since the change" if self.recovery is not None else ""
            return f"not enough poses{since}: {len(self.window)} of {self.poses_needed()} in the window"
        if self._new_poses == 0:
            return "no new poses since the last identification"
        if self._too_few_to_validate():
            counts = f"{self.window.unseen} of {2 * self.rules.min_holdout}"
            return f"waiting for poses to validate with: {counts} not yet fitted (half to fit, half to hold out)"
        return "waiting for the schedule"

    def prepare(self) -> Job | None:
        """Snapshot the window for an identification (None if the window is too small)."""
        if len(self.window) < max(2, self.poses_needed() // 2):
            return None
        self._ready = None
        self._last_run = self.now
        self._new_poses = 0
        entries = self.window.entries
        stamp = self.now if self.now is not None else 0.0
        return Job(
            generation=self.generation,
            stamp=stamp,
            poses=tuple(e.pose for e in entries),
            unseen=np.array([self.window.is_unseen(e) for e in entries], dtype=bool),
            observations=self.window.observations(),
            position=np.array([e.position for e in entries]),
            rotation=np.array([e.rotation for e in entries]),
            current=self.geometry_at(stamp),
            nominal=self.nominal,
            convention=self.convention,
            options=self.options,
            rules=self.rules,
            noise_factors=self._noise_factors.copy(),
            stamps=np.array([0.5 * (e.pose.start + e.pose.end) for e in entries]),
            rates=self._rates,
            track_drift=self.change_settings.track_drift,
            updates=self.state.updates,
            recovery=self.recovery,
            rechoose=recovery.rechooses(self.recovery, len(entries), self.min_poses),
        )

    def apply(self, outcome: Outcome, install: bool = True) -> Decision:
        """Judge an outcome against the window and geometry of now (stale if either changed
        while it ran) and count it; install it if accepted and ``install``. With ``install``
        False the caller holds an accepted outcome (a candidate) and may :meth:`install` it
        later, while it is still :meth:`is_current`. A rejected one may move the recovery
        from a change on (:meth:`_after_rejection`)."""
        job, decision = outcome.job, outcome.decision
        self.counters.identifications += 1
        current = self.is_current(job)
        if not current:
            decision = Decision(False, (STALE,), decision.holdout)
        self.counters.last_decision = decision
        if not decision.accepted:
            self.counters.rejected += 1
            self._after_rejection(outcome, current)
            return decision
        self.counters.accepted += 1
        if install:
            self.install(outcome)
        return decision

    def is_current(self, job: Job) -> bool:
        """Was ``job`` prepared from this window generation and the geometry in use now?"""
        return job.generation == self.generation and job.updates == self.state.updates

    def state_of(self, outcome: Outcome) -> CalibrationState:
        """The state an accepted outcome makes when installed on the current one."""
        job, r = outcome.job, outcome.result
        rms = residual_rms(r)
        groups = len(self.sensors.noise_groups)
        return replace(
            self.state,
            geometry=r.geometry,
            std=r.std.copy(),
            status="calibrated",
            residual_rms=rms,
            chi2_dof=r.chi2_dof,
            poses_used=r.n_poses,
            condition_number=r.condition_number,
            updated_at=job.stamp,
            updates=self.state.updates + 1,
            nominal_rms=dict(outcome.nominal.rms) if outcome.nominal else {},
            noise=(
                np.full(groups, np.nan)
                if outcome.scales is None
                else per_sample_noise(job.poses, outcome.scales.factors, self.sensors)
            ),
            offset_rates=outcome.rates.rates.copy() if outcome.rates is not None else np.zeros(self.nominal.n_cables),
        )

    def install(self, outcome: Outcome) -> None:
        """Make an accepted, current outcome the geometry in use."""
        job = outcome.job
        self._ready = None
        self.state = self.state_of(outcome)
        # The poses the fit used count as fitted; the held-out ones stay unseen, to validate
        # the next estimate. Members that took part take its poses and factors (members that
        # came while it ran keep theirs).
        row = {pose.key: i for i, pose in enumerate(job.poses)}
        train = outcome.train if outcome.train is not None else np.arange(len(job.poses))
        self.window.mark_fitted(job.poses[i].key for i in train)
        for entry in self.window.entries:
            i = row.get(entry.pose.key)
            if i is not None:
                entry.position, entry.rotation = outcome.position[i], outcome.rotation[i]
                entry.factor = outcome.factors[i]
                if self.stretch.from_statics and entry.pose.tensions is None:  # statics of the new geometry
                    entry.pose = self.stretch.apply(entry.pose, outcome.result.geometry, entry.position, entry.rotation)
        if outcome.scales is not None:
            self._noise_factors = outcome.scales.factors.copy()
        if outcome.rates is not None:
            self._report_drift(outcome.rates, job.stamp)
            self._rates = outcome.rates
        resolving = self.recovery is not None and job.recovery is self.recovery
        if not (resolving and not self.recovery.resolved):
            self.change_notice = ""  # the update after a change's resolution: quiet again
        if resolving:
            full = len(self.window) >= self.window.size
            self.recovery, event = recovery.resolve(self.recovery, outcome, self.convention, full)
            if event is not None:
                self._tell(event)
        self._arm(outcome.covariance)

    def _report_drift(self, rates: RateEstimate, stamp: float) -> None:
        """A creep that starts or stops being followed is an event."""
        if not np.array_equal(rates.tracked, self._rates.tracked):
            tracked = rates.tracked.any()
            text = f"creep followed: {rates.describe()}" if tracked else "no creep of an encoder offset any more"
            self.events.append(Event("drift", stamp, text))

    def identify_now(self) -> Decision | None:
        """Prepare, run and apply one identification in this thread (replay, services)."""
        job = self.prepare()
        if job is None:
            return None
        return self.apply(run_job(job))

    def reset(self) -> None:
        """Back to the nominal geometry, window cleared."""
        self._ready = None
        self.generation += 1
        self.window.clear()
        self.state = self.nominal_state()
        self._new_poses = 0
        self._last_run = None
        self.window.mark_fitted(())
        self._noise_factors = self._no_factors()
        self._rates = RateEstimate.none(self.nominal.n_cables)
        self.recovery = None
        self.change_notice = ""
        self.detector.disarm()

    def restore(self, state: CalibrationState, window_poses: list[RestPose], recovery: Recovery | None = None) -> None:
        """Install a saved state and window (the node's restart), and the change it was
        recovering from, if any (the window then holds the poses since the change)."""
        self._ready = None
        self.generation += 1
        self.window.clear()
        self.detector.disarm()
        self.state = replace(state, status="restored")
        self._noise_factors = self._no_factors()  # the window is weighed by the dwells' own noise until the next fit
        rates = np.asarray(state.offset_rates, dtype=float)
        self._rates = RateEstimate(rates, np.full(len(rates), np.nan), rates != 0)
        self.recovery = recovery
        for pose in window_poses:
            self._offer(pose)
        self._new_poses = 0 if recovery is None else len(self.window)
        # The saved geometry came from the window's poses (in a recovery it came from before the change).
        self.window.mark_fitted([e.pose.key for e in self.window.entries] if recovery is None else [])
        self._arm()
