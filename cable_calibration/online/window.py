"""The rolling window of rest poses used for identification.

At most ``size`` poses, kept well conditioned: while there is room every new pose enters;
once full, a new pose enters only if exchanging it for some member raises the window's
D-optimal index (the log-determinant of the reduced information), and the member whose
removal costs least leaves. Poses older than ``max_age`` seconds (stamp time) age out, so
the window follows a robot that changes. A pose whose dwell overlaps a member's in stamp
time (a bag played in a loop) is refused: it is the same data again, not new information. (A
simulation restarted from time zero therefore needs ``~/reset``.)

The window also knows which poses the geometry in use was fitted on (:meth:`PoseWindow.mark_fitted`)
and keeps the count of its members that were not (:attr:`PoseWindow.unseen`) up to date as
members enter and leave, so that the loop's schedule asks it in O(1) on every sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.measurement import Observations
from ..model.sensors import SensorSet, default_sensors
from ..estimation.observability import ObservabilityIndices, indices
from ..setting import setting
from .rest_poses import RestPose, observations_of


@dataclass(frozen=True)
class WindowSettings:
    """How many rest poses the window holds, how many an identification needs, and how long
    (seconds of stamp time) a pose stays."""

    size: int = setting(100, "", "Most rest poses kept for identification.", low=2)
    min_poses: int = setting(
        30, "", "Fewest poses in the window before an identification runs (2 .. window.size).", low=2
    )
    max_age_s: float = setting(
        604800.0, "s", "Poses older than this (stamp time) leave the window.", low=0.0, low_open=True
    )


@dataclass
class WindowEntry:
    """A rest pose with its latest pose estimate (p (3,), R (3, 3)) and information factor
    (R - 6, P) at the geometry that estimate came from. ``solve_model``: what the pose solve
    that found it evaluated there, for a later solve started from it
    (:class:`~.pose_entry.SolveModel`; None if not kept)."""

    pose: RestPose
    position: np.ndarray
    rotation: np.ndarray
    factor: np.ndarray
    solve_model: object | None = None


class PoseWindow:
    """The window (see the module docstring). ``size``: most members; ``max_age``: seconds
    of stamp time a pose stays; ``ridge``: relative regularisation of the information
    matrix in the D-optimal index (keeps it defined before the window determines every
    parameter). ``sensors``: what its poses were averaged for (default: six cables and two
    inclinometers)."""

    def __init__(self, size: int, max_age: float, ridge: float = 1e-9, sensors: SensorSet | None = None):
        if size < 1:
            raise ValueError(f"window size must be >= 1, got {size}")
        self.sensors = default_sensors() if sensors is None else sensors
        self.size = size
        self.max_age = max_age
        self.ridge = ridge
        self._fitted: frozenset[tuple[float, float]] = frozenset()
        self.clear()

    def __len__(self) -> int:
        return len(self.entries)

    @property
    def fitted(self) -> frozenset[tuple[float, float]]:
        """The keys (:attr:`~.rest_poses.RestPose.key`) of the poses the geometry in use was
        fitted on (members or not)."""
        return self._fitted

    @property
    def unseen(self) -> int:
        """How many members the geometry in use was not fitted on (kept up to date: O(1))."""
        return self._unseen

    def is_unseen(self, entry: WindowEntry) -> bool:
        return entry.pose.key not in self._fitted

    def mark_fitted(self, keys) -> None:
        """The geometry in use was fitted on the poses of ``keys`` (an iterable of pose keys)."""
        self._fitted = frozenset(keys)
        self._unseen = sum(self.is_unseen(e) for e in self.entries)

    def retain(self, keep) -> int:
        """Keep the members for which ``keep(entry)`` is true, in their order; returns how
        many left."""
        return self._keep(np.array([bool(keep(e)) for e in self.entries], dtype=bool))

    def _keep(self, kept: np.ndarray) -> int:
        """Keep the members where ``kept`` (N,) is true; returns how many left."""
        left = len(self.entries) - int(np.count_nonzero(kept))
        if left:
            self.entries = [e for e, k in zip(self.entries, kept.tolist()) if k]
            self._spans = self._spans[kept]
            self._readings = self._readings[kept]
            self._unseen = sum(self.is_unseen(e) for e in self.entries)
        return left

    def clear(self) -> None:
        """No members (what the geometry in use was fitted on is kept)."""
        self.entries: list[WindowEntry] = []  # change it only through the methods (they keep the count)
        self._spans = np.zeros((0, 2))  # (N, 2) each member's dwell start and end (s), kept with the entries
        self._readings = np.zeros((0, 0))  # (N, m) each member's encoder readings (m), kept with the entries
        self._unseen = 0  # members whose key is not in _fitted
        # The members' factors stacked, their information and its log-determinant, as the last
        # exchange test found them (None: to be made). Kept while the same factor objects are the
        # members' (a refit replaces a member's factor, never writes into it).
        self._stacked: tuple[list[np.ndarray], np.ndarray, np.ndarray, float] | None = None

    def age_out(self, now: float) -> int:
        """Drop poses whose dwell ended more than ``max_age`` seconds before ``now``."""
        return self._keep(now - self._spans[:, 1] <= self.max_age)

    def _information(self, members: np.ndarray) -> np.ndarray:
        """The members' information ``sum F'F`` (P, P) of their factors ``members`` (N, R - 6,
        P), with the ridge."""
        info = np.einsum("nki,nkj->ij", members, members)  # (not one BLAS product: its threads cost more here)
        return info + np.eye(info.shape[0]) * self.ridge * max(np.trace(info) / info.shape[0], 1e-300)

    def _members(self) -> tuple[np.ndarray, np.ndarray, float]:
        """The members' factors stacked (N, R - 6, P), their information (P, P, with the ridge)
        and its log-determinant: made anew only when a member or a member's factor changed
        since the last exchange test (most offers to a full window are refused: the members
        stay)."""
        factors = [e.factor for e in self.entries]
        kept = self._stacked
        if kept is None or len(kept[0]) != len(factors) or any(a is not b for a, b in zip(kept[0], factors)):
            members = np.array(factors)
            info = self._information(members)
            kept = self._stacked = (factors, members, info, float(np.linalg.slogdet(info)[1]))
        return kept[1:]

    def nearest(self, pose: RestPose) -> WindowEntry | None:
        """The member whose encoder readings are closest to ``pose``'s (None: no members). A
        member's readings never change (a refit gives it new stretch factors, not readings),
        so they are kept stacked as members enter and leave."""
        if not self.entries:
            return None
        # Squared distances, all members at once (the square root changes no order; a tie goes
        # to the first member, as it did pose by pose).
        apart = self._readings - pose.readings
        return self.entries[int(np.argmin(np.einsum("ij,ij->i", apart, apart)))]

    def is_duplicate(self, pose: RestPose) -> bool:
        """A pose whose dwell overlaps a member's in time is the same data again (a bag played
        in a loop, a replayed stream): the robot cannot rest in two places at once."""
        starts, ends = self._spans[:, 0], self._spans[:, 1]
        return bool((np.maximum(starts, pose.start) < np.minimum(ends, pose.end)).any())

    def offer(self, entry: WindowEntry) -> tuple[bool, str]:
        """Offer a new pose; returns whether it entered and why (or why not)."""
        if self.is_duplicate(entry.pose):
            return False, "duplicate"
        span = np.array([[entry.pose.start, entry.pose.end]])
        if len(self.entries) < self.size:
            readings = entry.pose.readings[None]
            self._readings = np.concatenate((self._readings, readings)) if self.entries else readings.copy()
            self.entries.append(entry)
            self._spans = np.concatenate((self._spans, span))
            self._unseen += self.is_unseen(entry)
            return True, "added"
        members, info, logdet = self._members()  # (N, R - 6, P), (P, P)
        with_new = info + entry.factor.T @ entry.factor
        inv = np.linalg.inv(with_new)
        # det(S + Fc'Fc - Fm'Fm) = det(S + Fc'Fc) det(I - Fm (S + Fc'Fc)^-1 Fm') (determinant lemma)
        # (member by member, stacked: products small enough for BLAS to run on one thread)
        m = np.eye(members.shape[1]) - (members @ inv) @ members.transpose(0, 2, 1)
        sign, logdet_drop = np.linalg.slogdet(m)
        logdet_drop = np.where(sign > 0, logdet_drop, -np.inf)
        best = int(np.argmax(logdet_drop))
        gain = np.linalg.slogdet(with_new)[1] + logdet_drop[best] - logdet
        if gain <= 0:
            return False, "no_gain"
        self._unseen += self.is_unseen(entry) - self.is_unseen(self.entries[best])
        self.entries[best] = entry
        self._spans[best] = span[0]
        self._readings[best] = entry.pose.readings
        return True, "exchanged"

    def observations(self) -> Observations:
        return observations_of([e.pose for e in self.entries], self.sensors)

    def indices(self) -> ObservabilityIndices | None:
        if not self.entries:
            return None
        return indices(np.array([e.factor for e in self.entries]))
