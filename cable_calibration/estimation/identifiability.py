"""Identifiability: which parameter combinations a pose set determines, and which it cannot.

Works on the stacked identification Jacobian over all 43 parameters (the information
factors of :mod:`observability`). Its null space holds the combinations no measurement can
see. For this robot there are exactly 7 (the gauge): the translation of A (3), the rotation
of A about the vertical (1) and the translation of B (3). A set of fixed parameters removes
the gauge when it pins every one of those directions; fixing more than that constrains
identifiable quantities and biases the estimate unless the fixed values are exactly right.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.geometry import N_PARAMS, PARAM_NAMES, FrameConvention, Geometry

GAUGE_NAMES = (
    "translation of A along x",
    "translation of A along y",
    "translation of A along z",
    "rotation of A about the vertical",
    "translation of B along x",
    "translation of B along y",
    "translation of B along z",
)


def gauge_basis(geometry: Geometry) -> np.ndarray:
    """The 7 gauge directions (43, 7) at ``geometry``, columns in :data:`GAUGE_NAMES` order,
    each of unit norm. Moving the parameters along one (with the poses moved to match)
    changes no cable length and no tilt."""
    basis = np.zeros((N_PARAMS, 7))
    for axis in range(3):
        basis[axis:18:3, axis] = 1.0  # every a_i moves with A's origin
        basis[18 + axis : 36 : 3, 4 + axis] = 1.0  # every b_i moves with B's origin
    ez_cross_a = np.cross([0.0, 0.0, 1.0], geometry.base)  # d a_i for a small yaw of A
    basis[0:18, 3] = ez_cross_a.ravel()
    return basis / np.linalg.norm(basis, axis=0)


def describe_combination(vector: np.ndarray, top: int = 4, names=PARAM_NAMES) -> str:
    """The largest terms of a unit parameter direction, as ``+0.71 a2.y -0.70 a1.y``."""
    order = np.argsort(-np.abs(vector))[:top]
    return " ".join(f"{vector[i]:+.2f} {names[i]}" for i in order if abs(vector[i]) > 1e-3)


@dataclass(frozen=True)
class FixedSetReport:
    """What fixing some parameters does. ``free_gauge``: gauge directions it leaves free
    (the estimate is then not unique); ``weak_gauge``: those it pins only weakly (their
    pinning strength ``strength``, 0..1, is small); ``overconstrained``: how many
    identifiable combinations it fixes besides the gauge (each biases the result unless its
    fixed value is exact); ``biasing``: the fixed parameters that carry that constraint."""

    fixed: tuple[str, ...]
    free_gauge: int
    weak_gauge: tuple[str, ...]
    strength: float
    overconstrained: int
    biasing: tuple[str, ...]

    @property
    def removes_gauge(self) -> bool:
        return self.free_gauge == 0

    def messages(self) -> list[str]:
        out = []
        if self.free_gauge:
            out.append(f"fixing {', '.join(self.fixed)} leaves {self.free_gauge} gauge direction(s) free: the estimate is not unique")
        elif self.weak_gauge:
            out.append(
                f"fixing {', '.join(self.fixed)} pins the gauge only weakly ({'; '.join(self.weak_gauge)}, strength "
                f"{self.strength:.2g}): the estimate will be poorly conditioned; fix points farther apart"
            )
        if self.overconstrained:
            out.append(
                f"fixing {', '.join(self.fixed)} constrains {self.overconstrained} identifiable combination(s) "
                f"({', '.join(self.biasing)} can be estimated): the result is biased unless those values are exact"
            )
        return out


def check_fixed_set(geometry: Geometry, fixed, weak: float = 0.05) -> FixedSetReport:
    """Judge a set of fixed parameters (names or indices) against the gauge at ``geometry``.

    A fixed set pins gauge direction combinations through the rows of the gauge basis at the
    fixed parameters: its rank there is the number pinned. ``weak`` is the threshold on the
    smallest singular value of those rows (after orthonormalizing the basis) below which a
    direction counts as weakly pinned.
    """
    idx = np.array([PARAM_NAMES.index(f) if isinstance(f, str) else int(f) for f in fixed], dtype=int)
    if idx.size and (idx.min() < 0 or idx.max() >= N_PARAMS):
        raise InputError(f"fixed parameters must be indices 0..{N_PARAMS - 1} or names")
    basis, _ = np.linalg.qr(gauge_basis(geometry))
    rows = basis[idx]  # (F, 7)
    sv = np.linalg.svd(rows, compute_uv=False) if idx.size else np.zeros(0)
    sv = np.concatenate([sv, np.zeros(7 - len(sv))]) if len(sv) < 7 else sv[:7]
    pinned = int(np.sum(sv > 1e-9))
    weak_names: tuple[str, ...] = ()
    if pinned == 7 and sv[-1] < weak:
        _, _, vt = np.linalg.svd(rows)
        weak_dir = vt[-1]  # weakest pinned combination of the gauge directions
        weak_names = (describe_combination(weak_dir, top=2, names=GAUGE_NAMES),)
    # Walk the fixed parameters in the order given: one that pins no new gauge direction
    # fixes an identifiable quantity instead (a2.y after a1.y when a2 = a1, say).
    biasing: list[str] = []
    rank_so_far = 0
    for i in range(len(idx)):
        r = int(np.linalg.matrix_rank(rows[: i + 1], tol=1e-9))
        if r == rank_so_far:
            biasing.append(PARAM_NAMES[idx[i]])
        rank_so_far = r
    extra = len(biasing)
    return FixedSetReport(
        fixed=tuple(PARAM_NAMES[i] for i in idx),
        free_gauge=7 - pinned,
        weak_gauge=weak_names,
        strength=float(sv[-1]),
        overconstrained=max(extra, 0),
        biasing=tuple(biasing),
    )


@dataclass(frozen=True)
class IdentifiabilityReport:
    """Rank and structure of the identification Jacobian over all 43 parameters.

    ``singular_values``: descending (of the Jacobian weighted by the measurement noise).
    ``rank``: how many exceed ``tolerance`` times the largest. ``gauge_match``: the largest
    principal angle (radians) between the null space found (the 43-rank unidentifiable
    directions) and the 7 analytic gauge directions (0 when they are the same space).
    ``weakest``: (singular value, named combination) of the weakest identifiable directions
    under ``convention``'s free set. ``fixed_set``: the convention's fixed parameters judged
    by :func:`check_fixed_set`."""

    singular_values: np.ndarray
    rank: int
    gauge_match: float
    weakest: tuple[tuple[float, str], ...]
    free_singular_values: np.ndarray
    fixed_set: FixedSetReport

    @property
    def n_unidentifiable(self) -> int:
        return N_PARAMS - self.rank

    def summary(self) -> str:
        lines = [
            f"rank {self.rank} of {N_PARAMS}: {self.n_unidentifiable} unidentifiable direction(s)"
            + (" = the 7 gauge directions" if self.n_unidentifiable == 7 and self.gauge_match < 1e-3 else ""),
            f"singular values of the free set: largest {self.free_singular_values[0]:.3g}, smallest "
            f"{self.free_singular_values[-1]:.3g}, ratio {self.free_singular_values[0] / max(self.free_singular_values[-1], 1e-300):.3g}",
        ]
        lines += [f"weak direction (sv {sv:.3g}): {text}" for sv, text in self.weakest]
        lines += self.fixed_set.messages()
        return "\n".join(lines)


def analyze(
    geometry: Geometry,
    factors: np.ndarray,
    *,
    convention: FrameConvention | None = None,
    fixed=None,
    tolerance: float = 1e-8,
    n_weakest: int = 3,
) -> IdentifiabilityReport:
    """Identifiability of the geometry from poses whose information factors (N, 2, 43) are
    given (see :func:`observability.information_factors`). The fixed set is ``fixed`` (names
    or indices) or, by default, that of ``convention`` (the project's default convention)."""
    factors = np.asarray(factors, dtype=float)
    if factors.ndim != 3 or factors.shape[1:] != (2, N_PARAMS):
        raise InputError(f"factors must have shape (N, 2, {N_PARAMS}), got {factors.shape}")
    jac = factors.reshape(-1, N_PARAMS)
    _, sv, vt = np.linalg.svd(jac, full_matrices=True)
    sv = np.concatenate([sv, np.zeros(N_PARAMS - len(sv))])
    rank = int(np.sum(sv > tolerance * sv[0]))
    null = vt[rank:].T
    gauge, _ = np.linalg.qr(gauge_basis(geometry))
    if null.shape[1] == 7:
        cos = np.linalg.svd(gauge.T @ null, compute_uv=False)
        match = float(np.arccos(np.clip(cos.min(), -1.0, 1.0)))
    else:
        match = float("nan")
    if fixed is None:
        fixed = (convention or FrameConvention()).fixed_indices
    report = check_fixed_set(geometry, fixed)
    fixed_idx = [PARAM_NAMES.index(f) for f in report.fixed]
    free = np.setdiff1d(np.arange(N_PARAMS), fixed_idx)
    _, fsv, fvt = np.linalg.svd(jac[:, free], full_matrices=False)
    names = [PARAM_NAMES[i] for i in free]
    weakest = tuple(
        (float(fsv[-1 - j]), describe_combination(fvt[-1 - j], names=names)) for j in range(min(n_weakest, len(fsv)))
    )
    return IdentifiabilityReport(
        singular_values=sv,
        rank=rank,
        gauge_match=match,
        weakest=weakest,
        free_singular_values=fsv,
        fixed_set=report,
    )


PAPER_FIXED = ("a1.x", "a1.y", "a1.z", "a2.y", "b1.x", "b1.y", "b1.z", "b2.y")
"""The 8 parameters the seed paper fixes (its convention: a1 at the origin, a2.y = 0,
b1 at the origin, b2.y = 0)."""
