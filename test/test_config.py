import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cable_calibration.model.sensors.inclinometers import errors_of
from cable_calibration.model import eight_cable_robot, paper_robot
from cable_calibration.io.params_files import flatten, read_params_file
from cable_calibration.estimation.identification import IdentificationOptions
from cable_calibration.io.settings import Settings
from cable_calibration.io.settings_table import DEFAULTS, SCHEMA, SECTIONS
from cable_calibration.model.geometry import (
    BASE_SLICE,
    BIAS_SLICE,
    GAMMA_INDEX,
    OFFSET_SLICE,
    PLATFORM_SLICE,
    SCALE_SLICE,
)
from cable_calibration.model.robot import Physics, Workspace
from cable_calibration.model.sensors import KINDS
from cable_calibration.model.sensors.cables import Cables
from cable_calibration.model.sensors.inclinometers import Inclinometers
from cable_calibration.model.sensors.mocap import Mocap
from cable_calibration.model.sensors.tracker import Tracker
from cable_calibration.model.sensors.swivels import SwivelEncoders
from cable_calibration.online.acceptance import AcceptanceRules
from cable_calibration.online.change_detection import ChangeSettings
from cable_calibration.online.loop_types import Schedule
from cable_calibration.online.rest_poses import RestSettings
from cable_calibration.online.window import WindowSettings
from cable_calibration.planning.guidance import GuidanceSettings
from cable_calibration.setting import declared, field_name
from cable_calibration.errors import ConfigError

CONFIG = Path(__file__).resolve().parents[1] / "config" / "paper_robot.yaml"


def test_bundled_params_file_sets_every_setting():
    flat = read_params_file(CONFIG)
    assert set(flat) == set(DEFAULTS)  # every setting is in the file, documented there
    settings = Settings(flat, strict=True)
    assert np.allclose(settings.nominal().to_vector(), paper_robot.nominal_geometry().to_vector())
    assert settings.convention().fixed_names[3] == "a3.y"
    assert settings.identification_options().prior is not None


def _is_int(setting):
    return isinstance(setting.default, int) and not isinstance(setting.default, bool)


def _other(setting):
    """A valid value of ``setting`` other than its default."""
    d = setting.default
    if isinstance(d, bool):
        return not d
    if setting.choices:
        return next(c for c in setting.choices if c != d)
    if _is_int(setting):
        return d + 1 if setting.high is None or d < setting.high else d - 1
    if isinstance(d, float):
        return d * 0.5 if d else 0.1
    if isinstance(d, list) and isinstance(d[0], float):
        return [0.5 * v + 0.01 for v in d]
    if isinstance(d, str):
        return d + "_b" if d else "/other"
    raise AssertionError(f"no other value for {setting.name}")  # pragma: no cover


def _outside(setting):
    """Values just outside each bound of ``setting`` (exactly an open bound, a step past a
    closed one), far outside, and a value that is not a choice."""
    step = 1 if _is_int(setting) else 1e-9
    values = []
    if setting.choices:
        values.append("w")
    if setting.low is not None:
        values += [setting.low if setting.low_open else setting.low - step, setting.low - 10]
    if setting.high is not None:
        values += [setting.high if setting.high_open else setting.high + step, setting.high + 10]
    return [v if _is_int(setting) or isinstance(v, str) else float(v) for v in values]


BOUNDED = [s for s in SCHEMA if s.low is not None or s.high is not None or s.choices]
# Settings that must move with another one to stay consistent at a bound.
COMPANIONS = {
    "window.size": {"window.min_poses": 2},
    "convention.base_x_axis": {"convention.base_origin": 3},
    "robot.tension_max": {"robot.tension_min": 0.0},
}


@pytest.mark.parametrize("setting", SCHEMA, ids=lambda s: s.name)
def test_every_default_passes_its_own_bounds(setting):
    assert setting.bound_error(setting.default) is None
    assert Settings({setting.name: setting.default}, strict=True)[setting.name] == setting.default
    assert (
        setting.description
        and setting.name.count(".") == 1
        and setting.name.split(".")[0]
        in {
            "robot",
            "nominal",
            "convention",
            "workspace",
            "topics",
            "rest",
            "window",
            "noise",
            "prior",
            "identification",
            "state",
            "diagnostics",
            "acceptance",
            "change",
            "lifecycle",
            "markers",
            "guidance",
        }
    )


def test_the_bounded_settings_are_the_expected_ones():
    # A bound lost from a declaration would silently drop its test below.
    names = {s.name for s in BOUNDED}
    assert {
        "rest.settle_time",
        "window.size",
        "window.min_poses",
        "noise.cable",
        "acceptance.holdout_fraction",
        "identification.loss",
        "topics.inclinometer_2_axis",
        "convention.base_origin",
        "robot.tension_max",
    } <= names
    assert len(BOUNDED) >= 35


@pytest.mark.parametrize("setting", BOUNDED, ids=lambda s: s.name)
def test_each_bound_is_enforced_naming_the_setting(setting):
    values = _outside(setting)
    assert values
    # A per-cable list is bounded element by element: the message names the element.
    as_given = (lambda v: [v] * len(setting.default)) if isinstance(setting.default, list) else (lambda v: v)
    for value in values:
        with pytest.raises(ConfigError, match=rf"^{re.escape(setting.name)} must be .*, got {re.escape(repr(value))}$"):
            Settings({setting.name: as_given(value)})
    # A closed bound is allowed, and just inside an open one.
    inside = []
    for bound, is_open, sign in ((setting.low, setting.low_open, 1), (setting.high, setting.high_open, -1)):
        if bound is not None:
            inside.append(
                bound + sign * 1e-6 * max(1.0, abs(bound)) if is_open else (bound if _is_int(setting) else float(bound))
            )
    inside += list(setting.choices or ())
    for value in inside:
        assert Settings({setting.name: as_given(value), **COMPANIONS.get(setting.name, {})})[setting.name] == as_given(
            value
        )


@pytest.mark.parametrize(
    "values, match",
    [
        ({"robot.tension_min": 500.0}, "robot.tension_min must be below robot.tension_max"),
        ({"robot.tension_min": 20.0, "robot.tension_max": 10.0}, "robot.tension_min must be below robot.tension_max"),
        ({"window.min_poses": 101}, "window.min_poses must be at most window.size, got 101 > 100"),
        ({"window.size": 10, "window.min_poses": 11}, "window.min_poses must be at most window.size, got 11 > 10"),
        ({"topics.inclinometer_2": "inclinometer_1/imu"}, "both inclinometers read the same axis of the same topic"),
        (
            {
                "topics.inclinometer_1": "/tilt",
                "topics.inclinometer_2": "/tilt",
                "topics.inclinometer_1_axis": "y",
                "topics.inclinometer_2_axis": "y",
            },
            "both inclinometers read the same axis of the same topic",
        ),
        ({"robot.cable_joints": ["a", "b", "c", "d", "e", ""]}, "robot.cable_joints must be 6 distinct names"),
        ({"convention.base_origin": 3}, "base_origin and base_x_axis must be different base points"),
    ],
)
def test_relations_between_settings_are_checked(values, match):
    with pytest.raises(ConfigError, match=match):
        Settings(values)


def test_consistent_relations_are_accepted():
    assert Settings({"robot.tension_min": 10.0, "robot.tension_max": 10.5}).physics().tension_max == 10.5
    assert Settings({"window.size": 12, "window.min_poses": 12}).calibrator_config().window.min_poses == 12
    # A dual-axis inclinometer: one topic, two axes.
    dual = Settings(
        {"topics.inclinometer_1": "/tilt", "topics.inclinometer_2": "/tilt", "topics.inclinometer_2_axis": "y"}
    )
    assert _inclinometers(dual) == [("/tilt", "x"), ("/tilt", "y")]
    # Two topics may use the same axis.
    assert _inclinometers(Settings({"topics.inclinometer_2_axis": "x"}))[1] == ("inclinometer_2/imu", "x")


def _inclinometers(settings):
    """(topic, axis) of each inclinometer the settings configure."""
    return [(stream.topic, dict(stream.options)["axis"]) for stream, _ in settings.sensors().streams]


def _as_given(kind):
    """The sensor of ``kind`` the settings give, configured or not: a kind whose topic is ""
    configures none, so it is read with a topic, and its topic put back as given."""

    def read(settings):
        topic = next(s.name for s in declared(kind) if s.name.startswith("topics."))
        given = settings[topic]
        sensor = Settings({**settings.values, topic: given or "/on"}).sensors().get(kind.kind)
        return replace(sensor, topic=given)

    return read


# Where the calibration loop (or the simulator) reads each engine object a section configures.
ENGINE = {
    Workspace: lambda s: s.workspace(),
    Physics: lambda s: s.physics(),
    Cables: lambda s: s.sensors().cables,  # the sensors declare their own (noise, priors, bounds, topics)
    Inclinometers: lambda s: s.sensors().get("inclinometers"),
    SwivelEncoders: lambda s: s.sensors().get("swivels") or SwivelEncoders(),  # (none configured: the defaults)
    RestSettings: lambda s: s.calibrator_config().rest,
    WindowSettings: lambda s: s.calibrator_config().window,
    Schedule: lambda s: s.calibrator_config().schedule,
    IdentificationOptions: lambda s: s.calibrator_config().options,
    AcceptanceRules: lambda s: s.calibrator_config().rules,
    ChangeSettings: lambda s: s.calibrator_config().change,
    GuidanceSettings: lambda s: s.guidance(),
    Tracker: _as_given(Tracker),
    Mocap: _as_given(Mocap),
}
ENGINE_SETTINGS = [(cls, s) for section, cls in SECTIONS for s in declared(cls, section)]
ENGINE_SETTINGS += [(kind, s) for kind in KINDS for s in declared(kind)]
# The settings an engine object needs beside its own to be configured at all (swivel encoders: pulleys).
SWIVEL_ROBOT = read_params_file(CONFIG.with_name("eight_cable_swivel.yaml"))
BESIDE = {SwivelEncoders: SWIVEL_ROBOT}
OTHER = {"robot.swivel_joints": [f"pulley_{i}_angle" for i in range(1, 9)]}


@pytest.mark.parametrize("cls, setting", ENGINE_SETTINGS, ids=lambda x: getattr(x, "name", None) or x.__name__)
def test_engine_objects_get_the_values(cls, setting):
    value = OTHER.get(setting.name) or _other(setting)
    assert value != setting.default and setting.bound_error(value) is None
    got = getattr(ENGINE[cls](Settings({**BESIDE.get(cls, {}), setting.name: value})), field_name(cls, setting.name))
    assert (list(got) if isinstance(got, tuple) else got) == value
    default = getattr(ENGINE[cls](Settings()), field_name(cls, setting.name))
    assert (list(default) if isinstance(default, tuple) else default) == setting.default


def test_engine_values_examples():
    assert Settings({"rest.settle_time": 0.7}).calibrator_config().rest.settle_time == 0.7
    assert Settings({"identification.period_s": 5.0}).calibrator_config().schedule.period_s == 5.0
    # The paper's first-order inclinometer form is gone: a params file that still sets it is
    # read (unknown names are ignored, as for geometry.*) and the options have no such field.
    assert not hasattr(Settings({"identification.first_order_model": True}).calibrator_config().options, "first_order")
    assert "identification.first_order_model" not in DEFAULTS
    # The nominal inclinometer bias and scale reach the nominal geometry (and the prior's mean).
    settings = Settings({"nominal.inclinometer_bias": [1e-3, -2e-3], "nominal.inclinometer_scale": [1.001, 0.998]})
    assert errors_of(settings.nominal()).bias.tolist() == [1e-3, -2e-3]
    assert errors_of(settings.nominal()).scale.tolist() == [1.001, 0.998]
    assert errors_of(settings.calibrator_config().options.prior.mean).scale.tolist() == [1.001, 0.998]
    with pytest.raises(ConfigError, match="inclinometer_scale"):
        Settings({"nominal.inclinometer_scale": [1.0, -0.2]})
    with pytest.raises(ConfigError, match="inclinometer_bias"):
        Settings({"nominal.inclinometer_bias": [2.0, 0.0]})
    # The sensor noise reaches the dwell detector too.
    sensors = Settings({"noise.cable": 3e-5, "noise.tilt": 4e-5}).calibrator_config().nominal.sensors  # its sensors

    assert (sensors.cables.noise, sensors.get("inclinometers").noise) == (3e-5, 4e-5)
    # The home pose seeds the first pose solve.
    settings = Settings({"robot.home_depth": 0.6, "robot.home_yaw": 0.3})
    position, rotation = settings.calibrator_config().home
    expected = Workspace(home_depth=0.6, home_yaw=0.3).home(settings.nominal())
    np.testing.assert_array_equal(position, expected[0])
    np.testing.assert_array_equal(rotation, expected[1])


def test_prior_settings_reach_the_identification():
    values = {
        "prior.base_sigma": 0.01,
        "prior.platform_sigma": 0.02,
        "prior.offset_sigma": 0.03,
        "prior.gamma_sigma": 0.04,
        "prior.inclinometer_bias_sigma": 0.005,
        "prior.inclinometer_scale_sigma": 0.006,
    }
    settings = Settings(values)
    prior = settings.calibrator_config().options.prior
    np.testing.assert_array_equal(prior.mean.to_vector(), settings.nominal().to_vector())
    assert set(prior.sigma[BASE_SLICE]) == {0.01} and set(prior.sigma[PLATFORM_SLICE]) == {0.02}
    assert set(prior.sigma[OFFSET_SLICE]) == {0.03} and prior.sigma[GAMMA_INDEX] == 0.04
    assert set(prior.sigma[BIAS_SLICE]) == {0.005} and set(prior.sigma[SCALE_SLICE]) == {0.006}
    # The defaults: a datasheet's 0.05 deg of zero offset and 0.1 % of sensitivity error.
    default = Settings().calibrator_config().options.prior
    assert np.allclose(default.sigma[BIAS_SLICE], np.deg2rad(0.05)) and np.all(default.sigma[SCALE_SLICE] == 1e-3)
    # 0: no prior on that kind; all 0: no prior at all.
    partial = Settings({"prior.base_sigma": 0.0}).calibrator_config().options.prior
    assert np.all(np.isinf(partial.sigma[0:18])) and np.all(partial.sigma[18 : GAMMA_INDEX + 1] == 0.05)
    no_scale = Settings({"prior.inclinometer_scale_sigma": 0.0}).calibrator_config().options.prior
    assert np.all(np.isinf(no_scale.sigma[SCALE_SLICE])) and np.all(np.isfinite(no_scale.sigma[: SCALE_SLICE.start]))
    assert Settings({name: 0.0 for name in values}).calibrator_config().options.prior is None


def test_settings_outside_the_engine_reach_their_readers():
    settings = Settings(
        {
            "nominal.cable_offsets": [0.001, 0.0, 0.0, 0.0, 0.0, -0.002],
            "nominal.inclinometer_gamma": 0.01,
            "convention.platform_origin": 2,
            "state.file": "states/r2.json",
            "robot.name": "r2",
        }
    )
    nominal = settings.calibrator_config().nominal
    assert nominal.offsets.tolist() == [0.001, 0.0, 0.0, 0.0, 0.0, -0.002] and errors_of(nominal).gamma == 0.01
    assert settings.calibrator_config().convention.platform_origin == 1  # 1-based in settings, 0-based in the engine
    np.testing.assert_allclose(nominal.platform[1], 0.0, atol=1e-15)  # b2 at the origin of B
    assert settings.state_file() == Path("states/r2.json") and settings.params_output().name == "r2.geometry.yaml"


def test_wildcard_and_node_entries(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(
        "/**:\n  ros__parameters:\n    noise: {cable: 2.0e-5}\n    use_sim_time: true\n"
        "cable_calibration:\n  ros__parameters:\n    noise: {tilt: 1.0e-4}\n"
    )
    flat = read_params_file(path)
    assert flat["noise.cable"] == 2e-5 and flat["noise.tilt"] == 1e-4 and flat["use_sim_time"] is True
    s = Settings(flat)  # settings of others (use_sim_time) are left to them
    assert s.noise().cable == 2e-5


@pytest.mark.parametrize(
    "text, match",
    [
        ("[1, 2]", "must map node names"),
        ("other_node: {ros__parameters: {}}", "no entry for node"),
        ("cable_calibration: {parameters: {}}", "no ros__parameters"),
        ("cable_calibration: {ros__parameters: {noise: {cable: -1.0}}}", "noise.cable must be > 0"),
        ("cable_calibration: {ros__parameters: {noise: {cable: fast}}}", "finite number"),
        ("cable_calibration: {ros__parameters: {robot: {cable_joints: [a, a, b, c, d, e]}}}", "distinct"),
        ("cable_calibration: {ros__parameters: {robot: {cable_joints: [a, b]}}}", "at least 6 cables"),
        (
            "cable_calibration: {ros__parameters: {convention: {base_origin: 7}}}",
            r"convention.base_origin must be a cable number 1..6, got 7",
        ),
        # Eight joints and the 6-cable nominal lists: named, not a crash or a silent truncation.
        (
            "cable_calibration: {ros__parameters: {robot: {cable_joints: [a, b, c, d, e, f, g, h]}}}",
            r"robot.cable_stiffness holds 6 values, robot.cable_joints names 8 cables: 8 expected \(the 6-cable "
            r"default",
        ),
        (
            "cable_calibration: {ros__parameters: {nominal: {pulley_radii: [0.02, 0.02, 0.02, 0.02, 0.02, 0.02],"
            " pulley_axes: [0.0, 0.0, 2.0,  0.0, 0.0, 1.0,  0.0, 0.0, 1.0,  0.0, 0.0, 1.0,  0.0, 0.0, 1.0,  0.0, 0.0, "
            "1.0]}}}",
            r"pulley_axes must be unit vectors: cables \[1\]",
        ),
        (
            "cable_calibration: {ros__parameters: {nominal: {pulley_radii: [-0.02, 0.02, 0.02, 0.02, 0.02, 0.02]}}}",
            "nominal.pulley_radii must be >= 0",
        ),
        (
            "cable_calibration: {ros__parameters: {robot: {cable_stiffness: [1.0, 1.0, 1.0, 1.0, 1.0, -5.0]}}}",
            "robot.cable_stiffness must be >= 0",
        ),
        (
            "cable_calibration: {ros__parameters: {nominal: {cable_offsets: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]}}}",
            "nominal.cable_offsets holds 7 values, robot.cable_joints names 6 cables",
        ),
        ("cable_calibration: {ros__parameters: {convention: {base_x_axis: 2}}}", "cannot define the x axis"),
        ("cable_calibration: {ros__parameters: {convention: {base_origin: 1.0}}}", "integer"),
        ("cable_calibration: {ros__parameters: {identification: {loss: l1}}}", "loss"),
        ("cable_calibration: {ros__parameters: {nominal: {inclinometer_gamma: 2.0}}}", "gamma"),
        ("cable_calibration: {ros__parameters: [", "not valid YAML"),
    ],
)
def test_bad_params_files(tmp_path, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match):
        Settings.from_file(path)


def test_missing_file_and_unknown_setting(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        Settings.from_file(tmp_path / "absent.yaml")
    with pytest.raises(ConfigError, match="unknown setting"):
        Settings({"noise.cabel": 1.0}, strict=True)


def test_flatten():
    assert flatten({"a": {"b": 1, "c": {"d": [1, 2]}}}) == {"a.b": 1, "a.c.d": [1, 2]}


@pytest.mark.parametrize("params_file", sorted(CONFIG.parent.glob("eight_cable_*.yaml")), ids=lambda p: p.name)
def test_every_eight_cable_params_file_holds_its_robots_workspace(params_file):
    # Each eight-cable file carries the robot's own workspace block (without it: the generic defaults).
    assert Settings.from_file(params_file).workspace() == eight_cable_robot.workspace()


def test_the_workspace_extents_are_settings():
    # The defaults are what Workspace() always held.
    assert Settings().workspace() == Workspace()
    assert Settings({"workspace.tilt": 0.1, "workspace.horizontal": 0.3}).workspace().tilt == 0.1
    with pytest.raises(ConfigError, match="workspace.tilt must be"):
        Settings({"workspace.tilt": 2.0})
