"""The measurement model at many poses with its geometry Jacobian kept sparse: every
configured sensor's readings and their Jacobians with respect to the pose and the geometry,
stacked row after row and laid out for a solver's hot path.

Each sensor's reading depends on a few parameters only (encoder i on a_i, b_i, rho_i and the
pulley radius r_i; inclinometer k on gamma, bias_k and scale_k): of a pose's (R, P) geometry
Jacobian, at most ``width`` entries per row can be nonzero (7 for point-anchor cables, 8 with
pulleys). :func:`model_point` computes those entries alone (each sensor writes its own rows:
:meth:`~.sensors.Sensor.evaluate`), :func:`jacobian_params` names their parameters, and
:class:`Sparsity` says where they go among a solver's free parameters.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from .sensors import PosesAt

if TYPE_CHECKING:
    from .geometry import Geometry, Layout


@functools.lru_cache(maxsize=32)
def jacobian_params(layout: Layout) -> np.ndarray:
    """The sparse layout (R, width) of a pose's geometry Jacobian: row r names the parameters
    of the entries of measurement r that can be nonzero (each sensor's
    :meth:`~.sensors.Sensor.jacobian_table`, padded to the widest); -1: none."""
    tables = [s.jacobian_table(layout) for s in layout.sensors.all]
    width = max(t.shape[1] for t in tables)
    table = np.full((sum(len(t) for t in tables), width), -1)
    at = 0
    for t in tables:
        table[at : at + len(t), : t.shape[1]] = t
        at += len(t)
    table.setflags(write=False)
    return table


class ModelPoint(NamedTuple):
    """The measurement model at N poses (what :func:`measurement.predict` computes, with the
    geometry Jacobian kept sparse): ``values`` (N, R; metres, radians), ``pose``
    (N, R, 6), their Jacobian with respect to the pose increments (dp, dw), and
    ``geometry`` (N, R, width), the entries of their Jacobian with respect to the
    parameters :func:`jacobian_params` names (zero where it names none; None for the
    pose-only model a pose solve asks for)."""

    values: np.ndarray
    pose: np.ndarray
    geometry: np.ndarray | None


def model_point(
    geometry: Geometry,
    position: np.ndarray,
    rotation: np.ndarray,
    inv_stretch: np.ndarray | None = None,
    *,
    geometry_jacobian: bool = True,
) -> ModelPoint:
    """Every sensor's readings at these poses with their Jacobians, the geometry's in the
    sparse layout of :func:`jacobian_params` (the solver's hot path: the dense (N, R, P) one
    is mostly zeros). ``inv_stretch`` (N, m): one over the cables' stretch factors (None:
    rigid). Without ``geometry_jacobian`` the pose-only model of a pose solve: the values and
    pose Jacobian by exactly the same arithmetic, ``geometry`` None (not formed)."""
    sensors = geometry.sensors
    n = len(position)
    values = np.empty((n, sensors.rows))
    pose = np.empty((n, sensors.rows, 6))
    jac = np.zeros((n, sensors.rows, jacobian_params(geometry.layout).shape[1])) if geometry_jacobian else None
    poses = PosesAt(position, rotation, inv_stretch)
    for sensor, rows, mine in _each_sensor(geometry):
        sensor.evaluate(geometry, mine, poses, values[:, rows], pose[:, rows], None if jac is None else jac[:, rows])
    return ModelPoint(values, pose, jac)


_NO_VALUES = np.zeros(0)  # the cables' own parameter values: none
_NO_VALUES.setflags(write=False)


def _each_sensor(geometry: Geometry):
    """Each sensor of ``geometry`` with its rows and its own parameters' values."""
    sensors = geometry.sensors
    own = (_NO_VALUES, *geometry.sensor_values)  # the cables' parameters are the geometry's fields
    return zip(sensors.all, sensors.row_slices, own)


def with_geometry_jacobian(
    geometry: Geometry,
    model: ModelPoint,
    position: np.ndarray,
    rotation: np.ndarray,
    inv_stretch: np.ndarray | None = None,
) -> ModelPoint:
    """The pose-only ``model`` (a pose solve's, at these poses and ``inv_stretch``) with its
    geometry Jacobian added: each sensor's entries alone (:meth:`~.sensors.Sensor.evaluate_geometry`),
    the same bits as :func:`model_point` gives, the readings and pose Jacobian not formed again."""
    sensors = geometry.sensors
    jac = np.zeros((len(position), sensors.rows, jacobian_params(geometry.layout).shape[1]))
    poses = PosesAt(position, rotation, inv_stretch)
    for sensor, rows, mine in _each_sensor(geometry):
        sensor.evaluate_geometry(geometry, mine, poses, model.pose[:, rows], jac[:, rows])
    return ModelPoint(model.values, model.pose, jac)


class Sparsity:
    """Where the entries of :class:`ModelPoint` ``geometry`` go among the free parameters
    ``free`` (n_f of them) of ``layout``.

    ``row``, ``col``: measurement row and column (in the sparse layout) of each entry that
    is a free parameter, ``free``: its position in theta. ``u_pairs`` / ``u_target``: for
    each pair of such entries on the same row, its flat index in the per-row products
    (R, width, width) and in U (n_f * n_f); pairs with the same target (gamma, in both
    tilt rows) add up. ``flat_entry`` / ``flat_target``: each entry's flat index in a pose's
    sparse Jacobian (R * width) and in its Jacobian over the free parameters (R * n_f)."""

    def __init__(self, free: np.ndarray, layout: Layout):
        nf = len(free)
        table = jacobian_params(layout)
        rows, width = table.shape
        position = np.full(layout.n_params + 1, -1)
        position[free] = np.arange(nf)
        where = position[table]  # -1 for no parameter (index -1 reads the sentinel)
        self.row, self.col = np.nonzero(where >= 0)
        self.free = where[self.row, self.col]
        pairs = [(m, i, j) for m in range(rows) for i in self.col[self.row == m] for j in self.col[self.row == m]]
        m, i, j = (np.array(a, dtype=int) for a in zip(*pairs)) if pairs else (np.zeros(0, int),) * 3
        self.u_pairs = (m * width + i) * width + j
        self.u_target = where[m, i] * nf + where[m, j]
        self.n_free = nf
        self.n_rows = rows
        self.flat_entry = self.row * width + self.col
        self.flat_target = self.row * nf + self.free


@functools.lru_cache(maxsize=8)
def sparsity(free: tuple[int, ...], layout: Layout) -> Sparsity:
    """The :class:`Sparsity` of the free parameters ``free`` of ``layout`` (cached: a solver
    asks for the same few at every call)."""
    return Sparsity(np.array(free, dtype=int), layout)
