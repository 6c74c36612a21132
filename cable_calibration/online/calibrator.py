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
from scipy.stats import chi2 as chi2_distribution

from ..estimation.residuals import Explained, explain
from .acceptance import AcceptanceRules, Decision, HoldoutScore, judge
from ..model.geometry import N_CABLES, FrameConvention, Geometry
from ..estimation.identification import IdentificationOptions, IdentificationResult, identify, model_point, refine_poses
from ..estimation.lm import loss_function
from ..model.kinematics import hangs_below_base
from ..model.robot import Physics, Workspace
from ..model.rotations import log_so3
from ..setting import setting
from ..model.measurement import Observations
from ..estimation.noise_components import USABLE, NoiseScales, describe_misfit, identify_with_noise_scales, per_sample_noise, scaled
from ..estimation.identifiability import identifiable_free, pulley_report
from ..estimation.observability import information_factors, projected_residuals
from .change_detection import Change, ChangeDetector, ChangeSettings
from .drift import RateEstimate, advanced, corrected, estimate_rates
from .recovery import Recovery, Release, choose_release, name_change, recovery_prior
from .rest_poses import RestPose, RestPoseExtractor, RestSettings, observations_of
from .stretch_source import StretchSource
from .window import PoseWindow, WindowEntry, WindowSettings


@dataclass(frozen=True)
class Schedule:
    """When identifications run (seconds of stamp time)."""

    period_s: float = setting(60.0, "s", "Identification re-runs this often (stamp time) when new poses came.", low=0.0, low_open=True)


@dataclass(frozen=True)
class CalibratorConfig:
    """Everything one robot's calibration loop needs, as plain engine objects. ``nominal``:
    the nominal geometry, already in ``convention``. ``home``: the pose (p (3,) metres in
    A, R (3, 3) B to A) that seeds the first pose solve; None: ``Workspace().home(nominal)``.
    ``stiffness`` (m,, newtons; 0 or None: rigid) and ``physics``: elastic cables and the
    platform whose weight they hold (:mod:`.stretch_source`)."""

    nominal: Geometry
    convention: FrameConvention = FrameConvention()
    home: tuple[np.ndarray, np.ndarray] | None = None
    rest: RestSettings = RestSettings()
    window: WindowSettings = WindowSettings()
    schedule: Schedule = Schedule()
    options: IdentificationOptions = IdentificationOptions()
    rules: AcceptanceRules = AcceptanceRules()
    change: ChangeSettings = ChangeSettings()
    stiffness: np.ndarray | None = None
    physics: Physics = Physics()


@dataclass(frozen=True)
class CalibrationState:
    """The geometry in use (frames of the convention, metres and radians) and what is known
    about it. ``std``: standard deviations in the geometry's layout (47,
    :data:`~cable_calibration.model.geometry.PARAM_NAMES`, for the 6-cable robot), 0 for the parameters the convention fixes. Throughout the engine NaN means "not
    available": the nominal's std (it is not estimated) and figures not yet computed; the
    published parameters write it as -1. ``updated_at``: stamp (s) of the last accepted
    update, 0 for none. ``status``: 'nominal', 'restored' or 'calibrated'. ``noise`` (3,):
    the per-sample noise the residuals imply for the cables (m), inclinometer 1 and 2 (rad):
    the configured noise times the fit's noise factors (see
    :mod:`~cable_calibration.estimation.noise_components`); ``chi2_dof`` is then that of the
    fit under the rescaled noise. ``offset_rates`` (6,, m/s): the creep of each encoder
    offset the loop follows (0: none; :mod:`.drift`); the offsets are those at
    ``updated_at``. ``changes_detected``: changes of the robot found since the state began
    (start or reset), the last one's start (``last_change_stamp``, s) and words
    (``last_change``)."""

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
    offset_rates: np.ndarray = field(default_factory=lambda: np.zeros(N_CABLES))
    changes_detected: int = 0
    last_change_stamp: float = 0.0
    last_change: str = ""


@dataclass(frozen=True)
class Job:
    """A snapshot for one identification (immutable inputs of :func:`run_job`). ``stamps``:
    each pose's mid-dwell stamp (s); ``current``: the geometry in use, its offsets moved on
    to ``stamp`` by ``rates``; ``updates``: the state's update count it was taken at;
    ``recovery``: the change being recovered from (the geometry before it is then a prior on
    what the change did not move)."""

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
    stamps: np.ndarray | None = None
    rates: RateEstimate = field(default_factory=RateEstimate.none)
    track_drift: bool = False
    updates: int = 0
    recovery: Recovery | None = None
    rechoose: bool = True  # in a recovery, choose again which groups the change moved (the poses since it are still few)


@dataclass(frozen=True)
class Outcome:
    """A finished :class:`Job`: the identification that was validated and is installed if
    accepted (None if none ran), the decision, and, when accepted, the information factors
    (N, 2, P) of every window pose at the new geometry with the poses found for them
    (``position``, ``rotation``), the covariance (P, P) of the free parameters, how the
    nominal explains the same window, and which poses the fit used (``train``);
    ``scales``: the noise factors per sensor group the fit found; ``rates``: the creep it
    follows; ``release``: in a recovery with a prior, the parameters it freed."""

    job: Job
    result: IdentificationResult | None
    decision: Decision
    factors: np.ndarray | None = None
    nominal: Explained | None = None  # how the nominal geometry explains the same window
    scales: NoiseScales | None = None
    rates: RateEstimate | None = None
    release: Release | None = None
    train: np.ndarray | None = None
    position: np.ndarray | None = None
    rotation: np.ndarray | None = None
    covariance: np.ndarray | None = None
    misplaced: int = 0  # in a recovery: how many of the first poses since the change were the robot before it


@dataclass
class Report:
    """Counters for diagnostics and summaries, the last decision (an object until it is
    printed: :attr:`last_summary` is its text), and the change events not yet handed on
    (:meth:`Calibrator.take_events`)."""

    window: Counter = field(default_factory=Counter)
    identifications: int = 0
    accepted: int = 0
    rejected: int = 0
    last_decision: Decision | None = None

    @property
    def last_summary(self) -> str:
        return self.last_decision.summary if self.last_decision is not None else ""


@dataclass(frozen=True)
class Event:
    """Something a person should hear of: ``kind`` ('change_found', 'change_resolved',
    'false_alarm', 'drift'), ``stamp`` (s) and the words."""

    kind: str
    stamp: float
    text: str


def _holdout(unseen: np.ndarray, fraction: float, minimum: int = 1) -> np.ndarray:
    """Indices held out of the trial fit: ``fraction`` of the window, at least ``minimum``,
    spread evenly over the poses the current geometry was not fitted on (a pose it was
    fitted on would favour it unfairly), and at most half of them: the other half goes into
    the trial, so that what the held-out poses judge is what the new poses did to the
    estimate (holding out all of them would leave the trial the current geometry again)."""
    candidates = np.flatnonzero(unseen)
    if fraction <= 0 or len(unseen) < 5 or len(candidates) == 0:
        return np.arange(0)
    k = min(max(minimum, int(round(fraction * len(unseen)))), len(candidates) // 2)
    if k == 0:
        return np.arange(0)
    return np.unique(candidates[np.round(np.linspace(0, len(candidates) - 1, k)).astype(int)])


def _pose_scores(geometry: Geometry, obs: Observations, position, rotation, options: IdentificationOptions):
    """Each held-out pose fitted with ``geometry`` fixed: its score (the sum over its
    residuals of the fit's loss, in standard deviations: unbounded, so no cap makes two
    wrong geometries alike) and the pose found."""
    position, rotation, _ = refine_poses(geometry, obs, position, rotation)
    inv_stretch = None if obs.stretch is None else 1.0 / obs.stretch
    r = (model_point(geometry, position, rotation, inv_stretch).values - obs.values) / obs.sigmas
    score = np.sum(loss_function(options.loss, options.loss_scale, r)[0], axis=1)
    return score, position, rotation


def _holdout_score(new, current, obs: Observations, position, rotation, options) -> tuple[HoldoutScore, np.ndarray, np.ndarray]:
    """The paired comparison of two models on the held-out poses: ``new`` and ``current`` are
    (geometry, observations corrected for that model's creep). Returns the score, and the
    poses the new geometry gives them."""
    s_new, p_new, r_new = _pose_scores(new[0], new[1], position, rotation, options)
    s_cur, p_cur, r_cur = _pose_scores(current[0], current[1], position, rotation, options)
    shift = float(np.sqrt(np.mean(np.sum((p_new - p_cur) ** 2, axis=1))))
    turn = float(np.sqrt(np.mean(np.sum(log_so3(np.einsum("nij,nkj->nik", r_new, r_cur)) ** 2, axis=1))))
    return HoldoutScore.of(s_new, s_cur, shift, turn), p_new, r_new


RATE_ROUNDS = 3  # refits at most while the creep estimate settles (it is linear: one usually does)


def _fit(job: Job, train, start: Geometry, position, rotation, options, rates: RateEstimate, free=None):
    """The fit of the ``train`` poses from ``start``: first under the noise of the current
    geometry's fit, with the creep of the offsets refitted where it is followed (before the
    noise factors are, which would otherwise take a creep for noise), then under the noise
    its residuals show. Returns the observations corrected for the creep found, the fit,
    its noise scales and the creep. ``free``: the parameters to fit (default: the convention's)."""
    kw = dict(convention=job.convention, options=options)
    raw, stamps = job.observations, job.stamps
    obs = corrected(raw, stamps, job.stamp, rates.rates)
    p0, r0 = position[train], rotation[train]
    first = identify(scaled(obs.subset(train), job.noise_factors), start, position0=p0, rotation0=r0, free_indices=free, **kw)
    for _ in range(RATE_ROUNDS if job.track_drift else 0):
        if first.status not in USABLE:
            break
        est = estimate_rates(
            first.geometry, scaled(obs.subset(train), job.noise_factors), first.position, first.rotation, stamps[train], job.stamp,
            job.convention, rates.rates, rates.tracked,
        )  # fmt: skip
        std = np.where(np.isfinite(est.std), est.std, np.inf)
        settled = np.array_equal(est.tracked, rates.tracked) and np.all(np.abs(est.rates - rates.rates) <= 0.1 * std)
        rates = est
        if settled:
            break
        obs = corrected(raw, stamps, job.stamp, rates.rates)
        first = identify(scaled(obs.subset(train), job.noise_factors), first.geometry, position0=first.position, rotation0=first.rotation,
                         free_indices=first.free_indices, **kw)  # fmt: skip
    fit, scales = identify_with_noise_scales(obs.subset(train), first, factors0=job.noise_factors, **kw)
    return obs, fit, scales, rates


def run_job(job: Job) -> Outcome:
    """Identify on the window less its held-out poses, judge the held-out poses under the new
    and the current geometry, and apply the acceptance rules. What is installed is the fit
    the held-out poses judged, refitted on every pose when the validation covers the refit
    (:func:`_refit`: it stays within the validated fit's uncertainty); else the validated
    fit itself, whose held-out poses then stay unseen and validate the next estimate.

    In a recovery with a prior, :func:`~.recovery.choose_release` first picks the
    parameters the change freed. Where the creep of offsets is followed, the readings are
    corrected to the job's stamp with the rates, and the rates are refitted with the
    geometry (:mod:`.drift`)."""
    raw, n = job.observations, len(job.observations)
    if job.stamps is None:
        job = replace(job, stamps=np.full(n, job.stamp))
    stamps = job.stamps
    hold = _holdout(job.unseen, job.rules.holdout_fraction, job.rules.min_holdout)
    train = np.setdiff1d(np.arange(n), hold)
    options, start, release, rules = job.options, job.current, None, job.rules
    position, rotation = job.position, job.rotation
    rates = job.rates
    obs = corrected(raw, stamps, job.stamp, rates.rates)
    free = None  # the convention's free set; with pulleys, less the radii the window does not determine
    if job.current.has_pulleys:
        report = pulley_report(job.current, position, rotation, obs.sigmas, convention=job.convention, stretch=obs.stretch)
        free = identifiable_free(job.current, report, job.convention)
    if job.recovery is not None:
        mean = job.recovery.prior_mean if job.recovery.prior_mean is not None else job.recovery.before
        if job.recovery.resolved and not job.rechoose:  # what the change moved is known: the prior holds the rest
            indices = job.recovery.release
        else:
            # From the geometry before the change, which the poses since are judged against.
            before = advanced(job.recovery.before, rates.rates, job.stamp - job.recovery.change.since)
            release = choose_release(obs.subset(train), position[train], rotation[train], before, job.recovery.before_std, job.convention, options)
            if release.fit is None:
                decision = Decision(False, (f"no parameter group explains the change (fits tried: {_costs(release)})",), HoldoutScore.none())
                return Outcome(job, None, decision, release=release)
            indices, mean = release.indices, release.mean
            # Poses at the start that the changed robot's fit cannot explain were the robot
            # before the change (the change point came one pose early): they go to the archive.
            late = _before_the_change(release.fit, obs.subset(train), job, train)
            if late:
                decision = Decision(False, (f"the change began {late} poses later than found: they join the poses before it",), HoldoutScore.none())
                return Outcome(job, None, decision, release=release, train=train[:0], misplaced=late)
            start = release.fit.geometry
            position, rotation = position.copy(), rotation.copy()
            position[train], rotation[train] = release.fit.position, release.fit.rotation
        options = replace(options, prior=recovery_prior(mean, job.recovery.before_std, indices))
        # The poses since the change determine the freed groups; the prior the rest. The
        # data alone are ill-conditioned by design (the solver still refuses a singular whole).
        rules = replace(rules, max_condition=np.inf)
    obs, trial, scales, rates = _fit(job, train, start, position, rotation, options, rates, free)
    if trial.status not in USABLE:  # a poor fit is still a geometry to validate
        decision = Decision(False, (f"identification {trial.status.value}: {trial.message}",), HoldoutScore.none())
        return Outcome(job, trial, decision, scales=scales, rates=rates, release=release)
    position, rotation = position.copy(), rotation.copy()
    position[train], rotation[train] = trial.position, trial.rotation
    free = job.convention.free(trial.geometry.layout)
    if len(hold):
        # Both models judged under the noise the new fit's residuals show, each with its own creep.
        mine = scaled(obs.subset(hold), scales.factors)
        theirs = scaled(corrected(raw, stamps, job.stamp, job.rates.rates).subset(hold), scales.factors)
        holdout, p_hold, r_hold = _holdout_score((trial.geometry, mine), (job.current, theirs), mine, position[hold], rotation[hold], job.options)
        position[hold], rotation[hold] = p_hold, r_hold
    else:
        holdout = HoldoutScore.none()
    # Every window pose's information at the new geometry, and the covariance of the fit.
    factors = information_factors(trial.geometry, position, rotation, scaled(obs, scales.factors).sigmas, obs.stretch)[:, :, free]
    info = np.einsum("nki,nkj->ij", factors[train], factors[train])
    if options.prior is not None:
        info = info + np.diag(1.0 / options.prior.sigma[free] ** 2)
    covariance = np.linalg.pinv(info)
    if len(hold):  # a held-out pose's chi-square: its m - 4 net equations, and the fit's uncertainty
        expected = (obs.n_cables - 4.0) + np.einsum("nki,ij,nkj->n", factors[hold], covariance, factors[hold])
        holdout = replace(holdout, expected=float(np.mean(expected)))
    misfit = None
    if np.max(scales.factors) > job.rules.misfit_factor:
        misfit = describe_misfit(trial, obs.subset(train), convention=job.convention, options=options)
    decision = judge(trial, job.nominal, rules, holdout, misfit)
    result = trial
    if decision.accepted and len(hold):
        refit = _refit(job, obs, trial, scales, position, rotation, options, covariance)
        if refit is not None:  # the validation covers it: install the estimate on every pose
            result, scales, position, rotation = refit
            train = np.arange(n)
            factors = information_factors(result.geometry, position, rotation, scaled(obs, scales.factors).sigmas)[:, :, free]
            info = np.einsum("nki,nkj->ij", factors, factors)
            if options.prior is not None:
                info = info + np.diag(1.0 / options.prior.sigma[free] ** 2)
            covariance = np.linalg.pinv(info)
    nominal = explain(job.nominal, obs, position, rotation) if decision.accepted else None
    return Outcome(job, result, decision, factors, nominal, scales, rates, release, train, position, rotation, covariance)


REFIT_P = 1e-3  # a refit on every pose is covered by the trial's validation unless it moves this improbably far


def _refit(job: Job, obs: Observations, trial: IdentificationResult, scales: NoiseScales, position, rotation, options, covariance):
    """The validated trial refitted on every window pose (held-out ones included), if the
    validation covers it: if it moves from the trial by no more than the trial's own
    uncertainty allows (the chi-square of the move in the trial's covariance below its 1 -
    :data:`REFIT_P` quantile; adding a fifth more poses moves an estimate by about half its
    standard deviation). Otherwise None, and the trial itself is installed. Returns (fit,
    noise scales, poses, rotations)."""
    kw = dict(convention=job.convention, options=options)
    first = identify(scaled(obs, scales.factors), trial.geometry, position0=position, rotation0=rotation, free_indices=trial.free_indices, **kw)
    if first.status not in USABLE:
        return None
    refit, refit_scales = identify_with_noise_scales(obs, first, factors0=scales.factors, **kw)
    if not refit.success:
        return None
    free = job.convention.free(trial.geometry.layout)  # the covariance's parameters
    move = (refit.geometry.to_vector() - trial.geometry.to_vector())[free]
    distance = float(move @ np.linalg.lstsq(covariance, move, rcond=None)[0])
    if not distance <= chi2_distribution.isf(REFIT_P, len(free)):
        return None
    return refit, refit_scales, refit.position, refit.rotation


MISPLACED = 25.0  # chi-square per pose (2 dof) above which a pose at the start of a recovery is not the changed robot's


def _before_the_change(fit: IdentificationResult, obs: Observations, job: Job, train: np.ndarray) -> int:
    """How many of the earliest poses (in stamp order, among ``train``) the changed robot's
    fit leaves far above the noise (:data:`MISPLACED`), counted from the first pose on until
    one fits."""
    order = np.argsort(job.stamps[train])
    chi2 = np.sum(fit.residuals**2, axis=1)
    count = 0
    for i in order:
        if chi2[i] <= MISPLACED:
            break
        count += 1
    return count if count < len(train) // 2 else 0


def _costs(release: Release) -> str:
    return ", ".join(f"{k} {v:.3g}" for k, v in release.tried.items())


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
        self.extractor = RestPoseExtractor(config.rest, self.nominal.n_cables)
        self.stretch = StretchSource(self.nominal.n_cables, config.stiffness, config.physics)
        self.window = PoseWindow(config.window.size, config.window.max_age_s)
        self.detector = ChangeDetector(config.change, config.convention, self.nominal.layout)
        self.report = Report()
        self.generation = 0
        self.now: float | None = None
        self.recovery: Recovery | None = None
        self.events: list[Event] = []
        self.change_notice = ""  # a change found or resolved, until the next accepted update after it (diagnostics WARN)
        self._last_run: float | None = None
        self._new_poses = 0
        self._fitted: set[tuple[float, float]] = set()  # keys of the rest poses the current geometry was fitted on
        self._noise_factors = np.ones(3)  # the current geometry's fit's noise factors (cables, inclinometers 1, 2)
        self._rates = RateEstimate.none(self.nominal.n_cables)  # the creep the current geometry follows
        self.state = self.nominal_state()

    def nominal_state(self) -> CalibrationState:
        m = self.nominal.n_cables
        return CalibrationState(geometry=self.nominal, std=np.full(self.nominal.layout.n_params, np.nan), offset_rates=np.zeros(m))  # not estimated: not available

    # --- samples -----------------------------------------------------------------------
    def add_lengths(self, stamp: float, lengths: np.ndarray, efforts: np.ndarray | None = None) -> list[RestPose]:
        """A cable-length sample (and the cables' measured tensions, newtons, if any); returns
        the rest poses it completed (already offered to the window)."""
        done = self.extractor.add_lengths(stamp, lengths, efforts)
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
        obs = observations_of([pose])
        stamp = 0.5 * (pose.start + pose.end)
        geometry = self.geometry_at(stamp)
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
        if self.stretch.elastic:
            pose = self.stretch.apply(pose, geometry, position, rotation)
            obs = observations_of([pose])
        # Weighted as the window's members are: by the noise the last fit's residuals showed.
        sig = scaled(obs, self._noise_factors)
        free = self.convention.free(geometry.layout)
        if self.detector.armed:
            z, factor = projected_residuals(geometry, position, rotation, sig.values, sig.sigmas, obs.stretch)
            factor = factor[:, :, free]
        else:
            factor = information_factors(geometry, position, rotation, sig.sigmas, obs.stretch)[:, :, free]
        entry = WindowEntry(pose, position[0], rotation[0], factor[0])
        if self.now is not None:
            self.report.window["aged_out"] += self.window.age_out(self.now)
        entered, why = self.window.offer(entry)
        self.report.window[why] += 1
        if entered:
            self._new_poses += 1
        if self.detector.armed and why != "duplicate":
            change = self.detector.add(pose.start, stamp, z[0], factor[0], geometry.to_vector()[free])
            if change is not None:
                self._on_change(change)

    # --- changes -----------------------------------------------------------------------
    def _on_change(self, change: Change) -> None:
        """A change found: the poses before it leave the window (archived), identification
        restarts on the poses since, and everyone hears of it."""
        text = f"change found since stamp {change.since:.3f} ({change.poses} poses show it): probably {change.describe()}"
        before = [e for e in self.window.entries if e.pose.start < change.since]
        self.window.entries = [e for e in self.window.entries if e.pose.start >= change.since]
        archived = tuple(e.pose for e in before)
        self.recovery = Recovery(change, self.state.geometry, self.state.std.copy(), archived, text)
        self.generation += 1  # a job still running was fitted across the change: stale
        self._new_poses = len(self.window)
        self._last_run = None
        self._fitted = set()  # the current geometry is not the changed robot's: every pose is unseen by it
        self.state = replace(
            self.state, changes_detected=self.state.changes_detected + 1, last_change_stamp=change.since, last_change=text
        )  # fmt: skip
        self.events.append(Event("change_found", change.found_at, text))
        self.change_notice = text

    def _resolve(self, outcome: Outcome) -> None:
        """An accepted estimate of the changed robot. The first: say what changed, and forget
        the archive (the change is confirmed); a later one that names the change otherwise
        (more poses tell an anchor from an offset, a remount from a zero shift) says so
        again. The recovery ends once the window is full of poses of the changed robot."""
        rec = self.recovery
        release = outcome.release
        if release is not None and (not rec.resolved or release.words != rec.named):
            named = name_change(rec.before, rec.before_std, outcome.result.geometry, outcome.result.std, self.convention, release.sets)
            words = "; ".join(g.describe() for g in named) if named else "no parameter moved significantly"
            revised = " (revised)" if rec.resolved else ""
            text = f"change since stamp {rec.change.since:.3f} resolved{revised}: {words}"
            self.state = replace(self.state, last_change=text)
            self.events.append(Event("change_resolved", outcome.job.stamp, text))
            self.change_notice = text
            rec = replace(rec, archived=(), resolved=True, release=tuple(release.indices), prior_mean=release.mean, named=release.words)
        elif not rec.resolved:  # resolved on the poses since the change alone
            rec = replace(rec, archived=(), resolved=True)
        # The prior stays until the window is full of the changed robot's poses (or the
        # release it was resolved with stops fitting: see apply).
        full = len(self.window) >= self.window.size
        self.recovery = None if full else rec

    def _false_alarm(self, outcome: Outcome) -> None:
        """The poses since a 'change' are explained by the geometry before it: put the archived
        poses back and go on."""
        rec = self.recovery
        text = f"change since stamp {rec.change.since:.3f} not confirmed: the geometry before it explains the poses since; window restored"
        self.recovery = None
        for pose in rec.archived:
            self._offer(pose)
        self._fitted = {e.pose.key for e in self.window.entries if e.pose.end <= rec.change.since}
        self.state = replace(self.state, last_change=text)
        self.events.append(Event("false_alarm", outcome.job.stamp, text))
        self.change_notice = text
        self._arm()

    def _move_change_point(self, count: int) -> None:
        """The first ``count`` poses since the change were the robot before it: into the
        archive, and the change begins at the next one."""
        rec = self.recovery
        entries = sorted(self.window.entries, key=lambda e: e.pose.start)
        moved, kept = entries[:count], entries[count:]
        since = kept[0].pose.start if kept else rec.change.since
        self.window.entries = [e for e in self.window.entries if e in kept]
        change = replace(rec.change, since=since, poses=max(rec.change.poses - count, 1))
        self.recovery = replace(rec, change=change, archived=rec.archived + tuple(e.pose for e in moved))
        self.state = replace(self.state, last_change_stamp=since)
        self.generation += 1
        self._new_poses = len(self.window)

    def _arm(self, covariance: np.ndarray | None = None) -> None:
        """Test new poses against the current geometry (not the nominal: its error is not
        known), with its covariance (from the window's factors when not given)."""
        if self.state.status == "nominal" or (self.recovery is not None and not self.recovery.resolved):
            self.detector.disarm()
            return
        if covariance is None:
            if not self.window.entries:
                return
            f = np.array([e.factor for e in self.window.entries])
            covariance = np.linalg.pinv(np.einsum("nki,nkj->ij", f, f))
        self.detector.arm(self.state.geometry, covariance, self.geometry_at)

    # --- schedule and identification ---------------------------------------------------
    def poses_needed(self) -> int:
        """Poses the window must hold for an identification: the configured minimum, or after
        a change the fewer that, with the geometry before it as a prior, are enough."""
        if self.recovery is not None:
            return min(self.min_poses, self.change_settings.recovery_poses)
        return self.min_poses

    def _unseen(self) -> int:
        return sum(e.pose.key not in self._fitted for e in self.window.entries)

    def due(self, ignore_period: bool = False) -> bool:
        """Is an identification due at the current stamp time? (``ignore_period``: due as soon
        as the window holds enough poses and new ones came, as at the end of a replay.)"""
        if len(self.window) < self.poses_needed() or self._new_poses == 0 or self.now is None:
            return False
        if self.rules.holdout_fraction > 0 and self.state.status != "nominal" and self._unseen() < 2 * self.rules.min_holdout:
            return False
        return ignore_period or self._last_run is None or self.now - self._last_run >= self.period

    def waiting_for(self) -> str:
        """Why no identification is due, in words (for diagnostics)."""
        if self.now is None:
            return "no data"
        if len(self.window) < self.poses_needed():
            since = " since the change" if self.recovery is not None else ""
            return f"not enough poses{since}: {len(self.window)} of {self.poses_needed()} in the window"
        if self._new_poses == 0:
            return "no new poses since the last identification"
        if self.rules.holdout_fraction > 0 and self.state.status != "nominal" and self._unseen() < 2 * self.rules.min_holdout:
            return f"waiting for poses to validate with: {self._unseen()} of {2 * self.rules.min_holdout} not yet fitted (half to fit, half to hold out)"
        return "waiting for the schedule"

    def prepare(self) -> Job | None:
        """Snapshot the window for an identification (None if the window is too small)."""
        if len(self.window) < max(2, self.poses_needed() // 2):
            return None
        self._last_run = self.now
        self._new_poses = 0
        entries = self.window.entries
        stamp = self.now if self.now is not None else 0.0
        return Job(
            generation=self.generation,
            stamp=stamp,
            poses=tuple(e.pose for e in entries),
            unseen=np.array([e.pose.key not in self._fitted for e in entries], dtype=bool),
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
            rechoose=self.recovery is not None and (not self.recovery.resolved or len(entries) < self.min_poses),
        )

    def apply(self, outcome: Outcome, install: bool = True) -> Decision:
        """Judge an outcome against the window and geometry of now (stale if either changed
        while it ran) and count it; install it if accepted and ``install``. With ``install``
        False the caller holds an accepted outcome (a candidate) and may :meth:`install` it
        later, while it is still :meth:`is_current`."""
        job, decision = outcome.job, outcome.decision
        self.report.identifications += 1
        if not self.is_current(job):
            decision = Decision(False, ("stale: the window or the geometry changed while it ran",), decision.holdout)
        elif outcome.misplaced and self.recovery is not None and job.recovery is self.recovery:
            self.report.last_decision = decision
            self.report.rejected += 1
            self._move_change_point(outcome.misplaced)
            return decision
        elif (
            self.recovery is not None and not self.recovery.resolved and job.recovery is self.recovery
            and outcome.release is not None and outcome.release.fit is None and not outcome.release.sets
        ):  # fmt: skip
            if np.isfinite(outcome.release.tried.get("none", np.nan)):
                self.report.last_decision = decision
                self.report.rejected += 1
                self._false_alarm(outcome)
                return decision
        self.report.last_decision = decision
        if not decision.accepted:
            self.report.rejected += 1
            rec = self.recovery
            if rec is not None and rec.resolved and job.recovery is rec and len(self.window) >= self.min_poses:
                self.recovery = None  # the groups the change was resolved with no longer fit: identify on the data alone
            return decision
        self.report.accepted += 1
        if install:
            self.install(outcome)
        return decision

    def is_current(self, job: Job) -> bool:
        """Was ``job`` prepared from this window generation and the geometry in use now?"""
        return job.generation == self.generation and job.updates == self.state.updates

    def state_of(self, outcome: Outcome) -> CalibrationState:
        """The state an accepted outcome makes when installed on the current one."""
        job, r = outcome.job, outcome.result
        return replace(
            self.state,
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
            offset_rates=outcome.rates.rates.copy() if outcome.rates is not None else np.zeros(self.nominal.n_cables),
        )

    def install(self, outcome: Outcome) -> None:
        """Make an accepted, current outcome the geometry in use."""
        job = outcome.job
        self.state = self.state_of(outcome)
        # The poses the fit used count as fitted; the held-out ones stay unseen, to validate
        # the next estimate. Members that took part take its poses and factors (members that
        # came while it ran keep theirs).
        row = {pose.key: i for i, pose in enumerate(job.poses)}
        train = outcome.train if outcome.train is not None else np.arange(len(job.poses))
        self._fitted = {job.poses[i].key for i in train}
        for entry in self.window.entries:
            i = row.get(entry.pose.key)
            if i is not None:
                entry.position, entry.rotation, entry.factor = outcome.position[i], outcome.rotation[i], outcome.factors[i]
                if self.stretch.from_statics and entry.pose.tensions is None:  # statics of the new geometry
                    entry.pose = self.stretch.apply(entry.pose, outcome.result.geometry, outcome.position[i], outcome.rotation[i])
        if outcome.scales is not None:
            self._noise_factors = outcome.scales.factors.copy()
        if outcome.rates is not None:
            self._report_drift(outcome.rates, job.stamp)
            self._rates = outcome.rates
        resolving = self.recovery is not None and job.recovery is self.recovery
        if not (resolving and not self.recovery.resolved):
            self.change_notice = ""  # the update after a change's resolution: quiet again
        if resolving:
            self._resolve(outcome)
        self._arm(outcome.covariance)

    def _report_drift(self, rates: RateEstimate, stamp: float) -> None:
        """A creep that starts or stops being followed is an event."""
        if not np.array_equal(rates.tracked, self._rates.tracked):
            text = f"creep followed: {rates.describe()}" if rates.tracked.any() else "no creep of an encoder offset any more"
            self.events.append(Event("drift", stamp, text))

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
        self._rates = RateEstimate.none(self.nominal.n_cables)
        self.recovery = None
        self.change_notice = ""
        self.detector.disarm()

    def restore(self, state: CalibrationState, window_poses: list[RestPose], recovery: Recovery | None = None) -> None:
        """Install a saved state and window (the node's restart), and the change it was
        recovering from, if any (the window then holds the poses since the change)."""
        self.generation += 1
        self.window.clear()
        self.detector.disarm()
        self.state = replace(state, status="restored")
        self._noise_factors = np.ones(3)  # the window is weighed by the dwells' own noise until the next fit
        rates = np.asarray(state.offset_rates, dtype=float)
        self._rates = RateEstimate(rates, np.full(len(rates), np.nan), rates != 0)
        self.recovery = recovery
        for pose in window_poses:
            self._offer(pose)
        self._new_poses = 0 if recovery is None else len(self.window)
        # The saved geometry came from the window's poses (in a recovery it came from before the change).
        self._fitted = {e.pose.key for e in self.window.entries} if recovery is None else set()
        self._arm()
