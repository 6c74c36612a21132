"""Change detection on the stream of rest poses: has the robot changed since its geometry
was identified, since when, and in which parameters?

Each new rest pose is solved with the current geometry held fixed. Eliminating its pose
leaves two numbers per pose (:func:`~cable_calibration.estimation.observability.projected_residuals`):
``z_k = F_k d + n_k``, with ``F_k`` (2 x P) its information factor over the free
parameters, ``d`` the difference between the robot and the current geometry, and ``n_k``
white with unit variance under the noise the last fit's residuals showed. Without a change
``d`` is the current geometry's own error, ``N(0, Sigma)`` with ``Sigma`` its covariance,
and the same for every pose; after a change in a group ``G`` of parameters (one base
anchor, one platform point, one encoder offset, the inclinometers' mounting) from pose
``tau`` on, ``d`` grows by ``Delta_G`` on those poses.

The test is a generalized likelihood ratio over the change point and the group. For each
``tau`` among the last ``memory`` poses and each group, with ``s = sum_{k>=tau} F_kG' z_k``,
``A = sum F_kG' F_kG`` and ``C = sum F_kG' F_k``, the statistic ``T = s' (A + C Sigma C')^-1 s``
is chi-square with ``|G|`` degrees of freedom without a change: the ``C Sigma C'`` term is
the current geometry's own error, which fresh poses would otherwise pile up into a false
alarm. A change is raised when some ``T`` exceeds its group's threshold, the chi-square
quantile at ``1 / (false_alarm_poses * groups * memory)`` (a union bound over the tests of
one pose: the mean number of poses between false alarms is at least ``false_alarm_poses``),
and at least ``min_poses`` poses show it. Each pose's ``z`` is shrunk to at most
:data:`CLIP` in norm for the test, so a single wild pose cannot raise a change on its own.

Naming at detection refits the evidence without the shrinking: the group with the fewest
parameters among those that explain nearly as much as the best, then others while each
adds significant evidence. A few poses after a change, an anchor, the platform point and
the offset of one cable are hard to tell apart; :mod:`.recovery` names the change again,
from nonlinear fits, once enough poses of the changed robot are in. Its words: "cable 2
offset +3.0 mm +- 0.1; base anchor 5 moved (4.0, -3.0, 2.0) mm +- 0.1".
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2 as chi2_distribution

from ..model.geometry import AXES, SIX_CABLES, FrameConvention, Layout
from ..setting import setting

CLIP = 5.0  # largest norm of one pose's z in the detection statistic (standard deviations)
NAMING_P = 1e-3  # significance (per group, before the union bound) of a further group in a name
MAX_NAMED = 3  # groups named at most; a change beyond them is "not in one small group"


@dataclass(frozen=True)
class ChangeSettings:
    """How changes of the robot are detected (see the module docstring) and followed."""

    enabled: bool = setting(True, "", "Test each new rest pose for a change of the robot against the current geometry.")
    false_alarm_poses: float = setting(
        1e4,
        "poses",
        "Mean number of rest poses between false alarms of the change test on a robot that does not change.",
        low=10.0,
    )
    memory: int = setting(50, "poses", "Change points tested: up to this many of the latest rest poses.", low=2)
    min_poses: int = setting(
        3,
        "poses",
        "A change must show in at least this many rest poses (one wild pose is an outlier, not a change).",
        low=1,
    )
    recovery_poses: int = setting(
        10,
        "poses",
        "After a change, identify again once this many rest poses of the changed robot are in the window.",
        low=2,
    )
    track_drift: bool = setting(
        True,
        "",
        "Model creeping encoder offsets (a rate per cable, fitted where the window shows one) so the geometry follows "
        "them.",
    )


@dataclass(frozen=True)
class ParameterGroup:
    """A small group of parameters that can change together (a sensor's
    :class:`~..model.sensors.ChangeGroup` over the convention's free parameters): ``name``
    in words, ``kind`` how its change is said ('point', 'offset', 'mounting', 'angles' or 'slip'),
    ``cable`` (0-based, -1 for none), ``labels`` of its coordinates, and ``basis`` (P, d):
    how a change of its d coordinates moves the convention's P free parameters (to first
    order). For an anchor, a point or an offset the basis picks their free parameters; for
    the inclinometer block turned on the platform (``mounting``, a rotation vector w in B,
    radians) it moves every platform point by ``-w x b_i``: frame B is the inclinometers',
    so when they turn, the points turn the other way in it."""

    name: str
    kind: str
    cable: int
    labels: tuple[str, ...]
    basis: np.ndarray

    @property
    def size(self) -> int:
        return self.basis.shape[1]

    def released(self) -> np.ndarray:
        """Positions among the convention's free parameters that this change can move (for
        a refit after it)."""
        return np.flatnonzero(np.any(self.basis != 0, axis=1))


def parameter_groups(convention: FrameConvention, geometry) -> tuple[ParameterGroup, ...]:
    """The groups a change is named with, under ``convention`` at ``geometry``: each sensor's
    (:meth:`~..model.sensors.Sensor.change_groups`: each base anchor, platform point and
    encoder offset, the inclinometers' zero, the inclinometer block turned), over the free
    parameters. A coordinate the gauge fixes is no coordinate of a group, and a group whose
    parameters it fixes entirely, such as the origin's anchor, has none to change and is left
    out: a move of it shows as a move of the others. ``released`` of a group gives indices
    among the free parameters."""
    layout = geometry.layout
    free = convention.free(layout)
    groups = []
    for sensor in geometry.sensors.all:
        for g in sensor.change_groups(geometry, layout):
            basis = g.basis[free]
            kept = np.flatnonzero(np.any(basis != 0, axis=0))
            if kept.size:
                labels = tuple(g.labels[k] for k in kept)
                groups.append(ParameterGroup(g.name, g.style, g.cable, labels, np.ascontiguousarray(basis[:, kept])))
    return tuple(groups)


@dataclass(frozen=True)
class GroupChange:
    """One group's part of a change: ``delta`` (d,) in the group's coordinates (metres or
    radians) and its ``std``."""

    group: ParameterGroup
    delta: np.ndarray
    std: np.ndarray

    def describe(self) -> str:
        g = self.group
        sd = float(np.max(self.std))
        if g.kind == "offset":
            return f"{g.name} {self.delta[0] * 1e3:+.2f} mm +- {sd * 1e3:.2f}"
        if g.kind == "point":
            values = dict(zip(g.labels, self.delta))
            words = ", ".join(f"{values.get(axis, 0.0) * 1e3:.2f}" for axis in AXES)
            return f"{g.name} moved ({words}) mm +- {sd * 1e3:.2f}"
        if g.kind == "frame":  # x y z (m), then a rotation vector (rad)
            moved = ", ".join(f"{v * 1e3:.2f}" for v in self.delta[:3])
            turned = ", ".join(f"{np.rad2deg(v):.3f}" for v in self.delta[3:])
            return f"{g.name}: ({moved}) mm, turned ({turned}) deg"
        if g.kind == "mounting":
            words = ", ".join(f"{np.rad2deg(v):.3f}" for v in self.delta)
            return f"{g.name}: platform frame turned ({words}) deg +- {np.rad2deg(sd):.3f}"
        if g.kind == "slip":  # one angle's zero: "swivel encoder 3 slipped by +0.573 deg"
            return f"{g.name} by {np.rad2deg(self.delta[0]):+.3f} deg +- {np.rad2deg(sd):.3f}"
        words = ", ".join(f"{label} {np.rad2deg(v):+.4f} deg" for label, v in zip(g.labels, self.delta))
        return f"{g.name} changed: {words} +- {np.rad2deg(sd):.4f}"


@dataclass(frozen=True)
class Change:
    """A change found: ``since`` (stamp, s: the start of the first rest pose of the changed
    robot), ``found_at`` (stamp, s, of the pose that raised it), ``poses`` that show it,
    the test's ``statistic`` against its ``threshold`` (chi-square), and the groups named
    (``named``); ``unexplained``: the poses show more than the named groups explain."""

    since: float
    found_at: float
    poses: int
    statistic: float
    threshold: float
    named: tuple[GroupChange, ...]
    unexplained: bool = False

    def describe(self) -> str:
        words = "; ".join(g.describe() for g in self.named) if self.named else "no single parameter group"
        if self.unexplained:
            words += "; and more (not in one small group)"
        return words


class ChangeDetector:
    """The sequential test of the module docstring. :meth:`arm` with the current geometry,
    its free parameters and their covariance; :meth:`add` each new rest pose's ``z`` and
    ``F``; a :class:`Change` comes back when one is found (the detector then disarms itself
    until it is armed again, with a geometry of the changed robot)."""

    def __init__(self, settings: ChangeSettings, convention: FrameConvention, layout: Layout = SIX_CABLES):
        self.settings = settings
        self.convention = convention
        self.n_free = len(convention.free(layout))
        self.groups: tuple[ParameterGroup, ...] = ()
        self._memory: deque = deque(maxlen=settings.memory)
        self._sigma: np.ndarray | None = None

    @property
    def armed(self) -> bool:
        return self.settings.enabled and self._sigma is not None

    def arm(self, geometry, covariance: np.ndarray, geometry_at=None) -> None:
        """Test against ``geometry`` (its free parameters' ``covariance`` (P, P));
        ``geometry_at(stamp)``: the geometry at a stamp when it changes with time (creeping
        offsets), default ``geometry`` itself. Poses already in memory are carried over to
        first order (``z -= F (theta(t_k) - theta_then)``), so a change under way when a new
        geometry is installed still adds up."""
        at = geometry_at if geometry_at is not None else (lambda _stamp: geometry)
        free = self.convention.free(geometry.layout)
        memory = deque(maxlen=self.settings.memory)
        for start, stamp, z, f, then in self._memory:
            theta = at(stamp).to_vector()[free]
            memory.append((start, stamp, z - f @ (theta - then), f, theta))
        self._memory = memory
        self._sigma = np.asarray(covariance, dtype=float)
        self.groups = parameter_groups(self.convention, geometry)
        tail = 1.0 / (self.settings.false_alarm_poses * len(self.groups) * self.settings.memory)
        self.thresholds = np.array([chi2_distribution.isf(tail, g.size) for g in self.groups])
        self._naming = np.array([chi2_distribution.isf(NAMING_P / len(self.groups), g.size) for g in self.groups])
        self._stacked = _StackedGroups(self.groups)

    def disarm(self) -> None:
        self._memory.clear()
        self._sigma = None

    def __len__(self) -> int:
        return len(self._memory)

    def add(self, start: float, stamp: float, z: np.ndarray, factor: np.ndarray, theta: np.ndarray) -> Change | None:
        """One new rest pose (its dwell's ``start`` and mid ``stamp``, s; ``z`` (R - 6,) and ``factor``
        (R - 6, P) at the geometry whose free parameters are ``theta`` (P,): the armed geometry at
        that stamp). Returns the change it reveals, or None."""
        if not self.armed:
            return None
        z, factor = np.asarray(z, dtype=float), np.asarray(factor, dtype=float)
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(factor))):
            return None  # a pose the geometry cannot explain at all is the window's business, not a change
        self._memory.append((start, stamp, z, factor, np.asarray(theta, dtype=float)))
        if len(self._memory) < self.settings.min_poses:
            return None
        ratio, statistic, group = self._test()
        if ratio <= 1.0:
            return None
        change = self._name(statistic, self.thresholds[group])
        self.disarm()
        return change

    # --- the test ------------------------------------------------------------------------
    def _arrays(self, clip: bool):
        starts = np.array([m[0] for m in self._memory])
        stamps = np.array([m[1] for m in self._memory])
        z = np.array([m[2] for m in self._memory])
        f = np.array([m[3] for m in self._memory])
        if clip:
            norm = np.linalg.norm(z, axis=1)
            z = z * np.minimum(1.0, CLIP / np.maximum(norm, 1e-300))[:, None]
        return starts, stamps, z, f

    @staticmethod
    def _suffix(f, z, weights=None):
        """Suffix sums over k >= tau, for every tau: of F_k' z_k w_k (N, P), of F_k' F_k w_k^2
        and of F_k' F_k w_k (N, P, P; the second is the geometry error's factor)."""
        w = np.ones(len(z)) if weights is None else weights
        g = np.einsum("nki,nk->ni", f, z) * w[:, None]
        ff = np.einsum("nki,nkj->nij", f, f)
        return _suffix_sums(g), _suffix_sums(ff * (w**2)[:, None, None]), _suffix_sums(ff * w[:, None, None])

    def _statistics(self, s, info, cross, basis, estimate: bool = False):
        """For every tau: T (see the module docstring) and, with ``estimate``, the change in
        ``basis`` coordinates (P, d) with its covariance."""
        sg = s @ basis
        a = basis.T @ info @ basis  # (N, d, d)
        c = basis.T @ cross  # (N, d, P)
        cov = a + c @ self._sigma @ c.transpose(0, 2, 1)
        ridge = 1e-12 * np.maximum(np.trace(cov, axis1=1, axis2=2), 1e-300)[:, None, None] * np.eye(basis.shape[1])
        cov = cov + ridge  # one pose has rank 2: keep the solve defined
        t = np.einsum("ni,ni->n", sg, np.linalg.solve(cov, sg[..., None])[..., 0])
        if not estimate:
            return t
        a_inv = np.linalg.inv(a + ridge)
        delta = (a_inv @ sg[..., None])[..., 0]
        gain = a_inv @ c
        delta_cov = a_inv + gain @ self._sigma @ gain.transpose(0, 2, 1)
        return t, delta, delta_cov

    def _test(self) -> tuple[float, float, int]:
        """The largest statistic over change points (with ``min_poses`` after them) and
        groups, as a multiple of its threshold; the statistic; the group (the first of equals;
        (0, 0, 0) when none is positive)."""
        _, _, z, f = self._arrays(clip=True)
        n = len(z)
        valid = (n - np.arange(n)) >= self.settings.min_poses
        t = self._stacked.statistics(f, z, self._sigma)[valid]  # (change points, groups)
        k = np.argmax(t, axis=0)  # each group's change point
        peak = t[k, np.arange(t.shape[1])]
        ratio = np.where(np.isnan(peak), 0.0, peak / self.thresholds)  # a group whose T is undefined: no evidence
        gi = int(np.argmax(ratio))
        if not ratio[gi] > 0.0:
            return 0.0, 0.0, 0
        return float(ratio[gi]), float(peak[gi]), gi

    # --- naming --------------------------------------------------------------------------
    def _name(self, statistic: float, threshold: float) -> Change:
        starts, stamps, z, f = self._arrays(clip=False)
        # The change point: where the evidence (unshrunk), for the group that explains it
        # best there, is largest relative to that group's threshold, over every point.
        s, info, cross = self._suffix(f, z)
        ratio = np.max(
            [self._statistics(s, info, cross, g.basis) / th for g, th in zip(self.groups, self.thresholds)], axis=0
        )
        tau = int(np.argmax(ratio))
        z, f, stamps = z[tau:], f[tau:], stamps[tau:]
        s, info, cross = s[tau : tau + 1], info[tau : tau + 1], cross[tau : tau + 1]
        single = np.array([self._statistics(s, info, cross, g.basis)[0] for g in self.groups])
        # The first name: the fewest parameters among the groups that explain nearly as much
        # as the best (an offset rather than the platform point beside it, when both fit).
        near = np.flatnonzero(single >= 0.9 * single.max())
        first = int(min(near, key=lambda k: (self.groups[k].size, -single[k])))
        chosen, total = [first], float(single[first])
        while len(chosen) < MAX_NAMED:
            gains = np.full(len(self.groups), -np.inf)
            for gi, g in enumerate(self.groups):
                if gi not in chosen:
                    basis = np.hstack([self.groups[k].basis for k in chosen] + [g.basis])
                    gains[gi] = self._statistics(s, info, cross, basis)[0] - total
            best = int(np.argmax(gains))
            # Significant, and not a crumb of a large change's linearization error.
            if not (gains[best] > self._naming[best] and gains[best] > 0.05 * total):
                break
            chosen.append(best)
            total += float(gains[best])
        unexplained = False
        if 2 * len(z) > self.n_free:  # enough poses to ask whether more changed than the named groups
            everything = self._statistics(s, info, cross, np.eye(self.n_free))[0]
            rest = self.n_free - sum(self.groups[k].size for k in chosen)
            unexplained = bool(everything - total > max(chi2_distribution.isf(NAMING_P, rest), 0.05 * total))
        named = self._estimates(chosen, s, info, cross)
        return Change(
            since=float(starts[tau]),
            found_at=float(stamps[-1]),
            poses=len(z),
            statistic=statistic,
            threshold=float(threshold),
            named=named,
            unexplained=unexplained,
        )

    def _estimates(self, chosen, s, info, cross) -> tuple[GroupChange, ...]:
        """Sizes of the named groups' changes, fitted jointly."""
        basis = np.hstack([self.groups[k].basis for k in chosen])
        t, delta, cov = (x[0] for x in self._statistics(s, info, cross, basis, estimate=True))
        std = np.sqrt(np.diag(cov))
        out, at = [], 0
        for k in chosen:
            width = self.groups[k].size
            out.append(GroupChange(self.groups[k], delta[at : at + width], std[at : at + width]))
            at += width
        return tuple(out)


def _suffix_sums(x: np.ndarray) -> np.ndarray:
    """``out[tau] = sum_{k >= tau} x[k]`` along the first axis, added in the order of
    ``np.cumsum(x[::-1], axis=0)[::-1]`` (the same numbers) but a row at a time: numpy's
    cumulative sum down the first axis of a stack of matrices walks it element by element,
    several times slower for the memory's 50 (P, P) matrices."""
    out = np.empty_like(x)
    if len(x):
        out[-1] = x[-1]
    for k in range(len(x) - 2, -1, -1):
        np.add(out[k + 1], x[k], out=out[k])
    return out


class _StackedGroups:
    """Every group's statistic T at every change point in one pass (the test runs at every
    rest pose): the groups' bases side by side, ``basis`` (P, D) with D the sum of their
    sizes, and the groups of each size with their columns in it. A group's ``A``, ``C Sigma
    C'`` and ``s`` are the diagonal blocks and the slices of the stacked ones, so the solves
    run once per group size rather than once per group."""

    def __init__(self, groups: tuple[ParameterGroup, ...]):
        self.count = len(groups)
        self.basis = np.hstack([g.basis for g in groups]) if groups else np.zeros((0, 0))
        ends = np.cumsum([g.size for g in groups], dtype=int)
        self.by_size = []  # (size, the groups' indices (G,), their columns in basis (G, size))
        for size in sorted({g.size for g in groups}):
            members = np.array([i for i, g in enumerate(groups) if g.size == size], dtype=int)
            self.by_size.append((size, members, (ends[members] - size)[:, None] + np.arange(size)))

    def statistics(self, f: np.ndarray, z: np.ndarray, sigma: np.ndarray) -> np.ndarray:
        """(N, groups) T of each group for each change point tau (the module docstring), of
        the poses' factors ``f`` (N, R - 6, P) and residuals ``z`` (N, R - 6); ``sigma`` (P,
        P) the covariance of the geometry tested against. Only the diagonal blocks of ``C
        Sigma C'`` are formed (a group's own), each from ``C Sigma``."""
        # Products pose by pose (stacked): each small enough that BLAS runs it on one thread
        # (one product over the whole stack would start BLAS's threads, costly on a busy machine).
        n = len(z)
        fb = f @ self.basis  # (N, R - 6, D)
        fb_t = fb.transpose(0, 2, 1)
        s = _suffix_sums(np.einsum("nkd,nk->nd", fb, z))  # (N, D)
        a = _suffix_sums(fb_t @ fb)  # (N, D, D)
        c = _suffix_sums(fb_t @ f)  # (N, D, P)
        c_sigma = c @ sigma
        t = np.empty((n, self.count))
        for size, members, columns in self.by_size:
            spread = np.einsum("ngip,ngjp->ngij", c_sigma[:, columns], c[:, columns])  # (N, G, d, d)
            block = a[:, columns[:, :, None], columns[:, None, :]] + spread
            trace = np.trace(block, axis1=2, axis2=3)
            block = block + 1e-12 * np.maximum(trace, 1e-300)[..., None, None] * np.eye(size)  # one pose has rank 2
            sg = s[:, columns]  # (N, G, d)
            t[:, members] = np.einsum("ngi,ngi->ng", sg, np.linalg.solve(block, sg[..., None])[..., 0])
        return t
