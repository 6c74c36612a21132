"""Plots a person would rather look at than read: per-pose residuals before and after, and
the coverage of the poses used. Needs matplotlib (the ``plot`` extra)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import CalibrationError


def replay_plot(path: str | Path, before, after, tilts: np.ndarray, title: str) -> None:
    """``before``/``after``: :class:`accuracy.Explained` of the window poses under the
    nominal and the calibrated geometry; ``tilts`` (N, 2) of those poses (radians)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:
        raise CalibrationError("--plot needs matplotlib: pip install 'cable_calibration[plot]'") from err
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    idx = np.arange(len(before.chi2))
    ax1.semilogy(idx, np.maximum(before.chi2, 1e-3), "o", ms=3, label=f"nominal (median {before.median_chi2:.3g})")
    ax1.semilogy(idx, np.maximum(after.chi2, 1e-3), "o", ms=3, label=f"calibrated (median {after.median_chi2:.3g})")
    ax1.axhline(2.0, color="grey", lw=0.8, ls="--", label="expected (2 dof)")
    ax1.set_xlabel("window pose")
    ax1.set_ylabel("chi-square of the pose")
    ax1.set_title("Residual per pose")
    ax1.legend(fontsize=8)
    deg = np.rad2deg(tilts)
    ax2.scatter(deg[:, 0], deg[:, 1], s=10)
    ax2.set_xlabel("inclinometer 1 tilt (deg)")
    ax2.set_ylabel("inclinometer 2 tilt (deg)")
    ax2.set_title(f"Pose coverage ({len(deg)} poses)")
    ax2.set_aspect("equal", adjustable="datalim")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
