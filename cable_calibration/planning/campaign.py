"""A planned calibration campaign: N rest poses chosen for the criterion before the robot moves.

The plan is made at a geometry the user has (the nominal, or a result's), which is
centimetres off the real robot's. So that it holds for the robot as it is, it is made for an
ensemble: the geometry itself and ``robust - 1`` geometries drawn around it, each free
parameter off by a normal draw of ``spread`` times its prior standard deviation. The
candidates are random poses of the workspace feasible at every geometry of the ensemble, and
with the tension margin for the prior's full standard deviations (:mod:`.candidates`: the
few drawn geometries alone left a quarter of a plan for the paper's robot unholdable by the
real one); each geometry scores them with its own information factors and pose error model
(:mod:`.criterion`), and the greedy design picks the N that are best on the geometric mean
of the criterion over the ensemble (:mod:`.selection`). The N poses are then ordered as a
short tour (:mod:`.tour`).

For comparison the same candidates give two other designs of N: N random feasible poses
(the first N candidates, drawn at random) and the condition-number design (greedy on the
scaled condition number of the identification Jacobian, the criterion of the published
cable-robot self-calibration, over the same candidates:
:func:`~cable_calibration.estimation.observability.select_poses`). Each design is judged at
the planning geometry and over the ensemble, by both criteria (:class:`DesignFigures`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..estimation.blas_threads import on_one_thread
from ..estimation.observability import information_factors, select_poses
from ..model.geometry import FrameConvention, Geometry
from ..model.kinematics import encoder_readings
from ..model.robot import Physics, Workspace
from .candidates import Uncertainty, candidate_poses, ensemble
from .criterion import PredictedError, pose_error_model, predicted_error, prior_information
from .selection import CRITERIA, Scenario, greedy, information_of, with_ridge
from .tour import tour, tour_length


@dataclass(frozen=True)
class CampaignRequest:
    """What a plan needs: the ``geometry`` it is made at and its ``convention`` (the free
    parameters), the ``prior_sigma`` on the geometry's vector (its layout; inf: none), the
    measurement standard deviations of one rest pose ``sigmas`` (m + 2,), where poses may
    go (``workspace``, ``physics``), how many (``poses``) chosen from how many candidates
    (``pool``), by which ``criterion``, and the ensemble: ``robust`` geometries (1: the
    geometry alone) drawn at ``spread`` times the prior's standard deviations."""

    geometry: Geometry
    prior_sigma: np.ndarray
    sigmas: np.ndarray
    poses: int
    convention: FrameConvention = FrameConvention()
    workspace: Workspace = Workspace()
    physics: Physics = Physics()
    pool: int = 2000
    criterion: str = "i_optimal"
    robust: int = 4
    spread: float = 0.4

    def __post_init__(self) -> None:
        if self.criterion not in CRITERIA:
            raise InputError(f"criterion must be one of {CRITERIA}, got {self.criterion!r}")
        if not 1 <= self.poses <= self.pool:
            raise InputError(f"a plan of {self.poses} poses needs 1 .. pool ({self.pool}) poses")
        if self.robust < 1 or self.spread < 0:
            raise InputError(f"robust must be >= 1 and spread >= 0, got {self.robust} and {self.spread}")


@dataclass(frozen=True)
class DesignFigures:
    """One design judged: its ``name``, what it leaves at the planning geometry
    (``at_geometry``) and the worst over the ensemble by the combined criterion
    (``worst``)."""

    name: str
    at_geometry: PredictedError
    worst: PredictedError


@dataclass(frozen=True)
class Campaign:
    """A plan: the poses in the order of the tour (``position`` (N, 3) of B's origin in A,
    metres; ``rotation`` (N, 3, 3) B to A), the ``free`` parameters (indices into the
    geometry's vector) whose predicted standard deviations the figures hold, the tour's
    ``travel`` (metres: the sum over its moves of the largest cable-length change, from the
    home pose), and the designs compared (``designs``: the plan, random poses, the
    condition-number design)."""

    position: np.ndarray
    rotation: np.ndarray
    free: np.ndarray
    travel: float
    designs: tuple[DesignFigures, ...]

    @property
    def predicted(self) -> PredictedError:
        """What the plan leaves at the planning geometry."""
        return self.designs[0].at_geometry


def _scenarios(geometries, position, rotation, request: CampaignRequest, free) -> list[Scenario]:
    prior = prior_information(request.prior_sigma[free])
    out = []
    for g in geometries:
        factors = information_factors(g, position, rotation, request.sigmas)[:, :, free]
        model = pose_error_model(g, position, rotation, free)
        out.append(Scenario(factors, model.combined, with_ridge(prior, factors), model))
    return out


def _judged(name: str, scenarios: list[Scenario], chosen) -> DesignFigures:
    figures = [predicted_error(s.model, information_of(s, chosen)) for s in scenarios]
    return DesignFigures(name, figures[0], max(figures, key=lambda e: e.combined))


@dataclass(frozen=True)
class Design:
    """The greedy design of a request before its tour: the candidates (``position``,
    ``rotation``), the ensemble's ``scenarios`` (the planning geometry's first) and the
    candidates ``chosen``, in the order chosen (its first k are the design of k poses)."""

    position: np.ndarray
    rotation: np.ndarray
    free: np.ndarray
    scenarios: list[Scenario]
    chosen: np.ndarray


def design(request: CampaignRequest, rng: np.random.Generator) -> Design:
    """The ensemble, the candidates and the greedy design of ``request`` (its draws from ``rng``)."""
    geometry = request.geometry
    free = request.convention.free(geometry.layout)
    sigma = np.where(np.isfinite(request.prior_sigma), request.prior_sigma, 0.0)[free]
    geometries = ensemble(geometry, free, np.diag((request.spread * sigma) ** 2), request.robust, rng)
    # The tension margin is for the prior's full standard deviations: how far the geometry may be off.
    uncertainty = Uncertainty(free, np.diag(sigma**2))
    position, rotation = candidate_poses(geometries, request.pool, rng, request.workspace, request.physics, uncertainty)
    scenarios = _scenarios(geometries, position, rotation, request, free)
    return Design(position, rotation, free, scenarios, greedy(scenarios, request.poses, request.criterion))


@on_one_thread  # small products: BLAS threads cost more than they give (estimation.blas_threads)
def plan_campaign(request: CampaignRequest, rng: np.random.Generator) -> Campaign:
    """The campaign of ``request`` (see the module docstring), its random draws from ``rng``."""
    made = design(request, rng)
    scenarios, n = made.scenarios, request.poses
    designs = (
        _judged("plan", scenarios, made.chosen),
        _judged("random", scenarios, np.arange(n)),
        _judged("condition", scenarios, select_poses(scenarios[0].factors, n, "condition")),
    )
    geometry = request.geometry
    readings = encoder_readings(geometry, made.position[made.chosen], made.rotation[made.chosen])
    home = encoder_readings(geometry, *request.workspace.home(geometry))[0]
    order = tour(readings, home)
    chosen = made.chosen[order]
    return Campaign(
        made.position[chosen], made.rotation[chosen], made.free, tour_length(readings[order], home), designs
    )
