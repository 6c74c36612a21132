"""The joint problem of :func:`~.identification.identify`: the free geometry parameters theta
and one pose per observation, the noise-weighted residuals of every measurement (the sparse
measurement model of :mod:`~cable_calibration.model.sparse_model`), the robust cost, the
Gaussian prior on theta, and the blocks of the Gauss-Newton normal equations that
:mod:`.lm` solves through the Schur complement. Units: those of the geometry (metres,
radians) and of the measurements; residuals are in standard deviations.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ..model.geometry import Geometry
from ..model.measurement import Observations
from ..model.sparse_model import ModelPoint, model_point, sparsity
from .lm import NormalEquations, loss_function, robust_threshold, scale_for_robust_loss

if TYPE_CHECKING:  # (identification imports this module)
    from .identification import IdentificationOptions


class Evaluation(NamedTuple):
    """The joint problem at one point: ``cost`` (half the robust sum of squares, prior
    included), normalized ``residuals`` (N, R) and the ``model`` they came from (with the
    Jacobians that :meth:`JointProblem.normal_equations` reuses)."""

    cost: float
    residuals: np.ndarray
    model: ModelPoint


class JointProblem:
    """Residuals and Jacobians of the joint problem for one set of observations.
    ``threshold``: the robust loss threshold in use (standard deviations)."""

    def __init__(self, obs: Observations, start: Geometry, free: np.ndarray, options: IdentificationOptions):
        self.values = obs.values
        self.sensors = obs.sensors
        self.sigmas = obs.sigmas
        self.inv_sigmas = 1.0 / self.sigmas
        self.template = start.to_vector()
        self.start = start
        self.inv_stretch = obs.inv_stretch
        self.free = free
        self.options = options
        self.threshold = options.loss_scale
        prior = options.prior
        if prior is not None:
            sig = prior.sigma[free]
            self.prior_mask = np.isfinite(sig)
            self.prior_mean = prior.mean.to_vector()[free][self.prior_mask]
            self.prior_sigma = sig[self.prior_mask]
        else:
            self.prior_mask = np.zeros(len(free), dtype=bool)
            self.prior_mean = self.prior_sigma = np.zeros(0)
        self.prior_index = np.flatnonzero(self.prior_mask)
        self.sparsity = sparsity(tuple(free), start.layout)

    def geometry(self, theta: np.ndarray) -> Geometry:
        vec = self.template.copy()
        vec[self.free] = theta
        return self.start.with_vector(vec)

    def prior_residuals(self, theta):
        return (theta[self.prior_mask] - self.prior_mean) / self.prior_sigma

    def prior_information(self) -> np.ndarray:
        """Diagonal of the prior's information (n_f,), 0 where there is no prior."""
        info = np.zeros(len(self.free))
        info[self.prior_mask] = 1.0 / self.prior_sigma**2
        return info

    def robust_cost(self, r: np.ndarray) -> np.ndarray:
        """Per-residual robust cost rho (N, R) at the current threshold."""
        return loss_function(self.options.loss, self.threshold, r)[0]

    def evaluate(self, theta, position, rotation) -> Evaluation:
        """Residuals and cost at (theta, poses). Raises ``ValueError`` if theta is outside
        the model's domain."""
        return self.evaluation_of(theta, model_point(self.geometry(theta), position, rotation, self.inv_stretch))

    def evaluation_of(self, theta, model: ModelPoint) -> Evaluation:
        """The evaluation at theta whose measurement model ``model`` is at hand (what
        :meth:`evaluate` computes at the poses it is of, e.g. a previous fit's last)."""
        r = self.sensors.difference(model.values, self.values) / self.sigmas
        return Evaluation(self.cost(theta, r), r, model)

    def cost(self, theta, r) -> float:
        """Half the robust sum of squares of residuals ``r`` at the current threshold, prior included."""
        measurements = float(np.vdot(r, r)) if self.options.loss == "linear" else float(np.sum(self.robust_cost(r)))
        prior = self.prior_residuals(theta) if self.prior_index.size else None
        return 0.5 * (measurements + (0.0 if prior is None else float(prior @ prior)))

    def anneal(self, theta, evaluation: Evaluation) -> Evaluation:
        """Move the robust threshold to :func:`lm.robust_threshold` of the residuals of
        ``evaluation``; returns the evaluation with its cost at the new threshold (the
        residuals do not depend on it)."""
        threshold = robust_threshold(self.options.loss, self.options.loss_scale, evaluation.residuals)
        if threshold == self.threshold:
            return evaluation
        self.threshold = threshold
        return evaluation._replace(cost=self.cost(theta, evaluation.residuals))

    @property
    def annealing(self) -> bool:
        """Whether the threshold is still above ``loss_scale``: not the final problem yet."""
        return self.threshold > self.options.loss_scale

    def normal_equations(self, theta, position, rotation, evaluation: Evaluation | None = None) -> NormalEquations:
        """Blocks of J^T J and J^T r, robustly reweighted (:func:`lm.scale_for_robust_loss`).
        ``evaluation``: :meth:`evaluate` at this point, if at hand.

        U is summed from the sparse geometry Jacobian
        (:func:`~cable_calibration.model.sparse_model.jacobian_params`), row by row over the
        products of its entries, rather than as a dense (R N x n_f) product."""
        if evaluation is None:
            evaluation = self.evaluate(theta, position, rotation)
        r, model, sp = evaluation.residuals, evaluation.model, self.sparsity
        if self.options.loss == "linear":
            sw, rw = self.inv_sigmas, r
        else:
            row = scale_for_robust_loss(self.options.loss, self.threshold, r)
            sw, rw = row * self.inv_sigmas, r * row  # row scale: robust weight over sigma
        jg = model.geometry * sw[..., None]  # (N, R, width), sparse layout
        jp = model.pose * sw[..., None]  # (N, R, 6)
        n, nf = r.shape[0], sp.n_free
        per_row = jg.transpose(1, 2, 0) @ jg.transpose(1, 0, 2)  # (R, width, width): sum over poses, row by row
        u = np.bincount(sp.u_target, weights=per_row.ravel()[sp.u_pairs], minlength=nf * nf).reshape(nf, nf)
        # W and g from the Jacobian laid out over the free parameters (a parameter appears at
        # most once in a row, so the scatter assigns each entry to a place of its own).
        dense = np.zeros((n, sp.n_rows, nf))
        dense[:, sp.row, sp.free] = jg[:, sp.row, sp.col]
        jp_t = jp.transpose(0, 2, 1)
        w = (jp_t @ dense).transpose(0, 2, 1)  # (N, n_f, 6), a view of the contiguous W^T the Schur step multiplies
        g = dense.reshape(-1, nf).T @ rw.ravel()
        v = jp_t @ jp
        gp = (jp_t @ rw[..., None])[..., 0]
        if self.prior_index.size:
            idx = self.prior_index
            u[idx, idx] += 1.0 / self.prior_sigma**2
            g[idx] += self.prior_residuals(theta) / self.prior_sigma
        return NormalEquations(u, g, v, w, gp)
