"""The report's figures, as PNG files: the geometry drawn, nominal against calibrated with the
uncertainty, residuals per sensor and per pose before and after, the pose coverage, and the
held-out validation of each identification; and the ``replay --plot`` figure. Each function
draws one figure from plain arrays and writes it to ``path``. Needs matplotlib (the ``plot``
extra), used with its Agg backend (no display)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import CalibrationError
from ..model.geometry import Geometry

NOMINAL, CALIBRATED, CABLE = "tab:gray", "tab:blue", "tab:green"
DPI = 100


def pyplot():
    """matplotlib.pyplot on the Agg backend; :class:`CalibrationError` if it is not installed."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:
        raise CalibrationError("figures need matplotlib: pip install 'cable_calibration[plot]'") from err
    return plt


def _save(fig, path: str | Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI, metadata={"Software": None})
    pyplot().close(fig)
    return Path(path)


def _chi2_axes(ax, x: np.ndarray, before: np.ndarray, after: np.ndarray, xlabel: str, dof: int = 2) -> None:
    """Chi-square of each pose under the nominal and the calibrated geometry (log scale)."""
    ax.semilogy(
        x, np.maximum(before, 1e-3), "o", ms=3, color=NOMINAL, label=f"nominal (median {np.median(before):.3g})"
    )
    ax.semilogy(
        x, np.maximum(after, 1e-3), "o", ms=3, color=CALIBRATED, label=f"calibrated (median {np.median(after):.3g})"
    )
    ax.axhline(dof, color="k", lw=0.8, ls="--", label=f"expected ({dof} dof)")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("chi-square of the pose (-)")
    ax.set_title("Residual per pose, each pose refitted")
    ax.legend(fontsize=8)


def _tilt_axes(ax, angles: np.ndarray) -> None:
    """The poses' roll and pitch (radians in, degrees drawn)."""
    deg = np.rad2deg(angles)
    ax.scatter(deg[:, 0], deg[:, 1], s=12, color=CALIBRATED)
    ax.set_xlabel("platform roll (deg)")
    ax.set_ylabel("platform pitch (deg)")
    ax.set_title(f"Tilts of the {len(deg)} poses")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)


def replay_plot(path: str | Path, before, after, angles: np.ndarray, title: str) -> Path:
    """``before``/``after``: :class:`~cable_calibration.estimation.residuals.Explained` of the
    window poses under the nominal and the calibrated geometry; ``angles`` (N, 2): the
    platform's roll and pitch at those poses (radians)."""
    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    _chi2_axes(ax1, np.arange(len(before.chi2)), before.chi2, after.chi2, "window pose")
    _tilt_axes(ax2, angles)
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def _points_in_a(geometry: Geometry, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Platform points b_i at the pose (p, R), in frame A (m, 3)."""
    return position + geometry.platform @ rotation.T


def geometry_figure(
    path: str | Path, nominal: Geometry, calibrated: Geometry, position, rotation, pose_label: str
) -> Path:
    """The robot from above (x-y) and from the side (x-z), frame A, metres: base anchors
    a_i and platform points b_i of the nominal (hollow, grey) and the calibrated geometry
    (filled), the platform at the pose (p (3,) m, R (3, 3) B to A) and the cables to it."""
    plt = pyplot()
    position, rotation = np.asarray(position, float), np.asarray(rotation, float)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.4))
    b_cal = _points_in_a(calibrated, position, rotation)
    b_nom = _points_in_a(nominal, position, rotation)
    for ax, (i, j), view in zip(axes, ((0, 1), (0, 2)), ("from above", "from the side")):
        for k, (a, b) in enumerate(zip(calibrated.base, b_cal)):
            ax.plot([a[i], b[i]], [a[j], b[j]], color=CABLE, lw=1.0, label="cables (calibrated)" if k == 0 else None)
        ring = np.vstack([b_cal, b_cal[:1]])
        ax.fill(ring[:, i], ring[:, j], color=CALIBRATED, alpha=0.08)
        ax.plot(ring[:, i], ring[:, j], color=CALIBRATED, lw=0.6)
        ax.scatter(
            nominal.base[:, i],
            nominal.base[:, j],
            marker="^",
            s=70,
            facecolors="none",
            edgecolors=NOMINAL,
            label="base anchors a_i, nominal",
        )
        ax.scatter(
            calibrated.base[:, i],
            calibrated.base[:, j],
            marker="^",
            s=40,
            color=CALIBRATED,
            label="base anchors a_i, calibrated",
        )
        ax.scatter(
            b_nom[:, i],
            b_nom[:, j],
            marker="o",
            s=60,
            facecolors="none",
            edgecolors=NOMINAL,
            label="platform points b_i, nominal",
        )
        ax.scatter(
            b_cal[:, i], b_cal[:, j], marker="o", s=28, color="tab:orange", label="platform points b_i, calibrated"
        )
        for k, a in enumerate(calibrated.base):
            ax.annotate(f"a{k + 1}", (a[i], a[j]), textcoords="offset points", xytext=(5, 5), fontsize=8)
        for k, b in enumerate(b_cal):
            ax.annotate(
                f"b{k + 1}", (b[i], b[j]), textcoords="offset points", xytext=(5, -10), fontsize=8, color="tab:orange"
            )
        ax.set_xlabel("x (m, frame A)")
        ax.set_ylabel(f"{'xyz'[j]} (m, frame A)")
        ax.set_title(f"Geometry {view}")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="best")
    fig.suptitle(f"Platform at {pose_label}", fontsize=10)
    return _save(fig, path)


def deviation_figure(
    path: str | Path, names: Sequence[str], change: np.ndarray, std: np.ndarray, units: Sequence[str]
) -> Path:
    """Calibrated minus nominal of each identified parameter with 3-sigma error bars (top),
    and its standard deviation (bottom), in the units given per parameter (``mm``, ``deg``,
    ``x 1000``): one column of panels per unit."""
    plt = pyplot()
    names, change, std, units = list(names), np.asarray(change, float), np.asarray(std, float), list(units)
    groups = [u for u in dict.fromkeys(units)]
    widths = [max(2, sum(u == g for u in units)) for g in groups]
    fig, axes = plt.subplots(2, len(groups), figsize=(14, 6.5), gridspec_kw={"width_ratios": widths}, squeeze=False)
    for col, unit in enumerate(groups):
        idx = [k for k, u in enumerate(units) if u == unit]
        x = np.arange(len(idx))
        labels = [names[k] for k in idx]
        sig = np.where(np.isfinite(std[idx]), std[idx], 0.0)
        top, bottom = axes[0, col], axes[1, col]
        top.bar(x, change[idx], color=CALIBRATED, yerr=3 * sig, ecolor="k", capsize=2)
        top.axhline(0, color="k", lw=0.6)
        top.set_ylabel(f"calibrated - nominal ({unit})")
        kind = {"mm": "lengths", "deg": "angles", "x 1000": "scales"}.get(unit, unit)
        top.set_title(f"Change from the nominal, {kind} (3-sigma bars)" if col == 0 else kind)
        bottom.bar(x, sig, color="tab:purple")
        bottom.set_ylabel(f"standard deviation ({unit})")
        bottom.set_title(f"Uncertainty of the calibrated value, {kind} (1 sigma)" if col == 0 else kind)
        for ax in (top, bottom):
            ax.set_xticks(x)
            ax.set_xticklabels(labels, rotation=90, fontsize=7)
            ax.set_xlim(-0.7, len(idx) - 0.3)
            ax.grid(axis="y", alpha=0.3)
    return _save(fig, path)


def sensor_residuals_figure(
    path: str | Path,
    labels: Sequence[str],
    before: np.ndarray,
    after: np.ndarray,
    sigma: np.ndarray,
    groups: Sequence[tuple[str, slice, float, str]],
) -> Path:
    """RMS residual of each sensor over the poses, under the nominal and the calibrated
    geometry (log scale), with the typical standard deviation of one pose's reading (a dwell
    mean) marked. ``groups``: (title, slice into the sensors, factor from SI, unit) per
    panel, e.g. the cables in micrometres and the inclinometers in microradians."""
    plt = pyplot()
    fig, axes = plt.subplots(
        1,
        len(groups),
        figsize=(11, 4.2),
        gridspec_kw={"width_ratios": [max(2, len(range(*g[1].indices(len(labels))))) for g in groups]},
        squeeze=False,
    )
    for ax, (title, sl, factor, unit) in zip(axes[0], groups):
        idx = np.arange(len(labels))[sl]
        x = np.arange(len(idx))
        ax.bar(x - 0.2, before[idx] * factor, width=0.4, color=NOMINAL, label="nominal")
        ax.bar(x + 0.2, after[idx] * factor, width=0.4, color=CALIBRATED, label="calibrated")
        ax.scatter(x, sigma[idx] * factor, marker="_", s=400, color="k", zorder=3, label="a reading's std")
        ax.set_yscale("log")
        ax.set_xticks(x)
        ax.set_xticklabels([labels[k] for k in idx])
        ax.set_ylabel(f"RMS residual ({unit})")
        ax.set_title(title)
        ax.grid(axis="y", alpha=0.3, which="both")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Residual per sensor over the poses, each pose refitted", fontsize=10)
    return _save(fig, path)


def pose_residuals_figure(
    path: str | Path, times: np.ndarray, before: np.ndarray, after: np.ndarray, dof: int = 2
) -> Path:
    """Chi-square of each pose (its readings and tilts against the pose refitted to them)
    under the nominal and the calibrated geometry, against the pose's time (s)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(11, 4.2))
    _chi2_axes(ax, times, before, after, "time of the rest pose (s after the first)", dof)
    return _save(fig, path)


def coverage_figure(path: str | Path, positions: np.ndarray, angles: np.ndarray, base: np.ndarray) -> Path:
    """Where the poses were: platform positions from above (frame A, m; colour: height z)
    inside the base anchors' outline, and the platform's roll and pitch (``angles`` (N, 2),
    rad; drawn in deg)."""
    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.6))
    ring = np.vstack([base, base[:1]])
    ax1.plot(ring[:, 0], ring[:, 1], "^-", color=NOMINAL, lw=0.8, label="base anchors")
    dots = ax1.scatter(
        positions[:, 0], positions[:, 1], c=positions[:, 2], s=16, cmap="viridis", label="platform origin"
    )
    fig.colorbar(dots, ax=ax1, label="z (m, frame A)")
    ax1.set_xlabel("x (m, frame A)")
    ax1.set_ylabel("y (m, frame A)")
    ax1.set_title(f"Positions of the {len(positions)} poses")
    ax1.set_aspect("equal", adjustable="datalim")
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    _tilt_axes(ax2, angles)
    return _save(fig, path)


def validation_figure(
    path: str | Path, new: np.ndarray, current: np.ndarray, stderr: np.ndarray, accepted: np.ndarray, dof: int = 2
) -> Path:
    """Each identification's held-out check: mean chi-square per held-out pose under the new
    estimate (with its paired standard error) and under the geometry then in use; filled:
    accepted, cross: rejected. NaN where nothing was held out."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.2))
    x = np.arange(1, len(new) + 1)
    err = np.where(np.isfinite(stderr), stderr, 0.0)
    ax.plot(x, current, "s", color=NOMINAL, ms=7, label="geometry in use")
    ok, bad = accepted.astype(bool), ~accepted.astype(bool)
    ax.errorbar(x[ok], new[ok], yerr=err[ok], fmt="o", color=CALIBRATED, capsize=3, label="new estimate, accepted")
    if bad.any():
        ax.errorbar(
            x[bad], new[bad], yerr=err[bad], fmt="x", color="tab:red", capsize=3, label="new estimate, rejected"
        )
    ax.axhline(dof, color="k", lw=0.8, ls="--", label=f"expected ({dof} dof)")
    if np.any(np.isfinite(new) & (new > 0)):
        from matplotlib.ticker import LogLocator, NullFormatter, ScalarFormatter

        ax.set_yscale("log")
        ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_major_formatter(ScalarFormatter())
        ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_xticks(x)
    ax.set_xlabel("identification")
    ax.set_ylabel("mean chi-square per held-out pose (-)")
    ax.set_title("Validation on held-out poses (neither geometry fitted on them)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)
