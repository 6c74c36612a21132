"""The calibration report: one HTML page (``index.html``) and its PNG figures in a folder, for
a person to open in a browser. :func:`write_report` makes it; the command line
(``cable-calibration report``) and the node's ``~/save`` call it."""

from __future__ import annotations

import html
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..errors import ReportError
from ..estimation.residuals import Explained, explain
from ..io.settings import Settings
from ..model.geometry import Geometry
from ..model.rotations import roll_pitch_yaw
from ..model.sensors import SensorSet
from ..online.rest_poses import observations_of
from . import figures
from .result import CalibrationResult, read_result
from .run import RunRecord, run_of_bag

PAGE = "index.html"
# Figure files by section; those of the run need its rest poses (a bag or the node's window).
GEOMETRY_FIGURES = ("geometry.png", "deviations.png")
RUN_FIGURES = ("residuals_per_sensor.png", "residuals_per_pose.png", "coverage.png", "validation.png")
POSE_UNKNOWNS = 6  # a pose's chi-square has its readings less these degrees of freedom


@dataclass(frozen=True)
class _Fit:
    """How the nominal (``before``) and the result's geometry (``after``) explain the run's
    poses, and the poses' times (s after the first)."""

    before: Explained
    after: Explained
    sigmas: np.ndarray  # (N, R) standard deviation of each pose's readings
    times: np.ndarray  # (N,) s
    sensors: SensorSet

    @property
    def dof(self) -> int:
        """Degrees of freedom of one pose's chi-square: its readings less its pose unknowns."""
        return self.sigmas.shape[1] - POSE_UNKNOWNS


def write_report(
    result: CalibrationResult | str | Path | dict[str, Any],
    out_dir: str | Path,
    settings: Settings | None = None,
    *,
    bag: str | Path | None = None,
    run: RunRecord | None = None,
) -> Path:
    """Write the calibration report of ``result`` into the folder ``out_dir`` (created if
    needed; its report files are replaced) and return the page's path (``out_dir/index.html``).

    ``result``: a :class:`CalibrationResult`, the path of a result params file (``replay
    --output``, ``~/save``), or the flat published values (``published_values(state,
    message)``, optionally with ``robot.name``). ``settings``: the robot's settings (its
    nominal geometry, convention, acceptance rules; default: the paper's robot). The run's
    rest poses, decisions and counters come from ``run`` (the node: :func:`run_of_calibrator`
    of its calibrator, a snapshot taken where the calibrator is driven) or from replaying
    ``bag``; without either the page shows the geometry alone. The page shows the geometry
    drawn, nominal against calibrated with the standard deviations, and with a run the
    residuals per sensor and per pose under both, the pose coverage, the held-out validation
    and the decisions.

    Raises :class:`ReportError` (a :class:`CalibrationError`, as :class:`BagError` for a bag
    that cannot be read) with a message for an unreadable or malformed result, a result or a
    bag of another robot, or an output folder that cannot be written; :class:`CalibrationError`
    without matplotlib. Takes a few seconds (each pose refitted twice, six figures)."""
    settings = settings if settings is not None else Settings()
    if isinstance(result, (str, Path)):
        result = read_result(result)
    elif isinstance(result, dict):
        result = CalibrationResult.from_values(result)
    nominal = settings.nominal()
    _check_robot(result, nominal, settings)
    out = _folder(out_dir)
    if run is None and bag is not None:
        run = run_of_bag(bag, settings)
    fit = _fit(result, nominal, run) if run is not None and run.poses else None
    try:
        body = _geometry_section(out, result, nominal, settings, fit)
        body += _run_sections(out, result, run, fit) if fit is not None else _no_run_section()
        page = out / PAGE
        page.write_text(_page(result, settings, run, body))
    except OSError as err:
        raise ReportError(f"cannot write the report into {out}: {err.strerror or err}") from err
    return page


def _check_robot(result: CalibrationResult, nominal: Geometry, settings: Settings) -> None:
    """A result of another robot than ``settings``' is refused: by its name if it names one,
    else by its shape, else by lying further from the nominal than acceptance allows."""
    name = settings["robot.name"]
    where = result.source or "the result"
    if result.robot is not None and result.robot != name:
        raise ReportError(
            f"{where} is a result of robot {result.robot!r}, the settings are of {name!r}: pass that robot's "
            "--params-file"
        )
    a, b = result.geometry.to_vector(), nominal.to_vector()
    if a.shape != b.shape:
        raise ReportError(
            f"{where} has {a.size} geometry values, robot {name!r} has {b.size}: a result of another robot?"
        )
    names = list(result.geometry.as_dict())
    lengths = result.geometry.layout.deviation_indices
    worst = lengths[int(np.argmax(np.abs(a - b)[lengths]))]
    limit = settings.calibrator_config().rules.max_deviation
    if abs(a[worst] - b[worst]) > limit:
        raise ReportError(
            f"{where} is not a calibration of robot {name!r}: {names[worst]} lies "
            f"{abs(a[worst] - b[worst]) * 1e3:.0f} mm from "
            f"its nominal, acceptance.max_deviation allows {limit * 1e3:.0f} mm; pass the --params-file of the robot "
            "it is of"
        )


def _folder(out_dir: str | Path) -> Path:
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ReportError(f"cannot create the report folder {out}: {err.strerror or err}") from err
    if not os.access(out, os.W_OK | os.X_OK):
        raise ReportError(f"cannot write into the report folder {out}: permission denied")
    return out


def _fit(result: CalibrationResult, nominal: Geometry, run: RunRecord) -> _Fit:
    obs = observations_of(list(run.poses), nominal.sensors)
    before = explain(nominal, obs, run.position0, run.rotation0)
    after = explain(result.geometry, obs, run.position0, run.rotation0)
    if result.status != "nominal" and after.median_chi2 > before.median_chi2:
        raise ReportError(
            f"{result.source or 'the result'} explains the rest poses of the {run.source or 'run'} worse than the "
            "nominal geometry "
            f"does (median chi-square per pose {after.median_chi2:.3g} against {before.median_chi2:.3g}): a recording "
            "of another "
            "robot, or a result of another"
        )
    times = np.array([0.5 * (p.start + p.end) for p in run.poses]) - run.start
    return _Fit(before, after, obs.sigmas, times, nominal.sensors)


# --- formatting -----------------------------------------------------------------------------
def _esc(text: Any) -> str:
    return html.escape(str(text))


def _num(x: float, fmt: str = ".4g") -> str:
    return format(x, fmt) if np.isfinite(x) else "n/a"


def _table(head: list[str], rows: list[list[str]], cls: str = "") -> str:
    """An HTML table; cells are HTML already (escape text with :func:`_esc`)."""
    th = "".join(f"<th>{h}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f'<table class="{cls}"><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>\n'


def _figure(name: str, caption: str) -> str:
    return f'<figure><img src="{name}" alt="{_esc(caption)}"><figcaption>{_esc(caption)}</figcaption></figure>\n'


def _cell(key: str, text: str) -> str:
    """A value the tests (and a reader's scripts) find by its ``data-key``."""
    return f'<span data-key="{_esc(key)}">{_esc(text)}</span>'


# --- sections -------------------------------------------------------------------------------
def _noise_cells(result: CalibrationResult, settings: Settings) -> str:
    """Each noise group's implied per-sample noise and its configured one (um or urad)."""
    cells = []
    for group, _ in settings.sensors().noise_groups:
        unit = "um" if group.unit == "m" else "urad"
        implied = _cell(f"noise.{group.name}", _num(result.figure(f"noise.{group.name}") * 1e6))
        cells.append(f"{_esc(group.label)} {implied} {unit} ({group.configured * 1e6:.3g})")
    return "; ".join(cells)


def _rms_rows(result: CalibrationResult, settings: Settings) -> list[list[str]]:
    """Each sensor's residual RMS, nominal -> calibrated, in the unit a person reads it in."""
    rows = []
    for sensor in settings.sensors().all:
        name, (factor, unit) = sensor.rms_name, sensor.reading_shown
        before, after = f"nominal_residual_rms_{name}", f"residual_rms_{name}"
        cells = (
            _cell(before, _num(result.figure(before) * factor))
            + " -> "
            + _cell(after, _num(result.figure(after) * factor))
        )
        rows.append([f"{name} residual RMS, nominal -> calibrated ({unit})", cells])
    return rows


def _summary(result: CalibrationResult, settings: Settings) -> str:
    f = result.figure
    rows = [
        ["status", _cell("status", result.status)],
        ["message", _cell("message", result.values.get("calibration.message", "") or "-")],
        ["poses used", _cell("poses_used", str(result.values.get("calibration.poses_used", "n/a")))],
        ["updates accepted", _cell("updates", str(result.values.get("calibration.updates", "n/a")))],
        ["chi-square per degree of freedom", _cell("chi2_dof", _num(f("chi2_dof")))],
        ["condition number (scaled Jacobian)", _cell("condition_number", _num(f("condition_number")))],
        *_rms_rows(result, settings),
        ["noise the residuals imply per sample (configured)", _noise_cells(result, settings)],
        ["last update (stamp, s)", _cell("last_update_stamp", _num(f("last_update_stamp"), ".3f"))],
    ]
    return "<h2>Summary</h2>\n" + _table(["figure", "value"], rows, "summary")


def _geometry_section(
    out: Path, result: CalibrationResult, nominal: Geometry, settings: Settings, fit: _Fit | None
) -> str:
    calibrated = result.geometry
    if fit is not None:
        last = int(np.argmax(fit.times))
        pose = (fit.after.position[last], fit.after.rotation[last])
        label = f"the last rest pose (t = {fit.times[last]:.1f} s), as the calibrated geometry fits it"
    else:
        pose = settings.workspace().home(calibrated)
        label = "the home pose (robot.home_depth under the base, robot.home_yaw)"
    figures.geometry_figure(out / GEOMETRY_FIGURES[0], nominal, calibrated, *pose, label)
    names = list(calibrated.as_dict())
    a, b, std = calibrated.to_vector(), nominal.to_vector(), result.std
    free = [k for k in range(len(names)) if not std[k] == 0]  # 0: fixed by the convention
    units = list(calibrated.layout.shown)
    figures.deviation_figure(
        out / GEOMETRY_FIGURES[1],
        [names[k] for k in free],
        np.array([(a[k] - b[k]) * units[k][0] for k in free]),
        np.array([std[k] * units[k][0] for k in free]),
        [units[k][1] for k in free],
    )
    rows = []
    for k, name in enumerate(names):
        factor, unit = units[k]
        delta = a[k] - b[k]
        if std[k] == 0:
            sigma, z = "fixed", ""
        else:
            sigma, z = _num(std[k] * factor, ".4f"), _num(delta / std[k], ".1f") if np.isfinite(std[k]) else "n/a"
        rows.append(
            [
                _esc(name),
                _esc(unit),
                f"{b[k] * factor:.4f}",
                _cell(f"param.{name}", f"{a[k] * factor:.4f}"),
                _cell(f"std.{name}", sigma),
                f"{delta * factor:+.4f}",
                z,
            ]
        )
    fixed = ", ".join(names[k] for k in range(len(names)) if std[k] == 0) or "none"
    return (
        "<h2>Geometry</h2>\n"
        + _figure(GEOMETRY_FIGURES[0], f"The robot, nominal (hollow) and calibrated (filled), platform at {label}.")
        + _figure(
            GEOMETRY_FIGURES[1],
            "Calibrated minus nominal for each identified parameter with 3-sigma bars, and each one's standard "
            "deviation.",
        )
        + f"<p>Frame: {_esc(settings.convention().describe())}; fixed by it: {_esc(fixed)}. "
        "z = change / standard deviation.</p>\n"
        + _table(["parameter", "unit", "nominal", "calibrated", "+- std", "change", "z"], rows, "parameters")
    )


def _no_run_section() -> str:
    return (
        "<h2>Residuals, coverage, validation and decisions</h2>\n<p>Not shown: they need the run's rest poses. "
        "Pass the recording with <code>--bag BAG</code> (the node's report takes its window).</p>\n"
    )


def _run_sections(out: Path, result: CalibrationResult, run: RunRecord, fit: _Fit) -> str:
    sensors = fit.sensors
    labels = list(sensors.row_labels)
    rms_before = np.sqrt(np.mean(fit.before.residuals**2, axis=0))
    rms_after = np.sqrt(np.mean(fit.after.residuals**2, axis=0))
    sigma = np.median(fit.sigmas, axis=0)
    groups = [(s.title, rows, *s.reading_shown) for s, rows in zip(sensors.all, sensors.row_slices)]
    shown = [s.reading_shown for s in sensors.all for _ in range(s.rows)]
    figures.sensor_residuals_figure(out / RUN_FIGURES[0], labels, rms_before, rms_after, sigma, groups)
    figures.pose_residuals_figure(out / RUN_FIGURES[1], fit.times, fit.before.chi2, fit.after.chi2, fit.dof)
    angles = roll_pitch_yaw(fit.after.rotation)[:, :2]
    figures.coverage_figure(out / RUN_FIGURES[2], fit.after.position, angles, result.geometry.base)
    rows = [
        [
            _esc(label),
            unit,
            _cell(f"rms_before.{label}", _num(rms_before[k] * factor, ".4g")),
            _cell(f"rms_after.{label}", _num(rms_after[k] * factor, ".4g")),
            _num(sigma[k] * factor, ".3g"),
        ]
        for k, (label, (factor, unit)) in enumerate(zip(labels, shown))
    ]
    n = len(fit.times)
    text = (
        f"<h2>Residuals</h2>\n<p>The {n} rest poses of the {_esc(run.source or 'run')}, each pose refitted to its "
        "readings "
        "under the nominal and under the calibrated geometry (residual = model - measurement).</p>\n"
        + _figure(
            RUN_FIGURES[0],
            "RMS residual of each sensor over the poses, nominal and calibrated; the bar: the median standard "
            "deviation of a pose's reading.",
        )
        + _table(["sensor", "unit", "RMS, nominal", "RMS, calibrated", "a reading's std"], rows, "sensors")
        + _figure(
            RUN_FIGURES[1],
            f"Chi-square of each pose, nominal and calibrated (expected about {fit.dof} at the noise level).",
        )
        + f"<p>Median chi-square per pose: nominal {_cell('median_chi2_before', _num(fit.before.median_chi2, '.4g'))}, "
        f"calibrated {_cell('median_chi2_after', _num(fit.after.median_chi2, '.4g'))}.</p>\n"
    )
    pos, deg = fit.after.position, np.rad2deg(angles)
    span = lambda v: f"{v.min():.3f} .. {v.max():.3f}"  # noqa: E731
    text += (
        "<h2>Pose coverage</h2>\n"
        + _figure(
            RUN_FIGURES[2],
            "Where the poses were: platform positions from above (colour: height), and the platform's roll and pitch.",
        )
        + f"<p>{_cell('poses', str(n))} poses; x {span(pos[:, 0])} m, y {span(pos[:, 1])} m, z {span(pos[:, 2])} m "
        "(frame A); "
        f"roll {span(deg[:, 0])} deg, pitch {span(deg[:, 1])} deg.</p>\n"
    )
    return text + _decisions_section(out, result, run, fit.dof)


def _decisions_section(out: Path, result: CalibrationResult, run: RunRecord, dof: int) -> str:
    ids = run.identifications
    text = "<h2>Validation and decisions</h2>\n"
    if ids:
        text += _validation_figure(out, ids, dof)
    rows = [_decision_row(k, ident, run.start) for k, ident in enumerate(ids, 1)]
    text += _table(
        ["#", "t (s)", "decision", "reasons", "held-out mean score: new vs in use", "warnings"], rows, "decisions"
    )
    if not ids:
        text += "<p>No identification ran in this run.</p>\n"
    text += _run_end(result, run.final)
    for title, counts in run.counts.items():
        if counts:
            text += f"<h3>{_esc(title)}</h3>\n" + _table(
                ["what", "count"], [[_esc(k), _cell(f"{title}.{k}", str(v))] for k, v in counts.items()], "counts"
            )
    return text


def _validation_figure(out: Path, ids, dof: int) -> str:
    """The held-out check of each identification, drawn, with its caption."""
    h = [i.decision.holdout for i in ids]
    figures.validation_figure(
        out / RUN_FIGURES[3],
        np.array([x.new for x in h]),
        np.array([x.current for x in h]),
        np.array([x.stderr for x in h]),
        np.array([i.decision.accepted for i in ids]),
        dof,
    )
    return _figure(
        RUN_FIGURES[3],
        "Each identification's check on held-out poses: the new estimate against the geometry then in use "
        "(each pose scores the fit's robust cost, uncapped; the poses move by the figures in the table).",
    )


def _decision_row(k: int, ident, start: float) -> list[str]:
    """One identification's row of the decisions table (``start``: the run's first stamp, s)."""
    d, hs = ident.decision, ident.decision.holdout
    held = (
        f"{_num(hs.new, '.3g')} vs {_num(hs.current, '.3g')} (stderr {_num(hs.stderr, '.2g')}, {hs.count} poses"
        if hs.count
        else "none held out"
    )
    if hs.count:
        moved = (
            f"; poses move {_num(hs.position_shift * 1e3, '.2g')} mm, {_num(np.rad2deg(hs.rotation_shift), '.2g')} deg"
            if np.isfinite(hs.position_shift)
            else ""
        )
        held += moved + ")"
    t = _num(ident.stamp - start, ".1f") if np.isfinite(ident.stamp) else "n/a"
    return [
        str(k),
        t,
        _cell(f"decision.{k}", "accepted" if d.accepted else "rejected"),
        _cell(f"reasons.{k}", "; ".join(d.reasons)),
        held,
        _esc("; ".join(d.warnings) or "-"),
    ]


def _run_end(result: CalibrationResult, final) -> str:
    """Where the run ended against the result (the figures are the result's)."""
    free = np.isfinite(result.std) & (result.std > 0)
    if final is not None and final.status == "calibrated" and free.any():
        z = np.abs(final.geometry.to_vector() - result.geometry.to_vector())[free] / result.std[free]
        same = f"The run ends at the result's geometry (largest difference {z.max():.2g} standard deviations)."
        if z.max() > 1.0:
            same = (
                f"The run ends at another geometry than the result's (up to {z.max():.3g} standard deviations "
                "apart): the figures above are the result's."
            )
        return f"<p>{_esc(same)}</p>\n"
    if final is not None and final.status != result.status:
        ends = f"The run ends {final.status}, the result is {result.status}: the figures above are the result."
        return f"<p>{_esc(ends)}</p>\n"
    return ""


STYLE = """body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em}
td,th{border:1px solid #ccc;padding:2px 8px;text-align:left;font-size:90%}
table.parameters td:nth-child(n+3){text-align:right;font-family:monospace}
figure{margin:1em 0}
img{max-width:100%}
figcaption{font-size:90%;color:#555}
.warn{background:#fff3cd;border:1px solid #e0c36c;padding:0.5em 1em}"""


def _page(result: CalibrationResult, settings: Settings, run: RunRecord | None, body: str) -> str:
    name = settings["robot.name"]
    warnings = []
    if result.status == "nominal":
        warnings.append("no estimate was accepted: the nominal geometry stands")
    message = str(result.values.get("calibration.message", ""))
    if "warning:" in message:
        warnings.append(message[message.index("warning:") :])
    warn = "".join(f'<p class="warn">{_esc(w)}</p>\n' for w in warnings)
    sources = f"result: {_esc(result.source or 'the values given')}"
    if run is not None:
        sources += f"; run: {_esc(run.source)}"
    return (
        f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>Calibration report: {_esc(name)}</title>'
        f"<style>{STYLE}</style></head><body>\n<h1>Calibration report: robot {_esc(name)}</h1>\n"
        f"<p>{sources}; made by cable_calibration {_esc(__version__)}. Lengths in mm unless marked; frames A and B "
        f"are the base's and the platform's ({_esc(settings.convention().describe(settings.nominal().layout))}); "
        f"sensors: {_esc(settings.sensors().describe())}.</p>\n"
        + warn
        + _summary(result, settings)
        + body
        + "</body></html>\n"
    )
