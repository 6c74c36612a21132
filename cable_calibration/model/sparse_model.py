"""The measurement model at many poses with its geometry Jacobian kept sparse: what
:func:`.measurement.predict` computes (encoder readings and tilts, and their Jacobians with
respect to the pose and the geometry), laid out for a solver's hot path.

Encoder i of a pose reads ``l_i / stretch_i - rho_i``, which depends on a_i, b_i, rho_i (and
the pulley radius r_i) only, and tilt k depends on gamma, bias_k and scale_k only: of a
pose's (m + 2, P) geometry Jacobian, at most 7 entries per row (8 with pulleys) can be
nonzero. :func:`model_point` computes those entries alone, :func:`jacobian_params` names
their parameters, and :class:`Sparsity` says where they go among a solver's free parameters.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

from .geometry import Geometry, Layout
from .kinematics import cable_jacobians
from .measurement import N_TILTS, tilt_jacobians


@functools.lru_cache(maxsize=16)
def jacobian_params(layout: Layout) -> np.ndarray:
    """The sparse layout (m + 2, width) of a pose's geometry Jacobian: row i names the
    parameters of the (at most 7, or 8 with pulleys) entries of measurement i that can be
    nonzero; -1: none."""
    m = layout.n_cables
    table = np.full((m + N_TILTS, 8 if layout.pulleys else 7), -1)
    for i in range(m):
        table[i, :3] = layout.base.start + 3 * i + np.arange(3)
        table[i, 3:6] = layout.platform.start + 3 * i + np.arange(3)
        table[i, 6] = layout.offsets.start + i
        if layout.pulleys:
            table[i, 7] = layout.radii.start + i
    table[m:, 0] = layout.gamma  # (tilt 1's entry is zero: kept for a uniform layout)
    table[m:, 1] = layout.bias.start + np.arange(2)
    table[m:, 2] = layout.scale.start + np.arange(2)
    table.setflags(write=False)
    return table


JACOBIAN_PARAMS = jacobian_params(Layout())  # the 6-cable robot's


class ModelPoint(NamedTuple):
    """The measurement model at N poses (what :func:`measurement.predict` computes, with the
    geometry Jacobian kept sparse): ``values`` (N, m + 2; metres, radians), ``pose``
    (N, m + 2, 6), their Jacobian with respect to the pose increments (dp, dw), and
    ``geometry`` (N, m + 2, width), the entries of their Jacobian with respect to the
    parameters :func:`jacobian_params` names (zero where it names none)."""

    values: np.ndarray
    pose: np.ndarray
    geometry: np.ndarray


def model_point(
    geometry: Geometry, position: np.ndarray, rotation: np.ndarray, inv_stretch: np.ndarray | None = None
) -> ModelPoint:
    """:func:`measurement.predict` with the geometry Jacobian in the sparse layout of
    :func:`jacobian_params` (the solver's hot path: the dense (N, m + 2, P) one is mostly
    zeros). ``inv_stretch`` (N, m): one over the cables' stretch factors (None: rigid)."""
    cab = cable_jacobians(geometry, position, rotation)
    angles, tilt_pose, tilt_gamma, tilt_scale = tilt_jacobians(
        rotation, geometry.gamma, geometry.inclinometer_bias, geometry.inclinometer_scale
    )
    m = geometry.n_cables
    n = cab.lengths.shape[0]
    values = np.empty((n, m + N_TILTS))
    pose = np.empty((n, m + N_TILTS, 6))
    jac = np.zeros((n, m + N_TILTS, 8 if geometry.has_pulleys else 7))
    if inv_stretch is None:
        values[:, :m] = cab.lengths - geometry.offsets
        pose[:, :m] = cab.pose
        jac[:, :m, :3] = cab.base  # d q_m / d a_m
        jac[:, :m, 3:6] = cab.platform  # d q_m / d b_m
        if cab.radius is not None:
            jac[:, :m, 7] = cab.radius  # d q_m / d r_m
    else:  # q_m = l_m / stretch_m - rho_m
        values[:, :m] = cab.lengths * inv_stretch - geometry.offsets
        pose[:, :m] = cab.pose * inv_stretch[..., None]
        jac[:, :m, :3] = cab.base * inv_stretch[..., None]
        jac[:, :m, 3:6] = cab.platform * inv_stretch[..., None]
        if cab.radius is not None:
            jac[:, :m, 7] = cab.radius * inv_stretch
    values[:, m:] = angles
    pose[:, m:] = tilt_pose
    jac[:, :m, 6] = -1.0  # q_m = l_m - rho_m
    jac[:, m:, 0] = tilt_gamma
    jac[:, m:, 1] = 1.0  # d reading_k / d bias_k
    jac[:, m:, 2] = tilt_scale  # d reading_k / d scale_k = alpha_k
    return ModelPoint(values, pose, jac)


class Sparsity:
    """Where the entries of :class:`ModelPoint` ``geometry`` go among the free parameters
    ``free`` (n_f of them) of ``layout``.

    ``row``, ``col``: measurement row and column (in the sparse layout) of each entry that
    is a free parameter, ``free``: its position in theta. ``u_pairs`` / ``u_target``: for
    each pair of such entries on the same row, its flat index in the per-row products
    (m + 2, width, width) and in U (n_f * n_f); pairs with the same target (gamma, in both
    tilt rows) add up."""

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


@functools.lru_cache(maxsize=8)
def sparsity(free: tuple[int, ...], layout: Layout = Layout()) -> Sparsity:
    """The :class:`Sparsity` of the free parameters ``free`` of ``layout`` (cached: a solver
    asks for the same few at every call)."""
    return Sparsity(np.array(free, dtype=int), layout)
