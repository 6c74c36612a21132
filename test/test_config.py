from pathlib import Path

import numpy as np
import pytest

from cable_calibration.model import paper_robot
from cable_calibration.io.params_files import flatten, read_params_file
from cable_calibration.io.settings import DEFAULTS, SCHEMA, Settings
from cable_calibration.errors import ConfigError

CONFIG = Path(__file__).resolve().parents[1] / "config" / "paper_robot.yaml"


def test_bundled_params_file_sets_every_setting():
    flat = read_params_file(CONFIG)
    assert set(flat) == set(DEFAULTS)  # every setting is in the file, documented there
    settings = Settings(flat, strict=True)
    assert np.allclose(settings.nominal().to_vector(), paper_robot.nominal_geometry().to_vector())
    assert settings.convention().fixed_names[3] == "a3.y"
    assert settings.identification_options().prior is not None


def test_every_setting_is_documented():
    for s in SCHEMA:
        assert s.description and s.name.count(".") >= 1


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
        ("cable_calibration: {ros__parameters: {robot: {cable_joints: [a, b]}}}", "list of 6"),
        ("cable_calibration: {ros__parameters: {convention: {base_origin: 7}}}", r"convention.base_origin must be \[1, 6\]"),
        ("cable_calibration: {ros__parameters: {convention: {base_x_axis: 2}}}", "cannot define the x axis"),
        ("cable_calibration: {ros__parameters: {convention: {base_origin: 1.0}}}", "integer"),
        ("cable_calibration: {ros__parameters: {identification: {loss: l1}}}", "loss"),
        ("cable_calibration: {ros__parameters: {nominal: {inclinometer_gamma: 2.0}}}", "gamma"),
        ("cable_calibration: {ros__parameters: {identification: {first_order_model: 1}}}", "true or false"),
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
