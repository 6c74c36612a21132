"""The state file: what the node saves after each accepted update and restores at start."""

import json
import os
from dataclasses import fields, replace

import numpy as np
from helpers import n_tilts_of, rest_pose, sigma_tilts_of, tilts_of
import pytest

from cable_calibration.model.sensors.inclinometers import errors_of
from cable_calibration.errors import StateError
from cable_calibration.io.settings import Settings
from cable_calibration.io.state_file import fingerprint, load_state, pose_record_fields, save_state
from cable_calibration.model.geometry import N_PARAMS
from cable_calibration.online.loop_types import CalibrationState
from cable_calibration.sim.simulation import measure, sample_poses

# What the code before the dataclass-driven format wrote (commit 529a61c, re-indented): NaN
# tokens for figures not available, -1 for a standard deviation not available.
OLD_FORMAT = """
{"format": 1, "robot": "paper_robot", "fingerprint": "dece4a1fb659271a",
 "state": {"geometry": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.8189, 0.0, 0.0, 0.8189, 0.0, 0.0, 0.4095, 0.7092, 0.0,
   0.4095, 0.7092, 0.0, 0.0, 0.0, 0.0, 0.2572, 0.0, 0.0, 0.2572, 0.0, 0.0, 0.1286, 0.2228, 0.0, 0.1286, 0.2228,
   0.0, 0.0, 0.0, 0.0, 0.001, -0.002, 0.0, 0.0005, 0.0, 0.003, 0.0087],
  "std": [0.0, 0.0, 0.0, 0.0001, 0.0, 0.0001, 0.0001, 0.0001, 0.0001, 0.0001, 0.0001, 0.0001, 0.0001, 0.0001,
    0.0001, 0.0001, 0.0001, 0.0001, 0.0, 0.0, 0.0, 0.0001, 0.0001, 0.0001, 0.0001, 0.0001, 0.0001, 0.0001, 0.0001,
    0.0001, 0.0001, 0.0001, 0.0001, 0.0001, 0.0001, 0.0001, 0.0001, 0.0001, 0.0001, 0.0001, 0.0001, 0.0001, -1.0],
  "status": "calibrated", "residual_rms_cable": 2.1e-06, "residual_rms_tilt": 3.4e-06, "chi2_dof": 1.02,
    "poses_used": 2, "condition_number": 1234.5, "updated_at": 1700000100.25, "updates": 3,
    "nominal_rms_cable": NaN, "nominal_rms_tilt": NaN},
 "window": [
  {"start": 1700000010.5, "end": 1700000012.0, "readings": [0.9, 0.91, 0.92, 0.93, 0.94, 0.95], "tilts": [0.01,
    -0.02], "sigma_readings": [1e-06, 1e-06, 1e-06, 1e-06, 1e-06, 1e-06], "sigma_tilts": [2e-06, 2e-06],
    "n_lengths": 140, "n_tilts": [150, 151]},
  {"start": 1700000020.5, "end": 1700000022.0, "readings": [0.8, 0.81, 0.82, 0.83, 0.84, 0.85], "tilts": [-0.03,
    0.04], "sigma_readings": [1e-06, 1e-06, 1e-06, 1e-06, 1e-06, 1e-06], "sigma_tilts": [2e-06, 2e-06],
    "n_lengths": 141, "n_tilts": [152, 153]}
]}
"""


@pytest.fixture(scope="module")
def settings():
    return Settings()


@pytest.fixture(scope="module")
def saved(truth):
    """A calibrated state (some figures not available) and a window of simulated rest poses."""
    rng = np.random.default_rng(11)
    position, rotation = sample_poses(truth, 5, rng)
    obs = measure(truth, position, rotation, rng, samples=100)
    window = [
        rest_pose(
            1.7e9 + 10.0 * i + 0.5,
            1.7e9 + 10.0 * i + 2.1,
            obs.readings[i],
            tilts_of(obs)[i],
            obs.sigma_readings[i],
            sigma_tilts_of(obs)[i],
            100 + i,
            (90 + i, 95 + i),
        )
        for i in range(5)
    ]
    std = np.linspace(1e-5, 1e-3, N_PARAMS)
    std[[0, 1, 2]] = 0.0  # fixed by the convention
    std[-1] = np.nan  # not available
    state = CalibrationState(
        geometry=truth,
        std=std,
        status="calibrated",
        residual_rms={"cable": 1.1e-5, "tilt": float("nan")},
        chi2_dof=0.97,
        poses_used=5,
        condition_number=float("inf"),
        updated_at=1.7e9 + 42.125,
        updates=7,
        nominal_rms={"cable": 3.3e-3, "tilt": float("nan")},
    )
    return state, window


def _same(a, b):
    """Field by field equality of two dataclass instances (arrays exactly, NaN equal to NaN)."""
    for f in fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if hasattr(x, "to_vector"):
            x, y = x.to_vector(), y.to_vector()
        if isinstance(x, (np.ndarray, float, dict)):  # (assert_equal: NaN equal to NaN, dicts key by key)
            (np.testing.assert_equal if isinstance(x, dict) else np.testing.assert_array_equal)(x, y, err_msg=f.name)
        else:
            assert x == y, f.name


def test_round_trip(tmp_path, settings, saved):
    state, window = saved
    path = tmp_path / "state.json"
    save_state(path, settings, state, window)
    loaded, poses = load_state(path, settings)
    # Every field comes back, except that a figure not available (NaN or inf) comes back as NaN.
    _same(loaded, replace(state, condition_number=float("nan")))
    assert len(poses) == len(window)
    for got, want in zip(poses, window):
        _same(got, want)
        assert got.key == want.key  # the window's poses keep their identity (their span) exactly
        assert isinstance(n_tilts_of(got), tuple) and isinstance(got.n_lengths, int)


def test_the_file_is_strict_json_with_null_for_not_available(tmp_path, settings, saved):
    state, window = saved
    path = tmp_path / "state.json"
    save_state(path, settings, state, window)

    def refuse(token):
        raise AssertionError(f"{token} is not JSON")

    data = json.loads(path.read_text(), parse_constant=refuse)
    assert data["format"] == 1 and data["robot"] == "paper_robot" and data["fingerprint"] == fingerprint(settings)
    s = data["state"]
    assert set(s) == {f.name for f in fields(CalibrationState)}  # the keys are the field names
    assert s["residual_rms"]["tilt"] is None and s["nominal_rms"]["tilt"] is None and s["condition_number"] is None
    assert s["std"][-1] is None and s["std"][0] == 0.0 and len(s["std"]) == N_PARAMS
    assert len(s["geometry"]) == N_PARAMS and s["updates"] == 7 and s["status"] == "calibrated"
    # The record's keys as the previous code wrote them (cables and two inclinometers), named sensor by sensor.
    written = {"start", "end", "readings", "tilts", "sigma_readings", "sigma_tilts", "n_lengths", "n_tilts"}
    assert set(data["window"][0]) == written | {"tensions", "stretch"}
    assert set(data["window"][0]) == set(pose_record_fields(settings.sensors()))
    assert data["window"][0]["n_tilts"] == [90, 95]


def test_the_nominal_state_round_trips(tmp_path, settings, nominal):
    # The nominal's standard deviations are all "not available".
    state = CalibrationState(geometry=nominal, std=np.full(N_PARAMS, np.nan))
    save_state(tmp_path / "s.json", settings, state, [])
    loaded, window = load_state(tmp_path / "s.json", settings)
    assert window == [] and np.all(np.isnan(loaded.std)) and loaded.status == "nominal" and loaded.updates == 0
    np.testing.assert_array_equal(loaded.geometry.to_vector(), nominal.to_vector())


def test_a_file_of_the_previous_code_still_loads(tmp_path, settings):
    path = tmp_path / "old.json"
    path.write_text(OLD_FORMAT)
    state, window = load_state(path, settings)
    assert state.status == "calibrated" and state.updates == 3 and state.poses_used == 2
    assert state.updated_at == 1700000100.25 and state.chi2_dof == 1.02 and state.condition_number == 1234.5
    assert errors_of(state.geometry).gamma == 0.0087 and state.geometry.offsets[5] == 0.003
    assert np.isnan(state.std[42])  # -1 was "not available": NaN in the engine
    # Written before the inclinometer bias and scale were parameters (43 values): no
    # inclinometer error, and its standard deviations not available.
    assert len(state.geometry.to_vector()) == len(state.std) == N_PARAMS == 47
    assert errors_of(state.geometry).bias.tolist() == [0.0, 0.0] and errors_of(state.geometry).scale.tolist() == [
        1.0,
        1.0,
    ]
    assert np.all(np.isnan(state.std[43:]))
    # Saved again, it is in the 47-value format and loads the same.
    save_state(tmp_path / "new.json", settings, state, window)
    again, _ = load_state(tmp_path / "new.json", settings)
    assert len(json.loads((tmp_path / "new.json").read_text())["state"]["geometry"]) == 47
    np.testing.assert_array_equal(again.geometry.to_vector(), state.geometry.to_vector())
    np.testing.assert_array_equal(again.std, state.std)
    assert state.std[3] == 1e-4 and state.std[0] == 0.0
    assert np.isnan(state.nominal_rms["cable"]) and np.isnan(state.nominal_rms["tilt"])
    # The per-sensor fields of those files are the mappings by rms_name.
    assert state.residual_rms == {"cable": 2.1e-06, "tilt": 3.4e-06} and set(state.nominal_rms) == {"cable", "tilt"}
    assert [p.key for p in window] == [(1700000010.5, 1700000012.0), (1700000020.5, 1700000022.0)]
    assert n_tilts_of(window[1]) == (152, 153) and window[0].n_lengths == 140
    np.testing.assert_array_equal(window[1].readings, [0.8, 0.81, 0.82, 0.83, 0.84, 0.85])
    # The first files of format 1 had no nominal_rms_*.
    data = json.loads(OLD_FORMAT)
    del data["state"]["nominal_rms_cable"], data["state"]["nominal_rms_tilt"]
    path.write_text(json.dumps(data))
    state, _ = load_state(path, settings)
    assert np.isnan(state.nominal_rms.get("cable", np.nan)) and state.updates == 3


@pytest.mark.parametrize(
    "other, match",
    [
        ({"robot.name": "other_robot"}, "belongs to robot 'paper_robot', not 'other_robot'"),
        ({"nominal.cable_offsets": [0.0, 0.0, 0.0, 0.0, 0.0, 0.001]}, "another configuration"),
        ({"convention.base_x_axis": 5}, "another configuration"),
        ({"robot.cable_joints": ["c1", "c2", "c3", "c4", "c5", "c6"]}, "another configuration"),
    ],
)
def test_another_robot_or_configuration_is_refused(tmp_path, settings, saved, other, match):
    path = tmp_path / "state.json"
    save_state(path, settings, *saved)
    with pytest.raises(StateError, match=match):
        load_state(path, Settings(other))
    # Settings that the estimate does not depend on do not matter.
    load_state(path, Settings({"noise.cable": 2e-5, "window.size": 50}))


def _corrupt(path, edit):
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


def _set(where, key, value):
    def edit(data):
        target = data["state"] if where == "state" else data["window"][0] if where == "pose" else data
        if value is KeyError:
            del target[key]
        else:
            target[key] = value

    return edit


@pytest.mark.parametrize(
    "edit, match",
    [
        (_set("state", "std", [0.001] * 42), "corrupt: std has 42 values, expected 47"),
        (_set("state", "geometry", [0.0] * 44), "corrupt: geometry has 44 values, expected 47"),
        (_set("state", "geometry", [None] * 47), "corrupt: .*NaN"),  # a geometry must be finite
        (_set("state", "geometry", [None] * 43), "corrupt: .*NaN"),  # in the 43-value format too
        (_set("pose", "readings", [0.9] * 5), "corrupt: readings has 5 values, expected 6"),
        (_set("pose", "tilts", [[0.1, 0.2]]), "corrupt: tilts must be a number"),
        (_set("pose", "sigma_tilts", [1e-6, 1e-6, 1e-6]), "corrupt: sigma_tilts has 3 values, expected 2"),
        (_set("pose", "n_tilts", [10, 10, 10]), "corrupt: n_tilts must be a list of 2 values"),
        (_set("pose", "readings", [0.9, 0.9, None, 0.9, 0.9, 0.9]), "corrupt: a window pose holds non-finite"),
        (_set("pose", "sigma_readings", [0.0] * 6), "corrupt: a window pose holds non-finite or non-positive"),
        (_set("pose", "start", None), "corrupt: a window pose has a bad span"),
        (_set("pose", "n_lengths", 12.5), "corrupt: n_lengths must be an integer"),
        (_set("state", "updates", "three"), "corrupt: updates must be an integer"),
        (_set("state", "chi2_dof", "1.0"), "corrupt: chi2_dof must be a number"),
        (_set("state", "status", 3), "corrupt: status must be a string"),
        (_set("state", "updates", KeyError), "corrupt: CalibrationState field 'updates' is missing"),
        (_set("pose", "end", KeyError), "corrupt: RestPose field 'end' is missing"),
        (_set("top", "window", KeyError), "corrupt: it has no 'state' or no 'window'"),
        (_set("top", "window", {"start": 1.0}), "corrupt: the window must be a list"),
        (_set("top", "state", [1, 2]), "corrupt: a CalibrationState must be an object"),
        (_set("top", "format", 2), r"not a cable_calibration state \(format 1\)"),
    ],
)
def test_corrupt_files_are_refused_saying_why(tmp_path, settings, saved, edit, match):
    path = tmp_path / "state.json"
    save_state(path, settings, *saved)
    load_state(path, settings)  # fine before the edit
    _corrupt(path, edit)
    with pytest.raises(StateError, match=match):
        load_state(path, settings)


@pytest.mark.parametrize(
    "content, match",
    [
        (b'{"format": 1, "robot": "paper_ro', "cannot be read"),
        (b"\xff\xfe not text", "cannot be read"),
        (b"[1, 2]", "not a cable_calibration state"),
        (b'{"format": 1, "robot": "paper_robot", "fingerprint": "x"}', "another configuration"),
    ],
)
def test_unreadable_files_are_refused(tmp_path, settings, content, match):
    path = tmp_path / "state.json"
    path.write_bytes(content)
    with pytest.raises(StateError, match=match):
        load_state(path, settings)
    with pytest.raises(StateError, match="cannot be read"):
        load_state(tmp_path / "absent.json", settings)


def test_a_failed_write_leaves_the_old_file(tmp_path, settings, saved, monkeypatch):
    state, window = saved
    path = tmp_path / "state.json"
    save_state(path, settings, state, window)
    before = path.read_text()

    def fail(_src, _dst):  # os.replace's signature
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        save_state(path, settings, replace(state, updates=8), window[:2])
    monkeypatch.undo()
    assert path.read_text() == before
    loaded, poses = load_state(path, settings)
    assert loaded.updates == 7 and len(poses) == 5
    assert [p.name for p in tmp_path.iterdir()] == ["state.json"]  # no temporary file left behind
