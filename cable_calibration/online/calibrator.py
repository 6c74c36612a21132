"""The whole calibration loop on samples: rest poses -> window -> identification ->
acceptance -> current geometry. Replay and the on-line node both drive this one class.

Everything is driven by the samples' stamps (seconds), never by a clock: identification is
due ``period`` seconds of stamp time after the last one, when the window holds enough poses
and new ones came. An identification is three steps so that the node can run the middle one
off its subscription thread: :meth:`prepare` snapshots what it needs, :func:`run_job` is pure
(it touches no shared state), :meth:`apply` installs an accepted result. ``identify_now``
does all three in sequence, as replay does.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field, replace

import numpy as np

from ..estimation.residuals import Explained, explain
from .acceptance import AcceptanceRules, Decision, HoldoutScore, judge
from ..model.geometry import N_PARAMS, FrameConvention, Geometry
from ..estimation.identification import IdentificationOptions, IdentificationResult, identify, refine_poses
from ..model.kinematics import hangs_below_base
from ..model.robot import Workspace
from ..setting import setting
from ..model.measurement import Observations
from ..estimation.noise_components import USABLE, NoiseScales, describe_misfit, identify_with_noise_scales, per_sample_noise, scaled
from ..estimation.observability import information_factors
from .rest_poses import RestPose, RestPoseExtractor, RestSettings, observations_of
from .window import PoseWindow, WindowEntry, WindowSettings


@dataclass(frozen=True)
class Schedule:
    """When identifications run (seconds of stamp time)."""

    period_s: float = setting(60.0, "s", "Identification re-runs this often (stamp time) when new poses came.", low=0.0, low_open=True)


@dataclass(frozen=True)
class CalibratorConfig:
    """Everything one robot's calibration loop needs, as plain engine objects. ``nominal``:
    the nominal geometry, already in ``convention``. ``home``: the pose (p (3,) metres in
    A, R (3, 3) B to A) that seeds the first pose solve; None: ``Workspace().home(nominal)``."""

    nominal: Geometry
    convention: FrameConvention = FrameConvention()
    home: tuple[np.ndarray, np.ndarray] | None = None
    rest: RestSettings = RestSettings()
    window: WindowSettings = WindowSettings()
    schedule: Schedule = Schedule()
    options: IdentificationOptions = IdentificationOptions()
    rules: AcceptanceRules = AcceptanceRules()


@dataclass(frozen=True)
class CalibrationState:
    """The geometry in use (frames of the convention, metres and radians) and what is known
    about it. ``std``: (47,) standard deviations in :data:`~cable_calibration.model.geometry.PARAM_NAMES`
    order, 0 for the parameters the convention fixes. Throughout the engine NaN means "not
    available": the nominal's std (it is not estimated) and figures not yet computed; the
    published parameters write it as -1. ``updated_at``: stamp (s) of the last accepted
    update, 0 for none. ``status``: 'nominal', 'restored' or 'calibrated'. ``noise`` (3,):
    the per-sample noise the residuals imply for the cables (m), inclinometer 1 and 2 (rad):
    the configured noise times the fit's noise factors (see
    :mod:`~cable_calibration.estimation.noise_components`); ``chi2_dof`` is then that of the
    fit under the rescaled noise."""

    geometry: Geometry
    std: np.ndarray
    status: str = "nominal"
    residual_rms_cable: float = float("nan")
    residual_rms_tilt: float = float("nan")
    chi2_dof: float = float("nan")
    poses_used: int = 0
    condition_number: float = float("nan")
    updated_at: float = 0.0
    updates: int = 0
    nominal_rms_cable: float = float("nan")
    nominal_rms_tilt: float = float("nan")
    noise: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))


@dataclass(frozen=True)
class Job:
    """A snapshot for one identification (immutable inputs of :func:`run_job`)."""

    generation: int
    stamp: float
    poses: tuple[RestPose, ...]
    unseen: np.ndarray  # (N,) bool: poses the current geometry was not fitted on
    observations: Observations
    position: np.ndarray
    rotation: np.ndarray
    current: Geometry
    nominal: Geometry
    convention: FrameConvention
    options: IdentificationOptions
    rules: AcceptanceRules
    noise_factors: np.ndarray = field(default_factory=lambda: np.ones(3))  # of the current geometry's fit


@dataclass(frozen=True)
class Outcome:
    """A finished :class:`Job`: the identification on the whole window (None if none ran),
    the decision, and, when accepted, the information factors (N, 2, P) of its poses at the
    new geometry (for the window) and how the nominal explains the same window; ``scales``:
    the noise factors per sensor group the fit found (None if it did not get that far)."""

    job: Job
    result: IdentificationResult | None
    decision: Decision
    factors: np.ndarray | None = None
    nominal: Explained | None = None  # how the nominal geometry explains the same window
    scales: NoiseScales | None = None


@dataclass
class Report:
    """Counters for diagnostics and summaries, and the last decision (an object until it is
    printed: :attr:`last_summary` is its text)."""

    window: Counter = field(default_factory=Counter)
    identifications: int = 0
    accepted: int = 0
    rejected: int = 0
    last_decision: Decision | None = None

    @property
    def last_summary(self) -> str:
        return self.last_decision.summary if self.last_decision is not None else ""


def _holdout(unseen: np.ndarray, fraction: float) -> np.ndarray:
    """Indices held out of the trial fit: up to ``fraction`` of the window, spread evenly over
    the poses the current geometry was not fitted on (a pose it was fitted on would favour
    it unfairly)."""
    candidates = np.flatnonzero(unseen)
    if fraction <= 0 or len(unseen) < 5 or len(candidates) == 0:
        return np.arange(0)
    k = min(len(candidates), max(1, int(round(fraction * len(unseen)))))
    return np.unique(candidates[np.round(np.linspace(0, len(candidates) - 1, k)).astype(int)])


HOLDOUT_CLIP = 50.0  # a held-out pose's chi-square counts at most this much (an outlier under any geometry)


def _holdout_chi2(geometry: Geometry, obs: Observations, position, rotation) -> np.ndarray:
    """Chi-square of each held-out pose, fitted with ``geometry`` fixed, clipped at
    :data:`HOLDOUT_CLIP`. Both geometries are scored on the same poses, so the comparison is
    paired: measurement noise weighs on both alike."""
    _, _, chi2 = refine_poses(geometry, obs, position, rotation)
    return np.minimum(chi2, HOLDOUT_CLIP)


def run_job(job: Job) -> Outcome:
    """Identify on the window less its held-out poses, judge the held-out poses under the new
    and the current geometry, refit on the whole window, and apply the acceptance rules."""
    obs, n = job.observations, len(job.observations)
    hold = _holdout(job.unseen, job.rules.holdout_fraction)
    train = np.setdiff1d(np.arange(n), hold)
    kw = dict(convention=job.convention, options=job.options)
    # Every fit weighs each sensor group by the noise its residuals show (noise_components),
    # starting from the factors of the current geometry's fit: the trial that the held-out
    # poses judge is weighted as the geometry that will be installed.
    train_obs = obs.subset(train)
    trial0 = identify(scaled(train_obs, job.noise_factors), job.current, position0=job.position[train], rotation0=job.rotation[train], **kw)
    trial, trial_scales = identify_with_noise_scales(train_obs, trial0, factors0=job.noise_factors, **kw)
    if trial.status not in USABLE:  # a poor fit is still a geometry to validate
        decision = Decision(False, (f"identification {trial.status.value}: {trial.message}",), HoldoutScore.none())
        return Outcome(job, trial, decision)
    if len(hold):
        held = (obs.subset(hold), job.position[hold], job.rotation[hold])
        holdout = HoldoutScore.of(_holdout_chi2(trial.geometry, *held), _holdout_chi2(job.current, *held))
    else:
        holdout = HoldoutScore.none()
    position, rotation = job.position.copy(), job.rotation.copy()
    position[train], rotation[train] = trial.position, trial.rotation
    first = identify(scaled(obs, trial_scales.factors), trial.geometry, position0=position, rotation0=rotation, **kw)
    # The fit under the noise the residuals show: its covariance is honest where the dwells'
    # noise was not.
    full, scales = identify_with_noise_scales(obs, first, factors0=trial_scales.factors, **kw)
    misfit = None
    if np.max(scales.factors) > job.rules.misfit_factor:
        misfit = describe_misfit(full, obs, **kw)
    decision = judge(full, job.nominal, job.rules, holdout, misfit)
    factors = nominal = None
    if decision.accepted:
        factors = information_factors(full.geometry, full.position, full.rotation, scaled(obs, scales.factors).sigmas)
        factors = factors[:, :, job.convention.free_indices]
        nominal = explain(job.nominal, obs, full.position, full.rotation)
    return Outcome(job, full, decision, factors, nominal, scales)


class Calibrator:
    """The calibration loop of one robot (see the module docstring)."""

    def __init__(self, config: CalibratorConfig):
        self.config = config
        self.nominal = config.nominal
        self.convention = config.convention
        self.options = config.options
        self.rules = config.rules
        self.home = config.home if config.home is not None else Workspace().home(self.nominal)
        self.period = config.schedule.period_s
        self.min_poses = config.window.min_poses
        self.extractor = RestPoseExtractor(config.rest)
        self.window = PoseWindow(config.window.size, config.window.max_age_s)
        self.report = Report()
        self.generation = 0
        self.now: float | None = None
        self._last_run: float | None = None
        self._new_poses = 0
        self._fitted: set[tuple[float, float]] = set()  # keys of the rest poses the current geometry was fitted on
        self._noise_factors = np.ones(3)  # the current geometry's fit's noise factors (cables, inclinometers 1, 2)
        self.state = self.nominal_state()

    def nominal_state(self) -> CalibrationState:
        return CalibrationState(geometry=self.nominal, std=np.full(N_PARAMS, np.nan))  # not estimated: not available

    # --- samples -----------------------------------------------------------------------
    def add_lengths(self, stamp: float, lengths: np.ndarray) -> list[RestPose]:
        """A cable-length sample; returns the rest poses it completed (already offered to the
        window)."""
        done = self.extractor.add_lengths(stamp, lengths)
        # Stamp time is the extractor's: a lone wild stamp (a driver's clock glitch) is held
        # back and dropped there, and moves neither the schedule nor the window's ages.
        taken = self.extractor.stamp
        if taken is not None:
            if self.now is not None and taken < self.now:
                self._last_run = None  # time went backwards: restart the schedule from here
            self.now = taken
        return self._take(done)

    def add_tilt(self, sensor: int, stamp: float, tilt: float) -> list[RestPose]:
        return self._take(self.extractor.add_tilt(sensor, stamp, tilt))

    def flush(self) -> list[RestPose]:
        """End of data: finish the dwells still open."""
        return self._take(self.extractor.flush())

    def _take(self, poses: list[RestPose]) -> list[RestPose]:
        for pose in poses:
            self._offer(pose)
        return poses

    def _offer(self, pose: RestPose) -> None:
        obs = observations_of([pose])
        geometry = self.state.geometry
        # Start the pose solve from the window pose whose readings are closest (the same
        # assembly mode), else from home.
        if self.window.entries:
            dist = [np.linalg.norm(e.pose.readings - pose.readings) for e in self.window.entries]
            near = self.window.entries[int(np.argmin(dist))]
            start = (near.position, near.rotation)
        else:
            start = self.home
        # A start for the joint fit, not the final pose: a loose tolerance is plenty.
        position, rotation, _ = refine_poses(geometry, obs, *start, rtol=1e-6, max_iterations=30)
        # Tensions under a geometry still centimetres off are not a safe test (legitimate
        # poses come out slightly negative); the assembly mode is.
        if not hangs_below_base(geometry, position, rotation)[0]:
            self.report.window["rejected_wrong_assembly"] += 1
            return
        # Weighted as the window's members are: by the noise the last fit's residuals showed.
        factor = information_factors(geometry, position, rotation, scaled(obs, self._noise_factors).sigmas)
        entry = WindowEntry(pose, position[0], rotation[0], factor[0][:, self.convention.free_indices])
        if self.now is not None:
            self.report.window["aged_out"] += self.window.age_out(self.now)
        entered, why = self.window.offer(entry)
        self.report.window[why] += 1
        if entered:
            self._new_poses += 1

    # --- schedule and identification ---------------------------------------------------
    def due(self, ignore_period: bool = False) -> bool:
        """Is an identification due at the current stamp time? (``ignore_period``: due as soon
        as the window holds enough poses and new ones came, as at the end of a replay.)"""
        if len(self.window) < self.min_poses or self._new_poses == 0 or self.now is None:
            return False
        return ignore_period or self._last_run is None or self.now - self._last_run >= self.period

    def waiting_for(self) -> str:
        """Why no identification is due, in words (for diagnostics)."""
        if self.now is None:
            return "no data"
        if len(self.window) < self.min_poses:
            return f"not enough poses: {len(self.window)} of {self.min_poses} in the window"
        if self._new_poses == 0:
            return "no new poses since the last identification"
        return "waiting for the schedule"

    def prepare(self) -> Job | None:
        """Snapshot the window for an identification (None if the window is too small)."""
        if len(self.window) < max(2, self.min_poses // 2):
            return None
        self._last_run = self.now
        self._new_poses = 0
        entries = self.window.entries
        return Job(
            generation=self.generation,
            stamp=self.now if self.now is not None else 0.0,
            poses=tuple(e.pose for e in entries),
            unseen=np.array([e.pose.key not in self._fitted for e in entries], dtype=bool),
            observations=self.window.observations(),
            position=np.array([e.position for e in entries]),
            rotation=np.array([e.rotation for e in entries]),
            current=self.state.geometry,
            nominal=self.nominal,
            convention=self.convention,
            options=self.options,
            rules=self.rules,
            noise_factors=self._noise_factors.copy(),
        )

    def apply(self, outcome: Outcome) -> Decision:
        """Install an accepted outcome (if its job still matches the window and geometry)."""
        job, decision = outcome.job, outcome.decision
        self.report.identifications += 1
        if job.generation != self.generation or job.current is not self.state.geometry:
            decision = Decision(False, ("stale: the window or the geometry changed while it ran",), decision.holdout)
        self.report.last_decision = decision
        if not decision.accepted:
            self.report.rejected += 1
            return decision
        r = outcome.result
        self.report.accepted += 1
        self.state = CalibrationState(
            geometry=r.geometry,
            std=r.std.copy(),
            status="calibrated",
            residual_rms_cable=float(np.sqrt(np.mean(r.cable_residuals**2))),
            residual_rms_tilt=float(np.sqrt(np.mean(r.tilt_residuals**2))),
            chi2_dof=r.chi2_dof,
            poses_used=r.n_poses,
            condition_number=r.condition_number,
            updated_at=job.stamp,
            updates=self.state.updates + 1,
            nominal_rms_cable=outcome.nominal.rms_cable if outcome.nominal else float("nan"),
            nominal_rms_tilt=outcome.nominal.rms_tilt if outcome.nominal else float("nan"),
            noise=per_sample_noise(job.poses, outcome.scales.factors) if outcome.scales is not None else np.full(3, np.nan),
        )
        # Members that took part in the fit take its poses and factors (members that came
        # while it ran keep theirs).
        row = {pose.key: i for i, pose in enumerate(job.poses)}
        self._fitted = set(row)
        for entry in self.window.entries:
            i = row.get(entry.pose.key)
            if i is not None:
                entry.position, entry.rotation, entry.factor = r.position[i], r.rotation[i], outcome.factors[i]
        if outcome.scales is not None:
            self._noise_factors = outcome.scales.factors.copy()
        return decision


    def identify_now(self) -> Decision | None:
        """Prepare, run and apply one identification in this thread (replay, services)."""
        job = self.prepare()
        if job is None:
            return None
        return self.apply(run_job(job))

    def reset(self) -> None:
        """Back to the nominal geometry, window cleared."""
        self.generation += 1
        self.window.clear()
        self.state = self.nominal_state()
        self._new_poses = 0
        self._last_run = None
        self._fitted = set()
        self._noise_factors = np.ones(3)

    def restore(self, state: CalibrationState, window_poses: list[RestPose]) -> None:
        """Install a saved state and window (the node's restart)."""
        self.generation += 1
        self.window.clear()
        self.state = replace(state, status="restored")
        self._noise_factors = np.ones(3)  # the window is weighed by the dwells' own noise until the next fit
        for pose in window_poses:
            self._offer(pose)
        self._new_poses = 0
        self._fitted = {e.pose.key for e in self.window.entries}  # the saved geometry came from them
