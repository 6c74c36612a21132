"""Rest-pose measurements and the dense measurement model.

A rest pose is measured by every sensor of the geometry's :class:`~.sensors.SensorSet`: its
rows, one after the other (the m cables' encoder readings first, metres; then each other
sensor's, e.g. the inclinometers' tilts, radians). :class:`Observations` holds them for N
poses with their standard deviations; :func:`predict` gives what the model predicts, with its
Jacobians by the pose increments and by the packed geometry (dense: for analysis; the
solver's hot path keeps it sparse, :mod:`.sparse_model`, and this is built from it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .geometry import Geometry, Layout
from .sensors import SensorSet
from .sparse_model import ModelPoint, jacobian_params, model_point


@dataclass(frozen=True)
class Observations:
    """Rest-pose measurements with their standard deviations.

    ``values`` (N, R): each pose's readings, in the rows of ``sensors`` (the cables'
    encoder lengths first, metres; then each other sensor's, e.g. the inclinometers' tilts,
    radians). ``sigmas`` (N, R, or broadcast to it): the standard deviation of each value,
    e.g. a sensor's noise divided by the square root of the samples averaged over a dwell.
    ``stretch`` (N, m), optional: each cable's elastic stretch factor ``1 + T_i / EA_i`` at
    that pose (:mod:`.stretch`; None: rigid cables), so that the encoder reads
    ``l_i / stretch_i - rho_i``.
    """

    values: np.ndarray
    sigmas: np.ndarray
    sensors: SensorSet
    stretch: np.ndarray | None = None

    def __post_init__(self) -> None:
        values = np.array(self.values, dtype=float)
        rows, m = self.sensors.rows, self.sensors.cables.n_cables
        if values.ndim != 2 or values.shape[1] != rows:
            raise InputError(f"readings must have shape (N, {rows}) for {self.sensors.describe()}, got {values.shape}")
        n = values.shape[0]
        sigmas = np.asarray(self.sigmas, dtype=float)  # (broadcast only where it has another shape: a copy either way)
        sigmas = sigmas.copy() if sigmas.shape == (n, rows) else np.broadcast_to(sigmas, (n, rows)).copy()
        arrays = [("readings", values), ("standard deviations", sigmas)]
        stretch = None
        if self.stretch is not None:
            stretch = np.array(self.stretch, dtype=float)
            if stretch.shape != (n, m):
                raise InputError(f"stretch must have shape ({n}, {m}) to match the readings, got {stretch.shape}")
            arrays.append(("stretch", stretch))
        for name, arr in arrays:  # (the arrays' own methods: numpy's wrappers cost more than one pose's check)
            if not np.isfinite(arr).all():
                bad = np.flatnonzero(~np.all(np.isfinite(arr.reshape(n, -1)), axis=1))
                raise InputError(f"{name} hold NaN or infinite values (poses {bad[:10].tolist()})")
        if (sigmas <= 0).any():
            raise InputError("standard deviations must be positive")
        if stretch is not None and (stretch < 1.0).any():
            raise InputError("stretch factors 1 + T/EA must be >= 1 (a cable does not push)")
        for sensor, part in zip(self.sensors.all, self.sensors.row_slices):
            sensor.check_readings(values[:, part])
        for name, arr in (("values", values), ("sigmas", sigmas), ("stretch", stretch)):
            if arr is not None:
                arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def inv_stretch(self) -> np.ndarray | None:
        """(N, m) the reciprocals of the stretch factors (what the model scales the cables'
        lengths by), or None for rigid cables."""
        return None if self.stretch is None else 1.0 / self.stretch

    @classmethod
    def from_parts(cls, sensors: SensorSet, parts, stretch: np.ndarray | None = None) -> "Observations":
        """From one (values (N, rows), sigmas, broadcast to the values) pair per sensor of
        ``sensors``, in their order."""
        parts = list(parts)
        if len(parts) != len(sensors.all):
            raise InputError(f"{len(sensors.all)} sensors' readings expected ({sensors.describe()}), got {len(parts)}")
        values, sigmas = [], []
        for sensor, (v, s) in zip(sensors.all, parts):
            v = np.array(v, dtype=float)
            if v.ndim != 2 or v.shape[1] != sensor.rows or (values and len(v) != len(values[0])):
                n = f"{len(values[0])}" if values else "N"
                raise InputError(f"the {sensor.kind}' readings must have shape ({n}, {sensor.rows}), got {v.shape}")
            values.append(v)
            sigmas.append(np.broadcast_to(np.asarray(s, dtype=float), v.shape))
        return cls(np.concatenate(values, axis=1), np.concatenate(sigmas, axis=1), sensors, stretch)

    def __len__(self) -> int:
        return self.values.shape[0]

    @property
    def n_cables(self) -> int:
        return self.sensors.cables.n_cables

    @property
    def readings(self) -> np.ndarray:
        """(N, m): the encoder readings, metres."""
        return self.values[:, : self.n_cables]

    @property
    def sigma_readings(self) -> np.ndarray:
        return self.sigmas[:, : self.n_cables]

    def of(self, kind: str) -> tuple[np.ndarray, np.ndarray]:
        """The values and sigmas (N, rows) of the sensor of ``kind``; InputError without one."""
        rows = self.sensors.rows_of(kind)
        if rows is None:
            raise InputError(f"these observations have no {kind} ({self.sensors.describe()})")
        return self.values[:, rows], self.sigmas[:, rows]

    def subset(self, index) -> "Observations":
        stretch = None if self.stretch is None else self.stretch[index]
        return Observations(self.values[index], self.sigmas[index], self.sensors, stretch)

    def with_values(self, values: np.ndarray) -> "Observations":
        """The same poses with other readings (N, R) (corrected, scrambled ...)."""
        return Observations(values, self.sigmas, self.sensors, self.stretch)

    def with_sigmas(self, sigmas: np.ndarray) -> "Observations":
        """The same readings with other standard deviations (N, R)."""
        return Observations(self.values, sigmas, self.sensors, self.stretch)

    def rescaled(self, row_factors) -> "Observations":
        """The same measurements with their sigmas multiplied by ``row_factors`` (R,) (or
        one factor for every row)."""
        return Observations(self.values, self.sigmas * row_factors, self.sensors, self.stretch)


@dataclass(frozen=True)
class Prediction:
    """Predicted measurements (N, R) and their Jacobians: ``pose`` (N, R, 6) with respect to
    the pose increments, ``geometry`` (N, R, P) with respect to the packed geometry (its
    :attr:`Geometry.layout`; P = 47 for the paper's robot)."""

    values: np.ndarray
    pose: np.ndarray
    geometry: np.ndarray


def predict(
    geometry: Geometry, position: np.ndarray, rotation: np.ndarray, stretch: np.ndarray | None = None
) -> Prediction:
    """What the geometry's sensors read at these poses, with Jacobians (the sparse model of
    :func:`~.sparse_model.model_point`, its geometry Jacobian laid out densely); ``stretch``
    (N, m): the cables' stretch factors (None: rigid)."""
    return dense_prediction(model_at(geometry, position, rotation, stretch), geometry.layout)


def model_at(geometry: Geometry, position: np.ndarray, rotation: np.ndarray, stretch: np.ndarray | None = None):
    """The sparse measurement model (:func:`~.sparse_model.model_point`) at these poses, the
    cables stretched by ``stretch`` (N, m) (None: rigid)."""
    return model_point(geometry, position, rotation, None if stretch is None else 1.0 / np.asarray(stretch, float))


def dense_prediction(model: ModelPoint, layout: Layout) -> Prediction:
    """The :class:`Prediction` of a sparse model point (:func:`~.sparse_model.model_point`)
    of a geometry of ``layout``: its geometry Jacobian laid out densely."""
    table = jacobian_params(layout)
    rows, cols = np.nonzero(table >= 0)
    n = model.values.shape[0]
    dense = np.zeros((n, table.shape[0], layout.n_params))
    dense[:, rows, table[rows, cols]] = model.geometry[:, rows, cols]
    return Prediction(values=model.values, pose=model.pose, geometry=dense)
