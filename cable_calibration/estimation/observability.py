"""Observability of the geometry from a set of poses, and pose selection.

Each rest pose gives R measurements (its sensors' rows: 8 for six cables and two
inclinometers, m + 2 with m cables) and costs 6 unknowns (its pose). Eliminating the pose
leaves R - 6 equations (2 for the paper's robot) on the geometry: with the weighted
Jacobians Jg (R x P) and Jp (R x 6) of one pose, and Q (R x (R - 6)) an orthonormal basis
of the vectors orthogonal to Jp's columns,

    F = Q^T Jg          ((R - 6) x P, the pose's "information factor")

and that pose's share of the reduced information matrix is F^T F (= Jg^T (I - Jp Jp^+) Jg).
Stacking F over poses gives the identification Jacobian of the paper's nested formulation
(up to a rotation within each pose's two rows); the information of a pose set is the sum of
its poses' shares, so indices and selection work on F alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from ..errors import InputError
from ..model.geometry import Geometry, Layout
from ..model.measurement import dense_prediction, model_at
from ..model.sparse_model import ModelPoint, sparsity

CRITERIA = ("d_optimal", "condition")


def information_factors(
    geometry: Geometry,
    position: np.ndarray,
    rotation: np.ndarray,
    sigmas: np.ndarray,
    stretch: np.ndarray | None = None,
    model: ModelPoint | None = None,
    free: np.ndarray | None = None,
) -> np.ndarray:
    """Per-pose information factors F (N, R - 6, P) over all P parameters of the geometry's
    layout (N, 2, 47 for the paper's robot: each pose's R measurements less its 6
    unknowns); ``sigmas`` (N, R) or (R,) are the measurement standard deviations (readings
    in metres, tilts in radians); ``stretch`` (N, m) the cables' stretch factors.
    ``model``: the sparse measurement model at these poses with that stretch, if at hand (a
    fit's :attr:`~.identification.IdentificationResult.model`: not evaluated again).
    ``free``: the columns of these parameters alone (N, R - 6, len(free)), the same numbers as
    ``F[:, :, free]`` without the dense geometry Jacobian."""
    model = model_at(geometry, position, rotation, stretch) if model is None else model
    q, jg, _ = _null_space(model, geometry.layout, sigmas, free)
    return np.einsum("nki,nkj->nij", q, jg)


def _null_space(model: ModelPoint, layout: Layout, sigmas, free):
    """Q (N, R, R - 6), an orthonormal basis of the left null space of each pose's
    weighted pose Jacobian, the weighted geometry Jacobian (N, R, P; of the ``free``
    parameters' columns alone unless None), and the sigmas (N, R)."""
    shape = model.values.shape
    given = isinstance(sigmas, np.ndarray) and sigmas.shape == shape and sigmas.dtype == float
    sig = sigmas if given else np.broadcast_to(np.asarray(sigmas, dtype=float), shape)
    jp = model.pose / sig[..., None]
    if free is None:
        jg = dense_prediction(model, layout).geometry / sig[..., None]
    else:  # each nonzero entry over its row's sigma, as in the dense Jacobian, laid out over the free columns
        sp = sparsity(tuple(np.asarray(free).tolist()), layout)
        n = len(sig)  # (flat indices: a third of the cost of the pairs of index arrays for one pose)
        jg = np.zeros((n, sp.n_rows * sp.n_free))
        jg[:, sp.flat_target] = model.geometry.reshape(n, -1)[:, sp.flat_entry] / sig[:, sp.row]
        jg = jg.reshape(n, sp.n_rows, sp.n_free)
    return _left_singular_vectors(jp)[:, :, 6:], jg, sig  # the last R - 6 columns span Jp's left null space


def _left_singular_vectors(jp: np.ndarray) -> np.ndarray:
    """U (N, R, R) of the full SVDs of ``jp`` (N, R, 6). For one pose by LAPACK's ``gesdd``
    called directly (scipy.linalg.lapack), the routine ``np.linalg.svd`` runs (the same bits
    here) at about half its cost for one matrix; :class:`numpy.linalg.LinAlgError` if it does
    not converge or the matrix holds a NaN (``gesdd`` then refuses its argument and leaves U
    zero), as there."""
    if len(jp) != 1:
        return np.linalg.svd(jp, full_matrices=True)[0]
    u, _, _, info = lapack.dgesdd(jp[0], compute_uv=1, full_matrices=1)
    if info != 0:
        raise np.linalg.LinAlgError("SVD did not converge")
    return np.ascontiguousarray(u)[None]  # (C order, as numpy's: the products after it sum in the same order)


def projected_residuals(
    geometry: Geometry,
    position: np.ndarray,
    rotation: np.ndarray,
    values: np.ndarray,
    sigmas: np.ndarray,
    stretch: np.ndarray | None = None,
    free: np.ndarray | None = None,
    model: ModelPoint | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """What each pose says about the geometry once its own pose is eliminated: ``z`` (N, R - 6),
    the normalized residuals (measured ``values`` (N, R) minus predicted, over ``sigmas``)
    in the basis Q of the left null space of the pose Jacobian, and the information
    factors F (N, R - 6, P) in the same basis. At a pose fitted with the geometry fixed the
    residual lies in that null space, and to first order ``z = F (theta_true - theta) +
    noise``, the noise white with unit variance: the linear model of change detection.
    ``stretch`` (N, m): the cables' stretch factors (None: rigid); ``free``: F of these
    parameters alone (as :func:`information_factors`); ``model``: the sparse measurement model
    at these poses with that stretch, if at hand (not evaluated again)."""
    model = model_at(geometry, position, rotation, stretch) if model is None else model
    q, jg, sig = _null_space(model, geometry.layout, sigmas, free)
    r = -geometry.sensors.difference(model.values, np.asarray(values, dtype=float)) / sig
    return np.einsum("nki,nk->ni", q, r), np.einsum("nki,nkj->nij", q, jg)


def information(factors: np.ndarray) -> np.ndarray:
    """Reduced information matrix sum_n F_n^T F_n of a set of factors (N, R - 6, P)."""
    return np.einsum("nki,nkj->ij", factors, factors)


def scaled_condition(info: np.ndarray) -> float:
    """Condition number of the identification Jacobian whose normal matrix is ``info``, its
    columns scaled to unit norm (so that parameter units do not matter); inf if singular."""
    d = np.sqrt(np.maximum(np.diag(info), 1e-300))
    eig = np.linalg.eigvalsh(info / np.outer(d, d))
    return float(np.sqrt(eig[-1] / eig[0])) if eig[0] > 0 else float("inf")


@dataclass(frozen=True)
class ObservabilityIndices:
    """Indices of one pose set over the chosen parameters.

    ``condition``: condition number of the unit-diagonal-scaled identification Jacobian (the
    paper's criterion, lower is better; inf if rank deficient). ``log_det``: log-determinant
    of the information (D-optimality, higher is better). ``min_singular``: smallest singular
    value of the identification Jacobian (E-optimality). ``max_std``: the largest Cramer-Rao
    standard deviation of a parameter (metres or radians)."""

    n_poses: int
    condition: float
    log_det: float
    min_singular: float
    max_std: float


def indices(factors: np.ndarray) -> ObservabilityIndices:
    """Observability indices of the pose set whose factors (N, R - 6, P) are given."""
    info = information(factors)
    eig = np.linalg.eigvalsh(info)
    ok = eig[0] > eig[-1] * 1e-15
    max_std = float(np.sqrt(np.max(np.diag(np.linalg.inv(info))))) if ok else float("inf")
    return ObservabilityIndices(
        n_poses=factors.shape[0],
        condition=scaled_condition(info),
        log_det=float(np.sum(np.log(eig))) if ok else float("-inf"),
        min_singular=float(np.sqrt(max(eig[0], 0.0))),
        max_std=max_std,
    )


def select_poses(factors: np.ndarray, k: int, criterion: str = "d_optimal", *, ridge: float = 1e-9) -> np.ndarray:
    """Greedy choice of ``k`` of the N candidate poses (factors (N, R - 6, P): (N, 2, P) for
    six cables), as the paper's step 2.

    ``d_optimal`` adds, at each step, the pose that most raises the log-determinant of the
    information (computed cheaply by the matrix determinant lemma); ``condition`` adds the
    pose that most lowers the scaled condition number. Until P/2 poses are chosen the
    information is singular: a small ``ridge`` (relative to the candidates' mean diagonal)
    stands in for it. Returns the chosen indices in the order they were added.
    """
    factors = np.asarray(factors, dtype=float)
    if factors.ndim != 3 or factors.shape[1] < 2:
        raise InputError(f"factors must have shape (N, R - 6, P), got {factors.shape}")
    n, rows, p = factors.shape
    if not 1 <= k <= n:
        raise InputError(f"k must be between 1 and the {n} candidates, got {k}")
    if criterion not in CRITERIA:
        raise InputError(f"criterion must be one of {CRITERIA}, got {criterion!r}")
    scale = np.mean(np.einsum("nki,nki->i", factors, factors)) / n
    info = np.eye(p) * ridge * max(scale, 1e-300)
    chosen: list[int] = []
    free = np.ones(n, dtype=bool)
    for _ in range(k):
        cand = np.flatnonzero(free)
        if criterion == "d_optimal":
            inv = np.linalg.inv(info)
            if rows == 2:  # six cables: as it always was (the same choices to the last bit)
                m = np.einsum("nki,ij,nlj->nkl", factors[cand], inv, factors[cand])  # F S^-1 F^T, (K, rows, rows)
            else:  # batched products: einsum's triple product is slow for P ~ 60
                f = factors[cand]
                m = (f @ inv) @ f.transpose(0, 2, 1)
            score = np.linalg.slogdet(np.eye(rows) + m)[1]  # det(S + F^T F) = det(S) det(I + F S^-1 F^T)
            best = cand[int(np.argmax(score))]
        else:
            trial = info[None] + np.einsum("nki,nkj->nij", factors[cand], factors[cand])
            d = np.sqrt(np.einsum("nii->ni", trial))
            eig = np.linalg.eigvalsh(trial / (d[:, :, None] * d[:, None, :]))
            score = eig[:, -1] / np.maximum(eig[:, 0], 1e-300)
            best = cand[int(np.argmin(score))]
        chosen.append(int(best))
        free[best] = False
        info = info + factors[best].T @ factors[best]
    return np.array(chosen)
