"""Choosing poses for a criterion: what each candidate would bring, and the greedy design.

A candidate pose brings its information factor ``F`` (r x P: r = its measurements less its
6 pose unknowns; :func:`~cable_calibration.estimation.observability.information_factors`).
Added to a pose set of information ``S`` (covariance ``C = S^-1``) it gives, by the matrix
inversion and determinant lemmas, with ``K = I + F C F^T`` (r x r)::

    C' = C - C F^T K^-1 F C,    tr(M C') = tr(M C) - tr(K^-1 F C M C F^T),    log det S' = log det S + log det K

so every candidate of a pool is scored with a few small products (:func:`gains`). Both
criteria are scored as a logarithm (the I-optimal criterion's log-decrease, the
D-optimal's log-determinant rise): averaged over the geometries of an ensemble, that is
the design that is best on the geometric mean of the criterion over them (each geometry
counts alike, however large its criterion). The greedy design adds, one at a time, the
candidate that scores best (:func:`greedy`); its first k choices are the greedy design of
k poses, so a plan's prefix is the plan of fewer poses.

An I-optimal design starts D-optimal: until the poses can determine every free parameter
(P / r poses, the prior aside), the pose variance is the prior's, and the greedy I-optimal
step, which removes the largest share of it, neglects the directions the next poses will
need; D-optimality spreads the information over all of them. ``bench/guidance.py --parts
robustness`` compares the two (30-pose plans made at the nominal, judged at the true
geometry, 3 seeds): the D-optimal start was better on the eight-cable robot (0.151 against
0.189 mm), worse on the paper robot (0.268 against 0.192 mm, where the real robot cannot
hold a third of the planned poses); see docs/benchmarks.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .criterion import PoseErrorModel

CRITERIA = ("i_optimal", "d_optimal")
RIDGE = 1e-9  # relative to a candidate's mean information: keeps a design without a prior defined from its first pose


@dataclass(frozen=True)
class Scenario:
    """One geometry a design is judged at: the candidates' information factors there
    (``factors`` (N, r, P)), the I-criterion's ``weights`` (P, P; e.g. the pose error model's
    :attr:`~.criterion.PoseErrorModel.combined`), the ``information`` (P, P) before the
    design (the prior, and the ``known`` poses already taken) and the pose error ``model``
    the design's predicted error is told by."""

    factors: np.ndarray
    weights: np.ndarray
    information: np.ndarray
    model: PoseErrorModel | None = None
    known: int = 0


def with_ridge(information: np.ndarray, factors: np.ndarray) -> np.ndarray:
    """``information`` with :data:`RIDGE` times the candidates' (``factors`` (N, r, P)) mean
    information added to its diagonal: without a prior on some parameter, the covariance of
    a few poses is still defined (and the design starts where it would without the ridge)."""
    scale = float(np.mean(np.einsum("nki,nki->i", factors, factors))) / max(len(factors), 1)
    return information + np.eye(len(information)) * RIDGE * max(scale, 1e-300)


def gains(factors: np.ndarray, covariance: np.ndarray, weights: np.ndarray, criterion: str) -> np.ndarray:
    """What each candidate (``factors`` (N, r, P)) brings to a pose set of ``covariance``
    (P, P): for ``i_optimal`` the log of the criterion ``tr(weights C)`` before over after,
    for ``d_optimal`` the rise of the information's log-determinant (N,; both >= 0)."""
    n, r, p = factors.shape
    fc = (factors.reshape(-1, p) @ covariance).reshape(n, r, p)  # F C
    k = np.eye(r) + fc @ factors.transpose(0, 2, 1)  # I + F C F^T
    if criterion == "d_optimal":
        return np.linalg.slogdet(k)[1]
    now = float(np.trace(weights @ covariance))
    fcm = (fc.reshape(-1, p) @ weights).reshape(n, r, p)
    drop = np.einsum("nii->n", np.linalg.solve(k, fcm @ fc.transpose(0, 2, 1)))
    return np.log(now) - np.log(np.maximum(now - drop, now * 1e-12))


def information_of(scenario: Scenario, chosen) -> np.ndarray:
    """The information (P, P) of ``scenario`` once the candidates ``chosen`` are taken."""
    f = scenario.factors[np.asarray(chosen, dtype=int)]
    return scenario.information + np.einsum("nki,nkj->ij", f, f)


def greedy(scenarios: list[Scenario], k: int, criterion: str = "i_optimal", d_start: bool = True) -> np.ndarray:
    """The ``k`` candidates chosen one at a time, each the best on average over
    ``scenarios`` (the same candidates at every geometry) given those chosen before; their
    indices, in the order chosen. An I-optimal design is D-optimal until the poses (the
    scenarios' ``known`` ones and those chosen) number P / r (see the module docstring;
    ``d_start`` False: I-optimal from the first pose, for comparison)."""
    if criterion not in CRITERIA:
        raise InputError(f"criterion must be one of {CRITERIA}, got {criterion!r}")
    n, r, p = scenarios[0].factors.shape
    if not 1 <= k <= n:
        raise InputError(f"k must be between 1 and the {n} candidates, got {k}")
    undetermined = max(0, int(np.ceil(p / r)) - scenarios[0].known) if d_start else 0
    information = [s.information.copy() for s in scenarios]
    taken = np.zeros(n, dtype=bool)
    chosen: list[int] = []
    for step in range(k):
        now = "d_optimal" if step < undetermined else criterion
        score = np.zeros(n)
        for scenario, info in zip(scenarios, information):
            score += gains(scenario.factors, np.linalg.inv(info), scenario.weights, now)
        score[taken] = -np.inf
        best = int(np.argmax(score))
        chosen.append(best)
        taken[best] = True
        for s, info in zip(scenarios, information):
            info += s.factors[best].T @ s.factors[best]
    return np.array(chosen)
