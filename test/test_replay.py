from pathlib import Path

import numpy as np
from helpers import tilts_of
import pytest
import yaml
from scipy.spatial.transform import Rotation

from cable_calibration.model.sensors.inclinometers import errors_of
from cable_calibration.cli.main import main
from cable_calibration.model import paper_robot
from cable_calibration.model.kinematics import encoder_readings
from cable_calibration.model.sensors.tilt_model import tilts
from cable_calibration.io.params_files import read_params_file
from cable_calibration.io.settings import Settings
from cable_calibration.errors import BagError
from cable_calibration.io.published import geometry_from_values
from cable_calibration.sim.recording import RecordingPlan, record
from cable_calibration.intake.replay import replay
from cable_calibration.cli.simulate_bag import read_truth, truth_path, write_bag

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "paper_robot"


@pytest.fixture(scope="module")
def bundled():
    return replay(BAG, Settings.from_file(ROOT / "config" / "paper_robot.yaml"))


def _z(state, geometry, free):
    """Errors of the estimate from ``geometry``, in the estimate's standard deviations."""
    return (state.geometry.to_vector() - geometry.to_vector())[free] / state.std[free]


def test_bundled_bag_recovers_the_real_geometry(bundled):
    truth = read_truth(truth_path(BAG))
    # The bag is the paper's real robot (Tables 2 and 4, offsets, gamma), not its nominal.
    np.testing.assert_allclose(truth.to_vector(), paper_robot.true_geometry().to_vector(), rtol=0, atol=1e-12)
    state = bundled.calibrator.state
    assert state.status == "calibrated" and state.poses_used >= 50
    free = bundled.calibrator.convention.free_indices
    assert np.all(np.isfinite(state.std[free])) and np.all(state.std[free] > 0)
    assert np.max(np.abs(_z(state, truth, free))) < 4.5  # the truth within a few standard deviations
    assert np.max(np.abs(_z(state, Settings().nominal(), free))) > 100  # ... which the nominal is far from
    assert 0.5 < state.chi2_dof < 1.5
    counts = bundled.calibrator.extractor.summary()
    assert counts["dwells_found"] >= 58 and counts["dwells_kept"] >= 55
    # Every decision accepted, or refused only because the new estimate was felt worse on the
    # held-out poses (the current geometry then stays: never a worse one published).
    assert bundled.decisions[0].accepted
    assert all(d.accepted for d in bundled.decisions)


def test_cli_replay_writes_a_params_file_that_loads_back(tmp_path, bundled, capsys):
    out = tmp_path / "result.yaml"
    plot = tmp_path / "result.png"
    assert main(["replay", str(BAG), "--output", str(out), "--plot", str(plot), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "dwells: " in text and "residual RMS over the window" in text and "+-std" in text
    params = read_params_file(out)  # the node name is /cable_calibration, as ros2 param dump writes
    loaded = geometry_from_values(params)
    assert np.allclose(loaded.to_vector(), bundled.calibrator.state.geometry.to_vector(), atol=1e-15)
    assert len(params["geometry.base_attachments"]) == 18 and len(params["calibration.std.platform_attachments"]) == 18
    assert params["calibration.status"] == "calibrated" and params["calibration.poses_used"] >= 50
    assert plot.stat().st_size > 10_000
    # ... and loads as the node's parameters too: settings other than ours are left alone.
    Settings(params)


def _small_bag(tmp_path, name, **plan):
    """A bag of the paper's real robot (its truth written beside it), poses chosen with the nominal."""
    settings = Settings()
    base = dict(n_poses=35, candidates=120, length_rate=40.0, tilt_rate=40.0)
    base.update(plan)
    truth = paper_robot.true_geometry(settings.convention())
    rec = record(truth, settings.nominal(), np.random.default_rng(5), RecordingPlan(**base))
    path = tmp_path / name
    write_bag(rec, path, settings)
    return path


def test_outliers_and_dropouts_are_handled(tmp_path):
    path = _small_bag(tmp_path, "noisy", n_poses=38, length_rate=20.0, tilt_rate=20.0, outlier_rate=0.01, dropouts=3)
    truth = read_truth(truth_path(path))
    assert len(yaml.safe_load(truth_path(path).read_text())["dropouts"]) == 3
    out = replay(path, Settings())
    counts = out.calibrator.extractor.summary()
    assert counts.get("sample_outlier", 0) > 0 and counts["dwells_kept"] >= 30
    state = out.calibrator.state
    assert state.status == "calibrated" and state.poses_used >= 30
    free = out.calibrator.convention.free_indices
    assert np.max(np.abs(_z(state, truth, free))) < 4.5  # spikes and silences did not bias it
    assert 0.3 < state.chi2_dof < 2.0  # about 30 degrees of freedom


def test_bag_without_enough_dwells_keeps_the_nominal(tmp_path, capsys):
    path = _small_bag(tmp_path, "short", n_poses=8, candidates=20)
    assert main(["replay", str(path), "--quiet"]) == 1
    text = capsys.readouterr().out
    assert "fewer than window.min_poses" in text and "nominal geometry stands" in text


def test_missing_topic_and_bad_bag_are_clear_errors(tmp_path, capsys):
    path = _small_bag(tmp_path, "other", n_poses=3, candidates=5)
    params = tmp_path / "p.yaml"
    params.write_text("cable_calibration:\n  ros__parameters:\n    topics: {inclinometer_2: /tilt_b/imu}\n")
    with pytest.raises(BagError, match="/tilt_b/imu"):
        replay(path, Settings.from_file(params))
    assert main(["replay", str(path), "--params-file", str(params)]) == 2
    assert "/tilt_b/imu" in capsys.readouterr().err
    broken = tmp_path / "broken.mcap"
    data = (path / "other_0.mcap").read_bytes()
    broken.write_bytes(data[: len(data) // 3])
    assert main(["replay", str(broken)]) == 2
    assert "broken.mcap" in capsys.readouterr().err


MISSPELT = [
    ("noise: {cabel: 2.0e-5}", "unknown setting 'noise.cabel' (did you mean 'noise.cable'?)"),
    ("windw: {size: 40}", "unknown setting 'windw.size' (did you mean 'window.size'?)"),
    ("zebra_count: 3", "unknown setting 'zebra_count' (no known name is near it"),
]


@pytest.mark.parametrize("entry, says", MISSPELT, ids=["noise.cabel", "windw.size", "far"])
def test_a_misspelt_setting_is_refused_naming_the_nearest(tmp_path, capsys, entry, says):
    """A name no one knows ends replay at start, with a clear error (the default would
    otherwise run in its place without a word)."""
    params = tmp_path / "p.yaml"
    params.write_text(f"cable_calibration:\n  ros__parameters:\n    {entry}\n")
    assert main(["replay", str(BAG), "--params-file", str(params), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"params file {params}: {says}" in err and "Traceback" not in err, err


def test_a_result_file_serves_as_a_params_file(tmp_path, bundled):
    """The published names of a result (replay --output, ~/save) and rclpy's own are no
    settings, and are not refused."""
    from cable_calibration.io.params_files import write_params_file
    from cable_calibration.io.published import candidate_values, published_values

    state = bundled.calibrator.state
    values = {**published_values(state), **candidate_values(state), "robot.name": "paper_robot", "use_sim_time": True}
    write_params_file(tmp_path / "result.yaml", values)
    assert Settings.from_file(tmp_path / "result.yaml").values == Settings().values


def test_simulate_command_writes_bag_and_truth(tmp_path, capsys):
    out = tmp_path / "sim"
    args = ["--poses", "6", "--candidates", "12", "--length-rate", "20", "--tilt-rate", "20", "--dropouts", "1"]
    assert main(["simulate", "--out", str(out), *args]) == 0
    assert (out / "sim_0.mcap").is_file() and (out / "metadata.yaml").is_file()
    assert "6 dwells" in capsys.readouterr().out
    truth = read_truth(truth_path(out))
    assert truth.to_vector().tolist() == paper_robot.true_geometry(Settings().convention()).to_vector().tolist()
    # The truth file describes the bag: the rest poses replay finds are its dwells' readings and tilts.
    written = yaml.safe_load(truth_path(out).read_text())
    dwells = written["dwells"]
    assert len(dwells) == 6 and len(written["dropouts"]) == 1
    poses = [e.pose for e in replay(out, Settings()).calibrator.window.entries]
    assert len(poses) >= 4  # a dropout may cost a dwell or two
    for pose in poses:
        (dwell,) = [d for d in dwells if d["start"] <= pose.start < pose.end <= d["end"]]
        rotation = Rotation.from_quat(dwell["orientation_xyzw"]).as_matrix()[None]
        position = np.array(dwell["position"])[None]
        np.testing.assert_allclose(pose.readings, encoder_readings(truth, position, rotation)[0], atol=2e-5)
        np.testing.assert_allclose(tilts_of(pose), tilts(rotation, errors_of(truth).gamma)[0], atol=5e-5)
