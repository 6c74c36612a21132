"""Paired trials of the sensor-set benchmark (:mod:`sensor_sets`): per seed, one pool of
candidate rest poses of the real robot, one design chosen from it, one set of fresh poses and
one noise stream, read by every sensor set, so that rows differ by their sensors alone.

The sets' geometries are each expressed in the frame convention of their own set (which
directions are free depends on the sensors: cables alone leave A's tilt and B's axes to the
points), so a pose chosen in one set's frames is carried into another's by the rigid motions
between their frames (:func:`poses_in`): the same physical poses.

Designs (the k poses of a pool, chosen at the nominal geometry over the free parameters, with
the dwell's measurement standard deviations):

- ``d_optimal``: greedy on the information's log-determinant, as the simulator chooses
  (:func:`cable_calibration.sim.simulation.select_feasible_poses`);
- ``plan``: the ``plan`` command's design (:mod:`cable_calibration.planning`): I-optimal, the
  mean platform pose variance over the pool, after a D-optimal start, under the prior, for an
  ensemble of 4 geometries drawn at 0.4 prior standard deviations (the command's defaults);
  the candidates are the pool's (feasible at the real robot), not the command's own;
- ``random``: the pool's first k (drawn at random).

:func:`predicted_point_error` is what a design's information promises: the expected point
error of a fit whose errors follow its covariance (to compare with the Monte Carlo's).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cable_calibration.estimation.observability import information, information_factors, select_poses
from cable_calibration.model.geometry import Geometry
from cable_calibration.model.robot import Noise, Physics, Workspace
from cable_calibration.planning.candidates import ensemble
from cable_calibration.planning.criterion import pose_error_model, prior_information
from cable_calibration.planning.selection import Scenario, greedy, with_ridge
from cable_calibration.sim.accuracy import frame_alignment, platform_point_error
from cable_calibration.sim.sensor_world import sample_noise
from cable_calibration.sim.simulation import sample_poses

DESIGNS = ("d_optimal", "plan", "random")
PLAN_ROBUST, PLAN_SPREAD = 4, 0.4  # the plan command's ensemble: geometries, prior sds
CHUNK = 100  # poses drawn at a time into a pool


@dataclass(frozen=True)
class Poses:
    """Rest poses in the frames of ``frame`` (a geometry): positions (N, 3) of B's origin in A
    (metres), rotations (N, 3, 3) B to A."""

    frame: Geometry
    position: np.ndarray
    rotation: np.ndarray

    def take(self, chosen: np.ndarray) -> Poses:
        return Poses(self.frame, self.position[chosen], self.rotation[chosen])

    def __len__(self) -> int:
        return len(self.position)


def poses_in(poses: Poses, target: Geometry) -> tuple[np.ndarray, np.ndarray]:
    """The same physical poses in ``target``'s frames (``target`` the same robot as
    ``poses.frame`` in another convention): with ``a' = R_a a + t_a`` and ``b' = R_b b + t_b``
    the points' frame changes, a pose (p, R) becomes ``R' = R_a R R_b^T``, ``p' = R_a p + t_a - R' t_b``."""
    turn_a, shift_a = frame_alignment(poses.frame.base, target.base)
    turn_b, shift_b = frame_alignment(poses.frame.platform, target.platform)
    rotation = np.einsum("ij,njk,lk->nil", turn_a, poses.rotation, turn_b)
    position = poses.position @ turn_a.T + shift_a - rotation @ shift_b
    return position, rotation


def dwell_sigmas(nominal: Geometry, noise: Noise, samples: int) -> np.ndarray:
    """The standard deviations (R,) of one rest pose's readings, each the mean of ``samples``."""
    per_sample = [np.full(s.rows, sample_noise(s, noise)) for s in nominal.sensors.all]
    return np.concatenate(per_sample) / np.sqrt(samples)


def design(
    name: str,
    nominal: Geometry,
    pool: Poses,
    k: int,
    sigmas: np.ndarray,
    free: np.ndarray,
    prior_sigma: np.ndarray,
    rng: np.random.Generator,
) -> np.ndarray:
    """The indices of the ``k`` poses of ``pool`` design ``name`` chooses (see the module
    docstring) at ``nominal`` over ``free`` (``prior_sigma`` over the layout, inf: none)."""
    if name == "random":
        return np.arange(k)
    if name == "d_optimal":
        factors = information_factors(nominal, pool.position, pool.rotation, sigmas)[:, :, free]
        if factors.shape[1] == 1:  # (six cables, one inclinometer) a zero row adds no information
            factors = np.concatenate([factors, np.zeros_like(factors)], axis=1)
        return select_poses(factors, k, "d_optimal")
    sigma = np.where(np.isfinite(prior_sigma), prior_sigma, 0.0)[free]
    prior = prior_information(prior_sigma[free])
    scenarios = []
    for geometry in ensemble(nominal, free, np.diag((PLAN_SPREAD * sigma) ** 2), PLAN_ROBUST, rng):
        factors = information_factors(geometry, pool.position, pool.rotation, sigmas)[:, :, free]
        model = pose_error_model(geometry, pool.position, pool.rotation, free)
        scenarios.append(Scenario(factors, model.combined, with_ridge(prior, factors), model))
    return greedy(scenarios, k, "i_optimal")


@dataclass(frozen=True)
class Seed:
    """One seed's shared draws: the candidate ``pool`` and the ``fresh`` poses (both of the real
    robot, in the frames of the geometry they were drawn at) and the ``noise_seed`` every set's
    readings are drawn with (the cables' noise is drawn first, so it is the same in every set)."""

    pool: Poses
    fresh: Poses
    noise_seed: int


def draw_seed(
    truth: Geometry,
    seed: int,
    pool: int,
    fresh: int,
    workspace: Workspace,
    physics: Physics,
    fresh_workspace: Workspace | None = None,
) -> Seed:
    """The shared draws of ``seed``: a pool of ``pool`` feasible poses of ``truth`` in
    ``workspace``, drawn in chunks of :data:`CHUNK` so that the first n of a larger pool are
    the pool of n, and ``fresh`` others from their own stream, in ``fresh_workspace`` (default:
    ``workspace``; the same stream, so a wider pool leaves the fresh poses as they were)."""
    rng = np.random.default_rng(4000 + seed)
    chunks = [sample_poses(truth, CHUNK, rng, workspace, physics) for _ in range(-(-pool // CHUNK))]
    candidates = Poses(truth, *(np.concatenate(parts)[:pool] for parts in zip(*chunks)))
    region = workspace if fresh_workspace is None else fresh_workspace
    test = Poses(truth, *sample_poses(truth, fresh, np.random.default_rng((4000 + seed, 1)), region, physics))
    return Seed(candidates, test, 90_000 + seed)


PREDICTION_DRAWS = 16  # geometries drawn from the covariance per prediction


def predicted_point_error(
    truth: Geometry,
    position: np.ndarray,
    rotation: np.ndarray,
    fresh: tuple[np.ndarray, np.ndarray],
    free: np.ndarray,
    sigmas: np.ndarray,
    prior_sigma: np.ndarray,
    rng: np.random.Generator,
) -> float:
    """The mean platform-point error (metres) on the ``fresh`` poses (position, rotation) that
    fits from rest poses (``position``, ``rotation``, read with ``sigmas``) would have if their
    errors over ``free`` followed the linearized covariance at the truth (the information
    with the poses eliminated, plus ``prior_sigma``'s over the layout, inf: none): the mean of
    :func:`platform_point_error` over :data:`PREDICTION_DRAWS` geometries drawn from it (the
    rigid model reading itself, so only the geometry's errors count)."""
    factors = information_factors(truth, position, rotation, sigmas)[:, :, free]
    values, vectors = np.linalg.eigh(information(factors) + prior_information(prior_sigma[free]))
    root = vectors / np.sqrt(values)  # covariance = root @ root.T
    start = truth.to_vector()
    errors = []
    for _ in range(PREDICTION_DRAWS):
        vector = start.copy()
        vector[free] += root @ rng.standard_normal(len(free))
        errors.append(platform_point_error(truth.with_vector(vector), truth, *fresh))
    return float(np.mean(errors))
