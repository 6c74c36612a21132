"""The sensors a robot is configured with: the cables, then the other kinds in the order of
the table (:data:`~.table.KINDS`), and what the engine reads off the set as a whole: the
measurement rows of a rest pose (each sensor's, one after the other), the noise groups, the
streams a rest pose averages, the free gauge directions.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from ...errors import GeometryError
from .cables import Cables
from .contract import GAUGE_DIRECTIONS, NoiseGroup, Sensor, Stream


def _index(rows: np.ndarray) -> slice | np.ndarray:
    """Rows as a slice where they run on (a view, and the sums over them in the order they
    always had), else as an index array."""
    if len(rows) and np.array_equal(rows, np.arange(rows[0], rows[0] + len(rows))):
        return slice(int(rows[0]), int(rows[0]) + len(rows))
    return rows


@dataclass(frozen=True)
class SensorSet:
    """``cables`` and the ``others`` (configured sensors of other kinds, in the table's
    order, at most one of each kind). Hashable: the sensors are frozen dataclasses."""

    cables: Cables
    others: tuple[Sensor, ...] = ()

    def __post_init__(self) -> None:
        kinds = [s.kind for s in self.others]
        if Cables.kind in kinds or len(set(kinds)) != len(kinds):
            raise GeometryError(f"a sensor set holds the cables and at most one sensor of each other kind, got {kinds}")
        why = next((w for w in (s.mismatch(self.cables) for s in self.others) if w), None)
        if why is not None:
            raise GeometryError(why)

    @cached_property
    def all(self) -> tuple[Sensor, ...]:
        """Every sensor, the cables first."""
        return (self.cables, *self.others)

    @cached_property
    def structure(self) -> tuple:
        """What the packed vector and the model depend on: each sensor's kind and structure."""
        return tuple((s.kind, s.structure()) for s in self.all)

    @cached_property
    def readings_structure(self) -> tuple:
        """What the rows of a rest pose depend on: the number of cables and the other sensors'
        structure (not whether the cables run over pulleys)."""
        return (self.cables.n_cables, *self.structure[1:])

    def get(self, kind: str) -> Sensor | None:
        return next((s for s in self.all if s.kind == kind), None)

    def with_cables(self, n_cables: int, pulleys: bool) -> "SensorSet":
        """This set with the cables' structure replaced (their settings kept)."""
        if self.cables.structure() == (n_cables, pulleys):
            return self
        return replace(self, cables=replace(self.cables, n_cables=n_cables, pulleys=pulleys))

    # --- the rows of a rest pose ---------------------------------------------------------
    @cached_property
    def row_slices(self) -> tuple[slice, ...]:
        """Each sensor's rows among a rest pose's measurements, in :attr:`all` order."""
        out, at = [], 0
        for s in self.all:
            out.append(slice(at, at + s.rows))
            at += s.rows
        return tuple(out)

    @property
    def rows(self) -> int:
        """Measurements per rest pose."""
        return self.row_slices[-1].stop

    def rows_of(self, kind: str) -> slice | None:
        """The rows of the sensor of ``kind`` (None if the set has none)."""
        return next((r for s, r in zip(self.all, self.row_slices) if s.kind == kind), None)

    @cached_property
    def row_labels(self) -> tuple[str, ...]:
        return tuple(label for s in self.all for label in s.row_labels())

    @cached_property
    def noise_groups(self) -> tuple[tuple[NoiseGroup, slice | np.ndarray], ...]:
        """Every noise group with its rows among a rest pose's measurements."""
        return tuple(
            (g, _index(rows.start + np.array(g.rows, dtype=int)))
            for s, rows in zip(self.all, self.row_slices)
            for g in s.noise_groups()
        )

    @cached_property
    def sample_sigmas(self) -> np.ndarray:
        """(rows,) one sample's configured standard deviation of each measurement row (the
        sensors' ``noise.*`` settings; a dwell mean of n samples: divide by sqrt(n))."""
        out = np.empty(self.rows)
        for group, rows in self.noise_groups:
            out[rows] = group.configured
        return out

    @cached_property
    def group_of_row(self) -> np.ndarray:
        """(rows,) the noise group of each measurement row."""
        out = np.empty(self.rows, dtype=int)
        for k, (_, rows) in enumerate(self.noise_groups):
            out[rows] = k
        return out

    def row_factors(self, group_factors) -> np.ndarray:
        """(rows,) each row's factor of the per-group ``group_factors`` (groups,)."""
        return np.asarray(group_factors, dtype=float)[self.group_of_row]

    @property
    def net_equations(self) -> int:
        """What a rest pose tells of the geometry once its 6 pose unknowns are spent."""
        return self.rows - 6

    @cached_property
    def not_plain(self) -> tuple[tuple[Sensor, slice], ...]:
        """The sensors whose readings are not compared by their plain difference, with their rows."""
        return tuple((s, rows) for s, rows in zip(self.all, self.row_slices) if not s.plain_difference)

    def difference(self, model: np.ndarray, measured: np.ndarray) -> np.ndarray:
        """Residuals ``model - measured`` (..., rows), each sensor's rows as it compares them
        (:meth:`~.contract.Sensor.difference`: angles wrapped, rotations as turns): the one way
        readings are compared."""
        out = model - measured
        for sensor, rows in self.not_plain:
            out[..., rows] = sensor.difference(model[..., rows], measured[..., rows])
        return out

    # --- dwells and messages --------------------------------------------------------------
    @cached_property
    def streams(self) -> tuple[tuple[Stream, slice | np.ndarray], ...]:
        """Every stream a rest pose averages besides the cable lengths, with the rows it fills."""
        return tuple(
            (st, _index(rows.start + np.array(st.rows, dtype=int)))
            for s, rows in zip(self.all, self.row_slices)
            for st in s.streams()
        )

    # --- gauge ----------------------------------------------------------------------------
    @cached_property
    def free_gauge(self) -> tuple[str, ...]:
        """The gauge directions no sensor pins, in :data:`GAUGE_DIRECTIONS` order."""
        fixed = frozenset().union(*(s.fixes() for s in self.all))
        return tuple(d for d in GAUGE_DIRECTIONS if d not in fixed)

    def describe(self) -> str:
        """The set in words: "8 cables over pulleys, inclinometers 1 and 2"."""
        cables = f"{self.cables.n_cables} cables" + (" over pulleys" if self.cables.pulleys else "")
        others = [", ".join(s.row_labels()) for s in self.others]
        return ", ".join([cables, *others]) if others else f"{cables} alone"
