"""Validated settings and the engine objects they describe.

:class:`Settings` takes the values of a params file (or the node's parameters), checks each
against its declaration in the one settings table (:mod:`.settings_table`: type, bounds, the
per-cable lists), the relations between them and the nominal geometry in its frame
convention, refuses names no one knows, and builds the engine objects (the calibrator's
config, the rest-pose settings, the identification options, ...). Cable numbers in settings
are 1-based, as on the robot; the engine's indices are 0-based.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, GeometryError
from ..estimation.identifiability import refusal
from ..estimation.identification import IdentificationOptions
from ..estimation.priors import prior_of
from ..model.geometry import FrameConvention, Geometry, to_convention
from ..model.robot import Noise, Physics, Workspace
from ..model.sensors import KINDS, SensorSet
from ..model.sensors.cables import Cables
from ..model.sensors.table import ordered
from ..online.acceptance import AcceptanceRules
from ..online.change_detection import ChangeSettings
from ..online.loop_types import CalibratorConfig, Schedule
from ..online.rest_poses import RestSettings
from ..online.window import WindowSettings
from ..planning.guidance import GuidanceSettings
from ..setting import Setting, declared, field_name
from .params_files import NODE_NAME, read_params_file
from .settings_table import ANY_LENGTH, BY_NAME, DEFAULTS, MIN_CABLES, PER_CABLE, refuse_unknown, unknown_names

__all__ = ["NODE_NAME", "Settings"]

# The points of the frame convention, in the order of FrameConvention's fields (cable numbers).
CONVENTION_SETTINGS = (
    "convention.base_origin",
    "convention.base_x_axis",
    "convention.platform_origin",
    "convention.base_plane",
    "convention.platform_x_axis",
    "convention.platform_plane",
)


def _coerce(setting: Setting, value: Any) -> Any:
    """Check ``value`` against the setting's type (taken from its default) and bounds."""
    default, name = setting.default, setting.name
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{name} must be true or false, got {value!r}")
    elif isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name} must be an integer, got {value!r}")
    elif isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{name} must be a finite number ({setting.unit or 'no unit'}), got {value!r}")
        value = float(value)
    elif isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{name} must be a string, got {value!r}")
    elif isinstance(default, list):
        per = PER_CABLE.get(name)
        if per is not None:
            if not isinstance(value, (list, tuple)) or len(value) % per or len(value) < per * MIN_CABLES:
                raise ConfigError(
                    f"{name} must be a list of {per} value(s) per cable, at least {MIN_CABLES} cables, got {value!r}"
                )
        elif not isinstance(value, (list, tuple)) or (len(value) != len(default) and name not in ANY_LENGTH):
            raise ConfigError(f"{name} must be a list of {len(default)} values, got {value!r}")
        if isinstance(default[0], str):
            if not all(isinstance(v, str) for v in value):
                raise ConfigError(f"{name} must hold strings, got {value!r}")
            value = list(value)
        else:
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value):
                raise ConfigError(f"{name} must hold finite numbers, got {value!r}")
            value = [float(v) for v in value]
    else:  # pragma: no cover - a table bug
        raise ConfigError(f"{name}: unsupported setting type")
    why = setting.bound_error(value)
    if why is not None:
        raise ConfigError(why)
    return value


def _build(cls: type, section: str, values: dict[str, Any], **extra: Any):
    """An engine object of ``cls`` from the section's settings (plus ``extra`` fields)."""
    kwargs = {field_name(cls, s.name): values[s.name] for s in declared(cls, section)}
    for key, value in kwargs.items():
        if isinstance(value, list):
            kwargs[key] = tuple(value)
    return cls(**kwargs, **extra)


class Settings:
    """Validated settings (``values``: dotted name -> value), and the engine objects they
    describe. Unknown names are ignored (``geometry.*``, ``use_sim_time`` belong to others)
    unless ``strict``; a params file's are refused (:meth:`from_file`). Raises
    :class:`ConfigError` with the offending name."""

    def __init__(self, values: dict[str, Any] | None = None, *, strict: bool = False):
        merged = dict(DEFAULTS)
        for name, value in (values or {}).items():
            setting = BY_NAME.get(name)
            if setting is None:
                if strict:
                    raise unknown_names([name])
                continue
            merged[name] = _coerce(setting, value)
        self.values = merged
        self._defaulted = {k for k in PER_CABLE if k not in (values or {})}
        self._check()

    @classmethod
    def from_file(cls, path: str | Path | None) -> "Settings":
        """The settings of a params file (None: the defaults); a name no one knows is refused
        (:func:`refuse_unknown`), the node's published parameters and rclpy's are left alone."""
        if not path:
            return cls({})
        values = read_params_file(path)
        try:
            refuse_unknown(values)
        except ConfigError as err:
            raise ConfigError(f"params file {path}: {err}") from err
        return cls(values)

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def _check(self) -> None:
        """What single settings' bounds cannot say: relations between settings."""
        v = self.values
        joints = v["robot.cable_joints"]
        if len(set(joints)) != len(joints) or any(not j for j in joints):
            raise ConfigError(f"robot.cable_joints must be {len(joints)} distinct names, got {joints}")
        m = len(joints)
        for name, per in PER_CABLE.items():
            if len(v[name]) != per * m:
                raise ConfigError(
                    f"{name} holds {len(v[name])} values, robot.cable_joints names {m} cables: {per * m} expected"
                    + (
                        " (the 6-cable default is kept unless the params file sets it)"
                        if name in self._defaulted
                        else ""
                    )
                )
        for name in CONVENTION_SETTINGS:
            if v[name] > m:
                raise ConfigError(f"{name} must be a cable number 1..{m}, got {v[name]}")
        if not v["robot.tension_min"] < v["robot.tension_max"]:
            raise ConfigError("robot.tension_min must be below robot.tension_max")
        self.sensors()  # (its own relations: two inclinometers on one axis of one topic)
        if not v["window.min_poses"] <= v["window.size"]:
            raise ConfigError(
                f"window.min_poses must be at most window.size, got {v['window.min_poses']} > {v['window.size']}"
            )
        # The checks left to engine objects: the nominal geometry itself (unit pulley axes,
        # gamma) and its frame convention (points that define the frame), and whether the
        # sensors configured can calibrate it at all. Every other engine object's own checks
        # are the table's bounds and choices, checked above.
        try:
            nominal = self.nominal()
        except GeometryError as err:  # (the convention's points; the geometry's own is a ConfigError)
            raise ConfigError(str(err)) from err
        why = refusal(nominal, self.convention(), self.workspace())
        if why is not None:
            raise ConfigError(f"these sensors cannot calibrate the robot: {why}")

    # --- engine objects ---------------------------------------------------------------
    def sensors(self) -> SensorSet:
        """The sensors configured: the cables and every other kind of the table whose
        settings configure one (the inclinometers: each whose topic is set)."""
        v = self.values
        m = len(v["robot.cable_joints"])
        pulleys = bool(np.any(np.asarray(v["nominal.pulley_radii"], dtype=float) > 0))
        cables = _build(Cables, "", v, n_cables=m, pulleys=pulleys)
        others = [_build(kind, "", v).configured() for kind in KINDS if kind is not Cables]
        others = [s for s in others if s is not None]
        shared = set(v["robot.swivel_joints"]) & set(v["robot.cable_joints"])
        if shared:
            raise ConfigError(f"robot.swivel_joints and robot.cable_joints share the names {sorted(shared)}")
        why = next((w for w in (s.mismatch(cables) for s in others) if w), None)
        if why is not None:
            raise ConfigError(why)
        return SensorSet(cables, ordered(others))

    def nominal(self) -> Geometry:
        """The nominal geometry, measured by the sensors configured (their nominal values:
        the inclinometers' gamma, biases and scales), moved into the frame convention (a
        no-op when the params file already gives it so, as ``config/paper_robot.yaml`` does)."""
        v = self.values
        m = len(v["robot.cable_joints"])
        radii = np.asarray(v["nominal.pulley_radii"], dtype=float)
        pulleys = bool(np.any(radii > 0))  # all 0: the point-anchor model (and its parameter vector)
        try:
            raw = Geometry(
                np.reshape(v["nominal.base_attachments"], (m, 3)),
                np.reshape(v["nominal.platform_attachments"], (m, 3)),
                v["nominal.cable_offsets"],
                radii if pulleys else None,
                np.reshape(v["nominal.pulley_axes"], (m, 3)) if pulleys else None,
                self.sensors(),
            )
        except ValueError as err:
            raise ConfigError(f"nominal geometry: {err}") from err
        return to_convention(raw, self.convention())

    def stiffness(self) -> np.ndarray | None:
        """The cables' stiffness EA (m,, newtons), or None when every cable is rigid."""
        k = np.asarray(self.values["robot.cable_stiffness"], dtype=float)
        return k if np.any(k > 0) else None

    def convention(self) -> FrameConvention:
        v = self.values
        try:
            return FrameConvention(*(v[name] - 1 for name in CONVENTION_SETTINGS))
        except ValueError as err:
            raise ConfigError(f"{' / '.join(CONVENTION_SETTINGS)}: {err}") from err

    def physics(self) -> Physics:
        return _build(Physics, "robot", self.values)

    def workspace(self) -> Workspace:
        return _build(Workspace, "robot", self.values)

    def noise(self) -> Noise:
        """The per-sample noise the sensors are set to (what the simulator's world has)."""
        return Noise.of(self.sensors())

    def rest(self) -> RestSettings:
        return _build(RestSettings, "rest", self.values)

    def identification_options(self) -> IdentificationOptions:
        return _build(IdentificationOptions, "identification", self.values, prior=prior_of(self.nominal()))

    def acceptance(self) -> AcceptanceRules:
        return _build(AcceptanceRules, "acceptance", self.values)

    def guidance(self) -> GuidanceSettings:
        return _build(GuidanceSettings, "guidance", self.values)

    def calibrator_config(self) -> CalibratorConfig:
        """The calibration loop's configuration, as plain engine objects."""
        nominal = self.nominal()
        return CalibratorConfig(
            nominal=nominal,
            convention=self.convention(),
            home=self.workspace().home(nominal),
            rest=self.rest(),
            window=_build(WindowSettings, "window", self.values),
            schedule=_build(Schedule, "identification", self.values),
            options=self.identification_options(),
            rules=self.acceptance(),
            change=_build(ChangeSettings, "change", self.values),
            stiffness=self.stiffness(),
            physics=self.physics(),
        )

    # --- edges ------------------------------------------------------------------------
    def state_file(self) -> Path:
        """The state file: ``state.file``, or the default under ``$ROS_HOME`` (``~/.ros``)."""
        if self.values["state.file"]:
            return Path(self.values["state.file"]).expanduser()
        home = Path(os.environ.get("ROS_HOME", Path.home() / ".ros")).expanduser()
        return home / "cable_calibration" / f"{self.values['robot.name']}.state.json"

    def params_output(self) -> Path:
        """Where ``~/save`` writes: ``state.params_file``, or beside the state file."""
        if self.values["state.params_file"]:
            return Path(self.values["state.params_file"]).expanduser()
        return self.state_file().with_name(f"{self.values['robot.name']}.geometry.yaml")

    def report_output(self) -> Path:
        """Where ``~/save`` writes the report: ``state.report_dir``, or beside the params file."""
        if self.values["state.report_dir"]:
            return Path(self.values["state.report_dir"]).expanduser()
        return self.params_output().with_name(f"{self.values['robot.name']}.report")
