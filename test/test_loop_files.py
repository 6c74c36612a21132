"""The closed loop's files: a controller's task (io/task_file), a geometry file
(io/geometry_file), the errors at the targets and their course (report/loop_errors), and the
simulated robot's messages as CDR bytes (msg_adapters/cdr_encode)."""

import json
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu, JointState

from cable_calibration.errors import ConfigError
from cable_calibration.io.geometry_file import read_geometry
from cable_calibration.io.params_files import write_params_file
from cable_calibration.io.published import geometry_values
from cable_calibration.io.task_file import Task, read_task, write_task
from cable_calibration.model import eight_cable_robot
from cable_calibration.model.rotations import exp_so3
from cable_calibration.report.loop_errors import TargetError, per_minute, read_errors, summarize, write_errors
from msg_adapters import lengths_to_joint_state, tilt_state_to_imu
from msg_adapters.cdr_encode import imus_cdr, joint_states_cdr

ROOT = Path(__file__).resolve().parents[1]


def test_a_task_file_round_trips(tmp_path, poses):
    p, r = poses
    dwell = np.full(len(p), 2.0)
    dwell[3] = 5.0
    write_task(tmp_path / "task.yaml", Task(p, r, dwell, "base", False), header="a test")
    task = read_task(tmp_path / "task.yaml")
    assert np.allclose(task.position, p, atol=1e-6) and np.allclose(task.rotation, r, atol=1e-7)
    assert np.array_equal(task.dwell, dwell) and (task.frame_id, task.loop) == ("base", False)


@pytest.mark.parametrize(
    "text, match",
    [
        ("task: {targets: []}", "no targets"),
        ("targets: []", "expected task:"),
        ("task: {targets: [{position: [1, 2], orientation_xyzw: [0, 0, 0, 1]}]}", "unit quaternion"),
        ("task: {targets: [{position: [1, 2, 3], orientation_xyzw: [0, 0, 0, 2]}]}", "unit quaternion"),
        ("task: {targets: [{position: [1, 2, 3]}]}", "orientation_xyzw"),
        ("task: {targets: [{position: [1, 2, 3], orientation_xyzw: [0, 0, 0, 1], dwell_s: 0}]}", "dwell_s"),
    ],
)
def test_a_bad_task_file_is_refused(tmp_path, text, match):
    (tmp_path / "task.yaml").write_text(text)
    with pytest.raises(ConfigError, match=match):
        read_task(tmp_path / "task.yaml")


@pytest.mark.parametrize("name", ["paper_robot", "eight_cable_robot"])
def test_the_bundled_tasks_read(name):
    task = read_task(ROOT / "config" / "tasks" / f"{name}.yaml")
    assert len(task) == 40 and task.loop and np.all(task.dwell == 2.0)


def test_a_geometry_is_read_from_a_params_file_or_a_truth_file(tmp_path, truth):
    write_params_file(tmp_path / "result.yaml", {**geometry_values(truth), "calibration.status": "calibrated"})
    assert np.allclose(read_geometry(tmp_path / "result.yaml").to_vector(), truth.to_vector())
    assert np.allclose(read_geometry(ROOT / "bags" / "paper_robot_truth.yaml").to_vector(), truth.to_vector())
    eight = read_geometry(ROOT / "bags" / "eight_cable_robot_truth.yaml")
    assert np.allclose(eight.to_vector(), eight_cable_robot.true_geometry().to_vector())
    (tmp_path / "bad.yaml").write_text("/**: {ros__parameters: {geometry: {cable_offsets: [0.0]}}}")
    with pytest.raises(ConfigError, match="no geometry.base_attachments"):
        read_geometry(tmp_path / "bad.yaml")


def _targets(errors, versions, start=0.0, step=4.0):
    return [TargetError(start + step * k, e, v) for k, (e, v) in enumerate(zip(errors, versions))]


def test_the_course_of_a_run_is_read_off_its_targets():
    errors = [0.1] * 10 + [2e-4] * 5 + [5e-5] * 30 + [1e-3] * 6 + [6e-5] * 10
    versions = [0] * 10 + [1] * 5 + [2] * 30 + [2] * 6 + [3] * 10
    targets = _targets(errors, versions)
    change = targets[45].stamp
    s = summarize(targets, change)
    assert (s.before, s.first, s.steady) == (0.1, 2e-4, 5e-5)
    assert s.after_change == 1e-3 and s.recovery_targets == 7 and s.recovery_s == pytest.approx(6 * 4.0)
    assert s.first_version_stamp == targets[10].stamp
    rows = per_minute(targets, 0.0)
    assert [r[1] for r in rows] == [15, 15, 15, 15, 1] and rows[0][3] == [0, 1]
    never = summarize(_targets([0.1] * 5 + [5e-5] * 20 + [1e-3] * 5, [0] * 5 + [1] * 25), 25 * 4.0)
    assert never.recovery_targets == -1 and never.recovery_s == -1.0 and never.after_change == 1e-3


def test_the_errors_file_holds_the_targets_in_order(tmp_path):
    targets = _targets([0.1, 2e-4], [0, 1])
    write_errors(tmp_path / "errors.json", targets)
    assert json.loads((tmp_path / "errors.json").read_text()) == {
        "targets": [
            {"stamp": 0.0, "error_m": 0.1, "geometry_version": 0},
            {"stamp": 4.0, "error_m": 2e-4, "geometry_version": 1},
        ]
    }
    assert read_errors(tmp_path / "errors.json") == targets


@pytest.mark.parametrize("frame", ["", "inclinometer_1", "abcdefg"])
def test_cdr_bytes_are_the_builders_messages(frame, rng):
    lengths, efforts = rng.normal(1.0, 0.1, (4, 6)), rng.normal(20.0, 3.0, (4, 6))
    stamps = 1000.0 + rng.random(4) * 100.0
    names = [f"cable_{i}" for i in range(1, 7)]
    for data, k in zip(joint_states_cdr(lengths, names, stamps, efforts, frame), range(4)):
        assert deserialize_message(data, JointState) == lengths_to_joint_state(
            lengths[k], names, stamps[k], frame, efforts=efforts[k]
        )
    assert len(deserialize_message(joint_states_cdr(lengths, names, stamps)[0], JointState).effort) == 0
    frames = exp_so3(rng.normal(0.0, 0.3, (4, 3)))
    for data, k in zip(imus_cdr(frames, stamps, frame, orientation_variance=3e-10), range(4)):
        assert deserialize_message(data, Imu) == tilt_state_to_imu(
            frames[k], stamps[k], frame, orientation_variance=3e-10
        )
