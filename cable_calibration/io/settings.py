"""Settings: one schema shared by the params files, the node's declared parameters and replay.

Every setting has a dotted name, a default (whose type is the setting's type), a unit and a
meaning. A ROS params file (``node: {ros__parameters: {...}}``, nested maps for the dots) is
read into the same flat dictionary the node gets from its parameters, and
:class:`Settings` turns it into the engine's objects. Cable numbers in settings are 1-based,
as on the robot; the engine's indices are 0-based.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..errors import ConfigError
from ..model.geometry import FrameConvention, Geometry, to_convention
from ..online.acceptance import AcceptanceRules
from ..estimation.identification import IdentificationOptions, Prior
from ..online.rest_poses import RestSettings
from ..model.paper_robot import NOMINAL_BASE, NOMINAL_PLATFORM
from ..model.robot import Noise, Physics, Workspace

NODE_NAME = "cable_calibration"


@dataclass(frozen=True)
class Setting:
    name: str
    default: Any
    unit: str
    description: str


SCHEMA: tuple[Setting, ...] = (
    Setting("robot.name", "paper_robot", "", "Name of the robot configuration; a saved state of another robot is refused."),
    Setting("robot.cable_joints", [f"cable_{i}" for i in range(1, 7)], "", "JointState names of cables 1..6, in cable order."),
    Setting("robot.home_depth", 0.8, "m", "Home pose: platform centroid this far under the base centroid (seeds the first pose solve)."),
    Setting("robot.home_yaw", float(np.deg2rad(-60.0)), "rad", "Home pose: rotation of the platform about the vertical."),
    Setting("robot.mass", 5.0, "kg", "Platform mass, for the static cable tensions."),
    Setting("robot.center_of_mass", [0.1286, 0.0743, -0.05], "m", "Platform centre of mass in frame B."),
    Setting("robot.tension_min", 1.0, "N", "A pose is feasible only if every cable pulls with at least this."),
    Setting("robot.tension_max", 500.0, "N", "... and at most this."),
    Setting("nominal.base_attachments", NOMINAL_BASE.ravel().tolist(), "m", "Nominal a_i, x1 y1 z1 ... x6 y6 z6, base frame A (z up)."),
    Setting("nominal.platform_attachments", NOMINAL_PLATFORM.ravel().tolist(), "m", "Nominal b_i, platform (inclinometer) frame B."),
    Setting("nominal.cable_offsets", [0.0] * 6, "m", "Nominal encoder offsets rho_i (true length = reading + rho_i)."),
    Setting("nominal.inclinometer_gamma", 0.0, "rad", "Nominal non-perpendicularity of the inclinometers."),
    Setting("convention.base_origin", 1, "", "Base point at the origin of A (cable number 1..6)."),
    Setting("convention.base_x_axis", 3, "", "Base point that defines A's x axis (its y is 0)."),
    Setting("convention.platform_origin", 1, "", "Platform point at the origin of B."),
    Setting("noise.cable", 1.0e-5, "m", "Standard deviation of one encoder sample."),
    Setting("noise.tilt", float(np.deg2rad(0.001)), "rad", "Standard deviation of one inclinometer sample."),
    Setting("prior.base_sigma", 0.05, "m", "Prior standard deviation of each base coordinate around the nominal (0 = no prior)."),
    Setting("prior.platform_sigma", 0.05, "m", "Prior standard deviation of each platform coordinate (0 = no prior)."),
    Setting("prior.offset_sigma", 0.05, "m", "Prior standard deviation of each encoder offset (0 = no prior)."),
    Setting("prior.gamma_sigma", 0.05, "rad", "Prior standard deviation of gamma (0 = no prior)."),
    Setting("topics.joint_states", "/joint_states", "", "sensor_msgs/JointState topic of the cable lengths (position = encoder length, m)."),
    Setting("topics.inclinometer_1", "/inclinometer_1/imu", "", "sensor_msgs/Imu topic of inclinometer 1 (its axis is x of frame B)."),
    Setting("topics.inclinometer_1_axis", "x", "", "Sensitive axis of inclinometer 1 in its Imu frame: x, y or z."),
    Setting("topics.inclinometer_2", "/inclinometer_2/imu", "", "sensor_msgs/Imu topic of inclinometer 2 (the same topic twice for a dual-axis device)."),
    Setting("topics.inclinometer_2_axis", "x", "", "Sensitive axis of inclinometer 2 in its Imu frame: x, y or z."),
    Setting("rest.length_tolerance", 1e-4, "m", "A dwell lasts while every cable stays this close to the dwell's mean."),
    Setting("rest.min_duration", 1.0, "s", "Shortest usable dwell, after settling and trimming."),
    Setting("rest.settle_time", 0.5, "s", "Dropped at the start of a dwell (the platform still swings)."),
    Setting("rest.trim_time", 0.1, "s", "Dropped at the end of a dwell (motion starting)."),
    Setting("rest.max_gap", 0.25, "s", "A pause of the cable stream longer than this ends a dwell."),
    Setting("rest.max_latency", 0.5, "s", "How long a finished dwell waits for late inclinometer samples."),
    Setting("rest.min_tilt_samples", 10, "", "Fewer inclinometer samples than this in a dwell: that sensor is silent."),
    Setting("rest.max_tilt_spread", 1e-4, "rad", "Robust spread of the tilt over a dwell above which the platform is not at rest."),
    Setting("rest.outlier_threshold", 5.0, "MAD", "Samples further than this many robust deviations from the dwell median are dropped."),
    Setting("window.size", 100, "", "Most rest poses kept for identification."),
    Setting("window.min_poses", 30, "", "Fewest poses in the window before an identification runs."),
    Setting("window.max_age_s", 604800.0, "s", "Poses older than this (stamp time) leave the window."),
    Setting("identification.period_s", 60.0, "s", "Identification re-runs this often (stamp time) when new poses came."),
    Setting("identification.max_iterations", 100, "", "Levenberg-Marquardt iteration budget."),
    Setting("identification.loss", "cauchy", "", "Residual loss: linear, huber or cauchy."),
    Setting("identification.loss_scale", 3.0, "sigma", "Robust loss threshold, in standard deviations."),
    Setting("identification.max_chi2_dof", 10.0, "", "A fit above this chi-square per degree of freedom is a poor fit."),
    Setting("identification.first_order_model", False, "", "Use the paper's first-order inclinometer model."),
    Setting("state.file", "", "", "State file (geometry and window) saved after each accepted update; empty: $ROS_HOME/cable_calibration/<robot.name>.state.json."),
    Setting("state.params_file", "", "", "Where ~/save writes the geometry as a params file; empty: beside the state file."),
    Setting("diagnostics.silent_after_s", 2.0, "s", "A topic with no message for this long (wall time) while others arrive is reported silent."),
    Setting("acceptance.holdout_fraction", 0.2, "", "Share of the window held out to validate a new estimate."),
    Setting("acceptance.max_condition", 1e5, "", "Largest condition number of the scaled identification Jacobian accepted."),
    Setting("acceptance.max_std", 5e-3, "m", "Largest standard deviation of a length accepted."),
    Setting("acceptance.max_deviation", 0.15, "m", "Largest change of a coordinate or offset from the nominal accepted."),
    Setting("acceptance.max_gamma_deviation", 0.1, "rad", "Largest change of gamma from the nominal accepted."),
    Setting("acceptance.holdout_tolerance", 2.0, "stderr", "A new estimate may score this many standard errors worse than the current on held-out poses."),
)
DEFAULTS: dict[str, Any] = {s.name: s.default for s in SCHEMA}
BY_NAME: dict[str, Setting] = {s.name: s for s in SCHEMA}


def _coerce(setting: Setting, value: Any) -> Any:
    """Check ``value`` against the setting's type (taken from its default)."""
    default, name = setting.default, setting.name
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{name} must be true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name} must be an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
            raise ConfigError(f"{name} must be a finite number ({setting.unit or 'no unit'}), got {value!r}")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{name} must be a string, got {value!r}")
        return value
    if isinstance(default, list):
        if not isinstance(value, (list, tuple)) or len(value) != len(default):
            raise ConfigError(f"{name} must be a list of {len(default)} values, got {value!r}")
        if isinstance(default[0], str):
            if not all(isinstance(v, str) for v in value):
                raise ConfigError(f"{name} must hold strings, got {value!r}")
            return list(value)
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in value):
            raise ConfigError(f"{name} must hold finite numbers, got {value!r}")
        return [float(v) for v in value]
    raise ConfigError(f"{name}: unsupported setting type")  # pragma: no cover - schema bug


def flatten(tree: dict, prefix: str = "") -> dict[str, Any]:
    """Nested maps to dotted names, as ROS does with params files."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def read_params_file(path: str | Path, node_name: str = NODE_NAME) -> dict[str, Any]:
    """The flat parameters a ROS params file gives ``node_name`` (``/**`` entries first, the
    node's own entries winning)."""
    path = Path(path)
    try:
        tree = yaml.safe_load(path.read_text())
    except OSError as err:
        raise ConfigError(f"cannot read params file {path}: {err}") from err
    except yaml.YAMLError as err:
        raise ConfigError(f"params file {path} is not valid YAML: {err}") from err
    if not isinstance(tree, dict):
        raise ConfigError(f"params file {path} must map node names to {{ros__parameters: ...}}")
    flat: dict[str, Any] = {}
    found = False
    for key in ("/**", node_name, "/" + node_name):
        entry = tree.get(key)
        if entry is None:
            continue
        if not isinstance(entry, dict) or not isinstance(entry.get("ros__parameters"), dict):
            raise ConfigError(f"params file {path}: entry {key!r} has no ros__parameters map")
        flat.update(flatten(entry["ros__parameters"]))
        found = True
    if not found:
        raise ConfigError(f"params file {path} has no entry for node {node_name!r} (nor '/**')")
    return flat


class Settings:
    """Validated settings, with the engine objects they describe."""

    def __init__(self, values: dict[str, Any] | None = None, *, strict: bool = False):
        merged = dict(DEFAULTS)
        for name, value in (values or {}).items():
            setting = BY_NAME.get(name)
            if setting is None:
                if strict:
                    raise ConfigError(f"unknown setting {name!r}")
                continue  # geometry.*, calibration.*, use_sim_time and the like belong to others
            merged[name] = _coerce(setting, value)
        self.values = merged
        self._check()

    @classmethod
    def from_file(cls, path: str | Path | None) -> "Settings":
        return cls(read_params_file(path) if path else {})

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def _check(self) -> None:
        v = self.values
        joints = v["robot.cable_joints"]
        if len(set(joints)) != 6 or any(not j for j in joints):
            raise ConfigError(f"robot.cable_joints must be 6 distinct names, got {joints}")
        for name in ("convention.base_origin", "convention.base_x_axis", "convention.platform_origin"):
            if not 1 <= v[name] <= 6:
                raise ConfigError(f"{name} must be a cable number 1..6, got {v[name]}")
        for name in ("noise.cable", "noise.tilt", "robot.mass", "robot.home_depth", "identification.loss_scale"):
            if v[name] <= 0:
                raise ConfigError(f"{name} must be positive, got {v[name]}")
        if not 0 <= v["robot.tension_min"] < v["robot.tension_max"]:
            raise ConfigError("robot.tension_min must be >= 0 and below robot.tension_max")
        for name in ("prior.base_sigma", "prior.platform_sigma", "prior.offset_sigma", "prior.gamma_sigma"):
            if v[name] < 0:
                raise ConfigError(f"{name} must be >= 0 (0 = no prior), got {v[name]}")
        if v["identification.max_iterations"] < 1:
            raise ConfigError("identification.max_iterations must be >= 1")
        for name in ("topics.inclinometer_1_axis", "topics.inclinometer_2_axis"):
            if v[name] not in ("x", "y", "z"):
                raise ConfigError(f"{name} must be x, y or z, got {v[name]!r}")
        if v["topics.inclinometer_1"] == v["topics.inclinometer_2"] and v["topics.inclinometer_1_axis"] == v["topics.inclinometer_2_axis"]:
            raise ConfigError("both inclinometers read the same axis of the same topic")
        for name in ("diagnostics.silent_after_s", "rest.length_tolerance", "rest.min_duration", "rest.max_gap", "rest.max_latency", "rest.max_tilt_spread",
                     "rest.outlier_threshold", "window.max_age_s", "identification.period_s", "acceptance.max_condition",
                     "acceptance.max_std", "acceptance.max_deviation", "acceptance.max_gamma_deviation"):
            if v[name] <= 0:
                raise ConfigError(f"{name} must be positive, got {v[name]}")
        for name in ("rest.settle_time", "rest.trim_time"):
            if v[name] < 0:
                raise ConfigError(f"{name} must be >= 0, got {v[name]}")
        if v["rest.min_tilt_samples"] < 1 or v["window.size"] < 2:
            raise ConfigError("rest.min_tilt_samples must be >= 1 and window.size >= 2")
        if not 2 <= v["window.min_poses"] <= v["window.size"]:
            raise ConfigError(f"window.min_poses must be between 2 and window.size, got {v['window.min_poses']}")
        if not 0 <= v["acceptance.holdout_fraction"] < 0.5 or v["acceptance.holdout_tolerance"] < 0:
            raise ConfigError("acceptance.holdout_fraction must be in [0, 0.5) and acceptance.holdout_tolerance >= 0")
        try:
            self.convention()
            self.nominal()
            self.identification_options()
        except ConfigError:
            raise
        except ValueError as err:
            raise ConfigError(str(err)) from err

    # --- engine objects ---------------------------------------------------------------
    def nominal(self) -> Geometry:
        """The nominal geometry, moved into the frame convention (a no-op when the params file
        already gives it so, as ``config/paper_robot.yaml`` does)."""
        v = self.values
        raw = Geometry(
            np.reshape(v["nominal.base_attachments"], (6, 3)),
            np.reshape(v["nominal.platform_attachments"], (6, 3)),
            v["nominal.cable_offsets"],
            v["nominal.inclinometer_gamma"],
        )
        return to_convention(raw, self.convention())[0]

    def convention(self) -> FrameConvention:
        v = self.values
        return FrameConvention(v["convention.base_origin"] - 1, v["convention.base_x_axis"] - 1, v["convention.platform_origin"] - 1)

    def physics(self) -> Physics:
        v = self.values
        return Physics(v["robot.mass"], tuple(v["robot.center_of_mass"]), v["robot.tension_min"], v["robot.tension_max"])

    def workspace(self) -> Workspace:
        return Workspace(home_depth=self.values["robot.home_depth"], home_yaw=self.values["robot.home_yaw"])

    def noise(self) -> Noise:
        return Noise(cable=self.values["noise.cable"], tilt=self.values["noise.tilt"])

    def prior(self) -> Prior | None:
        v = self.values
        sig = np.concatenate(
            [
                np.full(18, v["prior.base_sigma"]),
                np.full(18, v["prior.platform_sigma"]),
                np.full(6, v["prior.offset_sigma"]),
                [v["prior.gamma_sigma"]],
            ]
        )
        if not np.any(sig > 0):
            return None
        return Prior(self.nominal(), np.where(sig > 0, sig, np.inf))

    def rest(self) -> RestSettings:
        v = self.values
        return RestSettings(
            length_tolerance=v["rest.length_tolerance"],
            min_duration=v["rest.min_duration"],
            settle_time=v["rest.settle_time"],
            trim_time=v["rest.trim_time"],
            max_gap=v["rest.max_gap"],
            max_latency=v["rest.max_latency"],
            min_tilt_samples=v["rest.min_tilt_samples"],
            max_tilt_spread=v["rest.max_tilt_spread"],
            outlier_threshold=v["rest.outlier_threshold"],
            cable_noise=v["noise.cable"],
            tilt_noise=v["noise.tilt"],
        )

    def acceptance(self) -> AcceptanceRules:
        v = self.values
        return AcceptanceRules(
            holdout_fraction=v["acceptance.holdout_fraction"],
            max_condition=v["acceptance.max_condition"],
            max_std=v["acceptance.max_std"],
            max_deviation=v["acceptance.max_deviation"],
            max_gamma_deviation=v["acceptance.max_gamma_deviation"],
            holdout_tolerance=v["acceptance.holdout_tolerance"],
        )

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
        state = self.state_file()
        return state.with_name(f"{self.values['robot.name']}.geometry.yaml")

    def inclinometers(self) -> list[tuple[str, str]]:
        """(topic, axis) of inclinometers 1 and 2."""
        v = self.values
        return [(v["topics.inclinometer_1"], v["topics.inclinometer_1_axis"]), (v["topics.inclinometer_2"], v["topics.inclinometer_2_axis"])]

    def identification_options(self) -> IdentificationOptions:
        v = self.values
        return IdentificationOptions(
            max_iterations=v["identification.max_iterations"],
            loss=v["identification.loss"],
            loss_scale=v["identification.loss_scale"],
            max_chi2_dof=v["identification.max_chi2_dof"],
            first_order=v["identification.first_order_model"],
            prior=self.prior(),
        )
