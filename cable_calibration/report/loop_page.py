"""The closed loop's page: the platform's true error at the task's targets over simulated
time, as a figure (``closed_loop.png``) and tables (``closed_loop.html``), written beside the
calibration report (``index.html``) of the node's ``~/save``. Needs matplotlib."""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from . import figures
from .loop_errors import LoopSummary, TargetError, per_minute
from .page import STYLE

FIGURE, PAGE = "closed_loop.png", "closed_loop.html"


def loop_figure(path: str | Path, targets: list[TargetError], summary: LoopSummary, change: float | None) -> Path:
    """Each target's true position error (mm, log scale) against its stamp (minutes),
    coloured by the geometry version it was reached with; the steady state and the change."""
    plt = figures.pyplot()
    fig, ax = plt.subplots(figsize=(9, 4.5))
    stamps = np.array([t.stamp for t in targets]) / 60.0
    errors = np.maximum(np.array([t.error_m for t in targets]) * 1e3, 1e-4)
    versions = np.array([t.geometry_version for t in targets])
    points = ax.scatter(stamps, errors, c=versions, cmap="viridis", s=12)
    ticks = np.unique(versions) if len(np.unique(versions)) <= 12 else None
    fig.colorbar(points, ax=ax, label="geometry version (calibration.updates)", ticks=ticks)
    if np.isfinite(summary.steady):
        ax.axhline(summary.steady * 1e3, color="tab:green", lw=1, label=f"steady state {summary.steady * 1e3:.3g} mm")
    if change is not None:
        ax.axvline(change / 60.0, color="tab:red", ls="--", lw=1, label="the robot changes")
    ax.set_yscale("log")
    ax.set_xlabel("simulated time, min")
    ax.set_ylabel("true position error at the target, mm")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=figures.DPI, metadata={"Software": None})
    plt.close(fig)
    return Path(path)


def _mm(error_m: float) -> str:
    return f"{error_m * 1e3:.3g}" if np.isfinite(error_m) else "n/a"


def write_loop_page(
    out_dir: str | Path, targets: list[TargetError], summary: LoopSummary, change: float | None, robot: str
) -> Path:
    """The page and its figure in ``out_dir``; returns the page's path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    loop_figure(out / FIGURE, targets, summary, change)
    course = [
        ("before calibration (nominal geometry)", _mm(summary.before)),
        ("with the first accepted geometry", _mm(summary.first)),
        ("steady state (last 20 targets before the change or the end)", _mm(summary.steady)),
    ]
    if change is not None:
        course.append((f"after the change at {change:g} s (largest, until recovered)", _mm(summary.after_change)))
        course.append(("targets to recover within 2x the steady state", str(summary.recovery_targets)))
    rows = "".join(f"<tr><td>{html.escape(a)}</td><td>{b}</td></tr>" for a, b in course)
    minutes = "".join(
        f"<tr><td>{m}</td><td>{n}</td><td>{_mm(e)}</td><td>{', '.join(map(str, v))}</td></tr>"
        for m, n, e, v in per_minute(targets, 0.0)
    )
    page = out / PAGE
    page.write_text(
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>Closed loop</title>'
        f"<style>{STYLE}</style></head><body>\n"
        f"<h1>Closed loop: {html.escape(robot)}</h1>\n"
        "<p>The platform's true position error at each task target the controller reached, the controller "
        "computing its commands on the geometry the calibration node published (measured in the run, on the "
        'simulated robot). The calibration report of the node\'s geometry at the end: <a href="index.html">'
        "index.html</a>.</p>\n"
        f'<figure><img src="{FIGURE}" alt="true error at the targets"></figure>\n'
        f"<table><thead><tr><th>course</th><th>median true error, mm</th></tr></thead><tbody>{rows}</tbody></table>\n"
        "<table><thead><tr><th>minute</th><th>targets</th><th>median, mm</th><th>geometry versions</th></tr>"
        f"</thead><tbody>{minutes}</tbody></table>\n</body></html>\n"
    )
    return page
