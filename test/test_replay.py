from pathlib import Path

import numpy as np
import pytest

from cable_calibration.cli.main import main
from cable_calibration.io.params_files import read_params_file
from cable_calibration.io.settings import Settings
from cable_calibration.errors import BagError
from cable_calibration.io.published import geometry_from_values
from cable_calibration.sim.recording import RecordingPlan, record
from cable_calibration.io.replay import replay
from cable_calibration.cli.simulate_bag import read_truth, truth_path, write_bag

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "paper_robot"


@pytest.fixture(scope="module")
def bundled():
    return replay(BAG, Settings.from_file(ROOT / "config" / "paper_robot.yaml"))


def test_bundled_bag_recovers_the_real_geometry(bundled):
    truth = read_truth(truth_path(BAG))
    state = bundled.calibrator.state
    assert state.status == "calibrated" and state.poses_used >= 50
    free = bundled.calibrator.convention.free_indices
    z = (state.geometry.to_vector() - truth.to_vector())[free] / state.std[free]
    assert np.max(np.abs(z)) < 4.5
    assert 0.5 < state.chi2_dof < 1.5
    counts = bundled.calibrator.extractor.summary()
    assert counts["dwells_found"] >= 58 and counts["dwells_kept"] >= 55
    assert all(d.startswith("accepted") for d in bundled.decisions)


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
    settings = Settings()
    base = dict(n_poses=35, candidates=120, length_rate=40.0, tilt_rate=40.0)
    base.update(plan)
    rec = record(settings.nominal(), settings.nominal(), np.random.default_rng(5), RecordingPlan(**base))
    path = tmp_path / name
    write_bag(rec, path, settings)
    return path


def test_outliers_and_dropouts_are_handled(tmp_path):
    path = _small_bag(tmp_path, "noisy", outlier_rate=0.01, dropouts=3)
    out = replay(path, Settings())
    counts = out.calibrator.extractor.summary()
    assert counts.get("sample_outlier", 0) > 0
    assert out.calibrator.state.status == "calibrated"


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


def test_simulate_command_writes_bag_and_truth(tmp_path, capsys):
    out = tmp_path / "sim"
    assert main(["simulate", "--out", str(out), "--poses", "4", "--candidates", "10", "--length-rate", "20", "--tilt-rate", "20", "--dropouts", "1"]) == 0
    assert (out / "sim_0.mcap").is_file() and (out / "metadata.yaml").is_file()
    truth = read_truth(truth_path(out))
    assert np.allclose(truth.to_vector(), Settings().nominal().to_vector(), atol=0.2)
    assert "4 dwells" in capsys.readouterr().out
