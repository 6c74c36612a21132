"""The calibration loop's data: its configuration and schedule, the state it keeps (the
geometry in use and what is known about it, the change it is recovering from), one
identification's snapshot (:class:`Job`), how its trial starts (:class:`TrialStart`) and
its result (:class:`Outcome`), the loop's counters and the events a person should hear of.

Plain records: the loop (:mod:`.calibrator`), the trial (:mod:`.trial`) and recovery from a
change (:mod:`.recovery`) pass them between them; the node, replay and the state file read
them.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from ..estimation.identification import IdentificationOptions, IdentificationResult
from ..estimation.noise_components import NoiseScales
from ..estimation.residuals import Explained
from ..model.geometry import N_CABLES, FrameConvention, Geometry
from ..model.measurement import Observations
from ..model.robot import Physics
from ..setting import setting
from .acceptance import AcceptanceRules, Decision
from .change_detection import Change, ChangeSettings
from .drift import RateEstimate
from .release import Release
from .rest_poses import RestPose, RestSettings
from .window import WindowSettings


@dataclass(frozen=True)
class Schedule:
    """When identifications run (seconds of stamp time)."""

    period_s: float = setting(
        60.0, "s", "Identification re-runs this often (stamp time) when new poses came.", low=0.0, low_open=True
    )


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
    about it. ``std``: standard deviations in the geometry's layout (its
    :attr:`~cable_calibration.model.geometry.Layout.names`: 47 for the paper's six cables),
    0 for the parameters the convention fixes. Throughout the engine NaN means "not
    available": the nominal's std (it is not estimated) and figures not yet computed; the
    published parameters write it as -1. ``updated_at``: stamp (s) of the last accepted
    update, 0 for none. ``status``: 'nominal', 'restored' or 'calibrated'. ``residual_rms``:
    the RMS residual of each sensor over the window at the last accepted update, in its
    readings' units, by the sensor's ``rms_name`` (``cable`` m, ``tilt`` rad, ``mocap`` m and
    rad ...; a sensor absent: not available), ``nominal_rms`` the same at the nominal
    geometry. ``noise`` (G,):
    the per-sample noise the residuals imply for each noise group of the sensors (with two
    inclinometers the cables (m), inclinometer 1 and 2 (rad)):
    the configured noise times the fit's noise factors (see
    :mod:`~cable_calibration.estimation.noise_components`); ``chi2_dof`` is then that of the
    fit under the rescaled noise. ``offset_rates`` (m,, m/s): the creep of each encoder
    offset the loop follows (0: none; :mod:`.drift`); the offsets are those at
    ``updated_at``. ``changes_detected``: changes of the robot found since the state began
    (start or reset), the last one's start (``last_change_stamp``, s) and words
    (``last_change``)."""

    geometry: Geometry
    std: np.ndarray
    status: str = "nominal"
    residual_rms: dict[str, float] = field(default_factory=dict)
    chi2_dof: float = float("nan")
    poses_used: int = 0
    condition_number: float = float("nan")
    updated_at: float = 0.0
    updates: int = 0
    nominal_rms: dict[str, float] = field(default_factory=dict)
    noise: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    offset_rates: np.ndarray = field(default_factory=lambda: np.zeros(N_CABLES))
    changes_detected: int = 0
    last_change_stamp: float = 0.0
    last_change: str = ""


@dataclass(frozen=True)
class Recovery:
    """The loop's memory of a change it is recovering from (:mod:`.recovery`): the ``change``
    found, the geometry ``before`` it with its standard deviations (one per parameter of the
    layout), and the rest poses before the change point (``archived``: out of the estimation
    window, kept for diagnostics and the state file until the change is resolved). Once
    ``resolved``, the geometry before the change stays a prior on what the change did not
    move (``release`` says what it did) until the window is full of poses of the changed
    robot."""

    change: Change
    before: Geometry
    before_std: np.ndarray
    archived: tuple = ()
    text: str = ""  # what was said when it was found
    resolved: bool = False  # an estimate of the changed robot was accepted (the change is confirmed)
    release: tuple[int, ...] = ()  # the parameters (into the geometry's vector) the resolving estimate freed
    prior_mean: Geometry | None = None  # the prior's mean from then on (the geometry before, its block turned if so)
    named: str = ""  # the groups the resolution freed, in words (a later one that frees others revises the name)


@dataclass(frozen=True)
class Job:
    """A snapshot for one identification (immutable inputs of :func:`~.trial.run_job`).
    ``stamps``: each pose's mid-dwell stamp (s); ``current``: the geometry in use, its
    offsets moved on to ``stamp`` by ``rates``; ``updates``: the state's update count it was
    taken at; ``recovery``: the change being recovered from (the geometry before it is then a
    prior on what the change did not move)."""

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
    noise_factors: np.ndarray = field(
        default_factory=lambda: np.ones(3)
    )  # of the current geometry's fit, per noise group
    stamps: np.ndarray | None = None
    rates: RateEstimate = field(default_factory=RateEstimate.none)
    track_drift: bool = False
    updates: int = 0
    recovery: Recovery | None = None
    rechoose: bool = True  # in a recovery, choose again which groups the change moved (the poses since are few)


@dataclass(frozen=True)
class TrialStart:
    """Where a trial fit starts and what it is judged by: the ``geometry`` and the poses of
    every window pose (``position`` (N, 3), ``rotation`` (N, 3, 3)), the identification
    ``options`` and the acceptance ``rules``. In a recovery (:func:`~.recovery.trial_start`)
    the options hold the geometry before the change as a prior, and ``release`` says what
    the change freed when it was chosen again; ``refusal``: why no trial is fitted (then
    ``misplaced``: how many of the first poses since the change were the robot before it)."""

    options: IdentificationOptions
    rules: AcceptanceRules
    geometry: Geometry | None = None
    position: np.ndarray | None = None
    rotation: np.ndarray | None = None
    release: Release | None = None
    refusal: str = ""
    misplaced: int = 0


@dataclass(frozen=True)
class Outcome:
    """A finished :class:`Job`: the identification that was validated and is installed if
    accepted (None if none ran), the decision, and, when accepted, the information factors
    (N, R - 6, P) of every window pose at the new geometry with the poses found for them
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
class LoopCounters:
    """What the loop counts, for diagnostics and summaries: the window's decisions on poses
    offered (by reason), identifications run, accepted and rejected, those abandoned while
    they ran (the node's, made stale by a change: never judged, so in none of the three
    others), and the last decision (an object until it is printed: :attr:`last_summary` is
    its text)."""

    window: Counter = field(default_factory=Counter)
    identifications: int = 0
    accepted: int = 0
    rejected: int = 0
    abandoned: int = 0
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
