"""Text reports of geometries and results, for terminals and logs (the core never prints:
these functions return strings)."""

from __future__ import annotations

import numpy as np

from ..sim.accuracy import PoseAccuracy
from ..model.geometry import Geometry
from ..estimation.identification import IdentificationResult

UNITS_NOTE = "mm; gamma, bias in deg; scale x 1000"  # how the entries are shown (each block's ``shown``)


def geometry_table(
    before: Geometry, after: Geometry, std: np.ndarray | None = None, truth: Geometry | None = None
) -> str:
    """One line per parameter: before, after (+- std), and the truth and error if known.
    Each entry as its block shows it (:attr:`~..model.geometry.Layout.shown`): lengths in
    millimetres, gamma and the inclinometer biases in degrees, the inclinometer scale factors
    in thousandths (1000 = no scale error)."""
    b, a = before.to_vector(), after.to_vector()
    t = truth.to_vector() if truth is not None else None
    head = f"{'param':>7} {'before':>10} {'after':>10} {'+-std':>8}"
    if t is not None:
        head += f" {'truth':>10} {'error':>8} {'err/std':>7}"
    lines = [head + f"   ({UNITS_NOTE})"]
    for i, (name, (k, _)) in enumerate(zip(after.layout.names, after.layout.shown)):
        s = std[i] * k if std is not None else np.nan
        line = f"{name:>7} {b[i] * k:10.3f} {a[i] * k:10.3f} "
        line += f"{s:8.3f}" if std is not None and std[i] > 0 else f"{'fixed':>8}"
        if t is not None:
            err = (a[i] - t[i]) * k
            ratio = f"{err / s:7.2f}" if std is not None and std[i] > 0 else f"{'':>7}"
            line += f" {t[i] * k:10.3f} {err:8.3f} {ratio}"
        lines.append(line)
    return "\n".join(lines)


def result_summary(result: IdentificationResult) -> str:
    sensors = result.geometry.sensors
    rms = [
        f"{s.rms_name} {np.sqrt(np.mean(result.measured_residuals[:, rows] ** 2)) * s.reading_shown[0]:.3g} "
        f"{s.reading_shown[1]}"
        for s, rows in zip(sensors.all, sensors.row_slices)
    ]
    return (
        f"status {result.status.value} ({result.message}); {result.iterations} iterations, {result.n_poses} poses; "
        f"chi2/dof {result.chi2_dof:.3f} (dof {result.dof}); residual RMS {', '.join(rms)}; "
        f"condition {result.condition_number:.3g}"
    )


def accuracy_line(label: str, acc: PoseAccuracy) -> str:
    return (
        f"{label:<12} position RMS {acc.position_rms * 1e3:8.3f} mm (max {acc.position_max * 1e3:8.3f}), "
        f"orientation RMS {np.rad2deg(acc.orientation_rms):7.4f} deg (max {np.rad2deg(acc.orientation_max):7.4f})"
        + (f", {acc.failed} poses unsolved" if acc.failed else "")
    )
