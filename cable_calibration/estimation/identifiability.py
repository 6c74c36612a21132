"""Identifiability: which parameter combinations a pose set determines, and which it cannot.

Works on the stacked identification Jacobian over all the layout's parameters (47 for the
paper's six cables; the information factors of :mod:`observability`). Its null space holds the
combinations no measurement can see. For this robot there are exactly 7 (the gauge): the
translation of A (3), the rotation of A about the vertical (1) and the translation of B (3). A
set of fixed parameters removes the gauge when it pins every one of those directions; fixing
more than that constrains identifiable quantities and biases the estimate unless the fixed
values are exactly right.

The inclinometers' zero biases and scale factors are identifiable. Measured on the paper's
robot (:func:`sim.simulation.sample_poses`: random feasible poses, tilts up to 20 deg, the
true geometry; seed 0, seeds 1 and 2 within 10 %): the rank stays 47 - 7 = 40 and the null
space is the same 7 gauge directions. A bias is mostly a rotation of frame B (about 94 % of
it is absorbed by the platform points; the rest grows like bias (1 - cos tilt)), a scale
mostly a change of the platform's size (scale1 correlates 0.95 with b2.x); what is left is
ample. Cramer-Rao standard deviations and the condition number of the column-scaled
information of the free set (what ``acceptance.max_condition`` judges), at one sample's
noise (10 um, 0.001 deg) and at dwell-level noise (1 um, 1.4 urad):

    poses  noise   free set        condition  largest length sd  bias1, bias2 sd (rad)  scale1, scale2 sd
    100    sample  36 (no errors)  1.96e3     0.58 mm            -                      -
    100    sample  36 + scales     2.09e3     0.60 mm            -                      5.6e-4, 5.4e-4
    100    sample  36 + biases     2.06e3     0.59 mm            4.6e-4, 4.3e-4         -
    100    sample  40 (all four)   2.27e3     0.63 mm            4.6e-4, 4.7e-4         6.0e-4, 5.4e-4
    300    sample  40              2.10e3     0.35 mm            2.2e-4, 2.6e-4         3.4e-4, 2.9e-4
    100    dwell   40              2.27e3     0.062 mm           4.6e-5, 4.6e-5         5.9e-5, 5.3e-5
    300    dwell   40              2.10e3     0.034 mm           2.2e-5, 2.6e-5         3.3e-5, 2.9e-5

The four cost 16 % of condition (far below the 1e5 of ``acceptance.max_condition``) and
11 % on the median length's standard deviation (10 % on the largest). The length most
entangled with them is b2.x, the platform's size along inclinometer 1's axis: its sd grows
from 3.9 to 15 um at 100 dwell-level poses (still a quarter of the largest), then b5.y's
by 1.7 times. Left out, they bias the geometry by many standard deviations (measured in
``reality.md``: a 0.01 deg bias, 8.5 sd; a 1e-3 scale error, 20 sd). So all four are free
by default (:attr:`FrameConvention.free_indices`: 40 parameters), with a datasheet prior
(the inclinometers' ``prior.*`` settings: 0.05 deg, 1e-3) that only small windows feel.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..model.geometry import PARAM_NAMES, SIX_CABLES, FrameConvention, Geometry
from ..model.robot import Workspace
from .observability import information_factors, scaled_condition


def gauge_names(geometry: Geometry) -> tuple[str, ...]:
    """The gauge directions of ``geometry``'s sensors (those no sensor pins), in order."""
    return geometry.layout.free_gauge


GAUGE_NAMES = SIX_CABLES.free_gauge  # the paper's: cables and two inclinometers (7)


def gauge_basis(geometry: Geometry) -> np.ndarray:
    """The gauge directions (P, g) at ``geometry``: one column per direction no sensor pins
    (:func:`gauge_names`; 7 for cables and two inclinometers, P = 47 for the paper's robot),
    each of unit norm. Moving the parameters along one (with the poses moved to match)
    changes no reading. Each sensor says how its parameters move
    (:meth:`~cable_calibration.model.sensors.Sensor.gauge_motion`). (With pulleys whose axes
    are not along a turn, the turn of A turns the axes too, which the vector does not hold:
    that direction then shows in the data, weakly, and the convention pins it.)"""
    layout, sensors = geometry.layout, geometry.sensors
    own = (np.zeros(0), *geometry.sensor_values)
    columns = []
    for direction in layout.free_gauge:
        column = np.zeros(layout.n_params)
        for sensor, values in zip(sensors.all, own):
            motion, at = sensor.gauge_motion(geometry, values, direction), 0
            for block in sensor.blocks():
                column[layout.slice(block.name)] = motion[at : at + block.size]
                at += block.size
        columns.append(column)
    basis = np.array(columns).T.reshape(layout.n_params, len(columns))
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
            out.append(
                f"fixing {', '.join(self.fixed)} leaves {self.free_gauge} gauge direction(s) free: the estimate is "
                "not unique"
            )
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
    names = geometry.layout.names
    n_params = len(names)
    if any(isinstance(f, str) and f not in names for f in fixed):
        raise InputError(
            f"fixed parameters must be names of {names[0]} .. {names[-1]}, got {[f for f in fixed if f not in names]}"
        )
    idx = np.array([names.index(f) if isinstance(f, str) else int(f) for f in fixed], dtype=int)
    if idx.size and (idx.min() < 0 or idx.max() >= n_params):
        raise InputError(f"fixed parameters must be indices 0..{n_params - 1} or names")
    basis, _ = np.linalg.qr(gauge_basis(geometry))
    g = basis.shape[1]
    rows = basis[idx]  # (F, g)
    sv = np.linalg.svd(rows, compute_uv=False) if idx.size else np.zeros(0)
    sv = np.concatenate([sv, np.zeros(g - len(sv))]) if len(sv) < g else sv[:g]
    pinned = int(np.sum(sv > 1e-9))
    weak_names: tuple[str, ...] = ()
    if pinned == g and sv[-1] < weak:
        _, _, vt = np.linalg.svd(rows)
        weak_dir = vt[-1]  # weakest pinned combination of the gauge directions
        weak_names = (describe_combination(weak_dir, top=2, names=gauge_names(geometry)),)
    # Walk the fixed parameters in the order given: one that pins no new gauge direction
    # fixes an identifiable quantity instead (a2.y after a1.y when a2 = a1, say).
    biasing: list[str] = []
    rank_so_far = 0
    for i in range(len(idx)):
        r = int(np.linalg.matrix_rank(rows[: i + 1], tol=1e-9))
        if r == rank_so_far:
            biasing.append(names[idx[i]])
        rank_so_far = r
    extra = len(biasing)
    return FixedSetReport(
        fixed=tuple(names[i] for i in idx),
        free_gauge=g - pinned,
        weak_gauge=weak_names,
        strength=float(sv[-1]),
        overconstrained=max(extra, 0),
        biasing=tuple(biasing),
    )


@dataclass(frozen=True)
class IdentifiabilityReport:
    """Rank and structure of the identification Jacobian over all the layout's parameters.

    ``singular_values``: descending (of the Jacobian weighted by the measurement noise).
    ``rank``: how many exceed ``tolerance`` times the largest. ``gauge_match``: the largest
    principal angle (radians) between the null space found (the P - rank unidentifiable
    directions) and the g analytic gauge directions of the sensors (``gauge_dimension``; 7
    for cables and two inclinometers; 0 when they are the same space, NaN when the null
    space found has another dimension).
    ``weakest``: (singular value, named combination) of the weakest identifiable directions
    under ``convention``'s free set. ``fixed_set``: the convention's fixed parameters judged
    by :func:`check_fixed_set`. ``free_names``, ``std``: the free parameters and their
    Cramer-Rao standard deviations (in their units; inf if the free set is singular);
    ``condition``: the condition number of the column-scaled Jacobian of the free set
    (:func:`observability.scaled_condition`, what ``acceptance.max_condition`` judges)."""

    singular_values: np.ndarray
    rank: int
    gauge_match: float
    weakest: tuple[tuple[float, str], ...]
    free_singular_values: np.ndarray
    fixed_set: FixedSetReport
    gauge_dimension: int = 7
    free_names: tuple[str, ...] = ()
    std: np.ndarray = field(default_factory=lambda: np.zeros(0))
    condition: float = float("nan")

    def std_of(self, name: str) -> float:
        """The Cramer-Rao standard deviation of free parameter ``name``."""
        return float(self.std[self.free_names.index(name)])

    @property
    def n_unidentifiable(self) -> int:
        return len(self.singular_values) - self.rank

    def summary(self) -> str:
        lines = [
            f"rank {self.rank} of {len(self.singular_values)}: {self.n_unidentifiable} unidentifiable direction(s)"
            + (
                f" = the {self.gauge_dimension} gauge directions"
                if self.n_unidentifiable == self.gauge_dimension and self.gauge_match < 1e-3
                else ""
            ),
            f"singular values of the free set: largest {self.free_singular_values[0]:.3g}, smallest "
            f"{self.free_singular_values[-1]:.3g}, ratio "
            f"{self.free_singular_values[0] / max(self.free_singular_values[-1], 1e-300):.3g}",
        ]
        lines.append(f"condition of the column-scaled free set {self.condition:.3g}")
        errors = [n for n in self.free_names if n.startswith(("bias", "scale"))]
        if errors:
            lines.append(
                "inclinometer errors, Cramer-Rao sd: " + ", ".join(f"{n} {self.std_of(n):.2g}" for n in errors)
            )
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
    """Identifiability of the geometry from poses whose information factors (N, R - 6, P) are
    given (see :func:`observability.information_factors`; R the rows of its sensors). The fixed set is ``fixed`` (names
    or indices) or, by default, that of ``convention`` (the project's default convention)."""
    factors = np.asarray(factors, dtype=float)
    all_names = geometry.layout.names
    n_params, rows = len(all_names), geometry.sensors.net_equations
    if factors.ndim != 3 or factors.shape[1:] != (rows, n_params):
        raise InputError(f"factors must have shape (N, {rows}, {n_params}), got {factors.shape}")
    jac = factors.reshape(-1, n_params)
    _, sv, vt = np.linalg.svd(jac, full_matrices=True)
    sv = np.concatenate([sv, np.zeros(n_params - len(sv))])
    rank = int(np.sum(sv > tolerance * sv[0]))
    null = vt[rank:].T
    gauge, _ = np.linalg.qr(gauge_basis(geometry))
    if null.shape[1] == gauge.shape[1]:
        cos = np.linalg.svd(gauge.T @ null, compute_uv=False)
        match = float(np.arccos(np.clip(cos.min(), -1.0, 1.0)))
    else:
        match = float("nan")
    if fixed is None:
        fixed = (convention or FrameConvention()).fixed(geometry.layout)
    report = check_fixed_set(geometry, fixed)
    fixed_idx = [all_names.index(f) for f in report.fixed]
    free = np.setdiff1d(np.arange(n_params), fixed_idx)
    _, fsv, fvt = np.linalg.svd(jac[:, free], full_matrices=False)
    names = [all_names[i] for i in free]
    weakest = tuple(
        (float(fsv[-1 - j]), describe_combination(fvt[-1 - j], names=names)) for j in range(min(n_weakest, len(fsv)))
    )
    std = np.full(len(free), np.inf)
    if fsv[-1] > tolerance * fsv[0]:
        std = np.sqrt(np.sum((fvt / fsv[:, None]) ** 2, axis=0))  # diag(V S^-2 V^T)
    return IdentifiabilityReport(
        singular_values=sv,
        rank=rank,
        gauge_match=match,
        weakest=weakest,
        free_singular_values=fsv,
        fixed_set=report,
        gauge_dimension=gauge.shape[1],
        free_names=tuple(names),
        std=std,
        condition=scaled_condition(jac[:, free].T @ jac[:, free]),
    )


# --- at configure: can the configured sensors calibrate the robot at all? -----------------

PROBE_POSES = 120  # poses drawn around home to judge a configuration (at least; more for few net equations)
PROBE_TOLERANCE = 1e-8  # a direction whose column-scaled singular value is below this share of the largest: not pinned


def refusal(nominal: Geometry, convention: FrameConvention, workspace: Workspace) -> str | None:
    """Why the sensors ``nominal`` is measured by cannot identify its free parameters under
    ``convention`` from any set of rest poses, in words; None when they can. Judged on
    poses drawn within ``workspace`` (a fixed draw: the same answer every time), at the
    sensors' configured noise: too few readings per pose (six cables alone: six for six
    unknowns), or a combination of free parameters no pose pins (a gauge direction the
    convention leaves free, a parameter no reading sees)."""
    axes = None if nominal.pulley_axes is None else nominal.pulley_axes.tobytes()
    key = (nominal.sensors.structure, nominal.to_vector().tobytes(), axes, convention, workspace)
    if key not in _JUDGED:  # (settings are built often; the judgement is the same for the same robot)
        _JUDGED[key] = _refusal(nominal, convention, workspace)
    return _JUDGED[key]


_JUDGED: dict = {}


def _refusal(nominal: Geometry, convention: FrameConvention, workspace: Workspace) -> str | None:
    sensors = nominal.sensors
    if sensors.net_equations <= 0:
        return (
            f"{sensors.describe()} give each rest pose {sensors.rows} readings for its 6 pose unknowns: nothing is "
            "left to identify the geometry with (more cables, or an inclinometer: topics.inclinometer_1)"
        )
    free = convention.free(nominal.layout)
    n = max(PROBE_POSES, 3 * len(free) // sensors.net_equations)
    position, rotation = workspace.draw(nominal, n, np.random.default_rng(0))
    noise = np.array([group.configured for group, _ in sensors.noise_groups])[sensors.group_of_row]
    try:
        jac = information_factors(nominal, position, rotation, noise)[:, :, free].reshape(-1, len(free))
    except InputError:  # a drawn pose the model cannot hold (inside a pulley's circle): no judgement
        return None
    jac = jac / np.maximum(np.linalg.norm(jac, axis=0), 1e-300)
    _, sv, vt = np.linalg.svd(jac, full_matrices=False)
    if sv[-1] > PROBE_TOLERANCE * sv[0]:
        return None
    names = [nominal.layout.names[i] for i in free]
    return (
        f"{sensors.describe()} cannot identify the geometry in the frame convention "
        f"({convention.describe(nominal.layout)}): no rest pose pins {describe_combination(vt[-1], names=names)}"
    )


PAPER_FIXED = ("a1.x", "a1.y", "a1.z", "a2.y", "b1.x", "b1.y", "b1.z", "b2.y")
"""The 8 parameters the seed paper fixes (its convention: a1 at the origin, a2.y = 0,
b1 at the origin, b2.y = 0)."""


# --- Swivelling pulleys: which of their parameters the data determine ----------------------

MAX_AXIS_STD = 0.01  # rad: a swivel axis direction the data would pin better than this is identifiable


@dataclass(frozen=True)
class PulleyReport:
    """What a pose set determines of the pulleys, at the data's noise (Cramer-Rao, the poses
    marginalized, no prior): a diagnostic, the radii being always estimated under their prior
    (``prior.pulley_radius_sigma``), which alone decides how far the data may move them. Per
    cable the radius' standard deviation ``radius_std`` (m, metres); the standard deviation
    of the position of a_i along its swivel axis ``along_axis_std`` (m, metres; it is part of
    a_i); and ``axis_std`` (m, radians), the larger of the two tilts of the swivel axis, were
    it estimated too (the axes are held at the nominal:
    :class:`~cable_calibration.model.geometry.Layout` does not hold them), with
    ``axis_identifiable`` below :data:`MAX_AXIS_STD`."""

    radius_std: np.ndarray
    along_axis_std: np.ndarray
    axis_std: np.ndarray
    axis_identifiable: np.ndarray

    def summary(self) -> str:
        axes = np.flatnonzero(self.axis_identifiable) + 1
        return (
            f"pulley radii sd {np.min(self.radius_std) * 1e3:.3g}..{np.max(self.radius_std) * 1e3:.3g} mm from the "
            "data alone"
            + f"; a_i along its axis sd up to {np.max(self.along_axis_std) * 1e3:.3g} mm"
            + f"; swivel axes would be identifiable for cables {axes.tolist()} (sd "
            f"{np.min(self.axis_std):.2g}..{np.max(self.axis_std):.2g} rad; held at the nominal)"
        )


def pulley_report(
    geometry: Geometry,
    position: np.ndarray,
    rotation: np.ndarray,
    sigmas: np.ndarray,
    *,
    convention: FrameConvention = FrameConvention(),
    stretch: np.ndarray | None = None,
) -> PulleyReport:
    """Identifiability of the pulley parameters of ``geometry`` (which must have pulleys) from
    poses ``position`` (N, 3), ``rotation`` (N, 3, 3) measured with standard deviations
    ``sigmas`` (N, R) (see :class:`PulleyReport`). The axes' columns are the lengths'
    derivatives along two directions orthogonal to each axis, added to the free set."""
    from ..model.kinematics import cable_jacobians  # the model's pulley derivatives
    from ..model.measurement import predict

    if not geometry.has_pulleys:
        raise InputError("pulley_report needs a geometry with pulleys")
    lay, m = geometry.layout, geometry.n_cables
    pred = predict(geometry, position, rotation, stretch)
    sig = np.broadcast_to(np.asarray(sigmas, dtype=float), pred.values.shape)
    inv = np.ones((len(position), m)) if stretch is None else 1.0 / np.asarray(stretch)
    d_axis = cable_jacobians(geometry, position, rotation).axis * inv[..., None]  # (N, m, 3)
    tangents = np.empty((m, 2, 3))
    for i, e in enumerate(geometry.pulley_axes):
        t1 = np.cross(e, [1.0, 0.0, 0.0] if abs(e[0]) < 0.9 else [0.0, 1.0, 0.0])
        t1 /= np.linalg.norm(t1)
        tangents[i] = (t1, np.cross(e, t1))
    axis_cols = np.zeros(pred.values.shape + (2 * m,))
    for i in range(m):
        axis_cols[:, i, 2 * i : 2 * i + 2] = d_axis[:, i] @ tangents[i].T  # d l_i / d(tilt of e_i about t1, t2)
    free = convention.free(lay)
    jg = np.concatenate([pred.geometry[:, :, free], axis_cols], axis=2) / sig[..., None]
    jp = pred.pose / sig[..., None]
    q = np.linalg.svd(jp, full_matrices=True)[0][:, :, 6:]  # each pose's left null space of its pose columns
    f = np.einsum("nki,nkj->nij", q, jg).reshape(-1, jg.shape[2])
    info = f.T @ f
    base_cov = np.linalg.pinv(info[: len(free), : len(free)], hermitian=True)  # the estimated set alone
    full_cov = np.linalg.pinv(info, hermitian=True)  # with the axes as well
    where = {int(p): k for k, p in enumerate(free)}
    radius_std = np.array(
        [np.sqrt(max(base_cov[where[lay.radii.start + i]][where[lay.radii.start + i]], 0.0)) for i in range(m)]
    )
    along = np.zeros(m)
    for i in range(m):
        idx = [where.get(3 * i + k) for k in range(3)]
        e = geometry.pulley_axes[i]
        cov = np.zeros((3, 3))
        for a, ia in enumerate(idx):
            for b, ib in enumerate(idx):
                if ia is not None and ib is not None:
                    cov[a, b] = base_cov[ia, ib]
        along[i] = np.sqrt(max(e @ cov @ e, 0.0))
    diag = np.diag(full_cov)[len(free) :].reshape(m, 2)
    axis_std = np.sqrt(np.maximum(diag, 0.0)).max(axis=1)
    return PulleyReport(radius_std, along, axis_std, axis_std < MAX_AXIS_STD)
