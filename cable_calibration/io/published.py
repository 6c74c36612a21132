"""The published geometry as ROS parameters: names, layouts and values.

Names and layouts (metres, radians; frames of the convention; m cables, 6 for the paper's
robot): ``geometry.base_attachments`` (3m: x1 y1 z1 ... xm ym zm, frame A),
``geometry.platform_attachments`` (3m, frame B), ``geometry.cable_offsets`` (m),
``geometry.pulley_radii`` (m, metres; 0 = a point anchor) and ``geometry.pulley_axes`` (3m,
unit vectors in frame A; held at the nominal, not estimated),
``geometry.inclinometer_gamma``, ``geometry.inclinometer_bias`` (2, rad: zero bias of
inclinometers 1 and 2), ``geometry.inclinometer_scale`` (2: their scale factors, 1 = none;
inclinometer k reads ``scale_k * alpha_k + bias_k``); and ``calibration.*``: status,
residual RMS, chi-square per degree of freedom, poses used, condition number, last update
stamp, and the standard deviations of every geometry value under ``calibration.std.*`` in
the same layouts; the changes of the robot found (``calibration.changes_detected``,
``calibration.last_change_stamp`` s, ``calibration.last_change`` in words) and the creep of
each encoder offset the geometry follows (``calibration.offset_rates``, 6, m/s; the
published offsets are those at ``calibration.last_update_stamp``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from ..model.geometry import DEFAULT_PULLEY_AXIS, Geometry

# The parameters the node publishes from its estimate: every name under these prefixes.
PUBLISHED_PREFIXES = ("geometry.", "calibration.", "candidate.")
GEOMETRY_NAMES = (
    "geometry.base_attachments",
    "geometry.platform_attachments",
    "geometry.cable_offsets",
    "geometry.inclinometer_gamma",
    "geometry.inclinometer_bias",
    "geometry.inclinometer_scale",
    "geometry.pulley_radii",
    "geometry.pulley_axes",
)


def geometry_values(geometry: Geometry, prefix: str = "geometry.") -> dict[str, Any]:
    m = geometry.n_cables
    return {
        f"{prefix}base_attachments": geometry.base.ravel().tolist(),
        f"{prefix}platform_attachments": geometry.platform.ravel().tolist(),
        f"{prefix}cable_offsets": geometry.offsets.tolist(),
        f"{prefix}inclinometer_gamma": float(geometry.gamma),
        f"{prefix}inclinometer_bias": geometry.inclinometer_bias.tolist(),
        f"{prefix}inclinometer_scale": geometry.inclinometer_scale.tolist(),
        f"{prefix}pulley_radii": (geometry.pulley_radii if geometry.has_pulleys else np.zeros(m)).tolist(),
        f"{prefix}pulley_axes": (geometry.pulley_axes if geometry.has_pulleys else np.tile(DEFAULT_PULLEY_AXIS, (m, 1)))
        .ravel()
        .tolist(),
    }


def geometry_from_values(values: dict[str, Any], prefix: str = "geometry.") -> Geometry:
    """The geometry of published values (radii all 0 or absent: the point-anchor model)."""
    offsets = values[f"{prefix}cable_offsets"]
    m = len(offsets)
    radii = np.asarray(values.get(f"{prefix}pulley_radii", np.zeros(m)), dtype=float)  # absent from older files
    pulleys = bool(np.any(radii > 0))
    return Geometry(
        np.reshape(values[f"{prefix}base_attachments"], (m, 3)),
        np.reshape(values[f"{prefix}platform_attachments"], (m, 3)),
        offsets,
        values[f"{prefix}inclinometer_gamma"],
        values.get(f"{prefix}inclinometer_bias", [0.0, 0.0]),  # absent from files written before them
        values.get(f"{prefix}inclinometer_scale", [1.0, 1.0]),
        radii if pulleys else None,
        np.reshape(values.get(f"{prefix}pulley_axes", np.tile(DEFAULT_PULLEY_AXIS, m)), (m, 3)) if pulleys else None,
    )


NOT_AVAILABLE = -1.0  # published for a figure that is not available (the engine's NaN or inf)
# The standard deviations, in the order of the vector: the axes are not estimated (none).
STD_NAMES = tuple(
    name.replace("geometry.", "calibration.std.") for name in GEOMETRY_NAMES if name != "geometry.pulley_axes"
)
_RADII_STD = "calibration.std.pulley_radii"


def std_from_values(values: dict[str, Any], geometry: Geometry | None = None) -> np.ndarray:
    """The standard deviations ``calibration.std.*`` as one vector in the order of
    :meth:`Geometry.to_vector` of ``geometry`` (by default the one the values publish; the
    radii's only for a geometry with pulleys), metres, radians; :data:`NOT_AVAILABLE` read
    back as NaN."""
    if geometry is None:
        geometry = geometry_from_values(values)
    names = [n for n in STD_NAMES if n != _RADII_STD or geometry.has_pulleys]
    std = np.concatenate([np.ravel(np.asarray(values[name], dtype=float)) for name in names if name in values])
    return np.where(std == NOT_AVAILABLE, np.nan, std)


def _finite(x: float) -> float:
    """ROS parameters carry NaN, but YAML readers and controllers prefer a plain number:
    :data:`NOT_AVAILABLE` stands for "not available" in these non-negative figures."""
    return float(x) if np.isfinite(x) else NOT_AVAILABLE


def published_values(state, message: str = "") -> dict[str, Any]:
    """Every published parameter for a :class:`calibrator.CalibrationState`."""
    std = np.where(np.isfinite(state.std), state.std, NOT_AVAILABLE)
    lay = state.geometry.layout
    values = geometry_values(state.geometry)
    values.update(
        {
            "calibration.status": state.status,
            "calibration.message": message,
            "calibration.residual_rms_cable": _finite(state.residual_rms_cable),
            "calibration.residual_rms_tilt": _finite(state.residual_rms_tilt),
            "calibration.nominal_residual_rms_cable": _finite(state.nominal_rms_cable),
            "calibration.nominal_residual_rms_tilt": _finite(state.nominal_rms_tilt),
            "calibration.chi2_dof": _finite(state.chi2_dof),
            "calibration.poses_used": int(state.poses_used),
            "calibration.condition_number": _finite(state.condition_number),
            "calibration.last_update_stamp": float(state.updated_at),
            "calibration.updates": int(state.updates),
            "calibration.noise.cable": _finite(state.noise[0]),
            "calibration.noise.inclinometer_1": _finite(state.noise[1]),
            "calibration.noise.inclinometer_2": _finite(state.noise[2]),
            "calibration.changes_detected": int(state.changes_detected),
            "calibration.last_change_stamp": float(state.last_change_stamp),
            "calibration.last_change": state.last_change,
            "calibration.offset_rates": np.asarray(state.offset_rates, dtype=float).tolist(),
            "calibration.std.base_attachments": std[lay.base].tolist(),
            "calibration.std.platform_attachments": std[lay.platform].tolist(),
            "calibration.std.cable_offsets": std[lay.offsets].tolist(),
            "calibration.std.inclinometer_gamma": float(std[lay.gamma]),
            "calibration.std.inclinometer_bias": std[lay.bias].tolist(),
            "calibration.std.inclinometer_scale": std[lay.scale].tolist(),
            # A point anchor has no radius to estimate: 0, as for any parameter held fixed.
            "calibration.std.pulley_radii": (
                std[lay.radii] if lay.radii is not None else np.zeros(lay.n_cables)
            ).tolist(),
        }
    )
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
    return candidate_values(cal.state, held.state, held.decision, cal.convention.free_indices)


def _blank(value):
    """A figure not available, in its type (a count is 0)."""
    if isinstance(value, list):
        return [NOT_AVAILABLE] * len(value)
    return 0 if isinstance(value, int) else NOT_AVAILABLE
