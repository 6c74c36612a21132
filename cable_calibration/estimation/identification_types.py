"""The types :func:`.identification.identify` takes and gives: the Gaussian :class:`Prior` on the
geometry, the :class:`IdentificationOptions` (loss, stop tests, iteration budget) and the
:class:`IdentificationResult` (the geometry found, its standard deviations, the poses, the
fit's figures). Re-exported by :mod:`.identification`, where they are imported from.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..model.geometry import Geometry
from ..model.sparse_model import ModelPoint
from ..setting import setting
from .lm import INITIAL_DAMPING, LOSSES, Status


@dataclass(frozen=True)
class Prior:
    """Gaussian prior on the geometry: ``mean`` and per-parameter ``sigma`` (one per entry of
    the mean's vector, 47 for the 6-cable robot, in the units
    of :data:`geometry.PARAM_NAMES`: metres, radians, the scale factors dimensionless;
    ``inf`` for no prior on that parameter)."""

    mean: Geometry
    sigma: np.ndarray

    def __post_init__(self) -> None:
        sigma = np.broadcast_to(np.asarray(self.sigma, dtype=float), (self.mean.layout.n_params,)).copy()
        if np.any(np.isnan(sigma)) or np.any(sigma <= 0):
            raise InputError("prior standard deviations must be positive (inf for none)")
        object.__setattr__(self, "sigma", sigma)


@dataclass(frozen=True)
class IdentificationOptions:
    """Settings of :func:`~.identification.identify`.

    ``loss``: 'linear' (plain least squares), 'huber' or 'cauchy', on residuals normalized by
    their standard deviations, with threshold ``loss_scale`` (in standard deviations).
    ``ftol``: stop when an accepted step lowers the cost by less than this fraction (or,
    once a step failed to lower it, when even the Gauss-Newton step promises less).
    ``gtol``: stop when no column of the Jacobian has a cosine with the residuals above this.
    ``xtol_sigma``: stop when a step moves no parameter by more than this many of its
    standard deviations (further iterations could not change the estimate materially).
    ``max_chi2_dof``: a converged fit whose chi-square per degree of freedom exceeds this is
    reported as ``POOR_FIT``. ``singular_condition``: the reduced normal matrix (prior
    included) is judged singular above this condition number of the column-scaled
    Jacobian, and the result ``NOT_IDENTIFIABLE`` (a numerical limit, unlike the on-line
    loop's ``acceptance.max_condition``, which judges the data alone).
    """

    max_iterations: int = setting(100, "", "Levenberg-Marquardt iteration budget.", low=1)
    ftol: float = 1e-10
    gtol: float = 1e-10
    xtol_sigma: float = 1e-4
    loss: str = setting("cauchy", "", "Residual loss: linear, huber or cauchy.", choices=LOSSES)
    loss_scale: float = setting(3.0, "sigma", "Robust loss threshold, in standard deviations.", low=0.0, low_open=True)
    max_chi2_dof: float = setting(
        10.0, "", "A fit above this chi-square per degree of freedom is a poor fit.", low=0.0, low_open=True
    )
    singular_condition: float = 1e6
    prior: Prior | None = None

    def __post_init__(self) -> None:
        if self.loss not in LOSSES:
            raise InputError(f"loss must be one of {LOSSES}, got {self.loss!r}")
        if self.max_iterations < 1 or self.loss_scale <= 0:
            raise InputError("max_iterations must be >= 1 and loss_scale > 0")


@dataclass(frozen=True)
class IdentificationResult:
    """What :func:`~.identification.identify` found. Arrays over the parameters follow the geometry's layout
    (:attr:`~cable_calibration.model.geometry.Layout.names`; 47 for the paper's six cables).

    ``std``: standard deviations (metres, radians; 0 for fixed parameters, inf when not
    identifiable). ``free_indices``: the parameters estimated (the others kept the start's
    values). ``cost``: half the sum of squared normalized residuals (the robust cost if
    a robust loss was used, prior included). ``dof``: degrees of freedom of the chi-square.
    ``residuals``: (N, R) normalized measurement residuals (predicted minus measured, over
    sigma; R the rows of the observations' sensors, m + 2 with two inclinometers);
    ``measured_residuals`` (N, R) the same in the readings' units (:meth:`residuals_of` a
    sensor's, :attr:`cable_residuals` the cables', metres). ``position`` (N, 3, metres) and
    ``rotation`` (N, 3, 3): the poses found, B in A. ``condition_number``: of the
    column-scaled identification Jacobian (the square root of that of the reduced normal
    matrix scaled to unit diagonal), as :func:`observability.indices` reports it.
    ``model``: the sparse measurement model at ``geometry`` and the poses found (values and
    Jacobians, :func:`~cable_calibration.model.sparse_model.model_point` with the fitted
    observations' stretch), the fit's last evaluation: what evaluates the fit again (its
    noise scales, a warm-started refit) reuses it rather than computing it once more.
    ``damping``: the Levenberg-Marquardt damping the iteration ended with (relative to the
    diagonal of J^T J), where a refit from this solution starts (``identify(damping0=)``, at
    most the cold start's).
    """

    geometry: Geometry
    std: np.ndarray
    free_indices: np.ndarray
    cost: float
    chi2_dof: float
    dof: float
    residuals: np.ndarray
    measured_residuals: np.ndarray
    position: np.ndarray
    rotation: np.ndarray
    iterations: int
    status: Status
    message: str
    condition_number: float
    model: ModelPoint | None = field(default=None, repr=False, compare=False)
    damping: float = INITIAL_DAMPING

    @property
    def success(self) -> bool:
        return self.status is Status.CONVERGED

    @property
    def n_poses(self) -> int:
        return self.residuals.shape[0]

    @property
    def cable_residuals(self) -> np.ndarray:
        """(N, m) the cables' residuals, metres."""
        return self.measured_residuals[:, : self.geometry.n_cables]

    def residuals_of(self, kind: str) -> np.ndarray:
        """(N, rows) the residuals of the geometry's sensor of ``kind``, in its readings' units."""
        rows = self.geometry.sensors.rows_of(kind)
        if rows is None:
            raise InputError(f"the fit has no {kind} ({self.geometry.sensors.describe()})")
        return self.measured_residuals[:, rows]
