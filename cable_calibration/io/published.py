"""The published geometry as ROS parameters: names, layouts and values.

Names and layouts (metres, radians; frames of the convention; m cables, 6 for the paper's
robot), one parameter per block of the packed vector (:class:`~..model.sensors.ParameterBlock`),
in its order: the cables' ``geometry.base_attachments`` (3m: x1 y1 z1 ... xm ym zm, frame A),
``geometry.platform_attachments`` (3m, frame B), ``geometry.cable_offsets`` (m); each other
sensor's, e.g. the inclinometers' ``geometry.inclinometer_gamma`` (two only),
``geometry.inclinometer_bias`` (one per inclinometer, rad), ``geometry.inclinometer_scale``
(their scale factors, 1 = none; inclinometer k reads ``scale_k * alpha_k + bias_k``); then
``geometry.pulley_radii`` (m, metres; 0 = a point anchor) and ``geometry.pulley_axes`` (3m,
unit vectors in frame A; held at the nominal, not estimated). And ``calibration.*``: status,
residual RMS, chi-square per degree of freedom, poses used, condition number, last update
stamp, the per-sample noise of each noise group (``calibration.noise.<group>``), the
standard deviations of every geometry value under ``calibration.std.*`` in the same layouts
(a frame's quaternion sd propagated to first order from its rotation vector's);
the changes of the robot found (``calibration.changes_detected``,
``calibration.last_change_stamp`` s, ``calibration.last_change`` in words) and the creep of
each encoder offset the geometry follows (``calibration.offset_rates``, m, m/s; the
published offsets are those at ``calibration.last_update_stamp``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..model.geometry import DEFAULT_PULLEY_AXIS, Geometry
from ..model.sensors import KINDS, SensorSet, default_sensors
from ..model.sensors.cables import Cables

# The parameters the node publishes from its estimate: every name under these prefixes.
PUBLISHED_PREFIXES = ("geometry.", "calibration.", "candidate.")
_RADII, _AXES = "pulley_radii", "pulley_axes"


def geometry_names(sensors: SensorSet) -> tuple[str, ...]:
    """The ``geometry.*`` names of a geometry measured by ``sensors``, in order (the pulley
    radii and axes always: 0 and the default axis for point anchors)."""
    leading = [b.name for b in sensors.cables.blocks() if not b.tail]
    others = [b.name for s in sensors.others for b in s.blocks()]
    return tuple(f"geometry.{n}" for n in (*leading, *others, _RADII, _AXES))


def std_names(sensors: SensorSet) -> tuple[str, ...]:
    """The ``calibration.std.*`` names, in the order of the vector (the axes are not
    estimated: none)."""
    return tuple(n.replace("geometry.", "calibration.std.") for n in geometry_names(sensors) if not n.endswith(_AXES))


def published_help(sensors: SensorSet) -> dict[str, str]:
    """What each geometry parameter and noise figure published for ``sensors`` means (the
    node's parameter descriptors)."""
    meanings = {f"geometry.{b.name}": b.description for s in sensors.all for b in s.blocks()}
    meanings["geometry.pulley_radii"] = "Swivelling-pulley radius of each cable, metres (0 = a point anchor)."
    meanings["geometry.pulley_axes"] = (
        "Swivel axis of each pulley, unit vectors x1 y1 z1 ... in frame A (held at the nominal)."
    )
    for group, _ in sensors.noise_groups:
        unit = "metres" if group.unit == "m" else "radians"
        meanings[f"calibration.noise.{group.name}"] = (
            f"Per-sample noise of the {group.label} the residuals imply, {unit} (-1: not available)."
        )
    meanings.update(GUIDANCE_HELP)
    return meanings


GUIDANCE_HELP = {
    "calibration.predicted_pose_error": (
        "Predicted RMS platform position error over the workspace with the window now, metres (-1: not available)."
    ),
    "calibration.predicted_rotation_error": (
        "Predicted RMS platform rotation error over the workspace with the window now, radians (-1: not available)."
    ),
    "calibration.next_pose_gain": (
        "Share of the predicted pose variance the first pose on ~/next_poses would remove (0..1; -1: not available)."
    ),
}


GEOMETRY_NAMES = geometry_names(default_sensors())  # the paper's sensor set's (cables, two inclinometers)
STD_NAMES = std_names(default_sensors())
CABLE_GEOMETRY_NAMES = geometry_names(SensorSet(Cables(), ()))  # what every robot publishes (radii and axes too)
CABLE_STD_NAMES = std_names(SensorSet(Cables(), ()))
# What the other sensor kinds may publish, a robot those its sensors have: geometry.* and calibration.std.*
SENSOR_NAMES = tuple(
    f"{prefix}{block.name}"
    for kind in KINDS
    if kind is not Cables
    for block in kind().blocks()
    for prefix in ("geometry.", "calibration.std.")
)


def geometry_values(geometry: Geometry, prefix: str = "geometry.") -> dict[str, Any]:
    m = geometry.n_cables
    values = {
        f"{prefix}base_attachments": geometry.base.ravel().tolist(),
        f"{prefix}platform_attachments": geometry.platform.ravel().tolist(),
        f"{prefix}cable_offsets": geometry.offsets.tolist(),
    }
    for sensor, own in zip(geometry.sensors.others, geometry.sensor_values):
        values.update({f"{prefix}{name}": value for name, value in sensor.published(own).items()})
    values[f"{prefix}{_RADII}"] = (geometry.pulley_radii if geometry.has_pulleys else np.zeros(m)).tolist()
    axes = geometry.pulley_axes if geometry.has_pulleys else np.tile(DEFAULT_PULLEY_AXIS, (m, 1))
    values[f"{prefix}{_AXES}"] = axes.ravel().tolist()
    return values


def _sensors_of(values: dict[str, Any], prefix: str, m: int, pulleys: bool) -> SensorSet:
    """The sensors published values show (default settings): the cables, and each other
    kind whose parameters they hold."""
    others = [s for s in (k.found_in(values, prefix) for k in KINDS if k is not Cables) if s is not None]
    return SensorSet(Cables(n_cables=m, pulleys=pulleys), tuple(others))


def geometry_from_values(
    values: dict[str, Any], prefix: str = "geometry.", sensors: SensorSet | None = None
) -> Geometry:
    """The geometry of published values (radii all 0 or absent: the point-anchor model),
    measured by ``sensors`` (default: those the values show, default settings)."""
    offsets = values[f"{prefix}cable_offsets"]
    m = len(offsets)
    radii = np.asarray(values.get(f"{prefix}{_RADII}", np.zeros(m)), dtype=float)  # absent from older files
    pulleys = bool(np.any(radii > 0))
    sensors = _sensors_of(values, prefix, m, pulleys) if sensors is None else sensors.with_cables(m, pulleys)
    return Geometry(
        np.reshape(values[f"{prefix}base_attachments"], (m, 3)),
        np.reshape(values[f"{prefix}platform_attachments"], (m, 3)),
        offsets,
        radii if pulleys else None,
        np.reshape(values.get(f"{prefix}{_AXES}", np.tile(DEFAULT_PULLEY_AXIS, m)), (m, 3)) if pulleys else None,
        sensors,
        tuple(s.from_published(values, prefix) for s in sensors.others),
    )


NOT_AVAILABLE = -1.0  # published for a figure that is not available (the engine's NaN or inf)


def std_from_values(values: dict[str, Any], geometry: Geometry | None = None) -> np.ndarray:
    """The standard deviations ``calibration.std.*`` as one vector in the order of
    :meth:`Geometry.to_vector` of ``geometry`` (by default the one the values publish; the
    radii's only for a geometry with pulleys), metres, radians; a frame's 7 read back as its 6
    (:meth:`~..model.sensors.contract.Sensor.std_from_published`); :data:`NOT_AVAILABLE` read
    back as NaN."""
    if geometry is None:
        geometry = geometry_from_values(values)
    prefix, others = "calibration.std.", geometry.sensors.others
    owned = {b.name for s in others for b in s.blocks()}
    cables = [b for b in geometry.layout.blocks if b.name not in owned]

    def plain(blocks) -> list[np.ndarray]:
        return [np.ravel(np.asarray(values[prefix + b.name], dtype=float)) for b in blocks if prefix + b.name in values]

    parts = plain(b for b in cables if not b.tail)
    for sensor, own in zip(others, geometry.sensor_values):
        if all(prefix + b.name in values for b in sensor.blocks()):
            parts.append(sensor.std_from_published(values, prefix, own))
    std = np.concatenate(parts + plain(b for b in cables if b.tail))
    return np.where(std == NOT_AVAILABLE, np.nan, std)


def _finite(x: float) -> float:
    """ROS parameters carry NaN, but YAML readers and controllers prefer a plain number:
    :data:`NOT_AVAILABLE` stands for "not available" in these non-negative figures."""
    return float(x) if np.isfinite(x) else NOT_AVAILABLE


def _std_values(geometry: Geometry, std: np.ndarray) -> dict[str, Any]:
    """``calibration.std.*`` in the layouts of ``geometry.*`` (a point anchor has no radius
    to estimate: 0, as for any parameter held fixed; a frame's 7 propagated from its 6,
    :meth:`~..model.sensors.contract.Sensor.published_std`); NaN as :data:`NOT_AVAILABLE`."""
    layout = geometry.layout
    out: dict[str, Any] = {}
    for block in layout.blocks:
        part = std[layout.slice(block.name)]
        out[f"calibration.std.{block.name}"] = float(part[0]) if block.scalar else part.tolist()
    for sensor, own, span in zip(geometry.sensors.others, geometry.sensor_values, layout.sensor_spans):
        out.update({f"calibration.std.{n}": v for n, v in sensor.published_std(own, std[span]).items()})
    if layout.radii is None:
        out[f"calibration.std.{_RADII}"] = np.zeros(layout.n_cables).tolist()
    return {
        name: [_finite(v) for v in out[name]] if isinstance(out[name], list) else _finite(out[name])
        for name in std_names(geometry.sensors)
    }


def _residual_rms(state) -> dict[str, float]:
    """``calibration.residual_rms_<name>`` and ``calibration.nominal_residual_rms_<name>``
    of each sensor's ``rms_name`` (the cables', the inclinometers' tilts ...; one the state
    does not hold: :data:`NOT_AVAILABLE`)."""
    out = {}
    for sensor in state.geometry.sensors.all:
        name = sensor.rms_name
        out[f"calibration.residual_rms_{name}"] = _finite(state.residual_rms.get(name, float("nan")))
        out[f"calibration.nominal_residual_rms_{name}"] = _finite(state.nominal_rms.get(name, float("nan")))
    return dict(sorted(out.items(), key=lambda item: item[0].startswith("calibration.nominal")))


def published_values(state, message: str = "") -> dict[str, Any]:
    """Every published parameter for a :class:`calibrator.CalibrationState`."""
    geometry = state.geometry
    values = geometry_values(geometry)
    values.update(
        {
            "calibration.status": state.status,
            "calibration.message": message,
            **_residual_rms(state),
            "calibration.chi2_dof": _finite(state.chi2_dof),
            "calibration.poses_used": int(state.poses_used),
            "calibration.condition_number": _finite(state.condition_number),
            "calibration.last_update_stamp": float(state.updated_at),
            "calibration.updates": int(state.updates),
        }
    )
    for (group, _), noise in zip(geometry.sensors.noise_groups, state.noise):
        values[f"calibration.noise.{group.name}"] = _finite(noise)
    values.update(
        {
            "calibration.changes_detected": int(state.changes_detected),
            "calibration.last_change_stamp": float(state.last_change_stamp),
            "calibration.last_change": state.last_change,
            "calibration.offset_rates": np.asarray(state.offset_rates, dtype=float).tolist(),
        }
    )
    values.update(_std_values(geometry, state.std))
    return values


# The guidance's figures (the node's ~/next_poses): the predicted RMS platform position (m) and
# rotation (rad) errors over the workspace now, and the share of the predicted pose variance
# the first suggestion removes.
GUIDANCE_NAMES = (
    "calibration.predicted_pose_error",
    "calibration.predicted_rotation_error",
    "calibration.next_pose_gain",
)


def guidance_values(suggestions=None) -> dict[str, float]:
    """The guidance's figures of ``suggestions`` (a
    :class:`~cable_calibration.planning.guidance.Suggestions`; None: none yet,
    :data:`NOT_AVAILABLE`)."""
    if suggestions is None:
        return dict.fromkeys(GUIDANCE_NAMES, NOT_AVAILABLE)
    figures = (suggestions.predicted.position, suggestions.predicted.rotation, suggestions.gain)
    return {name: _finite(value) for name, value in zip(GUIDANCE_NAMES, figures)}


CANDIDATE = "candidate."
# The figures of calibration.* a candidate shows (calibration.std.* and .noise.* too).
CANDIDATE_FIGURES = (
    "message",
    "residual_rms_cable",
    "residual_rms_tilt",
    "nominal_residual_rms_cable",
    "nominal_residual_rms_tilt",
    "chi2_dof",
    "poses_used",
    "condition_number",
    "last_update_stamp",
)


def candidate_values(current, candidate=None, decision=None, free: np.ndarray | None = None) -> dict[str, Any]:
    """The ``candidate.*`` parameters: an accepted estimate waiting for ``~/apply``
    (``candidate``: the :class:`calibrator.CalibrationState` applying it would make;
    ``decision``: its acceptance decision) in the layouts of ``geometry.*`` and the figures of
    ``calibration.*`` under ``candidate.`` (``candidate.last_update_stamp`` is
    ``candidate.stamp``, of its estimate), ``candidate.status`` 'pending',
    ``candidate.message`` the decision, the held-out figures it was judged on, and what
    changes against ``current`` (the state in use): ``candidate.change.*`` (candidate minus
    current, in the layouts of ``geometry.*``, m and rad) and ``candidate.max_change_sigma``
    (the largest change of the ``free`` parameters, in the candidate's standard
    deviations). Without a candidate: status 'none', the current geometry in the layouts, no
    change, figures :data:`NOT_AVAILABLE`."""
    shown = candidate if candidate is not None else current
    now = published_values(current)
    values: dict[str, Any] = {}
    for name, value in published_values(shown, decision.summary if decision is not None else "").items():
        group, _, rest = name.partition(".")
        if group == "geometry":
            values[f"{CANDIDATE}{rest}"] = value
            values[f"{CANDIDATE}change.{rest}"] = (
                np.subtract(value, now[name]).tolist() if isinstance(value, list) else value - now[name]
            )
        elif rest in CANDIDATE_FIGURES or rest.startswith(("std.", "noise.")):
            values[f"{CANDIDATE}{rest}"] = value if candidate is not None or rest == "message" else _blank(value)
    values[f"{CANDIDATE}stamp"] = values.pop(f"{CANDIDATE}last_update_stamp")  # of its estimate (s, stamp time)
    values[f"{CANDIDATE}status"] = "pending" if candidate is not None else "none"
    if candidate is not None and free is not None and np.all(candidate.std[free] > 0):
        change = candidate.geometry.to_vector() - current.geometry.to_vector()
        values[f"{CANDIDATE}max_change_sigma"] = float(np.max(np.abs(change[free]) / candidate.std[free]))
    else:
        values[f"{CANDIDATE}max_change_sigma"] = NOT_AVAILABLE
    holdout = decision.holdout if decision is not None else None
    count = holdout.count if holdout is not None else 0
    values[f"{CANDIDATE}holdout_poses"] = int(count)
    values[f"{CANDIDATE}holdout_chi2"] = _finite(holdout.new) if count else NOT_AVAILABLE
    values[f"{CANDIDATE}holdout_current_chi2"] = _finite(holdout.current) if count else NOT_AVAILABLE
    return values


def held_candidate_values(holder) -> dict[str, Any]:
    """The ``candidate.*`` parameters of a
    :class:`~cable_calibration.online.candidate.CandidateHolder` now: of the candidate it
    holds, or status 'none' without one (:func:`candidate_values`)."""
    held, cal = holder.held, holder.calibrator
    if held is None:
        return candidate_values(cal.state)
    return candidate_values(cal.state, held.state, held.decision, cal.convention.free(cal.state.geometry.layout))


def _blank(value):
    """A figure not available, in its type (a count is 0)."""
    if isinstance(value, list):
        return [NOT_AVAILABLE] * len(value)
    return 0 if isinstance(value, int) else NOT_AVAILABLE
