"""ROS params files (read as ``--params-file`` does, written as ``ros2 param dump`` does) and
the layout of the published parameters."""

import math
from dataclasses import replace

import numpy as np
import pytest
import yaml

from cable_calibration.model.sensors.inclinometers import errors_of, with_errors
from cable_calibration.errors import ConfigError
from cable_calibration.io.params_files import NODE_NAME, flatten, nest, read_params_file, write_params_file
from cable_calibration.io.published import NOT_AVAILABLE, geometry_from_values, geometry_values, published_values
from cable_calibration.model.geometry import N_PARAMS
from cable_calibration.online.loop_types import CalibrationState


def _write(tmp_path, text, name="p.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_wildcard_entries_apply_and_the_node_wins(tmp_path):
    path = _write(
        tmp_path,
        "/**:\n  ros__parameters:\n    use_sim_time: true\n    noise: {cable: 2.0e-5, tilt: 3.0e-5}\n"
        "cable_calibration:\n  ros__parameters:\n    noise: {tilt: 1.0e-4}\n    window: {size: 50}\n"
        "other_node:\n  ros__parameters:\n    window: {size: 7}\n",
    )
    flat = read_params_file(path)
    assert flat == {"use_sim_time": True, "noise.cable": 2e-5, "noise.tilt": 1e-4, "window.size": 50}
    # Another node's file reads its own entries (and the wildcard's).
    assert read_params_file(path, "other_node") == {
        "use_sim_time": True,
        "noise.cable": 2e-5,
        "noise.tilt": 3e-5,
        "window.size": 7,
    }


def test_the_node_name_may_have_a_leading_slash(tmp_path):
    # ros2 param dump writes "/cable_calibration:"; a fully qualified name wins over the bare one.
    path = _write(
        tmp_path,
        "/**: {ros__parameters: {a: 1, b: 1}}\ncable_calibration: {ros__parameters: {b: 2, c: 2}}\n"
        "/cable_calibration: {ros__parameters: {c: 3}}\n",
    )
    assert read_params_file(path) == {"a": 1, "b": 2, "c": 3}
    assert read_params_file(_write(tmp_path, "/cable_calibration: {ros__parameters: {x: {y: 1}}}\n", "q.yaml")) == {
        "x.y": 1
    }


@pytest.mark.parametrize(
    "text, match",
    [
        ("[1, 2]", "must map node names"),
        ("", "must map node names"),  # an empty file
        ("other_node: {ros__parameters: {a: 1}}", "no entry for node 'cable_calibration'"),
        ("cable_calibration: {parameters: {a: 1}}", "entry 'cable_calibration' has no ros__parameters map"),
        ("/**: {ros__parameters: [1, 2]}", r"entry '/\*\*' has no ros__parameters map"),
        ("/cable_calibration: 3", "entry '/cable_calibration' has no ros__parameters map"),
        ("cable_calibration: {ros__parameters: [", "not valid YAML"),
    ],
)
def test_bad_params_files(tmp_path, text, match):
    with pytest.raises(ConfigError, match=match):
        read_params_file(_write(tmp_path, text))


def test_a_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read params file .*absent.yaml"):
        read_params_file(tmp_path / "absent.yaml")


def test_flatten_and_nest_are_inverse():
    tree = {"a": {"b": 1, "c": {"d": [1.0, 2.0], "e": "text"}}, "f": True, "g": {"h": -1.0}}
    flat = flatten(tree)
    assert flat == {"a.b": 1, "a.c.d": [1.0, 2.0], "a.c.e": "text", "f": True, "g.h": -1.0}
    assert nest(flat) == tree
    assert flatten(nest(flat)) == flat
    assert flatten({}) == {} and nest({}) == {}


def _state(geometry, **changes):
    """A calibrated state with every figure available (``changes`` replace some)."""
    state = CalibrationState(
        geometry=geometry,
        std=np.arange(1, N_PARAMS + 1) * 1e-5,
        status="calibrated",
        residual_rms={"cable": 1e-5, "tilt": 2e-5},
        chi2_dof=1.01,
        poses_used=40,
        condition_number=321.0,
        updated_at=1.7e9 + 0.5,
        updates=2,
        nominal_rms={"cable": 3e-3, "tilt": 4e-3},
    )
    return replace(state, **changes)


def test_published_layout(truth):
    values = published_values(_state(truth), "accepted: all checks passed")
    for name, size in [("base_attachments", 18), ("platform_attachments", 18), ("cable_offsets", 6)]:
        assert len(values[f"geometry.{name}"]) == size and len(values[f"calibration.std.{name}"]) == size
    assert isinstance(values["geometry.inclinometer_gamma"], float) and isinstance(
        values["calibration.std.inclinometer_gamma"], float
    )
    for name in ("inclinometer_bias", "inclinometer_scale"):
        assert len(values[f"geometry.{name}"]) == 2 and len(values[f"calibration.std.{name}"]) == 2
    # x1 y1 z1 ... x6 y6 z6, in the order of the 47-vector.
    assert values["geometry.base_attachments"][3:6] == truth.base[1].tolist()
    assert values["geometry.platform_attachments"][15:18] == truth.platform[5].tolist()
    assert values["geometry.cable_offsets"] == truth.offsets.tolist()
    assert values["geometry.inclinometer_gamma"] == errors_of(truth).gamma
    assert values["geometry.inclinometer_bias"] == [0.0, 0.0] and values["geometry.inclinometer_scale"] == [1.0, 1.0]
    std = np.arange(1, N_PARAMS + 1) * 1e-5
    published_std = (
        values["calibration.std.base_attachments"]
        + values["calibration.std.platform_attachments"]
        + values["calibration.std.cable_offsets"]
        + [values["calibration.std.inclinometer_gamma"]]
        + values["calibration.std.inclinometer_bias"]
        + values["calibration.std.inclinometer_scale"]
    )
    np.testing.assert_array_equal(published_std, std)
    assert (
        values["calibration.status"] == "calibrated" and values["calibration.message"] == "accepted: all checks passed"
    )
    assert values["calibration.residual_rms_cable"] == 1e-5 and values["calibration.nominal_residual_rms_tilt"] == 4e-3
    assert values["calibration.poses_used"] == 40 and values["calibration.updates"] == 2
    assert values["calibration.last_update_stamp"] == 1.7e9 + 0.5 and values["calibration.condition_number"] == 321.0
    assert geometry_from_values(values).to_vector().tolist() == truth.to_vector().tolist()
    # The published scale is the factor (1 = none), the bias in radians.
    errs = with_errors(truth, bias=[3e-4, -2e-4], scale=[1.0003, 0.9998])
    values = published_values(_state(errs))
    assert values["geometry.inclinometer_bias"] == [3e-4, -2e-4] and values["geometry.inclinometer_scale"] == [
        1.0003,
        0.9998,
    ]
    assert geometry_from_values(values).to_vector().tolist() == errs.to_vector().tolist()
    # A params file written before them reads with no inclinometer error.
    old = {k: v for k, v in values.items() if k not in ("geometry.inclinometer_bias", "geometry.inclinometer_scale")}
    assert geometry_from_values(old).to_vector().tolist() == truth.to_vector().tolist()


def test_not_available_is_published_as_minus_one(nominal):
    std = np.full(N_PARAMS, 1e-4)
    std[[5, 20, 40, 42, 44, 45]] = [np.nan, np.inf, np.nan, np.nan, np.nan, np.inf]
    state = _state(
        nominal,
        std=std,
        residual_rms={"cable": 1e-5, "tilt": float("nan")},
        chi2_dof=float("inf"),
        condition_number=float("nan"),
        nominal_rms={"cable": float("nan"), "tilt": 4e-3},
    )
    values = published_values(state)
    assert NOT_AVAILABLE == -1.0
    assert (
        values["calibration.std.base_attachments"][5] == -1.0 and values["calibration.std.base_attachments"][4] == 1e-4
    )
    assert values["calibration.std.platform_attachments"][2] == -1.0
    assert values["calibration.std.cable_offsets"][4] == -1.0 and values["calibration.std.inclinometer_gamma"] == -1.0
    assert values["calibration.std.inclinometer_bias"] == [1e-4, -1.0] and values[
        "calibration.std.inclinometer_scale"
    ] == [-1.0, 1e-4]
    for name in ("residual_rms_tilt", "chi2_dof", "condition_number", "nominal_residual_rms_cable"):
        assert values[f"calibration.{name}"] == -1.0, name
    assert values["calibration.residual_rms_cable"] == 1e-5  # finite figures pass unchanged
    every = [v for value in values.values() for v in (value if isinstance(value, list) else [value])]
    assert all(math.isfinite(v) for v in every if isinstance(v, float))
    # The nominal state: nothing estimated, every standard deviation not available.
    nominal_state = CalibrationState(geometry=nominal, std=np.full(N_PARAMS, np.nan))
    values = published_values(nominal_state)
    assert (
        values["calibration.std.base_attachments"] == [-1.0] * 18
        and values["calibration.std.inclinometer_gamma"] == -1.0
    )
    assert (
        values["calibration.status"] == "nominal"
        and values["calibration.chi2_dof"] == -1.0
        and values["calibration.updates"] == 0
    )


def test_written_params_file_reads_back(tmp_path, truth):
    values = published_values(_state(truth), "accepted")
    path = tmp_path / "out" / "geometry.yaml"  # the folder is made
    write_params_file(path, values, header="calibrated geometry\nof the paper's robot")
    text = path.read_text()
    assert text.startswith("# calibrated geometry\n# of the paper's robot\n")
    tree = yaml.safe_load(text)
    assert list(tree) == [f"/{NODE_NAME}"]  # as ros2 param dump writes it
    assert tree[f"/{NODE_NAME}"]["ros__parameters"]["geometry"]["cable_offsets"] == truth.offsets.tolist()
    assert read_params_file(path) == values  # every value, exactly (floats round-trip through YAML)
    assert geometry_from_values(read_params_file(path)).to_vector().tolist() == truth.to_vector().tolist()
    # Another node's file.
    write_params_file(tmp_path / "other.yaml", geometry_values(truth), node_name="controller")
    assert read_params_file(tmp_path / "other.yaml", "controller") == geometry_values(truth)
    with pytest.raises(ConfigError, match="no entry for node 'cable_calibration'"):
        read_params_file(tmp_path / "other.yaml")
