"""The node's state on disk (JSON): the accepted geometry and the window, saved atomically
and restored at start. A state belongs to one robot configuration: its file names the robot
and a fingerprint of what the estimate depends on (nominal geometry, frame convention, cable
joints); another robot's or another configuration's state is refused.

The file holds :class:`CalibrationState` field by field and each window :class:`RestPose`
sensor by sensor (each sensor's values, sigmas and counts under its
:attr:`~..model.sensors.Sensor.record_fields`: ``readings``, ``sigma_readings``,
``n_lengths`` for the cables, ``tilts``, ``sigma_tilts``, ``n_tilts`` for the
inclinometers), and, while the loop recovers from a change of the robot, that change (the
geometry before it, the poses before it, what its resolution freed), so that a restart
resumes there; under the fields' names: the geometry as its parameter vector, arrays and
tuples as lists. A figure
that is not available (NaN in the engine) is written as JSON ``null`` and read back as NaN.
Files of format 1 written before that (``NaN`` tokens, ``-1`` for a standard deviation not
available, no ``nominal_rms_*``) still load, and so do those that held the residual RMS in a
field per sensor (``residual_rms_cable``, ``nominal_rms_tilt`` ...: now one mapping by the
sensor's ``rms_name``, ``residual_rms`` and ``nominal_rms``), and those written before the inclinometer
bias and scale were parameters (a 43-vector geometry and std): their geometry loads with
bias 0 and scale 1, whose standard deviations are not available (NaN).
"""

from __future__ import annotations

import hashlib
import json
import math
import types
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Union, get_args, get_origin, get_type_hints

import numpy as np

from ..online.loop_types import CalibrationState, Recovery
from ..online.change_detection import Change
from .settings import Settings
from ..errors import StateError
from ..model.geometry import N_PARAMS, N_PARAMS_V1, Geometry
from ..model.sensors import default_sensors
from .atomic import atomic_write
from ..online.rest_poses import RestPose

FORMAT = 1
DEFAULT_STRUCTURE = default_sensors().structure  # the cables and two inclinometers: no mark in the fingerprint

# State fields the first files of format 1 lack: they load as their defaults.
_OPTIONAL = frozenset(
    {
        "nominal_rms",
        "noise",
        "offset_rates",
        "changes_detected",
        "last_change_stamp",
        "last_change",
    }
)
# Rest-pose fields of robots with elastic cables (absent from older files: None).
_POSE_OPTIONAL = ("tensions", "stretch")


def _shapes(nominal: Geometry) -> dict[str, tuple[int, ...]]:
    """Shapes of the array fields for a robot like ``nominal`` (a geometry is its vector:
    47 entries for the 6-cable robot)."""
    m, p = nominal.n_cables, nominal.layout.n_params
    shapes = {
        "geometry": (p,),
        "std": (p,),
        "noise": (len(nominal.sensors.noise_groups),),
        "tensions": (m,),
        "stretch": (m,),
        "offset_rates": (m,),
    }
    for sensor in nominal.sensors.all:
        values, sigmas, _ = sensor.record_fields
        shapes[values] = shapes[sigmas] = (sensor.rows,)
    return shapes


def pose_record_fields(sensors) -> tuple[str, ...]:
    """The keys of a window pose in the file, for ``sensors``: its span, each sensor's
    values, then sigmas, then counts, and the cables' tensions and stretch."""
    fields_ = [f for k in range(3) for f in (s.record_fields[k] for s in sensors.all)]
    return ("start", "end", *fields_, *_POSE_OPTIONAL)


# What a 43-vector of the files before the inclinometer bias and scale lacks: bias1 bias2
# scale1 scale2 of the geometry (no error: 0, 0, 1, 1), and their standard deviations (NaN).
_V1_GEOMETRY_TAIL = (0.0, 0.0, 1.0, 1.0)
_V1_STD_TAIL = (float("nan"),) * 4


def fingerprint(settings: Settings) -> str:
    """Hash of the settings a saved estimate depends on."""
    keys = (
        "robot.name",
        "robot.cable_joints",
        "nominal.base_attachments",
        "nominal.platform_attachments",
        "nominal.cable_offsets",
        "nominal.inclinometer_gamma",
        "convention.base_origin",
        "convention.base_x_axis",
        "convention.platform_origin",
    )
    # The nominal inclinometer bias and scale count only when set (not no error), so that the
    # states saved before they were settings keep their fingerprint.
    # So do the pulleys and the cable stiffness (robots with pulleys or elastic cables).
    m = len(settings["robot.cable_joints"])
    defaults = (
        ("nominal.inclinometer_bias", [0.0, 0.0]),
        ("nominal.inclinometer_scale", [1.0, 1.0]),
        ("nominal.pulley_radii", [0.0] * m),
        ("nominal.pulley_axes", [0.0, 0.0, 1.0] * m),
        ("robot.cable_stiffness", [0.0] * m),
    )
    later = [(k, settings[k]) for k, none in defaults if list(settings[k]) != none]
    # Other sensors than two inclinometers: the set, and the points that fix its gauge.
    structure = settings.sensors().structure
    if structure[1:] != DEFAULT_STRUCTURE[1:]:
        later.append(("sensors", [list(map(str, kind)) for kind in structure]))
        later += [
            (k, settings[k])
            for k in ("convention.base_plane", "convention.platform_x_axis", "convention.platform_plane")
        ]
    blob = json.dumps([settings[k] for k in keys] + ([later] if later else []), sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def _encode(value: Any) -> Any:
    """A field's value as JSON: a geometry as its vector, arrays and tuples as lists, a
    non-finite float as None (null)."""
    if isinstance(value, Geometry):
        value = value.to_vector()
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return [_encode(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _encode(v) for k, v in value.items()}
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def _record(obj) -> dict[str, Any]:
    """A dataclass instance as a JSON object, field by field."""
    return {f.name: _encode(getattr(obj, f.name)) for f in fields(obj)}


def _float(name: str, raw: Any) -> float:
    if raw is None:
        return float("nan")
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise ValueError(f"{name} must be a number, got {raw!r}")
    return float(raw)


def _value(name: str, kind: Any, raw: Any, nominal: Geometry) -> Any:
    """The field ``name`` of type ``kind`` from its JSON value (arrays shaped for a robot
    like ``nominal``; its pulley axes, not in the vector, go with a geometry)."""
    if get_origin(kind) in (Union, types.UnionType) and type(None) in get_args(kind):  # optional: null is None
        if raw is None:
            return None
        kind = next(a for a in get_args(kind) if a is not type(None))
    if kind is Geometry or kind is np.ndarray:
        shape = _shapes(nominal)["geometry" if kind is Geometry else name]
        if not isinstance(raw, list):
            raise ValueError(f"{name} must be a list, got {raw!r}")
        array = np.array([_float(name, v) for v in raw], dtype=float)
        if shape == (N_PARAMS,) and array.shape == (N_PARAMS_V1,):  # a file from before the inclinometer errors
            array = np.concatenate([array, _V1_GEOMETRY_TAIL if kind is Geometry else _V1_STD_TAIL])
        if array.shape != shape:
            raise ValueError(f"{name} has {array.size} values, expected {int(np.prod(shape))}")
        return nominal.with_vector(array) if kind is Geometry else array
    if kind is float:
        return _float(name, raw)
    if kind is int:
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise ValueError(f"{name} must be an integer, got {raw!r}")
        return raw
    if kind is str:
        if not isinstance(raw, str):
            raise ValueError(f"{name} must be a string, got {raw!r}")
        return raw
    if get_origin(kind) is dict:  # figures by name (dict[str, float])
        if not isinstance(raw, dict):
            raise ValueError(f"{name} must be an object, got {raw!r}")
        return {str(k): _float(f"{name}.{k}", v) for k, v in raw.items()}
    if get_origin(kind) is tuple:
        args = get_args(kind)
        if not isinstance(raw, list) or len(raw) != len(args):
            raise ValueError(f"{name} must be a list of {len(args)} values, got {raw!r}")
        return tuple(_value(name, t, r, nominal) for t, r in zip(args, raw))
    raise TypeError(f"{name}: no JSON form for {kind!r}")  # pragma: no cover - a new field type


# The state's per-sensor figures: one mapping by rms_name, once a field per sensor.
_RMS_FIELDS = {"residual_rms": "residual_rms_", "nominal_rms": "nominal_rms_"}


def _rms_mappings(record: Any) -> Any:
    """A state record with the per-sensor RMS fields of older files (``residual_rms_cable``,
    ``nominal_rms_tilt`` ...) gathered into the mappings ``residual_rms`` and ``nominal_rms``
    by the sensor's ``rms_name``; a record of today's files as it is."""
    if not isinstance(record, dict) or "residual_rms" in record:
        return record
    out = dict(record)
    for mapping, prefix in _RMS_FIELDS.items():
        old = {k: k.removeprefix(prefix) for k in record if k.startswith(prefix)}
        if old:
            out[mapping] = {name: out.pop(key) for key, name in old.items()}
    return out


def _from_record(cls: type, record: Any, nominal: Geometry, optional: frozenset = frozenset()):
    """An instance of the dataclass ``cls`` from its JSON object (see :func:`_record`) of a
    robot like ``nominal``; fields in ``optional`` may be missing and take their defaults."""
    if not isinstance(record, dict):
        raise ValueError(f"a {cls.__name__} must be an object, got {type(record).__name__}")
    hints = get_type_hints(cls)
    kwargs = {}
    for f in fields(cls):
        if f.name in record:
            kwargs[f.name] = _value(f.name, hints[f.name], record[f.name], nominal)
        elif f.name not in optional:
            raise ValueError(f"{cls.__name__} field {f.name!r} is missing")
    return cls(**kwargs)


def _recovery_record(recovery: Recovery) -> dict[str, Any]:
    """A change being recovered from, as JSON: the change found, the geometry before it with
    its standard deviations, the archived poses, and what its resolution freed."""
    c = recovery.change
    return {
        "since": _encode(c.since),
        "found_at": _encode(c.found_at),
        "poses": int(c.poses),
        "statistic": _encode(c.statistic),
        "threshold": _encode(c.threshold),
        "text": recovery.text,
        "before": _encode(recovery.before),
        "before_std": _encode(recovery.before_std),
        "archived": [_pose_record(p, recovery.before.sensors) for p in recovery.archived],
        "resolved": bool(recovery.resolved),
        "release": [int(i) for i in recovery.release],
        "prior_mean": _encode(recovery.prior_mean) if recovery.prior_mean is not None else None,
        "named": recovery.named,
    }


def _recovery_from(record: Any, nominal: Geometry) -> Recovery:
    if not isinstance(record, dict):
        raise ValueError("the recovery must be an object")
    change = Change(
        since=_value("since", float, record["since"], nominal),
        found_at=_value("found_at", float, record["found_at"], nominal),
        poses=_value("poses", int, record["poses"], nominal),
        statistic=_value("statistic", float, record["statistic"], nominal),
        threshold=_value("threshold", float, record["threshold"], nominal),
        named=(),
    )
    release = record["release"]
    if not isinstance(release, list) or not all(
        isinstance(i, int) and 0 <= i < nominal.layout.n_params for i in release
    ):
        raise ValueError(f"release must be a list of parameter indices, got {release!r}")
    archived = record["archived"]
    if not isinstance(archived, list):
        raise ValueError("the archived poses must be a list")
    mean = record.get("prior_mean")
    return Recovery(
        change=change,
        before=_value("before", Geometry, record["before"], nominal),
        before_std=_value("std", np.ndarray, record["before_std"], nominal),
        archived=tuple(_pose(w, nominal) for w in archived),
        text=_value("text", str, record["text"], nominal),
        resolved=bool(record["resolved"]),
        release=tuple(release),
        prior_mean=_value("prior_mean", Geometry, mean, nominal) if mean is not None else None,
        named=_value("named", str, record.get("named", ""), nominal),
    )


def save_state(
    path: str | Path,
    settings: Settings,
    state: CalibrationState,
    window: list[RestPose],
    recovery: Recovery | None = None,
) -> None:
    """Write the state, the window and the change being recovered from (if any)."""
    data = {
        "format": FORMAT,
        "robot": settings["robot.name"],
        "fingerprint": fingerprint(settings),
        "state": _record(state),
        "window": [_pose_record(p, state.geometry.sensors) for p in window],
        "recovery": _recovery_record(recovery) if recovery is not None else None,
    }
    # JSON, not YAML: the node writes this after every update, and Python's YAML writer takes
    # tens of milliseconds for a full window, time the sensor callbacks would wait for.
    # allow_nan=False: every non-finite figure was written as null, and NaN is not JSON.
    atomic_write(path, json.dumps(data, indent=1, allow_nan=False))


def load_state(path: str | Path, settings: Settings) -> tuple[CalibrationState, list[RestPose]]:
    """The saved state and window; :class:`StateError` if the file is corrupt or belongs to
    another robot configuration."""
    saved = load_saved(path, settings)
    return saved.state, saved.window


@dataclass(frozen=True)
class Saved:
    """What a state file holds: the state, the window, and the change being recovered from
    (None: none, or a file from before change detection)."""

    state: CalibrationState
    window: list
    recovery: Recovery | None = None


def _pose_record(pose: RestPose, sensors) -> dict[str, Any]:
    """A window pose as a JSON object, sensor by sensor (see the module docstring)."""
    record: dict[str, Any] = {"start": _encode(pose.start), "end": _encode(pose.end)}
    for k, part in enumerate((pose.values, pose.sigmas, pose.counts)):
        for sensor, rows in zip(sensors.all, sensors.row_slices):
            name = sensor.record_fields[k]
            if k == 2 and sensor is sensors.cables:  # the cables' count: the fewest over the cables
                record[name] = int(part[rows].min())
            else:
                record[name] = _encode(part[rows])
    record.update({f: _encode(getattr(pose, f)) for f in _POSE_OPTIONAL})
    return record


def _counts(name: str, raw: Any, rows: int) -> list[int]:
    if not isinstance(raw, list) or len(raw) != rows:
        raise ValueError(f"{name} must be a list of {rows} values, got {raw!r}")
    return [_value(name, int, r, None) for r in raw]


def _pose(record: Any, nominal: Geometry) -> RestPose:
    if not isinstance(record, dict):
        raise ValueError(f"a RestPose must be an object, got {type(record).__name__}")
    sensors, shapes = nominal.sensors, _shapes(nominal)
    for name in pose_record_fields(sensors)[: -len(_POSE_OPTIONAL)]:
        if name not in record:
            raise ValueError(f"RestPose field {name!r} is missing")
    parts = []
    for k in range(3):
        part = []
        for sensor in sensors.all:
            name = sensor.record_fields[k]
            if k < 2:
                part.append(_value(name, np.ndarray, record[name], nominal))
            elif sensor is sensors.cables:
                part.append([_value(name, int, record[name], nominal)] * sensor.rows)
            else:
                part.append(_counts(name, record[name], shapes[sensor.record_fields[0]][0]))
        parts.append(np.concatenate(part))
    values, sigmas, counts = parts
    start, end = _value("start", float, record["start"], nominal), _value("end", float, record["end"], nominal)
    optional = {
        f: _value(f, np.ndarray, record[f], nominal) if record.get(f) is not None else None for f in _POSE_OPTIONAL
    }
    if not np.all(np.isfinite(values)) or not np.all(np.isfinite(sigmas)) or np.any(sigmas <= 0):
        raise ValueError("a window pose holds non-finite or non-positive values")
    if not (math.isfinite(start) and math.isfinite(end) and start <= end):
        raise ValueError(f"a window pose has a bad span {start!r} .. {end!r}")
    return RestPose(start, end, values, sigmas, counts.astype(int), nominal.n_cables, **optional)


def load_saved(path: str | Path, settings: Settings) -> Saved:
    """:func:`load_state`, with the change being recovered from."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError, UnicodeDecodeError) as err:
        raise StateError(f"state file {path} cannot be read: {err}") from err
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise StateError(f"state file {path} is not a cable_calibration state (format {FORMAT})")
    if data.get("robot") != settings["robot.name"]:
        raise StateError(f"state file {path} belongs to robot {data.get('robot')!r}, not {settings['robot.name']!r}")
    if data.get("fingerprint") != fingerprint(settings):
        raise StateError(
            f"state file {path} was saved for another configuration of {settings['robot.name']!r} (nominal geometry, "
            "convention or joints differ)"
        )
    try:
        if "state" not in data or "window" not in data:
            raise ValueError("it has no 'state' or no 'window'")
        nominal = settings.nominal()
        state = _from_record(CalibrationState, _rms_mappings(data["state"]), nominal, _OPTIONAL)
        if np.any(state.std < 0):  # files of format 1 wrote -1 for "not available"
            state = replace(state, std=np.where(state.std < 0, np.nan, state.std))
        if not isinstance(data["window"], list):
            raise ValueError("the window must be a list of poses")
        window = [_pose(w, nominal) for w in data["window"]]
        recovery = _recovery_from(data["recovery"], nominal) if data.get("recovery") is not None else None
    except (KeyError, TypeError, ValueError, IndexError) as err:
        raise StateError(f"state file {path} is corrupt: {err}") from err
    return Saved(state, window, recovery)
